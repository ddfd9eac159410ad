"""Cassie walks every scene and N seeded stepping-stone fields in MuJoCo: success, distance, speed.

The closed loop of `cfmpfc sim mpfc` (MuJoCo at 2 kHz, spring model, collision capsules,
motor curve; ALIP MPFC + OSC; ground truth) on flat, beam, stairs, blocks and freeform,
and on --trials stepping-stone fields of table 5.1 (d_min 50 cm, seeds --seed,
--seed + 1, ...). ``--controller cfmpfc`` walks the closed loop of `cfmpfc sim cfmpfc`
instead (CF-MPFC + PD on the fixed-spring plant, HPIPM at 20 Hz; issue 11's scenes: flat
with its changing command, beam, stairs, blocks; no freeform, CF-MPFC plans no yaw) and
adds the touchdown error against the plan and the MuJoCo swing-foot clearance. Each run
is one Dask task (cfmpfc.commands.bench.sweep: --jobs, --scheduler, a resumable --results
file); a run's outcome depends only on its spec. Prints a table of success, fall reason,
distance and mean speed against the command.

--starts K walks each scene and field from K start poses, shifted 0, 1, 2, ... mm in x
(--start-step): a walk is a chaotic system, and one start is one sample of its outcome
(last-digit differences grow to centimetres within a second). The table then ends with
the successes per scene and field over its starts.

JSON (--json PATH): {"runs": [{"terrain", "seed", "success", "reason", "distance_m",
"sim_s", "mean_speed", "command", "footsteps", "footsteps_on_footholds"} (cfmpfc also
"touchdown_error_m": {"mean", "max"}, "min_clearance_m"), "start_dx"}], with --starts > 1
also "start_rates": [{"terrain", "seed", "starts", "successes"}]}.

--sweep stones: success rates on the stepping stones of table 5.1 instead (thesis figs.
5.11 and 8.2 on the full robot): every combination of --d-min, --mpfc-timing (opt:
step timing optimised, fixed: not), --solver (miqp, admm: m = 0, rho = 0.1 as chosen in
8.2.2), --horizon and, for MIQP, --miqp-max-nodes (a node budget, whose incumbent MPFC
takes when spent; 'none': exact) walks --trials seeded fields (seeds --seed, --seed + 1, ..., the
same for every combination, so the comparisons are paired); the walking controller's
MPFC settings are table B.1's with only those fields replaced; --trust-region thesis
stance also compares when the trust region on p_1 applies (MpfcSettings.trust_region). Prints a table with
Wilson 95 % intervals, writes --json PATH and a --png plot against d_min (or, with one
d_min, against the horizon). Trials are submitted seed by seed, so a sweep stopped early
has about as many trials in every combination; --summarise makes the table and plot
from the trials in --results without running any.

JSON of --sweep stones: {"sweep": "stones", "trials_requested", "runs": [{"d_min",
"mpfc_timing", "solver", "horizon", "miqp_max_nodes" (budgeted rows only), "trials", "successes",
"errors", "rate", "wilson95": [lo, hi], "reasons": {reason: count}, "walk_wall_s_median",
"mpfc_ms_median", "mpfc_ms_p99_max", "mpfc_ms_max"}],
"errors": [{"spec", "error"}]} (d_min in metres; trials counts the finished walks).
"""
from __future__ import annotations

import argparse
import math
from dataclasses import replace
from functools import partial
from itertools import product

from cfmpfc.commands import write_json
from cfmpfc.commands.bench.stones import (BUDGET, D_MINS, TRUST, TRUST_ABSENT, add_trust_region_argument,
                                          json_row, node_budget)
from cfmpfc.commands.bench.sweep import (add_sweep_arguments, format_rate, group_rates,
                                         options_from, run_sweep)
from cfmpfc.sim.run_settings import MAX_START_OFFSET

FIXED_SCENES = ("flat", "beam", "stairs", "blocks", "freeform")
CFMPFC_SCENES = ("flat", "beam", "stairs", "blocks")      # CF-MPFC plans no yaw: no freeform
CONTROLLERS = ("mpfc", "standing", "cfmpfc")
CFMPFC_KEYS = ("touchdown_error_m", "min_clearance_m")
SWEEPS = ("stones",)
MPFC_TIMINGS = ("opt", "fixed")
SOLVERS = ("miqp", "admm")
STONE_FIELDS = ("d_min", "mpfc_timing", "solver", "horizon")
TABLE_FIELDS = STONE_FIELDS + (BUDGET, TRUST)  # what the table groups by (BUDGET: MIQP's node budget)


def trial_spec(terrain: str, seed: int | None = None, seconds: float | None = None,
               controller: str = "mpfc", timing: str = "ideal", start_dx: float = 0.0,
               swing_midpoint: float | None = None, swing_shank: float = 0.0) -> dict:
    """A run as a plain dict: everything its outcome depends on (``start_dx``, the start
    pose's x shift of a robustness trial, and ``swing_midpoint``, CF-MPFC's between-knot
    clearance weight on every terrain, only when given: None walks the walker's default,
    `cfmpfc_walker.midpoint_weight`; ``swing_shank``, its tarsus clearance weight, only
    when not 0, so a run keeps the spec and results-file key it had before it existed)."""
    spec = {"terrain": terrain, "seed": None if seed is None else int(seed),
            "seconds": None if seconds is None else float(seconds),
            "controller": controller, "timing": timing}
    if start_dx:
        spec["start_dx"] = round(float(start_dx), 9)
    if swing_midpoint is not None:
        if controller != "cfmpfc":
            raise ValueError(f"swing_midpoint: a CF-MPFC weight, got controller {controller!r}")
        if not (math.isfinite(swing_midpoint) and swing_midpoint >= 0):
            raise ValueError(f"swing_midpoint: expected a weight >= 0, got {swing_midpoint!r}")
        spec["swing_midpoint"] = float(swing_midpoint)
    if swing_shank:
        if controller != "cfmpfc":
            raise ValueError(f"swing_shank: a CF-MPFC weight, got controller {controller!r}")
        if not (math.isfinite(swing_shank) and swing_shank > 0):
            raise ValueError(f"swing_shank: expected a weight >= 0, got {swing_shank!r}")
        spec["swing_shank"] = float(swing_shank)
    return spec


def stones_spec(d_min: float, seed: int, mpfc_timing: str = "opt", solver: str = "miqp",
                horizon: int = 2, seconds: float | None = None, timing: str = "ideal",
                miqp_max_nodes: int | None = None, trust_region: str = "thesis") -> dict:
    """A stepping-stone walk of the sweep: a :func:`trial_spec` plus the stones' ``d_min``
    and the MPFC fields it replaces in table B.1 (checked here, before any walk).
    ``miqp_max_nodes`` (solver miqp): the branch and bound's node budget, whose incumbent
    MPFC takes when spent; in the spec only when set, so an exact walk keeps the spec and
    results-file key it had before budgets existed. ``trust_region``
    (`MpfcSettings.trust_region`) likewise only when it is not "stance", the rule of the
    results committed before it existed."""
    if not (isinstance(d_min, (int, float)) and math.isfinite(d_min) and d_min > 0):
        raise ValueError(f"d_min: expected a positive size in metres, got {d_min!r}")
    if mpfc_timing not in MPFC_TIMINGS:
        raise ValueError(f"mpfc_timing: expected one of {MPFC_TIMINGS}, got {mpfc_timing!r}")
    if solver not in SOLVERS:
        raise ValueError(f"solver: expected one of {SOLVERS}, got {solver!r}")
    spec = {**trial_spec("stones", seed, seconds, "mpfc", timing), "d_min": round(float(d_min), 4),
            "mpfc_timing": mpfc_timing, "solver": solver, "horizon": horizon}
    if miqp_max_nodes is not None:
        spec[BUDGET] = miqp_max_nodes
    if trust_region != TRUST_ABSENT:
        spec[TRUST] = trust_region
    from cfmpfc.control.mpfc import ControllerSettings
    mpfc_settings(spec, ControllerSettings())           # horizon etc.: the settings' own checks
    return spec


def mpfc_settings(spec: dict, base):
    """Table B.1's ControllerSettings ``base`` with the spec's horizon, timing and solver
    (and node budget, if the spec has one)."""
    budget = {BUDGET: spec[BUDGET]} if BUDGET in spec else {}
    return replace(base, solver=spec["solver"], **budget, mpfc=replace(
        base.mpfc, horizon=spec["horizon"], optimise_timing=spec["mpfc_timing"] == "opt",
        trust_region=spec.get(TRUST, TRUST_ABSENT)))


def run_trial(spec: dict) -> dict:
    """One closed-loop walk of ``spec`` (deterministic; a Dask task)."""
    from cfmpfc.commands.sim.mpfc import result_json, run_scene
    from cfmpfc.sim.scenes import build_scene

    offset = (spec.get("start_dx", 0.0), 0.0)
    if "d_min" in spec:                                  # a walk of --sweep stones
        scene = build_scene("stones", spec["seed"], None, spec["seconds"], d_min=spec["d_min"])
        record, _ = run_scene(scene, "mpfc", spec["timing"], mpfc=partial(mpfc_settings, spec))
        out = result_json(scene, record)
    elif spec["controller"] == "cfmpfc":
        from cfmpfc.commands.sim import cfmpfc as cf
        scene = cf.cfmpfc_scene(spec["terrain"], spec["seed"] or 0, None, spec["seconds"])
        from cfmpfc.control.cfmpfc_walker import walker_settings
        walker = walker_settings(spec.get("swing_midpoint"),
                                 swing_shank=spec.get("swing_shank", 0.0))
        record, loop, _ = cf.run_cfmpfc(scene, spec["timing"], start_offset=offset,
                                        walker_settings=walker)
        out = cf.result_json(scene, record, loop, spec["timing"])
    else:
        scene = build_scene(spec["terrain"], spec["seed"] or 0, None, spec["seconds"])
        record, _ = run_scene(scene, spec["controller"], spec["timing"], start_offset=offset)
        out = result_json(scene, record)
    out["detail"] = record.meta.get("detail", "")
    return out


def specs_for(trials: int, seed: int, seconds: float | None, controller: str,
              timing: str, starts: int = 1, start_step: float = 0.001,
              scenes=None, swing_midpoint: float | None = None,
              swing_shank: float = 0.0) -> list[dict]:
    """Every scene (or those of ``scenes``), then ``trials`` stone fields; each from
    ``starts`` start poses, shifted by 0, ``start_step``, 2 ``start_step``, ... in x (a walk
    is a chaotic system: one start is one sample of its outcome)."""
    own = CFMPFC_SCENES if controller == "cfmpfc" else FIXED_SCENES
    if scenes is None:
        scenes = own
    elif any(name not in own for name in scenes):
        raise ValueError(f"--scenes: expected some of {', '.join(own)} for {controller}, got "
                         f"{', '.join(scenes)}")
    runs = [(name, None) for name in scenes] + [("stones", seed + k) for k in range(trials)]
    return [trial_spec(name, sd, seconds, controller, timing, k * start_step, swing_midpoint,
                       swing_shank)
            for k in range(starts) for name, sd in runs]


def stones_specs(d_mins, mpfc_timings, solvers, horizons, trials: int, seed: int,
                 seconds: float | None = None, timing: str = "ideal",
                 budgets=(None,), trust_regions=("thesis",)) -> list[dict]:
    """Every combination, ``trials`` seeds each; seed by seed, so that a sweep stopped
    early has about as many walks in every combination. MIQP combinations run once per
    node budget in ``budgets`` (None: exact); ADMM has none."""
    cfgs = list(dict.fromkeys((d, t, s, n, b if s == "miqp" else None, r)
                              for d, t, s, n, b, r in product(d_mins, mpfc_timings, solvers,
                                                              horizons, budgets, trust_regions)))
    return [stones_spec(d, seed + k, t, s, n, seconds, timing, b, r)
            for k in range(trials) for d, t, s, n, b, r in cfgs]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trials", type=int, default=10, help="stepping-stone fields (10)")
    p.add_argument("--seed", type=int, default=0, help="first stepping-stones seed (0)")
    p.add_argument("--seconds", type=float, default=None,
                   help="simulated time per run at most (default: each scene's own)")
    p.add_argument("--timing", default="ideal", choices=("ideal", "realtime"))
    p.add_argument("--starts", type=int, default=1,
                   help="start poses per scene and field, shifted by --start-step in x (1)")
    p.add_argument("--start-step", type=float, default=0.001, metavar="METRES",
                   help="x shift between start poses (0.001 m)")
    p.add_argument("--controller", default="mpfc", choices=CONTROLLERS,
                   help="mpfc (ALIP MPFC + OSC, default), standing, or cfmpfc (CF-MPFC + PD)")
    p.add_argument("--scenes", nargs="*", default=None, metavar="SCENE",
                   help="the scenes to walk besides the stone fields (default: all of the "
                        "controller's; none with an empty list)")
    p.add_argument("--swing-midpoint", type=float, default=None, metavar="W",
                   help="--controller cfmpfc: the between-knot swing clearance weight on every "
                        "terrain, as in `sim cfmpfc --swing-midpoint` (default: the walker's, "
                        "1000 where the terrain has 10 cm or more of height change; 0: off)")
    p.add_argument("--swing-shank", type=float, default=0.0, metavar="W",
                   help="--controller cfmpfc: the tarsus clearance weight, as in `sim cfmpfc "
                        "--swing-shank` (default 0: off)")
    add_sweep_arguments(p, "out/sweeps/walking.jsonl")
    p.add_argument("--json", default=None, metavar="PATH", help="write the runs as JSON")
    g = p.add_argument_group("--sweep stones (success rates; --trials fields per combination)")
    g.add_argument("--sweep", default=None, choices=SWEEPS,
                   help="stones: success rates over the combinations below (default: scenes)")
    g.add_argument("--d-min", type=float, nargs="+", dest="d_min", metavar="METRES",
                   help="smallest stone sides (default 0.35 to 0.70 in 5 cm steps)")
    g.add_argument("--mpfc-timing", nargs="+", choices=MPFC_TIMINGS, default=list(MPFC_TIMINGS),
                   help="step timing optimised (opt) or fixed (default: both)")
    g.add_argument("--solver", nargs="+", choices=SOLVERS, default=["miqp"],
                   help="MPFC's solver (default miqp)")
    g.add_argument("--horizon", type=int, nargs="+", default=[2], metavar="N",
                   help="MPFC's footstep horizon (default 2, table B.1)")
    g.add_argument("--miqp-max-nodes", nargs="+", type=node_budget, default=[None],
                   dest="budgets", metavar="NODES|none",
                   help="MIQP's node budget, its incumbent taken when spent (several: each MIQP "
                        "combination per budget; 'none': exact, the default)")
    add_trust_region_argument(g)
    g.add_argument("--png", default="out/bench_walking_stones.png", help="plot path ('' for none)")


def main(args: argparse.Namespace) -> int:
    if args.trials < 0:
        print("cfmpfc bench walking: --trials must be >= 0")
        return 2
    if args.sweep == "stones":
        return stones_main(args)
    if args.starts < 1 or not (0 < args.start_step and
                               (args.starts - 1) * args.start_step <= MAX_START_OFFSET):
        print("cfmpfc bench walking: --starts must be >= 1 and --start-step > 0 with "
              f"(starts - 1) * start-step <= {MAX_START_OFFSET} m")
        return 2
    try:
        specs = specs_for(args.trials, args.seed, args.seconds, args.controller, args.timing,
                          args.starts, args.start_step, args.scenes, args.swing_midpoint,
                          args.swing_shank)
    except ValueError as exc:
        print(f"cfmpfc bench walking: {exc}")
        return 2
    if not specs:
        print("cfmpfc bench walking: nothing to walk (no scenes and --trials 0)")
        return 2
    records = run_sweep(run_trial, specs, args.results, options_from(args, "walks"))
    runs = []
    print(f"{'terrain':>10} {'seed':>5} {'start':>6} {'result':>8} {'reason':>20} "
          f"{'distance':>9} {'speed vx':>9} {'command':>8} {'steps':>6} {'on hold':>8}")
    for rec in records:
        spec, res = rec["spec"], rec.get("result")
        seed = "-" if spec["seed"] is None else str(spec["seed"])
        dx = spec.get("start_dx", 0.0)
        start = f"{1000 * dx:+.0f}mm" if dx else "0"
        if res is None:
            runs.append({"terrain": spec["terrain"], "seed": spec["seed"], "start_dx": dx,
                         "success": False, "reason": "error", "distance_m": None,
                         "error": rec.get("error")})
            print(f"{spec['terrain']:>10} {seed:>5} {start:>6} {'ERROR':>8} "
                  f"{rec.get('error', '')[:60]}")
            continue
        runs.append({**{k: res[k] for k in ("terrain", "seed", "success", "reason", "distance_m",
                                            "sim_s", "mean_speed", "command", "footsteps",
                                            "footsteps_on_footholds") + CFMPFC_KEYS if k in res},
                     "start_dx": dx})
        extra = ""
        if "touchdown_error_m" in res:
            td, clear = res["touchdown_error_m"], res["min_clearance_m"]
            extra = (f"  td error {_cm(td['mean'])} / {_cm(td['max'])} cm, "
                     f"clearance {_cm(clear)} cm")
        print(f"{spec['terrain']:>10} {seed:>5} {start:>6} {'ok' if res['success'] else 'FAILED':>8} "
              f"{res['reason']:>20} {res['distance_m']:>8.2f}m {res['mean_speed'][0]:>9.3f} "
              f"{res['command'][0]:>8.3f} {res['footsteps']:>6} "
              f"{res['footsteps_on_footholds']:>8}{extra}")
    stones = [r for r in runs if r["terrain"] == "stones" and not r["start_dx"]]
    if stones:
        print(f"stepping stones: {sum(r['success'] for r in stones)} of {len(stones)} fields")
    rates = start_rates(runs) if args.starts > 1 else []
    for r in rates:
        seed = "-" if r["seed"] is None else r["seed"]
        print(f"{r['terrain']:>10} {seed:>5}: {r['successes']} of {r['starts']} starts")
    write_json(args.json, {"runs": runs, **({"start_rates": rates} if rates else {})})
    return 0


def start_rates(runs: list[dict]) -> list[dict]:
    """Successes over the start poses of each scene or field, in first-seen order."""
    groups: dict = {}
    for r in runs:
        g = groups.setdefault((r["terrain"], r["seed"]), [])
        g.append(bool(r["success"]))
    return [{"terrain": t, "seed": sd, "starts": len(v), "successes": sum(v)}
            for (t, sd), v in groups.items()]


def _cm(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def stones_main(args: argparse.Namespace) -> int:
    """--sweep stones: run (or, with --summarise, read) the walks; table, JSON, plot."""
    if args.controller != "mpfc":
        print("cfmpfc bench walking: --sweep stones walks the mpfc controller only")
        return 2
    d_mins = list(dict.fromkeys(args.d_min or D_MINS))
    try:
        specs = stones_specs(d_mins, args.mpfc_timing, args.solver, args.horizon, args.trials,
                             args.seed, args.seconds, args.timing, list(dict.fromkeys(args.budgets)),
                             list(dict.fromkeys(args.trust_region)))
    except ValueError as exc:
        print(f"cfmpfc bench walking: {exc}")
        return 2
    try:
        records = run_sweep(run_trial, specs, args.results, options_from(args, "walks"))
    except KeyboardInterrupt:
        return 130
    rows = stones_rates(records)
    print(f"stepping stones (table 5.1), {len(records)} of {len(specs)} walks finished "
          f"(results in {args.results}); success rate [Wilson 95 %]")
    print(f"{'d_min [m]':>9} {'timing':>6} {'solver':>6} {'budget':>6} {'N':>2} {'trust':>6} "
          f"{'success':>22} {'walks':>5} {'wall s':>6} {'MPFC ms med':>11} {'p99':>6} {'max':>7}  outcomes")
    for r in rows:
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(r["reasons"].items()))
        wall = r["walk_wall_s_median"]
        ms = [("-" if v is None else f"{v:.{p}f}") for v, p in
              ((r["mpfc_ms_median"], 2), (r["mpfc_ms_p99_max"], 1), (r["mpfc_ms_max"], 0))]
        print(f"{r['d_min']:>9.2f} {r['mpfc_timing']:>6} {r['solver']:>6} "
              f"{'-' if r[BUDGET] is None else r[BUDGET]:>6} {r['horizon']:>2} "
              f"{r[TRUST]:>6} {format_rate(r)} {r['trials']:>5} {'-' if wall is None else f'{wall:.0f}':>6} "
              f"{ms[0]:>11} {ms[1]:>6} {ms[2]:>7}  {reasons}")
    print("(MPFC ms: median of the walks' median MPFC tick, the largest of their p99s, the largest tick)")
    errors = [r for r in records if r.get("error")]
    if errors:
        print(f"(* combinations with walks that raised; first error: {errors[0]['error']})")
    if args.png and rows:
        print(f"wrote {plot_stones(rows, args.png)}")
    write_json(args.json, {"sweep": "stones", "trials_requested": args.trials,
                           "runs": [json_row(r) for r in rows],
                           "errors": [{"spec": e["spec"], "error": e["error"]} for e in errors]})
    return 0


def stones_rates(records: list[dict]) -> list[dict]:
    """group_rates per combination, with the count of each outcome and the median wall
    time of a walk, in the order of the combinations."""
    import numpy as np

    records = [{**rec, "spec": {BUDGET: None, TRUST: TRUST_ABSENT, **rec["spec"]}}  # absent fields
               for rec in records]
    rows = group_rates(records, TABLE_FIELDS)
    for r in rows:
        mine = [rec for rec in records if all(rec["spec"][f] == r[f] for f in TABLE_FIELDS)]
        reasons: dict[str, int] = {}
        for rec in mine:
            res = rec.get("result")
            key = "error" if res is None else res["reason"]
            reasons[key] = reasons.get(key, 0) + 1
        wall = [rec["elapsed_s"] for rec in mine if rec.get("elapsed_s") is not None]
        r["reasons"] = reasons
        r["walk_wall_s_median"] = float(np.median(wall)) if wall else None
        ms = [rec["result"]["mpfc_ms"] for rec in mine if rec.get("result")
              and rec["result"].get("mpfc_ms", {}).get("median") is not None]
        r["mpfc_ms_median"] = float(np.median([m["median"] for m in ms])) if ms else None
        r["mpfc_ms_p99_max"] = float(max(m["p99"] for m in ms)) if ms else None
        r["mpfc_ms_max"] = float(max(m["max"] for m in ms)) if ms else None
    return rows


def plot_stones(rows: list[dict], png: str):
    """Success against d_min (or the horizon, when there is one d_min), a curve per
    combination of the other fields, Wilson 95 % bands."""
    from cfmpfc.viz.plots import plot_success_rates

    x = "d_min" if len({r["d_min"] for r in rows}) > 1 else "horizon"
    others = [f for f in TABLE_FIELDS if f != x]
    names = {"opt": "Opt-T", "fixed": "Fixed-T", "miqp": "MIQP", "admm": "ADMM"}
    curves, bands = {}, {}
    for cfg in dict.fromkeys(tuple(r.get(f) for f in others) for r in rows):
        mine = sorted((r for r in rows if tuple(r.get(f) for f in others) == cfg), key=lambda r: r[x])
        # a budgeted MIQP is its own curve, marked by its budget in the label
        label = " ".join("" if (f, v) in ((BUDGET, None), (TRUST, "thesis")) else
                         f"({v} nodes)" if f == BUDGET else
                         f"(trust region: {v})" if f == TRUST else
                         names.get(v, f"{'N' if f == 'horizon' else f}={v}")
                         for f, v in zip(others, cfg)).strip()
        curves[label] = ([r[x] for r in mine], [r["rate"] for r in mine])
        bands[label] = [r["wilson95"] for r in mine]
    xlabel = "d_min [m]" if x == "d_min" else "footstep horizon N"
    title = "Cassie in MuJoCo, random stepping stones (cf. fig. " + \
        ("5.11)" if x == "d_min" else "8.2)")
    return plot_success_rates(curves, png, xlabel, title, bands)
