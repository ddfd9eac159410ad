"""The invariant EKF's propagation and correction as one small hand-written C kernel.

``InvariantEKF`` (numpy) is the reference; this is the same arithmetic in C, compiled once
through the codegen cache (``cfmpfc.sqp.codegen.build_c_library``), because at a 27-state
filter numpy's per-call overhead (some 60 small calls a cycle) costs far more than the
arithmetic. The C side exploits the transition's sparsity (``Phi = I`` plus the gravity and
bias blocks) in ``Phi M Phi^T``, skips the inactive contact slots (zero, and they stay so),
and solves the correction by Cholesky (``S = L L^T``, ``W = L^-1 H P``: the gain term is
``W^T L^-1 z`` and ``P -= W^T W`` over the columns ``H P`` touches). Without a compiler
the filter runs on numpy and says so (:func:`kernel_backend`). Tests check both agree;
``estimator_kernel`` calls these two functions from its compiled cycle.

Buffers (row-major doubles): ``x = [R (9), v, p, d_1..d_K, b_g, b_a]``, ``P`` (n x n),
``prm = [gyro_density^2, accel_density^2, gyro_walk^2, accel_walk^2, contact_density^2,
g_x, g_y, g_z]``; ``active`` is one int per contact slot.
"""
from __future__ import annotations

import ctypes

C_SOURCE = r"""
#include <math.h>
#include <string.h>

#define MAXK 8
#define MAXN (15 + 3 * MAXK)
#define MAXM (3 * MAXK)

static void coefficients(double t2, double c[4])
{
    if (t2 < 0.01) {               /* Taylor series below 0.1 rad (closed forms cancel) */
        double t4 = t2 * t2, t6 = t4 * t2;
        c[0] = 1.0 - t2 / 6.0 + t4 / 120.0 - t6 / 5040.0;
        c[1] = 0.5 - t2 / 24.0 + t4 / 720.0 - t6 / 40320.0;
        c[2] = 1.0 / 6.0 - t2 / 120.0 + t4 / 5040.0 - t6 / 362880.0;
        c[3] = 1.0 / 24.0 - t2 / 720.0 + t4 / 40320.0 - t6 / 3628800.0;
    } else {
        double t = sqrt(t2), s = sin(t), co = cos(t);
        c[0] = s / t;
        c[1] = (1.0 - co) / t2;
        c[2] = (t - s) / (t * t2);
        c[3] = (t2 + 2.0 * co - 2.0) / (2.0 * t2 * t2);
    }
}

/* Gamma_0, Gamma_1, Gamma_2 of phi (3x3 row-major). */
static void gammas(const double *phi, double *G0, double *G1, double *G2)
{
    double x = phi[0], y = phi[1], z = phi[2], t2 = x * x + y * y + z * z, c[4];
    coefficients(t2, c);
    double W[9] = {0.0, -z, y, z, 0.0, -x, -y, x, 0.0};
    double W2[9] = {x * x - t2, x * y, x * z, x * y, y * y - t2, y * z, x * z, y * z, z * z - t2};
    for (int i = 0; i < 9; i++) {
        double I = (i % 4 == 0) ? 1.0 : 0.0;
        G0[i] = I + c[0] * W[i] + c[1] * W2[i];
        G1[i] = I + c[1] * W[i] + c[2] * W2[i];
        G2[i] = 0.5 * I + c[2] * W[i] + c[3] * W2[i];
    }
}

static void mm3(const double *A, const double *B, double *C)
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
}

static void mv3(const double *A, const double *v, double *out)
{
    for (int i = 0; i < 3; i++)
        out[i] = A[3 * i] * v[0] + A[3 * i + 1] * v[1] + A[3 * i + 2] * v[2];
}

static void skew(const double *v, double *S)
{
    S[0] = 0.0;   S[1] = -v[2]; S[2] = v[1];
    S[3] = v[2];  S[4] = 0.0;   S[5] = -v[0];
    S[6] = -v[1]; S[7] = v[0];  S[8] = 0.0;
}

/* block (3x3) of Phi at (r0, c0) = a * A + b * B (B may be NULL) */
static void put(double *Phi, int n, int r0, int c0, double a, const double *A, double b,
                const double *B)
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            Phi[(r0 + i) * n + c0 + j] = a * A[3 * i + j] + (B ? b * B[3 * i + j] : 0.0);
}

int cfmpfc_inekf_propagate(int K, double *x, double *P, const int *active, const double *gyro,
                           const double *accel, double dt, double gscale, double ascale,
                           const double *prm)
{
    if (K < 1 || K > MAXK) return -1;
    const int n = 15 + 3 * K, nb = 9 + 3 * K, ig = nb, ia = nb + 3;
    double *R = x, *v = x + 9, *p = x + 12, *d = x + 15, *bg = x + nb + 6, *ba = x + nb + 9;
    double w[3], a[3], phi[3], G0[9], G1[9], G2[9], t[3], u[3];
    for (int i = 0; i < 3; i++) {
        w[i] = gyro[i] - bg[i];
        a[i] = accel[i] - ba[i];
        phi[i] = w[i] * dt;
    }
    gammas(phi, G0, G1, G2);
    const double *g = prm + 5, dt2 = dt * dt;
    double R1[9], v1[3], p1[3], RG1[9], RG2[9];
    mm3(R, G0, R1);
    mm3(R, G1, RG1);
    mm3(R, G2, RG2);
    mv3(G2, a, t);
    mv3(R, t, u);
    for (int i = 0; i < 3; i++) p1[i] = p[i] + v[i] * dt + u[i] * dt2 + 0.5 * dt2 * g[i];
    mv3(G1, a, t);
    mv3(R, t, u);
    for (int i = 0; i < 3; i++) v1[i] = v[i] + u[i] * dt + dt * g[i];

    /* transition */
    static double Phi[MAXN * MAXN], M[MAXN * MAXN], T[MAXN * MAXN];
    memset(Phi, 0, sizeof(double) * n * n);
    for (int i = 0; i < n; i++) Phi[i * n + i] = 1.0;
    double Gx[9], S[9], S1[9], vR[9], pR[9], A1[9], A2[9], A3[9];
    skew(g, Gx);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            Phi[(3 + i) * n + j] = Gx[3 * i + j] * dt;
            Phi[(6 + i) * n + j] = 0.5 * dt2 * Gx[3 * i + j];
        }
    for (int i = 0; i < 3; i++) Phi[(6 + i) * n + 3 + i] = dt;
    put(Phi, n, 0, ig, -dt, RG1, 0.0, NULL);
    skew(v, S); mm3(S, R, vR);
    skew(v1, S); mm3(S, R1, S1);
    mm3(Gx, RG2, A1);
    for (int i = 0; i < 9; i++) A2[i] = -0.5 * dt * (vR[i] + S1[i]) - dt2 * A1[i];
    put(Phi, n, 3, ig, 1.0, A2, 0.0, NULL);
    skew(p, S); mm3(S, R, pR);
    skew(p1, S); mm3(S, R1, S1);
    mm3(Gx, R, A1);
    for (int i = 0; i < 9; i++)
        A3[i] = -0.5 * dt * (pR[i] + S1[i]) - 0.5 * dt2 * vR[i] - dt2 * dt / 6.0 * A1[i];
    put(Phi, n, 6, ig, 1.0, A3, 0.0, NULL);
    for (int c = 0; c < K; c++) {
        skew(d + 3 * c, S);
        mm3(S, RG1, A1);
        put(Phi, n, 9 + 3 * c, ig, -dt, A1, 0.0, NULL);
    }
    put(Phi, n, 3, ia, -dt, RG1, 0.0, NULL);
    put(Phi, n, 6, ia, -dt2, RG2, 0.0, NULL);

    /* M = P + Q dt and P = Phi M Phi^T on the states in use (R, v, p, active contacts,
     * biases): an inactive slot (d = 0, zero rows and columns) has an identity row in Phi
     * and no noise, so it stays zero and is skipped. Compact m x m arrays. */
    int idx[MAXN], m = 0;
    for (int i = 0; i < 9; i++) idx[m++] = i;
    for (int c = 0; c < K; c++)
        if (active[c])
            for (int i = 0; i < 3; i++) idx[m++] = 9 + 3 * c + i;
    const int mb = m;                             /* the group part */
    for (int i = nb; i < n; i++) idx[m++] = i;
    for (int a = 0; a < m; a++)
        for (int b = 0; b < m; b++) M[a * m + b] = P[idx[a] * n + idx[b]];
    static double U[MAXN * 3];
    U[0] = U[4] = U[8] = 1.0;
    U[1] = U[2] = U[3] = U[5] = U[6] = U[7] = 0.0;
    skew(v, U + 9);
    skew(p, U + 18);
    for (int c = 0; c < K; c++) skew(d + 3 * c, U + 27 + 9 * c);
    const double qg = gscale * prm[0] * dt;
    for (int a = 0; a < mb; a++) {
        const double *ua = U + 3 * idx[a];
        for (int b = 0; b < mb; b++) {
            const double *ub = U + 3 * idx[b];
            M[a * m + b] += qg * (ua[0] * ub[0] + ua[1] * ub[1] + ua[2] * ub[2]);
        }
    }
    for (int a = 0; a < m; a++) {
        const int i = idx[a];
        double q = 0.0;
        if (i >= 3 && i < 6) q = ascale * prm[1] * dt;
        else if (i >= 9 && i < nb) q = prm[4] * dt;
        else if (i >= ig && i < ia) q = prm[2] * dt;
        else if (i >= ia) q = prm[3] * dt;
        M[a * m + a] += q;
    }
    /* T = Phi M by rows (axpy over Phi's nonzeros), then the upper triangle of T Phi^T */
    static int nz[MAXN][MAXN], nnz[MAXN];
    static double val[MAXN][MAXN];
    for (int a = 0; a < m; a++) {
        nnz[a] = 0;
        for (int b = 0; b < m; b++) {
            double e = Phi[idx[a] * n + idx[b]];
            if (e != 0.0) {
                nz[a][nnz[a]] = b;
                val[a][nnz[a]++] = e;
            }
        }
    }
    for (int a = 0; a < m; a++) {
        double *Ta = T + a * m;
        for (int c = 0; c < m; c++) Ta[c] = 0.0;
        for (int q = 0; q < nnz[a]; q++) {
            const double e = val[a][q], *Mj = M + nz[a][q] * m;
            for (int c = 0; c < m; c++) Ta[c] += e * Mj[c];
        }
    }
    for (int a = 0; a < m; a++) {
        const double *Ta = T + a * m;
        for (int l = a; l < m; l++) {
            double s = 0.0;
            for (int q = 0; q < nnz[l]; q++) s += Ta[nz[l][q]] * val[l][q];
            P[idx[a] * n + idx[l]] = P[idx[l] * n + idx[a]] = s;
        }
    }
    memcpy(R, R1, sizeof(double) * 9);
    memcpy(v, v1, sizeof(double) * 3);
    memcpy(p, p1, sizeof(double) * 3);
    return 0;
}

/* Cholesky A = L L^T in place (lower triangle), m x m with leading dimension ld. */
static int cholesky(double *A, int m, int ld)
{
    for (int j = 0; j < m; j++) {
        double s = A[j * ld + j];
        for (int k = 0; k < j; k++) s -= A[j * ld + k] * A[j * ld + k];
        if (!(s > 0.0)) return -1;
        s = sqrt(s);
        A[j * ld + j] = s;
        for (int i = j + 1; i < m; i++) {
            double t = A[i * ld + j];
            for (int k = 0; k < j; k++) t -= A[i * ld + k] * A[j * ld + k];
            A[i * ld + j] = t / s;
        }
    }
    return 0;
}

/* Solve L L^T y = b in place (b of length m, stride 1). */
static void chol_solve(const double *L, int m, int ld, double *b)
{
    for (int i = 0; i < m; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++) s -= L[i * ld + k] * b[k];
        b[i] = s / L[i * ld + i];
    }
    for (int i = m - 1; i >= 0; i--) {
        double s = b[i];
        for (int k = i + 1; k < m; k++) s -= L[k * ld + i] * b[k];
        b[i] = s / L[i * ld + i];
    }
}

/* Leg-kinematics update; returns the number of contacts used, or -1 if S is not positive
 * definite (nothing changed). accepted[j], maha[j] per requested contact. */
int cfmpfc_inekf_correct(int K, double *x, double *P, int k, const int *contacts,
                         const double *ys, const double *N, double gate, int *accepted,
                         double *maha)
{
    if (K < 1 || K > MAXK || k < 0 || k > K) return -1;
    const int n = 15 + 3 * K, nb = 9 + 3 * K, m = 3 * k;
    double *R = x, *v = x + 9, *p = x + 12, *d = x + 15;
    static double z[MAXM], HP[MAXM * MAXN], S[MAXM * MAXM], B[9];
    static int keep[MAXM];
    for (int j = 0; j < k; j++) {
        double t[3];
        mv3(R, ys + 3 * j, t);
        for (int r = 0; r < 3; r++) z[3 * j + r] = t[r] - (d[3 * contacts[j] + r] - p[r]);
        for (int r = 0; r < 3; r++) {
            const double *Pd = P + (9 + 3 * contacts[j] + r) * n, *Pp = P + (6 + r) * n;
            for (int c = 0; c < n; c++) HP[(3 * j + r) * n + c] = Pd[c] - Pp[c];
        }
    }
    for (int a = 0; a < m; a++)
        for (int j = 0; j < k; j++)
            for (int r = 0; r < 3; r++)
                S[a * m + 3 * j + r] = HP[a * n + 9 + 3 * contacts[j] + r] - HP[a * n + 6 + r]
                                       + N[a * m + 3 * j + r];
    int mm = 0;
    for (int j = 0; j < k; j++) {
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++) B[3 * r + c] = S[(3 * j + r) * m + 3 * j + c];
        double y[3] = {z[3 * j], z[3 * j + 1], z[3 * j + 2]};
        if (cholesky(B, 3, 3) == 0) {
            chol_solve(B, 3, 3, y);
            maha[j] = z[3 * j] * y[0] + z[3 * j + 1] * y[1] + z[3 * j + 2] * y[2];
        } else {
            maha[j] = INFINITY;
        }
        accepted[j] = maha[j] <= gate;
        if (accepted[j])
            for (int r = 0; r < 3; r++) keep[mm++] = 3 * j + r;
    }
    if (mm == 0) return 0;
    /* compress to the accepted rows: S -> Sa (mm x mm), z -> za */
    static double Sa[MAXM * MAXM], za[MAXM];
    for (int a = 0; a < mm; a++) {
        za[a] = z[keep[a]];
        for (int b = 0; b < mm; b++) Sa[a * mm + b] = S[keep[a] * m + keep[b]];
    }
    if (cholesky(Sa, mm, mm) != 0) return -1;
    /* With S = L L^T: W = L^-1 HP and u = L^-1 z, so K z = W^T u and P -= W^T W. Only the
     * columns where HP is nonzero take part (the others' updates are zero). */
    static int cols[MAXN];
    int ms = 0;
    for (int c = 0; c < n; c++) {
        int used = 0;
        for (int a = 0; a < mm; a++) used |= HP[keep[a] * n + c] != 0.0;
        if (used) cols[ms++] = c;
    }
    static double W[MAXM * MAXN], u[MAXM];
    for (int a = 0; a < mm; a++) {                /* forward substitution, by rows */
        const double *h = HP + keep[a] * n;
        double *Wa = W + a * ms, ua = za[a];
        for (int b = 0; b < ms; b++) Wa[b] = h[cols[b]];
        for (int e = 0; e < a; e++) {
            const double l = Sa[a * mm + e], *We = W + e * ms;
            for (int b = 0; b < ms; b++) Wa[b] -= l * We[b];
            ua -= l * u[e];
        }
        const double diag = Sa[a * mm + a];
        for (int b = 0; b < ms; b++) Wa[b] /= diag;
        u[a] = ua / diag;
    }
    static double delta[MAXN];
    memset(delta, 0, sizeof(double) * n);
    for (int b = 0; b < ms; b++) {
        double s = 0.0;
        for (int a = 0; a < mm; a++) s += u[a] * W[a * ms + b];
        delta[cols[b]] = s;
    }
    for (int i = 0; i < ms; i++)                  /* P -= W^T W, symmetric */
        for (int l = i; l < ms; l++) {
            double s = 0.0;
            for (int a = 0; a < mm; a++) s += W[a * ms + i] * W[a * ms + l];
            const double val = P[cols[i] * n + cols[l]] - s;
            P[cols[i] * n + cols[l]] = P[cols[l] * n + cols[i]] = val;
        }
    /* X <- exp(delta) X, biases added */
    double G0[9], G1[9], G2[9], Rn[9], t1[3], t2[3];
    gammas(delta, G0, G1, G2);
    mm3(G0, R, Rn);
    memcpy(R, Rn, sizeof(double) * 9);
    for (int s = 0; s < 2 + K; s++) {
        double *y = x + 9 + 3 * s;
        mv3(G0, y, t1);
        mv3(G1, delta + 3 + 3 * s, t2);
        for (int r = 0; r < 3; r++) y[r] = t1[r] + t2[r];
    }
    for (int r = 0; r < 6; r++) x[nb + 6 + r] += delta[nb + r];
    return mm / 3;
}
"""

_LIB: dict = {}


def kernel():
    """(propagate, correct) C functions, or None when no compiler could build them."""
    if "fns" not in _LIB:
        from cfmpfc.sqp.codegen import build_c_library
        built = build_c_library({"inekf.c": C_SOURCE}, "inekf_kernel")
        fns = None
        if built.library is not None:
            vp, i, dbl = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
            prop = built.library.cfmpfc_inekf_propagate
            prop.restype, prop.argtypes = i, [i, vp, vp, vp, vp, vp, dbl, dbl, dbl, vp]
            corr = built.library.cfmpfc_inekf_correct
            corr.restype, corr.argtypes = i, [i, vp, vp, i, vp, vp, vp, dbl, vp, vp]
            fns = (prop, corr)
        _LIB["fns"], _LIB["why"] = fns, built.record.message
    return _LIB["fns"]


def kernel_backend() -> str:
    """``"c"`` when the compiled kernel is in use, else ``"numpy (<why>)"``."""
    return "c" if kernel() is not None else f"numpy ({_LIB.get('why') or 'no compiler'})"


__all__ = ["C_SOURCE", "kernel", "kernel_backend"]
