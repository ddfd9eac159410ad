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
 * copy was not made from, takes QDLDL's own column-wise solves.
 * L's pattern is the same after every factorisation of a package's KKT system, so the
 * map from row-wise to column-wise positions is built once for a pattern and every later
 * factorisation, after checking that Lp and Li are still that pattern, only gathers its
 * values (a micro-benchmark: building the copy from scratch took about as long as two
 * solves; the example's tick, A/B: 3 % faster than with it). */
#include "qdldl.h"
#include "cfm_ldl.h"

static QDLDL_int row_p[CFM_LDL_N + 1], row_c[CFM_LDL_NNZ];   /* the row copy: rows, columns, */
static QDLDL_float row_x[CFM_LDL_NNZ];                        /* values */
static QDLDL_int row_src[CFM_LDL_NNZ];    /* row_x[d] = Lx[row_src[d]] */
static QDLDL_int map_p[CFM_LDL_N + 1], map_i[CFM_LDL_NNZ];    /* the pattern row_src is for */
static QDLDL_int map_n = -1;              /* its n; -1: none */
static const QDLDL_float *row_of = 0;     /* the Lx the copy was made from; 0: none */

static int same_pattern(QDLDL_int n, const QDLDL_int *Lp, const QDLDL_int *Li) {
  if (n != map_n) return 0;
  for (QDLDL_int i = 0; i <= n; ++i) if (Lp[i] != map_p[i]) return 0;
  for (QDLDL_int j = 0; j < Lp[n]; ++j) if (Li[j] != map_i[j]) return 0;
  return 1;
}

static void build_map(QDLDL_int n, const QDLDL_int *Lp, const QDLDL_int *Li) {
  for (QDLDL_int i = 0; i <= n; ++i) row_p[i] = 0;
  for (QDLDL_int j = 0; j < Lp[n]; ++j) row_p[Li[j] + 1]++;
  for (QDLDL_int i = 0; i < n; ++i) row_p[i + 1] += row_p[i];
  for (QDLDL_int c = 0; c < n; ++c)         /* columns in order: each row's columns ascend */
    for (QDLDL_int j = Lp[c]; j < Lp[c + 1]; ++j) {
      QDLDL_int d = row_p[Li[j]]++;
      row_c[d] = c;
      row_src[d] = j;
    }
  for (QDLDL_int i = n; i > 0; --i) row_p[i] = row_p[i - 1];
  row_p[0] = 0;
  for (QDLDL_int i = 0; i <= n; ++i) map_p[i] = Lp[i];
  for (QDLDL_int j = 0; j < Lp[n]; ++j) map_i[j] = Li[j];
  map_n = n;
}

void cfm_ldl_forget(void) { row_of = 0; }

void cfm_ldl_factored(QDLDL_int n, const QDLDL_int *Lp, const QDLDL_int *Li, const QDLDL_float *Lx) {
  row_of = 0;
  if (n < 0 || n > CFM_LDL_N || Lp[n] > CFM_LDL_NNZ) return;
  if (!same_pattern(n, Lp, Li)) build_map(n, Lp, Li);
  for (QDLDL_int d = 0; d < Lp[n]; ++d) row_x[d] = Lx[row_src[d]];
  row_of = Lx;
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

int cfm_ldl_has_copy(QDLDL_int n, const QDLDL_float *Lx) { return Lx && Lx == row_of && n == map_n; }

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
