/* The CF-MPFC NLP in C: one tick's numbers (WholeBodyNlp.update and CascadedNlp.update),
 * evaluation of residuals, constraints and their Jacobians through the generated
 * functions (evaluate), the manifold step (retract), and the warm start (reference_guess,
 * shift, shift_duals). Each function follows the Python method it names, operation for
 * operation where the order of floating-point operations is visible. */
#define _POSIX_C_SOURCE 200809L           /* clock_gettime */
#include <math.h>
#include <string.h>
#include <time.h>
#include "cfm_internal.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif
#define B(name, i) (cfm_blocks[4 * CFM_B_##name + (i)])      /* [row0, rows, nnz0, nnz] */

double cfm_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

double cfm_cpu_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int cfm_call(cfm_solver *s, int fn, const double **args, double **outs) {
  const cfm_fn_entry *f = &cfm_fn_table[fn];
  for (int i = 0; i < f->n_in; ++i) s->arg[i] = args[i];
  for (int i = 0; i < f->n_out; ++i) s->res[i] = outs[i];
  return f->eval(s->arg, s->res, s->iw, s->w, 0);
}

/* ---------------------------------------------------------------- gait (reference.py) */

cfm_phase cfm_gait_phase(double t) {
  cfm_phase ph;
  if (t < CFM_T_START) {
    ph.start = 0.0; ph.end = CFM_T_START; ph.left = ph.right = 1; ph.stance = -1; ph.index = 0;
    return ph;
  }
  double cycle = CFM_T_SS + CFM_T_DS;
  long n = (long)floor((t - CFM_T_START) / cycle + 1e-9);
  double t0 = CFM_T_START + n * cycle;
  int stance = n % 2 == 0 ? CFM_FIRST_STANCE : 1 - CFM_FIRST_STANCE;
  if (t < t0 + CFM_T_SS - 1e-9) {
    ph.start = t0; ph.end = t0 + CFM_T_SS; ph.left = stance == 0; ph.right = stance == 1;
    ph.stance = stance; ph.index = (int)(1 + 2 * n);
  } else {
    ph.start = t0 + CFM_T_SS; ph.end = t0 + cycle; ph.left = ph.right = 1;
    ph.stance = 1 - stance; ph.index = (int)(2 + 2 * n);
  }
  return ph;
}

static void knot_times(double t, double *times) {
  cfm_phase ph = cfm_gait_phase(t);
  double rem = ph.end - t;
  if (rem < 1e-6) { ph = cfm_gait_phase(ph.end + 1e-9); rem = ph.end - t; }
  double r = nearbyint(rem / CFM_DT);                 /* Python's round: half to even */
  int n0 = (int)(r < 1 ? 1 : r);
  if (n0 > CFM_K) n0 = CFM_K;
  for (int i = 0; i <= n0; ++i) times[i] = t + rem * i / n0;
  for (int i = 1; i <= CFM_K - n0; ++i) times[n0 + i] = times[n0] + CFM_DT * i;
}

static double swing_fraction(double t, int foot) {
  cfm_phase ph = cfm_gait_phase(t + 1e-9);
  int in_contact = foot == 0 ? ph.left : ph.right;
  return in_contact ? NAN : (t - ph.start) / (ph.end - ph.start);
}

/* ----------------------------------------------------------------- small numerics */

void cfm_contact_positions(cfm_solver *s, const double *q, double *pts) {
  const double *a[1] = {q};
  double *o[1] = {pts};
  cfm_call(s, CFM_FN_CONTACTS, a, o);
}

static void alip_Ad(double t, double *out) {          /* AlipModel.Ad */
  double w = CFM_ALIP_OMEGA, mg = CFM_ALIP_MG, c = cosh(w * t), sn = sinh(w * t);
  for (int i = 0; i < 16; ++i) out[i] = 0.0;
  for (int i = 0; i < 4; ++i) out[5 * i] = c;
  out[3] = sn * w / mg;
  out[6] = -sn * w / mg;
  out[9] = -sn * mg / w;
  out[12] = sn * mg / w;
}

static void matvec4(const double *M, const double *x, double *y) {
  for (int i = 0; i < 4; ++i)
    y[i] = M[4 * i] * x[0] + M[4 * i + 1] * x[1] + M[4 * i + 2] * x[2] + M[4 * i + 3] * x[3];
}

static void nominal_steps(cfm_solver *s, int foot, double *out) {   /* _nominal_steps */
  int sigma = foot == 0 ? -1 : 1;
  for (int n = 0; n < CFM_N - 1; ++n) {
    int stance = sigma * (n % 2 == 0 ? 1 : -1);
    out[3 * n] = s->vel[0] * CFM_T_S2S;
    out[3 * n + 1] = s->vel[1] * CFM_T_S2S + stance * CFM_STANCE_WIDTH;
    out[3 * n + 2] = 0.0;
  }
}

/* ------------------------------------------------------------------- per tick */

static void cost_update(cfm_solver *s) {              /* CostTerms._cost_update */
  const int K = CFM_K, nt = CFM_NT;
  double pts[12], feet[6], anchor[3], t_anchor;
  cfm_phase ph = cfm_gait_phase(s->t);
  int foot = ph.index == 0 ? -1 : ph.stance;
  t_anchor = ph.index == 0 ? CFM_T_START : s->t;
  cfm_contact_positions(s, s->q_init, pts);
  for (int f = 0; f < 2; ++f)
    for (int a = 0; a < 3; ++a) feet[3 * f + a] = (pts[6 * f + a] + pts[6 * f + 3 + a]) / 2;
  double half = CFM_STANCE_WIDTH / 2;
  if (foot < 0) {
    for (int a = 0; a < 3; ++a) anchor[a] = (feet[a] + feet[3 + a]) / 2;
  } else {
    for (int a = 0; a < 3; ++a) anchor[a] = feet[3 * foot + a];
    anchor[1] = anchor[1] + (foot == 0 ? -half : half);
    anchor[0] = anchor[0] + 0.0;
    anchor[2] = anchor[2] + 0.0;
  }
  double ground;
  cfm_height_under(s, anchor, 1, &ground);
  double base[(CFM_K + 1) * 3];
  for (int k = 0; k <= K; ++k) {
    double dt = s->times[k] - t_anchor;
    if (foot < 0 && dt < 0.0) dt = 0.0;
    base[3 * k] = anchor[0] + dt * s->vel[0];
    base[3 * k + 1] = anchor[1] + dt * s->vel[1];
    base[3 * k + 2] = ground + CFM_PELVIS_HEIGHT;
  }
  for (int k = 0; k <= K; ++k) {
    double *qr = s->qref + k * CFM_NQ, *vr = s->vref + k * CFM_NV;
    memcpy(qr, cfm_q_nominal, sizeof(double) * CFM_NQ);
    qr[0] = base[3 * k]; qr[1] = base[3 * k + 1]; qr[2] = base[3 * k + 2];
    qr[3] = qr[4] = qr[5] = 0.0; qr[6] = 1.0;
    for (int i = 0; i < CFM_NV; ++i) vr[i] = 0.0;
    int moving = foot < 0 ? s->times[k] > t_anchor : 1;
    vr[0] = moving ? s->vel[0] : 0.0;
    vr[1] = moving ? s->vel[1] : 0.0;
  }
  double wk[CFM_K + 1];
  wk[0] = s->h[0] / 2;
  for (int k = 1; k < K; ++k) wk[k] = (s->h[k - 1] + s->h[k]) / 2;
  wk[K] = s->h[K - 1] / 2;
  for (int k = 0; k <= K; ++k) {
    for (int i = 0; i < 3; ++i) {
      double v = 2 * wk[k] * cfm_w_quat[i];
      if (k == K) v += 2 * cfm_w_quat_T[i];
      s->wo[3 * k + i] = sqrt(v);
    }
    for (int i = 0; i < CFM_NQ; ++i) {
      double v = 2 * wk[k] * cfm_w_q[i];
      if (k == K) v += 2 * cfm_w_q_T[i];
      s->wq[CFM_NQ * k + i] = sqrt(v);
    }
    for (int i = 0; i < CFM_NV; ++i) {
      double v = 2 * wk[k] * cfm_w_v[i];
      if (k == K) v += 2 * cfm_w_v_T[i];
      s->wv[CFM_NV * k + i] = sqrt(v);
    }
  }
  /* NominalPose.stance_references on contact[:K] */
  double *lc = s->lin_ref, *lh = s->lin_ref + 12 * K, *uu = s->lin_ref + 14 * K;
  double *slc = s->lin_s, *slh = s->lin_s + 12 * K, *su = s->lin_s + 14 * K;
  for (int j = 0; j < K; ++j) {
    const unsigned char *c = s->contact + 4 * j;
    int fl = c[0], fr = c[2], count = fl + fr;
    double scale[2];
    scale[0] = count > 0 ? (fl * 2.0) / (count > 1 ? count : 1) : 0.0;
    scale[1] = count > 0 ? (fr * 2.0) / (count > 1 ? count : 1) : 0.0;
    for (int f = 0; f < 2; ++f) lh[2 * j + f] = cfm_lambda_h_nominal[f] * scale[f];
    for (int i = 0; i < 12; ++i) lc[12 * j + i] = cfm_lambda_c_nominal[i] * scale[i / 6];
    if (j < nt)
      for (int m = 0; m < CFM_NU; ++m) uu[CFM_NU * j + m] = cfm_u_nominal[m] * scale[cfm_motor_side[m]];
    for (int i = 0; i < 12; ++i) slc[12 * j + i] = sqrt(2 * s->h[j] * cfm_w_lam[2 + i]);
    for (int f = 0; f < 2; ++f) slh[2 * j + f] = sqrt(2 * s->h[j] * cfm_w_lam[f]);
    if (j < nt)
      for (int m = 0; m < CFM_NU; ++m) su[CFM_NU * j + m] = sqrt(2 * s->h[j] * cfm_w_u[m]);
  }
  /* swing clearance (8.16) and the touchdown target */
  double stride[2] = {s->vel[0] * (CFM_T_SS + CFM_T_DS) / 2, s->vel[1] * (CFM_T_SS + CFM_T_DS) / 2};
  for (int j = 0; j < K; ++j) {
    double alpha = pow(CFM_SWING_DECAY, j + 1), frac[2];
    for (int f = 0; f < 2; ++f) frac[f] = swing_fraction(s->times[j + 1], f);
    for (int i = 0; i < 4; ++i) {
      double fr = frac[i / 2];
      int swinging = !isnan(fr);
      double cl = fr < 0 ? 0 : (fr > 1 ? 1 : fr);
      s->phi_des[4 * j + i] = swinging ? CFM_SWING_HEIGHT * sin(M_PI * cl) : 0.0;
      s->s_swing[4 * j + i] = swinging ? sqrt(2 * wk[j + 1] * alpha * CFM_W_SWING) : 0.0;
    }
    /* ... and at the midpoints of intervals 1..K-1, weighted by the interval */
    if (j > 0) {
      double am = pow(CFM_SWING_DECAY, j + 0.5);
      for (int f = 0; f < 2; ++f) frac[f] = swing_fraction((s->times[j] + s->times[j + 1]) / 2, f);
      for (int i = 0; i < 4; ++i) {
        double fr = frac[i / 2];
        int swinging = !isnan(fr);
        double cl = fr < 0 ? 0 : (fr > 1 ? 1 : fr);
        s->phi_mid[4 * (j - 1) + i] = swinging ? CFM_SWING_HEIGHT * sin(M_PI * cl) : 0.0;
        s->s_mid[4 * (j - 1) + i] = swinging ? sqrt(2 * s->h[j] * am * CFM_W_SWING_MIDPOINT) : 0.0;
      }
    }
    for (int f = 0; f < 2; ++f) {
      int i = 2 * f;
      int td = s->contact[4 * (j + 1) + i] && !s->contact[4 * j + i];
      double side = f == 0 ? 1.0 : -1.0, sf = td ? sqrt(2 * CFM_W_FOOTHOLD) : 0.0;
      s->foot_target[4 * j + 2 * f] = base[3 * (j + 1)] + stride[0] + 0.0;
      s->foot_target[4 * j + 2 * f + 1] = base[3 * (j + 1) + 1] + stride[1] + side * half;
      s->s_foot[4 * j + 2 * f] = s->s_foot[4 * j + 2 * f + 1] = sf;
      s->s_sep[2 * j + f] = s->contact[4 * (j + 1) + i] ? 0.0 : sqrt(2 * wk[j + 1] * CFM_W_SEPARATION);
    }
  }
}

static void contact_bounds(cfm_solver *s, const double *guess) {   /* ContactRows._contact_bounds */
  const int K = CFM_K, r0 = B(C_KIN, 0);
  double *lo = s->wb_lo, *hi = s->wb_hi;
  for (int j = 0; j < K; ++j) {
    const unsigned char *c1 = s->contact + 4 * (j + 1), *c0 = s->contact + 4 * j;
    double *kl = lo + r0 + CFM_KIN_CON * j, *kh = hi + r0 + CFM_KIN_CON * j;
    for (int i = 0; i < CFM_KIN_CON; ++i) { kl[i] = -INFINITY; kh[i] = INFINITY; }
    for (int f = 0; f < 2; ++f)
      for (int i = 0; i < 5; ++i) {
        kl[5 * f + i] = c1[2 * f] ? 0.0 : -INFINITY;
        kh[5 * f + i] = c1[2 * f] ? 0.0 : INFINITY;
      }
    kl[10] = kl[11] = kh[10] = kh[11] = 0.0;
    for (int i = 0; i < 4; ++i)
      if (c1[i] && !c0[i]) {                           /* touchdown: the surface under the guess */
        double pts[12], z;
        cfm_contact_positions(s, guess + (j + 1) * CFM_NQ, pts);
        cfm_height_under(s, pts + 3 * i, 1, &z);
        kl[12 + i] = kh[12 + i] = z;
      }
  }
  const int f0 = B(C_FRIC, 0);
  const double m = CFM_MU / sqrt(2.0);
  for (int p = 0; p < 4 * K; ++p) {
    for (int i = 0; i < 5; ++i) { lo[f0 + 5 * p + i] = -INFINITY; hi[f0 + 5 * p + i] = 0.0; }
    lo[f0 + 5 * p] = 0.0; hi[f0 + 5 * p] = INFINITY;
    double slope = s->contact[p] ? m : -1.0;     /* contact[:K].ravel(): p = 4 j + point */
    s->fric_slope[p] = slope;
    for (int i = 0; i < 9; ++i) s->fric_C[9 * p + i] = cfm_fric_vals[i];
    s->fric_C[9 * p + 2] = s->fric_C[9 * p + 4] = s->fric_C[9 * p + 6] = s->fric_C[9 * p + 8] = -slope;
  }
}

int cfm_update(cfm_solver *s, double t, const double *q0, const double *v0, const double *guess) {
  const int K = CFM_K;
  if (!(isfinite(t) && t >= 0)) return CFM_FAIL(s, -1, "t: CF-MPFC needs a walking time >= 0, got %g", t);
  /* WholeBodyNlp.update */
  s->t = t;
  memcpy(s->q_init, q0, sizeof(s->q_init));
  memcpy(s->v_init, v0, sizeof(s->v_init));
  knot_times(t, s->times);
  for (int k = 0; k < K; ++k) s->h[k] = s->times[k + 1] - s->times[k];
  for (int k = 0; k <= K; ++k) {
    cfm_phase ph = cfm_gait_phase(s->times[k] + 1e-9);
    s->contact[4 * k] = s->contact[4 * k + 1] = (unsigned char)ph.left;
    s->contact[4 * k + 2] = s->contact[4 * k + 3] = (unsigned char)ph.right;
  }
  cost_update(s);
  for (int r = 0; r < CFM_N_CON_WB; ++r) { s->wb_lo[r] = -INFINITY; s->wb_hi[r] = INFINITY; }
  const int zero_blocks[4] = {CFM_B_C_INIT, CFM_B_C_COLLOC, CFM_B_C_DYN_FULL, CFM_B_C_DYN_PASS};
  for (int b = 0; b < 4; ++b)
    for (int r = 0; r < cfm_blocks[4 * zero_blocks[b] + 1]; ++r)
      s->wb_lo[cfm_blocks[4 * zero_blocks[b]] + r] = s->wb_hi[cfm_blocks[4 * zero_blocks[b]] + r] = 0.0;
  for (int k = 0; k < K; ++k)
    for (int i = 0; i < 12; ++i) {
      s->wb_lo[B(C_JOINT, 0) + 12 * k + i] = cfm_q_lower[i];
      s->wb_hi[B(C_JOINT, 0) + 12 * k + i] = cfm_q_upper[i];
    }
  for (int k = 0; k < CFM_NT; ++k)
    for (int i = 0; i < CFM_NU; ++i) {
      s->wb_lo[B(C_TORQUE, 0) + CFM_NU * k + i] = -cfm_u_limit[i];
      s->wb_hi[B(C_TORQUE, 0) + CFM_NU * k + i] = cfm_u_limit[i];
    }
  contact_bounds(s, guess);
  /* CascadedNlp.update: touchdowns free the whole-body height rows they replace */
  int tdj[2 * CFM_K], tdf[2 * CFM_K], ntd = 0;
  for (int j = 0; j < K; ++j)
    for (int f = 0; f < 2; ++f)
      if (s->contact[4 * (j + 1) + 2 * f] && !s->contact[4 * j + 2 * f] && ntd < CFM_F) {
        tdj[ntd] = j; tdf[ntd] = f; ++ntd;
      }
  for (int e = 0; e < ntd; ++e)
    for (int i = 2 * tdf[e]; i < 2 * tdf[e] + 2; ++i) {
      int r = B(C_KIN, 0) + CFM_KIN_CON * tdj[e] + 12 + i;
      s->wb_lo[r] = -INFINITY; s->wb_hi[r] = INFINITY;
    }
  cfm_phase ph = cfm_gait_phase(t);
  s->stance_foot = ph.stance;
  s->step = ph.index / 2;
  double pts[12];
  cfm_contact_positions(s, q0, pts);
  for (int a = 0; a < 3; ++a)
    s->p0[a] = (pts[6 * s->stance_foot + a] + pts[6 * s->stance_foot + 3 + a]) / 2;
  ph = cfm_gait_phase(s->times[K] + 1e-9);
  s->t_rem = ph.end - s->times[K] + (ph.left && ph.right ? CFM_T_SS : 0.0);
  alip_Ad(s->t_rem, s->Ad_rem);
  nominal_steps(s, s->stance_foot, s->nominal_steps);
  double d0[4], d1[4];
  for (int i = 0; i < 4; ++i) d0[i] = cfm_alip_offset[2 * i] * s->vel[0] + cfm_alip_offset[2 * i + 1] * s->vel[1];
  matvec4(cfm_A_s2s, d0, d1);
  for (int k = 0; k < CFM_S; ++k) memcpy(s->alip_ref + 4 * k, (CFM_F + k) % 2 == 0 ? d0 : d1, 4 * sizeof(double));
  for (int r = 0; r < CFM_TD_ROWS * K; ++r) {
    s->td_lo[r] = -INFINITY; s->td_hi[r] = INFINITY; s->td_pC[r] = 0.0; s->td_n[r] = 0;
  }
  for (int e = 0; e < ntd; ++e) {
    int j = tdj[e], n = e + 1;
    if (n != cfm_td_step[j])
      return CFM_FAIL(s, -1, "touchdown of footstep %d at knot %d: the structure expects footstep %d there",
                      n, j + 1, cfm_td_step[j]);
    for (int i = 0; i < 4; ++i) {
      int r = CFM_TD_ROWS * j + 4 * tdf[e] + i;
      s->td_lo[r] = s->td_hi[r] = 0.0; s->td_n[r] = n; s->td_pC[r] = -1.0;
    }
  }
  return 0;
}

/* ---------------------------------------------------------------- evaluation */

int cfm_evaluate(cfm_solver *s, const double *z, cfm_values *out, int der) {
  const int K = CFM_K, nt = CFM_NT, nq = CFM_NQ, nv = CFM_NV;
  const double *Qz = z, *Vz = z + CFM_ZV, *LC = z + CFM_ZLC, *LH = z + CFM_ZLH, *U = z + CFM_ZU;
  double *r = out->r, *c = out->c, *R = out->R, *C = out->C;
  int e = 0;
#define CALL(id, ...) do { const double *a_[] = {__VA_ARGS__}; double *o_[2] = {ov, oj}; \
    e |= cfm_call(s, der ? CFM_FN_##id##_JAC : CFM_FN_##id##_VAL, a_, o_); } while (0)
  /* kin (knots 1..K): no-slip, rods, contact points */
  for (int j = 0; j < K; ++j) {
    double *ov = s->kin_val + CFM_KIN_ROWS * j, *oj = s->kin_jac + CFM_KIN_NNZ * j;
    CALL(KIN, Qz + (j + 1) * nq, Vz + (j + 1) * nv);
  }
  /* costs (CostTerms._cost_evaluate) */
  for (int k = 0; k <= K; ++k) {
    double *ov = r + B(R_COST, 0) + CFM_COST_ROWS * k, *oj = R + B(R_COST, 2) + CFM_COST_NNZ * k;
    CALL(COST, Qz + k * nq, Vz + k * nv, s->qref + k * nq, s->vref + k * nv, s->wo + 3 * k,
         s->wq + k * nq, s->wv + k * nv);
  }
  for (int i = 0; i < CFM_NLIN; ++i) r[B(R_LIN, 0) + i] = s->lin_s[i] * (LC[i] - s->lin_ref[i]);
  double pos[12 * CFM_K];
  for (int j = 0; j < K; ++j)
    for (int i = 0; i < 12; ++i) pos[12 * j + i] = s->kin_val[CFM_KIN_ROWS * j + CFM_POS0 + i];
  cfm_distance(s, pos, 4 * K, s->phi, s->grad);
  for (int p = 0; p < 4 * K; ++p) {
    double psi = s->phi_des[p] - s->phi[p];
    s->sw[p] = s->s_swing[p] * (psi > 0 ? 1.0 : 0.0);
    r[B(R_SWING, 0) + p] = s->sw[p] * psi;
  }
  /* midpoints of intervals 1..K-1: (p_k + p_k+1)/2 + h_k/8 (J_k v_k - J_k+1 v_k+1); kin index j = knot j + 1;
   * nothing to compute while they weigh nothing (then the rows have no Jacobian entries either) */
  if (CFM_W_SWING_MIDPOINT > 0) {
    double midp[12 * CFM_K], phi_m[4 * CFM_K];
    for (int j = 1; j < K; ++j)
      for (int i = 0; i < 12; ++i)
        midp[12 * (j - 1) + i] = (pos[12 * (j - 1) + i] + pos[12 * j + i]) / 2 + s->h[j] / 8 *
            (s->kin_val[CFM_KIN_ROWS * (j - 1) + CFM_VEL0 + i] - s->kin_val[CFM_KIN_ROWS * j + CFM_VEL0 + i]);
    cfm_distance(s, midp, 4 * (K - 1), phi_m, s->grad_m);
    for (int p = 0; p < 4 * (K - 1); ++p) {
      double psi = s->phi_mid[p] - phi_m[p];
      s->sm[p] = s->s_mid[p] * (psi > 0 ? 1.0 : 0.0);
      r[B(R_SWING_MID, 0) + p] = s->sm[p] * psi;
    }
  } else
    for (int p = 0; p < 4 * (K - 1); ++p) r[B(R_SWING_MID, 0) + p] = 0.0;
  for (int j = 0; j < K; ++j)
    for (int f = 0; f < 2; ++f)
      for (int a = 0; a < 2; ++a) {
        int i = 4 * j + 2 * f + a;
        double mid = (pos[12 * j + 6 * f + a] + pos[12 * j + 6 * f + 3 + a]) / 2;
        r[B(R_FOOT, 0) + i] = s->s_foot[i] * (mid - s->foot_target[i]);
      }
  for (int j = 0; j < K; ++j) {   /* lateral separation on a swinging foot's y row */
    const double *pj = pos + 12 * j;
    double hinge = CFM_MIN_SEPARATION - ((pj[1] + pj[4]) - (pj[7] + pj[10])) / 2;
    for (int f = 0; f < 2; ++f) {
      s->sep[2 * j + f] = hinge > 0 ? s->s_sep[2 * j + f] : 0.0;
      if (s->s_sep[2 * j + f] > 0) r[B(R_FOOT, 0) + 4 * j + 2 * f + 1] = s->sep[2 * j + f] * hinge;
    }
  }
  if (der) {
    for (int i = 0; i < CFM_NLIN; ++i) R[B(R_LIN, 2) + i] = s->lin_s[i];
    memset(s->Jp, 0, sizeof(s->Jp));
    for (int i = 0; i < CFM_KIN_POS_SRC_LEN; ++i) s->Jp[cfm_kin_pos_dst[i]] = s->kin_jac[cfm_kin_pos_src[i]];
    for (int i = 0; i < B(R_SWING, 3); ++i) {
      int idx = cfm_swing_gather[i], p = idx / nv, col = idx % nv;
      const double *J = s->Jp + 3 * nv * p, *gr = s->grad + 3 * p;
      R[B(R_SWING, 2) + i] = -(s->sw[p] * (gr[0] * J[col] + gr[1] * J[nv + col] + gr[2] * J[2 * nv + col]));
    }
    if (CFM_W_SWING_MIDPOINT > 0) {
      memset(s->Jv, 0, sizeof(s->Jv));
      for (int i = 0; i < CFM_KIN_VEL_SRC_LEN; ++i) s->Jv[cfm_kin_vel_dst[i]] = s->kin_jac[cfm_kin_vel_src[i]];
    }
    for (int i = 0; i < B(R_SWING_MID, 3); ++i) {   /* -sm grad'(J_p/2 +- h/8 J_v) at both knots */
      int idx = cfm_mid_gather[i], p = idx / (4 * nv), e = (idx / (2 * nv)) % 2;  /* p = 4 (j - 1) + point */
      int col = idx % (2 * nv), at = p + 4 * e;                                  /* e: 0 start, 1 end knot */
      const double *Jv = s->Jv + 6 * nv * at, *Jq = s->Jp + 3 * nv * at, *gr = s->grad_m + 3 * p;
      double h8 = (e ? -1.0 : 1.0) * s->h[p / 4 + 1] / 8, acc = 0.0;
      for (int a = 0; a < 3; ++a)
        acc += gr[a] * ((col < nv ? Jq[a * nv + col] / 2 : 0.0) + h8 * Jv[a * 2 * nv + col]);
      R[B(R_SWING_MID, 2) + i] = -s->sm[p] * acc;
    }
    for (int i = 0; i < B(R_FOOT, 3); ++i) {
      int idx = cfm_foot_gather[i], row = idx / nv, col = idx % nv;   /* row = 4 j + 2 f + a */
      int j = row / 4, f = (row % 4) / 2, a = row % 2;
      const double *J0 = s->Jp + nv * (3 * (4 * j + 2 * f) + a), *J1 = s->Jp + nv * (3 * (4 * j + 2 * f + 1) + a);
      if (a == 1 && s->s_sep[2 * j + f] > 0) {   /* -(J_left,y - J_right,y) */
        const double *L0 = s->Jp + nv * (3 * (4 * j) + 1), *L1 = s->Jp + nv * (3 * (4 * j + 1) + 1);
        const double *R0 = s->Jp + nv * (3 * (4 * j + 2) + 1), *R1 = s->Jp + nv * (3 * (4 * j + 3) + 1);
        R[B(R_FOOT, 2) + i] = -s->sep[2 * j + f] * ((L0[col] + L1[col]) - (R0[col] + R1[col])) / 2;
      } else
        R[B(R_FOOT, 2) + i] = s->s_foot[row] * ((J0[col] + J1[col]) / 2);
    }
  }
  /* dynamics (DynamicsRows._dynamics_evaluate) */
  {
    double dval[18], djac[36];
    const double *a_[2] = {s->q_init, Qz};
    double *o_[2] = {dval, djac};
    e |= cfm_call(s, CFM_FN_DIFFERENCE, a_, o_);
    for (int i = 0; i < nv; ++i) {
      c[B(C_INIT, 0) + i] = dval[i];
      c[B(C_INIT, 0) + nv + i] = Vz[i] - s->v_init[i];
    }
    if (der) {
      for (int i = 0; i < 6; ++i)
        for (int k = 0; k < 6; ++k) C[B(C_INIT, 2) + 6 * i + k] = djac[i + 6 * k];
      for (int i = 36; i < B(C_INIT, 3); ++i) C[B(C_INIT, 2) + i] = 1.0;
    }
  }
  for (int j = 0; j < K; ++j) {
    double *ov = c + B(C_COLLOC, 0) + CFM_COLLOC_ROWS * j, *oj = C + B(C_COLLOC, 2) + CFM_COLLOC_NNZ * j;
    CALL(COLLOC, Qz + j * nq, Qz + (j + 1) * nq, Vz + j * nv, Vz + (j + 1) * nv, s->h + j);
  }
  for (int j = 0; j < nt; ++j) {
    double *ov = c + B(C_DYN_FULL, 0) + CFM_DYN_FULL_ROWS * j, *oj = C + B(C_DYN_FULL, 2) + CFM_DYN_FULL_NNZ * j;
    CALL(DYN_FULL, Qz + j * nq, Vz + j * nv, Vz + (j + 1) * nv, LC + 12 * j, LH + 2 * j, U + CFM_NU * j, s->h + j);
  }
#if CFM_HAS_DYN_PASS
  for (int j = nt; j < K; ++j) {
    double *ov = c + B(C_DYN_PASS, 0) + CFM_DYN_PASS_ROWS * (j - nt);
    double *oj = C + B(C_DYN_PASS, 2) + CFM_DYN_PASS_NNZ * (j - nt);
    CALL(DYN_PASS, Qz + j * nq, Vz + j * nv, Vz + (j + 1) * nv, LC + 12 * j, LH + 2 * j, s->h + j);
  }
#endif
  for (int k = 1; k <= K; ++k)
    for (int i = 0; i < 12; ++i) c[B(C_JOINT, 0) + 12 * (k - 1) + i] = Qz[k * nq + 7 + i];
  for (int i = 0; i < nt * CFM_NU; ++i) c[B(C_TORQUE, 0) + i] = U[i];
  if (der) {
    for (int i = 0; i < B(C_JOINT, 3); ++i) C[B(C_JOINT, 2) + i] = 1.0;
    for (int i = 0; i < B(C_TORQUE, 3); ++i) C[B(C_TORQUE, 2) + i] = 1.0;
  }
  /* contact rows (ContactRows._contact_evaluate) */
  for (int i = 0; i < B(C_KIN, 1); ++i) c[B(C_KIN, 0) + i] = s->kin_val[cfm_kin_val_rows[i]];
  for (int p = 0; p < 4 * K; ++p) {
    const double *f = LC + 3 * p;
    double fz = s->fric_slope[p] * f[2], *cf = c + B(C_FRIC, 0) + 5 * p;
    cf[0] = f[2]; cf[1] = f[0] - fz; cf[2] = -f[0] - fz; cf[3] = f[1] - fz; cf[4] = -f[1] - fz;
  }
  if (der) {
    for (int i = 0; i < B(C_KIN, 3); ++i) C[B(C_KIN, 2) + i] = s->kin_jac[cfm_kin_con_src[i]];
    memcpy(C + B(C_FRIC, 2), s->fric_C, sizeof(double) * B(C_FRIC, 3));
  }
  memcpy(out->lo, s->wb_lo, sizeof(double) * CFM_N_CON_WB);
  memcpy(out->hi, s->wb_hi, sizeof(double) * CFM_N_CON_WB);
  /* cascaded part (CascadedNlp.evaluate) */
  const double *P = z + CFM_ZP, *xc = z + CFM_ZXC, *xa = z + CFM_ZXA;
  for (int k = 0; k < CFM_S; ++k) {
    const double *Rk = cfm_alip_R + 16 * k;
    double dx[4];
    for (int i = 0; i < 4; ++i) dx[i] = xa[4 * k + i] - s->alip_ref[4 * k + i];
    matvec4(Rk, dx, r + cfm_r_alip[4 * k]);
    if (der) memcpy(R + cfm_r_alip[4 * k + 2], Rk, 16 * sizeof(double));
  }
  for (int n = 0; n < CFM_N - 1; ++n) {
    double *rr = r + cfm_r_step[4 * n];
    for (int a = 0; a < 2; ++a)
      rr[a] = cfm_step_w[a] * (P[3 * (n + 1) + a] - P[3 * n + a] - s->nominal_steps[3 * n + a]);
    if (der) {
      double *RR = R + cfm_r_step[4 * n + 2];
      RR[0] = -cfm_step_w[0]; RR[1] = cfm_step_w[0]; RR[2] = -cfm_step_w[1]; RR[3] = cfm_step_w[1];
    }
  }
  for (int a = 0; a < 3; ++a) {
    c[B(C_STANCE, 0) + a] = P[a];
    out->lo[B(C_STANCE, 0) + a] = out->hi[B(C_STANCE, 0) + a] = s->p0[a];
    if (der) C[B(C_STANCE, 2) + a] = 1.0;
  }
  for (int j = 0; j < K; ++j) {
    double *ov = s->td_val + CFM_TD_ROWS * j, *oj = s->td_jac + CFM_TD_NNZ * j;
    CALL(TD, Qz + (j + 1) * nq);
  }
  for (int i = 0; i < CFM_TD_ROWS * K; ++i) {
    int n = s->td_n[i] > 1 ? s->td_n[i] : 1, row = B(C_TD, 0) + i;
    double pval = P[3 * n + cfm_td_axis[i % CFM_TD_ROWS]];
    c[row] = s->td_n[i] > 0 ? s->td_val[i] - pval : 0.0;
    out->lo[row] = s->td_lo[i]; out->hi[row] = s->td_hi[i];
  }
  {
    double *ov = s->st_val, *oj = s->st_jac;
    CALL(STITCH, Qz + K * nq, Vz + K * nv, P + 3 * CFM_F);
  }
  double tmp[4];
  for (int i = 0; i < 4; ++i) c[B(C_STITCH, 0) + i] = s->st_val[i] - xc[i];
  matvec4(s->Ad_rem, xc, tmp);
  for (int i = 0; i < 4; ++i) c[B(C_ALIP0, 0) + i] = xa[i] - tmp[i];
  for (int k = 0; k < CFM_N_S2S; ++k) {
    double ax[4], dp[3];
    matvec4(cfm_A_s2s, xa + 4 * k, ax);
    for (int a = 0; a < 3; ++a) dp[a] = P[3 * (CFM_F + k + 1) + a] - P[3 * (CFM_F + k) + a];
    for (int i = 0; i < 4; ++i) {
      double bp = cfm_B_s2s[3 * i] * dp[0] + cfm_B_s2s[3 * i + 1] * dp[1] + cfm_B_s2s[3 * i + 2] * dp[2];
      c[cfm_c_s2s[4 * k] + i] = xa[4 * (k + 1) + i] - ax[i] - bp;
    }
  }
  for (int i = 0; i < 4; ++i) {
    out->lo[B(C_STITCH, 0) + i] = out->hi[B(C_STITCH, 0) + i] = 0.0;
    out->lo[B(C_ALIP0, 0) + i] = out->hi[B(C_ALIP0, 0) + i] = 0.0;
  }
  for (int k = 0; k < CFM_N_S2S; ++k)
    for (int i = 0; i < 4; ++i) out->lo[cfm_c_s2s[4 * k] + i] = out->hi[cfm_c_s2s[4 * k] + i] = 0.0;
  for (int rr = 0; rr < CFM_N_MEMBER; ++rr) {
    const double *row = s->mC + 3 * rr, *p = P + 3 * (1 + rr / CFM_M_ROWS);
    c[B(C_MEMBER, 0) + rr] = row[0] * p[0] + row[1] * p[1] + row[2] * p[2];
    out->lo[B(C_MEMBER, 0) + rr] = s->mlo[rr];
    out->hi[B(C_MEMBER, 0) + rr] = s->mhi[rr];
  }
  for (int i = 0; i < s->n_over; ++i) { out->lo[s->over_row[i]] = s->over_lo[i]; out->hi[s->over_row[i]] = s->over_hi[i]; }
  if (!der) return e;
  int a0 = B(C_TD, 2);
  for (int j = 0; j < K; ++j)
    for (int q = 0; q < CFM_TD_NNZ; ++q)
      C[a0 + CFM_TD_NNZ * j + q] = s->td_n[CFM_TD_ROWS * j + cfm_td_pattern_rows[q]] > 0 ? s->td_jac[CFM_TD_NNZ * j + q] : 0.0;
  memcpy(C + a0 + CFM_TD_FAM_NNZ, s->td_pC, sizeof(double) * CFM_TD_ROWS * K);
  int b0 = B(C_STITCH, 2);
  memcpy(C + b0, s->st_jac, sizeof(double) * CFM_ST_NNZ);
  for (int i = 0; i < 4; ++i) C[b0 + CFM_ST_NNZ + i] = -1.0;
  int c0 = B(C_ALIP0, 2);
  for (int i = 0; i < 4; ++i) C[c0 + i] = 1.0;
  for (int i = 0; i < 16; ++i) C[c0 + 4 + i] = -s->Ad_rem[i];
  for (int k = 0; k < CFM_N_S2S; ++k) {
    double *CC = C + cfm_c_s2s[4 * k + 2];
    for (int i = 0; i < 4; ++i) CC[i] = 1.0;
    for (int i = 0; i < 16; ++i) CC[4 + i] = -cfm_A_s2s[i];
    for (int i = 0; i < 12; ++i) { CC[20 + i] = -cfm_B_s2s[i]; CC[32 + i] = cfm_B_s2s[i]; }
  }
  memcpy(C + B(C_MEMBER, 2), s->mC, sizeof(double) * 3 * CFM_N_MEMBER);
#undef CALL
  return e;
}

/* WholeBodyNlp.retract + CascadedNlp.retract: integrate q knot-wise, add the rest */
void cfm_retract(cfm_solver *s, const double *z, const double *dz, double *out) {
  for (int k = 0; k <= CFM_K; ++k) {
    const double *a[2] = {z + k * CFM_NQ, dz + k * CFM_NV};
    double *o[1] = {out + k * CFM_NQ};
    cfm_call(s, CFM_FN_INTEGRATE, a, o);
  }
  for (int i = 0; i < CFM_N_VAR - CFM_ZV; ++i) out[CFM_ZV + i] = z[CFM_ZV + i] + dz[CFM_DV + i];
}

/* ----------------------------------------------------------------- warm starts */

static void complete(cfm_solver *s, double *z, const double *P) {     /* CascadedNlp.complete */
  const double *q = z + CFM_K * CFM_NQ, *v = z + CFM_ZV + CFM_K * CFM_NV;
  memcpy(z + CFM_ZP, P, sizeof(double) * 3 * CFM_N);
  double xc[4];
  const double *a[3] = {q, v, P + 3 * CFM_F};
  double *o[1] = {xc};
  cfm_call(s, CFM_FN_STITCH_VAL, a, o);
  memcpy(z + CFM_ZXC, xc, sizeof(xc));
  double x[4], ax[4];
  matvec4(s->Ad_rem, xc, x);
  for (int k = 0; k < CFM_S; ++k) {
    memcpy(z + CFM_ZXA + 4 * k, x, sizeof(x));
    if (k + 1 < CFM_S) {
      double dp[3];
      for (int i = 0; i < 3; ++i) dp[i] = P[3 * (CFM_F + k + 1) + i] - P[3 * (CFM_F + k) + i];
      matvec4(cfm_A_s2s, x, ax);
      for (int i = 0; i < 4; ++i)
        x[i] = ax[i] + (cfm_B_s2s[3 * i] * dp[0] + cfm_B_s2s[3 * i + 1] * dp[1] + cfm_B_s2s[3 * i + 2] * dp[2]);
    }
  }
}

void cfm_reference_guess(cfm_solver *s, double *z) {  /* CascadedNlp.reference_guess */
  memset(z, 0, sizeof(double) * CFM_N_VAR);
  memcpy(z, s->qref, sizeof(s->qref));
  memcpy(z, s->q_init, sizeof(s->q_init));
  memcpy(z + CFM_ZV, s->vref, sizeof(s->vref));
  memcpy(z + CFM_ZV, s->v_init, sizeof(s->v_init));
  memcpy(z + CFM_ZLC, s->lin_ref, sizeof(s->lin_ref));
  double P[3 * CFM_N];
  memcpy(P, s->p0, sizeof(s->p0));
  for (int n = 0; n < CFM_N - 1; ++n)
    for (int a = 0; a < 3; ++a) P[3 * (n + 1) + a] = P[3 * n + a] + s->nominal_steps[3 * n + a];
  complete(s, z, P);
}

static int search_right(const double *a, int n, double x) {   /* np.searchsorted(side="right") */
  int k = 0;
  while (k < n && a[k] <= x) ++k;
  return k;
}

/* CascadedNlp.shift of the plan in force to walking time t (WholeBodyNlp.shift inside) */
void cfm_shift(cfm_solver *s, double t, double *z) {
  const int K = CFM_K, nq = CFM_NQ, nv = CFM_NV;
  const double *old = s->plan_times, *pz = s->plan_z;
  double times[CFM_K + 1];
  knot_times(t, times);
  memset(z, 0, sizeof(double) * CFM_N_VAR);
  for (int k = 0; k <= K; ++k) {
    int i = search_right(old, K + 1, times[k]) - 1;
    i = i < 0 ? 0 : (i > K - 1 ? K - 1 : i);
    double a = (times[k] - old[i]) / (old[i + 1] - old[i]);
    a = a < 0.0 ? 0.0 : (a > 1.0 ? 1.0 : a);
    /* pinocchio.interpolate: integrate(q0, a * difference(q0, q1)) */
    double dq[18], djac[36];
    const double *ad[2] = {pz + i * nq, pz + (i + 1) * nq};
    double *od[2] = {dq, djac};
    cfm_call(s, CFM_FN_DIFFERENCE, ad, od);
    for (int j = 0; j < nv; ++j) dq[j] = a * dq[j];
    const double *ai[2] = {pz + i * nq, dq};
    double *oi[1] = {z + k * nq};
    cfm_call(s, CFM_FN_INTEGRATE, ai, oi);
    const double *v0 = pz + CFM_ZV + i * nv, *v1 = v0 + nv;
    for (int j = 0; j < nv; ++j) z[CFM_ZV + k * nv + j] = (1 - a) * v0[j] + a * v1[j];
  }
  for (int k = 0; k < K; ++k) {
    int i = search_right(old, K + 1, times[k] + 1e-9) - 1;
    i = i < 0 ? 0 : (i > K - 1 ? K - 1 : i);
    memcpy(z + CFM_ZLC + 12 * k, pz + CFM_ZLC + 12 * i, 12 * sizeof(double));
    memcpy(z + CFM_ZLH + 2 * k, pz + CFM_ZLH + 2 * i, 2 * sizeof(double));
    if (k < CFM_NT) {
      int iu = i < CFM_NT - 1 ? i : CFM_NT - 1;
      memcpy(z + CFM_ZU + CFM_NU * k, pz + CFM_ZU + CFM_NU * iu, CFM_NU * sizeof(double));
    }
  }
  cfm_phase ph = cfm_gait_phase(t);
  int foot = ph.stance, step = ph.index / 2;
  int kk = step - s->plan_step;
  kk = kk < 0 ? 0 : (kk > CFM_N - 1 ? CFM_N - 1 : kk);
  double P[3 * CFM_N];
  memcpy(P, pz + CFM_ZP, sizeof(P));
  if (kk) {
    double nom[3 * (CFM_N - 1)];
    nominal_steps(s, foot, nom);
    for (int n = 0; n < CFM_N - kk; ++n)
      for (int a = 0; a < 3; ++a) P[3 * n + a] = P[3 * (n + kk) + a];
    for (int n = CFM_N - kk; n < CFM_N; ++n)
      for (int a = 0; a < 3; ++a) P[3 * n + a] = P[3 * (n - 1) + a] + nom[3 * (n - 1) + a];
  }
  complete(s, z, P);
}

/* CascadedNlp.shift_duals: whole-body rows moved on by `knots` knots, the rest zero */
void cfm_shift_duals(cfm_solver *s, int knots, double *y) {
  double *tmp = s->l;                     /* scratch */
  for (int it = 0; it < knots; ++it) {
    for (int r = 0; r < CFM_N_CON_WB; ++r) tmp[r] = cfm_dual_src[r] >= 0 ? y[cfm_dual_src[r]] : 0.0;
    memcpy(y, tmp, sizeof(double) * CFM_N_CON_WB);
  }
  for (int r = CFM_N_CON_WB; r < CFM_N_CON; ++r) y[r] = 0.0;
}
