"""The settings of perception and estimation in the loop (:mod:`cfmpfc.sim.perceived`).

Frozen and validated; defaults: table B.4's simulation column, a 30 Hz decimated D455 on
the pelvis, the invariant EKF at 2 kHz on every consumer. The readings of table B.4 taken
here (the safety margin's kernel size, the map seeded under the feet, unreachable
footholds) are explained in :mod:`cfmpfc.sim.perceived`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cfmpfc.estimation.estimator import EstimatorSettings
from cfmpfc.estimation.sensors import SensorNoise
from cfmpfc.perception.decomposition import DecompositionSettings
from cfmpfc.perception.mapping import MappingSettings
from cfmpfc.perception.s3 import S3Settings
from cfmpfc.perception.sensor import SensorSettings
from cfmpfc.sim.camera_rig import CameraMount
from cfmpfc.sim.sensing_faults import SensingFaults

FOOTHOLD_SOURCES = ("perception", "ground_truth")
STATE_SOURCES = ("estimated", "ground_truth")
# measured: the perception cycle's CPU time (+ extra), which varies from run to run;
# fixed: extra_latency_s alone, for runs that must depend on their settings only
LATENCIES = ("measured", "fixed", "none")
CAMERA_GROUPS = np.array([1, 0, 0, 1, 0, 0], np.uint8)   # terrain (0) and collision (3)


@dataclass(frozen=True)
class PerceivedSettings:
    """What each consumer sees and how; defaults: table B.4 (simulation), a 30 Hz D455."""

    footholds: str = "perception"
    controller_state: str = "estimated"
    perception_state: str = "estimated"
    camera_hz: float = 30.0
    mount: CameraMount = CameraMount()
    sensor: SensorSettings = SensorSettings()
    mapping: MappingSettings = MappingSettings()
    s3: S3Settings = S3Settings(margin_px=2)       # kernel size 4 px: a radius of 2
    decomposition: DecompositionSettings = DecompositionSettings()
    latency: str = "measured"              # "none": at once; "fixed": extra_latency_s only
    extra_latency_s: float = 0.0           # camera latency added to the compute time
    estimator: EstimatorSettings = EstimatorSettings()
    noise: SensorNoise = SensorNoise()
    estimator_every: int = 1               # plant steps per estimator update (1: 2 kHz)
    height_lookup: bool = True             # footstep heights from the map (7.3)
    min_valid_fraction: float = 0.2        # a frame with fewer returns is rejected
    flying_pixel_filter: bool = True       # drop mixed pixels at depth edges first
    seed_radius: float = 0.3               # [m] map seeded at the feet's height at reset
    max_step_height: float = 0.35          # [m] footholds beyond this up/down: unreachable
    # [m] the widest gap the perceived footholds leave across a riser (S3's curvature band
    # and margins: 24-25 cm at the 40 cm stairs, 8 cm on ground truth); the walking
    # controller still keeps its clearance from a riser there (WalkingSettings.riser_gap)
    riser_gap: float = 0.3
    stale_s: float = 0.5                   # no good frame this long: "footholds_stale"
    snapshot_hz: float = 2.0               # map snapshots kept for the replay (0: none)
    record_truth: bool = False             # keep a SensorLog of the run (estimator replay)
    seed: int = 0
    faults: SensingFaults = field(default_factory=SensingFaults)

    def __post_init__(self):
        if self.footholds not in FOOTHOLD_SOURCES:
            raise ValueError(f"footholds: expected one of {FOOTHOLD_SOURCES}, got "
                             f"{self.footholds!r}")
        for name in ("controller_state", "perception_state"):
            if getattr(self, name) not in STATE_SOURCES:
                raise ValueError(f"{name}: expected one of {STATE_SOURCES}, got "
                                 f"{getattr(self, name)!r}")
        if self.latency not in LATENCIES:
            raise ValueError(f"latency: expected one of {LATENCIES}, got {self.latency!r}")
        for name in ("camera_hz", "stale_s"):
            x = getattr(self, name)
            if not (math.isfinite(x) and x > 0):
                raise ValueError(f"{name}: expected a positive number, got {x!r}")
        for name in ("extra_latency_s", "snapshot_hz", "seed_radius", "max_step_height",
                     "riser_gap"):
            x = getattr(self, name)
            if not (math.isfinite(x) and x >= 0):
                raise ValueError(f"{name}: expected a number >= 0, got {x!r}")
        if not (isinstance(self.estimator_every, int) and 1 <= self.estimator_every <= 40):
            raise ValueError(f"estimator_every: expected an int in [1, 40], got "
                             f"{self.estimator_every!r}")
        if not 0 <= self.min_valid_fraction < 1:
            raise ValueError(f"min_valid_fraction: expected [0, 1), got "
                             f"{self.min_valid_fraction!r}")

    @property
    def estimating(self) -> bool:
        return "estimated" in (self.controller_state, self.perception_state)


__all__ = ["CAMERA_GROUPS", "FOOTHOLD_SOURCES", "LATENCIES", "PerceivedSettings",
           "STATE_SOURCES"]
