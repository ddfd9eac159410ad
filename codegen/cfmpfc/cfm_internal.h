/* Internal state of the CF-MPFC C solver (see cfm_solver.h). Sizes and index maps come
 * from the generated cfm_data.h; each field names the Python attribute it mirrors. */
#ifndef CFM_INTERNAL_H
#define CFM_INTERNAL_H

#include <stddef.h>
#include <stdio.h>
#include "cfm_solver.h"
#include "cfm_data.h"

#define CFM_INF 1e30                      /* cfmpfc.sqp.qp.INF: what OSQP calls infinity */
#define CFM_NG (CFM_N - 1)                /* footstep groups with a membership */
#define CFM_NLIN (CFM_K * 14 + CFM_NT * CFM_NU)
#define CFM_ZV ((CFM_K + 1) * CFM_NQ)     /* iterate offsets */
#define CFM_ZLC (CFM_ZV + (CFM_K + 1) * CFM_NV)
#define CFM_ZLH (CFM_ZLC + CFM_K * 12)
#define CFM_ZU (CFM_ZLH + CFM_K * 2)
#define CFM_ZP CFM_N_VAR_WB
#define CFM_ZXC (CFM_ZP + 3 * CFM_N)
#define CFM_ZXA (CFM_ZXC + 4)
#define CFM_DV ((CFM_K + 1) * CFM_NV)    /* step offsets */
#define CFM_DP CFM_N_STEP_WB
#define CFM_MAX_SQP 256
#define CFM_MAX_OVERRIDES 8

typedef struct {                          /* cfmpfc.terrain.ConvexFoothold, normalised */
  int ok, rows, nverts, is_box;
  double n[3], b, z0, g[2];
  double A[3 * CFM_SLOTS], c[CFM_SLOTS];        /* unit rows */
  double r2[2 * CFM_SLOTS], rhs2[CFM_SLOTS];    /* rows folded onto the plane, unit (_stacked) */
  double A2[2 * CFM_SLOTS], c2[CFM_SLOTS];      /* folded, not renormalised (_A2, _c2) */
  double vert[2 * CFM_SLOTS];                   /* counter-clockwise polygon (_verts2) */
  double lo[3], hi[3];                          /* the box of _box_of when is_box */
} cfm_foothold;

typedef struct { double *r, *c, *lo, *hi, *R, *C; } cfm_values;    /* NlpValues */

struct cfm_solver {
  char message[512];
  cfm_info info;
  /* inputs */
  int max_fh, max_boxes, have_state, nb, nf;
  double t_in, q_in[CFM_NQ], v_in[CFM_NV], vel[2];
  double *bc, *bh, *bcos, *bsin, *btop;
  cfm_foothold *fh;
  int nc, *cand, *plan_cand, plan_nc;      /* candidates (input indices), of the plan too */
  int *kib; double *kdb;                   /* projection kernel buffers (footstep_projection.c) */
  /* tick numbers (WholeBodyNlp.update, CascadedNlp.update) */
  double t, q_init[CFM_NQ], v_init[CFM_NV], times[CFM_K + 1], h[CFM_K];
  unsigned char contact[(CFM_K + 1) * 4];
  double qref[(CFM_K + 1) * CFM_NQ], vref[(CFM_K + 1) * CFM_NV];
  double wo[(CFM_K + 1) * 3], wq[(CFM_K + 1) * CFM_NQ], wv[(CFM_K + 1) * CFM_NV];
  double lin_ref[CFM_NLIN], lin_s[CFM_NLIN];
  double phi_des[4 * CFM_K], s_swing[4 * CFM_K], foot_target[4 * CFM_K], s_foot[4 * CFM_K];
  double s_sep[2 * CFM_K], sep[2 * CFM_K];  /* lateral separation weight, active weight */
  double phi_mid[4 * CFM_K], s_mid[4 * CFM_K];  /* clearance between knots: target, weight */
  double fric_slope[4 * CFM_K], fric_C[9 * 4 * CFM_K];
  double wb_lo[CFM_N_CON_WB], wb_hi[CFM_N_CON_WB];
  int stance_foot, step;
  double p0[3], t_rem, Ad_rem[16], nominal_steps[3 * (CFM_N - 1)], alip_ref[4 * CFM_S + 4];
  double td_lo[CFM_TD_ROWS * CFM_K], td_hi[CFM_TD_ROWS * CFM_K], td_pC[CFM_TD_ROWS * CFM_K];
  int td_n[CFM_TD_ROWS * CFM_K];
  /* membership rows (cascaded_membership.FootholdRestriction) */
  double mC[3 * CFM_N_MEMBER], mlo[CFM_N_MEMBER], mhi[CFM_N_MEMBER], elo[CFM_N_MEMBER], ehi[CFM_N_MEMBER];
  double mC_open[3 * CFM_N_MEMBER], mlo_open[CFM_N_MEMBER], mhi_open[CFM_N_MEMBER];
  int regions[CFM_NG], have_regions;
  /* function outputs */
  double kin_val[CFM_K * CFM_KIN_ROWS], kin_jac[CFM_K * CFM_KIN_NNZ];
  double td_val[CFM_K * CFM_TD_ROWS], td_jac[CFM_K * CFM_TD_NNZ], st_val[4], st_jac[CFM_ST_NNZ];
  double phi[4 * CFM_K], grad[12 * CFM_K], sw[4 * CFM_K], Jp[CFM_K * 12 * CFM_NV];
  double grad_m[12 * CFM_K], sm[4 * CFM_K], Jv[CFM_K * 24 * CFM_NV];  /* between knots */
  const double **arg; double **res; long long *iw; double *w;
  /* SQP (cfmpfc.sqp.sqp.SqpSolver) */
  cfm_values vals, trial;
  double *z, *zt, *zs, *ys, *d, *bd, *g, *Px, *Ax, *l, *u, *duals, *y_prev;
  int have_duals, have_y_prev, nfilt;
  double filt_theta[CFM_MAX_SQP], filt_cost[CFM_MAX_SQP];
  /* QP (cfmpfc.sqp.sparse_qp.FixedPatternQp) */
  int qp_ready, n_pdiag, *pcol, *acol, *pdiag;
  double *Pu, *Au, *qu, *dcol, *Ps, *As, *qs, *ls, *us, *xq, *yq, *l0, *u0, *l2, *u2, *Ax2;
  unsigned char *eq_kind, *released, *released_before;
  /* algorithm 3 (cfmpfc.sqp.admm_sqp.AdmmSqpSolver) */
  double zg[3 * CFM_NG], X[3 * CFM_NG], pts[3 * CFM_NG];
  double c_now[CFM_N_MEMBER], c_slot[CFM_N_MEMBER], vrow[CFM_N_MEMBER], rnorm[CFM_N_MEMBER];
  double t_proj;
  /* plan in force (CascadedPlan) */
  int have_plan, plan_regions[CFM_NG], plan_stance_foot, plan_step;
  double *plan_z, plan_times[CFM_K + 1];
  unsigned char plan_contact[(CFM_K + 1) * 4];
  /* tests */
  int n_over, over_row[CFM_MAX_OVERRIDES];
  double over_lo[CFM_MAX_OVERRIDES], over_hi[CFM_MAX_OVERRIDES];
};

/* cfm_footholds.c */
int cfm_foothold_prepare(cfm_foothold *f, const double *n, double b, int rows, const double *A,
                         const double *c);
void cfm_footholds_near(cfm_solver *s, const double *point);
void cfm_projection_pack(cfm_solver *s);
int cfm_project(cfm_solver *s, const double *points, double *out, int *idx);
void cfm_restrict(cfm_solver *s, const int *regions);
void cfm_membership_init(cfm_solver *s);
void cfm_qp_cold_start(cfm_solver *s);
double cfm_foothold_violation(const cfm_foothold *f, const double *p);
int cfm_foothold_project(const cfm_foothold *f, const double *WtW, const double *q, double *out);
void cfm_height_under(const cfm_solver *s, const double *p, int n, double *out);
void cfm_distance(const cfm_solver *s, const double *p, int n, double *phi, double *grad);

/* cfm_problem.c */
typedef struct { double start, end; int left, right, stance, index; } cfm_phase;
cfm_phase cfm_gait_phase(double t);
int cfm_update(cfm_solver *s, double t, const double *q0, const double *v0, const double *guess);
int cfm_evaluate(cfm_solver *s, const double *z, cfm_values *out, int derivatives);
void cfm_retract(cfm_solver *s, const double *z, const double *dz, double *out);
void cfm_contact_positions(cfm_solver *s, const double *q, double *pts);
void cfm_reference_guess(cfm_solver *s, double *z);
void cfm_shift(cfm_solver *s, double t, double *z);
void cfm_shift_duals(cfm_solver *s, int knots, double *y);
double cfm_now(void);
double cfm_cpu_now(void);
int cfm_call(cfm_solver *s, int fn, const double **args, double **outs);

/* cfm_sqp.c */
int cfm_sqp_solve(cfm_solver *s, const double *z0, int max_iter, const double *duals);
int cfm_qp_alloc_check(cfm_solver *s);

#define CFM_FAIL(s, code, ...) (snprintf((s)->message, sizeof((s)->message), __VA_ARGS__), (code))

#endif
