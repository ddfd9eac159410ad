"""Whole-body transcription of fixed-spring Cassie: settings, weights and the layout.

The iterate is ``z = [q_0..q_K | v_0..v_K | lambda_c | lambda_h | u]`` and the SQP step
``dz`` the same with ``dq`` in the tangent space; :class:`IterateLayout` holds the slices
and index maps every row family writes its Jacobian columns with. :class:`RowBlocks`
collects the row blocks of the residual vector ``r`` or the constraint vector ``c`` in
order, with the positions of their Jacobian nonzeros.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cfmpfc.sqp.codegen import CodegenSettings
from cfmpfc.transcription.reference import GaitSettings

INF = np.inf
# kin family: 10 no-slip + 2 rod rows, then the 4 contact points' positions and velocities
POS0, VEL0, KIN_ROWS, KIN_CON = 12, 24, 36, 16
D2_TO_PIN = np.r_[4, 5, 6, 1, 2, 3, 0, 7:19]   # table D.2 q order [w x y z, xyz, joints]
D2V_TO_PIN = np.r_[3, 4, 5, 0, 1, 2, 6:18]     # table D.2 v order [angular, linear, joints]


def _weights(name, values, n):
    arr = np.asarray(values, float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name}: expected {n} non-negative finite weights, got {values!r}")
    return tuple(float(x) for x in arr)


_LEG_V = (0.001, 0.01, 0.01, 0.001, 1e-4, 0.01)


_LEG_V = (0.001, 0.01, 0.01, 0.001, 1e-4, 0.01)


@dataclass(frozen=True)
class CostWeights:
    """Table D.2, in its orders (q: quaternion w, x, y, z, pelvis xyz, left then right leg
    hip roll, yaw, pitch, knee, ankle, toe; v: angular, linear, legs; lambda: the two rods,
    then toe/heel points x, y, z; u: motors left then right). The printed Q_v and Q_v,T
    have one entry too many for nv = 18; we read Q_v as [1, 0.2, 5, 1, 0.1, 0.1] on the
    pelvis and Q_v,T as [1, 1, 1, 4, 4, 2] on the pelvis, ones on the joints."""

    q: tuple = (1e-4,) * 4 + (2.0, 2.0, 8.0) + (0.01, 5, 3.5, 4.0, 0.8, 1) * 2
    quat: tuple = (1.0, 1.0, 1.0)
    v: tuple = (1.0, 0.2, 5.0, 1.0, 0.1, 0.1) + _LEG_V * 2
    lam: tuple = (1e-4, 1e-4) + (1e-4, 1e-4, 1e-5) * 4
    u: tuple = (5e-5, 1e-3, 1e-3, 1e-4, 1e-3) * 2
    q_T: tuple = (0.01,) * 4 + (1.0, 1.0, 10.0) + (1, 10, 1, 0.1, 0.1, 1) * 2
    quat_T: tuple = (5.0, 5.0, 10.0)
    v_T: tuple = (1.0, 1.0, 1.0, 4.0, 4.0, 2.0) + (1.0,) * 12
    swing: float = 4000.0           # Q_psi, table D.1
    foothold: float = 0.0           # touchdown target (not in 8.15; see WholeBodyNlp)
    separation: float = 1e4         # swing foot's lateral gap to the stance foot (not in 8.15)
    swing_midpoint: float = 0.0     # clearance between knots (not in 8.16; 0 = the thesis cost)
    swing_shank: float = 0.0        # clearance of the tarsi (not in 8.16; 0 = the thesis cost)

    def __post_init__(self):
        for name, n in (("q", 19), ("quat", 3), ("v", 18), ("lam", 14), ("u", 10),
                        ("q_T", 19), ("quat_T", 3), ("v_T", 18)):
            object.__setattr__(self, name, _weights(f"CostWeights.{name}", getattr(self, name), n))
        for name in ("swing", "foothold", "separation", "swing_midpoint", "swing_shank"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"CostWeights.{name}: expected >= 0, got {v!r}")


@dataclass(frozen=True)
class WholeBodySettings:
    """Whole-body problem; defaults: thesis tables 8.1, D.1, D.2."""

    knots: int = 16                    # K intervals (K + 1 state knots)
    torque_knots: int = 3              # knots with u and all 18 inverse-dynamics rows
    mu: float = 0.6
    pelvis_height: float = 0.95        # H
    stance_width: float = 0.2          # l
    velocity: tuple = (0.5, 0.0)       # desired pelvis velocity (x, y) [m/s]
    swing_height: float = 0.08         # peak of phi_des over a swing [m]
    swing_decay: float = 0.8           # alpha_k = swing_decay ** k
    min_separation: float = 0.12       # lateral gap the swing foot keeps on its side [m]
    gait: GaitSettings = field(default_factory=GaitSettings)
    weights: CostWeights = field(default_factory=CostWeights)
    codegen: CodegenSettings = field(
        default_factory=lambda: CodegenSettings(flags=("-O1", "-fPIC", "-shared")))

    def __post_init__(self):
        if not (isinstance(self.knots, int) and 2 <= self.knots <= 200):
            raise ValueError(f"WholeBodySettings.knots: expected an int in [2, 200], got {self.knots!r}")
        if not (isinstance(self.torque_knots, int) and 1 <= self.torque_knots <= self.knots):
            raise ValueError(f"WholeBodySettings.torque_knots: expected 1..knots, got {self.torque_knots!r}")
        for name in ("mu", "pelvis_height", "stance_width", "swing_decay"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"WholeBodySettings.{name}: expected > 0, got {v!r}")
        if self.swing_decay > 1:
            raise ValueError(f"WholeBodySettings.swing_decay: expected <= 1, got {self.swing_decay}")
        if not (isinstance(self.min_separation, (int, float)) and np.isfinite(self.min_separation)
                and 0 <= self.min_separation < 0.5):
            raise ValueError(f"WholeBodySettings.min_separation: expected [0, 0.5) m, got "
                             f"{self.min_separation!r}")
        if not (np.isfinite(self.swing_height) and 0 <= self.swing_height < 0.5):
            raise ValueError(f"WholeBodySettings.swing_height: expected [0, 0.5) m, got {self.swing_height!r}")
        vel = np.asarray(self.velocity, float)
        if vel.shape != (2,) or not np.all(np.isfinite(vel)):
            raise ValueError(f"WholeBodySettings.velocity: expected (vx, vy), got {self.velocity!r}")
        object.__setattr__(self, "velocity", (float(vel[0]), float(vel[1])))
        for name, kind in (("gait", GaitSettings), ("weights", CostWeights),
                           ("codegen", CodegenSettings)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"WholeBodySettings.{name}: expected {kind.__name__}")


@dataclass
class Trajectory:
    """A plan unpacked: knot times, states, forces (world axes) and torques."""

    times: np.ndarray        # (K + 1,)
    q: np.ndarray            # (K + 1, 19)
    v: np.ndarray            # (K + 1, 18)
    lambda_c: np.ndarray     # (K, 12)
    lambda_h: np.ndarray     # (K, 2)
    u: np.ndarray            # (torque_knots, 10)
    contact: np.ndarray      # (K + 1, 4) schedule flags


@dataclass(frozen=True)
class IterateLayout:
    """Where each knot's variables sit in ``z`` (``zs``) and in the step ``dz`` (``ds``,
    ``DQ``, ``DV``, ``LC``, ``LH``, ``U``: index arrays per knot)."""

    K: int
    nt: int
    nq: int
    nv: int
    nu: int

    def __post_init__(self):
        K, nt, nq, nv, nu = self.K, self.nt, self.nq, self.nv, self.nu
        sizes_z = [(K + 1) * nq, (K + 1) * nv, K * 12, K * 2, nt * nu]
        sizes_d = [(K + 1) * nv, (K + 1) * nv, K * 12, K * 2, nt * nu]
        oz, od = np.cumsum([0] + sizes_z), np.cumsum([0] + sizes_d)
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        put("zs", [slice(int(a), int(b)) for a, b in zip(oz[:-1], oz[1:])])
        put("ds", [slice(int(a), int(b)) for a, b in zip(od[:-1], od[1:])])
        put("n_var", int(oz[-1]))
        put("n_step", int(od[-1]))
        put("DQ", od[0] + np.arange((K + 1) * nv).reshape(K + 1, nv))
        put("DV", od[1] + np.arange((K + 1) * nv).reshape(K + 1, nv))
        put("LC", od[2] + np.arange(K * 12).reshape(K, 12))
        put("LH", od[3] + np.arange(K * 2).reshape(K, 2))
        put("U", od[4] + np.arange(nt * nu).reshape(nt, nu))

    def pack(self, q, v, lambda_c, lambda_h, u) -> np.ndarray:
        return np.concatenate([np.ravel(q), np.ravel(v), np.ravel(lambda_c), np.ravel(lambda_h),
                               np.ravel(u)]).astype(float)

    def split(self, z: np.ndarray):
        """Views (Q, V, LC, LH, U) of an iterate, one column per knot (the mapped
        functions' layout)."""
        K, nt = self.K, self.nt
        return (z[self.zs[0]].reshape(K + 1, self.nq).T, z[self.zs[1]].reshape(K + 1, self.nv).T,
                z[self.zs[2]].reshape(K, 12).T, z[self.zs[3]].reshape(K, 2).T,
                z[self.zs[4]].reshape(nt, self.nu).T)


class RowBlocks:
    """Collects row blocks (their Jacobian nonzero positions) of r or c, in order."""

    def __init__(self):
        self.n = 0
        self.rows, self.cols = [], []
        self.nnz = 0

    def add(self, n_rows: int, rows, cols) -> tuple[slice, slice]:
        rows = np.asarray(rows, np.int64) + self.n
        self.rows.append(rows)
        self.cols.append(np.asarray(cols, np.int64))
        out = slice(self.n, self.n + n_rows), slice(self.nnz, self.nnz + len(rows))
        self.n += n_rows
        self.nnz += len(rows)
        return out

    def arrays(self):
        return np.concatenate(self.rows), np.concatenate(self.cols)


def family_pattern(fam, knot_cols):
    """Global (local row, col) of every nonzero of a knot-mapped Jacobian, knot-major:
    ``knot_cols(j)`` gives the step columns of knot ``j``'s differentiated inputs."""
    r, c = fam.pattern
    rows = np.concatenate([r + j * fam.rows for j in range(fam.knots)])
    cols = np.concatenate([knot_cols(j)[c] for j in range(fam.knots)])
    return rows, cols


__all__ = ["CostWeights", "IterateLayout", "RowBlocks", "Trajectory", "WholeBodySettings",
           "family_pattern", "INF", "POS0", "VEL0", "KIN_ROWS", "KIN_CON", "D2_TO_PIN", "D2V_TO_PIN"]
