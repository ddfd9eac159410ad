"""The ALIP commands end to end: demo, bench mpfc, bench stones (small sizes, JSON shapes)."""
import json

import pytest

from cfmpfc.cli import main


def test_demo_walks_and_writes_png(tmp_path, capsys):
    png = tmp_path / "demo.png"
    assert main(["demo", "--no-progress", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "SUCCESS" in out and "steps taken" in out and "solve time ms" in out
    assert png.stat().st_size > 10_000


def test_bench_mpfc_json_shape(tmp_path):
    path = tmp_path / "mpfc.json"
    assert main(["bench", "mpfc", "--terrains", "1", "--solvers", "bnb,daqp_bnb", "--long-horizons", "4",
                 "--long-instances", "12", "--no-progress", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert data["instances"] > 100 and data["gap"] == 1e-4
    for name in ("bnb", "daqp_bnb"):
        st = data["solvers"][name]
        assert set(st) >= {"count", "mean_ms", "median_ms", "p99_ms", "p999_ms", "max_ms", "solve", "not_optimal"}
        assert st["count"] == data["instances"] and 0 < st["median_ms"] <= st["p999_ms"] <= st["max_ms"]
    ours = data["solvers"]["bnb"]
    assert ours["not_optimal"] == 0 and ours["node_failures"] == 0 and ours["node_retries"] >= 0
    assert 0.9 <= data["agreement"]["daqp_bnb"] <= 1.0
    # every mismatch was settled independently, and ours is within the gap of the reference
    for m in data["mismatches"]:
        assert m["settled_by"].startswith("brute force") and m["ours_within_gap"]
    assert data["admm"]["horizon"] == 4 and data["admm"]["count"] > 0 and data["admm"]["projection_backend"]
    long4 = data["long_horizons"]["4"]
    assert long4["instances"] == 12 and long4["solvers"]["bnb"]["not_optimal"] == 0
    assert all(m["ours_within_gap"] for m in long4["mismatches"])


@pytest.mark.slow
def test_bench_stones_json_shape(tmp_path):
    path = tmp_path / "stones.json"
    argv = ["bench", "stones", "--trials", "2", "--d-min", "0.5", "--horizon", "2", "--horizon", "3",
            "--no-progress", "--jobs", "1", "--results", str(tmp_path / "r.jsonl"),
            "--png", str(tmp_path / "s.png"), "--json", str(path)]
    assert main(argv) == 0
    runs = json.loads(path.read_text())["runs"]
    assert {(r["solver"], r["horizon"], r["timing"]) for r in runs} == {
        ("miqp", 2, "opt"), ("miqp", 2, "fixed"), ("miqp", 3, "opt"), ("admm", 2, "opt"), ("admm", 3, "opt")}
    for r in runs:
        assert set(r) == {"solver", "horizon", "timing", "d_min", "trust_region", "trials", "successes",
                          "errors", "rate", "wilson95"}
        assert r["trust_region"] == "thesis"                     # the default rule, named
        assert r["trials"] == 2 and 0 <= r["successes"] <= 2 and r["errors"] == 0
        lo, hi = r["wilson95"]
        assert 0 <= lo <= r["rate"] <= hi <= 1
    assert (tmp_path / "s.png").exists() and (tmp_path / "s_horizon.png").exists()
    # a second run finds every trial in the results file and runs none
    lines = (tmp_path / "r.jsonl").read_text()
    assert main(argv) == 0 and (tmp_path / "r.jsonl").read_text() == lines
    assert json.loads(path.read_text())["runs"] == runs


@pytest.mark.slow
def test_bench_admm_grid_json_shape(tmp_path):
    path = tmp_path / "grid.json"
    assert main(["bench", "admm-grid", "--trials", "2", "--rho", "0.1", "--rho", "1", "--iterations", "0",
                 "--iterations", "2", "--no-progress", "--jobs", "1", "--results", str(tmp_path / "r.jsonl"),
                 "--png", str(tmp_path / "g.png"), "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    cells = {(c["admm_iterations"], c["admm_rho"]): c for c in data["cells"]}
    assert set(cells) == {(0, 0.1), (2, 0.1), (2, 1.0)}  # m = 0 runs once: rho is unused there
    assert all(c["trials"] == 2 and c["errors"] == 0 for c in cells.values())
    assert data["horizon"] == 3 and data["d_min"] == 0.35 and (tmp_path / "g.png").exists()


def test_agreement_floor_is_the_rounding_of_the_constant():
    """Two full objectives of a problem whose constant is 3.4e10 differ by 2^-17 when the
    same optimum is evaluated twice (its doubles are spaced 3.8e-6 there): the floor must
    cover that, and stay at AGREE_FLOOR for an ordinary constant."""
    import numpy as np

    from cfmpfc.commands.bench.mpfc import AGREE_FLOOR, agreement_floor
    from cfmpfc.sqp.timing import same_objective

    class P:
        constant = 2.0 ** 35
    j = 1.2e-3
    a = (P.constant + j) - P.constant                  # J computed through the constant
    b = (P.constant + j + 2.0 ** -17) - P.constant     # one spacing further
    assert a != b and abs(a - b) > AGREE_FLOOR
    floor = agreement_floor(P)
    assert same_objective([a], [b], 1e-4, floor)[0]
    assert not same_objective([a], [b + 1e-3], 1e-4, floor)[0]     # a real difference
    P.constant = 1e4
    assert agreement_floor(P) == AGREE_FLOOR
    assert np.spacing(1e4) * 16 < AGREE_FLOOR
