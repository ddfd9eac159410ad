"""ADMM step size rho x iteration count m on random stepping stones (thesis fig. 8.1).

ALIP MPFC with ADMM (thesis algorithm 3) at d_min 35 cm and a horizon of 3 footsteps, in
the reduced-order closed loop with the disturbances of `bench stones` (the same trial
function, the same seeded terrains for every cell, so the cells are paired). With m = 0 no
ADMM iteration runs and rho is never used: that row is run once and shown for every rho.
The trials run as Dask tasks (cfmpfc.commands.bench.sweep). Prints the grid with Wilson
95 % intervals, writes `--json PATH` and a PNG heat map. `--trust-region stance` runs the
rule the committed grid (`data/sweeps/admm_grid.jsonl`) ran with; the default is the
thesis's (MpfcSettings.trust_region, see `bench stones`).
"""
from __future__ import annotations

import argparse

import numpy as np

from cfmpfc.commands import write_json
from cfmpfc.commands.bench.stones import run_trial, trial_spec
from cfmpfc.transcription.alip_mpfc import TRUST_REGIONS
from cfmpfc.commands.bench.sweep import add_sweep_arguments, group_rates, options_from, run_sweep

RHOS = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0)
ITERATIONS = (0, 1, 2, 5, 10)
RHO_AT_M0 = 0.1  # the value the specs of m = 0 carry (unused by the solver)
FIELDS = ("admm_iterations", "admm_rho")


def grid_specs(rhos, iterations, trials: int, seed: int, d_min: float, horizon: int,
               footstep_noise: float, state_noise: float, trust_region: str = "thesis") -> list[dict]:
    specs = []
    for m in iterations:
        for rho in ([RHO_AT_M0] if m == 0 else rhos):
            specs += [trial_spec("admm", horizon, "opt", d_min, seed + k, footstep_noise, state_noise,
                                 admm_rho=rho, admm_iterations=m, trust_region=trust_region)
                      for k in range(trials)]
    return specs


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rho", type=float, action="append", dest="rhos",
                   help=f"ADMM step size (repeatable; default {', '.join(map(str, RHOS))})")
    p.add_argument("--iterations", type=int, action="append", dest="iterations", metavar="M",
                   help=f"ADMM iterations m (repeatable; default {', '.join(map(str, ITERATIONS))})")
    p.add_argument("--trials", type=int, default=50, help="terrains per cell (50)")
    p.add_argument("--seed", type=int, default=0, help="first terrain seed (default 0)")
    p.add_argument("--d-min", type=float, default=0.35, help="stone size (0.35 m)")
    p.add_argument("--horizon", type=int, default=3, help="footstep horizon (3)")
    p.add_argument("--footstep-noise", type=float, default=0.01, help="touchdown error std, m (0.01)")
    p.add_argument("--state-noise", type=float, default=1.0, help="ALIP state noise scale (1.0)")
    p.add_argument("--trust-region", choices=TRUST_REGIONS, default="thesis",
                   help="when MPFC's trust region on p_1 applies (thesis, the default; stance: "
                        "the committed grid's rule)")
    add_sweep_arguments(p, "out/sweeps/admm_grid.jsonl")
    p.add_argument("--png", default="out/bench_admm_grid.png", help="plot path ('' for none)")
    p.add_argument("--json", default=None, metavar="PATH", help="write the grid as JSON")


def main(args: argparse.Namespace) -> int:
    rhos = tuple(args.rhos or RHOS)
    iterations = tuple(args.iterations or ITERATIONS)
    specs = grid_specs(rhos, iterations, args.trials, args.seed, args.d_min, args.horizon,
                       args.footstep_noise, args.state_noise, args.trust_region)
    try:
        records = run_sweep(run_trial, specs, args.results, options_from(args, "admm-grid"))
    except KeyboardInterrupt:
        return 130
    cells = {(c["admm_iterations"], c["admm_rho"]): c for c in group_rates(records, FIELDS)}
    rates = np.full((len(iterations), len(rhos)), np.nan)
    bands = np.full((len(iterations), len(rhos), 2), np.nan)
    for i, m in enumerate(iterations):
        for j, rho in enumerate(rhos):
            c = cells.get((m, RHO_AT_M0 if m == 0 else rho))
            if c and c["trials"]:
                rates[i, j], bands[i, j] = c["rate"], c["wilson95"]
    errors = sum(c["errors"] for c in cells.values())
    print(f"ADMM grid, d_min {args.d_min} m, N = {args.horizon}, {args.trials} trials per cell "
          f"({len(records)} runs, {errors} failed with an error; results in {args.results})")
    print("success rate [Wilson 95 %]; rows m, columns rho (m = 0 never uses rho)")
    print(f"{'m':>3} " + " ".join(f"{rho:>18g}" for rho in rhos))
    for i, m in enumerate(iterations):
        print(f"{m:>3} " + " ".join(f"{rates[i, j]:>5.2f} [{bands[i, j, 0]:.2f},{bands[i, j, 1]:.2f}]"
                                    for j in range(len(rhos))))
    if args.png:
        from cfmpfc.viz.plots import plot_success_grid
        path = plot_success_grid(rates, bands, list(iterations), list(rhos), args.png, "ADMM iterations m",
                                 "step size rho", f"ADMM grid, d_min {args.d_min} m, N = {args.horizon}, "
                                 "reduced-order loop (cf. fig. 8.1)")
        print(f"wrote {path}")
    write_json(args.json, {"d_min": args.d_min, "horizon": args.horizon,
                           "cells": sorted(cells.values(), key=lambda c: (c["admm_iterations"], c["admm_rho"]))})
    return 0
