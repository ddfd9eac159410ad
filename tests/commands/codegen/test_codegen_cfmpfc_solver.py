"""The generated C solver package (`cfmpfc codegen cfmpfc --solver`): it builds from a clean
directory with `make`; its example reproduces the Python driver's plans on the recorded
ticks (iterates to 1e-8); a C driver checks every error code of bad input and that nothing
is allocated after create; (slow) example and driver again under AddressSanitizer and
UndefinedBehaviorSanitizer; the fast triangular solves (osqp/cfm_ldl.c) equal QDLDL's own. The
configuration functions it generates equal Pinocchio."""
import dataclasses
import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

from cfmpfc.commands.codegen import cfmpfc as cg

DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cfm_solver.h"

static int counting = 0;
static long allocations = 0;
void *__real_malloc(size_t n);
void *__real_calloc(size_t n, size_t m);
void *__real_realloc(void *p, size_t n);
void *__wrap_malloc(size_t n) { allocations += counting; return __real_malloc(n); }
void *__wrap_calloc(size_t n, size_t m) { allocations += counting; return __real_calloc(n, m); }
void *__wrap_realloc(void *p, size_t n) { allocations += counting; return __real_realloc(p, n); }

#define EXPECT(cond) do { if (!(cond)) { fprintf(stderr, "line %d: %s (message: %s)\n", __LINE__, \
    #cond, s ? cfm_message(s) : msg); return 1; } } while (0)

static int tick(cfm_solver *s, double t, const double *q, const double *v, int nq, int nv, cfm_info *info) {
  if (cfm_set_state(s, t, q, nq, v, nv)) return -100;
  int st = cfm_rti_step(s, 0);
  cfm_get_info(s, info);
  return st;
}

int main(int argc, char **argv) {
  int sizes[11];
  cfm_sizes(sizes);
  int n_var = sizes[0], N = sizes[5], nq = sizes[6], nv = sizes[7], slots = sizes[10];
  double q[64], v[64], bad[64], feet[64], z1[1], *z = malloc(sizeof(double) * n_var);
  FILE *in = fopen(argc > 1 ? argv[1] : "state.txt", "r");
  if (!in || nq > 64 || nv > 64) return 2;
  for (int i = 0; i < nq; ++i) if (fscanf(in, "%lf", &q[i]) != 1) return 2;
  for (int i = 0; i < nv; ++i) if (fscanf(in, "%lf", &v[i]) != 1) return 2;
  fclose(in);
  int err = -1;
  char msg[256] = "";
  cfm_solver *s = NULL;
  cfm_info info;
  /* creation refused: another API version, another problem, bad capacities */
  EXPECT(!cfm_create(CFM_SOLVER_VERSION + 1, NULL, NULL, &err, msg, sizeof msg) && err == CFM_ERR_VERSION);
  EXPECT(strstr(msg, "version") != NULL);
  EXPECT(!cfm_create(CFM_SOLVER_VERSION, "another-problem", NULL, &err, msg, sizeof msg) && err == CFM_ERR_LAYOUT);
  EXPECT(strstr(msg, "generated for problem") != NULL);
  cfm_config badcfg = {0, 10};
  EXPECT(!cfm_create(CFM_SOLVER_VERSION, NULL, &badcfg, &err, msg, sizeof msg) && err == CFM_ERR_ARGUMENT);
  cfm_config cfg = {8, 4};
  s = cfm_create(CFM_SOLVER_VERSION, cfm_layout_hash(), &cfg, &err, msg, sizeof msg);
  EXPECT(s != NULL && err == CFM_OK);
  EXPECT(!cfm_create(CFM_SOLVER_VERSION, NULL, NULL, &err, msg, sizeof msg) && err == CFM_ERR_BUSY);
  counting = 1;                                  /* from here on: no allocation */
  /* inputs refused: sizes, NULL, non-finite, capacities */
  EXPECT(cfm_rti_step(s, 0) == -CFM_ERR_ARGUMENT);
  EXPECT(cfm_set_state(s, 0.0, q, nq - 1, v, nv) == CFM_ERR_SIZE);
  EXPECT(cfm_set_state(s, 0.0, q, nq, v, nv + 1) == CFM_ERR_SIZE);
  EXPECT(cfm_set_state(s, 0.0, NULL, nq, v, nv) == CFM_ERR_ARGUMENT);
  double center[3] = {1.0, 0.0, -0.5}, half[3] = {4.0, 2.0, 0.5}, cy = 1.0, sy = 0.0;
  double nanc[3] = {1.0, NAN, -0.5};
  EXPECT(cfm_set_terrain(s, 0, center, half, &cy, &sy) == CFM_ERR_SIZE);
  EXPECT(cfm_set_terrain(s, 5, center, half, &cy, &sy) == CFM_ERR_SIZE);
  EXPECT(cfm_set_terrain(s, 1, nanc, half, &cy, &sy) == CFM_ERR_NONFINITE);
  EXPECT(cfm_set_terrain(s, 1, center, NULL, &cy, &sy) == CFM_ERR_ARGUMENT);
  EXPECT(cfm_set_command(s, NAN, 0.0) == CFM_ERR_NONFINITE);
  int rows[3] = {4, 4, slots + 1}, negative = -1;
  double normal[9] = {0, 0, 1, NAN, 0, 1, 0, 0, 1}, offset[3] = {0, 0, 0};
  double A[3 * 80], c[80];
  const double rect[16] = {1, 0, 0, 3, -1, 0, 0, 1, 0, 1, 0, 1.5, 0, -1, 0, 1.5};
  for (int r = 0; r < 8 + slots + 1; ++r) {
    for (int k = 0; k < 3; ++k) A[3 * r + k] = rect[4 * (r % 4) + k];
    c[r] = rect[4 * (r % 4) + 3];
  }
  EXPECT(cfm_set_footholds(s, 9, rows, normal, offset, A, c) == CFM_ERR_SIZE);
  EXPECT(cfm_set_footholds(s, 1, &negative, normal, offset, A, c) == CFM_ERR_SIZE);
  EXPECT(cfm_set_footholds(s, 1, rows, NULL, offset, A, c) == CFM_ERR_ARGUMENT);
  EXPECT(cfm_get_plan(s, NULL, NULL, NULL, NULL, NULL, NULL, feet, NULL, NULL, NULL, NULL, NULL, NULL) == CFM_ERR_NO_PLAN);
  EXPECT(cfm_get_iterate(s, z1, 1) == CFM_ERR_SIZE);
  EXPECT(cfm_rti_step(s, -1) == -CFM_ERR_ARGUMENT && cfm_solve(s, 0) == -CFM_ERR_ARGUMENT);
  /* a valid problem: flat ground, one good foothold, a NaN one and one with too many rows */
  EXPECT(cfm_set_terrain(s, 1, center, half, &cy, &sy) == CFM_OK);
  EXPECT(cfm_set_footholds(s, 3, rows, normal, offset, A, c) == CFM_OK);
  EXPECT(cfm_set_command(s, 0.5, 0.0) == CFM_OK);
  EXPECT(cfm_set_state(s, 0.0, q, nq, v, nv) == CFM_OK);
  for (int k = 0; k < 4; ++k) {
    EXPECT(tick(s, 0.05 * k, q, v, nq, nv, &info) == CFM_TICK_OK);
    EXPECT(info.footholds_used == 1 && info.footholds_dropped == 2 && info.footsteps_inside == 1);
    EXPECT(strstr(cfm_message(s), "dropped 2 invalid footholds") != NULL);
  }
  EXPECT(cfm_get_plan(s, NULL, NULL, NULL, NULL, NULL, NULL, feet, NULL, NULL, NULL, NULL, NULL, NULL) == CFM_OK);
  for (int k = 0; k < 3 * N; ++k) EXPECT(isfinite(feet[k]));
  EXPECT(cfm_get_iterate(s, z, n_var) == CFM_OK);
  /* bad states keep the plan */
  memcpy(bad, q, sizeof(double) * nq); bad[2] = NAN;
  EXPECT(tick(s, 0.2, bad, v, nq, nv, &info) == CFM_TICK_INVALID_STATE && info.used_previous_plan);
  memcpy(bad, q, sizeof(double) * nq); bad[6] *= 1.5;
  EXPECT(tick(s, 0.2, bad, v, nq, nv, &info) == CFM_TICK_INVALID_STATE && strstr(cfm_message(s), "quaternion"));
  memcpy(bad, q, sizeof(double) * nq); bad[7] = 5.0;
  EXPECT(tick(s, 0.2, bad, v, nq, nv, &info) == CFM_TICK_INVALID_STATE && strstr(cfm_message(s), "limits"));
  EXPECT(tick(s, -0.1, q, v, nq, nv, &info) == CFM_TICK_INVALID_STATE && strstr(cfm_message(s), "-0.1"));
  /* no usable foothold */
  EXPECT(cfm_set_footholds(s, 1, rows + 1, normal + 3, offset, A, c) == CFM_OK);
  EXPECT(tick(s, 0.2, q, v, nq, nv, &info) == CFM_TICK_INVALID_FOOTHOLDS && info.used_previous_plan);
  double far[16];
  memcpy(far, rect, sizeof(far));
  far[3] = 33; far[7] = -27;                     /* 27 <= x <= 33 */
  for (int r = 0; r < 4; ++r) { for (int k = 0; k < 3; ++k) A[3 * r + k] = far[4 * r + k]; c[r] = far[4 * r + 3]; }
  EXPECT(cfm_set_footholds(s, 1, rows, normal, offset, A, c) == CFM_OK);
  EXPECT(tick(s, 0.2, q, v, nq, nv, &info) == CFM_TICK_NO_FOOTHOLD && info.used_previous_plan);
  for (int r = 0; r < 4; ++r) { for (int k = 0; k < 3; ++k) A[3 * r + k] = rect[4 * r + k]; c[r] = rect[4 * r + 3]; }
  EXPECT(cfm_set_footholds(s, 1, rows, normal, offset, A, c) == CFM_OK);
  /* an infeasible QP: crossed bounds on one row */
  EXPECT(cfm_test_override_bounds(s, 0, 1.0, 0.0) == CFM_OK);
  EXPECT(tick(s, 0.2, q, v, nq, nv, &info) == CFM_TICK_SOLVER_FAILED && info.used_previous_plan);
  EXPECT(info.sqp_status == CFM_SQP_QP_FAILED && info.qp_status == CFM_QP_INFEASIBLE);
  EXPECT(strstr(cfm_message(s), "infeasible") != NULL);
  EXPECT(cfm_test_override_bounds(s, -1, 0.0, 0.0) == CFM_OK);
  EXPECT(tick(s, 0.2, q, v, nq, nv, &info) == CFM_TICK_OK);
  /* solve to tolerance */
  EXPECT(cfm_set_state(s, 0.25, q, nq, v, nv) == CFM_OK);
  EXPECT(cfm_solve(s, 20) == CFM_TICK_OK);
  cfm_get_info(s, &info);
  EXPECT(info.iterations > 1 && info.sqp_status <= CFM_SQP_ITERATED);
  EXPECT(allocations == 0);
  counting = 0;
  cfm_free(s);
  s = cfm_create(CFM_SOLVER_VERSION, NULL, NULL, &err, msg, sizeof msg);   /* free again */
  EXPECT(s != NULL);
  cfm_free(s);
  s = NULL;
  free(z);
  printf("driver ok\n");
  return 0;
}
"""


def _tools():
    if shutil.which("make") is None or shutil.which("cc") is None:
        pytest.skip("needs make and a C compiler")


def _objects(root: pathlib.Path) -> list[str]:
    return sorted(str(p) for p in (*root.glob("*.o"), *(root / "osqp").glob("*.o"))
                  if not p.name.startswith(("example", "driver")))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A fresh --solver package, built from its clean directory with its own Makefile."""
    _tools()
    out = tmp_path_factory.mktemp("cfmpfc_solver_build")
    cg.export(out, solver=True)
    run = subprocess.run(["make", "-j2", "CFLAGS=-O1"], cwd=out, capture_output=True, text=True,
                         timeout=1800)
    assert run.returncode == 0, run.stderr[-3000:]
    for name in ("libcfmpfc_solver.so", "example", "example_functions"):
        assert (out / name).is_file(), name
    return out


def _vm_nlp(cassie, boxes):
    from cfmpfc.control.cfmpfc_c import terrain_query
    from cfmpfc.sqp.codegen import CodegenSettings
    from cfmpfc.terrain import terrain as T
    from cfmpfc.transcription.cascaded import CascadedNlp, CascadedSettings
    base = CascadedSettings()
    vm = dataclasses.replace(base.whole_body, codegen=CodegenSettings(backend="casadi"))
    nlp = CascadedNlp(cassie, T.flat(), dataclasses.replace(base, whole_body=vm))
    nlp.wb.terrain = terrain_query(boxes)
    return nlp


def parse_example(text: str) -> list[dict]:
    ticks = []
    for line in text.splitlines():
        key, *rest = line.split(" ", 1)
        rest = rest[0] if rest else ""
        if key == "tick":
            i, t, st, sqp, it, cost, viol, inside = rest.split()
            ticks.append({"t": float(t), "status": int(st), "sqp": int(sqp), "iterations": int(it),
                          "cost": float(cost), "inside": int(inside)})
        elif key == "message":
            ticks[-1]["message"] = rest
        elif key in ("footsteps", "z", "timing_ms"):
            ticks[-1][key] = np.array(rest.split(), float)
        elif key == "regions":
            ticks[-1]["regions"] = tuple(int(x) for x in rest.split())
    return ticks


def test_example_reproduces_the_python_plans(built):
    from cfmpfc.control.cfmpfc import STATUSES, CfMpfc
    from cfmpfc.control.cfmpfc_c import SQP_STATUSES, read_ticks
    from cfmpfc.models.cassie import load_cassie
    from cfmpfc.terrain import FootholdSet
    run = subprocess.run(["./example", "ticks.txt", "--iterates"], cwd=built, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    c_ticks = parse_example(run.stdout)
    boxes, footholds, velocity, states = read_ticks(built / "ticks.txt")
    assert len(c_ticks) == len(states) == 20
    cassie = load_cassie()
    py = CfMpfc(_vm_nlp(cassie, boxes))
    fs = FootholdSet(footholds)
    for k, ((t, q, v), c) in enumerate(zip(states, c_ticks)):
        tick = py.step(t, q, v, fs)
        assert STATUSES[c["status"]] == tick.status == "ok", (k, c["message"], tick.message)
        assert SQP_STATUSES[c["sqp"]] == tick.sqp.status.value and c["iterations"] == tick.sqp.iterations
        assert c["message"] == tick.message
        z = tick.sqp.z
        assert np.abs(c["z"] - z).max() <= 1e-8 * max(1.0, np.abs(z).max()), k
        assert np.allclose(c["footsteps"], tick.plan.footsteps.ravel(), rtol=0, atol=1e-8)
        assert c["regions"] == tick.plan.regions and bool(c["inside"]) == tick.footsteps_inside
        assert np.all(c["timing_ms"] >= 0) and c["timing_ms"][5] > 0


def _driver_inputs(directory: pathlib.Path):
    from cfmpfc.models.cassie import load_cassie
    cassie = load_cassie()
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    (directory / "state.txt").write_text(" ".join(repr(float(x)) for x in (*q, *np.zeros(cassie.nv))))
    (directory / "driver.c").write_text(DRIVER)


WRAP = "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc"


def test_driver_error_codes_and_no_allocation_after_create(built):
    _driver_inputs(built)
    cmd = ["cc", "-O1", "-o", "driver", "driver.c", *_objects(built), "-lm", WRAP]
    comp = subprocess.run(cmd, cwd=built, capture_output=True, text=True, timeout=600)
    if comp.returncode != 0 and "wrap" in comp.stderr:
        pytest.skip(f"the linker has no --wrap: {comp.stderr[-300:]}")
    assert comp.returncode == 0, comp.stderr[-2000:]
    run = subprocess.run(["./driver", "state.txt"], cwd=built, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0 and "driver ok" in run.stdout, run.stderr[-2000:]


def test_functions_example_still_evaluates_the_iterate(built):
    run = subprocess.run(["./example_functions", "iterate.txt"], cwd=built, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    py = cg.python_outputs(built)
    got = {}
    for line in run.stdout.splitlines():
        name, knot, out, n, *vals = line.split()
        got[(name, int(knot), int(out))] = np.array(vals, float)
    assert set(got) == set(py)
    for key, ref in py.items():
        assert np.allclose(got[key], ref, rtol=1e-10, atol=1e-10), key


def test_configuration_functions_equal_pinocchio():
    """cf_integrate, cf_difference (and the 6 x 6 block of its Jacobian) and cf_contacts
    against pinocchio.integrate / difference / dDifference and the contact points."""
    import pinocchio as pin
    from cfmpfc.commands.codegen.cfmpfc_solver import configuration_functions
    from cfmpfc.models.cassie import load_cassie
    cassie = load_cassie()
    integrate, difference, contacts = configuration_functions(cassie)
    rng = np.random.default_rng(0)
    m = cassie.model
    q0 = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    for scale in (1.0, 1e-2, 1e-5, 1e-9, 0.0):
        dq = scale * rng.normal(size=cassie.nv)
        q1 = pin.integrate(m, q0, dq)
        assert np.allclose(np.array(integrate(q0, dq)).ravel(), q1, rtol=0, atol=1e-14)
        d, J = (np.array(x) for x in difference(q0, q1))
        assert np.allclose(d.ravel(), pin.difference(m, q0, q1), rtol=0, atol=1e-13), scale
        Jp = pin.dDifference(m, q0, q1, pin.ARG1)[:6, :6]
        assert np.allclose(J, Jp, rtol=0, atol=1e-11), scale
    q = pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq))
    q[7:] = np.clip(q[7:], cassie.q_lower, cassie.q_upper)
    assert np.allclose(np.array(contacts(q)).ravel(), cassie.contact_positions(q).ravel(), atol=1e-13)


LDL_CHECK = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "qdldl.h"
#include "cfm_ldl.h"
int example_main(int argc, char **argv);
extern OSQPInt cfmosqp_linsys_L_p[], cfmosqp_linsys_L_i[];
extern OSQPFloat cfmosqp_linsys_L_x[], cfmosqp_linsys_Dinv[];

static void qdldl_solve(const QDLDL_float *Lx, QDLDL_float *x) {    /* QDLDL's own solves */
  QDLDL_Lsolve(CFM_LDL_N, cfmosqp_linsys_L_p, cfmosqp_linsys_L_i, Lx, x);
  for (int i = 0; i < CFM_LDL_N; ++i) x[i] *= cfmosqp_linsys_Dinv[i];
  QDLDL_Ltsolve(CFM_LDL_N, cfmosqp_linsys_L_p, cfmosqp_linsys_L_i, Lx, x);
}

static double rel(const double *a, const double *b, int n) {
  double d = 0, m = 1;
  for (int i = 0; i < n; ++i) { d = fmax(d, fabs(a[i] - b[i])); m = fmax(m, fabs(b[i])); }
  return d / m;
}

/* r = (L + I) D (L + I)' x - b, relative to |b| */
static double residual(const double *Lx, const double *x, const double *b) {
  int n = CFM_LDL_N;
  const OSQPInt *Lp = cfmosqp_linsys_L_p, *Li = cfmosqp_linsys_L_i;
  double *y = malloc(sizeof(double) * n), nb = 0, r = 0;
  for (int c = 0; c < n; ++c) {                       /* y = (L + I)' x */
    y[c] = x[c];
    for (OSQPInt j = Lp[c]; j < Lp[c + 1]; ++j) y[c] += Lx[j] * x[Li[j]];
  }
  for (int c = 0; c < n; ++c) y[c] /= cfmosqp_linsys_Dinv[c];
  for (int c = n - 1; c >= 0; --c)                    /* y = (L + I) y, in place from the end */
    for (OSQPInt j = Lp[c]; j < Lp[c + 1]; ++j) y[Li[j]] += Lx[j] * y[c];
  for (int i = 0; i < n; ++i) { r = fmax(r, fabs(y[i] - b[i])); nb = fmax(nb, fabs(b[i])); }
  free(y);
  return r / nb;
}

int main(int argc, char **argv) {
  if (example_main(argc, argv)) return 10;          /* the recorded ticks: OSQP's last factor */
  int n = CFM_LDL_N, nnz = (int)cfmosqp_linsys_L_p[n];
  double *b = malloc(sizeof(double) * n), *x = malloc(sizeof(double) * n), *ref = malloc(sizeof(double) * n);
  double *Lx2 = malloc(sizeof(double) * (nnz ? nnz : 1));
  srand(1);
  for (int i = 0; i < n; ++i) b[i] = (double)rand() / RAND_MAX - 0.5;
  int fast = cfm_ldl_has_copy(n, cfmosqp_linsys_L_x);
  memcpy(x, b, sizeof(double) * n);
  QDLDL_solve(n, cfmosqp_linsys_L_p, cfmosqp_linsys_L_i, cfmosqp_linsys_L_x, cfmosqp_linsys_Dinv, x);
  memcpy(ref, b, sizeof(double) * n);
  qdldl_solve(cfmosqp_linsys_L_x, ref);
  printf("fast %d nnz %d rel %.3e residual %.3e qdldl_residual %.3e\n", fast, nnz, rel(x, ref, n),
         residual(cfmosqp_linsys_L_x, x, b), residual(cfmosqp_linsys_L_x, ref, b));
  /* another L (the same pattern, other values): the copy must not be used */
  for (int j = 0; j < nnz; ++j) Lx2[j] = 0.5 * cfmosqp_linsys_L_x[j];
  memcpy(x, b, sizeof(double) * n);
  cfm_ldl_solve(n, cfmosqp_linsys_L_p, cfmosqp_linsys_L_i, Lx2, cfmosqp_linsys_Dinv, x);
  memcpy(ref, b, sizeof(double) * n);
  qdldl_solve(Lx2, ref);
  printf("other_l %d exact %d\n", cfm_ldl_has_copy(n, Lx2), !memcmp(x, ref, sizeof(double) * n));
  /* a factorisation started (and not finished) on the same L: the copy is forgotten */
  cfm_ldl_forget();
  memcpy(x, b, sizeof(double) * n);
  QDLDL_solve(n, cfmosqp_linsys_L_p, cfmosqp_linsys_L_i, cfmosqp_linsys_L_x, cfmosqp_linsys_Dinv, x);
  memcpy(ref, b, sizeof(double) * n);
  qdldl_solve(cfmosqp_linsys_L_x, ref);
  printf("forgotten %d exact %d\n", cfm_ldl_has_copy(n, cfmosqp_linsys_L_x), !memcmp(x, ref, sizeof(double) * n));
  free(b); free(x); free(ref); free(Lx2);
  return 0;
}
"""


def test_fast_ldl_solve_equals_qdldl_on_a_recorded_factor(built):
    """osqp/cfm_ldl.c (the row-wise copy of L, QDLDL_solve redirected to it) against QDLDL's
    own column-wise solves, on OSQP's factor of the last recorded tick: 1e-11 relative, and a
    residual through (L + I) D (L + I)' as small as QDLDL's; a solve with another L and one
    after cfm_ldl_forget take QDLDL's solves (the same bits)."""
    shutil.copyfile(built / "example.c", built / "ldl_example.c")
    (built / "ldl_check.c").write_text(LDL_CHECK)
    cmd = ["cc", "-O2", "-iquote", "osqp", "-Dmain=example_main", "-c", "-o", "ldl_example.o", "ldl_example.c"]
    comp = subprocess.run(cmd, cwd=built, capture_output=True, text=True, timeout=300)
    assert comp.returncode == 0, comp.stderr[-2000:]
    objs = [o for o in _objects(built) if not pathlib.Path(o).name.startswith("ldl_")]
    cmd = ["cc", "-O2", "-iquote", "osqp", "-o", "ldl_check", "ldl_check.c", "ldl_example.o", *objs, "-lm"]
    comp = subprocess.run(cmd, cwd=built, capture_output=True, text=True, timeout=300)
    assert comp.returncode == 0, comp.stderr[-2000:]
    run = subprocess.run(["./ldl_check", "ticks.txt"], cwd=built, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    out = {}
    for line in run.stdout.splitlines():
        tok = line.split()
        if tok[:1] in (["fast"], ["other_l"], ["forgotten"]):
            out[tok[0]] = dict(zip(tok[::2], tok[1::2]))
    fast, other, forgotten = out["fast"], out["other_l"], out["forgotten"]
    assert fast["fast"] == "1" and int(fast["nnz"]) > 10000, out      # the fast path, a real factor
    # the same products summed in another order: the KKT system's conditioning (QDLDL's own
    # residual is 1e-10 relative) turns the rounding into 2.3e-12 (measured), far below 1e-8
    assert float(fast["rel"]) <= 1e-11, out
    assert float(fast["residual"]) <= max(10 * float(fast["qdldl_residual"]), 1e-13), out
    assert other["other_l"] == "0" and other["exact"] == "1", out
    assert forgotten == {"forgotten": "0", "exact": "1"}, out


def _sanitizers_supported(tmp: pathlib.Path) -> str:
    (tmp / "probe.c").write_text("#include <stdlib.h>\nint main(void){void*p=malloc(4);free(p);return 0;}\n")
    comp = subprocess.run(["cc", "-fsanitize=address,undefined", "-o", "probe", "probe.c"], cwd=tmp,
                          capture_output=True, text=True, timeout=120)
    if comp.returncode != 0:
        return f"the compiler does not support -fsanitize=address,undefined: {comp.stderr[-300:]}"
    run = subprocess.run(["./probe"], cwd=tmp, capture_output=True, text=True, timeout=60)
    if run.returncode != 0:
        return f"sanitized programs do not run here: {run.stderr[-300:]}"
    return ""


@pytest.mark.slow
def test_package_under_address_and_undefined_behaviour_sanitizers(built, tmp_path):
    """Every source of the package (generated functions, solver, embedded OSQP) compiled with
    ASan + UBSan: the example over all recorded ticks and the bad-input driver run without a
    report, and the example's plans equal the optimised build's."""
    _tools()
    why = _sanitizers_supported(tmp_path)
    if why:
        pytest.skip(why)
    pkg = tmp_path / "pkg"
    shutil.copytree(built, pkg, ignore=shutil.ignore_patterns("*.o", "*.so", "example", "example_functions",
                                                                 "driver"))
    flags = "-O0 -g -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
    run = subprocess.run(["make", "-j2", f"CFLAGS={flags}", "example"], cwd=pkg, capture_output=True,
                         text=True, timeout=1800)
    assert run.returncode == 0, run.stderr[-3000:]
    _driver_inputs(pkg)
    comp = subprocess.run(["cc", *flags.split(), "-o", "driver", "driver.c", *_objects(pkg), "-lm", WRAP], cwd=pkg,
                          capture_output=True, text=True, timeout=600)
    assert comp.returncode == 0, comp.stderr[-2000:]
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:abort_on_error=0",
               UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")
    for cmd in (["./example", "ticks.txt", "--iterates"], ["./driver", "state.txt"]):
        r = subprocess.run(cmd, cwd=pkg, capture_output=True, text=True, timeout=1200, env=env)
        assert r.returncode == 0, r.stderr[-3000:]
        assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr, r.stderr[-3000:]
        if cmd[0] == "./example":
            sanitized = parse_example(r.stdout)
    ref = subprocess.run(["./example", "ticks.txt", "--iterates"], cwd=built, capture_output=True, text=True,
                         timeout=600)
    for a, b in zip(parse_example(ref.stdout), sanitized):
        assert a["status"] == b["status"] and np.abs(a["z"] - b["z"]).max() <= 1e-8 * max(1, np.abs(a["z"]).max())
