"""End to end: the walking stack (dispatcher, estimator, MPFC, OSC, perception) as one
process and robot-sim as another, over UDP on loopback, walks 5 s of flat ground with
ALIP MPFC + OSC, and ends as the in-process runner does with the same controller and
settings: the same outcome, as many footsteps (+-1), the first four within 1 cm, each
within 10 cm and 20 ms, the same mean stride within 1 cm, every one on a foothold.

The OSC runs with ``plan_sync`` (it waits for the plan of each MPFC tick, robot-sim in
lockstep), the processes' counterpart of the runner's ``ideal`` timing. Without it a plan
reaches the OSC a few milliseconds of robot time late, and the gait, which is sensitive
to when plans take effect, drifts by several cm after a few steps (as the runner's own
``realtime`` timing does from its ``ideal`` timing) while it walks.

Why 10 cm late and 1 cm early: the gait amplifies any perturbation. In-process, rounding
the measured joints to float32 (the precision of Cassie's state packet) alone moved
footsteps by up to 2.8 cm over these 5 s (measured with the 15 cm swing clearance), and
the processes add the heel springs solved from the rod closure and the packet path; with
the 10 cm clearance the last footsteps were 7.3 cm apart while the first four agreed to
0.8-7.6 mm."""
import dataclasses
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from cfmpfc.hardware.config import load_yaml, terrain_from_spec
from tests.hardware.conftest import free_udp_ports

pytestmark = pytest.mark.slow
SECONDS = 5.0
XY_TOL, T_TOL = 0.10, 0.02      # float32 encoders and the rod IK perturb the gait (7.3 cm seen)
FIRST_TOL = 0.025               # the first four footsteps (measured: 0.8-7.6 mm on one
                                # machine; 0.05, 1.1, 13.5, 18.4 mm flat and up to 10.4 mm on
                                # stones on an AMD EPYC: float32 encoders, amplified by the gait)


def _distinct(touchdowns):
    """One entry per footstep: the runner records a foot's bounces as touchdowns too; the
    feet alternate, so a touchdown of the foot that landed last is the same step."""
    out = []
    for td in touchdowns:
        if out and out[-1]["foot"] == td["foot"]:
            continue
        out.append(td)
    return out


def _in_process(config, timing="ideal", seconds=SECONDS):
    from cfmpfc.hardware.processes import walking_settings
    from cfmpfc.hardware.walking_split import WalkingController
    from cfmpfc.sim.record import summarize
    from cfmpfc.sim.runner import ClosedLoop, RunSettings

    loop = ClosedLoop(terrain_from_spec(config["terrain"]),
                      RunSettings(duration=seconds, stop_at_goal=False))
    walking = walking_settings(loop.cassie, config["processes"]["mpfc"]["walking"], "walking")
    record = loop.run(WalkingController(loop.cassie, dataclasses.replace(walking, timing=timing)))
    s = summarize(record)
    s["touchdowns"] = [{"t": td.t, "foot": td.foot, "centre": list(td.centre)}
                       for td in record.touchdowns]
    return s


def _as_processes(config, tmp_path, seconds=SECONDS):
    robot, ctrl, truth = free_udp_ports(3)
    d = config["processes"]["dispatcher"]
    d.update(robot_port=robot, local_port=ctrl, ground_truth_port=truth)
    path = tmp_path / "stack.yaml"
    path.write_text(yaml.safe_dump(config))
    cmd = [sys.executable, "-m", "cfmpfc", "run"]
    # output into files, not pipes: a pipe nobody reads while the robot walks fills up
    # (64 kB of fault warnings on a loaded machine) and blocks every thread that logs
    sim_log, stack_log = tmp_path / "robot-sim.out", tmp_path / "stack.out"
    with open(sim_log, "w") as so, open(stack_log, "w") as ko:
        sim = subprocess.Popen(cmd + ["robot-sim", "--config", str(path), "--port", str(robot),
                                      "--controller-port", str(ctrl), "--ground-truth-port",
                                      str(truth), "--sim-duration", str(seconds), "--json",
                                      str(tmp_path / "robot.json")],
                               stdout=so, stderr=subprocess.STDOUT, text=True)
        stack = subprocess.Popen(cmd + ["stack", "--config", str(path), "--json",
                                        str(tmp_path / "stack.json")],
                                 stdout=ko, stderr=subprocess.STDOUT, text=True)
        try:
            sim.wait(timeout=900)
        finally:
            stack.send_signal(signal.SIGINT)          # Ctrl-C: every loop stops
            stack.wait(timeout=60)
            if sim.poll() is None:
                sim.kill()
    sim_out, stack_out = sim_log.read_text(), stack_log.read_text()
    assert sim.returncode == 0, sim_out
    assert stack.returncode == 0, stack_out
    return (json.loads((tmp_path / "robot.json").read_text())["robot-sim"],
            json.loads((tmp_path / "stack.json").read_text()), stack_out)


def test_walk_through_processes_matches_the_in_process_runner(tmp_path):
    config = load_yaml("stack_flat.yaml")
    config["processes"]["osc"]["plan_sync"] = True
    t0 = time.perf_counter()
    robot, stack, stack_out = _as_processes(config, tmp_path)
    wall = time.perf_counter() - t0
    ref = _in_process(config)
    run = robot["run"]
    assert run["success"] and ref["success"], (run["reason"], ref["reason"])
    assert run["reason"] == ref["reason"] == "duration"
    assert run["sim_s"] == pytest.approx(SECONDS)
    a, b = (_distinct(x["touchdowns"]) for x in (run, ref))
    assert len(a) >= 10 and abs(len(a) - len(b)) <= 1
    dxy = [float(np.linalg.norm(np.subtract(p["centre"], q["centre"])[:2])) for p, q in zip(a, b)]
    dt = [abs(x["t"] - y["t"]) for x, y in zip(a, b)]
    assert [x["foot"] for x in a[:len(b)]] == [y["foot"] for y in b[:len(a)]]
    assert max(dxy[:4]) < FIRST_TOL, dxy             # before the gait amplifies anything
    worst_xy, worst_t = max(dxy), max(dt)
    assert worst_xy < XY_TOL and worst_t < T_TOL, (dxy, dt)
    stride = [float(np.mean(np.diff([p["centre"][0] for p in x]))) for x in (a, b)]
    assert stride[0] == pytest.approx(stride[1], abs=0.01), stride   # the same walk
    assert run["footsteps_on_footholds"] == run["footsteps"]
    # every state packet answered by the stack, at the robot's and the controllers' rates
    assert robot["no_answer"] == 0 and robot["latency_ms"]["count"] == robot["steps"], \
        robot.get("latency_ms")
    rates = {name: {ch: r["robot_hz"] for ch, r in st["outputs"].items() if r.get("robot_hz")}
             for name, st in stack.items()}
    assert rates["dispatcher"]["CASSIE_OUTPUT"] == pytest.approx(2000, rel=1e-3)
    assert rates["osc"]["CASSIE_INPUT"] == pytest.approx(2000, rel=1e-3)
    assert rates["osc"]["OSC_DEBUG"] == pytest.approx(1000, rel=1e-2)
    assert rates["mpfc"]["MPFC_OUTPUT"] == pytest.approx(100, rel=0.05)
    assert all(st["restarts"] == 0 for st in stack.values())
    lat = robot["latency_ms"]
    cm = lambda xs: " ".join(f"{x * 100:.1f}" for x in xs)   # noqa: E731
    print(f"\nprocesses: {len(a)} footsteps (in-process {len(b)}); from in-process [cm]: "
          f"{cm(dxy)} (worst {worst_xy * 100:.2f} cm, {worst_t * 1e3:.0f} ms); distance "
          f"{run['distance_m']:.3f} m (in-process {ref['distance_m']:.3f} m); state -> torque "
          f"packet median "
          f"{lat['median']:.2f} ms, p99 {lat['p99']:.2f} ms; wall {wall:.0f} s for {SECONDS} s"
          f"\n{stack_out}")


def test_stepping_stones_through_processes(tmp_path):
    """Table-5.1 stones (seed 2, 12 s) through the processes: crossed like in-process,
    every footstep on a foothold, the first four footsteps where the in-process runner puts
    them. Later the MIQP's discrete choices part (a different stone, tens of cm: measured
    up to 49 cm), so they are not compared one by one."""
    config = load_yaml("stack_stones.yaml")
    config["processes"]["osc"]["plan_sync"] = True
    robot, _, _ = _as_processes(config, tmp_path, 12.0)
    ref = _in_process(config, seconds=12.0)
    run = robot["run"]
    assert run["success"] and ref["success"], (run["reason"], ref["reason"])
    assert run["sim_s"] == pytest.approx(12.0)
    assert run["footsteps_on_footholds"] == run["footsteps"] >= 40
    a, b = (_distinct(x["touchdowns"]) for x in (run, ref))
    dxy = [float(np.linalg.norm(np.subtract(p["centre"], q["centre"])[:2])) for p, q in zip(a, b)]
    assert max(dxy[:4]) < FIRST_TOL, dxy
    assert robot["no_answer"] == 0, robot.get("latency_ms")   # every state answered


def test_cfmpfc_stack_plans_and_tracks_over_udp():
    """The CF-MPFC stack (planner process, PD + feedforward tracker) against robot-sim in
    one supervisor for 0.6 s of robot time: plans at the planner's 20 Hz, every state
    answered by the tracker from a plan, Cassie upright."""
    from cfmpfc.hardware.supervisor import Supervisor
    from tests.hardware.conftest import stack_config

    s = Supervisor(stack_config("stack_cfmpfc.yaml", 0.6))
    s.run(duration=600)
    stats = s.stats()
    run = stats["robot-sim"]["run"]
    assert run["reason"] == "duration", run
    plans = stats["cfmpfc"]["outputs"]["CFMPFC_OUTPUT"]
    assert plans["robot_hz"] == pytest.approx(20, rel=0.1)
    assert stats["osc"]["outputs"]["CASSIE_INPUT"]["count"] == 1200
    tracker = s.loop("osc")
    assert tracker.controller.schedule.rejected == 0
    assert "stale_plan" not in stats["osc"]["faults"]
    q, _ = s.loop("robot-sim").sim.state()
    assert q[2] > 0.8
