"""The angular-momentum linear inverted pendulum (ALIP), thesis sections 4.2 and A.1.

State ``x = [x_com, y_com, L_x, L_y]``: CoM relative to the stance contact point and the
angular momentum about that point. Input ``u``: sagittal ankle torque (acts on ``L_y``).
Everything here is closed form; tests check it against ``scipy.linalg.expm`` and
numerical integration.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from functools import cached_property

import numpy as np

GRAVITY = 9.81
B_FP = np.array([[-1.0, 0, 0], [0, -1.0, 0], [0, 0, 0], [0, 0, 0]])  # eq. 4.22


class Stance(enum.IntEnum):
    """Sign of the nominal lateral offset of the next step (thesis eq. 5.4)."""

    LEFT = -1
    RIGHT = 1

    @property
    def other(self) -> "Stance":
        return Stance(-int(self))


class ResetDiscretisation(str, enum.Enum):
    """How the CoP moves during double stance (eq. 4.19)."""

    FOH = "foh"      # linear weight transfer, eq. 4.20
    ZOH = "zoh"      # instantaneous transfer, eq. A.1
    SPLIT = "split"  # FOH sagittal rows (0, 3), ZOH coronal rows (1, 2): appendix A.1


@dataclass(frozen=True)
class AlipModel:
    """ALIP of mass ``mass`` with its CoM at constant height ``height``."""

    mass: float = 32.0
    height: float = 0.85
    gravity: float = GRAVITY

    def __post_init__(self):
        for name in ("mass", "height", "gravity"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be positive and finite, got {value}")

    @property
    def omega(self) -> float:
        return float(np.sqrt(self.gravity / self.height))

    @cached_property
    def A(self) -> np.ndarray:
        m, H, g = self.mass, self.height, self.gravity
        return np.array([[0, 0, 0, 1 / (m * H)], [0, 0, -1 / (m * H), 0],
                         [0, -m * g, 0, 0], [m * g, 0, 0, 0]])

    @cached_property
    def B(self) -> np.ndarray:
        return np.array([0.0, 0.0, 0.0, 1.0])

    @cached_property
    def B_cop(self) -> np.ndarray:
        """Input matrix of the CoP displacement during double stance (eq. 4.17)."""
        mg = self.mass * self.gravity
        return np.array([[0, 0, 0], [0, 0, 0], [0, mg, 0], [-mg, 0, 0]], dtype=float)

    def A_inv(self) -> np.ndarray:
        m, H, g = self.mass, self.height, self.gravity
        return np.array([[0, 0, 0, 1 / (m * g)], [0, 0, -1 / (m * g), 0],
                         [0, -m * H, 0, 0], [m * H, 0, 0, 0]])

    def Ad(self, t: float) -> np.ndarray:
        """``exp(A t)`` in closed form."""
        w, mg = self.omega, self.mass * self.gravity
        c, s = np.cosh(w * t), np.sinh(w * t)
        out = c * np.eye(4)
        out[0, 3] = s * w / mg
        out[1, 2] = -s * w / mg
        out[2, 1] = -s * mg / w
        out[3, 0] = s * mg / w
        return out

    def dAd_dt(self, t: float) -> np.ndarray:
        return self.A @ self.Ad(t)

    def Bd(self, t: float) -> np.ndarray:
        """``A^-1 (exp(A t) - I) B``: response to a constant ankle torque."""
        w, mg = self.omega, self.mass * self.gravity
        return np.array([(np.cosh(w * t) - 1) / mg, 0.0, 0.0, np.sinh(w * t) / w])

    # -- double stance and step-to-step ------------------------------------------
    def B_ds(self, t_ds: float, kind: ResetDiscretisation | str = ResetDiscretisation.SPLIT) -> np.ndarray:
        """CoP-motion contribution over a double stance of ``t_ds`` (eqs. 4.19-4.20, A.1)."""
        kind = ResetDiscretisation(kind)
        if t_ds <= 0:
            raise ValueError(f"t_ds: double-stance duration must be positive, got {t_ds}")
        Ar, Ainv = self.Ad(t_ds), self.A_inv()
        zoh = Ainv @ (Ar - np.eye(4)) @ self.B_cop
        if kind is ResetDiscretisation.ZOH:
            return zoh
        Ar_inv = self.Ad(-t_ds)
        foh = Ar @ Ainv @ (Ainv @ (np.eye(4) - Ar_inv) / t_ds - Ar_inv) @ self.B_cop
        if kind is ResetDiscretisation.FOH:
            return foh
        out = foh.copy()
        out[1:3] = zoh[1:3]
        return out

    def reset_map(self, t_ds: float, kind=ResetDiscretisation.SPLIT) -> tuple[np.ndarray, np.ndarray]:
        """``(A_r, B_r)`` with ``x+ = A_r x- + B_r (p+ - p-)`` (eq. 4.23)."""
        return self.Ad(t_ds), self.B_ds(t_ds, kind) + B_FP

    def step_to_step(self, t_ss: float, t_ds: float, kind=ResetDiscretisation.SPLIT) -> tuple[np.ndarray, np.ndarray]:
        """``(A_s2s, B_s2s)`` of eq. 4.24 for states sampled at the end of single stance."""
        _, Br = self.reset_map(t_ds, kind)
        return self.Ad(t_ss + t_ds), self.Ad(t_ss) @ Br

    def timing_linearisation(self, x_c: np.ndarray, t_nominal: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Affine map ``x0 = c + a_T (T - T*) + b_u u`` of eq. 4.26, returned as ``(c, a_T, b_u)``."""
        Ad = self.Ad(t_nominal)
        c = Ad @ x_c
        return c, self.A @ c, self.Bd(t_nominal)


def nominal_step(v_des, t_s2s: float, step_width: float, stance: Stance) -> np.ndarray:
    """Nominal step ``p_{n+1} - p_n`` from stance ``stance`` (eq. 5.4), including ``v_y T``."""
    v = np.asarray(v_des, float)
    return np.array([v[0] * t_s2s, v[1] * t_s2s + int(stance) * step_width, 0.0])


@dataclass(frozen=True)
class VelocitySubspace:
    """The period-2 desired-velocity subspace of appendix A.1.1.

    States of period-2 orbits with average velocity ``v_des`` satisfy
    ``Pi_n (x_n - d_n) = 0``; ``Pi_n`` projects onto the complement of ``range(L_n)``.
    """

    A_s2s: np.ndarray
    B_s2s: np.ndarray
    t_s2s: float

    @cached_property
    def _G(self) -> np.ndarray:
        return np.linalg.inv(np.eye(4) - self.A_s2s @ self.A_s2s)

    @cached_property
    def L(self) -> tuple[np.ndarray, np.ndarray]:
        B = self.B_s2s[:, :2]
        L0 = self._G @ (self.A_s2s - np.eye(4)) @ B
        return L0, self.A_s2s @ L0 + B

    @cached_property
    def Pi(self) -> tuple[np.ndarray, np.ndarray]:
        return tuple(np.eye(4) - L @ np.linalg.pinv(L) for L in self.L)

    def d(self, v_des) -> tuple[np.ndarray, np.ndarray]:
        d0 = 2 * self.t_s2s * self._G @ self.B_s2s[:, :2] @ np.asarray(v_des, float)[:2]
        return d0, self.A_s2s @ d0

    def projection(self, n: int) -> np.ndarray:
        return self.Pi[n % 2]

    def offset(self, n: int, v_des) -> np.ndarray:
        return self.d(v_des)[n % 2]


def gait_reference(A_s2s: np.ndarray, B_s2s: np.ndarray, step_n: np.ndarray,
                   step_n1: np.ndarray) -> np.ndarray:
    """Period-2 state reached by the nominal steps ``step_n, step_n1`` (eqs. 5.2a, 5.10)."""
    rhs = A_s2s @ B_s2s @ step_n + B_s2s @ step_n1
    return np.linalg.solve(np.eye(4) - A_s2s @ A_s2s, rhs)


def orbit_start(model: AlipModel, t_ss: float, t_ds: float, step_width: float,
                kind=ResetDiscretisation.SPLIT) -> tuple[float, float]:
    """Lateral CoM offset from the left foot [m] and lateral CoM velocity [m/s] at the start
    of left single stance on the stepping-in-place period-2 orbit (eqs. 5.2, 5.10): where a
    gait initiation sway must bring the CoM before the right foot lifts."""
    A, B = model.step_to_step(t_ss, t_ds, kind)
    t_s2s = t_ss + t_ds
    x_end = gait_reference(A, B, nominal_step((0, 0), t_s2s, step_width, Stance.LEFT),
                           nominal_step((0, 0), t_s2s, step_width, Stance.RIGHT))
    x0 = model.Ad(-t_ss) @ x_end
    return float(x0[1]), float(-x0[2] / (model.mass * model.height))


def sway(t: float, duration: float, y0: float, y1: float, v1: float) -> tuple[float, float]:
    """(offset, velocity) at time ``t`` of a gait initiation sway from rest at ``y0`` onto
    ``(y1, v1)`` (`orbit_start`) in ``duration``: a cubic Hermite, held at its end."""
    T = max(duration, 1e-6)
    s = min(max(t / T, 0.0), 1.0)
    y = (2 * s**3 - 3 * s**2 + 1) * y0 + (-2 * s**3 + 3 * s**2) * y1 + (s**3 - s**2) * v1 * T
    vy = ((6 * s**2 - 6 * s) * y0 + (-6 * s**2 + 6 * s) * y1 + (3 * s**2 - 2 * s) * v1 * T) / T
    return y, vy
