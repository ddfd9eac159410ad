"""Step heights: CF-MPFC + PD against ALIP MPFC + OSC on one block (thesis 8.4.1, fig. 8.6).

Each controller walks onto and off one block of 10, 15, 20, 25 and 30 cm (1.2 m long,
cfmpfc.terrain.blocks) in MuJoCo at the same commanded speed, each as in its own `sim`
command: CF-MPFC (`cfmpfc sim cfmpfc`: fixed-spring plant, PD + feedforward at 2 kHz,
planner at --planner-hz) and ALIP MPFC + OSC (`cfmpfc sim mpfc`: spring plant, OSC at
1 kHz). A run succeeds when the pelvis crosses the goal past the block. Prints per run the
outcome, the minimum MuJoCo-measured swing-foot distance to the terrain
(cfmpfc.sim.clearance), the touchdown error against the plan and the largest step
crossed, then the highest step each controller crosses. Each run is one Dask task
(cfmpfc.commands.bench.sweep: --jobs, --results).

JSON (--json PATH): {"runs": [{"controller", "height_m", "success", "reason",
"min_clearance_m", "touchdown_error_m", "max_step_m", "sim_s"}], "highest_m":
{controller: height or null}}.
"""
from __future__ import annotations

import argparse
import math

from cfmpfc.commands import write_json
from cfmpfc.commands.bench.sweep import add_sweep_arguments, options_from, run_sweep

HEIGHTS = (0.10, 0.15, 0.20, 0.25, 0.30)
CONTROLLERS = ("cfmpfc", "mpfc")


def block_scene(height: float, v_des=(0.5, 0.0)):
    """One block of ``height`` to walk onto and off, with time to get past it."""
    from cfmpfc.sim.runner import CommandSchedule
    from cfmpfc.sim.scenes import Scene
    from cfmpfc.terrain import blocks
    terrain = blocks(height, block_length=1.2)
    duration = 1.5 * (terrain.goal_x - terrain.start[0]) / max(v_des[0], 0.1) + 3.0
    return Scene(f"block_{height:.2f}", terrain, CommandSchedule.constant(v_des), duration)


def run_trial(spec: dict) -> dict:
    """One walk of ``spec`` ({"controller", "height_m", "v_des", "timing", "planner_hz"},
    and "swing_midpoint" for CF-MPFC when given; else the walker's default)."""
    from cfmpfc.commands.sim import cfmpfc as cf
    scene = block_scene(spec["height_m"], tuple(spec["v_des"]))
    if spec["controller"] == "cfmpfc":
        from cfmpfc.control.cfmpfc_walker import walker_settings
        walker = walker_settings(spec.get("swing_midpoint"))
        record, loop, _ = cf.run_cfmpfc(scene, spec["timing"], spec["planner_hz"],
                                        walker_settings=walker)
    else:
        from cfmpfc.commands.sim.mpfc import run_scene
        record, loop = run_scene(scene, "mpfc", spec["timing"])
    errors = cf.touchdown_errors(record)
    return {"controller": spec["controller"], "height_m": spec["height_m"],
            "success": record.success, "reason": record.reason,
            "detail": record.meta.get("detail", ""),
            "min_clearance_m": cf.min_clearance(record, loop),
            "touchdown_error_m": {"mean": float(errors.mean()) if len(errors) else None,
                                  "max": float(errors.max()) if len(errors) else None},
            "max_step_m": cf.max_step(record), "sim_s": float(record.meta.get("sim_s", 0.0))}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--heights", type=float, nargs="+", default=list(HEIGHTS),
                   help="block heights in m (0.10 0.15 0.20 0.25 0.30)")
    p.add_argument("--controllers", default=",".join(CONTROLLERS),
                   help="comma-separated: cfmpfc (CF-MPFC + PD), mpfc (ALIP MPFC + OSC)")
    p.add_argument("--v-des", type=float, default=0.5, help="forward speed command (0.5 m/s)")
    p.add_argument("--timing", default="ideal", choices=("ideal", "realtime"))
    p.add_argument("--planner-hz", type=float, default=20.0, help="CF-MPFC ticks per s (20)")
    p.add_argument("--swing-midpoint", type=float, default=None, metavar="W",
                   help="CF-MPFC's between-knot swing clearance weight, as in `sim cfmpfc "
                        "--swing-midpoint` (default: the walker's, 1000 on every block here; 0: off)")
    add_sweep_arguments(p, "out/sweeps/heights.jsonl")
    p.add_argument("--json", default=None, metavar="PATH", help="write the runs as JSON")


def main(args: argparse.Namespace) -> int:
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    bad = [c for c in controllers if c not in CONTROLLERS]
    if bad or not controllers:
        print(f"cfmpfc bench heights: --controllers: expected some of {CONTROLLERS}, got {bad}")
        return 2
    if not all(0 < h <= 0.6 for h in args.heights) or not 0 < args.v_des <= 1.5 \
            or not 0 < args.planner_hz <= 2000:
        print("cfmpfc bench heights: --heights in (0, 0.6] m, --v-des in (0, 1.5] m/s, "
              "--planner-hz in (0, 2000]")
        return 2
    if args.swing_midpoint is not None and not (math.isfinite(args.swing_midpoint)
                                                and args.swing_midpoint >= 0):
        print(f"cfmpfc bench heights: --swing-midpoint: expected a weight >= 0, got "
              f"{args.swing_midpoint}")
        return 2
    specs = [{"controller": c, "height_m": round(float(h), 4), "v_des": [args.v_des, 0.0],
              "timing": args.timing, "planner_hz": args.planner_hz}
             | ({"swing_midpoint": float(args.swing_midpoint)}
                if c == "cfmpfc" and args.swing_midpoint is not None else {})
             for c in controllers for h in args.heights]
    records = run_sweep(run_trial, specs, args.results, options_from(args, "walks"))
    runs = []
    print(f"{'controller':>10} {'height':>7} {'result':>8} {'reason':>18} {'clearance':>10} "
          f"{'td err mean/max':>16} {'max step':>9}")
    for rec in records:
        spec, res = rec["spec"], rec.get("result")
        if res is None:
            res = {"controller": spec["controller"], "height_m": spec["height_m"],
                   "success": False, "reason": "error", "detail": rec.get("error", ""),
                   "min_clearance_m": None, "touchdown_error_m": {"mean": None, "max": None},
                   "max_step_m": 0.0, "sim_s": 0.0}
        runs.append(res)
        mc = res["min_clearance_m"]
        te = res["touchdown_error_m"]
        tes = "-" if te["mean"] is None else f"{100 * te['mean']:.1f}/{100 * te['max']:.1f} cm"
        print(f"{res['controller']:>10} {100 * res['height_m']:>5.0f}cm "
              f"{'ok' if res['success'] else 'FAILED':>8} {res['reason']:>18} "
              f"{'-' if mc is None else f'{100 * mc:.1f} cm':>10} {tes:>16} "
              f"{100 * res['max_step_m']:>7.1f}cm")
    highest = {}
    for c in controllers:
        ok = [r["height_m"] for r in runs if r["controller"] == c and r["success"]]
        highest[c] = max(ok) if ok else None
        print(f"{c}: highest step crossed "
              f"{'none' if highest[c] is None else f'{100 * highest[c]:.0f} cm'}")
    write_json(args.json, {"runs": runs, "highest_m": highest})
    return 0
