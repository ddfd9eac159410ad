"""Budgeted MIQP trials in the success-rate sweeps: distinct specs (and results-file keys)
beside the exact ones, whose committed results keep their keys and stay reused."""
import dataclasses
import json
from pathlib import Path

import pytest

from cfmpfc.cli import main
from cfmpfc.commands.bench import stones, walking
from cfmpfc.commands.bench.sweep import read_results, trial_key
from cfmpfc.control.walking import table_b1

DATA = Path(__file__).resolve().parents[3] / "data" / "sweeps"


def committed_exact_keys(name, budget_field):
    """Keys of the committed trials of ``name`` that ran without a budget."""
    path = DATA / name
    if not path.exists():
        pytest.skip(f"{path} not in this checkout")
    done = {k for k, r in read_results(path).items() if budget_field not in r["spec"]}
    assert done
    return done


def test_exact_stones_specs_keep_the_keys_of_the_committed_results():
    """Every exact trial of the committed fig. 8.2 grid is a spec the code still makes (no
    budget field), so a resumed sweep, with or without budgets, reuses it."""
    done = committed_exact_keys("stones_horizon.jsonl", stones.BUDGET)
    old = dict(trust_regions=["stance"])     # the rule those results ran with
    exact = stones.grid_specs(("horizon",), [0.35], [2, 3, 4, 5, 6], 50, 0, 0.01, 1.0, **old)
    with_budget = stones.grid_specs(("horizon",), [0.35], [2, 3, 4, 5, 6], 50, 0, 0.01, 1.0,
                                    budgets=(None, 150), **old)
    assert all(stones.BUDGET not in s and stones.TRUST not in s for s in exact)
    assert done <= {trial_key(s) for s in exact} and done <= {trial_key(s) for s in with_budget}
    timing = committed_exact_keys("stones_timing.jsonl", stones.BUDGET)
    assert timing <= {trial_key(s) for s in stones.grid_specs(
        ("timing",), stones.D_MINS, [2], 50, 0, 0.01, 1.0, **old)}
    # the default (thesis) rule's trials are new ones, never the committed results
    fresh = stones.grid_specs(("timing", "horizon"), stones.D_MINS, [2, 3, 4, 5, 6], 50, 0, 0.01, 1.0)
    assert not ({trial_key(s) for s in fresh} & (done | timing))


def test_exact_walking_specs_keep_the_keys_of_the_committed_results():
    """The committed full-robot rows ran with the "stance" trust region: its specs keep
    their keys; the default (thesis) rule's are new trials."""
    done = committed_exact_keys("walking_horizon.jsonl", walking.BUDGET)
    specs = walking.stones_specs([0.35], ["opt"], ["miqp", "admm"], [2, 3, 4, 5, 6], 20, 0,
                                 budgets=[None, 150], trust_regions=["stance"])
    assert all(walking.TRUST not in s for s in specs)
    assert done <= {trial_key(s) for s in specs}


def test_budgeted_specs_are_distinct_and_only_for_miqp():
    specs = stones.grid_specs(("horizon",), [0.35], [5, 6], 3, 0, 0.01, 1.0, budgets=(None, 150))
    keys = [trial_key(s) for s in specs]
    assert len(set(keys)) == len(keys) == 3 * (2 + 2 + 2)    # exact + budgeted MIQP, ADMM
    budgeted = [s for s in specs if stones.BUDGET in s]
    assert len(budgeted) == 6 and {s["solver"] for s in budgeted} == {"miqp"}
    assert all(s[stones.BUDGET] == 150 for s in budgeted)
    # paired: a budgeted trial walks the seed of its exact twin, nothing else differs
    for s in budgeted:
        twin = {k: v for k, v in s.items() if k != stones.BUDGET}
        assert twin in specs
    w = walking.stones_specs([0.35], ["opt"], ["miqp", "admm"], [6], 2, 0, budgets=[None, 150])
    assert len(w) == 2 * 3 and sum(walking.BUDGET in s for s in w) == 2
    assert all(s["solver"] == "miqp" for s in w if walking.BUDGET in s)


def test_budget_reaches_the_controller_settings():
    spec = walking.stones_spec(0.35, 0, "opt", "miqp", 6, miqp_max_nodes=150)
    base = table_b1(31.5)
    got = walking.mpfc_settings(spec, base)
    assert got.miqp_max_nodes == 150 and got.mpfc.horizon == 6
    assert walking.mpfc_settings(walking.stones_spec(0.35, 0, "opt", "miqp", 6), base).miqp_max_nodes is None
    with pytest.raises(ValueError, match="miqp_max_nodes"):
        walking.stones_spec(0.35, 0, "opt", "miqp", 6, miqp_max_nodes=0)
    with pytest.raises(ValueError, match="solver 'miqp' only"):
        walking.stones_spec(0.35, 0, "opt", "admm", 6, miqp_max_nodes=10)
    with pytest.raises(ValueError, match="miqp_max_nodes"):
        stones.trial_spec("miqp", 6, "opt", 0.35, 0, miqp_max_nodes=-3)


def test_node_budget_argument():
    assert stones.node_budget("none") is None and stones.node_budget("150") == 150
    for bad in ("0", "-1", "1.5", "many"):
        with pytest.raises(Exception, match="node count"):
            stones.node_budget(bad)


def test_a_budgeted_reduced_order_trial_counts_its_limited_ticks():
    """N = 3, one node: the ticks that need a search take the first incumbent."""
    spec = stones.trial_spec("miqp", 3, "opt", 0.35, 1, miqp_max_nodes=1)
    r = stones.run_trial(spec)
    exact = stones.run_trial({k: v for k, v in spec.items() if k != stones.BUDGET})
    assert "budget_limited" not in exact and exact["solves"] > 0
    assert 0 < r["budget_limited"] <= r["solves"] and r["solve_ms_p99"] is not None


def test_stones_table_keeps_budgeted_rows_apart(tmp_path, capsys):
    """Hand-written results: exact and budgeted MIQP at N = 6 are two rows with their own
    counts, hit rates and times; the summary runs nothing."""
    specs = stones.grid_specs(("horizon",), [0.35], [6], 2, 0, 0.01, 1.0, budgets=(None, 40))
    path = tmp_path / "r.jsonl"
    with path.open("w") as fh:
        for s in specs:
            res = {"success": s["seed"] == 0, "reason": "x", "steps": 1, "sim_time": 1.0,
                   "solves": 100, "fallbacks": 0, "solve_ms_median": 1.0 + s["seed"],
                   "solve_ms_max": 10.0}
            if stones.BUDGET in s:
                res.update(budget_limited=5 * (s["seed"] + 1), solve_ms_p99=4.0 + s["seed"])
            fh.write(json.dumps({"key": trial_key(s), "spec": s, "result": res, "error": None}) + "\n")
    out = tmp_path / "t.json"
    assert main(["bench", "stones", "--grid", "horizon", "--horizon", "6", "--trials", "2",
                 "--miqp-max-nodes", "none", "--miqp-max-nodes", "40", "--results", str(path),
                 "--summarise", "--json", str(out), "--png", str(tmp_path / "p.png"),
                 "--no-progress"]) == 0
    data = json.loads(out.read_text())
    rows = {(r["solver"], r.get(stones.BUDGET)): r for r in data["runs"]}
    assert set(rows) == {("miqp", None), ("miqp", 40), ("admm", None)}
    assert stones.BUDGET not in rows[("miqp", None)]                 # exact rows as before
    assert (rows[("miqp", 40)]["trials"], rows[("miqp", 40)]["successes"]) == (2, 1)
    stats = {(r["solver"], r[stones.BUDGET]): r for r in data["solve_stats"]}
    b = stats[("miqp", 40)]
    assert (b["trials"], b["solves"], b["budget_limited"]) == (2, 200, 15)
    assert b["solve_ms_median"] == 1.5 and b["solve_ms_p99_max"] == 5.0
    assert "budget_limited" not in stats[("miqp", None)]
    text = capsys.readouterr().out
    assert "MIQP (40 nodes)" in text and "15 (7.50 %)" in text
    assert (tmp_path / "p_horizon.png").stat().st_size > 1000
    assert len(path.read_text().splitlines()) == len(specs)          # nothing ran


def test_trust_region_specs_are_paired_and_reach_the_settings():
    """--trust-region stance thesis: each seed twice, "stance" without the field (the
    committed results' keys), "thesis" with it, and only MpfcSettings.trust_region moves."""
    from cfmpfc.control.mpfc import ControllerSettings
    specs = walking.stones_specs([0.35], ["opt"], ["miqp"], [6], 2, 0,
                                 trust_regions=["stance", "thesis"])
    assert walking.stones_spec(0.35, 0)[walking.TRUST] == "thesis"      # the default
    assert len(specs) == 4 and sum(walking.TRUST in s for s in specs) == 2
    for s in specs:
        if walking.TRUST in s:
            assert {k: v for k, v in s.items() if k != walking.TRUST} in specs
    base = ControllerSettings()
    got = [walking.mpfc_settings(s, base).mpfc.trust_region for s in specs]
    assert got == ["stance", "thesis", "stance", "thesis"]
    with pytest.raises(ValueError, match="trust_region"):
        walking.stones_spec(0.35, 0, trust_region="never")


def test_reduced_order_trust_region_specs_are_paired_and_reach_the_settings(tmp_path):
    """bench stones --trust-region stance thesis: each configuration and seed under both
    rules, "stance" without the field; only MpfcSettings.trust_region differs between
    twins; the summary keeps one row per rule and the JSON's "stance" rows have no field."""
    specs = stones.grid_specs(("timing",), [0.4], [2], 2, 0, 0.01, 1.0,
                              trust_regions=["stance", "thesis"])
    assert len(specs) == 2 * 2 * 2 and sum(stones.TRUST in s for s in specs) == 4
    for s in specs:
        if stones.TRUST in s:
            twin = {k: v for k, v in s.items() if k != stones.TRUST}
            assert twin in specs
            a, b = stones.controller_settings(s), stones.controller_settings(twin)
            assert (a.mpfc.trust_region, b.mpfc.trust_region) == ("thesis", "stance")
            assert dataclasses.replace(a.mpfc, trust_region="stance") == b.mpfc and a.solver == b.solver
    with pytest.raises(ValueError, match="trust_region"):
        stones.trial_spec("miqp", 2, "opt", 0.35, 0, trust_region="never")
    path = tmp_path / "r.jsonl"
    with path.open("w") as fh:
        for s in specs:
            res = {"success": stones.TRUST in s or s["seed"] == 0, "reason": "x", "steps": 1,
                   "sim_time": 1.0, "solves": 10, "fallbacks": 0, "solve_ms_median": 1.0,
                   "solve_ms_max": 2.0}
            fh.write(json.dumps({"key": trial_key(s), "spec": s, "result": res, "error": None}) + "\n")
    out = tmp_path / "t.json"
    assert main(["bench", "stones", "--grid", "timing", "--d-min", "0.4", "--trials", "2",
                 "--trust-region", "stance", "thesis", "--results", str(path), "--summarise",
                 "--json", str(out), "--png", "", "--no-progress"]) == 0
    rows = json.loads(out.read_text())["runs"]
    got = {(r["timing"], r.get(stones.TRUST, "absent")): r["successes"] for r in rows}
    assert got == {("opt", "absent"): 1, ("fixed", "absent"): 1, ("opt", "thesis"): 2,
                   ("fixed", "thesis"): 2}
