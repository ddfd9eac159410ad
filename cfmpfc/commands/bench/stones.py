"""Success rates on random stepping stones: timing optimisation (fig. 5.11) and MIQP vs ADMM over the horizon (fig. 8.2).

Reduced-order closed loop (hybrid ALIP, cfmpfc.sim.alip_sim): the thesis's figures come from
the full robot in MuJoCo; `bench walking` runs that. Every configuration walks the same
seeded terrains (seed, seed + 1, ...) with the same seeded disturbances, so the comparisons
are paired. The reduced-order loop tracks plans perfectly, so without disturbances every
configuration succeeds; by default touchdowns miss the plan by 1 cm (std) and the controller
sees a noisy ALIP state, standing in for the tracking and estimation errors of the full
robot. The trials run as Dask tasks (cfmpfc.commands.bench.sweep): `--jobs`, `--scheduler`,
resumable `--results` file. Prints a table with Wilson 95 % intervals, writes `--json PATH`
and PNG plots.

`--miqp-max-nodes NODES` (repeatable, `none` = exact) runs every MIQP configuration with
that node budget for the branch and bound, the incumbent taken when it is spent, as a
real-time user of an MIQP solver runs it. A node budget, not a time limit, so that the
table does not depend on the worker count or the load. Budgeted trials are their own
specs (and rows, and curves); exact ones keep the specs they always had. The table adds
how often the budget was spent and the solve times.

`--trust-region thesis stance` (MpfcSettings.trust_region; default: thesis) says when
MPFC's trust region on p_1 applies: "thesis" once 0.27 s of single stance or less is left
(section 5.1.4), "stance" from a stance's second solve on, the rule every result committed
before 2026-12-24 ran with. A "stance" spec has no field for it, so those results keep
their keys; the table and the plots then have one row and curve per rule.
"""
from __future__ import annotations

import argparse

import numpy as np

from cfmpfc.commands import write_json
from cfmpfc.commands.bench.sweep import (add_sweep_arguments, format_rate as _fmt, group_rates,
                                         options_from, run_sweep)
from cfmpfc.transcription.alip_mpfc import TRUST_REGIONS

GRIDS = ("timing", "horizon")
FIELDS = ("solver", "horizon", "timing", "d_min")
BUDGET = "miqp_max_nodes"             # the MIQP's node budget: a spec field only when set
TRUST = "trust_region"                # MpfcSettings.trust_region, a spec field only when not
TRUST_ABSENT = "stance"               # this rule, the one of the results committed before 2026-12-24
TABLE_FIELDS = FIELDS + (BUDGET, TRUST)   # what the tables group by
D_MINS = tuple(round(0.35 + 0.05 * k, 4) for k in range(8))     # 35..70 cm (fig. 5.11)


def trial_spec(solver: str, horizon: int, timing: str, d_min: float, seed: int,
               footstep_noise: float = 0.01, state_noise: float = 1.0,
               admm_rho: float = 0.1, admm_iterations: int = 0,
               miqp_max_nodes: int | None = None, trust_region: str = "thesis") -> dict:
    """A trial as a plain dict: everything its outcome depends on, its seed included.

    ``miqp_max_nodes`` (solver miqp only) is the branch and bound's node budget, whose
    incumbent the controller then takes (ControllerSettings.miqp_max_nodes). It enters
    the spec only when set, so an exact trial keeps the spec, and the results-file key, it
    had before budgets existed, and a budgeted trial is never mistaken for it.
    ``trust_region`` (`MpfcSettings.trust_region`) likewise enters only when it is not
    "stance", the rule of the results committed before it existed."""
    if timing not in ("opt", "fixed"):
        raise ValueError(f"timing: expected 'opt' or 'fixed', got {timing!r}")
    if trust_region not in TRUST_REGIONS:
        raise ValueError(f"trust_region: expected one of {TRUST_REGIONS}, got {trust_region!r}")
    spec = {"solver": solver, "horizon": int(horizon), "timing": timing, "d_min": round(float(d_min), 4),
            "seed": int(seed), "footstep_noise": float(footstep_noise), "state_noise": float(state_noise),
            "admm_rho": float(admm_rho), "admm_iterations": int(admm_iterations)}
    if miqp_max_nodes is not None:
        from cfmpfc.control.mpfc import ControllerSettings
        ControllerSettings(solver=solver, miqp_max_nodes=miqp_max_nodes)  # its own checks
        spec[BUDGET] = int(miqp_max_nodes)
    if trust_region != TRUST_ABSENT:
        spec[TRUST] = trust_region
    return spec


def table_records(records: list[dict]) -> list[dict]:
    """The records with the absent fields filled in (budget None: exact; the trust-region
    rule TRUST_ABSENT) for grouping."""
    return [{**r, "spec": {BUDGET: None, TRUST: TRUST_ABSENT, **r["spec"]}} for r in records]


def controller_settings(spec: dict):
    """The MPFC controller's settings of a trial (defaults but for the spec's fields)."""
    from cfmpfc.control.mpfc import ControllerSettings
    from cfmpfc.transcription.alip_mpfc import MpfcSettings

    mpfc = MpfcSettings(horizon=spec["horizon"], optimise_timing=spec["timing"] == "opt",
                        trust_region=spec.get(TRUST, TRUST_ABSENT))
    return ControllerSettings(mpfc=mpfc, solver=spec["solver"], admm_rho=spec["admm_rho"],
                              admm_iterations=spec["admm_iterations"], miqp_max_nodes=spec.get(BUDGET))


def run_trial(spec: dict) -> dict:
    """One closed-loop walk over the seeded terrain of ``spec`` (a Dask task)."""
    from cfmpfc.control.mpfc import MpfcController
    from cfmpfc.sim.alip_sim import AlipSimSettings, simulate
    from cfmpfc.terrain import stepping_stones

    terrain = stepping_stones(np.random.default_rng(spec["seed"]), d_min=spec["d_min"])
    controller = MpfcController(terrain.footholds, controller_settings(spec))
    sim = AlipSimSettings(footstep_noise=spec["footstep_noise"], state_noise=spec["state_noise"])
    run = simulate(terrain, controller, sim, rng=np.random.default_rng(spec["seed"]))
    t = np.asarray(run.solve_times) * 1e3
    out = {"success": bool(run.success), "reason": run.reason, "steps": int(run.steps),
           "sim_time": float(run.sim_time), "solves": int(controller.stats["solves"]),
           "fallbacks": int(controller.stats["fallbacks"]),
           "solve_ms_median": float(np.median(t)) if t.size else None,
           "solve_ms_max": float(t.max()) if t.size else None}
    if BUDGET in spec:  # ticks planned with the budget-limited incumbent, and the p99 solve
        out["budget_limited"] = int(controller.stats["budget_limited"])
        out["solve_ms_p99"] = float(np.percentile(t, 99)) if t.size else None
    return out


def grid_specs(grids, d_mins, horizons, trials: int, seed: int, footstep_noise: float,
               state_noise: float, budgets=(None,), trust_regions=("thesis",)) -> list[dict]:
    """Fig. 5.11 (MIQP, N = 2, Opt-T vs Fixed-T over d_min) and fig. 8.2 (d_min 35 cm, opt
    timing, MIQP vs ADMM over N): ``trials`` seeded terrains per configuration. Every MIQP
    configuration runs once per node budget in ``budgets`` (None: exact); ADMM has none.
    Every configuration runs once per rule in ``trust_regions``."""
    cfgs = []
    if "timing" in grids:
        cfgs += [("miqp", 2, t, d, b) for t in ("opt", "fixed") for d in d_mins for b in budgets]
    if "horizon" in grids:
        cfgs += [("miqp", n, "opt", 0.35, b) for b in budgets for n in horizons]
        cfgs += [("admm", n, "opt", 0.35, None) for n in horizons]
    specs = []
    for r in dict.fromkeys(trust_regions):
        for s, n, t, d, b in dict.fromkeys(cfgs):
            specs += [trial_spec(s, n, t, d, seed + k, footstep_noise, state_noise, miqp_max_nodes=b,
                                 trust_region=r) for k in range(trials)]
    return specs


def node_budget(text: str) -> int | None:
    """``--miqp-max-nodes``: a positive node count, or ``none`` (the exact search)."""
    if text.lower() == "none":
        return None
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a node count >= 1 or 'none', got {text!r}")
    return n


def solve_stats(rows: list[dict], records: list[dict]) -> list[dict]:
    """Per group_rates row (its TABLE_FIELDS, trials): its trials' MPFC solves, the ticks
    planned with a budget-limited incumbent (budgeted rows), and the solve times: median
    of the trials' medians, largest p99 (budgeted rows) and largest solve, in ms."""
    out = []
    for r in rows:
        res = [rec["result"] for rec in records if rec.get("result") is not None
               and all(rec["spec"][f] == r[f] for f in TABLE_FIELDS)]
        med = [x["solve_ms_median"] for x in res if x["solve_ms_median"] is not None]
        st = {**{f: r[f] for f in TABLE_FIELDS}, "trials": r["trials"],
              "solves": int(sum(x["solves"] for x in res))}
        if r[BUDGET] is not None:
            st["budget_limited"] = int(sum(x["budget_limited"] for x in res))
            p99 = [x["solve_ms_p99"] for x in res if x.get("solve_ms_p99") is not None]
            st["solve_ms_p99_max"] = float(max(p99)) if p99 else None
        st["solve_ms_median"] = float(np.median(med)) if med else None
        st["solve_ms_max"] = max((x["solve_ms_max"] for x in res if x["solve_ms_max"] is not None),
                                 default=None)
        out.append(st)
    return out


def json_row(row: dict) -> dict:
    """A table row for the JSON without its absent fields (an exact row without the budget,
    a "stance" row without the trust region), as the rows committed before them."""
    return {k: v for k, v in row.items()
            if not ((k == BUDGET and v is None) or (k == TRUST and v == TRUST_ABSENT))}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--grid", action="append", dest="grids", choices=GRIDS,
                   help="experiment to run (repeatable; default both): timing = fig. 5.11, horizon = fig. 8.2")
    p.add_argument("--seed", type=int, default=0, help="first terrain seed (default 0)")
    p.add_argument("--trials", type=int, default=50, help="terrains per configuration (50)")
    p.add_argument("--d-min", type=float, action="append", dest="d_min", metavar="METRES",
                   help="smallest stone side (repeatable; default 0.35 to 0.70 in 5 cm steps)")
    p.add_argument("--horizon", type=int, action="append", dest="horizons",
                   help="horizons for MIQP vs ADMM (repeatable; default 2..6)")
    p.add_argument("--footstep-noise", type=float, default=0.01,
                   help="std of the touchdown tracking error in metres (0.01)")
    p.add_argument("--state-noise", type=float, default=1.0,
                   help="ALIP state measurement noise: std 1 cm CoM and 1 kg m^2/s per unit (1.0)")
    p.add_argument("--miqp-max-nodes", type=node_budget, action="append", dest="budgets",
                   metavar="NODES|none",
                   help="MIQP node budget, its incumbent taken when spent (repeatable: every MIQP "
                        "configuration runs per budget; 'none': exact, the default)")
    add_trust_region_argument(p)
    add_sweep_arguments(p, "out/sweeps/stones.jsonl")
    p.add_argument("--png", default="out/bench_stones.png", help="plot path ('' for none)")
    p.add_argument("--json", default=None, metavar="PATH", help="write the table as JSON")


def add_trust_region_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trust-region", nargs="+", choices=TRUST_REGIONS, default=["thesis"],
                   help="when MPFC's trust region on p_1 applies (MpfcSettings.trust_region): "
                        "thesis (default) once 0.27 s of single stance is left, stance from the "
                        "stance's second solve on (the committed results' rule); several: paired")


def main(args: argparse.Namespace) -> int:
    grids = tuple(args.grids or GRIDS)
    d_mins = [round(d, 4) for d in (args.d_min or D_MINS)]
    horizons = args.horizons or [2, 3, 4, 5, 6]
    budgets = list(dict.fromkeys(args.budgets or [None]))
    rules = list(dict.fromkeys(args.trust_region))
    specs = grid_specs(grids, d_mins, horizons, args.trials, args.seed, args.footstep_noise,
                       args.state_noise, budgets, rules)
    try:
        records = run_sweep(run_trial, specs, args.results, options_from(args, "stones"))
    except KeyboardInterrupt:
        return 130
    records = table_records(records)
    runs = group_rates(records, TABLE_FIELDS)
    stats = solve_stats(runs, records)
    errors = [r for r in records if r.get("error")]
    print(f"disturbances: touchdown error std {args.footstep_noise} m, state noise {args.state_noise}")
    print(f"{len(records)} closed-loop runs (results in {args.results}; {len(errors)} failed with an error)\n")

    def row(**match):
        return next((r for r in runs if all(r[k] == v for k, v in match.items())), None)

    for rule in rules:
        tr = {TRUST: rule}
        if "timing" in grids:
            for b in budgets:
                print("Timing optimisation (MIQP, N = 2" + ("" if b is None else f", budget {b} nodes")
                      + f", trust region {rule}): success rate [Wilson 95 %] by d_min")
                print(f"{'d_min [m]':>10} {'Opt-T':>22} {'Fixed-T':>22}")
                for d in d_mins:
                    cells = [row(d_min=d, timing=t, horizon=2, solver="miqp", **{BUDGET: b}, **tr)
                             for t in ("opt", "fixed")]
                    print(f"{d:>10.2f} " + " ".join(_fmt(c) for c in cells))
        if "horizon" in grids:
            names = [_label("miqp", b) for b in budgets] + ["ADMM"]
            print(f"\nMIQP vs ADMM (d_min = 0.35 m, trust region {rule}): success rate [Wilson 95 %] by horizon")
            print(f"{'N':>3}" + "".join(f" {nm:>22}" for nm in names))
            for n in horizons:
                cells = [row(horizon=n, solver="miqp", timing="opt", d_min=0.35, **{BUDGET: b}, **tr)
                         for b in budgets]
                cells.append(row(horizon=n, solver="admm", timing="opt", d_min=0.35, **tr))
                print(f"{n:>3}" + "".join(f" {_fmt(c)}" for c in cells))
    _solve_table(stats)
    if errors:
        print(f"(* configurations with trials that raised; first error: {errors[0]['error']})")
    if args.png:
        _plots(args.png, grids, runs, d_mins, horizons, budgets, rules)
    write_json(args.json, {"runs": [json_row(r) for r in runs], "solve_stats": stats,
                           "errors": [{"spec": e["spec"], "error": e["error"]} for e in errors]})
    return 0


def _label(solver: str, budget: int | None) -> str:
    return solver.upper() + ("" if budget is None else f" ({budget} nodes)")


def _solve_table(stats: list[dict]) -> None:
    """Solve times per configuration, and how often the node budget was spent."""
    print(f"\n{'solver':>18} {'N':>2} {'d_min':>5} {'timing':>6} {'trust':>6} {'runs':>4} {'solves':>7} "
          f"{'budget hit':>15} {'median ms':>9} {'p99 ms':>7} {'max ms':>8}")
    for r in stats:
        hit = "-" if r[BUDGET] is None else \
            f"{r['budget_limited']} ({100 * r['budget_limited'] / max(r['solves'], 1):.2f} %)"
        p99 = r.get("solve_ms_p99_max")
        fmt = lambda v, w: f"{'-':>{w}}" if v is None else f"{v:>{w}.2f}"  # noqa: E731
        print(f"{_label(r['solver'], r[BUDGET]):>18} {r['horizon']:>2} {r['d_min']:>5.2f} {r['timing']:>6} "
              f"{r[TRUST]:>6} "
              f"{r['trials']:>4} {r['solves']:>7} {hit:>15} {fmt(r['solve_ms_median'], 9)} "
              f"{fmt(p99, 7)} {fmt(r['solve_ms_max'], 8)}")
    print("(median: of the runs' median solve; p99: the largest of the runs' 99th percentiles; "
          "max: the largest solve)")


def _plots(png: str, grids, runs, d_mins, horizons, budgets=(None,), rules=("thesis",)) -> None:
    from cfmpfc.viz.plots import plot_success_rates

    def curve(xs, **match):
        rows = [next((r for r in runs if all(r[k] == v for k, v in {**match, **x}.items())), None) for x in xs]
        return ([r["rate"] if r else np.nan for r in rows],
                [r["wilson95"] if r else (np.nan, np.nan) for r in rows])

    def rule_label(rule):     # the default rule unlabelled, as in `bench walking`'s plot
        return "" if rule == "thesis" else f" (trust region: {rule})"

    written = []
    if "timing" in grids:
        curves, bands = {}, {}
        for t, label in (("opt", "Opt-T"), ("fixed", "Fixed-T")):
            for b in budgets:
                for rule in rules:
                    rates, ci = curve([{"d_min": d} for d in d_mins], timing=t, solver="miqp", horizon=2,
                                      **{BUDGET: b, TRUST: rule})
                    name = f"{label} ({_label('miqp', b)}, N=2){rule_label(rule)}"
                    curves[name], bands[name] = (d_mins, rates), ci
        written.append(plot_success_rates(curves, png, "d_min [m]",
                                          "Random stepping stones, reduced-order loop (cf. fig. 5.11)", bands))
    if "horizon" in grids:
        curves, bands = {}, {}
        for s, b in [("miqp", b) for b in budgets] + [("admm", None)]:
            for rule in rules:
                # a budgeted curve (its own label and colour) has points where it was run only
                rates, ci = curve([{"horizon": n} for n in horizons], solver=s, timing="opt", d_min=0.35,
                                  **{BUDGET: b, TRUST: rule})
                name = _label(s, b) + rule_label(rule)
                curves[name], bands[name] = (horizons, rates), ci
        png2 = str(png).replace(".png", "_horizon.png")
        written.append(plot_success_rates(curves, png2, "footstep horizon N",
                                          "MIQP vs ADMM, d_min 0.35 m, reduced-order loop (cf. fig. 8.2)", bands))
    print("wrote " + " and ".join(str(w) for w in written))
