"""`cfmpfc sim mpfc` and `cfmpfc bench walking`: stable JSON shapes on short runs, files
written, bad scene files named. (The standing controller stands in for the walking one:
the shapes, files and plumbing do not depend on which controller runs.)"""
import json

import numpy as np
import pytest

from cfmpfc.cli import main
from cfmpfc.commands.bench.walking import FIXED_SCENES, run_trial, trial_spec
from cfmpfc.sim.record import Record
from cfmpfc.viz.page import embedded_paths

SIM_KEYS = {"terrain", "seed", "success", "reason", "sim_s", "distance_m", "mean_speed",
            "command", "footsteps", "footsteps_on_footholds", "real_time_factor", "osc_us",
            "mpfc_ms"}


def test_sim_mpfc_json_files_and_replay(tmp_path):
    out = tmp_path / "run.json"
    code = main(["sim", "mpfc", "--terrain", "stones", "--seed", "2", "--seconds", "0.4",
                 "--controller", "standing", "--out", str(tmp_path), "--json", str(out),
                 "--no-progress"])
    data = json.loads(out.read_text())
    assert set(data) == SIM_KEYS
    assert code == 1 and data["success"] is False and data["reason"] == "timeout"
    assert data["terrain"] == "stones" and data["seed"] == 2
    assert data["sim_s"] == pytest.approx(0.4) and data["command"] == [0.375, 0.0]
    assert len(data["mean_speed"]) == 2 and data["distance_m"] < 0.05
    assert set(data["osc_us"]) == set(data["mpfc_ms"]) == {"median", "p99", "max"}
    assert 0 < data["osc_us"]["median"] <= data["osc_us"]["p99"] <= data["osc_us"]["max"]
    assert data["mpfc_ms"]["median"] is None          # the standing controller plans nothing
    assert data["real_time_factor"] > 0
    for suffix in ("_velocity.png", "_footsteps.png", ".html", ".npz"):
        assert (tmp_path / f"sim_mpfc_stones{suffix}").stat().st_size > 1000
    record = Record.load(tmp_path / "sim_mpfc_stones.npz")
    assert len(record.t) == 400 and record.reason == "timeout"    # 1 kHz
    paths = embedded_paths((tmp_path / "sim_mpfc_stones.html").read_text())
    assert "/meshcat/terrain/footholds/foothold_000" in paths
    assert "/meshcat/walk/com_path" in paths
    assert any("/visuals/" in p for p in paths)


def test_sim_mpfc_bad_scene_file_names_the_field(tmp_path, capsys):
    bad = tmp_path / "course.yaml"
    bad.write_text("name: c\nboxes: []\n")
    assert main(["sim", "mpfc", "--terrain", str(bad), "--no-progress"]) == 2
    assert "goal_x" in capsys.readouterr().out


def test_sim_mpfc_contact_damping_reaches_the_osc_and_is_checked(capsys, monkeypatch):
    import cfmpfc.commands.sim.mpfc as sim_mpfc
    assert main(["sim", "mpfc", "--contact-damping", "-1", "--no-progress"]) == 2
    assert "--contact-damping" in capsys.readouterr().out
    seen = []
    make = sim_mpfc.make_controller

    def spy(*args, **walking):
        controller = make(*args, **walking)
        seen.append(controller.settings.osc.contact_damping)
        return controller

    monkeypatch.setattr(sim_mpfc, "make_controller", spy)
    from cfmpfc.sim.scenes import build_scene
    record, _ = sim_mpfc.run_scene(build_scene("flat", seconds=0.05), contact_damping=20.0)
    assert seen == [20.0] and len(record.t) > 0


def test_bench_walking_run_trial_and_json(tmp_path):
    spec = trial_spec("beam", None, 0.2, controller="standing")
    a, b = run_trial(spec), run_trial(dict(spec))
    assert a["reason"] == b["reason"] and a["distance_m"] == pytest.approx(b["distance_m"])
    import pickle
    assert pickle.loads(pickle.dumps(run_trial)) is run_trial       # a Dask task
    out = tmp_path / "walk.json"
    assert main(["bench", "walking", "--trials", "2", "--seconds", "0.2", "--controller",
                 "standing", "--jobs", "1", "--results", str(tmp_path / "r.jsonl"),
                 "--json", str(out), "--no-progress"]) == 0
    runs = json.loads(out.read_text())["runs"]
    assert [r["terrain"] for r in runs] == [*FIXED_SCENES, "stones", "stones"]
    assert [r["seed"] for r in runs[-2:]] == [0, 1]
    for r in runs:
        assert {"terrain", "seed", "success", "reason", "distance_m"} <= set(r)
        assert isinstance(r["success"], bool) and np.isfinite(r["distance_m"])
    assert next(r for r in runs if r["terrain"] == "freeform")["reason"] == "duration"


def test_controller_timings_convention_and_fallbacks():
    from types import SimpleNamespace

    from cfmpfc.commands.sim.mpfc import controller_timings

    t = np.arange(6) * 1e-3
    nan = np.nan
    # the convention: "osc" every tick, "mpfc" on the ticks where the planner ran
    rec = SimpleNamespace(t=t, compute_s=np.full(6, 9.0), debug=[], timings={
        "osc": np.full(6, 2e-4), "mpfc": np.array([1e-3, nan, nan, 2e-3, nan, nan])})
    osc, mpfc = controller_timings(rec)
    assert osc == pytest.approx(np.full(6, 2e-4)) and np.isfinite(mpfc).sum() == 2
    # fallbacks: total - plan; mpfc_ms of the debug output where it changed
    rec = SimpleNamespace(t=t, compute_s=np.full(6, 9.0), timings={
        "total": np.array([3e-3, 5e-4, 5e-4, 4e-3, 5e-4, 5e-4]),
        "plan": np.array([2.5e-3, 0, 0, 3.5e-3, 0, 0])},
        debug=[{"t": float(x), "mpfc_ms": 2.4 if x < 3e-3 else 3.4} for x in t])
    osc, mpfc = controller_timings(rec)
    assert osc == pytest.approx(np.full(6, 5e-4))
    assert np.flatnonzero(np.isfinite(mpfc)).tolist() == [0, 3]
    assert mpfc[[0, 3]] == pytest.approx([2.4e-3, 3.4e-3])


def test_bench_walking_lists_issue_11s_scenes_for_cfmpfc():
    from cfmpfc.commands.bench.walking import CFMPFC_SCENES, specs_for

    specs = specs_for(3, 5, None, "cfmpfc", "ideal")
    assert [s["terrain"] for s in specs] == [*CFMPFC_SCENES, "stones", "stones", "stones"]
    assert [s["seed"] for s in specs[-3:]] == [5, 6, 7]
    assert all(s["controller"] == "cfmpfc" for s in specs)
    blocks = specs_for(0, 0, None, "cfmpfc", "ideal", starts=2, start_step=0.01,
                       scenes=["blocks"])
    assert [(s["terrain"], s.get("start_dx", 0.0)) for s in blocks] == \
        [("blocks", 0.0), ("blocks", 0.01)]
    with pytest.raises(ValueError, match="freeform"):
        specs_for(0, 0, None, "cfmpfc", "ideal", scenes=["freeform"])
    assert main(["bench", "walking", "--controller", "cfmpfc", "--scenes", "--trials", "0",
                 "--no-progress"]) == 2


@pytest.mark.slow
def test_bench_walking_runs_cfmpfc_in_closed_loop(tmp_path, capsys):
    """`bench walking --controller cfmpfc`: the CF-MPFC closed loop of `sim cfmpfc`, with its
    touchdown error and MuJoCo clearance in the table and the JSON."""
    from cfmpfc.commands.bench.walking import CFMPFC_SCENES
    from cfmpfc.control.cfmpfc_walker import CfmpfcWalkerSettings

    out = tmp_path / "walk.json"
    seconds = CfmpfcWalkerSettings().start_sway_s + 0.6      # the start sway, then 0.6 s
    assert main(["bench", "walking", "--controller", "cfmpfc", "--trials", "0", "--seconds",
                 f"{seconds:g}", "--jobs", "1", "--results", str(tmp_path / "r.jsonl"), "--json",
                 str(out), "--no-progress"]) == 0
    runs = json.loads(out.read_text())["runs"]
    assert [r["terrain"] for r in runs] == list(CFMPFC_SCENES)
    for r in runs:
        assert r["reason"] in ("duration", "timeout"), r     # 0.6 s: still walking
        assert r["footsteps"] >= 2 and r["min_clearance_m"] > -0.01
        assert r["touchdown_error_m"]["max"] < 0.05      # first steps land where planned
    assert "td error" in capsys.readouterr().out


def test_bench_walking_start_poses_are_specs_and_counted():
    """--starts K: every scene and field from K start poses; the first keeps the old key
    (resumable results stay valid); the rates count successes per scene and field."""
    from cfmpfc.commands.bench.walking import start_rates, specs_for, trial_spec

    specs = specs_for(1, 0, None, "cfmpfc", "ideal", starts=3, start_step=0.002)
    assert len(specs) == 3 * 5
    assert specs[0] == trial_spec("flat", None, None, "cfmpfc", "ideal")
    assert "start_dx" not in specs[0]
    assert [s.get("start_dx", 0.0) for s in specs if s["terrain"] == "stones"] == \
        pytest.approx([0.0, 0.002, 0.004])
    runs = [{"terrain": "beam", "seed": None, "success": ok} for ok in (True, False, True)]
    runs += [{"terrain": "stones", "seed": 4, "success": False}]
    assert start_rates(runs) == [{"terrain": "beam", "seed": None, "starts": 3, "successes": 2},
                                 {"terrain": "stones", "seed": 4, "starts": 1, "successes": 0}]


def test_the_between_knot_clearance_reaches_the_planner_and_keeps_old_keys(tmp_path, capsys):
    """--swing-midpoint W: a CF-MPFC spec field only when nonzero (older results keep their
    keys), the walker's setting, then the planner's CostWeights; bad values named."""
    from cfmpfc.commands.bench.walking import specs_for, trial_spec
    from cfmpfc.commands.sim.cfmpfc import make_walker
    from cfmpfc.control.cfmpfc_walker import CfmpfcWalkerSettings
    from cfmpfc.models.cassie import load_cassie
    from cfmpfc.terrain import terrain as T

    plain = specs_for(0, 0, None, "cfmpfc", "ideal", scenes=["blocks"])
    on = specs_for(0, 0, None, "cfmpfc", "ideal", scenes=["blocks"], swing_midpoint=4000.0)
    assert "swing_midpoint" not in plain[0] and on[0] == {**plain[0], "swing_midpoint": 4000.0}
    for bad in (dict(controller="mpfc", swing_midpoint=1.0), dict(swing_midpoint=-1.0)):
        with pytest.raises(ValueError, match="swing_midpoint"):
            trial_spec("blocks", **{"controller": "cfmpfc", **bad})
    with pytest.raises(ValueError, match="swing_midpoint"):
        CfmpfcWalkerSettings(swing_midpoint=float("nan"))
    cassie = load_cassie()
    weight = lambda w: w.planner.nlp.wb.settings.weights.swing_midpoint  # noqa: E731
    everywhere = CfmpfcWalkerSettings(swing_midpoint=4000.0, swing_midpoint_rise=0.0)
    assert weight(make_walker(T.flat(), cassie, walker=everywhere)) == 4000.0
    # the default: on where the surfaces differ by 10 cm or more, off on flat ground and
    # for the committed C package
    assert weight(make_walker(T.flat(), cassie)) == 0.0
    assert weight(make_walker(T.blocks(0.1), cassie)) == CfmpfcWalkerSettings().swing_midpoint == 1000.0
    assert weight(make_walker(T.blocks(0.05), cassie)) == 0.0
    c = make_walker(T.blocks(0.2), cassie, backend="c")
    assert weight(c) == 0.0 and c.planner._c is not None
    from cfmpfc.control.cfmpfc_walker import midpoint_weight, walker_settings
    assert walker_settings() == CfmpfcWalkerSettings()                 # a command's default
    assert midpoint_weight(T.flat(), walker_settings(500.0)) == 500.0  # a given W: everywhere
    assert walker_settings(backend="c").swing_midpoint == 0.0
    assert main(["sim", "cfmpfc", "--swing-midpoint", "-2", "--no-progress",
                 "--out", str(tmp_path)]) == 2
    assert "--swing-midpoint" in capsys.readouterr().out
    # the tarsus clearance: in the spec only when on; into the planner's weights
    shank = specs_for(0, 0, None, "cfmpfc", "ideal", scenes=["blocks"], swing_shank=4000.0)
    assert "swing_shank" not in plain[0] and shank[0] == {**plain[0], "swing_shank": 4000.0}
    for bad in (dict(controller="mpfc", swing_shank=1.0), dict(swing_shank=-1.0)):
        with pytest.raises(ValueError, match="swing_shank"):
            trial_spec("blocks", **{"controller": "cfmpfc", **bad})
    w = make_walker(T.flat(), cassie, walker=walker_settings(swing_shank=4000.0))
    assert w.planner.nlp.wb.settings.weights.swing_shank == 4000.0
    with pytest.raises(ValueError, match="swing_shank"):     # rows the C solver does not have
        make_walker(T.flat(), cassie, backend="c",
                    walker=walker_settings(backend="c", swing_shank=4000.0))
    assert main(["sim", "cfmpfc", "--swing-midpoint", "4000", "--backend", "c", "--no-progress",
                 "--out", str(tmp_path)]) == 2
    assert "committed C package" in capsys.readouterr().out


def test_bench_walking_bad_starts_fail_clearly(tmp_path, capsys):
    base = ["bench", "walking", "--results", str(tmp_path / "r.jsonl"), "--no-progress"]
    assert main(base + ["--starts", "0"]) == 2
    assert "--starts" in capsys.readouterr().out
    assert main(base + ["--starts", "200", "--start-step", "0.001"]) == 2
    assert not (tmp_path / "r.jsonl").exists()


def test_a_start_offset_shifts_the_start_pose():
    """RunSettings.start_offset moves the default start pose (and only it), and names
    itself when wrong."""
    from cfmpfc.sim.runner import ClosedLoop, RunSettings
    from cfmpfc.sim.scenes import build_scene

    scene = build_scene("flat", 0, None, 0.01)
    for off in ((0.0, 0.0), (0.003, -0.002)):
        loop = ClosedLoop(scene.terrain, RunSettings(duration=0.01, springs=False,
                                                     start_offset=off))
        from cfmpfc.commands.sim.mpfc import make_controller
        rec = loop.run(make_controller("standing", loop.cassie, "ideal", None))
        if off == (0.0, 0.0):
            q_ref = rec.q[0].copy()
        else:
            assert rec.q[0][:2] - q_ref[:2] == pytest.approx(off, abs=1e-6)
            assert rec.q[0][2:] == pytest.approx(q_ref[2:], abs=1e-6)
    for bad in ((0.1, 0.0), (0.0,), (float("nan"), 0.0)):
        with pytest.raises(ValueError, match="start_offset"):
            RunSettings(start_offset=bad)
