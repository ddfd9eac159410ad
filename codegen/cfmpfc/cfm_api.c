/* The public API of the C solver (cfm_solver.h): creation with its checks, inputs, and
 * the control tick of cfmpfc.control.cfmpfc.CfMpfc.step. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cfm_internal.h"

const char *cfm_qp_status_name(int st);
const char *cfm_sqp_status_name(int st);

static int in_use = 0;                    /* the embedded OSQP workspace is one per library */

/* x as Python's repr writes it (shortest round trip, ".0" on whole numbers): the
 * messages are the Python driver's, character for character */
static const char *py_repr(double x, char *buf, size_t size) {
  if (!isfinite(x)) { snprintf(buf, size, "%s", isnan(x) ? "nan" : (x > 0 ? "inf" : "-inf")); return buf; }
  for (int p = 1; p <= 17; ++p) {
    snprintf(buf, size, "%.*g", p, x);
    if (strtod(buf, NULL) == x) break;
  }
  if (!strpbrk(buf, ".e")) strncat(buf, ".0", size - strlen(buf) - 1);
  return buf;
}

int cfm_version(void) { return CFM_SOLVER_VERSION; }
const char *cfm_layout_hash(void) { return CFM_LAYOUT_HASH; }
const char *cfm_message(const cfm_solver *s) { return s ? s->message : "no solver"; }

void cfm_sizes(int out[11]) {
  int v[11] = {CFM_N_VAR, CFM_N_STEP, CFM_N_CON, CFM_N_RES, CFM_K, CFM_N, CFM_NQ, CFM_NV, CFM_NU,
               CFM_NT, CFM_SLOTS};
  memcpy(out, v, sizeof(v));
}

void cfm_default_config(cfm_config *cfg) {
  cfg->max_footholds = 128;
  cfg->max_boxes = 256;
}

static void report(int *error, char *message, int size, int code, const char *text) {
  if (error) *error = code;
  if (message && size > 0) snprintf(message, (size_t)size, "%s", text);
}

void cfm_free(cfm_solver *s) {
  if (!s) return;
  void *ptrs[] = {s->bc, s->bh, s->bcos, s->bsin, s->btop, s->fh, s->cand, s->plan_cand, s->kib,
                  s->kdb, (void *)s->arg, s->res, s->iw, s->w, s->vals.r, s->vals.c, s->vals.lo,
                  s->vals.hi, s->vals.R, s->vals.C, s->trial.r, s->trial.c, s->trial.lo, s->trial.hi,
                  s->trial.R, s->trial.C, s->z, s->zt, s->zs, s->ys, s->d, s->bd, s->g, s->Px, s->Ax, s->l,
                  s->u, s->duals, s->y_prev, s->pcol, s->acol, s->pdiag, s->Pu, s->Au, s->qu,
                  s->dcol, s->Ps, s->As, s->qs, s->ls, s->us, s->xq, s->yq, s->l0, s->u0, s->l2,
                  s->u2, s->Ax2, s->eq_kind, s->released, s->released_before, s->plan_z};
  for (size_t i = 0; i < sizeof(ptrs) / sizeof(ptrs[0]); ++i) free(ptrs[i]);
  free(s);
  in_use = 0;
}

cfm_solver *cfm_create(int version, const char *layout_hash, const cfm_config *cfg, int *error,
                       char *message, int message_size) {
  char text[256];
  if (version != CFM_SOLVER_VERSION) {
    snprintf(text, sizeof(text), "API version %d requested, the library implements %d", version,
             CFM_SOLVER_VERSION);
    report(error, message, message_size, CFM_ERR_VERSION, text);
    return NULL;
  }
  if (layout_hash && strcmp(layout_hash, CFM_LAYOUT_HASH)) {
    snprintf(text, sizeof(text), "the library was generated for problem %s, the caller expects %.40s "
             "(regenerate with `cfmpfc codegen cfmpfc --solver`)", CFM_LAYOUT_HASH, layout_hash);
    report(error, message, message_size, CFM_ERR_LAYOUT, text);
    return NULL;
  }
  if (in_use) {
    report(error, message, message_size, CFM_ERR_BUSY,
           "another solver of this library is alive (the embedded OSQP workspace is static): free it first");
    return NULL;
  }
  cfm_config c;
  cfm_default_config(&c);
  if (cfg) c = *cfg;
  if (c.max_footholds < 1 || c.max_footholds > 100000 || c.max_boxes < 1 || c.max_boxes > 100000) {
    report(error, message, message_size, CFM_ERR_ARGUMENT, "config: capacities must be in [1, 100000]");
    return NULL;
  }
  cfm_solver *s = calloc(1, sizeof(cfm_solver));
  if (!s) { report(error, message, message_size, CFM_ERR_ALLOC, "out of memory"); return NULL; }
  in_use = 1;
  s->max_fh = c.max_footholds;
  s->max_boxes = c.max_boxes;
  int kc = c.max_footholds < CFM_MAX_FOOTHOLDS ? c.max_footholds : CFM_MAX_FOOTHOLDS;
  size_t nkdb = 9 + (size_t)kc * 19 + (size_t)kc * CFM_SLOTS * 9;
  if (nkdb < (size_t)c.max_footholds) nkdb = (size_t)c.max_footholds;
  int ok = 1;
#define ALLOC(ptr, n) do { (ptr) = calloc((size_t)(n) > 0 ? (size_t)(n) : 1, sizeof(*(ptr))); ok = ok && (ptr); } while (0)
  ALLOC(s->bc, 3 * c.max_boxes); ALLOC(s->bh, 3 * c.max_boxes); ALLOC(s->bcos, c.max_boxes);
  ALLOC(s->bsin, c.max_boxes); ALLOC(s->btop, c.max_boxes);
  ALLOC(s->fh, c.max_footholds); ALLOC(s->cand, c.max_footholds); ALLOC(s->plan_cand, c.max_footholds);
  ALLOC(s->kib, 5 + 2 * kc); ALLOC(s->kdb, nkdb);
  ALLOC(s->arg, CFM_FN_SZ_ARG); ALLOC(s->res, CFM_FN_SZ_RES); ALLOC(s->iw, CFM_FN_SZ_IW); ALLOC(s->w, CFM_FN_SZ_W);
  cfm_values *vv[2] = {&s->vals, &s->trial};
  for (int i = 0; i < 2; ++i) {
    ALLOC(vv[i]->r, CFM_N_RES); ALLOC(vv[i]->c, CFM_N_CON); ALLOC(vv[i]->lo, CFM_N_CON);
    ALLOC(vv[i]->hi, CFM_N_CON); ALLOC(vv[i]->R, CFM_NNZ_R); ALLOC(vv[i]->C, CFM_NNZ_C);
  }
  ALLOC(s->z, CFM_N_VAR); ALLOC(s->zt, CFM_N_VAR); ALLOC(s->zs, CFM_N_VAR); ALLOC(s->ys, CFM_N_CON); ALLOC(s->plan_z, CFM_N_VAR);
  ALLOC(s->d, CFM_N_STEP); ALLOC(s->bd, CFM_N_STEP); ALLOC(s->g, CFM_N_STEP);
  ALLOC(s->Px, CFM_NNZ_P); ALLOC(s->Ax, CFM_NNZ_C); ALLOC(s->l, CFM_N_CON); ALLOC(s->u, CFM_N_CON);
  ALLOC(s->duals, CFM_N_CON); ALLOC(s->y_prev, CFM_N_CON);
  ALLOC(s->pcol, CFM_NNZ_P); ALLOC(s->acol, CFM_NNZ_C); ALLOC(s->pdiag, CFM_N_STEP);
  ALLOC(s->Pu, CFM_NNZ_P); ALLOC(s->Au, CFM_NNZ_C); ALLOC(s->qu, CFM_N_STEP); ALLOC(s->dcol, CFM_N_STEP);
  ALLOC(s->Ps, CFM_NNZ_P); ALLOC(s->As, CFM_NNZ_C); ALLOC(s->qs, CFM_N_STEP);
  ALLOC(s->ls, CFM_N_CON); ALLOC(s->us, CFM_N_CON); ALLOC(s->xq, CFM_N_STEP); ALLOC(s->yq, CFM_N_CON);
  ALLOC(s->l0, CFM_N_CON); ALLOC(s->u0, CFM_N_CON); ALLOC(s->l2, CFM_N_CON); ALLOC(s->u2, CFM_N_CON);
  ALLOC(s->Ax2, CFM_NNZ_C);
  ALLOC(s->eq_kind, CFM_N_CON); ALLOC(s->released, CFM_N_CON); ALLOC(s->released_before, CFM_N_CON);
#undef ALLOC
  if (!ok) { cfm_free(s); report(error, message, message_size, CFM_ERR_ALLOC, "out of memory"); return NULL; }
  for (int j = 0; j < CFM_N_STEP; ++j)
    for (int k = cfm_P_indptr[j]; k < cfm_P_indptr[j + 1]; ++k) {
      s->pcol[k] = j;
      if (cfm_P_indices[k] == j) s->pdiag[s->n_pdiag++] = k;
    }
  for (int j = 0; j < CFM_N_STEP; ++j)
    for (int k = cfm_A_indptr[j]; k < cfm_A_indptr[j + 1]; ++k) s->acol[k] = j;
  s->vel[0] = CFM_VX;
  s->vel[1] = CFM_VY;
  cfm_membership_init(s);
  cfm_qp_cold_start(s);
  report(error, message, message_size, CFM_OK, "");
  snprintf(s->message, sizeof(s->message), "created");
  return s;
}

void cfm_reset(cfm_solver *s) { if (s) s->have_plan = 0; }

static int finite_all(const double *x, int n) {
  for (int i = 0; i < n; ++i) if (!isfinite(x[i])) return 0;
  return 1;
}

int cfm_set_terrain(cfm_solver *s, int n, const double *center, const double *half,
                    const double *cos_yaw, const double *sin_yaw) {
  if (!s) return CFM_ERR_ARGUMENT;
  if (!center || !half || !cos_yaw || !sin_yaw) return CFM_FAIL(s, CFM_ERR_ARGUMENT, "terrain: NULL array");
  if (n < 1 || n > s->max_boxes)
    return CFM_FAIL(s, CFM_ERR_SIZE, "terrain: %d boxes, expected 1..%d (cfm_config.max_boxes)", n, s->max_boxes);
  if (!finite_all(center, 3 * n) || !finite_all(half, 3 * n) || !finite_all(cos_yaw, n) || !finite_all(sin_yaw, n))
    return CFM_FAIL(s, CFM_ERR_NONFINITE, "terrain: non-finite box data");
  memcpy(s->bc, center, sizeof(double) * 3 * n);
  memcpy(s->bh, half, sizeof(double) * 3 * n);
  memcpy(s->bcos, cos_yaw, sizeof(double) * n);
  memcpy(s->bsin, sin_yaw, sizeof(double) * n);
  for (int b = 0; b < n; ++b) s->btop[b] = center[3 * b + 2] + half[3 * b + 2];
  s->nb = n;
  return CFM_OK;
}

int cfm_set_footholds(cfm_solver *s, int n, const int *rows, const double *normal,
                      const double *offset, const double *A, const double *c) {
  if (!s) return CFM_ERR_ARGUMENT;
  if (n < 0 || n > s->max_fh)
    return CFM_FAIL(s, CFM_ERR_SIZE, "footholds: %d, expected 0..%d (cfm_config.max_footholds)", n, s->max_fh);
  if (n > 0 && (!rows || !normal || !offset || !A || !c)) return CFM_FAIL(s, CFM_ERR_ARGUMENT, "footholds: NULL array");
  for (int i = 0; i < n; ++i)
    if (rows[i] < 0 || rows[i] > 100000) return CFM_FAIL(s, CFM_ERR_SIZE, "footholds: rows[%d] = %d", i, rows[i]);
  long r = 0;
  for (int i = 0; i < n; ++i) {
    cfm_foothold_prepare(&s->fh[i], normal + 3 * i, offset[i], rows[i], A + 3 * r, c + r);
    r += rows[i];
  }
  s->nf = n;
  return CFM_OK;
}

int cfm_set_command(cfm_solver *s, double vx, double vy) {
  if (!s) return CFM_ERR_ARGUMENT;
  if (!isfinite(vx) || !isfinite(vy)) return CFM_FAIL(s, CFM_ERR_NONFINITE, "command: non-finite velocity");
  s->vel[0] = vx;
  s->vel[1] = vy;
  return CFM_OK;
}

int cfm_set_state(cfm_solver *s, double t, const double *q, int nq, const double *v, int nv) {
  if (!s) return CFM_ERR_ARGUMENT;
  if (!q || !v) return CFM_FAIL(s, CFM_ERR_ARGUMENT, "state: NULL array");
  if (nq != CFM_NQ || nv != CFM_NV)
    return CFM_FAIL(s, CFM_ERR_SIZE, "state: expected q (%d,) and v (%d,), got (%d,), (%d,)", CFM_NQ, CFM_NV, nq, nv);
  s->t_in = t;
  memcpy(s->q_in, q, sizeof(s->q_in));
  memcpy(s->v_in, v, sizeof(s->v_in));
  s->have_state = 1;
  return CFM_OK;
}

int cfm_test_override_bounds(cfm_solver *s, int row, double lo, double hi) {
  if (!s) return CFM_ERR_ARGUMENT;
  if (row < 0) { s->n_over = 0; return CFM_OK; }
  if (row >= CFM_N_CON || s->n_over >= CFM_MAX_OVERRIDES) return CFM_FAIL(s, CFM_ERR_ARGUMENT, "override: row %d", row);
  s->over_row[s->n_over] = row; s->over_lo[s->n_over] = lo; s->over_hi[s->n_over] = hi; ++s->n_over;
  return CFM_OK;
}

/* CfMpfc._check_state: "" when fine */
static int check_state(cfm_solver *s, double t, const double *q, const double *v) {
  if (!finite_all(q, CFM_NQ) || !finite_all(v, CFM_NV))
    return CFM_FAIL(s, 1, "state contains NaN or inf");
  double n = sqrt(q[3] * q[3] + q[4] * q[4] + q[5] * q[5] + q[6] * q[6]);
  if (fabs(n - 1) > 1e-3) return CFM_FAIL(s, 1, "base quaternion is not unit norm");
  char num[40];
  if (!(isfinite(t) && t >= 0))
    return CFM_FAIL(s, 1, "walking time must be finite and >= 0, got %s", py_repr(t, num, sizeof(num)));
  int len = snprintf(s->message, sizeof(s->message), "measured joints outside their limits: "), bad = 0;
  for (int i = 0; i < 12; ++i)
    if (q[7 + i] < cfm_q_lower[i] - CFM_LIMIT_MARGIN || q[7 + i] > cfm_q_upper[i] + CFM_LIMIT_MARGIN) {
      if (len < (int)sizeof(s->message))
        len += snprintf(s->message + len, sizeof(s->message) - (size_t)len, "%s%s", bad ? ", " : "", cfm_joint_names[i]);
      ++bad;
    }
  return bad ? 1 : 0;
}

static double cpu0;                       /* thread CPU time at the start of the tick */

static int keep_plan(cfm_solver *s, int status, double t0) {
  s->info.status = status;
  s->info.used_previous_plan = s->have_plan;
  s->info.t_total_tick = cfm_now() - t0;
  s->info.t_cpu_tick = cfm_cpu_now() - cpu0;
  return status;
}

static int tick(cfm_solver *s, int iterations) {
  double t0 = cfm_now();
  cpu0 = cfm_cpu_now();
  cfm_info *info = &s->info;
  memset(info, 0, sizeof(*info));
  info->sqp_status = CFM_SQP_NOT_RUN;
  info->qp_status = CFM_QP_NONE;
  info->footsteps_inside = -1;
  info->cost = info->violation = NAN;
  info->membership_violation = info->violation_before = info->unconstrained_violation = NAN;
  s->message[0] = 0;
  if (!s->have_state) return -CFM_FAIL(s, CFM_ERR_ARGUMENT, "no state: call cfm_set_state first");
  if (!s->nb) return -CFM_FAIL(s, CFM_ERR_ARGUMENT, "no terrain: call cfm_set_terrain first");
  double q[CFM_NQ], v[CFM_NV], t = s->t_in;
  memcpy(q, s->q_in, sizeof(q));
  memcpy(v, s->v_in, sizeof(v));
  if (check_state(s, t, q, v)) return keep_plan(s, CFM_TICK_INVALID_STATE, t0);
  double nrm = sqrt(q[3] * q[3] + q[4] * q[4] + q[5] * q[5] + q[6] * q[6]);
  for (int i = 3; i < 7; ++i) q[i] /= nrm;
  cfm_phase ph = cfm_gait_phase(t);
  double pts[12], stance_point[3];
  cfm_contact_positions(s, q, pts);
  for (int a = 0; a < 3; ++a) stance_point[a] = (pts[6 * ph.stance + a] + pts[6 * ph.stance + 3 + a]) / 2;
  int good = 0;
  for (int i = 0; i < s->nf; ++i) good += s->fh[i].ok;
  int dropped = s->nf - good;
  info->footholds_dropped = dropped;
  if (!good) {
    snprintf(s->message, sizeof(s->message), "no valid foothold (%d dropped: non-finite or > %d halfspaces)",
             dropped, CFM_SLOTS);
    return keep_plan(s, CFM_TICK_INVALID_FOOTHOLDS, t0);
  }
  cfm_footholds_near(s, stance_point);
  if (!s->nc) {
    char num[40];
    snprintf(s->message, sizeof(s->message), "no foothold within %s m of the stance foot",
             py_repr(CFM_FOOTHOLD_RADIUS, num, sizeof(num)));
    return keep_plan(s, CFM_TICK_NO_FOOTHOLD, t0);
  }
  char fmsg[64] = "";
  if (dropped) snprintf(fmsg, sizeof(fmsg), "dropped %d invalid footholds", dropped);
  cfm_projection_pack(s);
  cfm_restrict(s, NULL);
  double *guess = s->zs, *duals = NULL;
  int n_it = iterations > 0 ? iterations : CFM_ITERATIONS;
  if (!s->have_plan) {
    memset(guess, 0, sizeof(double) * CFM_N_VAR);
    for (int k = 0; k <= CFM_K; ++k) {
      memcpy(guess + k * CFM_NQ, q, sizeof(q));
      memcpy(guess + CFM_ZV + k * CFM_NV, v, sizeof(v));
    }
    if (cfm_update(s, t, q, v, guess)) return keep_plan(s, CFM_TICK_SOLVER_FAILED, t0);
    cfm_reference_guess(s, guess);
    if (cfm_update(s, t, q, v, guess)) return keep_plan(s, CFM_TICK_SOLVER_FAILED, t0);
    n_it = iterations > 0 ? iterations : CFM_FIRST_ITERATIONS;
  } else {
    cfm_shift(s, t, guess);
    if (cfm_update(s, t, q, v, guess)) return keep_plan(s, CFM_TICK_SOLVER_FAILED, t0);
    int passed = 0;
    while (passed <= CFM_K && s->plan_times[passed] < t + 1e-9) ++passed;
    passed -= 1;
    if (s->have_duals) {
      memcpy(s->ys, s->duals, sizeof(double) * CFM_N_CON);
      cfm_shift_duals(s, passed > 0 ? passed : 0, s->ys);
      duals = s->ys;
    }
  }
  if (n_it > CFM_MAX_SQP) n_it = CFM_MAX_SQP;
  double t1 = cfm_now();
  int st = cfm_sqp_solve(s, guess, n_it, duals);
  info->t_prepare = t1 - t0;
  info->footholds_used = s->nc;
  info->footholds_dropped = dropped;
  char smsg[400];
  snprintf(smsg, sizeof(smsg), "%.399s", s->message);
  int ok = st == CFM_SQP_CONVERGED || st == CFM_SQP_ITERATED;
  if (!ok && st != CFM_SQP_LINE_SEARCH_FAILED) {
    snprintf(s->message, sizeof(s->message), "SQP: %s%s%s", cfm_sqp_status_name(st), smsg[0] ? " " : "", smsg);
    return keep_plan(s, CFM_TICK_SOLVER_FAILED, t0);
  }
  memcpy(s->plan_z, s->z, sizeof(double) * CFM_N_VAR);
  memcpy(s->plan_times, s->times, sizeof(s->plan_times));
  memcpy(s->plan_contact, s->contact, sizeof(s->plan_contact));
  for (int g = 0; g < CFM_NG; ++g) s->plan_regions[g] = s->have_regions ? s->regions[g] : -1;
  s->plan_stance_foot = s->stance_foot;
  s->plan_step = s->step;
  memcpy(s->plan_cand, s->cand, sizeof(int) * (size_t)s->nc);
  s->plan_nc = s->nc;
  s->have_plan = 1;
  int inside = 1;                           /* CfMpfc._inside */
  for (int g = 0; g < CFM_NG && inside; ++g) {
    int i = s->plan_regions[g];
    if (i < 0 || cfm_foothold_violation(&s->fh[s->cand[i]], s->plan_z + CFM_ZP + 3 * (g + 1)) > CFM_INSIDE_TOL)
      inside = 0;
  }
  info->footsteps_inside = inside;
  info->status = ok ? CFM_TICK_OK : CFM_TICK_SOLVER_FAILED;
  info->used_previous_plan = 0;
  int len = snprintf(s->message, sizeof(s->message), "%s", cfm_sqp_status_name(st));
  if (fmsg[0] && len < (int)sizeof(s->message)) len += snprintf(s->message + len, sizeof(s->message) - (size_t)len, " %s", fmsg);
  if (!inside && len < (int)sizeof(s->message))
    snprintf(s->message + len, sizeof(s->message) - (size_t)len, " a footstep is outside its foothold");
  info->t_total_tick = cfm_now() - t0;
  info->t_cpu_tick = cfm_cpu_now() - cpu0;
  return info->status;
}

int cfm_rti_step(cfm_solver *s, int iterations) {
  if (!s) return -CFM_ERR_ARGUMENT;
  if (iterations < 0) return -CFM_FAIL(s, CFM_ERR_ARGUMENT, "iterations: expected >= 0, got %d", iterations);
  return tick(s, iterations);
}

int cfm_solve(cfm_solver *s, int max_iter) {
  if (!s) return -CFM_ERR_ARGUMENT;
  if (max_iter < 1) return -CFM_FAIL(s, CFM_ERR_ARGUMENT, "max_iter: expected >= 1, got %d", max_iter);
  return tick(s, max_iter);
}

int cfm_get_info(const cfm_solver *s, cfm_info *info) {
  if (!s || !info) return CFM_ERR_ARGUMENT;
  *info = s->info;
  return CFM_OK;
}

int cfm_get_plan(const cfm_solver *s, double *times, double *q, double *v, double *lambda_c,
                 double *lambda_h, double *u, double *footsteps, double *alip_c, double *alip,
                 int *regions, int *contact, int *stance_foot, int *step) {
  if (!s) return CFM_ERR_ARGUMENT;
  if (!s->have_plan) return CFM_ERR_NO_PLAN;
  const double *z = s->plan_z;
  if (times) memcpy(times, s->plan_times, sizeof(s->plan_times));
  if (q) memcpy(q, z, sizeof(double) * (CFM_K + 1) * CFM_NQ);
  if (v) memcpy(v, z + CFM_ZV, sizeof(double) * (CFM_K + 1) * CFM_NV);
  if (lambda_c) memcpy(lambda_c, z + CFM_ZLC, sizeof(double) * CFM_K * 12);
  if (lambda_h) memcpy(lambda_h, z + CFM_ZLH, sizeof(double) * CFM_K * 2);
  if (u) memcpy(u, z + CFM_ZU, sizeof(double) * CFM_NT * CFM_NU);
  if (footsteps) memcpy(footsteps, z + CFM_ZP, sizeof(double) * 3 * CFM_N);
  if (alip_c) memcpy(alip_c, z + CFM_ZXC, sizeof(double) * 4);
  if (alip) memcpy(alip, z + CFM_ZXA, sizeof(double) * 4 * CFM_S);
  if (regions) memcpy(regions, s->plan_regions, sizeof(s->plan_regions));
  if (contact) for (int i = 0; i < (CFM_K + 1) * 4; ++i) contact[i] = s->plan_contact[i];
  if (stance_foot) *stance_foot = s->plan_stance_foot;
  if (step) *step = s->plan_step;
  return CFM_OK;
}

int cfm_get_iterate(const cfm_solver *s, double *z, int n) {
  if (!s || !z) return CFM_ERR_ARGUMENT;
  if (n != CFM_N_VAR) return CFM_ERR_SIZE;
  if (!s->have_plan) return CFM_ERR_NO_PLAN;
  memcpy(z, s->plan_z, sizeof(double) * CFM_N_VAR);
  return CFM_OK;
}

int cfm_get_candidates(const cfm_solver *s, int *index, int capacity, int *count) {
  if (!s || !count) return CFM_ERR_ARGUMENT;
  *count = s->plan_nc;
  if (capacity < s->plan_nc || (!index && s->plan_nc)) return CFM_ERR_SIZE;
  if (s->plan_nc) memcpy(index, s->plan_cand, sizeof(int) * (size_t)s->plan_nc);
  return CFM_OK;
}
