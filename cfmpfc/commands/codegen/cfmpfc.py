"""Write the C package of the CF-MPFC problem (functions, Jacobians, Gauss-Newton blocks, layout).

`cfmpfc codegen cfmpfc --out DIR` writes, for the default Cassie problem (K 16, N 4):

- ``<name>.c`` / ``<name>.h``: one CasADi-generated C function per knot for every family of
  the NLP, each returning its value and its sparse Jacobian with respect to
  (dq, v, ...) -- q enters through its tangent space, exactly as the Python SQP sees it:
  ``wb_colloc_jac`` (8.18b), ``wb_dyn_full_jac`` / ``wb_dyn_pass_jac`` (8.18c, full rows
  on the first knots, unactuated rows afterwards), ``wb_kin_jac`` (no-slip, rods, contact
  points), ``wb_cost_jac`` (least-squares residuals of 8.15-8.17), ``cf_td_jac``
  (touchdown, 8.20), ``cf_stitch_jac`` (model stitching g(x_K), 8.21), and the
  Gauss-Newton block ``wb_cost_gn`` (upper triangle of R'R and R'r of one cost knot);
- ``cfmpfc_layout.h``: sizes, the layout of the iterate z and of the constraint rows, the
  argument lists of every function, and the constant ALIP matrices;
- ``iterate.txt``: every function call of one linearisation (the cold-start iterate at
  t = 0.1 s on flat ground), one line per call: ``function knot n v_1 .. v_n``;
- ``example.c`` and a ``Makefile``: ``make`` builds ``example``, which reads
  ``iterate.txt`` and prints every output's nonzeros (``function knot output nnz values``).

With ``--solver`` the package also holds the whole real-time iteration in C (the solver
API ``cfm_solver.h``, the problem's data, the embedded OSQP, the recorded ticks of the
example: `cfmpfc.commands.codegen.cfmpfc_solver`); ``example`` then runs the ticks and
the function evaluator above is ``example_functions``. The committed package is the
``--solver`` one.

Nothing is compiled here (the symbolic functions come from CasADi's VM backend).
"""
from __future__ import annotations

import argparse
import dataclasses
import pathlib

import casadi as ca
import numpy as np

from cfmpfc.control.cfmpfc_c import DEFAULT_PACKAGE
from cfmpfc.sqp.codegen import CodegenSettings, write_package

NAME = "cfmpfc_cassie"
DEFAULT_OUT = DEFAULT_PACKAGE

_EXAMPLE = r"""/* Example: evaluate one CF-MPFC linearisation from a saved iterate.
 * Usage: ./example [iterate.txt]
 * Each input line is `function knot n v_1 .. v_n` (the function's inputs concatenated, see
 * cfmpfc_layout.h); for every output the program prints `function knot output nnz values`
 * (CasADi's compressed-column nonzeros, the order of <name>_sparsity_out). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "{name}.h"
#include "cfmpfc_layout.h"

typedef struct {{
  const char* name;
  int (*eval)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);
  int (*work)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);
  casadi_int (*n_in)(void);
  casadi_int (*n_out)(void);
  const casadi_int* (*sp_in)(casadi_int);
  const casadi_int* (*sp_out)(casadi_int);
}} fn_t;

#define FN(f) {{#f, f, f##_work, f##_n_in, f##_n_out, f##_sparsity_in, f##_sparsity_out}}
static const fn_t table[] = {{ {entries} }};

/* CasADi's compressed sparsity: {{nrow, ncol, 1}} when dense, else {{nrow, ncol, colind.., row..}} */
static casadi_int nnz(const casadi_int* sp) {{ return sp[2] == 1 ? sp[0] * sp[1] : sp[2 + sp[1]]; }}
static void* alloc(casadi_int n, size_t size) {{ return calloc(n > 0 ? n : 1, size); }}

int main(int argc, char** argv) {{
  FILE* in = fopen(argc > 1 ? argv[1] : "iterate.txt", "r");
  if (!in) {{ perror("iterate"); return 2; }}
  char fname[128];
  long knot, n;
  while (fscanf(in, "%127s %ld %ld", fname, &knot, &n) == 3) {{
    const fn_t* f = NULL;
    for (size_t i = 0; i < sizeof(table) / sizeof(table[0]); ++i)
      if (!strcmp(table[i].name, fname)) f = &table[i];
    casadi_real* x = alloc(n, sizeof(casadi_real));
    for (long i = 0; i < n; ++i) if (fscanf(in, "%lf", &x[i]) != 1) return 3;
    if (!f) {{ fprintf(stderr, "unknown function %s\n", fname); return 4; }}
    casadi_int sz_arg, sz_res, sz_iw, sz_w, total = 0;
    f->work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    const casadi_real** arg = alloc(sz_arg, sizeof(casadi_real*));
    casadi_real** res = alloc(sz_res, sizeof(casadi_real*));
    casadi_int* iw = alloc(sz_iw, sizeof(casadi_int));
    casadi_real* w = alloc(sz_w, sizeof(casadi_real));
    for (casadi_int i = 0; i < f->n_in(); ++i) {{ arg[i] = x + total; total += nnz(f->sp_in(i)); }}
    if (total != n) {{ fprintf(stderr, "%s: expected %lld inputs, got %ld\n", fname, (long long)total, n); return 5; }}
    for (casadi_int i = 0; i < f->n_out(); ++i) res[i] = alloc(nnz(f->sp_out(i)), sizeof(casadi_real));
    if (f->eval(arg, res, iw, w, 0)) return 6;
    for (casadi_int i = 0; i < f->n_out(); ++i) {{
      casadi_int m = nnz(f->sp_out(i));
      printf("%s %ld %lld %lld", fname, knot, (long long)i, (long long)m);
      for (casadi_int k = 0; k < m; ++k) printf(" %.17g", res[i][k]);
      printf("\n");
      free(res[i]);
    }}
    free(arg); free(res); free(iw); free(w); free(x);
  }}
  fclose(in);
  return 0;
}}
"""


def _problem(swing_midpoint: float = 0.0):
    """The default CF-MPFC NLP on flat ground with CasADi-VM functions (no compiler);
    ``swing_midpoint``: its between-knot clearance weight (CostWeights.swing_midpoint)."""
    from cfmpfc.models.cassie import load_cassie
    from cfmpfc.terrain import terrain as T
    from cfmpfc.transcription.cascaded import CascadedNlp, with_swing_midpoint
    base = with_swing_midpoint(None, swing_midpoint)
    vm = dataclasses.replace(base.whole_body, codegen=CodegenSettings(backend="casadi"))
    cassie = load_cassie()
    return CascadedNlp(cassie, T.flat(), dataclasses.replace(base, whole_body=vm)), cassie


def _families(nlp):
    fams = dict((f"wb_{k}", f) for k, f in nlp.wb.fn.families.items())
    fams.update((f"cf_{k}", f) for k, f in nlp.fn.families.items())
    return fams


def record_linearisation(nlp, cassie, t: float = 0.1):
    """(calls, functions): every per-knot call of one evaluation, from the NLP's own path."""
    from cfmpfc.sqp.sqp import NlpValues
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    v = np.zeros(cassie.nv)
    wb = nlp.wb
    z = np.zeros(nlp.n_var)
    z[:wb.n_var] = wb.pack(np.tile(q, (wb.K + 1, 1)), np.tile(v, (wb.K + 1, 1)), np.zeros((wb.K, 12)),
                           np.zeros((wb.K, 2)), np.zeros((wb.nt, wb.nu)))
    nlp.update(t, q, v, z)
    z = nlp.reference_guess()
    nlp.update(t, q, v, z)
    calls, saved = [], {}
    for name, fam in _families(nlp).items():
        saved[name] = fam.call_jac

        def spy(*args, fam=fam, name=name, orig=fam.call_jac):
            cols = [np.asarray(a, float).reshape(fam.jac.size1_in(i), -1, order="F")
                    for i, a in enumerate(args)]
            for k in range(fam.knots):
                calls.append((f"{name}_jac", k, np.concatenate([c[:, k] for c in cols])))
            return orig(*args)
        fam.call_jac = spy
    try:
        nlp.evaluate(z, NlpValues.allocate(nlp.structure), True)
    finally:
        for name, fam in _families(nlp).items():
            fam.call_jac = saved[name]
    cost = [c for c in calls if c[0] == "wb_cost_jac"]
    calls += [("wb_cost_gn", k, x) for _, k, x in cost]
    return calls


def package_functions(nlp) -> list[ca.Function]:
    """Every family's Jacobian function (the very Functions the Python NLP evaluates) and
    the Gauss-Newton block of the cost."""
    fams = _families(nlp)
    funcs = [fam.jac for fam in fams.values()]
    cost = fams["wb_cost"]
    cj = cost.jac
    syms = [ca.SX.sym(a[0], cj.size1_in(i)) for i, a in enumerate(cost.args)]
    r, J = cj(*syms)
    funcs.append(ca.Function("wb_cost_gn", syms, [ca.triu(J.T @ J), J.T @ r],
                             [a[0] for a in cost.args], ["RtR_upper", "Rtr"], {"cse": True}))
    return funcs


def _argument_names(nlp) -> dict:
    """Function name -> its arguments' names and its outputs' names (for the header)."""
    out = {fam.jac.name(): ([a[0] for a in fam.args], ["value", "jacobian"])
           for fam in _families(nlp).values()}
    out["wb_cost_gn"] = ([a[0] for a in _families(nlp)["wb_cost"].args], ["RtR_upper", "Rtr"])
    return out


def _layout_header(nlp, funcs) -> str:
    wb, s = nlp.wb, nlp.structure
    L = ["/* CF-MPFC problem layout (generated by `cfmpfc codegen cfmpfc`; do not edit).",
         " *",
         " * Iterate z (n_var) and step dz (n_step: q steps live in the tangent space, 18 per",
         " * knot, applied with pinocchio.integrate) are the blocks below, knot-major.",
         " * Constraints are lo <= c(z) <= hi, residuals r with cost 1/2 |r|^2.",
         " * Function arguments (per knot; concatenate them in this order in iterate.txt): */",
         "#ifndef CFMPFC_LAYOUT_H", "#define CFMPFC_LAYOUT_H", ""]
    names = _argument_names(nlp)
    for f in funcs:
        ins, outn = names[f.name()]
        args = ", ".join(f"{ins[i]}[{f.size1_in(i)}]" for i in range(f.n_in()))
        outs = ", ".join(f"{outn[i]}[{f.size1_out(i)}x{f.size2_out(i)}]" for i in range(f.n_out()))
        L.append(f"/* {f.name()}({args}) -> {outs} */")
    L += ["", f"#define CFMPFC_K {nlp.K}      /* whole-body intervals, h = 0.05 s */",
          f"#define CFMPFC_N {nlp.N}      /* footsteps, p_0 = stance foot */",
          f"#define CFMPFC_F {nlp.F}      /* footsteps landing inside the whole-body horizon */",
          f"#define CFMPFC_S {nlp.S}      /* ALIP knots of the tail */",
          f"#define CFMPFC_NQ {wb.nq}", f"#define CFMPFC_NV {wb.nv}", f"#define CFMPFC_NU {wb.nu}",
          f"#define CFMPFC_TORQUE_KNOTS {wb.nt}",
          f"#define CFMPFC_N_VAR {nlp.n_var}", f"#define CFMPFC_N_STEP {nlp.n_step}",
          f"#define CFMPFC_N_RES {s.n_res}", f"#define CFMPFC_N_CON {s.n_con}",
          f"#define CFMPFC_SLOTS {nlp.settings.slots}  /* halfspace rows per footstep (+1 plane row) */", ""]
    blocks = [("Z_Q", wb.zs[0].start, "q_k, k = 0..K (pinocchio order, quaternion xyzw)"),
              ("Z_V", wb.zs[1].start, "v_k, k = 0..K"), ("Z_LAMBDA_C", wb.zs[2].start, "toe/heel forces, world axes"),
              ("Z_LAMBDA_H", wb.zs[3].start, "rod forces"), ("Z_U", wb.zs[4].start, "motor torques, first knots"),
              ("Z_P", int(nlp.Pz[0, 0]), "footsteps p_0..p_{N-1} (xyz)"), ("Z_XC", int(nlp.XCz[0]), "ALIP state at knot K"),
              ("Z_XA", int(nlp.XAz[0, 0]), "ALIP tail states")]
    L += [f"#define CFMPFC_{n} {o}  /* {d} */" for n, o, d in blocks]
    rows = [("INIT", wb.c_init), ("COLLOC", wb.c_colloc), ("DYN_FULL", wb.c_dyn_full),
            ("DYN_PASS", getattr(wb, "c_dyn_pass", (slice(0, 0),))), ("KIN", wb.c_kin),
            ("JOINT", wb.c_joint), ("TORQUE", wb.c_torque), ("FRICTION", wb.c_fric)]
    off = nlp.c_wb[0].start
    L.append("")
    L += [f"#define CFMPFC_ROW_{n} {off + sl[0].start}  /* {sl[0].stop - sl[0].start} rows */"
          for n, sl in rows]
    for n, sl in (("STANCE", nlp.c_stance), ("TOUCHDOWN", nlp.c_td), ("STITCH", nlp.c_stitch),
                  ("ALIP0", nlp.c_alip0), ("MEMBER", nlp.c_member)):
        L.append(f"#define CFMPFC_ROW_{n} {sl[0].start}  /* {sl[0].stop - sl[0].start} rows */")
    if nlp.c_s2s:
        L.append(f"#define CFMPFC_ROW_S2S {nlp.c_s2s[0][0].start}  /* {4 * len(nlp.c_s2s)} rows */")
    fmt = lambda M: ", ".join(stable_number(x) for x in np.ravel(M).tolist())  # noqa: E731
    L += ["", "/* step-to-step ALIP x+ = A x + B (p+ - p-), row-major (cfmpfc.models.alip) */",
          f"static const double cfmpfc_A_s2s[16] = {{{fmt(nlp.A_s2s)}}};",
          f"static const double cfmpfc_B_s2s[12] = {{{fmt(nlp.B_s2s)}}};", "", "#endif", ""]
    return "\n".join(L)


def stable_number(x: float) -> str:
    """12 significant digits: the numbers come from IK and matrix exponentials whose last
    bits differ between machines; rounding far above that noise keeps the committed files
    the same everywhere (the tests compare them with a tolerance all the same)."""
    s = f"{float(x):.12g}"
    return "0" if s == "-0" else s


def export(out_dir, name: str = NAME, solver: bool = False,
           swing_midpoint: float = 0.0) -> list[pathlib.Path]:
    """Write the package; ``solver`` adds the C solver (module docstring); ``swing_midpoint``
    as `sim cfmpfc --swing-midpoint` (the committed package: 0, the thesis cost)."""
    nlp, cassie = _problem(swing_midpoint)
    calls = record_linearisation(nlp, cassie)
    funcs = package_functions(nlp)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    all_funcs, example_name = funcs, "example"
    if solver:
        from cfmpfc.commands.codegen.cfmpfc_solver import solver_functions
        extra = [f for f in solver_functions(nlp).values() if f.name() not in {g.name() for g in funcs}]
        all_funcs, example_name = funcs + extra, "example_functions"
    entries = ", ".join(f"FN({f.name()})" for f in all_funcs)
    written = write_package(all_funcs, out, name=name, example=_EXAMPLE.format(name=name, entries=entries),
                            example_name=example_name)
    layout = out / "cfmpfc_layout.h"
    layout.write_text(_layout_header(nlp, funcs))
    it = out / "iterate.txt"
    it.write_text("".join(f"{n} {k} {len(x)} " + " ".join(stable_number(v) for v in x) + "\n"
                          for n, k, x in calls))
    written += [layout, it]
    if solver:
        written += _write_solver(out, nlp, cassie, name)
    return written


def _write_solver(out, nlp, cassie, name):
    """The solver files, with the example's ticks recorded on random stepping stones."""
    from cfmpfc.commands.codegen.cfmpfc_solver import write_solver_package
    from cfmpfc.control.cfmpfc import CfmpfcSettings
    from cfmpfc.terrain import terrain as T
    from cfmpfc.transcription.cascaded import CascadedNlp
    stones = T.stepping_stones(np.random.default_rng(1), d_min=0.4)
    rec = CascadedNlp(cassie, stones, nlp.settings, nlp.wb.fn, nlp.fn)
    q0 = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    q0[0] -= 0.3
    return write_solver_package(out, rec, CfmpfcSettings(), name, stones, q0)


def python_outputs(out_dir) -> dict:
    """{(function, knot, output): nonzeros} of the package's iterate, evaluated in Python."""
    nlp, _ = _problem()
    funcs = {f.name(): f for f in package_functions(nlp)}
    result = {}
    for line in (pathlib.Path(out_dir) / "iterate.txt").read_text().splitlines():
        name, knot, n, *vals = line.split()
        f = funcs[name]
        x = np.array(vals, float)
        args, i = [], 0
        for j in range(f.n_in()):
            m = f.nnz_in(j)
            args.append(x[i:i + m])
            i += m
        for j, o in enumerate(f.call(args)):
            result[(name, int(knot), j)] = np.array(o.nonzeros())
    return result


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default=str(DEFAULT_OUT), metavar="DIR",
                        help=f"directory to write into (default: {DEFAULT_OUT})")
    parser.add_argument("--name", default=NAME, help="library and header name")
    parser.add_argument("--solver", action="store_true",
                        help="also write the C solver of the whole real-time iteration "
                             "(cfm_solver.h, embedded OSQP, example over recorded ticks)")
    parser.add_argument("--swing-midpoint", type=float, default=0.0, metavar="W",
                        help="the problem's between-knot swing clearance weight, as `sim cfmpfc "
                             "--swing-midpoint W` (0, the thesis cost, by default)")


def main(args: argparse.Namespace) -> int:
    if not (np.isfinite(args.swing_midpoint) and args.swing_midpoint >= 0):
        print(f"cfmpfc codegen cfmpfc: --swing-midpoint must be >= 0, got {args.swing_midpoint}")
        return 2
    written = export(args.out, args.name, solver=args.solver, swing_midpoint=args.swing_midpoint)
    for path in written:
        if path.parent.name != "osqp":
            print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")
    osqp = [p for p in written if p.parent.name == "osqp"]
    if osqp:
        print(f"wrote {len(osqp)} embedded OSQP files into {osqp[0].parent} "
              f"({sum(p.stat().st_size for p in osqp) / 1e3:.0f} kB)")
    print(f"build with: make -C {args.out}   (then ./example in {args.out})")
    return 0
