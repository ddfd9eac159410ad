"""The CF-MPFC walker without MuJoCo (the gait initiation sway off; its closed-loop test is
tests/control/test_cfmpfc_start.py): planner timing (ideal, and real time delayed by the
measured compute time of a fake planner with a known delay), faults that keep the plan in
force, bad measurements, an expired plan, footholds eroded for the foot, and settings."""
import numpy as np
import pytest

from cfmpfc.control.cfmpfc import CfmpfcTick
from cfmpfc.control.cfmpfc_walker import (CfmpfcWalker, CfmpfcWalkerSettings,
                                          foot_centre_footholds, grown_clearance_query)
from cfmpfc.control.protocol import Measurement
from cfmpfc.models.cassie import load_cassie
from cfmpfc.terrain import terrain as T
from cfmpfc.transcription.cascaded import CascadedPlan, CascadedSettings
from cfmpfc.transcription.reference import TerrainDistance
from cfmpfc.transcription.whole_body_layout import Trajectory


@pytest.fixture(scope="module")
def cassie():
    return load_cassie()


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class FakePlanner:
    """CfMpfc's interface; each tick costs ``delay`` s on the fake clock and returns a
    standing plan from the tick's time, numbered in ``footsteps[0, 0]``. ``script`` maps a
    tick index to a fault: "fail" (solver_failed, previous plan), "nan" (a NaN plan),
    "raise"."""

    def __init__(self, cassie, clock, delay, script=None):
        self.cassie, self.clock, self.delay = cassie, clock, delay
        self.script = script or {}
        self.nlp = type("Nlp", (), {})()
        self.nlp.cassie = cassie
        self.nlp.wb = type("Wb", (), {})()
        self.nlp.settings = CascadedSettings()
        self.nlp.wb.settings = self.nlp.settings.whole_body
        self.calls, self.plan = [], None
        self.q = cassie.nominal_configuration()
        self.eq = cassie.static_equilibrium(self.q)

    def reset(self):
        self.plan = None

    def make_plan(self, t, index):
        K = 16
        tr = Trajectory(t + 0.05 * np.arange(K + 1), np.tile(self.q, (K + 1, 1)),
                        np.zeros((K + 1, self.cassie.nv)), np.tile(self.eq.lambda_c, (K, 1)),
                        np.tile(self.eq.lambda_h, (K, 1)), np.tile(self.eq.u, (3, 1)),
                        np.ones((K + 1, 4), bool))
        steps = np.zeros((4, 3))
        steps[0, 0] = index
        return CascadedPlan(tr, steps, np.zeros(4), np.zeros((2, 4)), (0, 0, 0), 0, 0)

    def step(self, t, q, v, footholds, iterations=None):
        index = len(self.calls)
        self.calls.append((t, footholds))
        self.clock.now += self.delay
        fault = self.script.get(index)
        if fault == "raise":
            raise RuntimeError("planner bug")
        if fault == "fail":
            return CfmpfcTick("solver_failed", self.plan, None, self.plan is not None, "SQP failed")
        plan = self.make_plan(t, index)
        if fault == "nan":
            plan.trajectory.q[3, 9] = np.nan
            return CfmpfcTick("ok", plan, None, False, "")
        self.plan = plan
        return CfmpfcTick("ok", plan, None, False, "")


def measurement(cassie, t, footholds=None, q=None):
    q = cassie.nominal_configuration() if q is None else q
    return Measurement(t, q, np.zeros(cassie.nv),
                       footholds=T.flat().footholds if footholds is None else footholds)


def drive(walker, cassie, t_end, dt=5e-4, meas=None):
    """Run the walker's 2 kHz cycle on a fixed measurement; (times, plan index in force,
    commands)."""
    walker.reset(0.0, meas(0.0) if meas else measurement(cassie, 0.0))
    times, index, cmds = [], [], []
    for i in range(int(round(t_end / dt))):
        t = i * dt
        cmd = walker.step(t, meas(t) if meas else measurement(cassie, t))
        times.append(t)
        cur = walker._in_force
        index.append(None if cur is None else int(cur.plan.footsteps[0, 0]))
        cmds.append(cmd)
    return np.array(times), index, cmds


@pytest.mark.parametrize("timing", ["ideal", "realtime"])
def test_plans_take_effect_after_their_compute_time(cassie, timing):
    clock = FakeClock()
    delay = 0.012
    planner = FakePlanner(cassie, clock, delay)
    walker = CfmpfcWalker(planner, cassie,
                          CfmpfcWalkerSettings(planner_hz=20.0, timing=timing, start_sway_s=0.0),
                          clock=clock)
    times, index, cmds = drive(walker, cassie, 0.3)
    # the cold start (index 0) is solved at reset, before walking, and in force at once
    assert planner.calls[0][0] == 0.0 and index[0] is not None
    ticks = [t for t, _ in planner.calls[1:]]
    assert np.allclose(ticks, 0.05 * np.arange(1, len(ticks) + 1), atol=1e-9)   # 20 Hz
    for k, tk in enumerate(ticks, start=1):                 # plan k was computed at tk
        lag = delay if timing == "realtime" else 0.0
        before = times < tk + lag - 1e-9
        after = (times >= tk + lag - 1e-9) & (times < tk + 0.05 - 1e-9)
        assert all(index[i] == k for i in np.flatnonzero(after)), (k, timing)
        assert all(index[i] < k for i in np.flatnonzero(before)), (k, timing)
    assert all(c.status == "ok" and not c.fallback for c in cmds)


def test_as_fast_as_it_solves(cassie):
    clock = FakeClock()
    planner = FakePlanner(cassie, clock, 0.0173)
    walker = CfmpfcWalker(planner, cassie, CfmpfcWalkerSettings(planner_hz=None, timing="realtime",
                                                                start_sway_s=0.0),
                          clock=clock)
    drive(walker, cassie, 0.2)
    ticks = np.array([t for t, _ in planner.calls[1:]])
    # each tick starts at the first 2 kHz cycle after the previous plan took effect
    assert np.all(np.diff(ticks) >= 0.0173 - 1e-9) and np.all(np.diff(ticks) <= 0.0173 + 5e-4 + 1e-9)


def test_faults_keep_the_plan_in_force_and_say_so(cassie):
    clock = FakeClock()
    planner = FakePlanner(cassie, clock, 0.0, script={2: "fail", 3: "nan", 4: "raise"})
    walker = CfmpfcWalker(planner, cassie, CfmpfcWalkerSettings(planner_hz=20.0, start_sway_s=0.0),
                          clock=clock)
    times, index, cmds = drive(walker, cassie, 0.3)
    status_at = {round(t, 4): c.status for t, c in zip(times, cmds)}
    assert status_at[0.05] == "ok" and index[int(0.05 / 5e-4)] == 1
    assert status_at[0.1] == "solver_failed" and index[int(0.1 / 5e-4)] == 1
    assert status_at[0.15] == "plan_invalid" and index[int(0.15 / 5e-4)] == 1
    assert status_at[0.2] == "planner_error" and index[int(0.2 / 5e-4)] == 1   # a status
    assert index[int(0.25 / 5e-4)] == 5                    # and the next tick plans again
    for c in cmds:                                         # always a finite torque
        assert np.all(np.isfinite(c.u)) and c.u.shape == (10,)
    # the torque on the kept plan is still the plan's PD + feedforward
    ok = [c for t, c in zip(times, cmds) if 0.1 < t < 0.15]
    assert all(not c.fallback for c in ok)


def test_bad_measurement_decays_and_stops(cassie):
    clock = FakeClock()
    planner = FakePlanner(cassie, clock, 0.0)
    walker = CfmpfcWalker(planner, cassie, CfmpfcWalkerSettings(planner_hz=20.0, start_sway_s=0.0),
                          clock=clock)
    good = measurement(cassie, 0.0)

    def meas(t):
        if t < 0.1:
            return good
        q = good.q.copy()
        q[9] = np.nan
        return Measurement(t, q, good.v, footholds=good.footholds)

    times, _, cmds = drive(walker, cassie, 0.15, meas=meas)
    bad = [c for t, c in zip(times, cmds) if t >= 0.1]
    assert all(c.status == "bad_measurement" and c.fallback for c in bad)
    norms = [np.linalg.norm(c.u) for c in bad]
    assert norms[-1] < norms[0] and all(np.isfinite(norms))
    stops = [t for t, c in zip(times, cmds) if c.stop]
    assert stops and stops[0] >= 0.0995 + 0.02 - 1e-9        # max_bad_s after the last good one


def test_plan_running_out_is_held_then_stops(cassie):
    clock = FakeClock()
    planner = FakePlanner(cassie, clock, 0.0, script={k: "fail" for k in range(1, 100)})
    walker = CfmpfcWalker(planner, cassie, CfmpfcWalkerSettings(planner_hz=20.0, start_sway_s=0.0),
                          clock=clock)
    times, _, cmds = drive(walker, cassie, 1.1)
    # the cold-start plan ends at 0.8 s; then its last knot is held for max_expired_s
    late = [c for t, c in zip(times, cmds) if 0.81 < t < 0.99]
    assert all(c.status == "plan_expired" and c.fallback and not c.stop for c in late)
    assert any(c.stop for t, c in zip(times, cmds) if t > 1.0)


def test_footholds_eroded_for_the_foot_and_clearance_grown():
    blocks = T.blocks(0.2)
    eroded = foot_centre_footholds(blocks.footholds, 0.08, 0.05)
    # ground, block, ground: the sides facing the block are risers, the others open
    (g0, b, g1), (e0, eb, e1) = blocks.footholds, eroded
    x = lambda f: (f.vertices[:, 0].min(), f.vertices[:, 0].max())      # noqa: E731
    assert x(e0) == pytest.approx((x(g0)[0] + 0.05, x(g0)[1] - 0.08))
    assert x(eb) == pytest.approx((x(b)[0] + 0.05, x(b)[1] - 0.05))
    assert x(e1) == pytest.approx((x(g1)[0] + 0.08, x(g1)[1] - 0.05))
    assert eb.vertices[:, 1].max() == pytest.approx(b.vertices[:, 1].max())
    assert foot_centre_footholds(None, 0.08) is None          # passed on: the planner reports it
    # the roomy erosions on treads deep enough for them (the 1.2 m ground either side), the
    # least on a short tread (a 45 cm stone before a higher one)
    roomy = foot_centre_footholds(blocks.footholds, 0.08, 0.05, (0.14, 0.20), 0.3)
    assert x(roomy[0]) == pytest.approx((x(g0)[0] + 0.05, x(g0)[1] - 0.14))
    assert x(roomy[2]) == pytest.approx((x(g1)[0] + 0.20, x(g1)[1] - 0.05))
    stone = T.Terrain("two", (T.Box([0.0, 0.0, -0.5], [0.53, 0.5, 1.0]),
                              T.Box([0.6, 0.0, -0.45], [0.53, 0.5, 1.0])), goal_x=1.0, margin=0.04)
    s0 = stone.footholds[0]
    assert x(foot_centre_footholds(stone.footholds, 0.08, 0.05, (0.14, 0.20), 0.3)[0]) == \
        pytest.approx((x(s0)[0] + 0.05, x(s0)[1] - 0.08))
    td = TerrainDistance(blocks)
    grown = grown_clearance_query(td, 0.03)
    beside = np.array([[0.48, 0.0, 0.1]])                    # 2 cm before the block's face
    above = np.array([[1.0, 0.0, 0.25]])                     # 5 cm over its top
    assert td.distance(beside)[0][0] == pytest.approx(0.02)
    assert grown.distance(beside)[0][0] == pytest.approx(-0.01)
    assert grown.distance(above)[0][0] == pytest.approx(td.distance(above)[0][0])
    assert td.half[1, 0] == pytest.approx(0.6)                # the original is untouched
    behind = grown_clearance_query(td, 0.03, behind=0.07)    # the block's far face: 10 cm
    past = np.array([[1.7 + 0.05, 0.0, 0.1]])                # 5 cm past it, under its top
    assert td.distance(past)[0][0] == pytest.approx(0.05)
    assert behind.distance(past)[0][0] == pytest.approx(-0.05)
    assert behind.distance(beside)[0][0] == pytest.approx(-0.01)    # the near face: 3 cm
    # behind_drop only past a far face with a drop beyond it: the block's, not the first
    # ground's (the block is beyond it) nor a stone's (a gap, then one 5 cm higher)
    drop = grown_clearance_query(td, 0.03, 0.07, 0.05)
    assert drop.half[1, 0] == pytest.approx(0.6 + 0.03 + 0.06)
    assert drop.half[0, 0] == pytest.approx(td.half[0, 0] + 0.03 + 0.035)
    stones = grown_clearance_query(TerrainDistance(stone), 0.03, 0.07, 0.05)
    assert stones.half[:, 0] == pytest.approx(0.265 + 0.03 + 0.035)


def test_roomy_erosion_behind_grows_with_the_riser():
    """Below a riser the back keeps ``back_per_rise`` times the riser's height, but never
    less than the roomy back (a 20 cm block: 0.20; a 30 cm one: 0.30); a short tread
    keeps the least erosion whatever the riser."""
    x = lambda f: (f.vertices[:, 0].min(), f.vertices[:, 0].max())      # noqa: E731
    for height, back in ((0.20, 0.20), (0.30, 0.30)):
        blocks = T.blocks(height)
        (g0, b, g1) = blocks.footholds
        e0, eb, e1 = foot_centre_footholds(blocks.footholds, 0.08, 0.05, (0.14, 0.20), 0.3,
                                           back_per_rise=1.0)
        assert x(e1) == pytest.approx((x(g1)[0] + back, x(g1)[1] - 0.05))
        assert x(eb) == pytest.approx((x(b)[0] + 0.05, x(b)[1] - 0.05))
        assert x(e0) == pytest.approx((x(g0)[0] + 0.05, x(g0)[1] - 0.14))
        plain = foot_centre_footholds(blocks.footholds, 0.08, 0.05, (0.14, 0.20), 0.3)
        assert x(plain[2])[0] == pytest.approx(x(g1)[0] + 0.20)         # the rule is opt-in
    stones = T.Terrain("two", (T.Box([0.0, 0.0, -0.2], [0.53, 0.5, 1.0]),
                               T.Box([0.6, 0.0, -0.5], [0.53, 0.5, 1.0])), goal_x=1.0, margin=0.04)
    s0, s1 = stones.footholds
    e0, e1 = foot_centre_footholds(stones.footholds, 0.08, 0.05, (0.14, 0.20), 0.3,
                                   back_per_rise=1.0)
    assert x(e1)[0] == pytest.approx(x(s1)[0] + 0.08)   # a short stone below a 30 cm riser
    with pytest.raises(ValueError, match="roomy_back_per_rise"):
        CfmpfcWalkerSettings(roomy_back_per_rise=float("nan"))


def test_stair_treads_keep_the_heel_from_the_riser_behind_and_the_clearance_lets_it_land():
    """27 x 15 cm stairs: a tread stepped down onto keeps ``stair`` from the riser right
    behind it where no roomy erosion fits; a stone with a higher one across a gap, and the
    ground below a block (roomy), do not change. The clearance grows past a drop onto such a
    tread by ``behind_tread`` only, past a drop onto deep ground by ``behind_drop``."""
    x = lambda f: (f.vertices[:, 0].min(), f.vertices[:, 0].max())      # noqa: E731
    stairs = T.stairs_up_down(0.27, 0.15, steps=2, landing=1.0)
    args = (0.08, 0.05, (0.19, 0.25), 0.30, 1.0)
    plain = foot_centre_footholds(stairs.footholds, *args)
    kept = foot_centre_footholds(stairs.footholds, *args, stair=0.12)
    heights = [round(float(f.vertices[0, 2]), 3) for f in stairs.footholds]
    down = [k for k in range(1, len(heights) - 1) if heights[k - 1] > heights[k]]
    assert down                                             # the treads of the way down
    for k, (f, p, e) in enumerate(zip(stairs.footholds, plain, kept)):
        if k in down:
            assert x(p)[0] == pytest.approx(x(f)[0] + 0.08)
            assert x(e) == pytest.approx((x(f)[0] + 0.12, x(p)[1]))
        else:
            assert x(e) == pytest.approx(x(p))
    stone = T.Terrain("two", (T.Box([0.0, 0.0, -0.2], [0.53, 0.5, 1.0]),
                              T.Box([0.6, 0.0, -0.5], [0.53, 0.5, 1.0])), goal_x=1.0, margin=0.04)
    for a, b in zip(foot_centre_footholds(stone.footholds, *args),
                    foot_centre_footholds(stone.footholds, *args, stair=0.12)):
        assert x(a) == pytest.approx(x(b))
    blocks = T.blocks(0.2)
    for a, b in zip(foot_centre_footholds(blocks.footholds, *args),
                    foot_centre_footholds(blocks.footholds, *args, stair=0.12)):
        assert x(a) == pytest.approx(x(b))
    # clearance: the landing (a drop onto a tread) and the last tread (onto deep ground)
    td = TerrainDistance(stairs)
    grown = grown_clearance_query(td, 0.03, 0.0, 0.12, behind_tread=0.05)
    uncapped = grown_clearance_query(td, 0.03, 0.0, 0.12)
    far = lambda q: q.center[:, 0] + q.half[:, 0]            # noqa: E731
    landing = int(np.argmax(td.top))
    last = len(td.top) - 2                                   # the lowest tread, before the ground
    assert far(grown)[landing] == pytest.approx(far(td)[landing] + 0.03 + 0.05)
    assert far(uncapped)[landing] == pytest.approx(far(td)[landing] + 0.03 + 0.12)
    assert far(grown)[last] == pytest.approx(far(td)[last] + 0.03 + 0.12)
    blocks_td = TerrainDistance(blocks)
    assert np.allclose(grown_clearance_query(blocks_td, 0.03, 0.0, 0.12, behind_tread=0.05).half,
                       grown_clearance_query(blocks_td, 0.03, 0.0, 0.12).half)
    with pytest.raises(ValueError, match="foot_margin_stair"):
        CfmpfcWalkerSettings(foot_margin_stair=-0.1)
    with pytest.raises(ValueError, match="swing_margin_tread"):
        CfmpfcWalkerSettings(swing_margin_tread=float("nan"))


def test_settings_are_validated():
    with pytest.raises(ValueError, match="timing"):
        CfmpfcWalkerSettings(timing="fast")
    with pytest.raises(ValueError, match="planner_hz"):
        CfmpfcWalkerSettings(planner_hz=None, timing="ideal")
    with pytest.raises(ValueError, match="iterations"):
        CfmpfcWalkerSettings(iterations=0)
    with pytest.raises(ValueError, match="foot_margin_x"):
        CfmpfcWalkerSettings(foot_margin_x=-0.1)
    with pytest.raises(ValueError, match="rate_hz"):
        CfmpfcWalkerSettings(rate_hz=0.0)
    with pytest.raises(ValueError, match="start_sway_s"):
        CfmpfcWalkerSettings(start_sway_s=-0.1)
    CfmpfcWalkerSettings(swing_margin=0.0, swing_margin_behind=0.0)      # margins may be 0
