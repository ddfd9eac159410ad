/* Triangular solves with QDLDL's factor K = (L + I) D (L + I)', arranged for speed.
 *
 * Why: the two solves of every ADMM iteration were half of the C tick (perf: QDLDL_Lsolve
 * 22 %, QDLDL_Ltsolve 26 %). QDLDL's forward solve scatters into x column by column (each
 * column waits on the stores of the previous ones) and its backward solve sums one serial
 * add chain per column. Here, after each factorisation (qdldl.c, patched by the generator,
 * calls cfm_ldl_factored), a row-wise copy of L is made in static storage, so the forward
 * solve is a gathered dot product per row like the backward one, and every dot product is
 * summed in four independent partial sums. Same products, only the order of the sums
 * differs (the iterates still equal the Python driver's to 1e-8). The copy is sized for
 * this package's factor (cfm_ldl.h); a factor that does not fit, or a solve with an L the
 * copy was not made from, takes QDLDL's own column-wise solves. */
#include "qdldl.h"
#include "cfm_ldl.h"

static QDLDL_int row_p[CFM_LDL_N + 1], row_c[CFM_LDL_NNZ];
static QDLDL_float row_x[CFM_LDL_NNZ];
static const QDLDL_float *row_of = 0;      /* the Lx the copy was made from; 0: none */
static QDLDL_int row_n = -1;

void cfm_ldl_forget(void) { row_of = 0; }

void cfm_ldl_factored(QDLDL_int n, const QDLDL_int *Lp, const QDLDL_int *Li, const QDLDL_float *Lx) {
  row_of = 0;
  if (n < 0 || n > CFM_LDL_N || Lp[n] > CFM_LDL_NNZ) return;
  for (QDLDL_int i = 0; i <= n; ++i) row_p[i] = 0;
  for (QDLDL_int j = 0; j < Lp[n]; ++j) row_p[Li[j] + 1]++;
  for (QDLDL_int i = 0; i < n; ++i) row_p[i + 1] += row_p[i];
  for (QDLDL_int c = 0; c < n; ++c)         /* columns in order: each row's columns ascend */
    for (QDLDL_int j = Lp[c]; j < Lp[c + 1]; ++j) {
      QDLDL_int d = row_p[Li[j]]++;
      row_c[d] = c;
      row_x[d] = Lx[j];
    }
  for (QDLDL_int i = n; i > 0; --i) row_p[i] = row_p[i - 1];
  row_p[0] = 0;
  row_of = Lx;
  row_n = n;
}

/* sum_j a[j] x[idx[j]] over [b, e), in four partial sums. */
static inline QDLDL_float dot_gather(const QDLDL_float *a, const QDLDL_int *idx, const QDLDL_float *x,
                                     QDLDL_int b, QDLDL_int e) {
  QDLDL_float s0 = 0, s1 = 0, s2 = 0, s3 = 0;
  QDLDL_int j = b;
  for (; j + 3 < e; j += 4) {
    s0 += a[j] * x[idx[j]];
    s1 += a[j + 1] * x[idx[j + 1]];
    s2 += a[j + 2] * x[idx[j + 2]];
    s3 += a[j + 3] * x[idx[j + 3]];
  }
  for (; j < e; ++j) s0 += a[j] * x[idx[j]];
  return (s0 + s1) + (s2 + s3);
}

int cfm_ldl_has_copy(QDLDL_int n, const QDLDL_float *Lx) { return Lx == row_of && n == row_n; }

void cfm_ldl_solve(QDLDL_int n, const QDLDL_int *Lp, const QDLDL_int *Li, const QDLDL_float *Lx,
                   const QDLDL_float *Dinv, QDLDL_float *x) {
  if (!cfm_ldl_has_copy(n, Lx)) {
    QDLDL_Lsolve(n, Lp, Li, Lx, x);
    for (QDLDL_int i = 0; i < n; ++i) x[i] *= Dinv[i];
    QDLDL_Ltsolve(n, Lp, Li, Lx, x);
    return;
  }
  for (QDLDL_int i = 0; i < n; ++i) x[i] -= dot_gather(row_x, row_c, x, row_p[i], row_p[i + 1]);
  for (QDLDL_int i = 0; i < n; ++i) x[i] *= Dinv[i];
  for (QDLDL_int i = n - 1; i >= 0; --i) x[i] -= dot_gather(Lx, Li, x, Lp[i], Lp[i + 1]);
}
