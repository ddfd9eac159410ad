"""`cfmpfc sim mpfc --perception --estimation` and `cfmpfc bench perceptive`: JSON, replay
layers, the sweep's table. Short runs: the plumbing, not the walking."""
import json

import pytest

from cfmpfc.cli import main
from cfmpfc.commands.bench.perceptive import MODES, run_trial, specs_for, trial_spec
from cfmpfc.viz.page import embedded_paths


@pytest.mark.slow
def test_sim_mpfc_with_perception_and_estimation(tmp_path):
    out = tmp_path / "run.json"
    main(["sim", "mpfc", "--terrain", "obstacle", "--seconds", "0.6", "--perception",
          "--estimation", "--out", str(tmp_path), "--json", str(out), "--no-progress"])
    data = json.loads(out.read_text())
    assert data["perception"] is True and data["estimation"] is True
    src = data["source"]
    assert src["footholds"] == "perception" and src["controller_state"] == "estimated"
    assert src["frames"] == 18                                   # 30 Hz for 0.6 s
    assert 0 < src["perception_cpu_ms"]["median"] < 1e3
    # each frame takes effect no earlier than its measured compute time after capture, and
    # within one controller period (1 ms) of it (medians of all frames vs delivered ones
    # need not order: the last frame may not be delivered before the run ends)
    assert -1e-6 <= src["delivery_wait_ms"]["min"] and src["delivery_wait_ms"]["max"] <= 1.0 + 1e-6
    assert src["estimator_rate_hz"] == 2000 and src["estimator_us"]["count"] == 1200
    assert src["estimation"]["velocity_error_max"] < 0.1
    paths = embedded_paths((tmp_path / "sim_mpfc_obstacle.html").read_text())
    assert "/meshcat/perception/map_000" in paths and "/meshcat/perception/map_001" in paths
    assert any(p.startswith("/meshcat/perception/footholds_000/") for p in paths)


def test_bench_specs_pair_every_scene_and_stone_field_with_each_mode():
    specs = specs_for(["beam35", "bricks"], ["ground_truth", "perceptive"], 2, [0.35, 0.5], 7,
                      None)
    assert len(specs) == 2 * 2 + 2 * 2 * 2
    assert {s["mode"] for s in specs} == {"ground_truth", "perceptive"}
    stones = [s for s in specs if s["terrain"] == "stones"]
    assert sorted({s["seed"] for s in stones}) == [7, 8] and {s["d_min"] for s in stones} == {0.35, 0.5}
    assert [s["seed"] for s in specs if s["terrain"] == "bricks"] == [7, 7]
    with pytest.raises(ValueError, match="mode"):
        trial_spec("beam35", "radar")
    assert set(MODES) == {"ground_truth", "perception", "perceptive"}


@pytest.mark.slow
def test_bench_perceptive_trial_reports_margins_and_perception():
    spec = trial_spec("stones", "perceptive", seed=1, d_min=0.5, seconds=0.8)
    assert spec["latency_ms"] == 10.0
    res = run_trial(spec)
    for key in ("success", "reason", "touchdowns", "steppable", "min_margin_m",
                "median_margin_m", "perception_cpu_ms", "latency_ms", "estimator_us",
                "drift_m", "mode", "d_min"):
        assert key in res
    assert res["mode"] == "perceptive" and res["d_min"] == 0.5
    assert res["perception_cpu_ms"] > 0 and res["estimator_us"] > 0
    assert res["latency_ms"] == pytest.approx(10.0, abs=1.0)     # fixed, to the 1 kHz tick
    assert res["steppable"] <= res["touchdowns"]
