"""Perceptive walking in MuJoCo (thesis 7.2.1): the scenes under ground truth and perception side by side, and the stepping stones of fig. 7.3.

ALIP MPFC + OSC on Cassie (the loop of `cfmpfc sim mpfc`) in two modes per scene:
``ground_truth`` (true state, the scene's footholds) and ``perceptive`` (the invariant EKF's
state, footholds from the pelvis depth camera through the elevation map, S3 and the
convex decomposition, delivered after the measured perception time, footstep heights
looked up on the map; cfmpfc.sim.perceived). ``perception`` (perceived footholds, true
state) can be added with --modes. Scenes: the 35 cm beam, 40 x 15 cm stairs up and down,
the brick steps, the sine ground and the crossing obstacle (--scenes). For each run: success or the fall
reason, distance, touchdowns on truly steppable terrain and the footstep margin to the
true edge (min and median over the touchdowns, cfmpfc.sim.margins), the perception
cycle's CPU time, the footholds' latency and the estimator's drift. The stepping-stone
experiment (--stones-trials N per d_min in --d-min, seeds --seed, --seed + 1, ...) gives
success rates per d_min and mode with Wilson 95 % intervals. Every run is one Dask task
of the sweep engine (cfmpfc.commands.bench.sweep: --jobs, --scheduler, resumable
--results); the footholds take effect a fixed --latency (10 ms, above the measured
perception cycle) after each frame so a run depends on its spec only ('measured': the
cycle's own CPU time, as `sim mpfc --perception` does).

JSON (--json PATH): {"scenes": [{"terrain", "mode", "success", "reason", "distance_m",
"touchdowns", "steppable", "min_margin_m", "median_margin_m", "perception_cpu_ms",
"latency_ms", "estimator_us", "drift_m", "yaw_drift_deg", "real_time_factor"}],
"stones": [{"d_min", "mode", "trials", "successes", "rate", "wilson95"}]}.
"""
from __future__ import annotations

import argparse

from cfmpfc.commands import write_json
from cfmpfc.commands.bench.stones import D_MINS      # fig. 7.3 sweeps fig. 5.11's sizes
from cfmpfc.commands.bench.sweep import add_sweep_arguments, group_rates, options_from, run_sweep

MODES = {"ground_truth": (False, False), "perception": (True, False),
         "perceptive": (True, True)}          # (perceived footholds, estimated state)
# footholds in force this long after each frame: above the measured perception cycle
# (median 7-10 ms), fixed so that a trial's outcome depends on its spec only
LATENCY_MS = 10.0


def trial_spec(terrain: str, mode: str, seed: int | None = None, d_min: float | None = None,
               seconds: float | None = None, latency_ms: float | None = LATENCY_MS) -> dict:
    """A run as a plain dict: everything its outcome depends on (``latency_ms`` None:
    the measured perception time, which varies from run to run)."""
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {tuple(MODES)}, got {mode!r}")
    if latency_ms is not None and not (0 <= float(latency_ms) < 1e3):
        raise ValueError(f"latency_ms: expected 0..1000 ms or None, got {latency_ms!r}")
    return {"terrain": terrain, "mode": mode, "seed": None if seed is None else int(seed),
            "d_min": None if d_min is None else round(float(d_min), 4),
            "seconds": None if seconds is None else float(seconds),
            "latency_ms": None if latency_ms is None else float(latency_ms)}


def run_trial(spec: dict) -> dict:
    """One closed-loop walk of ``spec`` (deterministic; a Dask task)."""
    from cfmpfc.commands.sim.mpfc import perceived_source, result_json, run_scene
    from cfmpfc.sim.margins import margin_summary, touchdown_margins
    from cfmpfc.sim.scenes import build_scene

    scene = build_scene(spec["terrain"], spec["seed"] or 0, None, spec["seconds"],
                        d_min=spec["d_min"] if spec["d_min"] is not None else 0.5)
    latency = spec.get("latency_ms")
    timing = {} if latency is None else {"latency": "fixed", "extra_latency_s": latency * 1e-3}
    source = perceived_source(*MODES[spec["mode"]], scene.seed or 0, snapshot_hz=0.0, **timing)
    record, loop = run_scene(scene, "mpfc", "ideal", None, source=source)
    out = result_json(scene, record)
    out.update(margin_summary(touchdown_margins(record, scene.terrain, loop.cassie)))
    out.update(mode=spec["mode"], d_min=spec["d_min"], detail=record.meta.get("detail", ""))
    src = out.pop("source", {})
    out["perception_cpu_ms"] = src.get("perception_cpu_ms", {}).get("median")
    out["latency_ms"] = src.get("delivery_latency_ms", {}).get("median")
    out["estimator_us"] = src.get("estimator_us", {}).get("median")
    est = src.get("estimation", {})
    out["drift_m"], out["yaw_drift_deg"] = est.get("position_drift_m"), est.get("yaw_drift_deg")
    out["source_counts"] = src.get("counts", {})
    return out


def specs_for(scenes, modes, stones_trials: int, d_mins, seed: int,
              seconds: float | None, latency_ms: float | None = LATENCY_MS) -> list[dict]:
    specs = [trial_spec(name, mode, seed if name == "bricks" else None, None, seconds,
                        latency_ms) for name in scenes for mode in modes]
    specs += [trial_spec("stones", mode, seed + k, d, seconds, latency_ms)
              for d in d_mins for mode in modes for k in range(stones_trials)]
    return specs


def _num(x, fmt: str, scale: float = 1.0) -> str:
    return "-" if x is None else format(x * scale, fmt)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from cfmpfc.sim.scenes import PERCEPTIVE_SCENES

    p.add_argument("--scenes", nargs="*", default=list(PERCEPTIVE_SCENES),
                   help=f"scenes to walk ({', '.join(PERCEPTIVE_SCENES)})")
    p.add_argument("--modes", nargs="+", default=["ground_truth", "perceptive"],
                   choices=tuple(MODES), help="ground_truth, perception, perceptive")
    p.add_argument("--stones-trials", type=int, default=3,
                   help="stepping-stone fields per d_min and mode (3; 0: none)")
    p.add_argument("--d-min", type=float, nargs="+", default=list(D_MINS),
                   help="stone sizes d_min in m (0.35 ... 0.70)")
    p.add_argument("--seed", type=int, default=0, help="first terrain seed (0)")
    p.add_argument("--seconds", type=float, default=None,
                   help="simulated time per run at most (default: each scene's own)")
    p.add_argument("--latency", default=str(LATENCY_MS), metavar="MS|measured",
                   help=f"footholds' latency after each frame: fixed ms ({LATENCY_MS:g}, "
                        "repeatable) or 'measured' (the perception CPU time; varies by run)")
    add_sweep_arguments(p, "out/sweeps/perceptive.jsonl")
    p.add_argument("--json", default=None, metavar="PATH", help="write the results as JSON")


def main(args: argparse.Namespace) -> int:
    if args.stones_trials < 0:
        print("cfmpfc bench perceptive: --stones-trials must be >= 0")
        return 2
    from cfmpfc.sim.scenes import SCENES
    unknown = [s for s in args.scenes if s not in SCENES]
    if unknown:
        print(f"cfmpfc bench perceptive: unknown scene(s) {unknown}; expected {SCENES}")
        return 2
    try:
        latency = None if args.latency == "measured" else float(args.latency)
        specs = specs_for(args.scenes, args.modes, args.stones_trials, args.d_min, args.seed,
                          args.seconds, latency)
    except ValueError as exc:
        print(f"cfmpfc bench perceptive: --latency: {exc}")
        return 2
    records = run_sweep(run_trial, specs, args.results, options_from(args, "walks"))
    scenes, stones = [], []
    print(f"{'scene':>9} {'mode':>12} {'result':>7} {'reason':>18} {'dist':>6} {'steps':>5} "
          f"{'steppable':>9} {'min mrg':>7} {'med mrg':>7} {'perc ms':>7} {'lat ms':>6} "
          f"{'est us':>6} {'drift cm':>8}")
    for rec in records:
        spec, res = rec["spec"], rec.get("result")
        if spec["terrain"] == "stones":
            stones.append(rec)
            continue
        if res is None:
            scenes.append({"terrain": spec["terrain"], "mode": spec["mode"], "success": False,
                           "reason": "error", "error": rec.get("error")})
            print(f"{spec['terrain']:>9} {spec['mode']:>12} {'ERROR':>7} {rec.get('error', '')[:70]}")
            continue
        row = {k: res.get(k) for k in ("terrain", "mode", "success", "reason", "distance_m",
                                       "touchdowns", "steppable", "min_margin_m",
                                       "median_margin_m", "perception_cpu_ms", "latency_ms",
                                       "estimator_us", "drift_m", "yaw_drift_deg",
                                       "real_time_factor", "detail")}
        scenes.append(row)
        print(f"{row['terrain']:>9} {row['mode']:>12} {'ok' if row['success'] else 'FAILED':>7} "
              f"{row['reason']:>18} {row['distance_m']:>6.2f} {row['touchdowns']:>5} "
              f"{row['steppable']:>9} {_num(row['min_margin_m'], '7.1f', 100)} "
              f"{_num(row['median_margin_m'], '7.1f', 100)} {_num(row['perception_cpu_ms'], '7.1f')} "
              f"{_num(row['latency_ms'], '6.1f')} {_num(row['estimator_us'], '6.0f')} "
              f"{_num(row['drift_m'], '8.1f', 100)}")
    rates = group_rates(stones, ("d_min", "mode")) if stones else []
    if rates:
        print("stepping stones (fig. 7.3): success per d_min and mode, Wilson 95 %")
        for g in sorted(rates, key=lambda g: (g["mode"], g["d_min"])):
            lo, hi = g["wilson95"]
            print(f"  d_min {g['d_min']:.2f} m {g['mode']:>12}: {g['successes']}/{g['trials']} "
                  f"[{lo:.2f}, {hi:.2f}]" + (f", {g['errors']} errors" if g["errors"] else ""))
    write_json(args.json, {"scenes": scenes, "stones": rates})
    return 0
