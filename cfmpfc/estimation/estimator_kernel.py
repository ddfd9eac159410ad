"""The estimator's whole 2 kHz cycle as one compiled call.

``CassieStateEstimator`` with the numpy backend is the reference (Pinocchio kinematics,
the Python contact logic, ``InvariantEKF``); this is the same cycle in C, because on a
slow core the reference spends some 250 us a cycle in Python and numpy call overhead on
3-vectors, against a few tens of microseconds of arithmetic. One call does, in the
reference's order: the IMU dropout policy and propagation (``cfmpfc_inekf_propagate`` of
``inekf_kernel``), the toe/heel points and their joint Jacobians, contact detection
(force or spring load, hysteresis, persistence), the blade rule, removals, the gated
correction (``cfmpfc_inekf_correct``), the reject and stillness counters, augmentation,
the finiteness check with its snapshot, and the pelvis ``q``, ``v``. Python keeps the time
checks, input shapes, the filter reset and the ``StateEstimate``.

The leg kinematics are a CasADi function of the joint angles generated from
:class:`cfmpfc.models.symbolic.SymbolicModel` (Pinocchio's algorithms over SX, tested
against Pinocchio): the four points in pelvis axes with the pelvis at the origin and their
``LOCAL_WORLD_ALIGNED`` translational Jacobians over the joints (row-major, (4, 3, nj)).
Everything is compiled into one library through the codegen cache
(:func:`cfmpfc.sqp.codegen.build_c_library`); without a compiler :func:`kernel` returns
None and the estimator runs the reference.

``cfmpfc_estimator_cycle(b, mode, dt)`` takes one array ``b`` of the buffers' addresses
(``ip, dp, fprm, x, P, active, st, cnt, inp, out, good, flags``: the filter's ``x``, ``P``
and ``active`` as in ``inekf_kernel``, ``fprm`` its noise parameters there) and returns the
bits below, the number of contacts dropped from ``DROPS_SHIFT`` up. Buffers (doubles
unless said): ``ip`` (ints) ``[nj, reject_cycles, still_cycles,
blade_rule, spring_source, on_cycles, off_cycles, spring joint indices (4)]``; ``dp``
``[imu_position (3), encoder variance, kinematic variance, gate, contact_speed,
blade_tilt, max_dropout, dropout gyro scale, dropout accel scale, on, off, k_knee,
k_heel]``; ``st`` ``[last gyro (3), last accel (3), dropout time, rate used (3), joints
(nj), joint rates (nj)]``; ``cnt`` (ints) ``[rejects (4), still (4), detector flags (4),
detector counts (4)]``; ``inp`` ``[gyro, accel, joints, joint rates, forces (12)]``; ``out``
``[q (7 + nj), v (6 + nj), b_g, b_a, points (12), Jacobians (12 nj)]``; ``good`` the
snapshot of the filter mean; ``flags`` (bytes) the filter's and the detector's contact
flags. ``mode`` bits: 1 IMU sample of the right shape, 2 joint readings of the right
shape, 4 twelve force numbers.
"""
from __future__ import annotations

import ctypes
import hashlib

import numpy as np

from cfmpfc.estimation.inekf_kernel import C_SOURCE as INEKF_SOURCE

LEG_FUNCTION = "cfmpfc_leg_points"
# returned bits (the drop count sits above them, from DROPS_SHIFT)
IMU_DROPOUT, IMU_LOST, JOINTS_INVALID, CONTACT_INVALID = 1, 2, 4, 8
CONTACT_REJECTED, CONTACT_MOVING, NOT_FINITE = 16, 32, 64
DROPS_SHIFT = 8
_EVENTS = {"IMU_DROPOUT": IMU_DROPOUT, "IMU_LOST": IMU_LOST, "JOINTS_INVALID": JOINTS_INVALID,
           "CONTACT_INVALID": CONTACT_INVALID, "CONTACT_REJECTED": CONTACT_REJECTED,
           "CONTACT_MOVING": CONTACT_MOVING, "NOT_FINITE": NOT_FINITE,
           "DROPS_SHIFT": DROPS_SHIFT}                  # the C source's EV_* macros

CYCLE_SOURCE = r"""
#include <math.h>
#include <string.h>

int cfmpfc_inekf_propagate(int K, double *x, double *P, const int *active, const double *gyro,
                           const double *accel, double dt, double gscale, double ascale,
                           const double *prm);
int cfmpfc_inekf_correct(int K, double *x, double *P, int k, const int *contacts,
                         const double *ys, const double *N, double gate, int *accepted,
                         double *maha);
int LEG_FUNCTION(const double **arg, double **res, long long *iw, double *w, int mem);

#define K 4
#define N_ERR (15 + 3 * K)
#define N_X (21 + 3 * K)
#define XBG (15 + 3 * K)
#define MAXJ 64

static double leg_work[LEG_SZ_W + 1];

/* The four points (pelvis frame, pelvis at the origin) and their joint Jacobians. */
int cfmpfc_leg_points_eval(const double *qj, double *points, double *jac)
{
    const double *arg[LEG_SZ_ARG + 1] = {qj};
    double *res[LEG_SZ_RES + 1] = {points, jac};
    long long iw[LEG_SZ_IW + 1];
    return LEG_FUNCTION(arg, res, iw, leg_work, 0);
}

static void remove_contact(double *x, double *P, int *active, int i)
{
    const int s = 9 + 3 * i;
    for (int r = 0; r < 3; r++) {
        memset(P + (s + r) * N_ERR, 0, sizeof(double) * N_ERR);
        for (int c = 0; c < N_ERR; c++) P[c * N_ERR + s + r] = 0.0;
        x[15 + 3 * i + r] = 0.0;
    }
    active[i] = 0;
}

/* d_i = p + R y; rows and columns of d_i copy those of p; N on the diagonal block. */
static void augment_contact(double *x, double *P, int *active, int i, const double *y,
                            const double *Nw)
{
    const double *R = x, *p = x + 12;
    const int s = 9 + 3 * i;
    for (int r = 0; r < 3; r++)
        x[15 + 3 * i + r] = p[r] + (R[3 * r] * y[0] + R[3 * r + 1] * y[1] + R[3 * r + 2] * y[2]);
    for (int r = 0; r < 3; r++)
        memcpy(P + (s + r) * N_ERR, P + (6 + r) * N_ERR, sizeof(double) * N_ERR);
    for (int c = 0; c < N_ERR; c++)
        for (int r = 0; r < 3; r++) P[c * N_ERR + s + r] = P[c * N_ERR + 6 + r];
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            P[(s + r) * N_ERR + s + c] = P[(6 + r) * N_ERR + 6 + c] + Nw[3 * r + c];
    active[i] = 1;
}

/* rows a of R J (3 x nj each) for the listed points: RJ (3 k x nj) */
static void rotate_jacobians(const double *R, const double *J, int nj, const int *pts, int k,
                             double *RJ)
{
    for (int j = 0; j < k; j++)
        for (int r = 0; r < 3; r++) {
            const double *J0 = J + (3 * pts[j]) * nj;
            double *o = RJ + (3 * j + r) * nj;
            for (int c = 0; c < nj; c++)
                o[c] = R[3 * r] * J0[c] + R[3 * r + 1] * J0[nj + c]
                       + R[3 * r + 2] * J0[2 * nj + c];
        }
}

/* enc RJ RJ^T + kin I (m x m) */
static void kinematic_noise(const double *RJ, int m, int nj, double enc, double kin, double *N)
{
    for (int a = 0; a < m; a++)
        for (int b = 0; b < m; b++) {
            double s = 0.0;
            for (int c = 0; c < nj; c++) s += RJ[a * nj + c] * RJ[b * nj + c];
            N[a * m + b] = enc * s + (a == b ? kin : 0.0);
        }
}

static void quat_xyzw(const double *R, double *q)
{
    double tr = R[0] + R[4] + R[8];
    if (tr > 0) {
        double s = 2.0 * sqrt(tr + 1.0);
        q[0] = (R[7] - R[5]) / s;
        q[1] = (R[2] - R[6]) / s;
        q[2] = (R[3] - R[1]) / s;
        q[3] = s / 4.0;
    } else {
        int i = 0;
        if (R[4] > R[0]) i = 1;
        if (R[8] > R[4 * i]) i = 2;
        int j = (i + 1) % 3, k = (i + 2) % 3;
        double t = 1.0 + R[4 * i] - R[4 * j] - R[4 * k];
        double s = 2.0 * sqrt(t > 1e-300 ? t : 1e-300);
        q[i] = s / 4.0;
        q[j] = (R[3 * j + i] + R[3 * i + j]) / s;
        q[k] = (R[3 * k + i] + R[3 * i + k]) / s;
        q[3] = (R[3 * k + j] - R[3 * j + k]) / s;
    }
    double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (int a = 0; a < 4; a++) q[a] /= n;
    if (q[3] < 0)
        for (int a = 0; a < 4; a++) q[a] = -q[a];
}

/* Pelvis q, v (Pinocchio convention) from the filter mean, the rate used and the joints;
 * the biases; the filter's and the detector's contact flags as bytes. */
void cfmpfc_estimator_output(const int *ip, const double *dp, const double *x,
                             const double *st, const int *active, const int *cnt,
                             double *out, unsigned char *flags)
{
    const int nj = ip[0];
    const double *R = x, *v = x + 9, *p = x + 12, *bg = x + XBG, *r = dp;
    const double *gyro = st + 7, *qj = st + 10, *vj = st + 10 + nj;
    double *q = out, *vo = out + 7 + nj, w[3];
    for (int a = 0; a < 3; a++) w[a] = gyro[a] - bg[a];
    for (int a = 0; a < 3; a++)
        q[a] = p[a] - (R[3 * a] * r[0] + R[3 * a + 1] * r[1] + R[3 * a + 2] * r[2]);
    quat_xyzw(R, q + 3);
    memcpy(q + 7, qj, sizeof(double) * nj);
    const double wr[3] = {w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2],
                          w[0] * r[1] - w[1] * r[0]};
    for (int a = 0; a < 3; a++)
        vo[a] = (R[a] * v[0] + R[3 + a] * v[1] + R[6 + a] * v[2]) - wr[a];
    memcpy(vo + 3, w, sizeof(double) * 3);
    memcpy(vo + 6, vj, sizeof(double) * nj);
    memcpy(vo + 6 + nj, bg, sizeof(double) * 6);          /* b_g, b_a */
    for (int i = 0; i < 4; i++) {
        flags[i] = active[i] != 0;
        flags[4 + i] = cnt[8 + i] != 0;
    }
}

/* Debounced contact flags (ContactDetector.update); returns 0 when the load is not finite. */
static int detect(const int *ip, const double *dp, const double *qj, const double *forces,
                  int have_forces, int *flags, int *count)
{
    double load[4];
    if (ip[4]) {                                   /* spring load per leg */
        const int *sj = ip + 7;
        double kk = dp[13], kh = dp[14];
        double left = kk * fabs(qj[sj[0]]) + kh * fabs(qj[sj[1]]);
        double right = kk * fabs(qj[sj[2]]) + kh * fabs(qj[sj[3]]);
        load[0] = load[1] = left;
        load[2] = load[3] = right;
    } else if (have_forces) {
        for (int i = 0; i < 4; i++) load[i] = forces[3 * i + 2];
    } else {
        for (int i = 0; i < 4; i++) load[i] = NAN;
    }
    if (!isfinite(load[0] + load[1] + load[2] + load[3])) {
        for (int i = 0; i < 4; i++) count[i] = 0;
        return 0;
    }
    const double on = dp[11], off = dp[12];
    for (int i = 0; i < 4; i++) {
        if (flags[i] ? (load[i] < off) : (load[i] > on)) {
            count[i] += 1;
            if (count[i] >= (flags[i] ? ip[6] : ip[5])) {
                flags[i] = !flags[i];
                count[i] = 0;
            }
        } else {
            count[i] = 0;
        }
    }
    return 1;
}

/* One cycle; b = the buffers (ip, dp, fprm, x, P, active, st, cnt, inp, out, good, flags),
 * one pointer array so that a call converts three arguments, not twelve. */
int cfmpfc_estimator_cycle(void *const *b, int mode, double dt)
{
    const int *ip = b[0];
    const double *dp = b[1], *fprm = b[2], *inp = b[8];
    double *x = b[3], *P = b[4], *st = b[6], *out = b[9], *good = b[10];
    int *active = b[5], *cnt = b[7];
    const int nj = ip[0];
    if (nj < 1 || nj > MAXJ) return -1;
    const double *R = x, *v = x + 9, *bg = x + XBG, *ba = x + XBG + 3, *g = fprm + 5;
    double *last_gyro = st, *last_accel = st + 3, *gyro = st + 7;
    int bits = 0, drops = 0;

    /* IMU: propagate with the sample, else the dropout policy */
    const double *gi = inp, *ai = inp + 3;
    if ((mode & 1) && isfinite((gi[0] * gi[0] + gi[1] * gi[1] + gi[2] * gi[2])
                               + (ai[0] * ai[0] + ai[1] * ai[1] + ai[2] * ai[2]))) {
        memcpy(last_gyro, gi, sizeof(double) * 3);
        memcpy(last_accel, ai, sizeof(double) * 3);
        st[6] = 0.0;
        if (dt > 0)
            cfmpfc_inekf_propagate(K, x, P, active, last_gyro, last_accel, dt, 1.0, 1.0, fprm);
        memcpy(gyro, last_gyro, sizeof(double) * 3);
    } else {
        double accel[3];
        st[6] += dt;
        if (st[6] <= dp[8]) {
            bits |= EV_IMU_DROPOUT;
            memcpy(gyro, last_gyro, sizeof(double) * 3);
            memcpy(accel, last_accel, sizeof(double) * 3);
        } else {                                     /* still: no rate, no acceleration */
            bits |= EV_IMU_LOST;
            memcpy(gyro, bg, sizeof(double) * 3);
            for (int a = 0; a < 3; a++)
                accel[a] = ba[a] + (R[a] * -g[0] + R[3 + a] * -g[1] + R[6 + a] * -g[2]);
        }
        if (dt > 0) cfmpfc_inekf_propagate(K, x, P, active, gyro, accel, dt, dp[9], dp[10], fprm);
    }

    /* joints: kinematics, detection, contacts */
    const double *qj = inp + 6, *vj = inp + 6 + nj;
    double s2 = 0.0, v2 = 0.0;
    for (int c = 0; c < nj; c++) {
        s2 += qj[c] * qj[c];
        v2 += vj[c] * vj[c];
    }
    if (!((mode & 2) && isfinite(s2 + v2))) {
        bits |= EV_JOINTS_INVALID;
    } else {
        int *rejects = cnt, *still = cnt + 4, *flags = cnt + 8, *count = cnt + 12;
        double *y = out + 19 + 2 * nj, *J = y + 12;
        memcpy(st + 10, qj, sizeof(double) * nj);
        memcpy(st + 10 + nj, vj, sizeof(double) * nj);
        cfmpfc_leg_points_eval(qj, y, J);
        for (int k = 0; k < 4; k++)
            for (int a = 0; a < 3; a++) y[3 * k + a] -= dp[a];
        if (!detect(ip, dp, qj, inp + 6 + 2 * nj, mode & 4, flags, count))
            bits |= EV_CONTACT_INVALID;
        int on[4];
        memcpy(on, flags, sizeof(on));
        if (ip[3]) {                                   /* blade rule: the lower end */
            double z[4];
            for (int k = 0; k < 4; k++)
                z[k] = y[3 * k] * R[6] + y[3 * k + 1] * R[7] + y[3 * k + 2] * R[8];
            for (int toe = 0; toe < 4; toe += 2) {
                int heel = toe + 1;
                if (flags[toe] && flags[heel] && fabs(z[toe] - z[heel]) > dp[7])
                    on[z[heel] > z[toe] ? heel : toe] = 0;
            }
        }
        for (int i = 0; i < 4; i++)
            if (active[i] && !on[i]) {
                remove_contact(x, P, active, i);
                rejects[i] = 0;
            }
        int held[4], k = 0;
        for (int i = 0; i < 4; i++)
            if (active[i]) held[k++] = i;
        if (k) {
            static double RJ[12 * MAXJ], Nw[144], ys[12], maha[4];
            int accepted[4];
            rotate_jacobians(R, J, nj, held, k, RJ);
            kinematic_noise(RJ, 3 * k, nj, dp[3], dp[4], Nw);
            for (int j = 0; j < k; j++) memcpy(ys + 3 * j, y + 3 * held[j], sizeof(double) * 3);
            if (cfmpfc_inekf_correct(K, x, P, k, held, ys, Nw, dp[5], accepted, maha) < 0)
                for (int j = 0; j < k; j++) accepted[j] = 0;
            for (int j = 0; j < k; j++) {
                int i = held[j];
                if (accepted[j]) {
                    rejects[i] = 0;
                    continue;
                }
                bits |= EV_CONTACT_REJECTED;
                if (++rejects[i] >= ip[1]) {
                    remove_contact(x, P, active, i);
                    rejects[i] = 0;
                    drops++;
                }
            }
        }
        double w[3];
        for (int a = 0; a < 3; a++) w[a] = gyro[a] - bg[a];
        for (int i = 0; i < 4; i++) {
            if (!on[i] || active[i]) {
                still[i] = 0;
                continue;
            }
            const double *yi = y + 3 * i, *Ji = J + 3 * i * nj;
            double t[3] = {w[1] * yi[2] - w[2] * yi[1], w[2] * yi[0] - w[0] * yi[2],
                           w[0] * yi[1] - w[1] * yi[0]}, sp[3], s = 0.0;
            for (int a = 0; a < 3; a++) {
                double jv = 0.0;
                for (int c = 0; c < nj; c++) jv += Ji[a * nj + c] * vj[c];
                t[a] += jv;
            }
            for (int a = 0; a < 3; a++) {
                sp[a] = v[a] + (R[3 * a] * t[0] + R[3 * a + 1] * t[1] + R[3 * a + 2] * t[2]);
                s += sp[a] * sp[a];
            }
            still[i] = (sqrt(s) <= dp[6]) ? still[i] + 1 : 0;
            if (still[i] >= ip[2]) {
                double RJi[3 * MAXJ], Ni[9];
                rotate_jacobians(R, J, nj, &i, 1, RJi);
                kinematic_noise(RJi, 3, nj, dp[3], dp[4], Ni);
                augment_contact(x, P, active, i, yi, Ni);
                rejects[i] = still[i] = 0;
            } else if (still[i] == 0) {
                bits |= EV_CONTACT_MOVING;
            }
        }
    }

    /* a finite state is the new snapshot; else the caller resets the filter */
    double sum = 0.0;
    for (int a = 0; a < N_X; a++) sum += x[a];
    for (int a = 0; a < N_ERR * N_ERR; a++) sum += P[a];
    if (!isfinite(sum)) return bits | EV_NOT_FINITE | (drops << EV_DROPS_SHIFT);
    memcpy(good, x, sizeof(double) * N_X);
    cfmpfc_estimator_output(ip, dp, x, st, active, cnt, out, b[11]);
    return bits | (drops << EV_DROPS_SHIFT);
}
"""

_LIB: dict = {}


def leg_points_function(cassie):
    """CasADi ``qj -> (points (12), Jacobians (12 nj, row-major (4, 3, nj)))`` of the four
    contact frames with the pelvis at the origin (pelvis axes)."""
    import casadi as ca
    import pinocchio as pin

    from cfmpfc.models.symbolic import SymbolicModel
    sym = SymbolicModel(cassie.model)
    nj = cassie.nv - 6
    qj = ca.SX.sym("qj", nj)
    q = ca.vertcat(ca.SX.zeros(6), 1.0, qj)
    points, jac = [], []
    for f in cassie.contact_frame_ids:
        points.append(sym.frame_placement(q, f)[1])
        jac.append(sym.frame_jacobian(q, f, pin.LOCAL_WORLD_ALIGNED)[:3, 6:])
    return ca.Function(LEG_FUNCTION, [qj], [ca.vertcat(*points),
                                            ca.densify(ca.vertcat(*jac).T)], {"cse": True})


def _model_key(cassie) -> str:
    """What the generated kinematics depend on: joint tree, placements, contact frames."""
    m = cassie.model
    h = hashlib.sha256()
    h.update(np.asarray(m.parents, np.int64).tobytes())
    for i in range(1, m.njoints):
        h.update(m.joints[i].shortname().encode())
        h.update(np.asarray(m.jointPlacements[i].homogeneous, float).tobytes())
        if m.joints[i].shortname() == "JointModelRevoluteUnaligned":
            h.update(np.asarray(m.joints[i].extract().axis, float).tobytes())
    for f in cassie.contact_frame_ids:
        h.update(np.int64(m.frames[f].parentJoint).tobytes())
        h.update(np.asarray(m.frames[f].placement.homogeneous, float).tobytes())
    return h.hexdigest()


def kernel(cassie):
    """The compiled (cycle, leg points) functions for this model, or None when no compiler
    could build them (:func:`kernel_backend` says why). Cached per model."""
    key = _model_key(cassie)
    if key not in _LIB:
        import casadi as ca

        from cfmpfc.sqp.codegen import build_c_library
        fn = leg_points_function(cassie)
        gen = ca.CodeGenerator(f"{LEG_FUNCTION}.c", {"with_header": False})
        gen.add(fn)
        sizes = "".join(f"#define LEG_{name} {value}\n" for name, value in (
            ("SZ_W", fn.sz_w()), ("SZ_IW", fn.sz_iw()), ("SZ_ARG", fn.sz_arg()),
            ("SZ_RES", fn.sz_res()))) + f"#define LEG_FUNCTION {LEG_FUNCTION}\n"
        sizes += "".join(f"#define EV_{name} {value}\n" for name, value in _EVENTS.items())
        built = build_c_library({"inekf.c": INEKF_SOURCE, "legs.c": gen.dump(),
                                 "cycle.c": sizes + CYCLE_SOURCE}, "estimator_kernel")
        fns = None
        if built.library is not None:
            vp, i, dbl = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
            lib = built.library
            cycle = lib.cfmpfc_estimator_cycle
            cycle.restype, cycle.argtypes = i, [vp, i, dbl]
            legs = lib.cfmpfc_leg_points_eval
            legs.restype, legs.argtypes = i, [vp] * 3
            fns = (cycle, legs)
        _LIB[key] = (fns, built.record.message)
    return _LIB[key][0]


def kernel_backend(cassie) -> str:
    """``"c"`` when the compiled cycle is in use for this model, else ``"numpy (<why>)"``."""
    if kernel(cassie) is not None:
        return "c"
    why = _LIB.get(_model_key(cassie), (None, ""))[1]
    return f"numpy ({why or 'no compiler'})"


def leg_points(cassie, q_joints) -> tuple[np.ndarray, np.ndarray]:
    """(points (4, 3), Jacobians (4, 3, nj)) from the compiled kinematics, pelvis frame with
    the pelvis at the origin (for tests; the cycle calls it internally)."""
    fns = kernel(cassie)
    if fns is None:
        raise RuntimeError(f"leg_points: the kernel is unavailable ({kernel_backend(cassie)})")
    nj = cassie.nv - 6
    qj = np.ascontiguousarray(q_joints, float)
    if qj.shape != (nj,):
        raise ValueError(f"q_joints: expected {nj} joint angles, got shape {qj.shape}")
    y, J = np.zeros((4, 3)), np.zeros((4, 3, nj))
    fns[1](qj.ctypes.data, y.ctypes.data, J.ctypes.data)
    return y, J


__all__ = ["CYCLE_SOURCE", "kernel", "kernel_backend", "leg_points", "leg_points_function"]
