"""`cfmpfc sim cfmpfc` and `cfmpfc bench heights`: JSON shapes and files on short runs; the
CF-MPFC closed loops in MuJoCo (slow): the block course in ideal timing, two stone fields,
the beam (23 cm, crossed on footholds and within 5 cm of every plan), a push, footholds
that vanish and a bad measurement mid-walk."""
import json

import numpy as np
import pytest

from cfmpfc.cli import main
from cfmpfc.commands.sim.cfmpfc import cfmpfc_scene, run_cfmpfc, touchdown_errors
from cfmpfc.sim.record import Record
from cfmpfc.sim.runner import FALL_REASONS, Faults, Push

SIM_KEYS = {"terrain", "seed", "success", "reason", "sim_s", "distance_m", "mean_speed",
            "command", "footsteps", "footsteps_on_footholds", "real_time_factor", "osc_us",
            "mpfc_ms", "timing", "solve_ms", "planner_hz", "touchdown_error_m",
            "min_clearance_m", "max_step_m", "iterations", "swing_midpoint", "swing_shank"}


@pytest.mark.slow
def test_sim_cfmpfc_json_files_and_replay(tmp_path):
    from cfmpfc.control.cfmpfc_walker import CfmpfcWalkerSettings
    sway = CfmpfcWalkerSettings().start_sway_s          # before walking: no planner ticks
    seconds = sway + 1.0
    out = tmp_path / "run.json"
    code = main(["sim", "cfmpfc", "--terrain", "flat", "--seconds", f"{seconds:g}", "--timing",
                 "ideal", "--iterations", "2", "--out", str(tmp_path), "--json", str(out),
                 "--no-progress"])
    data = json.loads(out.read_text())
    assert set(data) == SIM_KEYS and data["iterations"] == 2 and data["swing_midpoint"] == 0.0
    assert data["timing"] == "ideal" and data["terrain"] == "flat"
    assert code == 0 and data["success"] and data["reason"] == "duration"
    assert data["sim_s"] == pytest.approx(seconds) and data["footsteps"] >= 2
    assert set(data["solve_ms"]) == {"mean", "p99", "max"}
    assert 0 < data["solve_ms"]["mean"] <= data["solve_ms"]["max"]
    assert data["planner_hz"] == pytest.approx(20.0, abs=1.01)      # ideal: every tick
    assert 0 < data["osc_us"]["median"] <= data["osc_us"]["max"]
    assert data["min_clearance_m"] is not None and data["min_clearance_m"] > -0.01
    for suffix in (".png", ".html", ".npz"):
        assert (tmp_path / f"sim_cfmpfc_flat{suffix}").stat().st_size > 1000
    record = Record.load(tmp_path / "sim_cfmpfc_flat.npz")
    assert len(record.t) == round(2000 * seconds)                  # 2 kHz
    plans = [e for e in record.debug if "plan" in e]
    assert len(plans) >= 15           # 20 Hz, ideal timing; a failed solve adds no new plan
    assert min(e["t"] for e in plans) == pytest.approx(sway)      # the cold start's plan
    from cfmpfc.viz.page import embedded_paths
    paths = embedded_paths((tmp_path / "sim_cfmpfc_flat.html").read_text())
    assert any(p.startswith("/meshcat/plans/") for p in paths)


@pytest.mark.slow
def test_generated_c_solver_plans_the_closed_loop():
    """`--backend c`: the walker's planner is the generated C solver (ctypes), and its
    plans walk 2 s of flat ground, each touchdown within 3 cm of its plan."""
    record, _, walker = run_cfmpfc(cfmpfc_scene("flat", seconds=2.0), "ideal", backend="c")
    assert walker.planner.settings.backend == "c" and walker.planner._c is not None
    assert record.meta["success"], record.meta
    statuses = [e["plan"]["status"] for e in record.debug if e.get("plan")]
    assert statuses and all(st == "ok" for st in statuses), set(statuses)
    assert touchdown_errors(record).max() < 0.03


def test_sim_cfmpfc_bad_arguments(tmp_path, capsys):
    assert main(["sim", "cfmpfc", "--planner-hz", "0", "--no-progress"]) == 2
    assert "realtime" in capsys.readouterr().out
    bad = tmp_path / "course.yaml"
    bad.write_text("name: c\nboxes: []\n")
    assert main(["sim", "cfmpfc", "--terrain", str(bad), "--no-progress"]) == 2
    assert "goal_x" in capsys.readouterr().out
    assert main(["bench", "heights", "--controllers", "osc", "--no-progress"]) == 2
    assert main(["sim", "cfmpfc", "--estimation", "--no-progress"]) == 2
    assert "--springs" in capsys.readouterr().out
    assert main(["sim", "cfmpfc", "--iterations", "0", "--no-progress"]) == 2
    assert "--iterations" in capsys.readouterr().out
    for extra in (["--swing-shank", "-1"], ["--swing-shank", "nan"],
                  ["--swing-shank", "100", "--backend", "c"]):
        assert main(["sim", "cfmpfc", *extra, "--no-progress"]) == 2
        assert "--swing-shank" in capsys.readouterr().out


@pytest.mark.slow
def test_sim_cfmpfc_with_perceived_footholds(tmp_path):
    """`--perception`: the planner's footholds and its clearance query come from the depth
    camera's map (frames arrive and are used), and 1.5 s of flat ground is walked on them."""
    out = tmp_path / "run.json"
    code = main(["sim", "cfmpfc", "--terrain", "flat", "--seconds", "1.5", "--perception",
                 "--out", str(tmp_path), "--html", "", "--json", str(out), "--no-progress"])
    data = json.loads(out.read_text())
    assert code == 0 and data["success"], data["reason"]
    assert data["footsteps"] >= 3 and data["footsteps_on_footholds"] == data["footsteps"]
    record = Record.load(tmp_path / "sim_cfmpfc_flat.npz")
    src = record.meta["source"]
    assert src["frames"] >= 10 and src["counts"]["frame"].get("ok", 0) == src["frames"]
    ticks = [e for e in record.debug if "plan" in e]
    assert ticks and all(e["plan"]["status"] == "ok" for e in ticks[1:])


def _walked(record, loop):
    """A run that reached its end: no fall, every touchdown on a foothold and on its plan."""
    from cfmpfc.commands.sim.cfmpfc import min_clearance
    assert record.success, (record.reason, record.meta.get("detail"))
    assert all(td.on_foothold for td in record.touchdowns), \
        [td for td in record.touchdowns if not td.on_foothold]
    assert touchdown_errors(record).max() < 0.05
    assert min_clearance(record, loop) > -0.01         # never more than 1 cm into the terrain


# The targets of issue 11 (item 6), not met yet (fixed-spring plant, HPIPM planner at 20 Hz):
# the blocks course reaches its goal from this start, but from 7 of 12 starts 3 mm apart
# only (README, "CF-MPFC in closed loop"), and not on plan: one touchdown 22.6 cm from
# it, one off the eroded footholds; stone seed 1 reaches its goal with every touchdown on
# its stone but one 6.0 cm from the plan; the stairs reach their goal from this start,
# one touchdown 32 cm from its plan, and from 1 of 12 starts. Strict expected failures: a
# fix turns them into XPASS, which fails the suite until the mark is removed.
UNMET = pytest.mark.xfail(reason="issue 11 target not met yet (see comment)", strict=True)


@pytest.fixture(scope="module")
def blocks_run():
    return run_cfmpfc(cfmpfc_scene("blocks"), "ideal")


@pytest.mark.slow
def test_blocks_course_reaches_its_goal(blocks_run):
    """Issue 11's blocks target: 20, 25 and 30 cm up and down in one trial without a fall,
    the executed swing feet never more than 1 cm into the terrain (MuJoCo)."""
    from cfmpfc.commands.sim.cfmpfc import max_step, min_clearance
    record, loop, _ = blocks_run
    assert record.success and record.reason == "goal", (record.reason, record.meta.get("detail"))
    assert max_step(record) > 0.28                     # the 30 cm block crossed
    assert min_clearance(record, loop) > -0.01


@pytest.mark.slow
@UNMET
def test_blocks_course_on_footholds_and_on_plan(blocks_run):
    _walked(*blocks_run[:2])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=UNMET)])
def test_stepping_stones(seed):
    record, loop, _ = run_cfmpfc(cfmpfc_scene("stones", seed), "ideal")
    _walked(record, loop)


@pytest.mark.slow
def test_beam():
    record, loop, _ = run_cfmpfc(cfmpfc_scene("beam"), "ideal")
    _walked(record, loop)


@pytest.mark.slow
@UNMET
def test_stairs():
    """27 x 15 cm stairs up and down at the thesis's 0.375 m/s: from this start the goal is
    reached, but a touchdown lands 32 cm from its plan; from 11 of 12 starts 3 mm apart it
    falls (README, "CF-MPFC in closed loop")."""
    record, loop, _ = run_cfmpfc(cfmpfc_scene("stairs"), "ideal")
    _walked(record, loop)


def test_stairs_scene_walks_at_the_thesis_speed():
    """The stairs at thesis 5.3.1's 0.375 m/s, every other scene at the planner's 0.5."""
    assert cfmpfc_scene("stairs").commands.rows == [(0.0, 0.375, 0.0, 0.0)]
    assert cfmpfc_scene("beam").commands.rows == [(0.0, 0.5, 0.0, 0.0)]
    assert cfmpfc_scene("stairs", v_des=(0.3, 0.0)).commands.rows == [(0.0, 0.3, 0.0, 0.0)]


@pytest.mark.slow
def test_push_is_recovered_or_a_fall_with_its_reason():
    """A lateral push of 15 N s (0.45 m/s on 33 kg) at 1.5 s on flat ground."""
    scene = cfmpfc_scene("flat", seconds=4.0)
    faults = Faults(pushes=(Push(t=1.5, impulse=(0.0, 15.0, 0.0), duration=0.1),))
    record, loop, walker = run_cfmpfc(scene, "ideal", faults=faults)
    assert record.reason in ("duration", *FALL_REASONS)
    assert record.reason not in ("controller_error", "non_finite_state", "non_finite_command")
    if not record.success:
        assert record.meta["detail"] and record.meta["sim_s"] > 1.5
    lateral = record.v[(record.t > 1.5) & (record.t < 1.7), 1]
    assert np.abs(lateral).max() > 0.2                  # the push did reach the robot


@pytest.mark.slow
def test_footholds_vanish_and_bad_measurement_mid_walk():
    """Footholds emptied at 1 s: the last plan is followed (status invalid_footholds) until
    it runs out, then the controller stops; a NaN measurement: decayed torque, then stop."""
    scene = cfmpfc_scene("flat", seconds=3.0)
    record, _, walker = run_cfmpfc(scene, "ideal", faults=Faults(empty_footholds_at=1.0))
    statuses = {x["status"] for x in walker.ticks if x["t"] >= 1.0}
    assert statuses == {"invalid_footholds"}, statuses
    assert record.reason in ("controller_stop", *FALL_REASONS)
    assert record.meta["sim_s"] > 1.0
    if record.reason == "controller_stop":
        assert record.meta["sim_s"] <= 1.0 + 0.8 + 0.2 + 0.01     # the horizon, then the grace
    record, _, _ = run_cfmpfc(scene, "ideal", faults=Faults(nan_measurement_at=1.0))
    assert record.reason == "controller_stop" and 1.0 < record.meta["sim_s"] < 1.05
    bad = record.status[record.t >= 1.0]
    assert len(bad) and set(bad) == {"bad_measurement"}


@pytest.mark.slow
def test_bench_heights_json(tmp_path):
    out = tmp_path / "h.json"
    assert main(["bench", "heights", "--heights", "0.1", "--controllers", "cfmpfc", "--jobs",
                 "1", "--results", str(tmp_path / "r.jsonl"), "--json", str(out),
                 "--no-progress"]) == 0
    data = json.loads(out.read_text())
    (run,) = data["runs"]
    assert {"controller", "height_m", "success", "reason", "min_clearance_m"} <= set(run)
    assert run["controller"] == "cfmpfc" and run["height_m"] == pytest.approx(0.1)
    assert isinstance(run["success"], bool)
    assert data["highest_m"]["cfmpfc"] == (0.1 if run["success"] else None)


def test_bench_heights_swing_midpoint_is_checked(tmp_path, capsys):
    """`bench heights --swing-midpoint W` needs W >= 0 (named in the message, nothing run)."""
    for bad in ("-1", "nan"):
        assert main(["bench", "heights", "--swing-midpoint", bad, "--results",
                     str(tmp_path / "r.jsonl"), "--no-progress"]) == 2
        assert "--swing-midpoint" in capsys.readouterr().out
    assert not (tmp_path / "r.jsonl").exists()
