"""The closed-loop runner: MuJoCo Cassie + any controller of the protocol, one clock.

Why it is shaped this way (``../shared/design/CLOSED-LOOP.md``):
- One clock, simulated time. MuJoCo steps at 2 kHz; the controller is called when its
  next tick is due at its own ``rate_hz`` and its torque is held in between (zero-order
  hold). Slower parts inside a controller keep their own :class:`PlannerSchedule`; the
  runner passes them nothing but time, so ideal and real-time planner timing both work
  through it unchanged.
- The runner knows nothing of footholds, plans or gains. What the controller sees comes
  from a :class:`MeasurementSource` (ground truth here; an estimator or perception can be
  swapped in without touching the controller or the runner).
- A run ends with a reason, never an exception: pelvis low, tilted, a non-foot body on
  the terrain, a foot landing off every surface, a non-finite state or command, the
  controller's ``stop`` (or an exception it leaked), the goal line crossed (success), or
  the end of the time. Faults can be injected for tests: pushes, NaN measurements, NaN
  plant state, the footholds emptied mid-walk, terrain boxes that move (obstacles).
- A source that estimates or perceives may also ``observe(t, sim)`` after every plant
  step (the sensor stream: IMU and encoders at 2 kHz, camera frames) and ``report()`` what
  it did for the record's ``meta["source"]``.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Protocol

import numpy as np

from cfmpfc.control.protocol import Command, Measurement, WalkCommand
from cfmpfc.sim.mujoco_cassie import CassieSim
from cfmpfc.sim.record import Record, Touchdown, jsonable
from cfmpfc.sim.run_settings import (
    CommandSchedule,
    FallCriteria,
    Faults,
    Push,
    RunSettings,
    TerrainChange,
)
from cfmpfc.terrain.foothold import FootholdSet
from cfmpfc.transcription.reference import TerrainDistance

# how a run ends (Record.meta["reason"])
SUCCESS_REASONS = ("goal", "duration")
FALL_REASONS = ("pelvis_low", "tilted", "non_foot_contact", "foot_off_footholds",
                "non_finite_state", "non_finite_command", "controller_stop",
                "controller_error", "source_error", "timeout")


# --- measurement sources --------------------------------------------------------------------

class MeasurementSource(Protocol):
    """What a controller sees. ``reset`` once per run, ``measure`` every control tick."""

    def reset(self, sim: CassieSim, terrain) -> None: ...

    def measure(self, t: float, sim: CassieSim, command: WalkCommand) -> Measurement: ...


class GroundTruth:
    """The plant's exact state, the scene's footholds and its terrain distance query."""

    def reset(self, sim: CassieSim, terrain) -> None:
        self.footholds = terrain.footholds if terrain is not None else FootholdSet()
        self.terrain = TerrainDistance(terrain) if terrain is not None else None

    def measure(self, t: float, sim: CassieSim, command: WalkCommand) -> Measurement:
        q, v = sim.state()
        return Measurement(t, q, v, command, self.footholds, self.terrain,
                           sim.contact_forces(), "ground_truth")


# --- the runner ------------------------------------------------------------------------------

class _Surfaces:
    """Is a point on a terrain surface (a box top or the floor)? Is it in a foothold?"""

    def __init__(self, terrain, falls: FallCriteria):
        self.falls = falls
        self.floor = getattr(terrain, "floor_z", None)
        self.surfaces = terrain.surfaces
        self.footholds = terrain.footholds
        n = np.array([f.normal for f in self.surfaces])
        b = np.array([f.offset for f in self.surfaces])
        self._g, self._z0 = -n[:, :2] / n[:, 2:3], b / n[:, 2]
        self._heights = TerrainDistance(terrain)
        self._last = (np.full(2, np.inf), 0.0)

    def on_surface(self, p) -> bool:
        if self.floor is not None and abs(p[2] - self.floor) <= self.falls.surface_tol_z:
            return True
        near = self.surfaces.distances_xy(p[:2]) <= self.falls.surface_tol_xy
        plane = np.abs(self._z0 + self._g @ p[:2] - p[2]) <= self.falls.surface_tol_z
        return bool(np.any(near & plane))

    def in_foothold(self, p) -> bool:
        if not len(self.footholds):
            return False
        d = self.footholds.distances_xy(p[:2])
        k = int(np.argmin(d))
        return bool(d[k] <= self.falls.foothold_tol_xy
                    and abs(self.footholds[k].height_at(p[:2]) - p[2]) <= self.falls.surface_tol_z)

    def height_under(self, xy) -> float:
        """Terrain height under ``xy`` (re-queried after 1 cm of travel)."""
        at, h = self._last
        if abs(xy[0] - at[0]) + abs(xy[1] - at[1]) > 0.01:
            h = float(self._heights.height_under(np.array([[xy[0], xy[1], 0.0]]))[0])
            h = h if self.floor is None else max(h, self.floor)
            self._last = (np.array(xy[:2], float), h)
        return h


def initial_configuration(cassie, terrain) -> np.ndarray:
    """The nominal standing pose with the feet around ``terrain.start``."""
    q = cassie.nominal_configuration()
    if terrain is not None:
        q[:3] += np.asarray(terrain.start, float)
    return q


class ClosedLoop:
    """Build the plant for a terrain once; :meth:`run` a controller on it."""

    def __init__(self, terrain, settings: RunSettings | None = None, cassie=None,
                 source: MeasurementSource | None = None):
        self.terrain, self.settings = terrain, settings or RunSettings()
        s = self.settings
        self.sim = CassieSim(cassie, terrain, springs=s.springs, collisions=s.collisions,
                             motor_curve=s.motor_curve)
        self.cassie = self.sim.cassie
        self.source = source or GroundTruth()
        self._surfaces = _Surfaces(terrain, s.falls)
        goal = s.goal_x if s.goal_x is not None else getattr(terrain, "goal_x", None)
        self.goal_x = float(goal) if s.stop_at_goal and goal is not None else None
        self._moving = self._moving_boxes(s.faults.terrain_changes)

    def run(self, controller, q0=None, v0=None, progress: Callable[[float], Any] | None = None
            ) -> Record:
        """Run ``controller`` from ``q0`` (default: standing at the terrain's start)."""
        s, sim, cassie = self.settings, self.sim, self.cassie
        rate = float(getattr(controller, "rate_hz", 0.0))
        if not (math.isfinite(rate) and 0 < rate <= 1.0 / sim.timestep + 1e-9):
            raise ValueError(f"controller.rate_hz: expected 0 < rate <= "
                             f"{1 / sim.timestep:g} Hz, got {rate!r}")
        if q0 is None:
            q0 = initial_configuration(cassie, self.terrain)
            q0[:2] += s.start_offset
        sim.reset(q0, v0)
        self.source.reset(sim, self.terrain)
        log = _Log(cassie, s.record_debug)
        period, dt = 1.0 / rate, sim.timestep
        n_steps = int(round(s.duration / dt))
        u_hold = np.zeros(cassie.nu)
        next_tick, tick = 0.0, 0
        loaded = self._feet_loaded(*sim.terrain_contacts()[::2])
        end = ("timeout", "") if self.goal_x is not None else ("duration", "")
        check_every = max(1, int(round(1e-3 / dt)))    # posture / touchdowns at 1 kHz
        f = s.faults
        faulty = bool(f.pushes) or f.nan_state_at is not None or bool(self._moving)
        observe = getattr(self.source, "observe", None)
        wall0 = time.perf_counter()
        t_end = 0.0                 # the runner's clock (MuJoCo's resets if it diverges)
        for i in range(n_steps):
            t = i * dt
            if t >= next_tick - 1e-9:
                command = self._operator(t)
                meas = self._faulty(self.source.measure(t, sim, command), t)
                if tick == 0:
                    outcome = _guarded(controller.reset, t, meas)
                    if outcome is not None:
                        end = outcome
                        break
                t0 = time.perf_counter()
                try:
                    cmd = controller.step(t, meas)
                except Exception as exc:  # noqa: BLE001 - a run ends, it never raises
                    end = ("controller_error", f"{type(exc).__name__}: {exc}")
                    break
                compute = time.perf_counter() - t0
                ok = isinstance(cmd, Command) and np.shape(cmd.u) == (cassie.nu,) \
                    and np.all(np.isfinite(cmd.u))
                if ok:
                    u_hold = np.asarray(cmd.u, float)
                log.tick(t, sim, u_hold, command, cmd, compute,
                         controller.debug() if s.record_debug and hasattr(controller, "debug")
                         else None)
                if not ok:
                    end = ("non_finite_command", f"controller returned u = {getattr(cmd, 'u', cmd)!r}")
                    break
                if cmd.stop:
                    end = ("controller_stop", cmd.detail or cmd.status)
                    break
                tick += 1
                next_tick = tick * period
                if progress is not None and tick % max(1, int(rate / 10)) == 0:
                    progress(t)
            if faulty:
                self._apply_faults(t)
                if not sim.state_is_finite():  # caught before MuJoCo resets (and logs) it
                    end = ("non_finite_state", f"at t = {t:.4f} s")
                    break
            sim.advance(u_hold)        # checked when the controller handed it in
            if log.wants_applied:
                log.applied(sim.last_applied)
            t_end = t + dt
            if observe is not None:
                try:
                    observe(t_end, sim)
                except Exception as exc:  # noqa: BLE001 - a run ends, it never raises
                    end = ("source_error", f"{type(exc).__name__}: {exc}")
                    break
            outcome = self._check(sim, t + dt, loaded, log, slow=(i + 1) % check_every == 0)
            if outcome is not None:
                end = outcome
                break
        wall = time.perf_counter() - wall0
        if faulty:
            sim.set_external_force((0.0, 0.0, 0.0))
        if progress is not None:
            progress(t_end)
        reason, detail = end
        meta = {"success": reason in SUCCESS_REASONS, "reason": reason, "detail": detail,
                "sim_s": t_end, "wall_s": wall, "rate_hz": rate,
                "controller": type(controller).__name__, "timestep": dt,
                "goal_x": self.goal_x, "joint_names": list(cassie.joint_names),
                "motor_names": list(cassie.motor_names), "springs": s.springs,
                "terrain": jsonable(self.terrain.to_dict()) if hasattr(self.terrain, "to_dict")
                else None,
                "footholds": jsonable(self.terrain.footholds.to_list())}
        if hasattr(self.source, "report"):
            meta["source"] = jsonable(self.source.report())
        return log.record(meta, sim)

    # --- helpers ----------------------------------------------------------------------------
    def _operator(self, t: float) -> WalkCommand:
        """The scheduled command; with ``heading_gain`` the operator also steers the yaw
        rate in proportion to the heading error (thesis 5.3.1), with ``lateral_gain`` the
        lateral velocity in proportion to the pelvis's offset from the line y = ``path_y``
        (as a joystick user keeps a robot on a beam: the gait's lateral position is
        otherwise neutral, every disturbance shifts it for good)."""
        s = self.settings
        command = s.commands(t)
        if s.heading_gain <= 0 and s.lateral_gain <= 0:
            return command
        w, x, y, z = self.sim.data.qpos[3:7]
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        if s.heading_gain > 0:
            error = math.remainder(s.heading - yaw, 2 * math.pi)
            command = WalkCommand(command.v_des, command.yaw_rate + s.heading_gain * error)
        if s.lateral_gain > 0:           # world y error, into the pelvis-yaw frame
            dv = s.lateral_gain * (s.path_y - float(self.sim.data.qpos[1]))
            vx, vy = command.v_des
            command = WalkCommand((vx + math.sin(yaw) * dv, vy + math.cos(yaw) * dv),
                                  command.yaw_rate)
        return command

    def _faulty(self, meas: Measurement, t: float) -> Measurement:
        f = self.settings.faults
        if f.nan_measurement_at is not None and t >= f.nan_measurement_at:
            meas = replace(meas, q=np.full_like(meas.q, np.nan), v=np.full_like(meas.v, np.nan))
        if f.empty_footholds_at is not None and t >= f.empty_footholds_at:
            meas = replace(meas, footholds=FootholdSet())
        return meas

    def _apply_faults(self, t: float) -> None:
        f, sim = self.settings.faults, self.sim
        force = np.zeros(3)
        for p in f.pushes:
            if p.t <= t < p.t + p.duration - 1e-12:
                force += np.asarray(p.impulse) / p.duration
        sim.set_external_force(force)
        if f.nan_state_at is not None and t >= f.nan_state_at:
            sim.data.qvel[0] = np.nan
        for geom, start, changes in self._moving:
            pos = start
            for c in changes:
                if t < c.t:
                    break
                pos = pos + min(1.0, (t - c.t) / c.duration) * (np.asarray(c.to) - pos)
            sim.model.geom_pos[geom] = pos

    def _moving_boxes(self, changes) -> list:
        """(geom id, start centre, changes in time order) per terrain box that moves."""
        out = []
        boxes = getattr(self.terrain, "boxes", ())
        for k in sorted({c.box for c in changes}):
            if k >= len(boxes):
                raise ValueError(f"terrain_changes: box {k} is not in the terrain's "
                                 f"{len(boxes)} boxes")
            try:
                geom = self.sim.model.geom(f"terrain_box_{k}").id
            except KeyError:
                raise ValueError(f"terrain_changes: box {k} is flush with the ground plane "
                                 f"(no geometry of its own to move)") from None
            mine = sorted((c for c in changes if c.box == k), key=lambda c: c.t)
            out.append((geom, np.array(self.sim.model.geom_pos[geom], float), mine))
        return out

    def _feet_loaded(self, geoms, forces) -> list:
        """Per foot: True (loaded), a time (unloading since then), False (in the air)."""
        foot = self.sim.foot_of_geom[geoms]
        return [bool(forces[foot == k].sum() > self.settings.falls.touchdown_force)
                for k in range(2)]

    def _check(self, sim: CassieSim, t: float, loaded: list, log, slow: bool) -> tuple | None:
        """Every step: finite state (MuJoCo's divergence flags, see
        :meth:`CassieSim.diverged`), non-foot contacts; every ``slow`` step: posture,
        touchdowns and the goal."""
        falls = self.settings.falls
        if sim.diverged():
            return "non_finite_state", f"at t = {t:.4f} s"
        if falls.non_foot_contact and sim.data.ncon:
            body = sim.non_foot_terrain_contact()
            if body is not None:
                return "non_foot_contact", f"{body} touches the terrain at t = {t:.3f} s"
        if not slow:
            return None
        qpos = sim.data.qpos
        ground = self._surfaces.height_under(qpos[:2])
        if qpos[2] - ground < falls.min_pelvis_height:
            return "pelvis_low", f"pelvis {qpos[2] - ground:.3f} m over the terrain at t = {t:.3f} s"
        x, y = qpos[4], qpos[5]                  # MuJoCo quaternion w, x, y, z
        tilt = math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y))))
        if tilt > falls.max_tilt:
            return "tilted", f"pelvis tilted {math.degrees(tilt):.0f} deg at t = {t:.3f} s"
        totals = sim.foot_loads()
        for k, side in enumerate(("left", "right")):
            total = totals[k]
            if loaded[k] is True and total < falls.liftoff_force:
                loaded[k] = t                        # unloading since t: lifting off?
            elif isinstance(loaded[k], float) and total > falls.liftoff_force:
                loaded[k] = True                     # a bounce, not a swing
            if isinstance(loaded[k], float) and t - loaded[k] >= falls.min_swing_s:
                loaded[k] = False                    # lifted off
            if loaded[k] is False and total > falls.touchdown_force:
                loaded[k] = True
                geoms, points, forces = sim.terrain_contacts()
                mine = (sim.foot_of_geom[geoms] == k) & (forces > 1.0)
                w_ = forces[mine] / forces[mine].sum()
                point = w_ @ points[mine]
                on_surface = any(self._surfaces.on_surface(p) for p in points[mine])
                q, _ = sim.state()
                toe_heel = self.cassie.contact_positions(q)[2 * k:2 * k + 2]
                centre = toe_heel.mean(0)
                log.touchdowns.append(Touchdown(t, side, point.tolist(), centre.tolist(),
                                                on_surface, self._surfaces.in_foothold(centre)))
                if not on_surface:
                    return "foot_off_footholds", (f"{side} foot landed at "
                                                  f"{np.round(point, 3).tolist()} off every "
                                                  f"surface at t = {t:.3f} s")
        if self.goal_x is not None and qpos[0] >= self.goal_x:
            return "goal", f"crossed x = {self.goal_x:.2f} m at t = {t:.3f} s"
        return None


def _guarded(fn, *args) -> tuple | None:
    try:
        fn(*args)
    except Exception as exc:  # noqa: BLE001 - a run ends, it never raises
        return "controller_error", f"reset: {type(exc).__name__}: {exc}"
    return None


class _Log:
    """Per-tick lists that become a :class:`Record`."""

    def __init__(self, cassie, keep_debug: bool):
        self.cassie, self.keep_debug = cassie, keep_debug
        self.rows: dict[str, list] = {k: [] for k in ("t", "q", "v", "u", "u_applied",
                                                      "contact_forces", "command",
                                                      "status_index", "fallback",
                                                      "compute_s")}
        self.statuses: list[str] = []
        self.timings: dict[str, list] = {}
        self.debug: list = []
        self.touchdowns: list = []
        self.wants_applied = False      # a tick's applied torque comes from its first step

    def tick(self, t, sim, u, command, cmd, compute, debug) -> None:
        r = self.rows
        q, v = sim.state(copy=False)    # finite: the runner checked it after the last step
        status = getattr(cmd, "status", "invalid")
        if status not in self.statuses:
            self.statuses.append(status)
        n = len(r["t"])
        for key, value in (getattr(cmd, "timings", None) or {}).items():
            col = self.timings.setdefault(key, [math.nan] * n)
            col.append(float(value))
        for col in self.timings.values():
            if len(col) == n:
                col.append(math.nan)
        r["t"].append(t)
        r["q"].append(q)
        r["v"].append(v)
        r["u"].append(u.copy())
        self.wants_applied = True       # (applied at this tick's joint speeds, see applied)
        r["contact_forces"].append(sim.contact_forces(copy=False))
        r["command"].append([*command.v_des, command.yaw_rate])
        r["status_index"].append(self.statuses.index(status))
        r["fallback"].append(bool(getattr(cmd, "fallback", True)))
        r["compute_s"].append(compute)
        if debug:
            # kept by reference and made JSON-able after the run: a controller's debug()
            # must hand out values it does not change later (copies of its arrays)
            self.debug.append({"t": t, **debug})

    def applied(self, u_applied: np.ndarray) -> None:
        """The motor torques of the tick's first plant step (the state it was computed on)."""
        self.rows["u_applied"].append(u_applied)
        self.wants_applied = False

    def record(self, meta: dict, sim=None) -> Record:
        r, c = self.rows, self.cassie
        if self.wants_applied:          # the run ended before the last tick's step
            self.applied(sim.applied_torque(r["u"][-1]))
        shapes = {"q": (0, c.nq), "v": (0, c.nv), "u": (0, c.nu), "u_applied": (0, c.nu),
                  "contact_forces": (0, 4, 3), "command": (0, 3)}
        arrays = {k: (np.array(vals, float) if vals else np.zeros(shapes.get(k, (0,))))
                  for k, vals in r.items() if k not in ("status_index", "fallback")}
        arrays["status_index"] = np.array(r["status_index"], int)
        arrays["fallback"] = np.array(r["fallback"], bool)
        return Record(**arrays, statuses=self.statuses,
                      timings={k: np.array(v, float) for k, v in self.timings.items()},
                      debug=[jsonable(e) for e in self.debug], touchdowns=self.touchdowns,
                      meta=meta)


def run_closed_loop(controller, terrain, settings: RunSettings | None = None, q0=None,
                    v0=None, source: MeasurementSource | None = None, progress=None) -> Record:
    """One run: build the plant for ``terrain`` and run ``controller`` on it."""
    return ClosedLoop(terrain, settings, source=source).run(controller, q0, v0, progress)


__all__ = ["ClosedLoop", "CommandSchedule", "FALL_REASONS", "Faults", "FallCriteria",
           "GroundTruth", "MeasurementSource", "Push", "RunSettings", "SUCCESS_REASONS",
           "TerrainChange", "initial_configuration", "run_closed_loop"]
