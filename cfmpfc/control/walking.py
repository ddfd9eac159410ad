"""ALIP MPFC + operational space control: Cassie's walking controller (thesis ch. 5).

The controller of the protocol (:mod:`cfmpfc.control.protocol`): called at 1 kHz, it
runs the walking state machine, ticks the footstep planner on its own
:class:`PlannerSchedule` (100 Hz of simulated time), builds the references of section 5.2
and solves the OSC QP of eq. 4.28.

State machine (MPFC's timing, fig. 5.2). A stance phase starts at a touchdown and is
double stance for ``t_ds``: the trailing foot's normal forces are capped by a ramp from
``m g`` to 0 (the ALIP reset map's linear weight transfer, so MPFC's reset map is the
first-order hold of eq. 4.20 in both planes rather than appendix A.1's lateral
zero-order hold, whose hardware reason, wide lateral steps, the simulation does not
have: with the split map the robot drifts sideways at 6 cm/s), then it lifts off. The
swing ends at MPFC's planned touchdown time, or earlier when the swing foot's contact
force exceeds ``touchdown_force`` in the second half of the swing and more than
``early_touchdown_window`` (100 ms) before the planned time. Within that window the foot
is a few mm above its footstep and a contact there is the planned touchdown arriving
early by mm of height error; switching on it cut the walking speed by 40 % (0.22 against
0.40 m/s on flat ground) and, on a stone lower than the last, left the CoM behind the new
foot, so the switch stays on MPFC's timing there. Optionally (``landed_hold``, off by
default) a foot that lands there more than ``landed_hold_early`` (35 ms) before the
planned time has its height held: at its footstep's, at rest, while x and y follow the
swing plan. Stepping down a 15 cm riser the foot comes in toe first, 2 cm ahead of its
reference at 3 m/s, and lands 40-45 ms early; the swing polynomial, planned through the
contact, then lifted it again, and double stance began with that foot in the air. Nearer
the planned time a contact is the touchdown arriving (holding those too, the 27 x 15 cm
stairs were walked from 3 of 8 starts against 7 of 8); holding x and y where the foot
landed lost the 35 cm perceived beam, where feet land up to 80 ms early and the
footstep's last lateral updates still count. It is off because the 3 m perceived beam on
the estimated state, crossed from 6 of 6 starts without it, is crossed from 1 of 6 with
it (README). The new stance foot's sole
mid-point, measured at touchdown, is the ALIP contact point until the next touchdown.

Frames: MPFC plans in a heading frame, the world turned by the pelvis yaw at the last
touchdown (so "forward", step width and the sagittal ankle torque follow the robot when
it turns); the footholds are turned into it once per stance phase.

Faults never raise out of :meth:`step`: a non-finite or exploding state gives joint
damping torques; a failed QP the last good torque decayed; both stop the run when they
last longer than their limit. MPFC failures (no footholds, no solution) keep its last
plan (its own fallback) and are reported in the status.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from cfmpfc.control import osc_kernels
from cfmpfc.control.com_plane import ComPlaneReference
from cfmpfc.control.mpfc import ControllerSettings, MpfcController, MpfcStatus
from cfmpfc.control.osc import (SOLVERS, ForceCost, MomentCost, OperationalSpaceController,
                                OscSettings, make_cone_solver, stance_contacts)
from cfmpfc.control.osc_outputs import (ComOutput, Gains, JointOutput, PelvisOrientationOutput,
                                        RelativeFootOutput, yaw_rotation)
from cfmpfc.control.protocol import Command, Measurement, PlannerSchedule
from cfmpfc.control.swing import SwingSettings, SwingTrajectory
from cfmpfc.estimation.alip_kf import AlipKalmanFilter, AlipKfSettings
from cfmpfc.models.alip import AlipModel, Stance, nominal_step, orbit_start, sway
from cfmpfc.models.cassie_kinematics import SIDES, CassieKinematics
from cfmpfc.terrain import ConvexFoothold, FootholdSet
from cfmpfc.transcription.alip_mpfc import MpfcSettings

GRAVITY = 9.81
TOE_PITCH = ("surface", "com_plane")


@dataclass(frozen=True)
class WalkingGains:
    """OSC outputs, table B.3 (simulation). ``stand_com``: standing only (not in the thesis)."""

    toe: Gains = Gains((1.0,), (1500.0,), (10.0,))
    hip_yaw: Gains = Gains((2.0,), (100.0,), (4.0,))
    com: Gains = Gains((0.0, 0.0, 10.0), (0.0, 0.0, 80.0), (0.0, 0.0, 10.0))
    pelvis: Gains = Gains((2.0, 4.0, 0.02), (200.0, 200.0, 0.0), (10.0, 10.0, 10.0))
    swing_foot: Gains = Gains((4.0, 4.0, 2.0), (400.0, 400.0, 400.0), (20.0, 20.0, 25.0))
    stand_com: Gains = Gains((10.0, 10.0, 10.0), (80.0, 80.0, 80.0), (10.0, 10.0, 10.0))


@dataclass(frozen=True)
class WalkingSettings:
    """Walking controller settings; defaults are the thesis's simulation values.

    ``mpfc``: None builds table B.1 with the robot's own mass, the first-order-hold
    reset map (see the module docstring) and feet kept 7 cm apart laterally (the
    crossover margin: the feet's collision capsules touch at 4 cm, the default).
    ``stand_s``: how long to stand in double stance before the first step (``inf``:
    stand). ``toe_pitch``: the swing sole is kept parallel to the foothold it lands on
    ("surface"), or pitched to ``arctan(k_x)`` of the CoM plane (5.2.3, "com_plane"),
    which on a step of 5 cm puts the toe (down) or the heel (up) 2 cm under the foot
    point: that contact comes 50 ms early and off the footstep. Footsteps are
    the sole point under the toe joint (the CoP of an idle toe motor, the ALIP contact
    point), but the sole is a line 18 cm long, 11 cm of it ahead of that point, and
    ends in spheres of 1.7 cm radius. Each foothold is therefore shrunk along the heading
    by the sole's reach (Minkowski difference with the sole's segment), less the
    ``foothold_margin`` its source already left (4 cm for the terrain builders, whose
    footholds either side of a riser lie 8 cm apart; ``riser_gap``: the widest gap a
    source may leave there, e.g. S3's margins and smoothing leave 24 cm): fully,
    plus ``sole_clearance``, on a side facing a higher foothold (a step up cannot put the
    toe into the riser, nor a step down the heel); elsewhere the sole may pass the face's
    edge by ``sole_overhang`` (7 cm, the sphere centres; the heel then still rests on the
    face and the sole on its edge), as the thesis's point footholds let the foot overhang:
    full support there would add 18 cm to every gap to step over (stones: 1/5 seeds with
    3 cm, 4/5 with 7 cm). Below a riser (stepping down) the foot keeps
    ``shank_clearance`` more from it: Cassie's tarsus slopes back up from the ankle, and a
    swing foot landing close under the edge brings it into the edge. Where a tread has
    room for it (``heading_footholds``' ``roomy``) the toe keeps ``roomy_toe_clearance``
    more from a riser ahead (a swing that starts just before a riser meets the nosing
    before it has risen: 40 cm stairs, 0/4 speeds up without it), the tarsus
    ``roomy_shank_clearance`` more from one behind, and a tread just climbed holds the
    heel too (not balanced on the nosing). ``max_swing_rise``:
    footholds more than this above or below the next swing foot, or the stance foot, are
    left out of MPFC's set (no stepping over a stair tread, no feet two treads apart).

    Departures from the thesis, in one place (each explained where it lives): OSC
    gains are table B.3's; the OSC adds collocated knee-spring damping and joint-limit
    acceleration bounds (``osc``); the swing clearance is 10 cm, x/y land 40 ms before z,
    the ankle (toe joint) is tracked, the waypoint is capped by the leg's reach
    (``swing``); MPFC uses the FOH reset map and a 7 cm crossover margin; the ankle torque
    is a cost on the ground moment about the stance point, not on the toe motor; the
    stance point is re-measured at lift-off; early touchdowns count 100 ms before the
    plan; the gait starts with a sway; footholds are shaped by the sole (above).
    """

    mpfc: ControllerSettings | None = None
    osc: OscSettings = OscSettings()
    solver: str = "fccqp"                  # the OSC's QP solver (osc.SOLVERS)
    gains: WalkingGains = WalkingGains()
    swing: SwingSettings = SwingSettings()
    rate_hz: float = 1000.0
    mpfc_rate_hz: float = 100.0
    timing: str = "ideal"
    stand_s: float = 0.0
    resettle_stance: bool = True           # re-measure the stance foot point at lift-off
    ds_weight_share: float = 0.0           # weight of a linear weight-transfer cost in DS
    max_swing_rise: float = 0.21           # m: footholds the next swing can reach in height
    start_shift_s: float = 0.4             # gait initiation sway (see _begin_shift)
    com_filter_hz: float = 100.0
    com_clip: float = 0.025
    touchdown_force: float = 60.0          # N on the swing foot: early touchdown
    unloaded_contact_damping: float = 0.0  # 1/s on a stance foot under touchdown_force (osc)
    early_touchdown_after: float = 0.5     # ... once this fraction of the swing is done
    early_touchdown_window: float = 0.1    # ... and more than this before the planned time
    landed_hold: bool = False              # a swing foot loaded in that window: height held
    landed_hold_early: float = 0.035       # ... when it lands more than this before plan [s]
    toe_pitch: str = "surface"             # swing sole parallel to: "surface" | "com_plane"
    foothold_margin: float = 0.04          # margin the foothold source already left (see below)
    riser_gap: float = 0.0                 # ... and the widest gap it may leave across a riser
    sole_clearance: float = 0.01           # ... the clearance kept from a riser
    sole_overhang: float = 0.07            # ... and how far the sole may pass an open edge
    shank_clearance: float = 0.08          # ... and more from a riser behind (stepping down)
    landing_margin: float = 0.02           # ... and the sole's mid-point before a front edge
    roomy_toe_clearance: float = 0.04      # ... where a tread has room: more before a riser
    roomy_shank_clearance: float = 0.04    # ... and more below one (see heading_footholds)
    max_speed: float = 50.0                # |v| beyond this (rad/s or m/s) is an exploding state
    bad_state_stop_s: float = 0.02
    qp_fail_stop_s: float = 0.05
    fallback_decay_s: float = 0.02
    fallback_damping: float = 5.0          # N m s/rad on the motors while the state is bad
    alip_filter: bool = False              # MPFC sees the ALIP KF's state (thesis 7.3)
    alip_kf: AlipKfSettings = AlipKfSettings()   # its noise figures (model: MPFC's own)

    def __post_init__(self):
        for name in ("rate_hz", "mpfc_rate_hz", "com_filter_hz", "com_clip", "touchdown_force",
                     "max_swing_rise",
                     "early_touchdown_window",
                     "max_speed", "bad_state_stop_s", "qp_fail_stop_s", "fallback_decay_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number, got {v!r}")
        for name in ("stand_s", "start_shift_s", "fallback_damping", "foothold_margin", "riser_gap",
                 "unloaded_contact_damping", "landed_hold_early",
                 "ds_weight_share",
                 "sole_clearance", "sole_overhang", "shank_clearance", "landing_margin",
                 "roomy_toe_clearance", "roomy_shank_clearance"):
            v = getattr(self, name)
            if math.isnan(v) or v < 0:
                raise ValueError(f"{name}: expected a number >= 0, got {v!r}")
        if self.toe_pitch not in TOE_PITCH:
            raise ValueError(f"toe_pitch: expected one of {TOE_PITCH}, got {self.toe_pitch!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver: expected one of {SOLVERS}, got {self.solver!r}")
        if not 0 <= self.early_touchdown_after <= 1:
            raise ValueError(f"early_touchdown_after: expected a fraction in [0, 1], got "
                             f"{self.early_touchdown_after!r}")


def heading_footholds(footholds: FootholdSet, R: np.ndarray, riser=(0.0, 0.0), open_=(0.0, 0.0),
                      window: float = 0.2, step: float = 0.03, drop=None, roomy=None,
                      contiguous: float = 0.1, min_depth: float = 0.05,
                      wide: float = 0.0, margin: float = 0.0,
                      back_per_rise: float = 0.0, stair_back: float = 0.0) -> FootholdSet:
    """Footholds in the heading frame turned by ``R`` about z (``p' = R' p``), each shrunk
    by the sole's segment on the frame's x axis (footholds that vanish are dropped).

    ``riser = (front, back)`` is the shrink on a side facing a higher foothold within
    ``window`` (a riser the toe or heel would hit), ``drop`` (default ``open_``) on a side
    facing a lower one (a step down), ``open_`` on any other side (an edge the sole may
    overhang): the least the sole needs. ``roomy = (riser, drop, nosing)`` are the
    shrinks it prefers, used on a face that keeps ``min_depth`` along x under them (a
    deep stair tread; a shallow one keeps the least); ``nosing`` is for a side whose lower
    neighbour begins within ``contiguous`` (a stair's nosing, not the gap around a
    stepping stone). A higher neighbour beyond ``window`` but within ``wide`` (a source
    that leaves wider gaps across a riser than twice its ``margin``: a camera's map)
    still shrinks that side, as if the riser stood in the middle of the gap, by the
    riser's shrink less the part of the gap beyond ``margin`` (never below ``open_``):
    stepping down, the shank needs that clearance from a riser behind (perceived 40 cm
    stairs: a foot 16 cm below the nosing put the tarsus on it), and stepping up the toe
    from one ahead (perceived bricks: a floor edge 9 cm before a 9 cm riser let the
    sole overhang it, and the rising toe met the brick). ``back_per_rise`` makes the
    preferred back shrink below a riser at least that times the riser's height: a leg
    stepping down trails its shank up and back from the heel, so the clearance it needs
    from the face grows with the drop. ``stair_back`` is the least back shrink below a
    riser whose higher neighbour begins within ``contiguous`` (a stair tread stepped down
    onto, where no roomy shrink fits), for the same shank.
    ``c_i - max(a_x front, -a_x back)`` is exact for a segment.
    """
    drop = open_ if drop is None else drop
    turned = []
    for f in footholds:
        try:
            turned.append(ConvexFoothold.from_hform(R.T @ f.normal, f.offset,
                                                    np.asarray(f.A, float) @ R, f.c))
        except ValueError:
            continue
    boxes = [g.bounding_box() for g in turned]
    polygons = [g.vertices[:, :2] for g in turned]
    out = []
    for f, (lo, hi), poly in zip(turned, boxes, polygons):
        z = float(f.height_at(0.5 * (lo[:2] + hi[:2])))
        up, down, nose = [False, False], [False, False], [False, False]    # (front, back)
        stair = False                 # a contiguous riser behind (a stair's, stepping down)
        rise = [0.0, 0.0]             # the tallest riser on each side
        far = [np.inf, np.inf]        # gap to a higher neighbour in (window, wide]: front, back
        for g, (glo, ghi), gpoly in zip(turned, boxes, polygons):
            if g is f or ghi[1] < lo[1] or glo[1] > hi[1]:
                continue
            gaps = _x_gaps(poly, gpoly, max(lo[1], glo[1]), min(hi[1], ghi[1]))
            if gaps is None:
                continue
            dz = float(g.height_at(0.5 * (glo[:2] + ghi[:2]))) - z
            for side, gap in enumerate(gaps):
                if dz >= step and window < gap <= wide:
                    far[side] = min(far[side], gap)   # a riser in a wide gap: see the docstring
                if -0.01 <= gap <= window:
                    up[side] |= dz >= step
                    rise[side] = max(rise[side], dz)
                    down[side] |= dz <= -step
                    nose[side] |= dz <= -step and gap <= contiguous
                    stair |= side == 1 and dz >= step and gap <= contiguous

        def shrink(riser_, drop_, nosing_):
            out = [riser_[i] if up[i] else nosing_[i] if nose[i] else drop_[i] if down[i]
                   else open_[i] for i in (0, 1)]
            for i in (0, 1):
                if not up[i] and np.isfinite(far[i]):
                    out[i] = max(out[i], riser_[i] + margin - 0.5 * far[i])
            return out

        front, back = shrink(riser, drop, drop)
        if stair and stair_back > 0:
            back = max(back, stair_back)
        if roomy is not None:
            pref = shrink(*roomy)
            if up[1]:
                pref[1] = max(pref[1], back_per_rise * rise[1])
            if (hi[0] - lo[0]) - sum(pref) >= min_depth:
                front, back = pref
        c = np.asarray(f.c, float) - np.maximum(f.A[:, 0] * front, -f.A[:, 0] * back)
        try:
            out.append(ConvexFoothold.from_hform(f.normal, f.offset, f.A, c))
        except ValueError:
            continue
    return FootholdSet(out)


def _x_extent(poly: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(x_min, x_max) of a convex polygon (vertices in order) on the lines y = ``y``."""
    a, b = poly, np.roll(poly, -1, axis=0)
    dy = b[:, 1] - a[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (y[:, None] - a[None, :, 1]) / dy[None, :]
    hit = (s >= 0) & (s <= 1) & (dy[None, :] != 0)
    x = np.where(hit, a[None, :, 0] + s * (b - a)[None, :, 0], np.nan)
    return np.stack([np.nanmin(x, 1), np.nanmax(x, 1)], 1)


def _x_gaps(f: np.ndarray, g: np.ndarray, y0: float, y1: float, samples: int = 7):
    """Smallest gap along x from polygon ``f`` to ``g`` ahead and behind, over the lines
    of y in [y0, y1] that cross both (at the same y: exact for a turned heading frame,
    where bounding boxes of long treads overlap); None where none crosses both."""
    if y1 - y0 < 1e-9:
        return None
    y = np.linspace(y0, y1, samples + 2)[1:-1]
    with np.errstate(all="ignore"):
        ef, eg = _x_extent(f, y), _x_extent(g, y)
    ok = np.all(np.isfinite(ef), 1) & np.all(np.isfinite(eg), 1)
    if not ok.any():
        return None
    return float(np.min(eg[ok, 0] - ef[ok, 1])), float(np.min(ef[ok, 0] - eg[ok, 1]))


def _orbit_start(ms: MpfcSettings) -> tuple[float, float]:
    """The orbit's CoM offset and velocity at the first lift-off (`alip.orbit_start`)."""
    return orbit_start(AlipModel(ms.mass, ms.height), ms.t_ss, ms.t_ds, ms.step_width, ms.reset)


def footstep_height_lookup(p, meas) -> np.ndarray:
    """Thesis 7.3, "Footstep Height Lookup": the measurement's ``extras["footstep_height"]``
    (xy -> z on the smoothed, inpainted elevation map, when its source has one) replaces
    the planned footstep's height before it reaches the OSC; ALIP does not depend on it."""
    lookup = meas.extras.get("footstep_height") if meas.extras else None
    z = lookup(p[:2]) if lookup is not None else math.nan
    if not math.isfinite(z):
        return p
    return np.array([p[0], p[1], z])


def table_b1(mass: float) -> ControllerSettings:
    """MPFC's settings when ``WalkingSettings.mpfc`` is None: table B.1 for a robot of
    ``mass``, with the FOH reset map and the 7 cm crossover margin (see WalkingSettings)."""
    return ControllerSettings(mpfc=MpfcSettings(mass=mass, reset="foh", crossover_margin=0.07))


class WalkingController:
    """ALIP MPFC + OSC over the spring model (see the module docstring)."""

    def __init__(self, cassie, settings: WalkingSettings = WalkingSettings(), solver=None,
                 record_qps: bool = False):
        self.cassie, self.settings = cassie, settings
        s = settings
        self.rate_hz = s.rate_hz
        self.kin = CassieKinematics(cassie)
        if s.osc.kernels == "compiled":
            osc_kernels.attach_kinematics(self.kin)
        self.mass = self.kin.mass
        mpfc_settings = s.mpfc or table_b1(self.mass)
        self.mpfc_settings = mpfc_settings.mpfc
        self.mpfc = MpfcController(FootholdSet(), mpfc_settings)
        self.alip_kf = None
        if s.alip_filter:       # the filter's model is MPFC's (the robot's mass, H)
            self.alip_kf = AlipKalmanFilter(dataclasses.replace(
                s.alip_kf, model=AlipModel(mass=self.mpfc_settings.mass,
                                           height=self.mpfc_settings.height)))
        self.schedule = PlannerSchedule(s.mpfc_rate_hz, s.timing)
        self.osc = OperationalSpaceController(cassie, solver if solver is not None
                                              else make_cone_solver(s.solver), s.osc, record_qps)
        g = s.gains
        self.com_out = ComOutput("com", g.com)
        self.stand_com_out = ComOutput("stand_com", g.stand_com)
        self.pelvis_out = PelvisOrientationOutput("pelvis", g.pelvis)
        self.swing_out = RelativeFootOutput("swing_foot", g.swing_foot)
        self.hip_yaw_out = JointOutput("swing_hip_yaw", g.hip_yaw, 0, 0)
        self.toe_out = JointOutput("swing_toe", g.toe, 0, 0)
        self.com_plane = ComPlaneReference(self.mpfc_settings.height, s.com_filter_hz, s.rate_hz,
                                           s.com_clip)
        self.swing = SwingTrajectory(s.swing)
        self._joint = {name: (cassie.q_index(name), cassie.v_index(name))
                       for name in cassie.joint_names}
        self._motor = {name: k for k, name in enumerate(cassie.motor_names)}
        self._iv_motor = np.array([cassie.v_index(n) for n in cassie.motor_names])
        k = self.kin
        ends = np.array([k.sole_fraction, 1.0 - k.sole_fraction]) * k.sole_length  # toe, heel
        self._sole_riser = tuple(np.maximum(ends + k.sole_radius + s.sole_clearance
                                            - s.foothold_margin, 0.0)
                                 + np.array([0.0, s.shank_clearance]))     # front, back
        # the sole's mid-point (2 cm ahead of the foot point) stays in the foothold too,
        # by landing_margin more at a front edge (a foot lands up to 1.8 cm long: 95th
        # percentile on the stones; 1.5 cm stepping down)
        centre = np.array([k.sole_fraction - 0.5, 0.0]) * k.sole_length
        self._sole_open = tuple(np.maximum(ends - s.sole_overhang - s.foothold_margin,
                                           centre + [s.landing_margin, 0.0]))
        # where the tread has room: the toe further from a riser ahead (the swing rises
        # over the nosing before it moves on), the tarsus further below one behind, and
        # the heel on a tread just climbed (not balanced on the nosing)
        roomy_riser = tuple(np.array(self._sole_riser) + [s.roomy_toe_clearance,
                                                          s.roomy_shank_clearance])
        heel_on = max(ends[1] + k.sole_radius - s.foothold_margin, 0.0)
        self._sole_roomy = (roomy_riser, self._sole_open, (self._sole_open[0], heel_on))
        self.stats = {"statuses": {}, "touchdowns": 0, "early_touchdowns": 0, "landed_holds": 0,
                      "qp_failures": 0, "mpfc_statuses": {}, "alip_filter": {}}
        self.touchdowns: list = []
        self.reset(0.0, None)

    # --- protocol --------------------------------------------------------------------
    def reset(self, t: float, measurement: Measurement | None) -> None:
        self.phase = "stand"
        self.t_start = t
        self.stance_foot = 0
        self.t_touchdown = t
        self.t_liftoff = t
        self.p_stance = np.zeros(3)
        self.frame_yaw = 0.0
        self.R_frame = np.eye(3)
        self.u_prev = np.zeros(self.cassie.nu)
        self.u_good = np.zeros(self.cassie.nu)
        self.t_bad = None
        self.t_qp_fail = None
        self.plan = None                     # (t_tick, MpfcOutput in the heading frame)
        self._footholds_src = None
        self._swing_start_z = 0.0
        self._landed = False                 # the swing foot landed early (its height held)
        self._pitch_cache = (None, 0.0)
        self.schedule.reset()
        self.com_plane.reset()
        self.mpfc.reset(Stance.LEFT, np.zeros(3))
        self._kf_yaw = None
        if self.alip_kf is not None:
            self.alip_kf.t = None
        self._debug = {}
        if measurement is not None:
            self._set_footholds(measurement.footholds, force=True)

    def step(self, t: float, measurement: Measurement) -> Command:
        t0 = time.perf_counter()
        try:
            return self._step(t, measurement, t0)
        except Exception as exc:     # a bug must not take the loop down: damp and stop
            u = self._damping_torque(measurement)
            return self._command(u, "controller_error", True, t0, stop=True,
                                 detail=f"{type(exc).__name__}: {exc}")

    def debug(self) -> dict:
        return dict(self._debug)

    # --- one cycle --------------------------------------------------------------------
    def _step(self, t, meas: Measurement, t0) -> Command:
        s = self.settings
        q, v = np.asarray(meas.q, float), np.asarray(meas.v, float)
        bad = (q.shape != (self.cassie.nq,) or v.shape != (self.cassie.nv,)
               or not (np.all(np.isfinite(q)) and np.all(np.isfinite(v)))
               or np.abs(v).max() > s.max_speed)
        if bad:
            self.t_bad = t if self.t_bad is None else self.t_bad
            stop = t - self.t_bad >= s.bad_state_stop_s
            return self._command(self._damping_torque(meas), "bad_state", True, t0, stop=stop,
                                 detail="non-finite or exploding state")
        self.t_bad = None
        kin = self.kin.update(q, v)
        t_kin = time.perf_counter()
        self._mpfc_s = None
        self._set_footholds(meas.footholds)
        self._advance_state_machine(t, kin, meas)
        status = self._plan(t, kin, meas)
        t_plan = time.perf_counter()
        tasks, contacts, moment_costs = self._references(t, kin, meas)
        sol = self.osc.solve(kin, contacts, tasks, self.u_prev, (), moment_costs)
        timings = {"kinematics": t_kin - t0, "plan": t_plan - t_kin, **sol.timings}
        if sol.ok:
            self.t_qp_fail = None
            self.u_prev = sol.u
            u = self.osc.spring_damping(sol.u, v)
            self.u_good = u
            return self._command(u, status, False, t0, timings=timings)
        self.stats["qp_failures"] += 1
        self.t_qp_fail = t if self.t_qp_fail is None else self.t_qp_fail
        u = self.u_good * math.exp(-(t - self.t_qp_fail) / s.fallback_decay_s)
        stop = t - self.t_qp_fail >= s.qp_fail_stop_s
        return self._command(u, "qp_failed", True, t0, stop=stop, detail=sol.status,
                             timings=timings)

    # --- state machine --------------------------------------------------------------------
    def _advance_state_machine(self, t, kin, meas):
        s, ms = self.settings, self.mpfc_settings
        if self.phase == "stand":
            if t - self.t_start < s.stand_s:
                return
            self._begin_shift(t, kin)
        if self.phase == "shift":
            if t - self.t_start < self._shift[0] + s.start_shift_s - 1e-9:
                return
            self._touchdown(t - ms.t_ds, kin, 0, first=True)    # its double stance is done
        if self.phase == "double":
            if t - self.t_touchdown >= ms.t_ds - 1e-9:
                self.phase = "single"
                self.t_liftoff = t
                self._landed = False
                self.swing.start(kin.foot_point(1 - self.stance_foot))
                if self.settings.resettle_stance:
                    # the stance foot, now flat and loaded, gives a better contact point
                    # than at touchdown (it may have landed rolled or pitched)
                    self.p_stance = self._landing_point(kin, self.stance_foot)
                    self.mpfc.p_stance = self.R_frame.T @ self.p_stance
            return
        swing = 1 - self.stance_foot
        t_plan = self._planned_touchdown()
        elapsed = t - self.t_liftoff
        landed = (self._foot_load(meas, swing) > s.touchdown_force
                  and elapsed >= s.early_touchdown_after * max(t_plan - self.t_liftoff, 0.0))
        early = landed and t < t_plan - s.early_touchdown_window
        if s.landed_hold and landed and not self._landed and t < t_plan - s.landed_hold_early:
            self._landed = True
            self.stats["landed_holds"] += 1
        if t >= t_plan - 1e-9 or early:
            if early and t < t_plan - 1e-9:
                self.stats["early_touchdowns"] += 1
            self._touchdown(t, kin, swing)

    @staticmethod
    def _foot_load(meas, foot: int, missing: float = 0.0) -> float:
        """Measured normal force on ``foot`` [N]; ``missing`` without a usable measurement."""
        if meas.contact_forces is None:
            return missing
        f = np.asarray(meas.contact_forces, float)
        if f.shape != (4, 3) or not np.all(np.isfinite(f)):
            return missing
        return float(f[2 * foot, 2] + f[2 * foot + 1, 2])

    def _begin_shift(self, t, kin):
        """Gait initiation: sway the CoM in double stance onto the stepping-in-place orbit's
        state at the first lift-off (left stance: CoM right of the left foot, moving left),
        a cubic in time; without it the first step starts from rest 10 cm off the stance
        foot, the robot falls sideways and walks on 15-20 cm to one side."""
        self.phase = "shift"
        ms = self.mpfc_settings
        y_rel, vy = _orbit_start(ms)
        p_left = kin.foot_point(0)
        R = yaw_rotation(kin.pelvis_yaw)
        y0 = (R.T @ (kin.com - p_left))[1]
        self._shift = (t - self.t_start, y0, y_rel, vy, R, p_left)

    def _shift_reference(self, t, kin):
        """CoM (position, velocity) of the sway at time ``t`` (world)."""
        t_begin, y0, y1, v1, R, p_left = self._shift
        y, vy = sway(t - self.t_start - t_begin, self.settings.start_shift_s, y0, y1, v1)
        mid = 0.5 * (kin.foot_center(0) + kin.foot_center(1))
        p = p_left + R @ np.array([(R.T @ (mid - p_left))[0], y, 0.0])
        p[2] = mid[2] + self.mpfc_settings.height
        return p, R @ np.array([0.0, vy, 0.0])

    def _touchdown(self, t, kin, foot: int, first: bool = False):
        self.stance_foot = foot
        self._swing_start_z = (self._landing_point(kin, 1 - foot)[2] if first
                               else float(self.p_stance[2]))   # the next swing foot's height
        self.p_stance = self._landing_point(kin, foot)
        self.phase = "double"
        self.t_touchdown = t
        self.frame_yaw = kin.pelvis_yaw
        self.R_frame = yaw_rotation(self.frame_yaw)
        self._set_footholds(self._footholds_src, force=True)
        p_frame = self.R_frame.T @ self.p_stance
        stance = Stance.LEFT if foot == 0 else Stance.RIGHT
        if first:
            self.mpfc.reset(stance, p_frame)
        else:
            self.mpfc.touchdown(p_frame)
            self.stats["touchdowns"] += 1
            self.touchdowns.append((t, foot, self.p_stance.copy()))
        self.plan = None
        self.schedule.reset()

    def _landing_point(self, kin, foot: int) -> np.ndarray:
        """The new stance foot's ALIP contact point: the measured foot point, at the height
        of the foothold under it (a foot seen landing on its toe is still a few cm up), or
        of its lowest sole point where no foothold holds it."""
        p = kin.foot_point(foot)
        z = np.nan
        if self._footholds_src is not None and len(self._footholds_src):
            z = self._footholds_src.height_at(p[:2])
        if not (np.isfinite(z) and abs(z - p[2]) < 0.05):
            z = min(kin.contact_pos[2 * foot, 2], kin.contact_pos[2 * foot + 1, 2])
        p[2] = z
        return p

    def _planned_touchdown(self) -> float:
        if self.plan is None:
            return self.t_touchdown + self.mpfc_settings.t_s2s
        t_tick, out = self.plan
        return t_tick + out.t_remaining

    # --- footstep planning --------------------------------------------------------------
    def _set_footholds(self, footholds, force: bool = False):
        if footholds is None:
            footholds = FootholdSet()
        if footholds is self._footholds_src and not force:
            return
        self._footholds_src = footholds
        s = self.settings
        turned = heading_footholds(footholds, self.R_frame, self._sole_riser, self._sole_open,
                                   roomy=self._sole_roomy, wide=s.riser_gap,
                                   margin=s.foothold_margin)
        rise = self.settings.max_swing_rise
        if np.isfinite(rise) and len(turned):
            # the next swing foot cannot climb or drop more than this in one swing (a
            # step over a stair tread would be 30 cm up with the folded leg under the hip),
            # nor land this far from the stance foot's height (a foot left on the top
            # step while the other goes two treads down puts the tarsus on the nosing
            # between them: 27 cm stairs, right tarsus at 7.99 s)
            lo, hi = sorted((self._swing_start_z, float(self.p_stance[2])))
            kept = [f for f in turned
                    if hi - rise <= float(f.height_at(np.mean(f.vertices, axis=0)[:2]))
                    <= lo + rise]
            turned = FootholdSet(kept)
        self.mpfc.set_footholds(turned)

    def _plan(self, t, kin, meas) -> str:
        if self.phase in ("stand", "shift"):
            return "standing" if self.phase == "stand" else "starting"
        x_frame = self._alip_state(t, kin) if self.alip_kf is not None else None  # every cycle
        if self.schedule.due(t):
            if x_frame is None:
                x_frame = self._alip_state(t, kin)
            v_des = np.asarray(meas.command.v_des, float)
            t0 = time.perf_counter()
            out = self.mpfc.step(t - self.t_touchdown, x_frame, v_des)
            compute = time.perf_counter() - t0
            key = out.status.value
            self.stats["mpfc_statuses"][key] = self.stats["mpfc_statuses"].get(key, 0) + 1
            self.schedule.submit(t, (t, out), compute)
            self._debug["mpfc_ms"] = compute * 1e3
            self._mpfc_s = compute
        current = self.schedule.current(t)
        if current is not None:
            self.plan = current
            out = current[1]
            if out.status in (MpfcStatus.NO_FOOTHOLDS, MpfcStatus.SOLVE_FAILED,
                              MpfcStatus.INVALID_INPUT):
                return f"mpfc_{out.status.value}"
        return self.phase

    def _alip_state(self, t, kin) -> np.ndarray:
        """The stance ALIP state in the heading frame, as MPFC sees it: measured, or
        smoothed by the ALIP Kalman filter of section 7.3 (``alip_filter``). The filter
        runs every cycle in the heading frame (MPFC's ankle torque is sagittal there); at a
        touchdown its state is turned into the new frame and re-expressed about the new
        stance point (``AlipKalmanFilter.change_stance``)."""
        Rt = self.R_frame.T[:2, :2]
        x_c = kin.alip_state(self.p_stance)
        x = np.r_[Rt @ x_c[:2], Rt @ x_c[2:]]
        f = self.alip_kf
        if f is None or self.phase in ("stand", "shift"):
            return x
        p = self.R_frame.T @ self.p_stance
        if f.t is None or t <= f.t or self._kf_yaw is None:
            f.reset(t, x, p)
            self._kf_yaw = self.frame_yaw
            return x
        if self._kf_yaw != self.frame_yaw:       # a new heading frame (at a touchdown)
            r = yaw_rotation(self._kf_yaw - self.frame_yaw)[:2, :2]    # old frame -> new
            T = np.zeros((4, 4))
            T[:2, :2] = T[2:, 2:] = r
            f.x, f.P = T @ f.x, T @ f.P @ T.T
            f.stance_point = np.r_[r @ f.stance_point[:2], f.stance_point[2]]
            self._kf_yaw = self.frame_yaw
        torque = float(self.plan[1].ankle_torque) if self.plan is not None else 0.0
        est = f.step(t, x, torque, p)
        self.stats["alip_filter"][est.status] = self.stats["alip_filter"].get(est.status, 0) + 1
        if not np.all(np.isfinite(est.x)):
            return x
        self._debug["alip_measured"], self._debug["alip_filtered"] = x, est.x.copy()
        return est.x

    def _next_footstep(self) -> np.ndarray:
        """Planned next footstep in the world frame."""
        if self.plan is None:
            ms = self.mpfc_settings
            stance = Stance.LEFT if self.stance_foot == 0 else Stance.RIGHT
            step = nominal_step((0.0, 0.0), ms.t_s2s, ms.step_width, stance)
            return self.p_stance + self.R_frame @ step
        return self.R_frame @ self.plan[1].next_footstep

    # --- references and contacts ---------------------------------------------------------
    def _references(self, t, kin, meas):
        s, ms = self.settings, self.mpfc_settings
        self.pelvis_out.set_target(kin.R_yaw, np.array([0.0, 0.0, meas.command.yaw_rate]))
        tasks = [self.pelvis_out.command(kin)]
        input_costs = []                  # moment costs (the ankle torque)
        if self.phase in ("stand", "shift"):
            mid = 0.5 * (kin.foot_center(0) + kin.foot_center(1))
            target, vel = np.array([mid[0], mid[1], mid[2] + ms.height]), np.zeros(3)
            if self.phase == "shift":
                target, vel = self._shift_reference(t, kin)
            self.stand_com_out.world_reference(kin, target, vel)
            tasks.append(self.stand_com_out.command(kin))
            self._debug.update(phase=self.phase)
            return tasks, stance_contacts((0, 1)), input_costs
        p_next = footstep_height_lookup(self._next_footstep(), meas)
        z, zd, k = self.com_plane.update(self.p_stance, p_next, kin.com, kin.vcom)
        self.com_out.world_reference(kin, np.array([kin.com[0], kin.com[1], z]),
                                     np.array([kin.vcom[0], kin.vcom[1], zd]))
        tasks.append(self.com_out.command(kin))
        stance, swing = self.stance_foot, 1 - self.stance_foot
        # a stance foot that carries no load (it bounced at touchdown) is stopped, not
        # left to drift on its velocity (OscSettings.contact_damping)
        damping = None
        if (s.unloaded_contact_damping > 0
                and self._foot_load(meas, stance, math.inf) < s.touchdown_force):
            damping = {stance: s.unloaded_contact_damping}
        if self.phase == "double":
            ramp = max(0.0, 1.0 - (t - self.t_touchdown) / ms.t_ds)
            contacts = stance_contacts((stance, swing),
                                       normal_max={swing: ramp * self.mass * GRAVITY},
                                       damping=damping)
            if s.ds_weight_share > 0:
                # the trailing foot keeps the share `ramp` of the weight: the CoP moves
                # linearly from it to the new stance foot, as MPFC's reset map assumes
                share = np.zeros((4, 3))
                share[2 * swing:2 * swing + 2, 2] = 1.0 - ramp
                share[2 * stance:2 * stance + 2, 2] = -ramp
                input_costs.append(ForceCost(share, 0.0, s.ds_weight_share))
        else:
            contacts = stance_contacts((stance,), damping=damping)
            t_sw = t - self.t_liftoff
            duration = self._planned_touchdown() - self.t_liftoff
            self.swing.replan(t_sw, duration, p_next, float(kin.q[2]))
            p, vel, acc = self.swing.evaluate(t_sw)
            k_fwd = float(self.R_frame[0, 0] * k[0] + self.R_frame[1, 0] * k[1])
            pitch = (math.atan(k_fwd) if s.toe_pitch == "com_plane"
                     else self._surface_pitch(p_next))
            # The ankle is tracked, the foot point planned: the ankle's target is the foot
            # point's plus the ankle's offset from it as the foot is oriented now (the foot
            # rolls with the leg, 1 cm of lateral offset at 10 degrees; the pitch is the toe
            # output's), so the sole lands on the footstep; its rate joins the velocity.
            fp, J_fp, _ = kin.foot_point_terms(swing)
            offset = kin.ankle_pos[swing] - fp
            offset_rate = (kin.ankle_jac[swing] - J_fp) @ kin.v
            self.swing_out.set_feet(swing, stance)
            ref, v_ref, a_ref = p + offset, vel + offset_rate, acc
            if self._landed:          # landed early: its height held, x and y still planned
                ref = np.r_[ref[:2], self.swing.target[2] + offset[2]]
                v_ref, a_ref = np.r_[v_ref[:2], 0.0], np.r_[a_ref[:2], 0.0]
            self.swing_out.world_reference(kin, ref - self.p_stance, v_ref, a_ref)
            tasks.append(self.swing_out.command(kin))
            side = SIDES[swing]
            self.hip_yaw_out.set_joint(*self._joint[f"{side}_hip_yaw"])
            self.hip_yaw_out.set_reference(np.zeros(1))
            tasks.append(self.hip_yaw_out.command(kin))
            self.toe_out.set_joint(*self._joint[f"{side}_toe"])
            self.toe_out.set_reference(np.array([self._toe_target(kin, swing, math.tan(pitch))]))
            tasks.append(self.toe_out.command(kin))
            if self.plan is not None:      # ALIP's u: the ground moment about p_stance
                input_costs.append(MomentCost(self.p_stance, self.R_frame[:, 1],
                                              self.plan[1].ankle_torque, s.osc.w_ankle))
            self._debug.update(swing_target=p_next, swing_ref=p,   # fresh arrays each cycle
                               landed=self._landed)
        self._debug.update(phase=self.phase, stance=stance, p_stance=self.p_stance.copy(),
                           next_footstep=p_next, com_z_ref=z)
        return tasks, contacts, input_costs

    def _surface_pitch(self, p) -> float:
        """Pitch (along the heading) of the foothold under the footstep ``p`` (cached: the
        footstep changes at MPFC's rate)."""
        key = (p[0], p[1], id(self._footholds_src), self.frame_yaw)
        if self._pitch_cache[0] == key:
            return self._pitch_cache[1]
        fs = self._footholds_src
        pitch = 0.0
        if fs is not None and len(fs):
            k = int(np.argmin(fs.distances_xy(p[:2])))
            n = self.R_frame.T @ fs[k].normal
            pitch = math.atan(-n[0] / n[2])
        self._pitch_cache = (key, pitch)
        return pitch

    def _toe_target(self, kin, foot: int, slope: float) -> float:
        """Toe joint angle that pitches the foot's sole line to ``arctan(slope)``."""
        i = 2 * foot
        d = kin.contact_pos[i] - kin.contact_pos[i + 1]          # heel -> toe
        iq, iv = self._joint[f"{SIDES[foot]}_toe"]
        dd = kin.contact_jac[i][:, iv] - kin.contact_jac[i + 1][:, iv]
        h = math.hypot(d[0], d[1])
        n2 = d @ d
        pitch = math.atan2(d[2], h)
        dpitch = (h * dd[2] - d[2] * (d[0] * dd[0] + d[1] * dd[1]) / max(h, 1e-9)) / n2
        if abs(dpitch) < 1e-6:
            return float(kin.q[iq])
        return float(kin.q[iq] + (math.atan(slope) - pitch) / dpitch)

    # --- fallbacks and reporting -----------------------------------------------------------
    def _damping_torque(self, meas) -> np.ndarray:
        try:
            v = np.asarray(meas.v, float)[self._iv_motor]
            v = np.where(np.isfinite(v), v, 0.0)
        except Exception:          # malformed measurement
            v = np.zeros(self.cassie.nu)
        return np.clip(-self.settings.fallback_damping * v, -self.cassie.u_limit,
                       self.cassie.u_limit)

    def _command(self, u, status, fallback, t0, stop=False, detail="", timings=None):
        self.stats["statuses"][status] = self.stats["statuses"].get(status, 0) + 1
        timings = dict(timings or {})
        timings["total"] = time.perf_counter() - t0
        mpfc = getattr(self, "_mpfc_s", None)
        timings["osc"] = timings["total"] - (mpfc or 0.0)       # the runner's convention:
        if mpfc is not None:                                    # OSC cycle, MPFC solve
            timings["mpfc"] = mpfc
        self._debug.update(status=status)
        return Command(np.asarray(u, float), status=status, fallback=fallback,
                       timings=timings, stop=stop, detail=detail)


__all__ = ["WalkingController", "WalkingGains", "WalkingSettings", "footstep_height_lookup",
           "heading_footholds", "table_b1"]
