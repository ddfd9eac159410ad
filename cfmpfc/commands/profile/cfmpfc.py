"""Time CF-MPFC SQP iterations (thesis table 8.2 plus the ADMM projection) on five scenes.

Per scene (flat ground, random stepping stones of table 5.1 with d_min 40 cm, blocks of 20,
25 and 30 cm) an open-loop real-time-iteration rollout: each tick starts from the previous
plan's state one control period later and runs one SQP iteration (K = 16, N = 4) whose QP
step is algorithm 3 (solve, project, polish). After ``--warmup`` ticks, every iteration's
subtasks are recorded: setup QP (evaluation, Jacobians, Gauss-Newton assembly), ADMM
projection (weighted projection onto the footholds and writing the restriction), solve
QP (the QP without stones and the polishing QP), line search, and the total.

Every backend of ``--backends`` (OSQP at the real-time budget, HPIPM to tolerance:
`cfmpfc.control.cfmpfc.CfmpfcSettings.backend`; ``c``: the generated C solver of the OSQP
path, always run beside the Python OSQP driver) runs the same ticks: the first backend's
rollout records the states, the others replay them. Per tick also: the worst primal and
dual residual of its QPs on the sparse QP itself, the membership violation of the
polished footsteps before any correction, and the exact correction that would move them
into their footholds (`AdmmStep.correction`: the post-hoc clip the OSQP path needs).
With HPIPM, the QPs it hands to its fallback solver (`cfmpfc.sqp.ocp_qp`) are counted
(``fallback_qps``, ``fallback_solved``, measured ticks). Each scene is rolled out
``--repeats`` times (identical work): the tables give every tick's fastest repeat and the
distribution of every raw run (mean, std, p99, max).
``--json PATH`` writes ``{"scenarios": {name: {...}}, "by_backend": {backend: {name:
{...}}}}`` with each timing ``{"mean", "std", "p99", "max", "min"}`` and ``"raw"`` beside.
"""
from __future__ import annotations

import argparse
import os

import numpy as np

KEYS = ("setup", "projection", "solve", "line_search", "total")
THESIS = {"setup": 23.0, "solve": 115.0, "line_search": 2.0, "total": 139.0}
SCENES = ("flat", "stones", "blocks_0.20", "blocks_0.25", "blocks_0.30")


def terrain_of(name: str, seed: int):
    from cfmpfc.terrain import terrain as T
    if name == "flat":
        return T.flat(), 0.0
    if name == "stones":
        return T.stepping_stones(np.random.default_rng(seed), d_min=0.4), -0.3
    if name.startswith("blocks_"):
        return T.blocks(float(name.split("_")[1]), block_length=0.6), 0.1
    raise ValueError(f"unknown scene {name!r}")


def profile_scene(name, cassie, ticks, warmup, seed, wb_functions=None, cf_functions=None,
                  backend="osqp", states=None, c_library=None):
    """(timings per iteration {key: ms array} and accuracy per tick, statuses, the
    controller, the (t, q, v) of every tick). ``states`` replays recorded ticks."""
    from cfmpfc.commands.profile.sqp import QpRecorder
    from cfmpfc.control.cfmpfc import CfMpfc, CfmpfcSettings, plan_state_at
    from cfmpfc.transcription.cascaded import CascadedNlp
    terrain, x0 = terrain_of(name, seed)
    nlp = CascadedNlp(cassie, terrain, None, wb_functions, cf_functions)
    ctl = CfMpfc(nlp, CfmpfcSettings(backend=backend, c_library=c_library))
    qp_rec = QpRecorder(ctl.solver)
    fallback = [0, 0]                     # QPs of the tick HPIPM handed to its fallback, solved
    ipm = []                              # per HPIPM QP: (pack, ipm, recover, fallback) s, iterations

    def on_qp(Px, q, Ax, l, u, res):
        qp_rec(Px, q, Ax, l, u, res)
        if res.solver.startswith("hpipm+"):
            fallback[0] += 1
            fallback[1] += res.x is not None
        info = getattr(ctl.solver.qp, "info", None) or {}
        if "ipm" in info:
            ipm.append((info["pack"], info["ipm"], info["recover"],
                        res.timings.get("fallback", 0.0), info["ipm_iterations"]))
    ctl.solver.on_qp = on_qp
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    q[0] += x0
    v = np.zeros(cassie.nv)
    rec = {k: [] for k in KEYS + ("polished", "correction_mm", "violation_mm", "primal",
                                  "dual", "qp_iterations", "sqp_violation", "fallback_qps",
                                  "fallback_solved", "hpipm_qps")}
    statuses, seen, t, dt = [], [], 0.0, 0.05
    for i in range(warmup + ticks):
        if states is not None:
            if i >= len(states):
                break
            t, q, v = states[i]
        seen.append((t, q.copy(), v.copy()))
        tick = ctl.step(t, q, v, terrain.footholds)
        pr, du = qp_rec.take()
        fb, fallback[:] = tuple(fallback), (0, 0)
        qps, ipm[:] = list(ipm), []
        statuses.append(tick.status)
        if i >= warmup and tick.sqp is not None:
            for k in KEYS:
                rec[k].append(1e3 * tick.sqp.timings.get(k, np.nan))
            admm = tick.admm
            rec["polished"].append(float(bool(admm is not None and admm.polished)))
            rec["correction_mm"].append(1e3 * admm.correction if admm is not None else np.nan)
            rec["violation_mm"].append(1e3 * admm.violation_before if admm is not None and
                                       np.isfinite(admm.violation_before) else np.nan)
            rec["primal"].append(pr)
            rec["dual"].append(du)
            rec["qp_iterations"].append(sum(admm.qp_iterations) if admm is not None else np.nan)
            rec["sqp_violation"].append(tick.sqp.violation)
            rec["fallback_qps"].append(fb[0])
            rec["fallback_solved"].append(fb[1])
            rec["hpipm_qps"].extend(qps)
        t += dt
        if states is None:
            if ctl.plan is None:
                break
            q, v = plan_state_at(ctl.plan, cassie.model, t)
    return {k: np.asarray(v) for k, v in rec.items()}, statuses, ctl, seen


def hpipm_breakdown(qp_runs) -> dict:
    """Mean per HPIPM QP over every run: the packing into the OCP form, HPIPM's own call
    (and its iterations), the recovery of x and y, and the fallback solver's time."""
    qps = np.array([r for run in qp_runs for r in run], float).reshape(-1, 5)
    if not len(qps):
        return {"qps": 0}
    m = qps.mean(0)
    return {"qps": len(qps), "pack_ms": 1e3 * m[0], "ipm_ms": 1e3 * m[1], "recover_ms": 1e3 * m[2],
            "fallback_ms": 1e3 * m[3], "ipm_iterations": m[4],
            "ms_per_iteration": 1e3 * float(np.sum(qps[:, 1]) / max(np.sum(qps[:, 4]), 1))}


def summary(x: np.ndarray) -> dict:
    from cfmpfc.commands.profile.sqp import stats
    return stats(x)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=int, default=120,
                        help="measured ticks per scene (120: 6 s, the blocks step up and down)")
    parser.add_argument("--warmup", type=int, default=3, help="ticks before measuring (3)")
    parser.add_argument("--seed", type=int, default=1, help="stepping-stone terrain seed")
    parser.add_argument("--scenes", default=",".join(SCENES), help="comma-separated subset of "
                        + ", ".join(SCENES))
    parser.add_argument("--backends", default="osqp,hpipm",
                        help="comma-separated backends on the same ticks (osqp, hpipm, c: the "
                             "generated C solver, always beside the Python osqp driver)")
    parser.add_argument("--c-library", metavar="PATH", default=None,
                        help="backend c: a built libcfmpfc_solver.so or package directory "
                             "(default: the committed codegen/cfmpfc, compiled once)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="identical rollouts per scene; each tick keeps its fastest (3)")
    parser.add_argument("--json", metavar="PATH", help="write the raw numbers as JSON")


def main(args: argparse.Namespace) -> int:
    from cfmpfc.commands.profile.sqp import fastest_per_tick, raw_stats
    from cfmpfc.commands import write_json
    from cfmpfc.models.cassie import load_cassie
    scenes = [s.strip() for s in args.scenes.split(",") if s.strip()]
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    if "c" in backends and "osqp" not in backends:
        backends.insert(0, "osqp")               # the Python driver beside the C solver
    bad = [s for s in scenes if s not in SCENES] + [b for b in backends if b not in ("osqp", "hpipm", "c")]
    if bad or not backends or args.ticks < 1 or args.warmup < 0 or args.repeats < 1:
        print(f"cfmpfc profile cfmpfc: bad --scenes/--backends {bad} / --ticks / --warmup")
        return 2
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    cassie = load_cassie()
    payload = {"scenarios": {}, "by_backend": {b: {} for b in backends}, "backends": backends,
               "ticks": args.ticks, "warmup": args.warmup, "repeats": args.repeats,
               "thesis_ms": THESIS, "statuses": {}}
    print("CF-MPFC SQP iteration, K = 16, N = 4, one real-time iteration per tick [ms]; "
          "best = each tick's fastest repeat, raw = every run")
    print(f"{'scene':12s} {'backend':7s} {'subtask':12s} {'mean':>8s} {'std':>8s} {'p99':>8s} "
          f"{'max':>8s} {'min':>8s} | {'raw mean':>8s} {'std':>8s} {'p99':>8s} {'max':>8s}")
    wbf = cff = None
    for name in scenes:
        states = None
        for backend in backends:
            runs, qp_runs = [], []
            for _ in range(max(1, args.repeats)):
                rec, statuses, ctl, seen = profile_scene(name, cassie, args.ticks, args.warmup,
                                                         args.seed, wbf, cff, backend, states,
                                                         args.c_library)
                wbf, cff = ctl.nlp.wb.fn, ctl.nlp.fn        # compiled once, shared by the scenes
                qp_runs.append(rec.pop("hpipm_qps"))
                runs.append({k: list(v) for k, v in rec.items()})
            states = states or seen
            rec = {k: np.asarray(v) for k, v in fastest_per_tick(runs).items()}
            raw = raw_stats(runs, KEYS)
            row = {f"{k}_ms": summary(rec[k]) for k in KEYS}
            row["raw"] = raw
            for k in KEYS:
                s, r = row[f"{k}_ms"], raw[f"{k}_ms"]
                if s["mean"] is None:
                    continue
                print(f"{name:12s} {backend:7s} {k:12s} {s['mean']:8.2f} {s['std']:8.2f} "
                      f"{s['p99']:8.2f} {s['max']:8.2f} {s['min']:8.2f} | {r['mean']:8.2f} "
                      f"{r['std']:8.2f} {r['p99']:8.2f} {r['max']:8.2f}")
            ok = statuses.count("ok")
            pol = rec["polished"]
            row["polished_fraction"] = float(np.mean(pol)) if len(pol) else None
            for k in ("correction_mm", "violation_mm", "primal", "dual", "qp_iterations",
                      "sqp_violation"):
                row[k] = summary(rec[k])
            row["share_qp_residual_above_1e-6"] = float(np.mean(np.maximum(rec["primal"], rec["dual"])
                                                                > 1e-6)) if len(pol) else None
            row["statuses"] = {s: statuses.count(s) for s in sorted(set(statuses))}
            row["fallback_qps"] = int(np.sum(rec["fallback_qps"]))
            row["fallback_solved"] = int(np.sum(rec["fallback_solved"]))
            if backend == "hpipm":
                row["hpipm_per_qp"] = hpipm_breakdown(qp_runs)
            payload["by_backend"][backend][name] = row
            payload["scenarios"].setdefault(name, row)
            payload["statuses"].setdefault(name, row["statuses"])
            cs, vb = row["correction_mm"], row["violation_mm"]
            pr, du, it = row["primal"], row["dual"], row["qp_iterations"]
            resid = ("QP residuals n/a (the QPs stay inside C)" if backend == "c" else
                     f"QP residuals primal max {pr['max'] or 0:.1e}, dual max {du['max'] or 0:.1e} "
                     f"({100 * (row['share_qp_residual_above_1e-6'] or 0):.0f}% of ticks above 1e-6)")
            if backend == "hpipm":
                resid += (f"; fallback solver on {row['fallback_qps']} QPs, "
                          f"{row['fallback_solved']} solved")
                b = row["hpipm_per_qp"]
                if b["qps"]:
                    resid += (f"; per QP (mean of {b['qps']}, every run): pack {b['pack_ms']:.2f}, "
                              f"interior point {b['ipm_ms']:.2f} ({b['ipm_iterations']:.1f} "
                              f"iterations, {b['ms_per_iteration']:.2f} ms each), recover "
                              f"{b['recover_ms']:.2f}, fallback {b['fallback_ms']:.2f} ms")
            print(f"{name:12s} {backend:7s} ticks ok {ok}/{len(statuses)}; QP iterations per tick "
                  f"mean {it['mean'] or 0:.1f}; {resid}; polish on {100 * np.mean(pol):.0f}%; footsteps outside "
                  f"their footholds after the polish by mean {vb['mean'] or 0:.3f}, max "
                  f"{vb['max'] or 0:.3f} mm; correction needed mean {cs['mean'] or 0:.3f}, max "
                  f"{cs['max'] or 0:.3f} mm; plan violation mean {row['sqp_violation']['mean'] or 0:.1e}")
    print("thesis (laptop, OSQP): setup 23, solve 115, line search 2, total 139 mean (217 max)")
    if "hpipm" in backends:
        from cfmpfc.sqp.ocp_qp import blas_speed
        payload["blas_speed"] = b = blas_speed()
        print(f"HPIPM's BLASFEO (casadi wheel): {b['blasfeo_gflops']:.1f} GFlop/s on a "
              f"{b['n']} x {b['n']} product, numpy's BLAS {b['numpy_gflops']:.1f} GFlop/s "
              "(one thread): the interior point's Riccati sweeps run on the former")
    write_json(args.json, payload)
    return 0
