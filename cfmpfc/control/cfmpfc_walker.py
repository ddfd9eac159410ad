"""CF-MPFC as a controller of the protocol: planner on a schedule, PD + feedforward at 2 kHz.

Every 2 kHz cycle (``rate_hz``) ``step(t, measurement)``:

1. when the planner is due (:class:`~cfmpfc.control.protocol.PlannerSchedule`), runs one
   CF-MPFC tick on the measured state, the measured footholds (eroded for the blade foot:
   :func:`foot_centre_footholds`) and the measurement's terrain query (grown for the
   sole spheres and the trailing tarsus: :func:`grown_clearance_query`), with
   ``iterations`` real-time SQP iterations (default 1) from the shifted previous plan
   (CfMpfc's own warm start), and hands the plan to the schedule with its measured
   compute time: ``ideal`` puts it in force at once (the simulation waits for the
   solve), ``realtime`` after that much simulated time, the tracker following the
   previous plan meanwhile. The cold start (CfMpfc's 6 iterations) is solved before
   walking begins (at the end of the start sway, below), and is in force at once in
   both modes;
2. tracks the plan in force with :class:`~cfmpfc.control.tracking.PdFeedforward` (8.30).

Springs. The plan is for the fixed-spring model (sec. 8.3). A fixed-spring plant's state
is used as it is. For the spring plant the planner gets the equivalent fixed-spring state
(:class:`~cfmpfc.models.cassie.SpringMap`: same pelvis, same toe and heel points, rods
closed), while the PD acts on the plant's motor angles (collocated: feeding back the
load-side angle through an undamped leaf spring excites its ~12 Hz mode) plus the offset
to the equivalent angles, low-passed at ``deflection_hz`` (below that mode), so the
springs' static deflection does not bias the tracking; the knee motors also damp the
knee springs (``TrackingGains.kd_knee_spring``).

Gait initiation. Walking from rest with the CoM between the feet, the first single stance
starts 10 cm off its stance foot with no velocity: the robot falls toward the swing side
and the whole gait walks on to that side (measured: 20 cm, then 5 cm right of a beam's
axis). So for ``start_sway_s`` after ``reset`` the standing balance
(:class:`~cfmpfc.control.standing.StandingController`) sways the CoM in double stance onto
the stepping-in-place orbit's state at the first lift-off (`alip.orbit_start`), a cubic in
time, as `MpfcWalker` does; then the cold start is solved on the measured state and
walking begins.

Walking time is the planner's gait clock: zero when walking begins (at ``reset`` without
a sway). The operator's ``v_des``
becomes the planner's walking velocity each tick (forward/lateral; CF-MPFC has no yaw).

Faults never raise. A planner tick that fails, raises, returns a non-finite plan or one
that cannot be interpolated keeps the plan in force (time-indexed, so it is followed on as
shifted) and says so in the status; so do an empty or useless foothold set. A state far
from the plan (a push) is reported (``far_from_plan``) and planned from as it is. When
the plan in force runs out, its last knot is held (``plan_expired``) and after
``max_expired_s`` the controller stops. A non-finite measurement gives the last torque,
decayed, and a stop after ``max_bad_s``.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from cfmpfc.control.protocol import TIMING_MODES, Command, Measurement, PlannerSchedule
from cfmpfc.control.tracking import PdFeedforward, PlanSpline, TrackingGains
from cfmpfc.models.alip import orbit_start, sway


@dataclass(frozen=True)
class CfmpfcWalkerSettings:
    """``planner_hz``: planner ticks per second of simulated time (None: as fast as it
    solves, realtime only); ``iterations``: SQP iterations per tick; ``far_rad``: motor
    tracking error [rad] reported as far from the plan."""

    planner_hz: float | None = 20.0
    timing: str = "ideal"
    iterations: int = 1
    rate_hz: float = 2000.0
    gains: TrackingGains = field(default_factory=TrackingGains)
    far_rad: float = 0.35
    deflection_hz: float = 4.0
    foot_margin_x: float = 0.08             # erosion in x of a side facing a riser [m]
    foot_margin_open: float = 0.05          # ... of any other side (toe point on the edge)
    roomy_margin: tuple = (0.19, 0.25)      # ... facing a riser ahead / behind, on a tread
    roomy_depth: float = 0.30               # ... that keeps this much depth under them
    roomy_back_per_rise: float = 1.0        # ... behind: at least this times the riser
    foot_margin_stair: float = 0.12         # ... facing a stair's riser behind (shallow tread)
    swing_margin: float = 0.03
    swing_margin_behind: float = 0.0        # growth past every far face in x [m]
    swing_margin_drop: float = 0.12         # ... and more past one with a drop >= 10 cm
    swing_margin_tread: float = 0.05        # ... at most this onto a stair tread
    swing_midpoint: float = 1000.0          # the planner's CostWeights.swing_midpoint (0: off)
    swing_midpoint_rise: float = 0.10       # ... on a terrain whose surfaces differ this much
    swing_shank: float = 0.0                # the planner's CostWeights.swing_shank (0: off;
                                            # stairs 3 of 12 starts at 4000, 1 of 12 without)
    start_sway_s: float = 0.4               # gait initiation sway before walking [s]
    max_expired_s: float = 0.2
    max_bad_s: float = 0.02
    decay_s: float = 0.05

    def __post_init__(self):
        if self.timing not in TIMING_MODES:
            raise ValueError(f"CfmpfcWalkerSettings.timing: expected one of {TIMING_MODES}, "
                             f"got {self.timing!r}")
        hz = self.planner_hz
        if hz is not None and not (isinstance(hz, (int, float)) and math.isfinite(hz) and hz > 0):
            raise ValueError(f"CfmpfcWalkerSettings.planner_hz: expected > 0 or None, got {hz!r}")
        if hz is None and self.timing == "ideal":
            raise ValueError("CfmpfcWalkerSettings.planner_hz: None needs timing='realtime'")
        if not (isinstance(self.iterations, int) and 1 <= self.iterations <= 20):
            raise ValueError(f"CfmpfcWalkerSettings.iterations: expected an int in [1, 20], "
                             f"got {self.iterations!r}")
        for name in ("rate_hz", "far_rad", "deflection_hz", "max_expired_s", "max_bad_s",
                     "decay_s", "foot_margin_x", "foot_margin_open", "foot_margin_stair",
                     "roomy_depth",
                     "roomy_back_per_rise",
                     "swing_margin", "swing_margin_drop", "swing_margin_tread",
                     "swing_margin_behind", "start_sway_s", "swing_midpoint",
                     "swing_midpoint_rise", "swing_shank"):
            zero_ok = "margin" in name or name in ("roomy_back_per_rise", "start_sway_s",
                                                   "swing_midpoint", "swing_midpoint_rise",
                                                   "swing_shank")
            x, low = getattr(self, name), 0.0 if zero_ok else 1e-12
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x >= low):
                raise ValueError(f"CfmpfcWalkerSettings.{name}: expected "
                                 f"{'>= 0' if low == 0 else '> 0'}, got {x!r}")
        rm = self.roomy_margin
        if not (isinstance(rm, tuple) and len(rm) == 2
                and all(isinstance(x, (int, float)) and math.isfinite(x) and x >= 0 for x in rm)):
            raise ValueError(f"CfmpfcWalkerSettings.roomy_margin: expected (front, back) >= 0, "
                             f"got {rm!r}")
        if hz is not None and hz > self.rate_hz:
            raise ValueError("CfmpfcWalkerSettings.planner_hz: must not exceed rate_hz")
        if not isinstance(self.gains, TrackingGains):
            raise ValueError("CfmpfcWalkerSettings.gains: expected TrackingGains")


@dataclass
class PlanInForce:
    """What the schedule carries from a planner tick to the tracker."""

    spline: PlanSpline
    plan: object               # CascadedPlan
    t_plan: float              # walking time of its first knot
    solve_s: float
    status: str


def midpoint_weight(terrain, settings: CfmpfcWalkerSettings) -> float:
    """The between-knot swing clearance weight the walker's planner gets on ``terrain``:
    ``settings.swing_midpoint`` where the terrain's surfaces differ in height by
    ``swing_midpoint_rise`` or more (a face for the chord between two knots to cut
    through), else 0. Not in the thesis's cost (8.15). Measured (closed loop, HPIPM,
    ideal timing, with the 19 / 25 cm riser erosions): at 1000 the blocks course was
    crossed from 7 of 12 starts 3 mm apart against 5 of 12 without it and `bench heights`
    crossed the 30 cm block, which it does not without; the ten stone fields (13-14 cm of
    height range) gave 30 of 30 either way; on the flat 23 cm beam it put a touchdown
    2.3 cm outside its eroded foothold (0.7 cm from the beam's edge), hence the rise."""
    if not settings.swing_midpoint:
        return 0.0
    tops = [b.top for b in terrain.boxes]
    rise = max(tops) - min(tops)
    return float(settings.swing_midpoint) if rise >= settings.swing_midpoint_rise - 1e-9 else 0.0


def walker_settings(swing_midpoint: float | None = None, backend: str = "hpipm",
                    **kw) -> CfmpfcWalkerSettings:
    """Walker settings with the between-knot clearance as a command line gives it: None
    keeps the default (`midpoint_weight`; 0 for backend "c", the committed C package's
    problem), a weight applies on every terrain."""
    if swing_midpoint is not None:
        kw.update(swing_midpoint=swing_midpoint, swing_midpoint_rise=0.0)
    elif backend == "c":
        kw["swing_midpoint"] = 0.0
    return CfmpfcWalkerSettings(**kw)


def planner_nlp(model, terrain, settings: CfmpfcWalkerSettings, cascaded=None):
    """The planner's problem for ``terrain``: ``cascaded`` (None: the defaults) with the
    walker's between-knot swing clearance (`midpoint_weight`) and tarsus clearance
    (``swing_shank``)."""
    from cfmpfc.transcription.cascaded import CascadedNlp, with_cost_weights
    w = {"swing_midpoint": midpoint_weight(terrain, settings), "swing_shank": settings.swing_shank}
    w = {k: v for k, v in w.items() if v}
    if w:
        cascaded = with_cost_weights(cascaded, **w)
    return CascadedNlp(model, terrain, cascaded)


def foot_centre_footholds(footholds, riser: float, open_: float | None = None,
                          roomy=None, roomy_depth: float = 0.3, back_per_rise: float = 0.0,
                          stair: float = 0.0):
    """The footholds eroded along x for the foot's centre (``walking.heading_footholds``
    in the world frame): the planner constrains the toe-heel midpoint, and a blade foot
    walking forward reaches half its length ahead of and behind it. A side facing a
    higher foothold (a riser) is eroded by ``riser``, so the toe (or the heel, stepping
    down) does not hit the face; any other side by ``open_`` (default ``riser``), so the
    toe and heel points stay on the surface the plan puts its contact forces on.
    ``roomy = (front, back)`` are the riser erosions preferred on a tread that keeps
    ``roomy_depth`` under them (a block, not a stepping stone): before a riser the foot
    leaves the next swing room to rise (with 8 cm the toe of the foot before the 30 cm
    block stood 3 cm from its face, and the swing toe met it; 12 cm met it too), below
    one the heel, 9 cm behind the centre, and the tarsus sloping up and back from it keep
    clear of the face (with 8 and 14 cm the stance tarsus met the 20 cm block's face after
    the step down). The defaults, 19 and 25 cm, crossed the blocks course from 5 of 12
    starts 3 mm apart, where 14 and 20 cm crossed it from 1 (most falls: the swing toe
    into the 30 cm block's face). Below a riser taller than ``roomy[1] / back_per_rise`` the back keeps
    ``back_per_rise`` times its height: the leg stepping down trails its tarsus up and back
    from the heel (with 20 cm the swing tarsus met the 30 cm block's edge as the foot
    dropped past it; 30 cm, the riser's height, crosses it). On a stair tread too shallow
    for those, the back keeps at least ``stair`` from a riser that begins right behind it
    (27 x 15 cm stairs, going down: with 8 cm the heel landed 3 cm from the landing's
    edge and the swing tarsus met that edge). Footholds shorter than the
    erosion vanish. Anything that is not a set
    of footholds passes through unchanged (the planner reports it)."""
    from cfmpfc.control.walking import heading_footholds
    from cfmpfc.terrain import ConvexFoothold
    try:
        items = list(footholds)
    except TypeError:
        return footholds
    if not items or not all(isinstance(f, ConvexFoothold) for f in items):
        return footholds
    o = riser if open_ is None else open_
    pref = None if roomy is None else (tuple(roomy), (o, o), (o, o))
    return heading_footholds(items, np.eye(3), riser=(riser, riser), open_=(o, o), roomy=pref,
                             min_depth=roomy_depth, back_per_rise=back_per_rise,
                             stair_back=stair)


def grown_clearance_query(terrain, margin: float, behind: float = 0.0,
                          behind_drop: float = 0.0, drop: float = 0.1,
                          behind_tread: float | None = None, tread: float = 0.35):
    """A box terrain query whose boxes are ``margin`` wider on every side, ``behind`` more
    on their far side in x, and ``behind_drop`` more again where the surface beyond that
    side is at least ``drop`` lower (a step down); never higher. The swing-clearance cost
    (8.16) measures the toe and heel *points* only: their sole spheres reach ``margin``
    beyond them, and a foot stepping down past a box's far edge trails its tarsus behind
    and above it (the tarsus capsule reaches ~10 cm behind the heel point at that edge's
    height), so the foot must be that much past the edge before it drops below the box's
    top. Only there (the walker's defaults: 0 and 12 cm): 12 cm past every far face fell
    on stone field 0 at 2.2 s; 7 cm past every one (the earlier default) and 5 more past
    a drop fell on field 1 and stubbed the toe on the 30 cm block, where the defaults
    cross field 1 and climb that block. Over a surface nothing changes. Queries without
    box arrays pass through unchanged. (Inflating the distance everywhere instead, corners
    rounded, was tried: the trailing foot then catches the 20 cm block's edge.)
    Where the lower surface begins at the face and ends within ``tread`` of it (a stair
    tread), the growth past the drop is at most ``behind_tread``: the tread's footholds
    put the heel 7 cm past the edge (27 x 15 cm stairs), and growing it 12 cm asked the
    landing swing for a heel there that it could not have; the plans then came down
    early and the swing tarsus met the edge (0 cm fell the same way, 5 cm crossed). The
    elevation-map SDF's own ``grown`` has no such cap."""
    import copy
    if hasattr(terrain, "grown"):     # a query that grows itself (the elevation-map SDF)
        return terrain.grown(margin, behind, behind_drop, drop)
    half = getattr(terrain, "half", None)
    if half is None or (margin <= 0 and behind <= 0 and behind_drop <= 0):
        return terrain
    out = copy.copy(terrain)
    out.half = np.array(half, float)
    out.center = np.array(terrain.center, float)
    out.half[:, :2] += margin
    c, sn = np.asarray(terrain.cos, float), np.asarray(terrain.sin, float)
    grow = np.full(len(out.half), float(behind))
    if behind_drop > 0:
        hx = np.asarray(half, float)[:, 0]

        def height_at(r):             # the surface r from each box's centre along its x axis
            return terrain.height_under(np.column_stack(
                [terrain.center[:, 0] + c * r, terrain.center[:, 1] + sn * r, terrain.top]))
        dropped = height_at(hx + margin + behind + behind_drop / 2) <= terrain.top - drop
        step = np.full(len(hx), float(behind_drop))
        if behind_tread is not None and behind_tread < behind_drop:
            near = height_at(hx + 0.02)
            shallow = (near <= terrain.top - drop) & (np.abs(height_at(hx + tread) - near) >= 0.03)
            step = np.where(shallow, float(behind_tread), step)
        grow += np.where(dropped, step, 0.0)
    if grow.any():
        out.half[:, 0] += grow / 2              # the far face moves out by ``grow``,
        out.center[:, 0] += c * grow / 2        # along each box's own x axis
        out.center[:, 1] += sn * grow / 2
    return out


def set_walking_velocity(nlp, velocity) -> None:
    """Point the planner's references at a new walking velocity (settings are frozen:
    replaced, the problem structure is untouched)."""
    vel = (float(velocity[0]), float(velocity[1]))
    if nlp.wb.settings.velocity == vel:
        return
    wb_settings = dataclasses.replace(nlp.wb.settings, velocity=vel)
    nlp.wb.settings = wb_settings
    nlp.settings = dataclasses.replace(nlp.settings, whole_body=wb_settings)


class CfmpfcWalker:
    """The protocol controller (module docstring). ``planner`` is a set-up
    :class:`~cfmpfc.control.cfmpfc.CfMpfc`; ``plant`` the model of the measured robot."""

    sways = True          # gait initiation (``start_sway_s``); the split processes do not

    def __init__(self, planner, plant, settings: CfmpfcWalkerSettings | None = None,
                 clock=time.perf_counter):
        from cfmpfc.models.cassie import SpringMap
        self.planner, self.plant = planner, plant
        self.settings = s = settings or CfmpfcWalkerSettings()
        self.rate_hz = s.rate_hz
        self.model = planner.nlp.cassie
        self.springs = plant.nq != self.model.nq
        self.map = SpringMap(plant, self.model) if self.springs else None
        self.tracker = PdFeedforward(plant, s.gains)
        self._iq = np.array([self.model.q_index(n) for n in self.model.motor_names])
        self._iv = np.array([self.model.v_index(n) for n in self.model.motor_names])
        self.schedule = PlannerSchedule(s.planner_hz, s.timing)
        self._pq = np.array([plant.q_index(n) for n in plant.motor_names])
        self._pv = np.array([plant.v_index(n) for n in plant.motor_names])
        self._alpha = 1.0 - math.exp(-2 * math.pi * s.deflection_hz / s.rate_hz)
        self._clock = clock
        self._standing = None
        if s.start_sway_s > 0 and self.sways:
            from cfmpfc.control.standing import StandingController
            nlp = planner.nlp
            wbs = nlp.settings.whole_body
            self._standing = StandingController(plant)
            self._first_stance = wbs.gait.first_stance
            self._orbit = orbit_start(nlp.alip_model, wbs.gait.t_ss, wbs.gait.t_ds,
                                      wbs.stance_width)
        self.reset(0.0, None)

    # -- protocol ------------------------------------------------------------------------
    def reset(self, t: float, measurement: Measurement | None) -> None:
        self.t0 = float(t) + (self.settings.start_sway_s if self._standing else 0.0)
        self._sway = None
        self.planner.reset()
        self.schedule.reset()
        self._in_force: PlanInForce | None = None
        self._q_guess = None
        self._last_u = np.zeros(self.plant.nu)
        self._last_good_t = float(t)
        self._debug: dict = {}
        self._err_max = 0.0
        self._mapped = False
        self._offset = None
        self._footholds_in = self._footholds = None
        self._terrain_in = self._terrain = None
        self.ticks: list[dict] = []
        if measurement is not None:      # the cold start, solved before walking begins
            q, v = np.asarray(measurement.q, float), np.asarray(measurement.v, float)
            if q.shape == (self.plant.nq,) and np.all(np.isfinite(q)) and np.all(np.isfinite(v)):
                if self._standing is not None:
                    self._begin_sway(t, measurement)
                else:
                    self._plan(t, 0.0, q, v, measurement, {}, cold=True)

    def step(self, t: float, measurement: Measurement) -> Command:
        c0 = self._clock()
        timings: dict = {}
        try:
            return self._step(t, measurement, c0, timings)
        except Exception as exc:  # noqa: BLE001 - the loop never sees an exception
            return self._fallback(t, "controller_error", f"{type(exc).__name__}: {exc}", timings)

    def debug(self) -> dict:
        out, self._debug = self._debug, {}
        return out

    # -- the cycle ------------------------------------------------------------------------
    def _step(self, t, meas, c0, timings) -> Command:
        q = np.asarray(meas.q, float)
        v = np.asarray(meas.v, float)
        if q.shape != (self.plant.nq,) or v.shape != (self.plant.nv,) \
                or not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return self._fallback(t, "bad_measurement", "non-finite or mis-sized state", timings)
        self._last_good_t = t
        if self._sway is not None:
            if t < self.t0 - 1e-9:
                return self._sway_command(t, meas, c0, timings)
            self._sway = None                  # the sway is done: the cold start, then walk
            self._plan(t, 0.0, q, v, meas, {}, cold=True)    # not a tick, as at reset
        status, detail = "ok", ""
        tw = t - self.t0
        if self.schedule.due(t):
            status, detail = self._plan(t, tw, q, v, meas, timings)
        if self.springs and not self._mapped:
            self.map.exact(q, v)
            self._mapped = True
        cur = self.schedule.current(t)
        if cur is not None and cur is not self._in_force:
            self._in_force = cur
            self._debug.update(self._plan_debug(cur, t))
        if self._in_force is None:
            return self._fallback(t, status if status != "ok" else "no_plan",
                                  detail or "no plan in force yet", timings)
        spline = self._in_force.spline
        t1 = self._clock()
        if self.springs:
            qm_eq, _ = self.map.linear(q, v)
            qm, vm = q[self._pq], v[self._pv]
            if self._offset is None:
                self._offset = qm_eq - qm
            self._offset += self._alpha * (qm_eq - qm - self._offset)
            qm = qm + self._offset
        else:
            qm, vm = q[self._iq], v[self._iv]
        u = self.tracker.torque(spline, tw, qm, vm, v)
        timings["track"] = self._clock() - t1
        err = float(np.max(np.abs(spline.motor_reference(tw)[0] - qm)))
        self._err_max = max(self._err_max, err)
        fallback = False
        if tw > spline.t_end:
            late = tw - spline.t_end
            status, fallback = "plan_expired", True
            detail = f"plan ran out {late * 1e3:.0f} ms ago"
            if late > self.settings.max_expired_s:
                return Command(u, "plan_expired", True, timings, stop=True, detail=detail)
        elif status == "ok" and err > self.settings.far_rad:
            status, detail = "far_from_plan", f"motor tracking error {err:.2f} rad"
        self._last_u = u
        timings["total"] = self._clock() - c0
        return Command(u, status, fallback, timings, detail=detail)

    def _plan(self, t, tw, q, v, meas, timings, cold: bool = False) -> tuple[str, str]:
        """One planner tick; the plan goes to the schedule with its compute time (the
        ``cold`` start at reset is in force at once: the robot has not started walking)."""
        c0 = self._clock()
        nlp = self.planner.nlp
        if meas.terrain is not None and meas.terrain is not self._terrain_in \
                and hasattr(meas.terrain, "distance"):
            self._terrain_in = meas.terrain
            s = self.settings
            self._terrain = grown_clearance_query(meas.terrain, s.swing_margin,
                                                  s.swing_margin_behind, s.swing_margin_drop,
                                                  behind_tread=s.swing_margin_tread)
        if self._terrain is not None:
            nlp.wb.terrain = self._terrain
        set_walking_velocity(nlp, meas.command.v_des)
        if self.springs:
            try:
                qf, vf = self.map.exact(q, v, self._q_guess)
            except ValueError as exc:
                self._q_guess = None
                self.schedule.submit(t, self._in_force, self._clock() - c0)
                return "state_map_failed", str(exc)
            self._q_guess, self._mapped = qf, True
        else:
            qf, vf = q, v
        if meas.footholds is not self._footholds_in:      # eroded once per new set
            self._footholds_in = meas.footholds
            s = self.settings
            self._footholds = foot_centre_footholds(meas.footholds, s.foot_margin_x,
                                                    s.foot_margin_open, s.roomy_margin,
                                                    s.roomy_depth, s.roomy_back_per_rise,
                                                    s.foot_margin_stair)
        try:
            tick = self.planner.step(tw, qf, vf, self._footholds, self.settings.iterations)
        except Exception as exc:  # noqa: BLE001 - CfMpfc never raises; a stand-in might
            self.schedule.submit(t, self._in_force, self._clock() - c0)
            return "planner_error", f"{type(exc).__name__}: {exc}"
        status, detail = tick.status, tick.message
        new = self._in_force
        if tick.plan is not None and not tick.used_previous_plan:
            try:
                new = PlanInForce(PlanSpline(tick.plan.trajectory, self.model), tick.plan, tw,
                                  self._clock() - c0, status)
            except ValueError as exc:
                status, detail = "plan_invalid", str(exc)
        elif status == "ok":
            status = "no_new_plan"
        compute = self._clock() - c0
        timings["plan"] = compute
        if tick.sqp is not None and "total" in tick.sqp.timings:
            timings["sqp"] = float(tick.sqp.timings["total"])   # the SQP iteration(s) alone
        if new is not None and new is not self._in_force:
            new.solve_s = compute
        self.schedule.submit(t, new, 0.0 if cold else compute)
        if cold:
            self.schedule.current(t)
        self.ticks.append({"t": t, "status": status, "detail": detail, "solve_s": compute,
                           "iterations": int(getattr(tick.sqp, "iterations", 0) or 0)
                           if tick.sqp is not None else 0,
                           "violation": float(getattr(tick.sqp, "violation", np.nan))
                           if tick.sqp is not None else float("nan"),
                           "error_max": self._err_max})
        self._debug["tracking_error"] = self._err_max     # since the previous tick
        self._err_max = 0.0
        return status, detail

    # -- gait initiation -------------------------------------------------------------------
    def _begin_sway(self, t, meas) -> None:
        """Start the sway (module doc, "Gait initiation") along the line between the feet:
        ``e`` points to the first stance foot, ``y`` is the CoM's offset from it along ``e``."""
        self._standing.reset(t, meas)
        feet = self.plant.contact_positions(np.asarray(meas.q, float)).reshape(2, 2, 3).mean(1)
        st = self._first_stance
        e = feet[st, :2] - feet[1 - st, :2]
        e /= max(np.linalg.norm(e), 1e-9)                 # lateral: toward the stance foot
        com = self._standing.com_ref                       # over the middle of the feet
        y0 = float(e @ (com - feet[st, :2]))
        self._sway = (t, e, com - y0 * e, y0)

    def _sway_command(self, t, meas, c0, timings) -> Command:
        """The standing balance on the sway's CoM reference at ``t``."""
        t_begin, e, base, y0 = self._sway
        y, vy = sway(t - t_begin, self.settings.start_sway_s, y0, *self._orbit)
        self._standing.com_ref = base + y * e
        self._standing.vcom_ref = vy * e
        cmd = self._standing.step(t, meas)
        self._last_u = cmd.u
        timings["total"] = self._clock() - c0
        return Command(cmd.u, "ok", False, timings, detail="start sway")

    def _fallback(self, t, status, detail, timings) -> Command:
        bad = max(0.0, t - self._last_good_t)
        u = self._last_u * math.exp(-bad / self.settings.decay_s)
        stop = status == "bad_measurement" and bad >= self.settings.max_bad_s
        return Command(u, status, True, timings, stop=stop, detail=detail)

    def _plan_debug(self, cur: PlanInForce, t: float) -> dict:
        """What the recorder keeps of a plan coming into force: knot times (sim clock),
        footsteps, predicted feet and CoM per knot (planning model)."""
        import pinocchio as pin
        m = self.model
        plan, tr = cur.plan, cur.plan.trajectory
        com, feet = [], []
        for qk in tr.q:
            feet.append(m.contact_positions(qk).reshape(2, 2, 3).mean(1))
            com.append(pin.centerOfMass(m.model, m.data, qk).copy())
        return {"plan": {"t_in_force": t, "t_plan": cur.t_plan + self.t0,
                         "times": tr.times + self.t0, "footsteps": plan.footsteps,
                         "stance_foot": plan.stance_foot, "step": plan.step,
                         "regions": list(plan.regions), "com": np.array(com),
                         "feet": np.array(feet), "solve_s": cur.solve_s, "status": cur.status}}


__all__ = ["midpoint_weight", "planner_nlp", "walker_settings", "CfmpfcWalker", "CfmpfcWalkerSettings", "PlanInForce", "set_walking_velocity"]
