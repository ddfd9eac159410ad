"""Contact detection per foot point: thresholds with hysteresis and persistence.

Two sources, as in simulation and on the robot:

- ``force``: the normal (world z) ground force on each toe/heel point, as the simulator
  reports it. Double stance loads each point with 65-100 N, single stance twice that.
- ``spring``: the leg load seen by Cassie's leaf springs, ``k_knee |q_knee_spring| +
  k_heel |q_heel_spring|`` [N m] per leg (about 100 N m in double stance, 200 in single
  stance, near zero in swing); both points of a loaded foot are in contact.

A point switches on after ``on_cycles`` consecutive samples above ``on`` and off after
``off_cycles`` samples below ``off``. The persistence rejects the short spikes an impact
gives (a swing foot grazing the ground, springs rung by the other foot's touchdown: the
false positives of thesis section 7.2.2); longer false positives are the estimator's job
(contact-velocity check and innovation gate). Non-finite inputs hold the last flags and
say so.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SOURCES = ("force", "spring")
POINTS = ("left_toe", "left_heel", "right_toe", "right_heel")


@dataclass(frozen=True)
class ContactSettings:
    """Detector thresholds; ``on`` and ``off`` in N (force) or N m (spring)."""

    source: str = "force"
    on: float | None = None            # None: 40 N (force) / 50 N m (spring)
    off: float | None = None           # None: 20 N (force) / 30 N m (spring)
    on_cycles: int = 6                 # 3 ms at 2 kHz
    off_cycles: int = 2                # 1 ms at 2 kHz

    def __post_init__(self):
        if self.source not in SOURCES:
            raise ValueError(f"ContactSettings.source: expected one of {SOURCES}, got "
                             f"{self.source!r}")
        for name in ("on_cycles", "off_cycles"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"ContactSettings.{name}: expected an int >= 1, got {value!r}")
        on, off = self.thresholds
        if not (math.isfinite(on) and math.isfinite(off) and 0 <= off <= on):
            raise ValueError(f"ContactSettings.on/off: expected 0 <= off <= on, got on={on!r}, "
                             f"off={off!r}")

    @property
    def thresholds(self) -> tuple[float, float]:
        default = (40.0, 20.0) if self.source == "force" else (50.0, 30.0)
        return (default[0] if self.on is None else float(self.on),
                default[1] if self.off is None else float(self.off))


@dataclass(frozen=True)
class ContactReading:
    flags: np.ndarray        # (4,) bool, POINTS order
    load: np.ndarray         # (4,) the thresholded signal
    valid: bool              # False: input non-finite, flags held


class ContactDetector:
    """Debounced contact flags of the four foot points (``POINTS`` order)."""

    def __init__(self, settings: ContactSettings | None = None,
                 spring_stiffness=(1500.0, 1250.0)):
        self.settings = settings or ContactSettings()
        self.k_knee, self.k_heel = (float(k) for k in spring_stiffness)
        self.reset()

    def reset(self, flags=None) -> None:
        self.flags = np.zeros(4, bool) if flags is None else np.array(flags, bool).reshape(4)
        self._count = [0] * 4

    def load(self, forces=None, springs=None) -> np.ndarray:
        """The signal per point: normal forces ((4, 3) world forces) or spring load
        (``springs`` = [left knee, left heel, right knee, right heel] spring angles)."""
        if self.settings.source == "force":
            if forces is None:
                return np.full(4, np.nan)
            f = np.asarray(forces, float)
            return f.reshape(4, 3)[:, 2] if f.size == 12 else np.full(4, np.nan)
        if springs is None:
            return np.full(4, np.nan)
        s = np.asarray(springs, float).reshape(-1)
        if s.size != 4:
            return np.full(4, np.nan)
        legs = self.k_knee * np.abs(s[[0, 2]]) + self.k_heel * np.abs(s[[1, 3]])
        return np.repeat(legs, 2)

    def update(self, forces=None, springs=None) -> ContactReading:
        load = self.load(forces, springs)
        if not math.isfinite(load.sum()):
            self._count = [0] * 4
            return ContactReading(self.flags.copy(), load, False)
        on, off = self.settings.thresholds
        s, flags, count = self.settings, self.flags.tolist(), self._count
        for i, value in enumerate(load.tolist()):
            # count consecutive samples that argue for a switch; reset when they stop
            if (value < off) if flags[i] else (value > on):
                count[i] += 1
                if count[i] >= (s.off_cycles if flags[i] else s.on_cycles):
                    flags[i], count[i] = not flags[i], 0
            else:
                count[i] = 0
        self.flags = np.array(flags, bool)
        return ContactReading(self.flags.copy(), load, True)


__all__ = ["ContactDetector", "ContactReading", "ContactSettings", "POINTS", "SOURCES"]
