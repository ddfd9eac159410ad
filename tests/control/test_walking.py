"""The ALIP MPFC + OSC walking controller: bad input never raises (status, damped or
decayed torque, a stop when it cannot go on), standing and walking closed loops in MuJoCo
through the runner (slow)."""
import numpy as np
import pytest

from cfmpfc.control.protocol import Measurement, WalkCommand
from cfmpfc.control.walking import WalkingController, WalkingSettings, heading_footholds
from cfmpfc.models.cassie import load_cassie
from cfmpfc.sqp.cone_qp import ConeQpResult, ConeQpStatus
from cfmpfc.terrain import FootholdSet
from cfmpfc.terrain import terrain as builders


@pytest.fixture(scope="module")
def cassie():
    return load_cassie(springs=True)


def standing(cassie, t=0.0, footholds=None):
    q = cassie.nominal_configuration()
    return Measurement(t, q, np.zeros(cassie.nv), WalkCommand(),
                       builders.flat().footholds if footholds is None else footholds,
                       contact_forces=np.tile([0.0, 0.0, 80.0], (4, 1)))


class FailingSolver:
    """A solver whose every solve is unusable (or raises)."""

    def __init__(self, raises=False):
        self.raises = raises

    def solve(self, problem):
        if self.raises:
            raise FloatingPointError("kernel blew up")
        n = problem.n
        return ConeQpResult(ConeQpStatus.NUMERICAL_ERROR, np.full(n, np.nan), np.zeros(0),
                            np.zeros(n), np.zeros(0), 0, np.nan, np.inf, np.inf, np.inf,
                            np.inf, np.inf, {})


def test_non_finite_and_exploding_states_give_damping_then_stop(cassie):
    ctrl = WalkingController(cassie, WalkingSettings(stand_s=np.inf))
    meas = standing(cassie)
    ctrl.reset(0.0, meas)
    good = ctrl.step(0.0, meas)
    assert good.status == "standing" and not good.fallback and np.all(np.isfinite(good.u))
    for k, t in enumerate(np.arange(1, 40) * 1e-3):
        bad = standing(cassie, t)
        bad.v = np.zeros(cassie.nv)
        bad.v[cassie.v_index("left_knee")] = 2.0
        if k % 2:
            bad.q = bad.q.copy()
            bad.q[5] = np.nan                         # NaN in the state ...
        else:
            bad.v[0] = 1e3                            # ... or an exploding one
        cmd = ctrl.step(t, bad)
        assert cmd.status == "bad_state" and cmd.fallback and np.all(np.isfinite(cmd.u))
        if k % 2:
            k_knee = cassie.motor_names.index("left_knee")
            assert cmd.u[k_knee] == pytest.approx(-WalkingSettings().fallback_damping * 2.0)
        if cmd.stop:
            break
    assert cmd.stop and t >= WalkingSettings().bad_state_stop_s - 1e-9
    assert ctrl.step(t + 1e-3, standing(cassie, t + 1e-3)).status == "standing"   # recovers


@pytest.mark.parametrize("raises", [False, True])
def test_failed_qps_decay_the_last_good_torque_then_stop(cassie, raises):
    ctrl = WalkingController(cassie, WalkingSettings(stand_s=np.inf))
    meas = standing(cassie)
    ctrl.reset(0.0, meas)
    u0 = ctrl.step(0.0, meas).u
    ctrl.osc.solver = FailingSolver(raises)
    norms, cmd = [], None
    for t in np.arange(1, 80) * 1e-3:
        cmd = ctrl.step(t, standing(cassie, t))
        assert cmd.status == "qp_failed" and cmd.fallback and np.all(np.isfinite(cmd.u))
        norms.append(np.linalg.norm(cmd.u))
        if cmd.stop:
            break
    assert norms[0] == pytest.approx(np.linalg.norm(ctrl.osc.spring_damping(u0, meas.v)), rel=0.1)
    assert all(b < a for a, b in zip(norms, norms[1:]))                # decaying
    assert cmd.stop and ctrl.stats["qp_failures"] == len(norms)


def test_empty_footholds_are_a_status_not_an_exception(cassie):
    ctrl = WalkingController(cassie, WalkingSettings(stand_s=0.0, start_shift_s=0.05))
    meas = standing(cassie, footholds=FootholdSet())
    ctrl.reset(0.0, meas)
    statuses = set()
    for t in np.arange(0, 200) * 1e-3:
        cmd = ctrl.step(t, standing(cassie, t, FootholdSet()))
        assert np.all(np.isfinite(cmd.u)) and not cmd.stop
        statuses.add(cmd.status)
    assert "mpfc_no_footholds" in statuses
    assert ctrl.stats["mpfc_statuses"].get("no_footholds", 0) > 0


def test_heading_footholds_shrink_toward_risers_only():
    """Stairs up: each tread's front faces a higher tread (full shrink), its back a drop
    (the sole may overhang); a lone flat face is shrunk by the open amounts only."""
    stairs = builders.stairs(depth=0.27, rise=0.15, steps=3)
    out = heading_footholds(stairs.footholds, np.eye(3), riser=(0.1, 0.06), open_=(0.04, 0.0))
    lo, hi = out[1].bounding_box()
    src_lo, src_hi = stairs.footholds[1].bounding_box()
    assert hi[0] == pytest.approx(src_hi[0] - 0.1) and lo[0] == pytest.approx(src_lo[0])
    flat = builders.flat().footholds
    lo, hi = heading_footholds(flat, np.eye(3), (0.1, 0.06), (0.04, 0.0))[0].bounding_box()
    assert hi[0] == pytest.approx(flat[0].bounding_box()[1][0] - 0.04)
    yawed = heading_footholds(flat, builders_yaw(np.pi / 2))                # turned frame
    assert len(yawed) == 1 and yawed[0].area == pytest.approx(flat[0].area)



def _x_range_at(f, y: float = 0.0):
    """x extent of a foothold on the line y (by brute force on a fine grid)."""
    xs = np.linspace(-2.0, 6.0, 8001)                  # 1 mm
    inside = np.array([f.contains_xy([x, y]) for x in xs])
    return xs[inside].min(), xs[inside].max()


def test_heading_footholds_find_risers_in_a_turned_frame():
    """The heading frame turns with the robot: 8 deg off the stairs, the long treads'
    bounding boxes overlap along x, yet each tread still sees its riser ahead (the shrink
    along the heading is the one the straight frame gives, up to the turn's geometry)."""
    stairs = builders.stairs(depth=0.40, rise=0.15, steps=3)
    yaw = np.radians(8.0)
    R = builders_yaw(yaw)
    straight = heading_footholds(stairs.footholds, np.eye(3), riser=(0.1, 0.06),
                                 open_=(0.04, 0.0))
    turned = heading_footholds(stairs.footholds, R, riser=(0.1, 0.06), open_=(0.04, 0.0))
    for k in (1, 2):
        lo, hi = _x_range_at(straight[k])
        slo, shi = _x_range_at(stairs.footholds[k])
        assert hi == pytest.approx(shi - 0.1, abs=2e-3) and lo == pytest.approx(slo, abs=2e-3)
        # in the turned frame, along its x axis through the tread's middle
        tlo, thi = _x_range_at(turned[k], y=float(np.mean(turned[k].vertices[:, 1])))
        depth = (shi - slo) / np.cos(yaw)
        assert thi - tlo == pytest.approx(depth - 0.1, abs=3e-3)


def test_heading_footholds_roomy_shrink_only_where_the_tread_has_room():
    """The preferred (roomy) shrink applies on a 40 cm tread, the least one on a 27 cm
    tread where the preferred one would leave less than min_depth; behind a tread just
    climbed (a contiguous lower neighbour) the roomy rule keeps the heel on the tread."""
    kw = dict(riser=(0.1, 0.06), open_=(0.02, 0.0), drop=(0.04, 0.0),
              roomy=((0.14, 0.10), (0.04, 0.0), (0.04, 0.05)), min_depth=0.05)
    for depth, roomy in ((0.40, True), (0.27, False)):
        stairs = builders.stairs(depth=depth, rise=0.15, steps=3)
        out = heading_footholds(stairs.footholds, np.eye(3), **kw)
        lo, hi = _x_range_at(out[1])
        slo, shi = _x_range_at(stairs.footholds[1])
        front, back = (0.14, 0.05) if roomy else (0.1, 0.0)
        assert hi == pytest.approx(shi - front, abs=2e-3)
        assert lo == pytest.approx(slo + back, abs=2e-3)

def test_heading_footholds_keep_the_riser_clearance_across_a_wide_gap():
    """A camera's map leaves 24 cm across a riser where the builders leave 8 (each tread
    8 cm shorter at both ends here): with ``wide`` the shrunk edge keeps the clearance
    from the riser that the builders' footholds give (riser shrink + margin, the riser in
    the gap's middle), on the way up (the toe, a riser ahead) and stepping down (the
    shank, a riser behind); without it that side is an open edge."""
    from cfmpfc.terrain import ConvexFoothold
    margin, riser, open_ = 0.04, (0.15, 0.14), (0.04, 0.0)
    stairs = builders.stairs_up_down(depth=0.40, rise=0.15, steps=2, margin=margin)
    narrow = []
    for f in stairs.footholds:
        A = np.asarray(f.A, float)
        c = np.asarray(f.c, float) - 0.08 * (np.abs(A[:, 0]) > 0.5)
        narrow.append(ConvexFoothold.from_hform(f.normal, f.offset, A, c))
    kw = dict(riser=riser, open_=open_)
    exact = heading_footholds(stairs.footholds, np.eye(3), **kw)
    wide = heading_footholds(narrow, np.eye(3), wide=0.3, margin=margin, **kw)
    plain = heading_footholds(narrow, np.eye(3), **kw)
    ranges = [_x_range_at(f) for f in stairs.footholds]
    heights = [float(f.offset) for f in stairs.footholds]
    up = 1                                        # the first tread: a riser ahead
    down = 3                                      # the first tread down: a riser behind
    assert heights[down] < heights[2] and heights[up] > heights[0]
    nose = ranges[up][1] + margin
    for out in (exact, wide):                    # a riser ahead
        assert _x_range_at(out[up])[1] == pytest.approx(nose - margin - riser[0], abs=2e-3)
    assert _x_range_at(plain[up])[1] == pytest.approx(nose - 0.12 - open_[0], abs=2e-3)
    # a riser ahead beyond ``wide`` is an open edge again
    far = heading_footholds(narrow, np.eye(3), wide=0.2, margin=margin, **kw)
    assert _x_range_at(far[up])[1] == pytest.approx(nose - 0.12 - open_[0], abs=2e-3)
    foot = ranges[down][0] - margin              # the riser behind it
    for out in (exact, wide):
        assert _x_range_at(out[down])[0] == pytest.approx(foot + margin + riser[1], abs=2e-3)
    assert _x_range_at(plain[down])[0] == pytest.approx(foot + 0.12 + open_[1], abs=2e-3)


def builders_yaw(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_settings_validate():
    with pytest.raises(ValueError, match="rate_hz"):
        WalkingSettings(rate_hz=0.0)
    with pytest.raises(ValueError, match="unloaded_contact_damping"):
        WalkingSettings(unloaded_contact_damping=-1.0)
    with pytest.raises(ValueError, match="landed_hold_early"):
        WalkingSettings(landed_hold_early=float("nan"))
    with pytest.raises(ValueError, match="solver"):
        WalkingSettings(solver="gurobi")
    with pytest.raises(ValueError, match="toe_pitch"):
        WalkingSettings(toe_pitch="up")
    with pytest.raises(ValueError, match="early_touchdown_after"):
        WalkingSettings(early_touchdown_after=2.0)


# --- closed loops in MuJoCo through the runner (slow) ------------------------------------

def run_scene(name, seed=0, seconds=None, **settings):
    from cfmpfc.sim.runner import ClosedLoop, RunSettings
    from cfmpfc.sim.scenes import build_scene
    scene = build_scene(name, seed=seed, seconds=seconds)
    loop = ClosedLoop(scene.terrain, RunSettings(duration=scene.duration, commands=scene.commands,
                                                 stop_at_goal=scene.goal,
                                                 heading_gain=scene.heading_gain))
    return loop.run(WalkingController(loop.cassie, WalkingSettings(**settings)))


def assert_walked(record, min_distance):
    meta = record.meta
    assert meta["success"], f"{meta['reason']}: {meta['detail']}"
    assert record.q[-1, 0] - record.q[0, 0] >= min_distance
    assert record.touchdowns and all(td.on_foothold for td in record.touchdowns)


@pytest.mark.slow
def test_stands_in_double_stance():
    record = run_scene("flat", seconds=2.0, stand_s=np.inf)
    assert record.meta["reason"] == "timeout"              # ran out the time, no fall
    assert np.abs(record.q[:, 2] - record.q[0, 2]).max() < 0.04      # pelvis height held
    assert np.abs(record.q[-1, :2] - record.q[0, :2]).max() < 0.04   # and in place
    cassie = load_cassie(springs=True)
    from cfmpfc.models.cassie_kinematics import CassieKinematics
    kin = CassieKinematics(cassie).update(record.q[-1], record.v[-1])
    mid = 0.5 * (kin.foot_center(0) + kin.foot_center(1))
    assert kin.com[:2] == pytest.approx(mid[:2], abs=0.01)           # CoM over the feet
    assert np.abs(record.v[-1]).max() < 0.05                          # and at rest
    assert not record.touchdowns


@pytest.mark.slow
def test_walks_flat_ground_for_5_s():
    record = run_scene("flat", seconds=5.0)
    assert record.meta["reason"] == "timeout", record.meta["detail"]
    assert record.q[-1, 0] - record.q[0, 0] > 1.3                    # ~0.375 m/s after the start
    assert len(record.touchdowns) >= 10 and all(td.on_foothold for td in record.touchdowns)


@pytest.mark.slow
def test_walks_the_beam():
    assert_walked(run_scene("beam"), 8.0)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_crosses_table_5_1_stepping_stones(seed):
    assert_walked(run_scene("stones", seed=seed), 4.0)


@pytest.mark.slow
def test_walks_stairs_up_and_down():
    assert_walked(run_scene("stairs"), 3.0)


@pytest.mark.slow
def test_walks_40_cm_stairs_up_and_down():
    """The 40 x 15 cm stairs of section 7.1 (issue 14's scene) on ground truth: the toe
    keeps room before each riser and the heel stays on each tread just climbed."""
    assert_walked(run_scene("stairs40"), 3.7)


@pytest.mark.slow
def test_alip_filter_smooths_what_mpfc_sees_on_the_estimated_state():
    """Section 7.3 in the loop: on the invariant EKF's state the measured angular momentum
    jumps from cycle to cycle (impacts, velocity noise); the ALIP Kalman filter's state,
    which MPFC then sees, changes several times less per cycle, and the walk goes on."""
    from cfmpfc.commands.sim.mpfc import run_scene as run_sim
    from cfmpfc.sim.scenes import build_scene
    record, _ = run_sim(build_scene("flat", 0, None, 4.0), estimation=True, alip_filter=True)
    assert record.meta["reason"] == "timeout", record.meta["detail"]
    assert len(record.touchdowns) >= 8 and all(td.on_foothold for td in record.touchdowns)
    e = [d for d in record.debug if "alip_filtered" in d]
    assert len(e) > 2000                                     # every cycle while walking
    m = np.array([d["alip_measured"] for d in e])
    f = np.array([d["alip_filtered"] for d in e])
    same_stance = np.abs(np.diff(m[:, 0])) < 0.02            # leave out the stance changes
    jump_m = np.abs(np.diff(m[:, 2:], axis=0))[same_stance].mean(0)
    jump_f = np.abs(np.diff(f[:, 2:], axis=0))[same_stance].mean(0)
    assert np.all(jump_f < 0.3 * jump_m), (jump_f, jump_m)   # measured: 6x smaller
    assert np.abs(f[:, :2] - m[:, :2]).max() < 0.01          # CoM position: trusted


def test_foot_load_reads_the_measured_normal_forces():
    """The load that gates the early touchdown and the unloaded-foot damping: the sum of
    a foot's two normal forces; without a usable measurement, the caller's default."""
    from types import SimpleNamespace
    f = np.zeros((4, 3))
    f[:, 2] = [10.0, 20.0, 30.0, 45.0]
    load = WalkingController._foot_load
    assert load(SimpleNamespace(contact_forces=f), 0) == 30.0
    assert load(SimpleNamespace(contact_forces=f), 1) == 75.0
    assert load(SimpleNamespace(contact_forces=None), 1) == 0.0
    bad = f.copy()
    bad[0, 2] = np.nan
    assert load(SimpleNamespace(contact_forces=bad), 1, np.inf) == np.inf


def _tick(ctl, cassie, t, swing_load):
    """One 1 kHz tick on the standing state; the stance foot carries 300 N, the other
    foot ``swing_load``."""
    f = np.zeros((4, 3))
    f[:, 2] = swing_load / 2
    f[2 * ctl.stance_foot:2 * ctl.stance_foot + 2, 2] = 150.0
    ctl.step(t, Measurement(t, cassie.nominal_configuration(), np.zeros(cassie.nv),
                            WalkCommand(), builders.flat().footholds, contact_forces=f))


@pytest.mark.parametrize("hold, lead, held", [(True, 0.05, True), (False, 0.05, False),
                                              (True, 0.02, False)])
def test_a_swing_foot_that_lands_early_inside_the_window_has_its_height_held(
        cassie, hold, lead, held):
    """A swing foot loaded in the last ``early_touchdown_window`` before the planned
    touchdown keeps MPFC's timing (no early touchdown). With ``landed_hold``, when it
    lands more than ``landed_hold_early`` (35 ms) before that time, its height reference
    is its footstep's, at rest, while x and y follow the swing plan. Otherwise the whole
    reference follows the swing polynomial through the contact."""
    from cfmpfc.models.cassie_kinematics import CassieKinematics
    ctl = WalkingController(cassie, WalkingSettings(landed_hold=hold))
    ctl.reset(0.0, standing(cassie))
    t = 0.0
    while ctl.phase != "single":
        t += 1e-3
        _tick(ctl, cassie, t, 0.0)
        assert t < 2.0
    while t < ctl._planned_touchdown() - lead:            # unloaded swing
        t += 1e-3
        _tick(ctl, cassie, t, 0.0)
    swing = 1 - ctl.stance_foot
    kin = CassieKinematics(cassie).update(cassie.nominal_configuration(), np.zeros(cassie.nv))
    offset = kin.ankle_pos[swing] - kin.foot_point(swing)
    R, out = kin.R_yaw.T, ctl.swing_out
    for k in range(int(lead * 1e3) - 10):                 # it lands `lead` early
        t += 1e-3
        _tick(ctl, cassie, t, 200.0 if k == 0 else 0.0)  # (and then bounces)
        assert ctl.phase == "single" and ctl.stats["early_touchdowns"] == 0
        assert ctl.stats["landed_holds"] == int(held)
        p, v, a = ctl.swing.evaluate(t - ctl.t_liftoff)
        planned = R @ (p + offset - ctl.p_stance)
        assert np.allclose(out.y_des[:2], planned[:2], atol=1e-9)   # x, y: the plan
        held_z = ctl.swing.target[2] + offset[2] - ctl.p_stance[2]
        if held:
            assert out.y_des[2] == pytest.approx(held_z, abs=1e-12)
            assert out.yd_des[2] == 0 and out.ydd_des[2] == 0
            assert np.allclose(out.yd_des[:2], (R @ v)[:2], atol=1e-9)
        else:
            assert out.y_des[2] == pytest.approx(planned[2], abs=1e-12)
            if k == 0:                                    # the plan is still above its end
                assert out.y_des[2] - held_z > 1e-4
