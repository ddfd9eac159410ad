"""robot-sim (MuJoCo Cassie behind the UDP protocol on loopback) with the standing stack:
the processes exchange messages, Cassie stands, latency is measured, and injected packet
faults get their defined reactions."""
import numpy as np
import pytest

from cfmpfc.hardware.supervisor import StackConfig, Supervisor, SupervisorSettings
from tests.hardware.conftest import free_udp_ports

pytestmark = pytest.mark.slow


def _stack(duration, log=None, **robot_faults):
    robot, ctrl, truth = free_udp_ports(3)
    return StackConfig(log=log, processes={
        "robot-sim": {"duration": duration, "port": robot, "controller_port": ctrl,
                      "ground_truth_port": truth, **robot_faults},
        "dispatcher": {"robot_port": robot, "local_port": ctrl, "ground_truth_port": truth,
                       "watchdog_timeout": 2.0},
        "estimator": {"mode": "ground_truth"},
        "osc": {"controller": "standing"},
        "perception": {"rate_hz": 30.0}})


def test_standing_over_udp(tmp_path):
    log = tmp_path / "standing.lcmlog"
    s = Supervisor(_stack(0.3, log=str(log)))
    s.run(duration=240)
    sim, disp = s.loop("robot-sim"), s.loop("dispatcher")
    stats = s.stats()
    assert sim.done and sim.steps == 600                      # 0.3 s at 2 kHz
    q, _ = sim.sim.state()
    q0 = sim.cassie.nominal_configuration()
    assert abs(q[2] - q0[2]) < 0.02 and abs(q[0]) < 0.02      # still standing
    # every state was answered by the torque computed from it
    assert sim.counts["no_answer"] == 0 and len(sim.latency) == sim.steps
    assert disp.packet_count == sim.steps - 1
    rates = stats["osc"]["outputs"]["CASSIE_INPUT"]
    assert rates["count"] == sim.steps and rates["robot_hz"] == pytest.approx(2000, rel=1e-3)
    assert stats["perception"]["outputs"]["FOOTHOLDS"]["robot_hz"] == pytest.approx(30, rel=0.1)
    assert log.stat().st_size > 0


def test_dropped_and_malformed_state_packets(tmp_path):
    s = Supervisor(_stack(0.2, drop_every=30, malformed_every=47))
    s.run(duration=240)
    sim, disp = s.loop("robot-sim"), s.loop("dispatcher")
    assert sim.done and sim.steps == 400
    # state k (1..400) is withheld if k % 30 == 0, else truncated if k % 47 == 0
    withheld = [k for k in range(1, 401) if k % 30 == 0]
    truncated = [k for k in range(1, 401) if k % 47 == 0 and k % 30 != 0]
    assert 400 not in withheld + truncated      # the last one arrives and closes every gap
    assert sim.counts["dropped"] == len(withheld)
    assert disp.counts["malformed"] == len(truncated)
    assert disp.counts["dropped"] == len(withheld) + len(truncated)
    assert disp.counts["states"] == 400 - len(withheld) - len(truncated)
    # the robot clock still counts every packet, lost or not
    assert disp.packet_count == sim.steps - 1
    q, _ = sim.sim.state()
    assert abs(q[2] - sim.cassie.nominal_configuration()[2]) < 0.02
    assert sim.counts["no_answer"] == 0
    faults = s.stats()["dispatcher"]["faults"]
    lost = sorted(withheld + truncated)
    gaps = sum(1 for i, k in enumerate(lost) if i == 0 or lost[i - 1] != k - 1)
    assert faults["dropped_packets"] == gaps     # one report per gap (329 and 330 are one)
    assert faults["malformed_packet"] == len(truncated)


def test_invariant_ekf_estimates_from_the_packets(tmp_path):
    """mode inekf: the estimator process runs cfmpfc.estimation's filter on the packet's
    IMU and joints (with sensor noise), started standing at the terrain's start; its
    pelvis estimate stays near robot-sim's truth."""
    from cfmpfc.hardware import messages as M
    from cfmpfc.hardware.logs import events
    from tests.hardware.conftest import stack_config

    log = tmp_path / "inekf.lcmlog"
    cfg = stack_config("stack_standing.yaml", 0.3, log=log,
                       robot_sim={"sensor_noise": True, "seed": 4},
                       dispatcher={"watchdog_timeout": 2.0})
    procs = dict(cfg.processes, estimator={"mode": "inekf", "initial": "standing"})
    s = Supervisor(StackConfig(processes=procs, log=str(log), terrain=cfg.terrain))
    s.run(duration=240)
    assert s.loop("robot-sim").done
    truth, est = {}, {}
    for _, c, d in events(log):
        if c in ("CASSIE_STATE_GROUND_TRUTH", "CASSIE_STATE_ESTIMATE"):
            m = M.decode(c, d)
            (truth if c == "CASSIE_STATE_GROUND_TRUTH" else est)[m.packet_count] = m
    common = sorted(set(truth) & set(est))
    assert len(common) == 600 and all(est[k].source == "estimated" for k in common)
    p_err = [np.linalg.norm(np.subtract(est[k].q[:3], truth[k].q[:3])) for k in common]
    v_err = [np.linalg.norm(np.subtract(est[k].v[:3], truth[k].v[:3])) for k in common]
    print(f"inekf standing: position error max {max(p_err):.4f} m, velocity error median "
          f"{np.median(v_err):.4f} m/s")
    assert max(p_err) < 0.02 and np.median(v_err) < 0.05, (max(p_err), np.median(v_err))
    assert s.stats()["estimator"]["faults"] == {}


def test_camera_perception_maps_the_ground(tmp_path):
    """mode camera: the simulated depth camera on the estimated pelvis pose, mapping and
    S3 give a foothold under and ahead of the robot and an elevation map of the flat
    ground, at 30 Hz of robot time."""
    from cfmpfc.hardware import messages as M
    from cfmpfc.hardware.logs import events
    from tests.hardware.conftest import stack_config

    log = tmp_path / "camera.lcmlog"
    cfg = stack_config("stack_standing.yaml", 0.2, log=log, dispatcher={"watchdog_timeout": 2.0})
    procs = dict(cfg.processes, perception={"mode": "camera", "rate_hz": 30.0})
    s = Supervisor(StackConfig(processes=procs, log=str(log), terrain=cfg.terrain))
    s.run(duration=240)
    maps = [M.decode(c, d) for _, c, d in events(log) if c == "ELEVATION_MAP"]
    sets = [M.decode(c, d) for _, c, d in events(log) if c == "FOOTHOLDS"]
    assert len(maps) == len(sets) == 6 and all(f.source == "perception" for f in sets)
    h, var, res, origin, safe = M.elevation_map_of(maps[-1])
    known = np.isfinite(h)
    assert res == 0.025 and known.mean() > 0.2 and np.abs(h[known]).max() < 0.03
    footholds = M.footholds_of(sets[-1])
    q, _ = s.loop("robot-sim").sim.state()
    ahead = np.array([q[0] + 0.4, q[1]])
    assert footholds.distances_xy(ahead).min() == 0.0        # the ground ahead is steppable
    assert all(abs(f.height_at(ahead)) < 0.03 for f in footholds if f.contains_xy(ahead))


@pytest.mark.parametrize("fault", ["hang", "crash"])
def test_a_hung_or_crashed_controller_gets_zero_torques_and_a_restart(fault):
    """The tracker hangs (or crashes) mid-run: the dispatcher's watchdog answers the
    waiting states with zero torques and reports; the supervisor reports the loop and
    starts a fresh one, whose torques clear the watchdog."""
    import threading
    import time

    from tests.hardware.conftest import stack_config

    cfg = stack_config("stack_standing.yaml", 0.4, robot_sim={"answer_timeout": 5.0},
                       dispatcher={"watchdog_timeout": 0.2})
    cfg = StackConfig(processes=cfg.processes, terrain=cfg.terrain,
                      supervisor=SupervisorSettings(hang_timeout=0.4, restart_backoff=0.05))
    # the fresh loop must start before the robot, on the watchdog's zero torques, tilts
    # and ends the run: ~1.1 s of wall time after the hang here, under load sooner (a
    # hang timeout of 1.0 s lost that race once in a CI run)
    s = Supervisor(cfg)
    s.start()
    osc = s.loop("osc")
    original, done = osc.handle, threading.Event()

    def faulty(channel, msg, arrival):
        if channel == "CASSIE_STATE_ESTIMATE" and msg.utime >= 50_000 and not done.is_set():
            done.set()
            if fault == "hang":
                time.sleep(2.5)
            else:
                raise RuntimeError("injected")
        return original(channel, msg, arrival)
    osc.handle = faulty
    s.run(duration=240)
    stats = s.stats()
    events = [status for status, _ in stats["osc"]["events"]]
    assert ("hung" if fault == "hang" else "crashed") in events and "restarted" in events
    assert stats["osc"]["restarts"] == 1 and s.loop("osc") is not osc
    disp = s.loop("dispatcher")
    assert stats["dispatcher"]["faults"].get("watchdog") == 1
    assert disp.counts["watchdog_packets"] >= 1 and not disp.watchdog_active
    sim = s.loop("robot-sim")
    assert sim.done and sim.counts["no_answer"] == 0     # every state got an answer
    print(f"\n{fault}: {disp.counts['watchdog_packets']} zero-torque answers, run "
          f"{stats['robot-sim']['run']['reason']} at {stats['robot-sim']['run']['sim_s']:.3f} s, "
          f"osc events {stats['osc']['events']}")
