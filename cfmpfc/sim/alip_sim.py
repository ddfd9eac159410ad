"""Reduced-order closed loop: a hybrid ALIP walking on a terrain under an MPFC controller.

Single stance integrates the ALIP exactly (closed form) with the planned ankle torque;
the controller re-solves at ``control_rate``; touchdown happens at the planned time at
the planned footstep (plus optional tracking error), followed by the double-stance reset
map. A step fails when the foot lands outside every surface (shrunk by the foot's size)
or the state leaves physical limits; a run succeeds when the CoM crosses the goal line.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from cfmpfc.control.mpfc import MpfcController, MpfcStatus
from cfmpfc.models.alip import Stance, gait_reference, nominal_step
from cfmpfc.terrain import Terrain


@dataclass(frozen=True)
class AlipSimSettings:
    control_rate: float = 100.0        # Hz
    t_max: float = 20.0                # s of simulated time
    v_des: tuple = (0.4, 0.0)          # m/s
    foot_margin: float = 0.0           # how far inside a surface the foot centre must land (m)
    footstep_noise: float = 0.0        # std of the touchdown tracking error (m)
    state_noise: float = 0.0           # std of the ALIP state measurement noise (scaled per entry)
    com_limit: float = 0.6             # |CoM - stance foot| beyond this is a fall (m)
    speed_limit: float = 4.0           # CoM speed beyond this is a fall (m/s)

    def __post_init__(self):
        for name in ("control_rate", "t_max", "com_limit", "speed_limit"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be positive, got {getattr(self, name)}")
        for name in ("foot_margin", "footstep_noise", "state_noise"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: must be non-negative, got {getattr(self, name)}")
        if len(self.v_des) != 2 or not np.all(np.isfinite(self.v_des)):
            raise ValueError(f"v_des: expected 2 finite numbers, got {self.v_des!r}")


@dataclass
class AlipRun:
    """What happened in one closed-loop run."""

    success: bool
    reason: str
    steps: int
    sim_time: float
    wall_time: float
    footsteps: list = field(default_factory=list)      # world positions of touchdowns
    com_path: list = field(default_factory=list)       # world CoM xy at every tick
    solve_times: list = field(default_factory=list)    # seconds per solve
    statuses: dict = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / max(self.wall_time, 1e-12)


def simulate(terrain: Terrain, controller: MpfcController, settings: AlipSimSettings = AlipSimSettings(),
             rng: np.random.Generator | None = None, progress=None) -> AlipRun:
    """Walk ``terrain`` from its start to its goal line; never raises on a fall."""
    rng = rng if rng is not None else np.random.default_rng(0)
    s = controller.settings.mpfc
    model, A_r, B_r = controller.problem.model, controller.problem.A_r, controller.problem.B_r
    dt = 1.0 / settings.control_rate
    Ad_dt, Bd_dt = model.Ad(dt), model.Bd(dt)
    v_des = np.asarray(settings.v_des, float)
    noise_scale = np.array([0.01, 0.01, 1.0, 1.0])

    # start on the stepping-in-place orbit: left stance, right foot a step width to the right
    stance = Stance.LEFT
    p = terrain.start + np.array([0.0, s.step_width / 2, 0.0])
    A_s, B_s = controller.problem.A_s2s, controller.problem.B_s2s
    x_end = gait_reference(A_s, B_s, nominal_step([0, 0], s.t_s2s, s.step_width, stance),
                           nominal_step([0, 0], s.t_s2s, s.step_width, stance.other))
    x = model.Ad(-s.t_ss) @ x_end  # the state at the start of single stance on that orbit
    controller.reset(stance, p)
    t_touch, t = s.t_ds, 0.0  # time since touchdown (double stance already done)
    run = AlipRun(False, "timeout", 0, 0.0, 0.0, [p.copy()])
    wall = time.perf_counter()
    while t < settings.t_max:
        x_meas = x + (rng.normal(size=4) * noise_scale * settings.state_noise if settings.state_noise else 0.0)
        out = controller.step(t_touch, x_meas, v_des)
        if out.status is MpfcStatus.SOLVED:
            run.solve_times.append(out.solve_time)
        u = float(np.clip(out.ankle_torque, -s.u_max, s.u_max))
        h = min(dt, max(out.t_remaining, 0.0))
        if h == dt:  # the usual tick: reuse the exact single-stance map
            x = Ad_dt @ x + Bd_dt * u
        else:
            x = model.Ad(h) @ x + model.Bd(h) * u
        t += h
        t_touch += h
        run.com_path.append((p[:2] + x[:2]).tolist())
        if out.t_remaining <= dt:  # touchdown at the planned time
            target = np.asarray(out.next_footstep, float).copy()
            if settings.footstep_noise:
                target[:2] += rng.normal(size=2) * settings.footstep_noise
            idx = _landing_surface(terrain, target, settings.foot_margin)
            run.steps += 1
            if idx < 0:
                run.reason = f"stepped off the terrain at {np.round(target, 3).tolist()}"
                break
            target[2] = terrain.surfaces[idx].height_at(target[:2])
            x = A_r @ x + B_r @ (target - p)
            p = target
            run.footsteps.append(p.copy())
            controller.touchdown(p)
            t += s.t_ds
            t_touch = s.t_ds
        if np.any(np.abs(x[:2]) > settings.com_limit) or \
                np.hypot(x[3], x[2]) / (s.mass * s.height) > settings.speed_limit:
            run.reason = "fell: ALIP state left physical limits"
            break
        if p[0] + x[0] >= terrain.goal_x:
            run.success, run.reason = True, "reached the goal"
            break
        if progress is not None:
            progress(t)
    run.sim_time = t
    run.wall_time = time.perf_counter() - wall
    run.statuses = dict(controller.stats["statuses"])
    return run


def _landing_surface(terrain: Terrain, p: np.ndarray, margin: float) -> int:
    """Index of the highest surface whose (shrunk) polygon holds the foot, or -1."""
    best, best_z = -1, -np.inf
    for i, face in enumerate(terrain.surfaces):
        if face.contains_xy(p[:2], margin):
            z = float(face.height_at(p[:2]))
            if z > best_z:
                best, best_z = i, z
    return best
