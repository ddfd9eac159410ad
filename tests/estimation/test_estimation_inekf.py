"""InEKF one-step equations against independent Lie-group computations.

References written here, not in the filter: the group as (5+K)x(5+K) matrices with
``scipy.linalg.expm`` / ``logm``, the IMU dynamics integrated by ``solve_ivp``, the error
transition by finite differences of that integration, the discrete process noise by Van
Loan's method, and the update as a plain EKF on the body-frame measurement with a
numerical Jacobian.
"""
from math import factorial

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm, logm

from cfmpfc.estimation.imu import ImuNoise
from cfmpfc.estimation.inekf import InekfNoise, InvariantEKF
from cfmpfc.estimation.inekf_kernel import kernel, kernel_backend
from cfmpfc.estimation.lie import gamma, gammas, rot_to_quat_xyzw, quat_xyzw_to_rot, so3_log

K = 4
DIM = 15 + 3 * K
G = np.array([0, 0, -9.81])


def sk(w):
    return np.cross(np.eye(3), w)          # sk(w) @ x == cross(w, x)


def hat(xi):
    """Lie algebra of SE_{2+K}(3): [[xi_R^, xi_v, xi_p, xi_d...], [0]]."""
    M = np.zeros((5 + K, 5 + K))
    M[:3, :3] = sk(xi[:3])
    for j in range(2 + K):
        M[:3, 3 + j] = xi[3 + 3 * j:6 + 3 * j]
    return M


def vee(M):
    out = [M[2, 1], M[0, 2], M[1, 0]]
    for j in range(2 + K):
        out += list(M[:3, 3 + j])
    return np.array(out)


def group(R, v, p, d):
    X = np.eye(5 + K)
    X[:3, :3], X[:3, 3], X[:3, 4] = R, v, p
    X[:3, 5:] = np.asarray(d).T
    return X


def parts(X):
    return X[:3, :3], X[:3, 3], X[:3, 4], X[:3, 5:].T


def integrate(X, w, a):
    """Exact IMU dynamics over dt with constant body rate w and specific force a."""
    R, v, p, d = parts(X)

    def f(_, s):
        Rm = s[:9].reshape(3, 3)
        return np.r_[(Rm @ sk(w)).ravel(), Rm @ a + G, s[9:12]]
    sol = solve_ivp(f, (0, DT), np.r_[R.ravel(), v, p], rtol=1e-12, atol=1e-14,
                    method="DOP853")
    s = sol.y[:, -1]
    return group(s[:9].reshape(3, 3), s[9:12], s[12:15], d)


DT = 5e-4


BACKENDS = ["numpy", "c"]


def random_filter(rng, active=(0, 1, 3), noise=None, backend="numpy"):
    if backend == "c" and kernel() is None:
        pytest.skip(f"InEKF C kernel unavailable: {kernel_backend()}")
    f = InvariantEKF(K, noise, backend=backend)
    R = expm(sk(rng.normal(size=3)))
    f.reset(R, rng.normal(size=3), rng.normal(size=3), rng.normal(0, 0.01, 3),
            rng.normal(0, 0.1, 3))
    for i in active:
        f.d[i] = f.p + rng.normal(0, 0.5, 3)
        f.active[i] = True
    A = rng.normal(size=(DIM, DIM)) * 0.05
    mask = np.ones(DIM, bool)
    for i in range(K):
        if i not in active:
            mask[9 + 3 * i:12 + 3 * i] = False
    P = A @ A.T + 1e-3 * np.eye(DIM)
    f.P = P * np.outer(mask, mask)
    return f


def test_lie_helpers_match_expm_and_series():
    rng = np.random.default_rng(0)
    for scale in (1e-7, 1e-3, 0.5, 2.5):
        phi = rng.normal(size=3) * scale
        W = sk(phi)
        series = [sum(np.linalg.matrix_power(W, n) / factorial(n + m) for n in range(30))
                  for m in range(3)]
        for m in range(3):
            assert gamma(phi, m) == pytest.approx(series[m], abs=1e-13)
            assert gammas(phi)[m] == pytest.approx(series[m], abs=1e-13)
        assert gamma(phi, 0) == pytest.approx(expm(W), abs=1e-13)
        if np.linalg.norm(phi) < np.pi:
            assert so3_log(expm(W)) == pytest.approx(phi, abs=1e-12)
        R = expm(W)
        assert quat_xyzw_to_rot(rot_to_quat_xyzw(R)) == pytest.approx(R, abs=1e-13)


@pytest.mark.parametrize("backend", BACKENDS)
def test_mean_propagation_equals_integrated_dynamics(backend):
    rng = np.random.default_rng(1)
    f = random_filter(rng, backend=backend)
    gyro, accel = rng.normal(size=3) * 3, rng.normal(size=3) * 5 + [0, 0, 9.81]
    X0 = group(f.R, f.v, f.p, f.d)
    X1 = integrate(X0, gyro - f.bg, accel - f.ba)
    f.propagate(gyro, accel, DT)
    assert group(f.R, f.v, f.p, f.d) == pytest.approx(X1, abs=1e-12)


def error_transition_fd(f, gyro, accel):
    """d xi_1 / d (xi_0, zeta_0) of the exact propagation, central differences."""
    X0, b0 = group(f.R, f.v, f.p, f.d), np.r_[f.bg, f.ba]
    Xb1 = integrate(X0, gyro - b0[:3], accel - b0[3:])
    J = np.zeros((DIM, DIM))
    h = 1e-6
    for k in range(DIM):
        cols = []
        for s in (h, -h):
            e = np.zeros(DIM)
            e[k] = s
            X = expm(hat(e[:9 + 3 * K])) @ X0
            b = b0 + e[9 + 3 * K:]
            X1 = integrate(X, gyro - b[:3], accel - b[3:])
            cols.append(np.r_[vee(np.real(logm(X1 @ np.linalg.inv(Xb1)))), e[9 + 3 * K:]])
        J[:, k] = (cols[0] - cols[1]) / (2 * h)
    return J


def test_error_transition_equals_finite_differences():
    rng = np.random.default_rng(2)
    f = random_filter(rng)
    gyro, accel = rng.normal(size=3), rng.normal(size=3) * 3 + [0, 0, 9.81]
    J = error_transition_fd(f, gyro, accel)
    Phi = f.transition(DT, gyro, accel)
    nb = 9 + 3 * K
    # group part: log-linear, exact
    assert Phi[:nb, :nb] == pytest.approx(J[:nb, :nb], abs=1e-7)
    # bias columns: integrated to O(dt^3)
    assert Phi[:, nb:] == pytest.approx(J[:, nb:], abs=2e-9)
    assert np.abs(J[:nb, nb:]).max() > 1e-4      # and the bias coupling is not trivial


def van_loan(A, Qc, dt):
    n = len(A)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, Qc, A.T
    E = expm(M * dt)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


def continuous_model(f, noise):
    """A and Ad_X Qc Ad_X^T built from explicit adjoint matrices (rotations included)."""
    R, v, p, d = f.R, f.v, f.p, f.d
    nb = 9 + 3 * K
    Ad = np.zeros((nb, nb))
    Ad[0:3, 0:3] = R
    Ad[3:6, 0:3], Ad[3:6, 3:6] = sk(v) @ R, R
    Ad[6:9, 0:3], Ad[6:9, 6:9] = sk(p) @ R, R
    for i in range(K):
        s = slice(9 + 3 * i, 12 + 3 * i)
        Ad[s, 0:3], Ad[s, s] = sk(d[i]) @ R, R
    A = np.zeros((DIM, DIM))
    A[3:6, 0:3] = sk(G)
    A[6:9, 3:6] = np.eye(3)
    sel = np.zeros((nb, 6))
    sel[0:3, 0:3] = sel[3:6, 3:6] = np.eye(3)
    A[:nb, nb:] = -Ad @ sel
    qc = np.r_[[noise.imu.gyro_density ** 2] * 3, [noise.imu.accel_density ** 2] * 3,
               [0.0] * 3]
    for i in range(K):
        qc = np.r_[qc, [noise.contact_density ** 2 if f.active[i] else 0.0] * 3]
    Q = np.zeros((DIM, DIM))
    Q[:nb, :nb] = Ad @ np.diag(qc) @ Ad.T
    Q[nb:, nb:] = np.diag([noise.imu.gyro_bias_walk ** 2] * 3
                          + [noise.imu.accel_bias_walk ** 2] * 3)
    return A, Q


@pytest.mark.parametrize("backend", BACKENDS)
def test_covariance_propagation_equals_van_loan(backend):
    rng = np.random.default_rng(3)
    # large densities so that the noise term is visible next to P
    noise = InekfNoise(imu=ImuNoise(0.05, 0.3, 0.01, 0.05), contact_density=0.2)
    f = random_filter(rng, noise=noise, backend=backend)
    f.v[:] = 0.0        # at rest: the mean, hence A, is constant and Van Loan is exact
    gyro, accel = f.bg.copy(), f.ba + f.R.T @ -G
    A, Qc = continuous_model(f, noise)
    Phi, Qd = van_loan(A, Qc, DT)
    if backend == "numpy":
        assert f.transition(DT, gyro, accel) == pytest.approx(Phi, abs=1e-12)
        assert f.process_noise() == pytest.approx(Qc, abs=1e-12)
    P0 = f.P.copy()
    f.propagate(gyro, accel, DT)
    expected = Phi @ P0 @ Phi.T + Qd
    # the filter's Phi (P + Q dt) Phi^T differs from the exact Qd by (A Q + Q A^T) dt^2 / 2
    assert np.abs(f.P - expected).max() <= 1e-2 * np.abs(Qd).max()
    assert np.abs(f.P - (Phi @ P0 @ Phi.T)).max() > 0.5 * np.abs(Qd).max()


@pytest.mark.parametrize("backend", BACKENDS)
def test_update_equals_plain_ekf_on_body_measurements(backend):
    rng = np.random.default_rng(4)
    f = random_filter(rng, backend=backend)
    contacts = [0, 3]
    ys = np.array([f.R.T @ (f.d[i] - f.p) + rng.normal(0, 0.02, 3) for i in contacts])
    L = rng.normal(size=(6, 6)) * 0.01
    N = L @ L.T + 1e-5 * np.eye(6)
    X0, b0, P0 = group(f.R, f.v, f.p, f.d), np.r_[f.bg, f.ba], f.P.copy()

    def predict(e):
        R, _, p, d = parts(expm(hat(e[:9 + 3 * K])) @ X0)
        return np.concatenate([R.T @ (d[i] - p) for i in contacts])
    y0 = predict(np.zeros(DIM))
    H = np.zeros((6, DIM))
    for k in range(DIM):
        e = np.zeros(DIM)
        e[k] = 1e-6
        H[:, k] = (predict(e) - predict(-e)) / 2e-6
    S = H @ P0 @ H.T + N
    Kg = P0 @ H.T @ np.linalg.inv(S)
    delta = Kg @ (ys.ravel() - y0)
    X1 = expm(hat(delta[:9 + 3 * K])) @ X0
    P1 = (np.eye(DIM) - Kg @ H) @ P0

    RB = np.kron(np.eye(2), f.R)
    res = f.correct(contacts, ys, RB @ N @ RB.T)
    assert res.accepted.all()
    assert group(f.R, f.v, f.p, f.d) == pytest.approx(X1, abs=1e-8)
    assert np.r_[f.bg, f.ba] == pytest.approx(b0 + delta[9 + 3 * K:], abs=1e-9)
    assert f.P == pytest.approx(0.5 * (P1 + P1.T), abs=1e-8)
    r = ys[0] - y0[:3]
    Sb = S[:3, :3]
    assert res.mahalanobis[0] == pytest.approx(r @ np.linalg.solve(Sb, r), rel=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_gate_leaves_out_an_outlier_contact(backend):
    rng = np.random.default_rng(5)
    f = random_filter(rng, backend=backend)
    f.P *= 1e-3                              # a few cm of uncertainty
    ys = np.array([f.R.T @ (f.d[i] - f.p) for i in (0, 1)])
    ys[1] += [0.5, 0, 0]                     # half a metre off: an outlier
    g = InvariantEKF(K, backend=backend)
    g.reset(f.R, f.v, f.p, f.bg, f.ba, f.P.copy())
    g.d, g.active = f.d.copy(), f.active.copy()
    res = f.correct([0, 1], ys, 1e-6 * np.eye(6), gate=16.27)
    assert res.accepted.tolist() == [True, False]
    g.correct([0], ys[:1], 1e-6 * np.eye(3))            # the same as updating with 0 alone
    assert f.P == pytest.approx(g.P, abs=1e-12) and f.p == pytest.approx(g.p, abs=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_augmentation_equals_linearised_new_error(backend):
    rng = np.random.default_rng(6)
    f = random_filter(rng, active=(0,), backend=backend)
    y = rng.normal(size=3) * 0.5
    N = np.diag([1e-4, 2e-4, 3e-4])
    X0, P0 = group(f.R, f.v, f.p, f.d), f.P.copy()
    d_new = f.p + f.R @ y

    def new_error(e, eps):
        """xi of the augmented state when the truth is exp(e) X0 and y has error eps."""
        R, v, p, d = parts(expm(hat(e[:9 + 3 * K])) @ X0)
        d = d.copy()
        d[2] = p + R @ (y - eps)
        Xt = group(R, v, p, d)
        dh = f.d.copy()
        dh[2] = d_new
        return np.r_[vee(np.real(logm(Xt @ np.linalg.inv(group(f.R, f.v, f.p, dh))))),
                     e[9 + 3 * K:]]
    Fx, Fe = np.zeros((DIM, DIM)), np.zeros((DIM, 3))
    for k in range(DIM):
        e = np.zeros(DIM)
        e[k] = 1e-6
        Fx[:, k] = (new_error(e, np.zeros(3)) - new_error(-e, np.zeros(3))) / 2e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1e-6
        Fe[:, k] = (new_error(np.zeros(DIM), e) - new_error(np.zeros(DIM), -e)) / 2e-6
    expected = Fx @ P0 @ Fx.T + Fe @ N @ Fe.T
    f.augment(2, y, f.R @ N @ f.R.T)
    assert f.d[2] == pytest.approx(d_new)
    assert f.P == pytest.approx(expected, abs=1e-8)
    f.remove(2)
    assert f.P == pytest.approx(P0, abs=1e-8) and not f.active[2]


def test_kernel_runs_the_numpy_equations():
    """A random sequence of propagations, corrections (one with an outlier), augmentations
    and removals: the compiled kernel and numpy agree."""
    if kernel() is None:
        pytest.skip(f"InEKF C kernel unavailable: {kernel_backend()}")
    rng = np.random.default_rng(7)
    a = random_filter(rng, backend="numpy")
    b = InvariantEKF(K, backend="c")
    b.reset(a.R, a.v, a.p, a.bg, a.ba, a.P)
    b.d, b.active = a.d, a.active
    for step in range(300):
        gyro, accel = rng.normal(size=3), rng.normal(size=3) + [0, 0, 9.81]
        for f in (a, b):
            f.propagate(gyro, accel, DT, 1.0 + (step % 7 == 0) * 99.0,
                        1.0 + (step % 5 == 0) * 1e4)
        act = np.flatnonzero(a.active)
        if len(act) and step % 3 == 0:
            ys = np.array([a.R.T @ (a.d[i] - a.p) for i in act]) + rng.normal(0, 1e-3, (len(act), 3))
            if step % 30 == 0:
                ys[0] += 1.0
            L = rng.normal(size=(3 * len(act),) * 2) * 1e-3
            N = L @ L.T + 1e-6 * np.eye(3 * len(act))
            ra, rb = (f.correct(act, ys, N, gate=16.27) for f in (a, b))
            assert ra.accepted.tolist() == rb.accepted.tolist()
            assert rb.mahalanobis == pytest.approx(ra.mahalanobis, rel=1e-8)
        if step % 50 == 25:
            i, y = int(rng.integers(K)), rng.normal(size=3) * 0.5
            for f in (a, b):
                if f.active[i]:
                    f.remove(i)
                else:
                    f.augment(i, y, 1e-5 * np.eye(3))
        assert b.P == pytest.approx(a.P, rel=1e-9, abs=1e-13)
        assert b._x == pytest.approx(a._x, rel=1e-9, abs=1e-12)
    assert b.backend == "c" and a.backend == "numpy"


def test_bad_settings_raise():
    with pytest.raises(ValueError, match="contact_density"):
        InekfNoise(contact_density=-1.0)
    with pytest.raises(ValueError, match="gyro_density"):
        ImuNoise(gyro_density=float("nan"))
    with pytest.raises(ValueError, match="n_contacts"):
        InvariantEKF(0)
