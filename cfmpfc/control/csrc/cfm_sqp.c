/* The SQP of the C solver: Gauss-Newton assembly (cfmpfc.sqp.sqp.SqpSolver._assemble),
 * the fixed-pattern QP over the embedded OSQP (cfmpfc.sqp.sparse_qp.FixedPatternQp:
 * Jacobi column scaling, released rows that keep their type), thesis algorithm 3 with
 * m = 0 (cfmpfc.sqp.admm_sqp.AdmmSqpSolver._qp_solve: solve, project, polish, exact
 * membership) and the filter line search (SqpSolver._line_search). The OSQP calls are the
 * ones the Python wrapper makes, in the same order, so both solve the same QPs. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "cfm_internal.h"
#include "osqp.h"
#include "cfmosqp_workspace.h"

static const char *QP_NAMES[] = {"solved", "solved_inaccurate", "infeasible", "unbounded",
                                 "max_iter", "numerical_error", "none"};
static const char *SQP_NAMES[] = {"converged", "iterated", "line_search_failed", "qp_failed",
                                  "invalid_input", "not_run"};

const char *cfm_qp_status_name(int st) { return st >= 0 && st <= CFM_QP_NONE ? QP_NAMES[st] : "?"; }
const char *cfm_sqp_status_name(int st) { return st >= 0 && st <= CFM_SQP_NOT_RUN ? SQP_NAMES[st] : "?"; }

typedef struct { int status, iterations, has_x; double *x, *y; } qp_result;

static double pmax0(double x) { return x > 0.0 || x != x ? x : 0.0; }   /* np.maximum(x, 0) */

/* ------------------------------------------------- FixedPatternQp over the embedded OSQP */

static int rescale(cfm_solver *s) {
  if (!CFM_COLUMN_SCALING) return 0;
  int changed = 0;
  for (int j = 0; j < CFM_N_STEP; ++j) s->xq[j] = 0.0;          /* the diagonal of P */
  for (int k = 0; k < s->n_pdiag; ++k) s->xq[s->pcol[s->pdiag[k]]] = s->Pu[s->pdiag[k]];
  for (int j = 0; j < CFM_N_STEP; ++j) {
    double dg = s->xq[j];
    double dj = dg >= CFM_SCALING_FLOOR ? 1.0 / sqrt(dg > CFM_SCALING_FLOOR ? dg : CFM_SCALING_FLOOR) : 1.0;
    if (!(dj == s->dcol[j])) changed = 1;
    s->dcol[j] = dj;
  }
  return changed;
}

static void scaled_P(cfm_solver *s) {
  for (int k = 0; k < CFM_NNZ_P; ++k) s->Ps[k] = s->Pu[k] * s->dcol[cfm_P_indices[k]] * s->dcol[s->pcol[k]];
}

static void scaled_A(cfm_solver *s) {
  for (int k = 0; k < CFM_NNZ_C; ++k) {
    double v = s->Au[k] * s->dcol[s->acol[k]];
    s->As[k] = s->released[cfm_A_indices[k]] ? 0.0 : v;
  }
}

static void stabilise(cfm_solver *s, const double *l, const double *u) {
  for (int i = 0; i < CFM_N_CON; ++i) {
    double lo = l[i] < -CFM_INF ? -CFM_INF : (l[i] > CFM_INF ? CFM_INF : l[i]);
    double hi = u[i] < -CFM_INF ? -CFM_INF : (u[i] > CFM_INF ? CFM_INF : u[i]);
    if (CFM_STABLE_TYPES) {
      int rel = lo <= -CFM_INF && hi >= CFM_INF;
      if (!rel) s->eq_kind[i] = (hi - lo) < 1e-9;
      else if (s->eq_kind[i]) lo = hi = 0.0;
      else { lo = -1.0; hi = 1.0; }
      s->released[i] = (unsigned char)rel;
    }
    s->ls[i] = lo; s->us[i] = hi;
  }
}

/* the first QP: FixedPatternQp.__init__ and the OSQP setup, as updates of the workspace */
static int qp_setup(cfm_solver *s, const double *Px, const double *q, const double *Ax,
                    const double *l, const double *u) {
  memcpy(s->Pu, Px, sizeof(double) * CFM_NNZ_P);
  memcpy(s->Au, Ax, sizeof(double) * CFM_NNZ_C);
  memcpy(s->qu, q, sizeof(double) * CFM_N_STEP);
  for (int j = 0; j < CFM_N_STEP; ++j) s->dcol[j] = 1.0;
  rescale(s);
  memset(s->eq_kind, 1, CFM_N_CON);
  memset(s->released, 0, CFM_N_CON);
  stabilise(s, l, u);
  scaled_P(s);
  scaled_A(s);
  for (int j = 0; j < CFM_N_STEP; ++j) s->qs[j] = s->dcol[j] * s->qu[j];
  OSQPSolver *o = &cfmosqp_solver;
  if (osqp_update_data_vec(o, s->qs, s->ls, s->us)) return -1;
  if (osqp_update_data_mat(o, s->Ps, NULL, CFM_NNZ_P, s->As, NULL, CFM_NNZ_C)) return -1;
  s->qp_ready = 1;
  return 0;
}

/* FixedPatternQp.update (NULL: not given) */
static int qp_update(cfm_solver *s, const double *Px, const double *q, const double *Ax,
                     const double *l, const double *u) {
  if (Px) memcpy(s->Pu, Px, sizeof(double) * CFM_NNZ_P);
  if (q) memcpy(s->qu, q, sizeof(double) * CFM_N_STEP);
  if (Ax) memcpy(s->Au, Ax, sizeof(double) * CFM_NNZ_C);
  int rescaled = Px ? rescale(s) : 0;
  int new_P = Px != NULL, new_q = q != NULL || rescaled, new_A = Ax != NULL || rescaled;
  if (l) {
    memcpy(s->released_before, s->released, CFM_N_CON);
    stabilise(s, l, u);
    if (memcmp(s->released_before, s->released, CFM_N_CON)) new_A = 1;
  }
  if (new_q) for (int j = 0; j < CFM_N_STEP; ++j) s->qs[j] = s->dcol[j] * s->qu[j];
  if (new_P) scaled_P(s);
  if (new_A) scaled_A(s);
  OSQPSolver *o = &cfmosqp_solver;
  if (new_q || l)
    if (osqp_update_data_vec(o, new_q ? s->qs : NULL, l ? s->ls : NULL, l ? s->us : NULL)) return -1;
  if (new_P || new_A)
    if (osqp_update_data_mat(o, new_P ? s->Ps : NULL, NULL, CFM_NNZ_P, new_A ? s->As : NULL, NULL,
                             CFM_NNZ_C)) return -1;
  return 0;
}

/* A new solver starts OSQP from zero, as a new FixedPatternQp does: the workspace is static
   data of the library, and a solver freed before leaves its last iterate in it */
void cfm_qp_cold_start(cfm_solver *s) {
  for (int j = 0; j < CFM_N_STEP; ++j) s->xq[j] = 0.0;
  for (int i = 0; i < CFM_N_CON; ++i) s->yq[i] = 0.0;
  osqp_warm_start(&cfmosqp_solver, s->xq, s->yq);
}

/* FixedPatternQp.solve: y0 (not NULL) replaces the dual warm start, x starts at 0 */
static qp_result qp_solve(cfm_solver *s, const double *y0) {
  OSQPSolver *o = &cfmosqp_solver;
  qp_result r = {CFM_QP_NUMERICAL_ERROR, 0, 0, s->xq, s->yq};
  if (y0) {
    for (int j = 0; j < CFM_N_STEP; ++j) s->xq[j] = 0.0;
    osqp_warm_start(o, s->xq, y0);
  }
  if (osqp_solve(o) == 0) {
    switch (o->info->status_val) {
      case OSQP_SOLVED: r.status = CFM_QP_SOLVED; break;
      case OSQP_SOLVED_INACCURATE: r.status = CFM_QP_SOLVED_INACCURATE; break;
      case OSQP_PRIMAL_INFEASIBLE: case OSQP_PRIMAL_INFEASIBLE_INACCURATE: r.status = CFM_QP_INFEASIBLE; break;
      case OSQP_DUAL_INFEASIBLE: case OSQP_DUAL_INFEASIBLE_INACCURATE: r.status = CFM_QP_UNBOUNDED; break;
      case OSQP_MAX_ITER_REACHED: r.status = CFM_QP_MAX_ITER; break;
      default: r.status = CFM_QP_NUMERICAL_ERROR;
    }
    r.iterations = (int)o->info->iter;
  }
  int finite = 1;
  for (int j = 0; j < CFM_N_STEP; ++j) {
    s->xq[j] = s->dcol[j] * o->solution->x[j];
    if (!isfinite(s->xq[j])) finite = 0;
  }
  memcpy(s->yq, o->solution->y, sizeof(double) * CFM_N_CON);
  if (!finite) r.status = CFM_QP_NUMERICAL_ERROR;
  r.has_x = r.status == CFM_QP_SOLVED || r.status == CFM_QP_SOLVED_INACCURATE || r.status == CFM_QP_MAX_ITER;
  return r;
}

/* SqpSolver._qp_solve: crossed bounds are an infeasible QP; refused data a numerical error */
static qp_result sqp_qp_solve(cfm_solver *s, const double *Px, const double *q, const double *Ax,
                              const double *l, const double *u, const double *y0) {
  qp_result bad = {CFM_QP_INFEASIBLE, 0, 0, s->xq, s->yq};
  for (int i = 0; i < CFM_N_CON; ++i)
    if (l[i] > u[i]) {
      snprintf(s->message, sizeof(s->message), "initial QP: infeasible (crossed bounds on row %d)", i);
      return bad;
    }
  int err = s->qp_ready ? qp_update(s, Px, q, Ax, l, u) : qp_setup(s, Px, q, Ax, l, u);
  if (err) {
    s->qp_ready = 0;
    bad.status = CFM_QP_NUMERICAL_ERROR;
    return bad;
  }
  return qp_solve(s, y0);
}

static void set_osqp_tolerance(double eps_abs, double eps_rel, int max_iter) {
  OSQPSettings st = *cfmosqp_solver.settings;
  st.eps_abs = eps_abs; st.eps_rel = eps_rel; st.max_iter = max_iter; st.polishing = 0;
  osqp_update_settings(&cfmosqp_solver, &st);
}

/* ------------------------------------------------------------- algorithm 3, m = 0 */

static void row_norms(cfm_solver *s, const double *Cv) {           /* AdmmSqpSolver._row_norms */
  for (int r = 0; r < CFM_N_MEMBER; ++r) s->rnorm[r] = 0.0;
  for (int e = 0; e < CFM_NNZ_MEMBER; ++e) s->rnorm[cfm_slot_row[e]] += Cv[e] * Cv[e];
  for (int r = 0; r < CFM_N_MEMBER; ++r) s->rnorm[r] = s->rnorm[r] > 0 ? sqrt(s->rnorm[r]) : 1.0;
}

/* AdmmSqpSolver._enforce: every group exactly inside its restriction (x corrected in place) */
static void enforce(cfm_solver *s, double *x, const double *Cv, const double *lo, const double *hi,
                    double *violation, double *correction) {
  const int m = CFM_M_ROWS;
  double A[3 * CFM_N_MEMBER], viol[CFM_N_MEMBER], Xg[3 * CFM_NG];
  unsigned char used[CFM_N_MEMBER];
  memset(A, 0, sizeof(A));
  for (int e = 0; e < CFM_NNZ_MEMBER; ++e) A[3 * cfm_slot_row[e] + cfm_slot_var[e] % 3] = Cv[e];
  for (int g = 0; g < CFM_NG; ++g)
    for (int a = 0; a < 3; ++a) Xg[3 * g + a] = s->zg[3 * g + a] + x[cfm_member_steps[3 * g + a]];
  row_norms(s, Cv);
  double before = 0.0;
  for (int r = 0; r < CFM_N_MEMBER; ++r) {
    const double *Ar = A + 3 * r, *X = Xg + 3 * (r / m);
    used[r] = (Ar[0] != 0 || Ar[1] != 0 || Ar[2] != 0) && (isfinite(lo[r]) || isfinite(hi[r]));
    double v = Ar[0] * X[0] + Ar[1] * X[1] + Ar[2] * X[2];
    double a = v - hi[r], b = lo[r] - v;
    viol[r] = used[r] ? (a > b ? a : b) / s->rnorm[r] : 0.0;
    if (viol[r] > before) before = viol[r];
  }
  s->info.violation_before = before;
  double worst = 0.0, corr = 0.0, WtW[9] = {0};
  for (int i = 0; i < 3; ++i) { double w = sqrt(cfm_admm_weights[i]); WtW[4 * i] = w * w; }
  for (int g = 0; g < CFM_NG; ++g) {
    double gmax = -INFINITY;
    for (int r = g * m; r < (g + 1) * m; ++r) if (viol[r] > gmax) gmax = viol[r];
    if (!(gmax > 1e-12)) continue;
    double *X = Xg + 3 * g, xg[3];
    int box = 1, ok = 1;
    double lo_c[3] = {-INFINITY, -INFINITY, -INFINITY}, hi_c[3] = {INFINITY, INFINITY, INFINITY};
    for (int r = g * m; r < (g + 1) * m && box; ++r) {             /* box_bounds */
      if (!used[r]) continue;
      const double *Ar = A + 3 * r;
      int nz = 0, k = 0;
      for (int a = 0; a < 3; ++a) if (Ar[a] != 0.0) { ++nz; k = a; }
      if (nz != 1) { box = 0; break; }
      double b_lo = Ar[k] > 0 ? lo[r] / Ar[k] : hi[r] / Ar[k], b_hi = Ar[k] > 0 ? hi[r] / Ar[k] : lo[r] / Ar[k];
      if (b_lo > lo_c[k]) lo_c[k] = b_lo;
      if (b_hi < hi_c[k]) hi_c[k] = b_hi;
    }
    if (box) {
      for (int a = 0; a < 3; ++a) {
        if (!(lo_c[a] <= hi_c[a])) ok = 0;
        xg[a] = X[a] < lo_c[a] ? lo_c[a] : (X[a] > hi_c[a] ? hi_c[a] : X[a]);
      }
    } else {                     /* the chosen foothold's weighted projection (exact QP) */
      const cfm_foothold *f = &s->fh[s->cand[s->regions[g]]];
      ok = cfm_foothold_project(f, WtW, X, xg) == 0;
    }
    if (!ok) { if (gmax > worst) worst = gmax; continue; }
    for (int a = 0; a < 3; ++a) {
      double dd = fabs(xg[a] - X[a]);
      if (dd > corr) corr = dd;
      x[cfm_member_steps[3 * g + a]] = xg[a] - s->zg[3 * g + a];
    }
    for (int r = g * m; r < (g + 1) * m; ++r) {
      if (!used[r]) continue;
      const double *Ar = A + 3 * r;
      double v = Ar[0] * xg[0] + Ar[1] * xg[1] + Ar[2] * xg[2];
      double a = (v - hi[r]) / s->rnorm[r], b = (lo[r] - v) / s->rnorm[r];
      if (a > worst) worst = a;
      if (b > worst) worst = b;
    }
  }
  *violation = worst;
  *correction = corr;
}

/* AdmmSqpSolver._qp_solve with m = 0; `z` the linearisation's iterate */
static qp_result admm_qp_solve(cfm_solver *s, const double *z, const double *Px, const double *q,
                               const double *Ax, const double *l, const double *u, const double *y0) {
  const int m0 = cfm_blocks[4 * CFM_B_C_MEMBER];
  cfm_info *info = &s->info;
  qp_result fail = {CFM_QP_NUMERICAL_ERROR, 0, 0, s->xq, s->yq};
  info->polished = 1;
  info->membership_violation = info->violation_before = info->unconstrained_violation = NAN;
  info->correction = 0.0;
  info->qp_iterations[0] = info->qp_iterations[1] = 0;
  for (int g = 0; g < CFM_NG; ++g)
    for (int a = 0; a < 3; ++a) s->zg[3 * g + a] = z[cfm_member_values[3 * g + a]];
  memcpy(s->l0, l, sizeof(double) * CFM_N_CON);
  memcpy(s->u0, u, sizeof(double) * CFM_N_CON);
  for (int r = 0; r < CFM_N_MEMBER; ++r) s->c_now[r] = 0.0;
  for (int e = 0; e < CFM_NNZ_MEMBER; ++e) s->c_now[cfm_slot_row[e]] += Ax[cfm_slot_csc[e]] * s->zg[cfm_slot_var[e]];
  for (int r = 0; r < CFM_N_MEMBER; ++r) {          /* open_bounds: the heights held */
    double lo = s->mlo_open[r], hi = s->mhi_open[r];
    if (r % CFM_M_ROWS == 2) lo = hi = s->c_now[r];
    s->l0[m0 + r] = lo - s->c_now[r];
    s->u0[m0 + r] = hi - s->c_now[r];
  }
  if (!y0) {
    if (s->have_y_prev) y0 = s->y_prev;
    else { for (int i = 0; i < CFM_N_CON; ++i) s->l2[i] = 0.0; y0 = s->l2; }
  }
  qp_result res = sqp_qp_solve(s, Px, q, Ax, s->l0, s->u0, y0);
  info->qp_status = res.status;
  info->qp_iterations[0] = res.iterations;
  if (!res.has_x) {
    if (res.status != CFM_QP_INFEASIBLE || !strstr(s->message, "crossed"))
      snprintf(s->message, sizeof(s->message), "initial QP: %s", cfm_qp_status_name(res.status));
    return res;
  }
  const double *d = res.x;
  for (int g = 0; g < CFM_NG; ++g)
    for (int a = 0; a < 3; ++a) s->X[3 * g + a] = s->zg[3 * g + a] + d[cfm_member_steps[3 * g + a]];
  double t0 = cfm_now();
  int regions[CFM_NG];
  if (cfm_project(s, s->X, s->pts, regions)) {
    s->t_proj += cfm_now() - t0;
    snprintf(s->message, sizeof(s->message), "RuntimeError: projection found no region");
    return fail;
  }
  cfm_restrict(s, regions);
  s->t_proj += cfm_now() - t0;
  const double *Cv = s->mC;
  for (int r = 0; r < CFM_N_MEMBER; ++r) { s->c_slot[r] = 0.0; s->vrow[r] = 0.0; }
  for (int e = 0; e < CFM_NNZ_MEMBER; ++e) {
    int r = cfm_slot_row[e], v = cfm_slot_var[e];
    s->c_slot[r] += Cv[e] * s->zg[v];
    s->vrow[r] += Cv[e] * (s->zg[v] + d[cfm_member_steps[v]]);
  }
  row_norms(s, Cv);
  double unc = 0.0;
  for (int r = 0; r < CFM_N_MEMBER; ++r) {
    double a = (s->vrow[r] - s->mhi[r]) / s->rnorm[r], b = (s->mlo[r] - s->vrow[r]) / s->rnorm[r];
    if (a > unc || a != a) unc = a;
    if (b > unc || b != b) unc = b;
  }
  info->unconstrained_violation = unc;
  if (unc <= CFM_SKIP_POLISH_TOL) {
    info->polished = 0;                   /* already a member: the polish keeps this step */
  } else {
    memcpy(s->l2, l, sizeof(double) * CFM_N_CON);
    memcpy(s->u2, u, sizeof(double) * CFM_N_CON);
    for (int r = 0; r < CFM_N_MEMBER; ++r) {
      s->l2[m0 + r] = s->mlo[r] - s->c_slot[r];
      s->u2[m0 + r] = s->mhi[r] - s->c_slot[r];
    }
    int same = 1;
    for (int e = 0; e < CFM_NNZ_MEMBER && same; ++e) same = Ax[cfm_slot_csc[e]] == Cv[e];
    int err;
    if (same) err = qp_update(s, NULL, NULL, NULL, s->l2, s->u2);
    else {
      memcpy(s->Ax2, Ax, sizeof(double) * CFM_NNZ_C);
      for (int e = 0; e < CFM_NNZ_MEMBER; ++e) s->Ax2[cfm_slot_csc[e]] = Cv[e];
      err = qp_update(s, NULL, NULL, s->Ax2, s->l2, s->u2);
    }
    if (err) {
      snprintf(s->message, sizeof(s->message), "ValueError: the polishing QP's data were refused by OSQP");
      return fail;
    }
    set_osqp_tolerance(CFM_POLISH_EPS, CFM_POLISH_EPS, CFM_POLISH_MAX_ITER);
    res = qp_solve(s, NULL);
    set_osqp_tolerance(CFM_OSQP_EPS_ABS, CFM_OSQP_EPS_REL, CFM_OSQP_ITERATIONS);
    info->qp_status = res.status;
    info->qp_iterations[1] = res.iterations;
  }
  if (!res.has_x) {
    snprintf(s->message, sizeof(s->message), "polish QP: %s", cfm_qp_status_name(res.status));
    return res;
  }
  double viol, corr;
  enforce(s, res.x, s->mC, s->elo, s->ehi, &viol, &corr);
  info->membership_violation = viol;
  info->correction = corr;
  memcpy(s->y_prev, res.y, sizeof(double) * CFM_N_CON);
  s->have_y_prev = 1;
  if (!(viol <= CFM_MEMBERSHIP_TOL)) {
    snprintf(s->message, sizeof(s->message), "polished step leaves its region by %.2e", viol);
    fail.status = CFM_QP_NUMERICAL_ERROR;
    fail.iterations = res.iterations;
    return fail;
  }
  return res;
}

/* ------------------------------------------------------------------------- SQP */

static double dot(const double *a, const double *b, int n) {
  double sum = 0.0;
  for (int i = 0; i < n; ++i) sum += a[i] * b[i];
  return sum;
}

static void violation(const cfm_values *v, double *theta, double *theta_inf) {
  double sq = 0.0, mx = 0.0;
  for (int i = 0; i < CFM_N_CON; ++i) {
    double x = pmax0(v->lo[i] - v->c[i]) + pmax0(v->c[i] - v->hi[i]);
    sq += x * x;
    if (x > mx || x != x) mx = x;
  }
  *theta = sqrt(sq);
  *theta_inf = mx;
}

static int all_finite(const double *x, int n) {
  for (int i = 0; i < n; ++i) if (!isfinite(x[i])) return 0;
  return 1;
}

/* SqpSolver._assemble: P (upper triangle of R'R + eps I), g = R'r, A data, bounds */
static void assemble(cfm_solver *s, const cfm_values *v) {
  for (int k = 0; k < CFM_NNZ_P; ++k) s->Px[k] = 0.0;
  for (int k = 0; k < CFM_N_GN; ++k) s->Px[cfm_gn_target[k]] += v->R[cfm_gn_e1[k]] * v->R[cfm_gn_e2[k]];
  for (int j = 0; j < CFM_N_STEP; ++j) s->Px[cfm_gn_diag[j]] += CFM_REGULARIZATION;
  for (int j = 0; j < CFM_N_STEP; ++j) s->g[j] = 0.0;
  for (int k = 0; k < CFM_NNZ_R; ++k) s->g[cfm_res_cols[k]] += v->R[k] * v->r[cfm_res_rows[k]];
  for (int k = 0; k < CFM_NNZ_C; ++k) s->Ax[k] = v->C[cfm_A_perm[k]];
  for (int i = 0; i < CFM_N_CON; ++i) { s->l[i] = v->lo[i] - v->c[i]; s->u[i] = v->hi[i] - v->c[i]; }
}

/* SqpSolver._line_search: the accepted iterate in s->zt (returns beta, 0 when none) */
static double line_search(cfm_solver *s, const double *z, const double *d, double cost, double theta,
                          int *trials, int *accepted) {
  double slope = dot(s->g, d, CFM_N_STEP), beta = 1.0;
  *trials = 0;
  *accepted = 0;
  while (beta >= CFM_LS_MIN_STEP - 1e-15) {
    ++*trials;
    for (int j = 0; j < CFM_N_STEP; ++j) s->bd[j] = beta * d[j];
    cfm_retract(s, z, s->bd, s->zt);
    if (cfm_evaluate(s, s->zt, &s->trial, 0)) { beta *= CFM_LS_CONTRACTION; continue; }
    double ct = 0.5 * dot(s->trial.r, s->trial.r, CFM_N_RES), th, th_inf;
    violation(&s->trial, &th, &th_inf);
    if (!(isfinite(ct) && isfinite(th)) || th > CFM_LS_THETA_MAX) { beta *= CFM_LS_CONTRACTION; continue; }
    int accept, armijo;
    if ((th > theta ? th : theta) < CFM_LS_THETA_MIN && slope < 0) {
      accept = ct < cost + CFM_LS_ARMIJO * beta * slope;
      armijo = 1;
    } else {
      accept = th < (1 - CFM_LS_GAMMA_C) * theta || ct < cost - CFM_LS_GAMMA_C * theta;
      for (int k = 0; k < s->nfilt && accept; ++k)
        accept = th < (1 - CFM_LS_GAMMA_C) * s->filt_theta[k] || ct < s->filt_cost[k] - CFM_LS_GAMMA_C * s->filt_theta[k];
      armijo = 0;
    }
    if (accept) {
      if (!armijo && s->nfilt < CFM_MAX_SQP) { s->filt_theta[s->nfilt] = theta; s->filt_cost[s->nfilt] = cost; ++s->nfilt; }
      *accepted = 1;
      return beta;
    }
    beta *= CFM_LS_CONTRACTION;
  }
  return 0.0;
}

/* SqpSolver.solve (AdmmSqpSolver.solve): the iterate ends in s->z; returns the SQP status */
int cfm_sqp_solve(cfm_solver *s, const double *z0, int max_iter, const double *duals) {
  cfm_info *info = &s->info;
  double t_start = cfm_now(), cost = INFINITY, theta = INFINITY, theta_inf = INFINITY;
  int status = CFM_SQP_ITERATED, it = 0, fail = 0;
  info->t_setup = info->t_solve = info->t_line_search = 0.0;
  info->qp_status = CFM_QP_NONE;
  s->t_proj = 0.0;
  s->nfilt = 0;
  s->message[0] = 0;
  memcpy(s->z, z0, sizeof(double) * CFM_N_VAR);
  if (!all_finite(s->z, CFM_N_VAR)) {
    fail = 1;
    snprintf(s->message, sizeof(s->message), "initial iterate has the wrong shape or non-finite entries");
  }
  while (!fail && it < max_iter) {
    double t0 = cfm_now();
    if (cfm_evaluate(s, s->z, &s->vals, 1)) {
      fail = 1; snprintf(s->message, sizeof(s->message), "evaluation failed: a generated function failed"); break;
    }
    if (!(all_finite(s->vals.r, CFM_N_RES) && all_finite(s->vals.c, CFM_N_CON) &&
          all_finite(s->vals.R, CFM_NNZ_R) && all_finite(s->vals.C, CFM_NNZ_C))) {
      fail = 1; snprintf(s->message, sizeof(s->message), "non-finite residuals, constraints or Jacobians"); break;
    }
    violation(&s->vals, &theta, &theta_inf);
    cost = 0.5 * dot(s->vals.r, s->vals.r, CFM_N_RES);
    assemble(s, &s->vals);
    double t1 = cfm_now();
    const double *y0 = NULL;
    if (it == 0 && duals && all_finite(duals, CFM_N_CON)) y0 = duals;
    qp_result res = admm_qp_solve(s, s->z, s->Px, s->g, s->Ax, s->l, s->u, y0);
    if (res.has_x) {
      memcpy(s->duals, res.y, sizeof(double) * CFM_N_CON);
      s->have_duals = 1;
    }
    double t2 = cfm_now();
    info->t_setup += t1 - t0;
    info->t_solve += t2 - t1;
    info->qp_status = res.status;
    if (!res.has_x) { status = CFM_SQP_QP_FAILED; break; }
    const double *d = res.x;
    memcpy(s->d, d, sizeof(double) * CFM_N_STEP);
    double step_inf = 0.0;
    for (int j = 0; j < CFM_N_STEP; ++j) if (fabs(s->d[j]) > step_inf) step_inf = fabs(s->d[j]);
    if (theta_inf <= CFM_TOL_VIOLATION && step_inf <= CFM_TOL_STEP) { status = CFM_SQP_CONVERGED; ++it; break; }
    int trials, accepted;
    double beta = line_search(s, s->z, s->d, cost, theta, &trials, &accepted);
    info->t_line_search += cfm_now() - t2;
    ++it;
    if (!accepted) { status = CFM_SQP_LINE_SEARCH_FAILED; break; }
    memcpy(s->z, s->zt, sizeof(double) * CFM_N_VAR);
    double cost_new = 0.5 * dot(s->trial.r, s->trial.r, CFM_N_RES), th;
    violation(&s->trial, &th, &theta_inf);
    int small = beta * step_inf <= CFM_TOL_STEP ||
                fabs(cost - cost_new) <= CFM_TOL_COST * (fabs(cost) > 1.0 ? fabs(cost) : 1.0);
    cost = cost_new;
    if (theta_inf <= CFM_TOL_VIOLATION && small) { status = CFM_SQP_CONVERGED; break; }
  }
  if (fail) status = CFM_SQP_INVALID_INPUT;
  info->iterations = it;
  info->cost = cost;
  info->violation = theta_inf;
  info->sqp_status = status;
  info->t_total = cfm_now() - t_start;
  info->t_projection = s->t_proj;
  info->t_solve = info->t_solve - s->t_proj > 0 ? info->t_solve - s->t_proj : 0.0;
  return status;
}
