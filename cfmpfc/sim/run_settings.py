"""Settings of a closed-loop run: duration, operator commands, fall criteria, faults
(pushes, bad measurements, moving terrain).

Frozen, validated dataclasses (a bad value raises ``ValueError`` naming the field);
defaults are the thesis's simulation (v_des = [0.375, 0], thesis 5.3.1). The runner
(:mod:`cfmpfc.sim.runner`) re-exports them.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cfmpfc.control.protocol import WalkCommand


@dataclass(frozen=True)
class FallCriteria:
    """When a run is a fall. Heights are over the terrain under the pelvis."""

    min_pelvis_height: float = 0.5       # [m]; nominal standing height is 0.95 m
    max_tilt: float = 0.6                # [rad] pelvis z axis from vertical (roll/pitch)
    non_foot_contact: bool = True        # a non-foot body touching the terrain is a fall
    touchdown_force: float = 60.0        # [N] a foot carrying more than this has landed
    liftoff_force: float = 15.0          # [N] ... and has lifted off below this
    surface_tol_xy: float = 0.02         # [m] a contact point this close to a surface's
    surface_tol_z: float = 0.03          #     edge / plane is on it
    foothold_tol_xy: float = 0.01        # [m] foot centre this close to a foothold: on it
    min_swing_s: float = 0.04            # [s] unloaded this long = lifted off (not a bounce)

    def __post_init__(self):
        for name in ("min_pelvis_height", "max_tilt", "touchdown_force", "liftoff_force",
                     "surface_tol_xy", "surface_tol_z", "foothold_tol_xy", "min_swing_s"):
            x = getattr(self, name)
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x >= 0):
                raise ValueError(f"{name}: expected a finite value >= 0, got {x!r}")
        if self.liftoff_force > self.touchdown_force:
            raise ValueError("liftoff_force: must not exceed touchdown_force")


@dataclass(frozen=True)
class Push:
    """A world-frame impulse [N s] on the pelvis, spread over ``duration`` from ``t``."""

    t: float
    impulse: tuple = (0.0, 30.0, 0.0)
    duration: float = 0.1

    def __post_init__(self):
        imp = tuple(float(x) for x in self.impulse)
        if len(imp) != 3 or not all(math.isfinite(x) for x in imp):
            raise ValueError(f"impulse: expected 3 finite numbers, got {self.impulse!r}")
        if not (math.isfinite(self.t) and self.t >= 0):
            raise ValueError(f"t: expected a time >= 0, got {self.t!r}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration: expected a positive time, got {self.duration!r}")
        object.__setattr__(self, "impulse", imp)


@dataclass(frozen=True)
class TerrainChange:
    """Terrain box ``box`` (its index in ``terrain.boxes``) moves in a straight line to
    centre ``to`` [m] over ``duration`` from ``t``: a moving obstacle, or the terrain
    changing behind the robot. The plant's geometry moves; the scene's footholds do not."""

    t: float
    box: int
    to: tuple
    duration: float = 1e-3

    def __post_init__(self):
        to = tuple(float(x) for x in self.to)
        if len(to) != 3 or not all(math.isfinite(x) for x in to):
            raise ValueError(f"to: expected 3 finite numbers, got {self.to!r}")
        if not (math.isfinite(self.t) and self.t >= 0):
            raise ValueError(f"t: expected a time >= 0, got {self.t!r}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration: expected a positive time, got {self.duration!r}")
        if isinstance(self.box, bool) or not isinstance(self.box, int) or self.box < 0:
            raise ValueError(f"box: expected a box index >= 0, got {self.box!r}")
        object.__setattr__(self, "to", to)


@dataclass(frozen=True)
class Faults:
    """Injected faults: pushes, NaN in the measurement the controller gets, NaN in the
    plant's state, the footholds the controller gets emptied, each from a time on, and
    terrain boxes that move (``terrain_changes``)."""

    pushes: tuple = ()
    nan_measurement_at: float | None = None
    nan_state_at: float | None = None
    empty_footholds_at: float | None = None
    terrain_changes: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "pushes", tuple(self.pushes))
        for k, p in enumerate(self.pushes):
            if not isinstance(p, Push):
                raise ValueError(f"pushes[{k}]: expected a Push, got {type(p).__name__}")
        object.__setattr__(self, "terrain_changes", tuple(self.terrain_changes))
        for k, c in enumerate(self.terrain_changes):
            if not isinstance(c, TerrainChange):
                raise ValueError(f"terrain_changes[{k}]: expected a TerrainChange, got "
                                 f"{type(c).__name__}")
        for name in ("nan_measurement_at", "nan_state_at", "empty_footholds_at"):
            x = getattr(self, name)
            if x is not None and not (isinstance(x, (int, float)) and math.isfinite(x)):
                raise ValueError(f"{name}: expected a time or None, got {x!r}")


class CommandSchedule:
    """Piecewise-constant operator commands: rows ``(t_start, vx, vy, yaw_rate)``."""

    def __init__(self, rows):
        rows = [tuple(float(x) for x in r) for r in rows]
        if not rows or any(len(r) != 4 for r in rows):
            raise ValueError("commands: expected rows (t_start, vx, vy, yaw_rate)")
        times = [r[0] for r in rows]
        if times != sorted(times) or times[0] > 0:
            raise ValueError("commands: t_start must increase and the first must be <= 0")
        self.rows = rows
        self._cmds = [WalkCommand((r[1], r[2]), r[3]) for r in rows]
        self._times = np.array(times)

    @classmethod
    def constant(cls, v_des=(0.375, 0.0), yaw_rate: float = 0.0) -> "CommandSchedule":
        return cls([(0.0, v_des[0], v_des[1], yaw_rate)])

    def __call__(self, t: float) -> WalkCommand:
        return self._cmds[int(np.searchsorted(self._times, t, side="right")) - 1]


MAX_START_OFFSET = 0.05     # [m] a start pose shift for robustness trials, not a new start


@dataclass(frozen=True)
class RunSettings:
    """A closed-loop run. Defaults: the thesis's simulation (2 kHz plant, v_des 0.375)."""

    duration: float = 10.0                        # [s] of simulated time at most
    commands: Callable[[float], WalkCommand] = field(
        default_factory=CommandSchedule.constant)
    goal_x: float | None = None                  # pelvis x of success (None: the scene's)
    heading_gain: float = 0.0                     # [1/s] yaw rate += gain * heading error
    heading: float = 0.0                          # [rad] heading held when the gain > 0
    lateral_gain: float = 0.0                     # [1/s] v_y += gain * (path_y - pelvis y)
    path_y: float = 0.0                           # [m] the line (along x) the operator keeps
    stop_at_goal: bool = True                     # False: run the whole duration
    falls: FallCriteria = field(default_factory=FallCriteria)
    faults: Faults = field(default_factory=Faults)
    record_debug: bool = True                     # keep the controller's debug() output
    springs: bool = True                          # simulate the knee and heel springs
    collisions: bool = True
    motor_curve: bool = True
    start_offset: tuple = (0.0, 0.0)              # [m] xy shift of the default start pose

    def __post_init__(self):
        off = tuple(self.start_offset) if isinstance(self.start_offset, (tuple, list)) else ()
        if len(off) != 2 or not all(isinstance(x, (int, float)) and math.isfinite(x)
                                    and abs(x) <= MAX_START_OFFSET for x in off):
            raise ValueError(f"start_offset: expected 2 finite numbers within "
                             f"{MAX_START_OFFSET} m, got "
                             f"{self.start_offset!r}")
        object.__setattr__(self, "start_offset", tuple(float(x) for x in off))
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration: expected a positive time, got {self.duration!r}")
        if not callable(self.commands):
            raise ValueError("commands: expected a function of time returning WalkCommand")
        if not (math.isfinite(self.heading_gain) and self.heading_gain >= 0):
            raise ValueError(f"heading_gain: expected a finite gain >= 0, got "
                             f"{self.heading_gain!r}")
        if not math.isfinite(self.heading):
            raise ValueError(f"heading: expected a finite angle, got {self.heading!r}")
        if not (math.isfinite(self.lateral_gain) and self.lateral_gain >= 0):
            raise ValueError(f"lateral_gain: expected a finite gain >= 0, got "
                             f"{self.lateral_gain!r}")
        if not math.isfinite(self.path_y):
            raise ValueError(f"path_y: expected a finite y, got {self.path_y!r}")
        if self.goal_x is not None and not math.isfinite(self.goal_x):
            raise ValueError(f"goal_x: expected a finite x or None, got {self.goal_x!r}")


__all__ = ["CommandSchedule", "FallCriteria", "Faults", "MAX_START_OFFSET", "Push", "RunSettings",
           "TerrainChange"]
