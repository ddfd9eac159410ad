"""The closed-loop runner: rates and zero-order hold, planner timing through the runner,
fall and fault reasons, touchdowns, the standing controller, and the record file."""
import math

import numpy as np
import pinocchio as pin
import pytest

from cfmpfc.control.protocol import Command, PlannerSchedule
from cfmpfc.control.standing import StandingController, ZeroTorqueController
from cfmpfc.sim.record import Record, summarize, yaw_frame_velocity
from cfmpfc.sim.runner import (FALL_REASONS, ClosedLoop, CommandSchedule, Faults,
                               FallCriteria, Push, RunSettings)
from cfmpfc.terrain import Box, Terrain, flat


@pytest.fixture(scope="module")
def loop():
    return ClosedLoop(flat(), RunSettings(duration=1.0, stop_at_goal=False))


def with_settings(loop, **changes):
    """The same plant with other run settings (no MuJoCo rebuild)."""
    import dataclasses
    loop.settings = dataclasses.replace(RunSettings(duration=1.0, stop_at_goal=False),
                                        **changes)
    return loop


class Counting:
    """Records when it is called; its torque is the call index (on one joint)."""

    def __init__(self, rate_hz):
        self.rate_hz, self.calls, self.resets = rate_hz, [], 0

    def reset(self, t, m):
        self.resets += 1

    def step(self, t, m):
        self.calls.append(t)
        u = np.zeros(10)
        u[0] = len(self.calls)
        return Command(u, timings={"fake": 1e-6 * len(self.calls)})

    def debug(self):
        return {"n": len(self.calls)} if len(self.calls) % 10 == 1 else {}


@pytest.mark.parametrize("rate", [2000.0, 1000.0, 300.0, 100.0])
def test_controller_called_at_its_rate_with_zero_order_hold(loop, rate):
    with_settings(loop, duration=0.2)
    ctrl = Counting(rate)
    rec = loop.run(ctrl)
    dt = loop.sim.timestep
    expected = np.array([math.ceil(k / rate / dt - 1e-6) * dt for k in range(10 ** 5)])
    expected = expected[expected < 0.2 - 1e-9]
    assert ctrl.resets == 1
    assert np.allclose(ctrl.calls, expected, atol=1e-12)
    assert np.allclose(rec.t, expected)
    assert rec.u[:, 0] == pytest.approx(np.arange(1, len(expected) + 1))   # held per tick
    assert rec.timings["fake"] == pytest.approx(1e-6 * np.arange(1, len(expected) + 1))
    assert [d["n"] for d in rec.debug] == list(range(1, len(expected) + 1, 10))
    assert rec.meta["reason"] == "duration" and rec.success
    assert rec.meta["sim_s"] == pytest.approx(0.2)


class DelayedPlanner:
    """A 1 kHz tracker whose 'plans' come from a 100 Hz planner of known compute time.

    The torque on joint 0 is the index of the plan in force (-1 before the first)."""

    rate_hz = 1000.0

    def __init__(self, timing, compute_s):
        self.schedule = PlannerSchedule(100.0, timing)
        self.compute_s, self.plans = compute_s, 0

    def reset(self, t, m):
        self.schedule.reset()

    def step(self, t, m):
        if self.schedule.due(t):
            self.schedule.submit(t, self.plans, self.compute_s)
            self.plans += 1
        plan = self.schedule.current(t)
        u = np.zeros(10)
        u[0] = -1 if plan is None else plan
        return Command(u)


@pytest.mark.parametrize("timing", ["ideal", "realtime"])
def test_planner_delays_act_through_the_runner(loop, timing):
    with_settings(loop, duration=0.1)
    compute = 0.0032
    rec = loop.run(DelayedPlanner(timing, compute))
    delay = 0.0 if timing == "ideal" else compute
    for k in range(10):                     # plan k is in force from 10 k ms + delay on
        t_on = k * 0.01 + delay
        before = rec.t < t_on - 1e-9
        after = (rec.t >= t_on - 1e-9) & (rec.t < t_on + 0.01 - 1e-9)
        assert np.all(rec.u[after, 0] == k)
        assert np.all(rec.u[before, 0] < k)
    if timing == "realtime":                # the first tick has no plan yet
        assert np.all(rec.u[rec.t < compute - 1e-9, 0] == -1)


def test_zero_torque_is_a_fall_with_its_reason(loop):
    with_settings(loop, duration=2.0)
    rec = loop.run(ZeroTorqueController())
    assert not rec.success and rec.reason in ("pelvis_low", "non_foot_contact")
    assert rec.meta["sim_s"] < 1.0
    # with the pelvis-height check off, the links now hit the ground: a non-foot contact
    with_settings(loop, duration=3.0, falls=FallCriteria(min_pelvis_height=0.0, max_tilt=3.2))
    rec = loop.run(ZeroTorqueController())
    assert rec.reason == "non_foot_contact", rec.meta["detail"]
    assert "touches the terrain" in rec.meta["detail"]


def test_nan_faults_end_with_their_reasons(loop):
    cassie = loop.cassie
    with_settings(loop, duration=0.5, faults=Faults(nan_measurement_at=0.1))
    rec = loop.run(StandingController(cassie))
    assert rec.reason == "controller_stop" and "non-finite" in rec.meta["detail"]
    assert 0.1 <= rec.meta["sim_s"] < 0.15
    assert rec.fallback[rec.t >= 0.1].all() and not rec.fallback[rec.t < 0.1].any()

    class Naive(StandingController):          # passes NaN straight through
        def step(self, t, m):
            return Command(self.u_ff + 0.0 * np.sum(m.q))

    rec = loop.run(Naive(cassie))
    assert rec.reason == "non_finite_command"
    assert rec.meta["sim_s"] == pytest.approx(0.1, abs=1e-3)
    with_settings(loop, duration=0.5, faults=Faults(nan_state_at=0.2))
    rec = loop.run(StandingController(cassie))
    assert rec.reason == "non_finite_state"
    assert rec.meta["sim_s"] == pytest.approx(0.2, abs=1e-3)


def test_controller_exception_and_stop_end_the_run(loop):
    class Raises(Counting):
        def step(self, t, m):
            if t > 0.05:
                raise RuntimeError("solver exploded")
            return super().step(t, m)

    with_settings(loop, duration=0.5)
    rec = loop.run(Raises(1000.0))
    assert rec.reason == "controller_error" and "solver exploded" in rec.meta["detail"]

    class Stops(Counting):
        def step(self, t, m):
            cmd = super().step(t, m)
            cmd.stop, cmd.detail = t >= 0.02, "cannot go on"
            return cmd

    rec = loop.run(Stops(1000.0))
    assert rec.reason == "controller_stop" and rec.meta["detail"] == "cannot go on"
    assert rec.t[-1] == pytest.approx(0.02)


def test_footholds_emptied_and_commands_change(loop):
    seen = []

    class Sees(Counting):
        def step(self, t, m):
            seen.append((t, len(m.footholds), m.command.v_des[0], m.command.yaw_rate))
            return super().step(t, m)

    schedule = CommandSchedule([(0.0, 0.3, 0.0, 0.0), (0.1, 0.5, 0.0, 0.2)])
    with_settings(loop, duration=0.2, commands=schedule, faults=Faults(empty_footholds_at=0.15))
    rec = loop.run(Sees(1000.0))
    seen = np.array(seen)
    assert np.all(seen[seen[:, 0] < 0.15, 1] == len(loop.terrain.footholds))
    assert np.all(seen[seen[:, 0] >= 0.15, 1] == 0)
    assert np.all(seen[seen[:, 0] < 0.1, 2] == 0.3) and np.all(seen[seen[:, 0] >= 0.1, 3] == 0.2)
    assert rec.command[:, 0] == pytest.approx(seen[:, 2])


def test_heading_hold_steers_the_yaw_rate(loop):
    """Started 0.2 rad off the +x heading: the operator commands 0.2 * gain back."""
    seen = []

    class Sees(Counting):
        def step(self, t, m):
            seen.append(m.command.yaw_rate)
            return Command(np.zeros(10))

    q0 = loop.cassie.nominal_configuration()
    q0[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(0, 0, 0.2)).coeffs()
    with_settings(loop, duration=0.01, heading_gain=1.5,
                  commands=CommandSchedule.constant((0.3, 0.0), yaw_rate=0.1))
    loop.run(Sees(1000.0), q0=q0)
    assert seen[0] == pytest.approx(0.1 - 1.5 * 0.2, abs=1e-9)
    with_settings(loop, duration=0.01)
    seen.clear()
    loop.run(Sees(1000.0), q0=q0)
    assert seen[0] == 0.0                                    # no gain: the schedule only


@pytest.mark.slow
def test_standing_stands_three_seconds_and_pushes(loop):
    cassie = loop.cassie
    with_settings(loop, duration=3.0)
    rec = loop.run(StandingController(cassie))
    assert rec.success and rec.reason == "duration"
    q0 = rec.q[0]
    assert np.abs(rec.q[:, 2] - q0[2]).max() < 0.01
    assert np.linalg.norm(rec.q[-1, :2] - q0[:2]) < 0.05
    assert rec.touchdowns == []                   # both feet stay down
    fz = rec.contact_forces[-1, :, 2]
    assert np.all(fz > 0) and fz.sum() == pytest.approx(cassie.total_mass * 9.81, rel=0.02)
    # moderate pushes (forward, sideways) are rejected, a large sideways push knocks it over
    for impulse in ((8.0, 0, 0), (0, 8.0, 0)):
        with_settings(loop, duration=3.0, faults=Faults(pushes=(Push(0.5, impulse),)))
        rec = loop.run(StandingController(cassie))
        assert rec.success, rec.meta["detail"]
        moved = np.abs(rec.q[:, :2] - q0[:2]).max(0)
        assert moved.max() > 0.02                                  # it was pushed
        assert np.linalg.norm(rec.q[-1, :2] - q0[:2]) < 0.03       # and came back
        assert np.abs(rec.v[-1, :3]).max() < 0.05
    with_settings(loop, duration=2.0, faults=Faults(pushes=(Push(0.5, (0, 40.0, 0)),)))
    rec = loop.run(StandingController(cassie))
    assert rec.reason in FALL_REASONS and rec.reason != "timeout"
    assert 0.5 < rec.meta["sim_s"] < 1.5


def test_touchdowns_on_and_off_the_surfaces():
    """Dropped 5 cm onto a platform: touchdowns on the surface and in the foothold.
    Dropped into a gap onto the ground below: a foot off every surface."""
    platform = Terrain("platform", (Box([0, 0, -0.25], [1.0, 1.0, 0.5]),), goal_x=5.0,
                       start=np.array([0.0, 0.0, 0.05]))
    loop = ClosedLoop(platform, RunSettings(duration=0.4))
    rec = loop.run(StandingController(loop.cassie))
    assert rec.reason == "timeout"
    # one touchdown per foot: the bounces after landing are not new touchdowns
    assert sorted(td.foot for td in rec.touchdowns) == ["left", "right"]
    for td in rec.touchdowns:       # before free fall lands (the feedforward extends the legs)
        assert 0.005 < td.t <= math.sqrt(2 * 0.05 / 9.81)
    for td in rec.touchdowns:
        assert td.on_surface and td.on_foothold and abs(td.point[2]) < 0.01
    gap = Terrain("gap", (Box([-0.75, 0, -0.1], [1.0, 1.0, 0.2]),
                          Box([0.75, 0, -0.1], [1.0, 1.0, 0.2])), goal_x=5.0,
                  start=np.array([0.0, 0.0, 0.0]))
    loop = ClosedLoop(gap, RunSettings(duration=1.0))
    rec = loop.run(StandingController(loop.cassie))
    assert rec.reason == "foot_off_footholds", rec.meta["detail"]
    assert not rec.touchdowns[-1].on_surface
    assert rec.touchdowns[-1].point[2] == pytest.approx(-0.2, abs=0.01)


def test_goal_line_is_success():
    """Pushed forward over a goal line 2 cm ahead: success, the run ends there."""
    loop = ClosedLoop(flat(goal_x=0.02), RunSettings(duration=2.0, faults=Faults(
        pushes=(Push(0.0, (8.0, 0, 0)),))))
    rec = loop.run(StandingController(loop.cassie))
    assert rec.reason == "goal" and rec.success
    assert rec.q[-1, 0] == pytest.approx(0.02, abs=0.002) and rec.meta["sim_s"] < 1.0


def test_record_round_trip_and_summary(loop, tmp_path):
    with_settings(loop, duration=0.3, commands=CommandSchedule.constant((0.2, 0.1)))
    rec = loop.run(Counting(500.0))
    n, on = len(rec.touchdowns), sum(td.on_foothold for td in rec.touchdowns)
    rec.touchdowns.append(__import__("cfmpfc.sim.record", fromlist=["Touchdown"]).Touchdown(
        0.1, "left", [0.0, 0.1, 0.0], [0.0, 0.1, 0.0], True, False))
    path = rec.save(tmp_path / "run.rec")
    back = Record.load(path)
    for name in ("t", "q", "v", "u", "u_applied", "contact_forces", "command", "status_index",
                 "fallback", "compute_s"):
        assert np.array_equal(getattr(back, name), getattr(rec, name)), name
    assert back.timings.keys() == rec.timings.keys()
    assert back.debug == rec.debug and back.touchdowns == rec.touchdowns
    assert back.meta["reason"] == rec.meta["reason"] and back.statuses == rec.statuses
    s = summarize(back)
    assert s["command"] == pytest.approx([0.2, 0.1])
    assert s["footsteps"] == n + 1 and s["footsteps_on_footholds"] == on
    assert s["timings"]["fake"]["max"] == pytest.approx(1e-6 * len(rec.t))
    assert s["real_time_factor"] > 0
    with pytest.raises(ValueError, match="not a cfmpfc run record"):
        (tmp_path / "bad.npz").write_bytes(b"nope")
        Record.load(tmp_path / "bad.npz")


def test_yaw_frame_velocity_against_pinocchio():
    rng = np.random.default_rng(3)
    q = np.zeros((5, 7))
    v = rng.standard_normal((5, 6))
    for k in range(5):
        quat = pin.Quaternion(pin.exp3(rng.standard_normal(3)))
        q[k, 3:7] = quat.coeffs()
    out = yaw_frame_velocity(q, v)
    for k in range(5):
        R = pin.Quaternion(q[k, 3:7]).matrix()
        yaw = math.atan2(R[1, 0], R[0, 0])
        world = R @ v[k, :3]
        Rz = pin.rpy.rpyToMatrix(0, 0, yaw)
        assert out[k] == pytest.approx((Rz.T @ world)[:2], abs=1e-12)


def test_lateral_hold_steers_the_lateral_velocity(loop):
    """Started 4 cm left of the line y = 0 and yawed 0.3 rad: the operator adds gain * 4 cm
    toward the line, expressed in the pelvis-yaw frame."""
    seen = []

    class Sees(Counting):
        def step(self, t, m):
            seen.append(m.command.v_des)
            return Command(np.zeros(10))

    q0 = loop.cassie.nominal_configuration()
    q0[1] += 0.04
    q0[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(0, 0, 0.3)).coeffs()
    with_settings(loop, duration=0.01, lateral_gain=2.0,
                  commands=CommandSchedule.constant((0.3, 0.05)))
    loop.run(Sees(1000.0), q0=q0)
    dv_world = np.array([0.0, -2.0 * 0.04])
    R = pin.rpy.rpyToMatrix(0, 0, 0.3)[:2, :2]
    assert np.asarray(seen[0]) == pytest.approx(np.array([0.3, 0.05]) + R.T @ dv_world, abs=1e-6)
    with_settings(loop, duration=0.01, commands=CommandSchedule.constant((0.3, 0.05)))
    seen.clear()
    loop.run(Sees(1000.0), q0=q0)
    assert tuple(seen[0]) == (0.3, 0.05)                      # no gain: the schedule only


def test_settings_validate():
    with pytest.raises(ValueError, match="lateral_gain"):
        RunSettings(lateral_gain=-1.0)
    with pytest.raises(ValueError, match="path_y"):
        RunSettings(path_y=float("nan"))
    with pytest.raises(ValueError, match="duration"):
        RunSettings(duration=0)
    with pytest.raises(ValueError, match="commands"):
        RunSettings(commands=3)
    with pytest.raises(ValueError, match="impulse"):
        Push(0.1, (1, 2))
    with pytest.raises(ValueError, match="pushes"):
        Faults(pushes=(3,))
    with pytest.raises(ValueError, match="liftoff_force"):
        FallCriteria(liftoff_force=100.0, touchdown_force=50.0)
    with pytest.raises(ValueError, match="commands"):
        CommandSchedule([(0.5, 0, 0, 0)])
    with pytest.raises(ValueError, match="rate_hz"):
        ClosedLoop(flat()).run(Counting(5000.0))
