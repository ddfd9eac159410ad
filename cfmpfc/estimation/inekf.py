"""Contact-aided invariant EKF (Hartley, Ghaffari, Eustice, Grizzle, IJRR 2020), robot-free.

State ``X in SE_{2+K}(3)``: IMU orientation ``R``, velocity ``v`` and position ``p`` in the
world, and ``K`` contact points ``d_i``; beside the group, gyro and accelerometer biases
``b = (b_g, b_a)``. Errors are right-invariant, ``X = exp(xi) X_hat`` and
``b = b_hat + zeta``, laid out in one vector of fixed size ``15 + 3 K``:

    [xi_R (3), xi_v (3), xi_p (3), xi_d_1 .. xi_d_K (3 K), zeta_g (3), zeta_a (3)]

Every contact has a slot. An inactive slot holds ``d = 0`` and zero covariance rows, so
it takes no part in propagation or updates and the matrices never change size; augmenting
writes the slot, removing a contact (marginalisation) zeroes it.

Propagation (IMU readings held constant over ``dt``, exact for that input)::

    R+ = R Gamma0(w dt),  v+ = v + R Gamma1(w dt) a dt + g dt,
    p+ = p + v dt + R Gamma2(w dt) a dt^2 + g dt^2 / 2,   d+ = d,
    w = gyro - b_g,  a = accel - b_a

The error obeys ``d xi / dt = A xi + noise``: ``A[v, R] = g^``, ``A[p, v] = I`` (the
gravity/integration part, state independent: the log-linear property of invariant
filtering), and the bias columns ``-Ad_X [I 0; 0 I; 0 0; ...]``: ``A[R, b_g] = -R``,
``A[v, b_g] = -v^ R``, ``A[p, b_g] = -p^ R``, ``A[d_i, b_g] = -d_i^ R``, ``A[v, b_a] = -R``.
The group block of ``A`` is constant and nilpotent, so its ``expm`` is a polynomial; the
bias columns vary with the mean over the interval and are integrated through it
(``transition``). The noise enters through
``Ad_X``; with isotropic densities ``Ad_X Qc Ad_X^T`` needs no rotations:
``sigma_g^2 U U^T`` with ``U = [I; v^; p^; d_i^]`` plus ``sigma_a^2`` on ``v``, the contact
random walk on active ``d_i`` and the bias walks. ``P+ = Phi (P + Q dt) Phi^T``.

Leg kinematics: ``y_i = R^T (d_i - p) + eps`` (contact point in the IMU frame, from
forward kinematics of the measured joints). Right-invariant innovation
``z_i = R_hat y_i - (d_i - p)_hat = xi_d_i - xi_p + R_hat eps``, so ``H`` has ``-I`` on
``p`` and ``+I`` on ``d_i``; the correction is ``X+ = exp(K z) X_hat``, ``b+ = b_hat +
K_b z``. A new contact enters with ``d = p + R y`` and error ``xi_d = xi_p - R eps``: its
covariance rows copy those of ``p`` plus the kinematic noise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cfmpfc.estimation.imu import ImuNoise
from cfmpfc.estimation.lie import gammas, skew, skews
from cfmpfc.estimation.checks import require_numbers

CHI2_3DOF_999 = 16.266      # chi-square(3) 99.9 % quantile: innovation gate per contact


@dataclass(frozen=True)
class InekfNoise:
    """Process noise and initial uncertainty of the filter.

    ``contact_density`` is the random walk of a contact point (a no-slip contact with
    some give and a rolling blade); the IMU densities come from ``imu``. It bounds how well
    velocity is observed: leg kinematics cannot tell a creeping contact from a moving
    body, so the velocity uncertainty settles at about a centimetre per second here.
    Initial standard deviations are per axis; yaw and position start near-known (the
    runner resets from a known pose) but stay unobservable.
    """

    imu: ImuNoise = field(default_factory=ImuNoise)
    contact_density: float = 0.01                 # m/s/sqrt(Hz)
    gravity: float = 9.81
    initial_orientation: float = 0.01             # rad
    initial_velocity: float = 0.05                # m/s
    initial_position: float = 0.01                # m
    initial_gyro_bias: float | None = None        # None: imu.gyro_initial_bias
    initial_accel_bias: float | None = None       # None: imu.accel_initial_bias

    def __post_init__(self):
        require_numbers(self, "contact_density", "initial_orientation", "initial_velocity",
                       "initial_position")
        if not (math.isfinite(self.gravity) and self.gravity > 0):
            raise ValueError(f"InekfNoise.gravity: expected > 0, got {self.gravity!r}")
        for name in ("initial_gyro_bias", "initial_accel_bias"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ValueError(f"InekfNoise.{name}: expected None or >= 0, got {value!r}")


@dataclass(frozen=True)
class CorrectionResult:
    """What a leg-kinematics correction did per requested contact."""

    accepted: np.ndarray          # bool per requested contact
    mahalanobis: np.ndarray       # z_i^T S_ii^-1 z_i per requested contact


def _view(block: str):
    """A property over one block of the mean buffer ``_x`` (layout in ``_blocks``);
    setting copies in place, so the compiled kernel's pointer stays valid."""
    def get(self):
        start, stop, shape = self._blocks[block]
        return self._x[start:stop].reshape(shape)

    def put(self, value):
        start, stop, shape = self._blocks[block]
        self._x[start:stop] = np.broadcast_to(np.asarray(value, float), shape).reshape(-1)
    return property(get, put)


class InvariantEKF:
    """The filter's mean, covariance and the three operations (propagate, correct, augment).

    ``backend``: ``"auto"`` (the compiled kernel of ``inekf_kernel`` when a compiler is
    available, else numpy), ``"c"`` or ``"numpy"``. Both run the same equations.
    """

    R, v, p, d, bg, ba = (_view(b) for b in ("R", "v", "p", "d", "bg", "ba"))

    def __init__(self, n_contacts: int = 4, noise: InekfNoise | None = None,
                 backend: str = "auto"):
        if not (isinstance(n_contacts, int) and 1 <= n_contacts <= 8):
            raise ValueError(f"n_contacts: expected an int in 1..8, got {n_contacts!r}")
        if backend not in ("auto", "c", "numpy"):
            raise ValueError(f"backend: expected 'auto', 'c' or 'numpy', got {backend!r}")
        self.noise = n = noise or InekfNoise()
        self.K = K = n_contacts
        self.dim = 15 + 3 * K
        self.ibg = 9 + 3 * K
        self.iba = self.ibg + 3
        self.g = np.array([0.0, 0.0, -n.gravity])
        self._Gx = skew(self.g)
        self._eye = np.eye(self.dim)
        self._blocks = {"R": (0, 9, (3, 3)), "v": (9, 12, (3,)), "p": (12, 15, (3,)),
                        "d": (15, 15 + 3 * K, (K, 3)), "bg": (15 + 3 * K, 18 + 3 * K, (3,)),
                        "ba": (18 + 3 * K, 21 + 3 * K, (3,))}
        self._x = np.zeros(21 + 3 * K)
        self._P = np.zeros((self.dim, self.dim))
        self._active = np.zeros(K, np.intc)
        self._kernel = None
        if backend != "numpy":
            from cfmpfc.estimation.inekf_kernel import kernel, kernel_backend
            self._kernel = kernel()
            if self._kernel is None and backend == "c":
                raise ValueError(f"backend 'c': the kernel is unavailable ({kernel_backend()})")
        if self._kernel is not None:
            self._prm = np.array([n.imu.gyro_density ** 2, n.imu.accel_density ** 2,
                                  n.imu.gyro_bias_walk ** 2, n.imu.accel_bias_walk ** 2,
                                  n.contact_density ** 2, *self.g])
            self._io = np.zeros(6)                       # gyro, accel
            self._acc = np.zeros(K, np.intc)
            self._maha = np.zeros(K)
            self._cidx = np.zeros(K, np.intc)
            self._ys = np.zeros(3 * K)
            self._N = np.zeros(9 * K * K)
            # buffer addresses, taken once (each .ctypes.data costs about a microsecond)
            self._ptr = tuple(a.ctypes.data for a in (
                self._x, self._P, self._active, self._prm, self._io, self._acc, self._maha,
                self._cidx, self._ys, self._N))
        self.reset(np.eye(3), np.zeros(3), np.zeros(3))

    backend = property(lambda self: "c" if self._kernel is not None else "numpy")

    @property
    def P(self):
        return self._P

    @P.setter
    def P(self, value):
        self._P[...] = value

    @property
    def active(self):
        """Contacts in the filter (an int array, 0/1, shared with the kernel)."""
        return self._active

    @active.setter
    def active(self, value):
        self._active[:] = np.asarray(value, bool)

    # --- state ------------------------------------------------------------------------
    def reset(self, R, v, p, gyro_bias=None, accel_bias=None, P=None) -> None:
        """Start from a pose and velocity with the initial covariance and no contacts."""
        n = self.noise
        self.R, self.v, self.p = R, v, p
        self.d = 0.0
        self.active = False
        self.bg = 0.0 if gyro_bias is None else gyro_bias
        self.ba = 0.0 if accel_bias is None else accel_bias
        if P is None:
            sbg = n.imu.gyro_initial_bias if n.initial_gyro_bias is None else n.initial_gyro_bias
            sba = n.imu.accel_initial_bias if n.initial_accel_bias is None else n.initial_accel_bias
            diag = np.zeros(self.dim)
            diag[0:3], diag[3:6], diag[6:9] = (n.initial_orientation ** 2,
                                               n.initial_velocity ** 2, n.initial_position ** 2)
            diag[self.ibg:self.ibg + 3], diag[self.iba:self.iba + 3] = sbg ** 2, sba ** 2
            P = np.diag(diag)
        self.P = P

    def snapshot(self) -> np.ndarray:
        """The mean (R, v, p, contacts, biases) as one vector, for :meth:`restore`."""
        return self._x.copy()

    def restore(self, x) -> None:
        """Restart from a snapshot's pose, velocity and biases: initial covariance, no
        contacts (what a numerical failure falls back to)."""
        self._x[:] = x
        self.reset(self.R.copy(), self.v.copy(), self.p.copy(), self.bg.copy(),
                   self.ba.copy())

    def d_slice(self, i: int) -> slice:
        return slice(9 + 3 * i, 12 + 3 * i)

    def finite(self) -> bool:
        return math.isfinite(self._x.sum() + self._P.sum())

    # --- propagation ------------------------------------------------------------------
    def _mean_step(self, gyro, accel, dt: float):
        """End-of-interval (R, v, p) and the Gamma matrices of ``w dt``."""
        w = np.asarray(gyro, float) - self.bg
        a = np.asarray(accel, float) - self.ba
        G0, G1, G2 = gammas(w * dt)
        R = self.R
        p1 = self.p + self.v * dt + (R @ (G2 @ a)) * (dt * dt) + (0.5 * dt * dt) * self.g
        v1 = self.v + (R @ (G1 @ a)) * dt + dt * self.g
        return R @ G0, v1, p1, G1, G2

    def transition(self, dt: float, gyro, accel) -> np.ndarray:
        """Error transition over ``dt`` for this IMU reading.

        The group block is ``expm(A dt)`` of the constant gravity/integration part (exact).
        The bias columns integrate the time-varying ``-Ad_X(s)`` through it exactly where
        the Gamma functions allow (``int R = R Gamma1 dt``, ``int (dt - s) R = R Gamma2
        dt^2``) and by the trapezoid rule for ``v^ R`` and ``p^ R``: error O(dt^3).
        """
        step = self._mean_step(gyro, accel, dt)
        return self._transition(dt, step, skews(np.vstack([self.v, self.p, self.d])))

    def _transition(self, dt, step, S) -> np.ndarray:
        """``S``: skews of [v, p, d_1..d_K] at the start of the interval."""
        R1, v1, p1, G1, G2 = step
        R = self.R
        Phi = self._eye.copy()
        Phi[3:9, 0:6] = self._phi_gravity(dt)
        RG1, RG2 = R @ G1, R @ G2
        vR, pR = S[0] @ R, S[1] @ R
        S1 = skews(np.vstack([v1, p1])) @ R1
        dt2 = dt * dt
        g, a = self.ibg, self.iba
        Phi[0:3, g:g + 3] = -dt * RG1
        Phi[3:6, g:g + 3] = (-0.5 * dt) * (vR + S1[0]) - dt2 * (self._Gx @ RG2)
        Phi[6:9, g:g + 3] = ((-0.5 * dt) * (pR + S1[1]) - (0.5 * dt2) * vR
                             - (dt2 * dt / 6.0) * (self._Gx @ R))
        Phi[9:g, g:g + 3] = (-dt) * (S[2:].reshape(-1, 3) @ RG1)
        Phi[3:6, a:a + 3] = -dt * RG1
        Phi[6:9, a:a + 3] = -dt2 * RG2
        return Phi

    def _phi_gravity(self, dt: float) -> np.ndarray:
        """Rows v, p and columns R, v of ``expm(A dt)``: [[g^ dt, I], [g^ dt^2/2, I dt]]."""
        if getattr(self, "_phi_g_dt", None) != dt:
            block = np.zeros((6, 6))
            block[0:3, 0:3] = self._Gx * dt
            block[0:3, 3:6] = np.eye(3)
            block[3:6, 0:3] = 0.5 * dt * dt * self._Gx
            block[3:6, 3:6] = dt * np.eye(3)
            self._phi_g, self._phi_g_dt = block, dt
        return self._phi_g

    def process_noise(self, gyro_scale: float = 1.0, accel_scale: float = 1.0) -> np.ndarray:
        """Continuous ``Ad_X Qc Ad_X^T`` (per second) at the current mean; the scales
        multiply the gyro and accelerometer white-noise variances (an IMU dropout)."""
        Q = np.zeros((self.dim, self.dim))
        self._add_noise(Q, 1.0, gyro_scale, accel_scale,
                        skews(np.vstack([self.v, self.p, self.d])))
        return Q

    def _add_noise(self, M, dt: float, gscale: float, ascale: float, S) -> None:
        """``M += Q dt`` (``S``: skews of [v, p, d_1..d_K]; inactive d are zero)."""
        n, nb = self.noise.imu, self.ibg
        U = np.empty((nb, 3))
        U[0:3] = np.eye(3)
        U[3:] = S.reshape(-1, 3)
        M[:nb, :nb] += (gscale * n.gyro_density ** 2 * dt) * (U @ U.T)
        diag = np.zeros(self.dim)
        diag[3:6] = ascale * n.accel_density ** 2
        diag[9:nb] = self.noise.contact_density ** 2 * np.repeat(self.active, 3)
        diag[nb:nb + 3] = n.gyro_bias_walk ** 2
        diag[nb + 3:] = n.accel_bias_walk ** 2
        M.flat[::self.dim + 1] += dt * diag

    def propagate(self, gyro, accel, dt: float, gyro_scale: float = 1.0,
                  accel_scale: float = 1.0) -> None:
        """Advance mean and covariance over ``dt`` with the IMU reading held constant;
        the scales multiply the IMU white-noise variances (a held or guessed reading)."""
        if self._kernel is not None:
            io = self._io
            io[:3], io[3:] = gyro, accel
            px, pP, pa, pprm, pio = self._ptr[:5]
            self._kernel[0](self.K, px, pP, pa, pio, pio + 24, float(dt), float(gyro_scale),
                            float(accel_scale), pprm)
            return
        step = self._mean_step(gyro, accel, dt)
        S = skews(np.vstack([self.v, self.p, self.d]))
        Phi = self._transition(dt, step, S)
        M = self.P.copy()
        self._add_noise(M, dt, gyro_scale, accel_scale, S)
        P = Phi @ M @ Phi.T
        self.P = 0.5 * (P + P.T)
        self.R, self.v, self.p = step[:3]

    # --- contacts ---------------------------------------------------------------------
    def augment(self, i: int, y, N) -> None:
        """Add contact ``i`` measured at ``y`` (IMU frame); ``N`` is the covariance of the
        measurement error in world axes (``R N_body R^T``)."""
        s, pp = self.d_slice(i), slice(6, 9)
        self.d[i] = self.p + self.R @ np.asarray(y, float)
        P = self.P
        P[s, :] = P[pp, :]
        P[:, s] = P[:, pp]
        P[s, s] = P[pp, pp] + np.asarray(N, float)
        self.active[i] = True

    def remove(self, i: int) -> None:
        """Marginalise contact ``i``: drop its rows and columns (zero the slot)."""
        s = self.d_slice(i)
        self.P[s, :] = 0.0
        self.P[:, s] = 0.0
        self.d[i] = 0.0
        self.active[i] = False

    def _rows(self, contacts: tuple) -> tuple[np.ndarray, np.ndarray]:
        cache = self.__dict__.setdefault("_row_cache", {})
        if contacts not in cache:
            c = np.array(contacts, int)
            cache[contacts] = ((9 + 3 * c[:, None] + np.arange(3)).reshape(-1),
                               np.tile(np.arange(6, 9), len(c)))
        return cache[contacts]

    def correct(self, contacts, ys, N, gate: float = math.inf) -> CorrectionResult:
        """Leg-kinematics update from active contacts ``contacts`` measured at ``ys``
        ((k, 3), IMU frame). ``N`` (3k, 3k) is the covariance of the measurement errors in
        world axes (``blockdiag(R) N_body blockdiag(R)^T``; contacts of one leg share
        encoders). Contacts whose own Mahalanobis distance exceeds ``gate`` are left out."""
        contacts = tuple(int(c) for c in contacts)
        k = len(contacts)
        if k == 0:
            return CorrectionResult(np.zeros(0, bool), np.zeros(0))
        if self._kernel is not None:
            return self._correct_c(contacts, ys, N, gate)
        rows, prow = self._rows(contacts)
        P = self.P
        z = (np.asarray(ys, float).reshape(k, 3) @ self.R.T
             - (self.d[list(contacts)] - self.p)).reshape(-1)
        HP = P[rows] - P[prow]
        S = HP[:, rows] - HP[:, prow] + N
        blocks = S.reshape(k, 3, k, 3)[np.arange(k), :, np.arange(k), :]
        z3 = z.reshape(k, 3, 1)
        maha = (z3 * np.linalg.solve(blocks, z3)).sum(axis=(1, 2))
        ok = maha <= gate
        if not ok.any():
            return CorrectionResult(ok, maha)
        if not ok.all():
            keep = np.repeat(ok, 3)
            z, HP, S = z[keep], HP[keep], S[np.ix_(keep, keep)]
        KT = np.linalg.solve(S, HP)               # K^T = S^-1 H P
        P = P - KT.T @ HP
        self.P = 0.5 * (P + P.T)
        self._retract(z @ KT)
        return CorrectionResult(ok, maha)

    def _correct_c(self, contacts, ys, N, gate) -> CorrectionResult:
        k = len(contacts)
        self._cidx[:k] = contacts
        self._ys[:3 * k] = np.ravel(ys)
        self._N[:9 * k * k] = np.ravel(N)
        px, pP, _, _, _, pacc, pmaha, pc, pys, pN = self._ptr
        used = self._kernel[1](self.K, px, pP, k, pc, pys, pN, float(gate), pacc, pmaha)
        if used < 0:                   # S not positive definite: nothing was changed
            return CorrectionResult(np.zeros(k, bool), np.full(k, np.inf))
        return CorrectionResult(self._acc[:k].astype(bool), self._maha[:k].copy())

    def _retract(self, delta: np.ndarray) -> None:
        """``X <- exp(delta) X``, biases added (inactive slots stay zero: their delta is)."""
        G0, G1, _ = gammas(delta[0:3])
        self.R = G0 @ self.R
        self.v = G0 @ self.v + G1 @ delta[3:6]
        self.p = G0 @ self.p + G1 @ delta[6:9]
        self.d = self.d @ G0.T + delta[9:self.ibg].reshape(-1, 3) @ G1.T
        self.bg = self.bg + delta[self.ibg:self.ibg + 3]
        self.ba = self.ba + delta[self.iba:self.iba + 3]


__all__ = ["CHI2_3DOF_999", "CorrectionResult", "InekfNoise", "InvariantEKF"]
