"""Whole-body MPC of fixed-spring Cassie (thesis 8.10-8.18) as an NLP for `cfmpfc.sqp.sqp`.

Knots k = 0..K carry q_k (19) and v_k (18); intervals k = 0..K-1 carry contact forces
lambda_c (toe and heel of each foot, world axes, 12), loop-closure forces lambda_h (2) and,
on the first ``torque_knots`` only, motor torques u (10). The SQP steps live in the tangent
space: dq_k (18) is applied by ``pinocchio.integrate`` (quaternion on the manifold), so the
Jacobians below are d/d(dq) = d/dq N(q).

Constraints, all written as ``lo <= c(z) <= hi``:
  x_0 = measured state (pinocchio.difference, exact tangent Jacobian);
  trapezoidal collocation (8.18b) -- joints and pelvis position with N(q), orientation in
    the Lie algebra: quat_{k+1} = quat_k exp(h/2 (w_k + w_{k+1})), 3 rows of the error;
  inverse dynamics (8.18c) through the symbolic RNEA with a = (v_{k+1} - v_k)/h_k, all 18
    rows while u exists, only the 8 unactuated rows (pelvis, tarsi) afterwards;
  loop-closure velocity J_h v = 0 (8.18d) and contact no-slip J_c,i v = 0 (8.18e), knots
    1..K (the measured x_0 is data, not a decision);
  touchdown: toe and heel heights equal the surface under them at the first contact knot
    (on flat ground the no-slip rows alone leave the landing height free);
  friction (mu 0.6): the inscribed pyramid |f_x|, |f_y| <= mu/sqrt(2) f_z, f_z >= 0, exact
    (linear) in the QP because forces are in world axes and surfaces are horizontal; off
    contact the same rows with slope -1 (|f_x|, |f_y| <= -f_z, f_z >= 0: f = 0), so no row
    changes type when the schedule moves;
  joint limits (knots 1..K) and torque limits.
Costs (8.15-8.17) are least-squares residuals ``r`` with J = 1/2 |r|^2, so the Gauss-Newton
Hessian R'R is exact for them: orientation error via the log map, q, v, lambda, u against
the references (trapezoidal knot weights), the swing clearance alpha_k |max(0, phi_des -
phi)|^2 against the terrain's signed distance phi (Jacobian grad(phi)' J_point, zero when
clear), and the terminal cost folded into the last knot's weights. One term is not in
8.15: an optional touchdown target (``CostWeights.foothold``, default 0 = the thesis cost)
pulling each landing foot half a stride ahead of the pelvis path. It stands in for the
footstep variables of the cascaded problem (8.20, issue 5), without which nothing in the
whole-body cost asks for a stride: with the thesis cost alone the gait walks at about 75 %
of the commanded speed.

Speed: every function family is one CasADi Function per knot, mapped over its knots, code
generated once (cached) and called through `FastCall`; Jacobian nonzeros land in fixed
positions of the NLP's data arrays (index maps built at construction).
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import inspect
import os
import pathlib
import pickle
import sys
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import pinocchio as pin

from cfmpfc.models.symbolic import SymbolicModel
from cfmpfc.sqp.codegen import CodegenSettings, FastCall, build, map_knots
from cfmpfc.sqp.sqp import NlpStructure, NlpValues
from cfmpfc.transcription.reference import (GaitSchedule, GaitSettings, NominalPose,
                                            TerrainDistance, base_path, clearance_profile)

INF = np.inf
POS0, KIN_ROWS, KIN_CON = 12, 24, 16   # kin family: 10 no-slip + 2 rod rows, then positions
D2_TO_PIN = np.r_[4, 5, 6, 1, 2, 3, 0, 7:19]   # table D.2 q order [w x y z, xyz, joints]
D2V_TO_PIN = np.r_[3, 4, 5, 0, 1, 2, 6:18]     # table D.2 v order [angular, linear, joints]


def _weights(name, values, n):
    arr = np.asarray(values, float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name}: expected {n} non-negative finite weights, got {values!r}")
    return tuple(float(x) for x in arr)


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

    def __post_init__(self):
        for name, n in (("q", 19), ("quat", 3), ("v", 18), ("lam", 14), ("u", 10),
                        ("q_T", 19), ("quat_T", 3), ("v_T", 18)):
            object.__setattr__(self, name, _weights(f"CostWeights.{name}", getattr(self, name), n))
        for name in ("swing", "foothold"):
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


# ------------------------------------------------------------------ symbolic families


def _log3_quat(e):
    """Rotation vector of a unit quaternion [x, y, z, w] (shortest way), smooth at zero."""
    sgn = ca.if_else(e[3] < 0, -1, 1)
    ev, ew = sgn * e[:3], sgn * e[3]
    s2 = ca.dot(ev, ev)
    small = s2 < 1e-8
    s = ca.sqrt(ca.if_else(small, 1.0, s2))
    ratio = ca.if_else(small, 1 / ew - s2 / (3 * ew ** 3), ca.atan2(s, ew) / s)
    return 2 * ratio * ev


def _quat_err(a, b):
    """Vector part of conj(a) * b for quaternions [x, y, z, w]."""
    return a[3] * b[:3] - b[3] * a[:3] - ca.cross(a[:3], b[:3])


def _quat_conj_mul(a, b):
    return ca.vertcat(_quat_err(a, b), a[3] * b[3] + ca.dot(a[:3], b[:3]))


@dataclass
class _Family:
    """One function family: value and Jacobian Functions of one knot, mapped over knots."""

    name: str
    knots: int
    args: list            # (name, kind) kind in {"q", "x", "p"}; q/x are differentiated
    rows: int
    value: ca.Function = None
    jac: ca.Function = None
    pattern: tuple = None     # (rows, cols) of one knot's Jacobian in CCS order
    call_value: FastCall = None
    call_jac: FastCall = None


def _make_family(name, knots, args, expr_fn, sym: SymbolicModel):
    syms = [ca.SX.sym(n, {"q": sym.nq}.get(kind, size)) for (n, kind, size) in args]
    r = expr_fn(*syms)
    blocks = []
    for s, (_, kind, _) in zip(syms, args):
        if kind == "q":   # N(q) comes structurally dense: drop its constant zeros first
            blocks.append(ca.jacobian(r, s) @ ca.sparsify(sym.velocity_map(s)))
        elif kind == "x":
            blocks.append(ca.jacobian(r, s))
    J = ca.horzcat(*blocks)
    opts = {"cse": True}
    fam = _Family(name, knots, [(n, k) for n, k, _ in args], r.shape[0])
    fam.value = ca.Function(f"{name}_val", syms, [r], opts)
    fam.jac = ca.Function(f"{name}_jac", syms, [r, J], opts)
    sp = J.sparsity()
    fam.pattern = (np.array(sp.row()), np.repeat(np.arange(sp.size2()), np.diff(sp.colind())))
    return fam


def compile_families(families, cg: CodegenSettings) -> list:
    """Compile each family's knot-mapped value and Jacobian functions (two at a time, in
    the given order) and attach their fast callers; returns the build records."""
    def one(fam: _Family):
        fv, fj = map_knots(fam.value, fam.knots), map_knots(fam.jac, fam.knots)
        b = build([fv, fj], cg, name=f"{fam.name}_{fam.knots}")
        fam.call_value, fam.call_jac = FastCall(b[fv.name()]), FastCall(b[fj.name()])
        return b.record

    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as ex:
        return list(ex.map(one, families))


class WholeBodyFunctions:
    """The compiled function families of the transcription (built once, cached on disk)."""

    def __init__(self, cassie, settings: WholeBodySettings):
        t0 = time.perf_counter()
        self.cassie, self.settings = cassie, settings
        self.unactuated = np.flatnonzero(~cassie.B.any(1))
        path = self._symbolic_cache_path()
        self.families = self._load_symbolic(path)
        if self.families is None:
            self._build_symbolic()
            self._save_symbolic(path)
        self.symbolic_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        self.records = self._compile(settings.codegen)
        self.build_s = time.perf_counter() - t0

    # The SX construction (RNEA, Jacobians, CSE) costs seconds; its result only depends
    # on the robot files, this code and the horizon, so it is cached next to the C code.
    def _symbolic_cache_path(self):
        cg = self.settings.codegen
        if not cg.use_cache:
            return None
        c = self.cassie
        h = hashlib.sha256()
        for part in (ca.__version__.encode(), pathlib.Path(c.urdf_path).read_bytes(),
                     repr(c.description).encode(), repr(c.settings).encode(),
                     inspect.getsource(sys.modules[__name__]).encode(),
                     inspect.getsource(SymbolicModel).encode(),
                     f"{self.settings.knots},{self.settings.torque_knots}".encode()):
            h.update(part)
            h.update(b"\0")
        return cg.resolved_cache_dir() / f"wb_symbolic-{h.hexdigest()[:24]}.pkl"

    def _load_symbolic(self, path):
        if path is None or not path.is_file():
            return None
        try:
            data = pickle.loads(path.read_bytes())
            fams = {}
            for key, (name, knots, args, rows, fv, fj) in data.items():
                fam = _Family(name, knots, args, rows, ca.Function.deserialize(fv),
                              ca.Function.deserialize(fj))
                sp = fam.jac.sparsity_out(1)
                fam.pattern = (np.array(sp.row()), np.repeat(np.arange(sp.size2()),
                                                              np.diff(sp.colind())))
                fams[key] = fam
            return fams
        except Exception:  # noqa: BLE001 - a damaged entry is rebuilt
            return None

    def _save_symbolic(self, path):
        if path is None:
            return
        data = {k: (f.name, f.knots, f.args, f.rows, f.value.serialize(), f.jac.serialize())
                for k, f in self.families.items()}
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_bytes(pickle.dumps(data))
        os.replace(tmp, path)

    def _build_symbolic(self):
        cassie, settings = self.cassie, self.settings
        sym = SymbolicModel(cassie.model)
        nq, nv, nu = cassie.nq, cassie.nv, cassie.nu
        B = ca.DM(cassie.B)
        cids = list(cassie.contact_frame_ids)
        loops = list(cassie.loop_frame_ids)

        def forces(q, lc, lh):
            out = {f: lc[3 * i:3 * i + 3] for i, f in enumerate(cids)}
            for j, (a, b) in enumerate(loops):
                d = sym.frame_placement(q, a)[1] - sym.frame_placement(q, b)[1]
                d = d / ca.norm_2(d)
                out[a], out[b] = d * lh[j], -d * lh[j]
            return out

        def dyn_full(q, v, v1, lc, lh, u, h):
            return sym.rnea(q, v, (v1 - v) / h, forces(q, lc, lh)) - B @ u

        def dyn_pass(q, v, v1, lc, lh, h):
            return sym.rnea(q, v, (v1 - v) / h, forces(q, lc, lh))[self.unactuated.tolist()]

        def colloc(q0, q1, v0, v1, h):
            rot0 = sym.frame_placement(q0, "root_joint")[0]
            rot1 = sym.frame_placement(q1, "root_joint")[0]
            pos = q1[:3] - q0[:3] - h / 2 * (rot0 @ v0[:3] + rot1 @ v1[:3])
            dw = ca.vertcat(ca.SX.zeros(3), h / 2 * (v0[3:6] + v1[3:6]), ca.SX.zeros(nv - 6))
            pred = sym.integrate(q0, dw)[3:7]
            ori = 2 * _quat_err(pred, q1[3:7])
            joints = q1[7:] - q0[7:] - h / 2 * (v0[6:] + v1[6:])
            return ca.vertcat(pos, ori, joints)

        def kin(q, v):
            """No-slip rows (5 per foot: toe xyz, heel across the toe-heel axis -- the
            sixth, along the axis, is implied by rigidity and would make the linearised
            rows rank deficient), rod velocities, point positions."""
            vel = [ca.vertcat(*sym.frame_velocity(q, v, f))[:3] for f in cids]
            pos = [sym.frame_placement(q, f)[1] for f in cids]
            rows = []
            for foot in range(2):
                e = pos[2 * foot] - pos[2 * foot + 1]
                n1 = ca.cross(e, ca.DM([0.0, 0.0, 1.0]))
                n1 = n1 / ca.norm_2(n1)
                n2 = ca.cross(e, n1)
                n2 = n2 / ca.norm_2(n2)
                heel = vel[2 * foot + 1]
                rows += [vel[2 * foot], ca.dot(n1, heel), ca.dot(n2, heel)]
            for a, b in loops:
                d = sym.frame_placement(q, a)[1] - sym.frame_placement(q, b)[1]
                rel = ca.vertcat(*sym.frame_velocity(q, v, a))[:3] - \
                    ca.vertcat(*sym.frame_velocity(q, v, b))[:3]
                rows.append(ca.dot(d, rel) / ca.norm_2(d))
            return ca.vertcat(*rows, *pos)

        def cost(q, v, qref, vref, wo, wq, wv):
            ori = _log3_quat(_quat_conj_mul(qref[3:7], q[3:7]))
            return ca.vertcat(wo * ori, wq * (q - qref), wv * (v - vref))

        K, nt = settings.knots, settings.torque_knots
        Q, X = "q", "x"
        self.families = {
            "colloc": _make_family("wb_colloc", K, [("q0", Q, nq), ("q1", Q, nq), ("v0", X, nv),
                                                    ("v1", X, nv), ("h", "p", 1)], colloc, sym),
            "dyn_full": _make_family("wb_dyn_full", nt, [("q", Q, nq), ("v", X, nv), ("v1", X, nv),
                                                         ("lc", X, 12), ("lh", X, 2), ("u", X, nu),
                                                         ("h", "p", 1)], dyn_full, sym),
            "kin": _make_family("wb_kin", K, [("q", Q, nq), ("v", X, nv)], kin, sym),
            "cost": _make_family("wb_cost", K + 1, [("q", Q, nq), ("v", X, nv), ("qref", "p", nq),
                                                    ("vref", "p", nv), ("wo", "p", 3),
                                                    ("wq", "p", nq), ("wv", "p", nv)], cost, sym),
        }
        if K > nt:
            self.families["dyn_pass"] = _make_family(
                "wb_dyn_pass", K - nt, [("q", Q, nq), ("v", X, nv), ("v1", X, nv), ("lc", X, 12),
                                        ("lh", X, 2), ("h", "p", 1)], dyn_pass, sym)

    def _compile(self, cg: CodegenSettings):
        return compile_families(sorted(self.families.values(), key=lambda f: -f.rows * f.knots
                                       if "dyn" in f.name else 0), cg)




# ------------------------------------------------------------------------------- NLP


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


class _Blocks:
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


class WholeBodyNlp:
    """The NLP (8.18) over a fixed knot structure, in the `cfmpfc.sqp.sqp.Nlp` form.

    Iterate ``z = [q_0..q_K | v_0..v_K | lambda_c | lambda_h | u]`` (883 numbers at K = 16),
    step ``dz`` the same with dq in the tangent space (866). `update` sets one tick's
    numbers (knot grid, schedule, references, weights, bounds); `evaluate` and `retract`
    are what the SQP calls; `shift` and `shift_duals` give the next tick's warm start.
    """

    def __init__(self, cassie, terrain, settings: WholeBodySettings | None = None,
                 functions: WholeBodyFunctions | None = None):
        t0 = time.perf_counter()
        self.settings = s = settings or WholeBodySettings()
        self.cassie, self.model = cassie, cassie.model
        self.terrain = TerrainDistance(terrain)
        self.gait = GaitSchedule(dataclasses.replace(s.gait))
        self.fn = functions or WholeBodyFunctions(cassie, s)
        K, nt = s.knots, s.torque_knots
        self.K, self.nt = K, nt
        nq, nv, nu = cassie.nq, cassie.nv, cassie.nu
        self.nq, self.nv, self.nu = nq, nv, nu
        # iterate and step layouts: [q | v | lambda_c | lambda_h | u]
        sizes_z = [(K + 1) * nq, (K + 1) * nv, K * 12, K * 2, nt * nu]
        sizes_d = [(K + 1) * nv, (K + 1) * nv, K * 12, K * 2, nt * nu]
        oz, od = np.cumsum([0] + sizes_z), np.cumsum([0] + sizes_d)
        self.zs = [slice(a, b) for a, b in zip(oz[:-1], oz[1:])]
        self.ds = [slice(a, b) for a, b in zip(od[:-1], od[1:])]
        self.n_var, self.n_step = int(oz[-1]), int(od[-1])
        self.DQ = od[0] + np.arange((K + 1) * nv).reshape(K + 1, nv)
        self.DV = od[1] + np.arange((K + 1) * nv).reshape(K + 1, nv)
        self.LC = od[2] + np.arange(K * 12).reshape(K, 12)
        self.LH = od[3] + np.arange(K * 2).reshape(K, 2)
        self.U = od[4] + np.arange(nt * nu).reshape(nt, nu)
        self._build_structure()
        self.nominal = self._nominal_pose()
        self.motor_side = np.array([0 if n.startswith("left") else 1 for n in cassie.motor_names])
        self.values_ready = False
        self.build_s = time.perf_counter() - t0

    # -- structure ----------------------------------------------------------------------
    def _family_pattern(self, fam: _Family, knot_cols):
        """Global (local row, col) of every nonzero of the mapped Jacobian, knot-major."""
        r, c = fam.pattern
        rows = np.concatenate([r + j * fam.rows for j in range(fam.knots)])
        cols = np.concatenate([knot_cols(j)[c] for j in range(fam.knots)])
        return rows, cols

    def _build_structure(self):
        K, nt, nv = self.K, self.nt, self.nv
        F = self.fn.families
        res, con = _Blocks(), _Blocks()
        # residuals ---------------------------------------------------------------------
        rows, cols = self._family_pattern(F["cost"], lambda j: np.r_[self.DQ[j], self.DV[j]])
        self.r_cost = res.add(F["cost"].rows * (K + 1), rows, cols)
        lin = np.r_[self.LC.ravel(), self.LH.ravel(), self.U.ravel()]
        self.r_lin = res.add(len(lin), np.arange(len(lin)), lin)
        kin = F["kin"]
        kr, kc = kin.pattern
        self._pos_cols = []          # per point: union of dq columns of its 3 position rows
        for i in range(4):
            sel = (kr >= POS0 + 3 * i) & (kr < POS0 + 3 + 3 * i) & (kc < nv)
            self._pos_cols.append(np.unique(kc[sel]))
        rr, rc = [], []
        for j in range(K):           # knots 1..K, points 0..3
            for i in range(4):
                rr.append(np.full(len(self._pos_cols[i]), 4 * j + i))
                rc.append(self.DQ[j + 1][self._pos_cols[i]])
        self.r_swing = res.add(4 * K, np.concatenate(rr), np.concatenate(rc))
        self._swing_gather = np.concatenate([(4 * j + i) * nv + self._pos_cols[i]
                                             for j in range(K) for i in range(4)])
        foot_cols = [np.union1d(self._pos_cols[2 * f], self._pos_cols[2 * f + 1]) for f in range(2)]
        rr = [np.full(len(foot_cols[f]), 4 * j + 2 * f + a) for j in range(K) for f in range(2)
              for a in range(2)]
        rc = [self.DQ[j + 1][foot_cols[f]] for j in range(K) for f in range(2) for a in range(2)]
        self.r_foot = res.add(4 * K, np.concatenate(rr), np.concatenate(rc))
        self._foot_gather = np.concatenate([(4 * j + 2 * f + a) * nv + foot_cols[f] for j in range(K)
                                            for f in range(2) for a in range(2)])
        # dense scatter of the kin Jacobian's position rows: buffer index -> (j, i, axis, col)
        sel = (kr >= POS0) & (kc < nv)
        self._kin_pos_src = (np.arange(kin.knots)[:, None] * len(kr) + np.flatnonzero(sel)[None]).ravel()
        self._kin_pos_dst = np.ravel_multi_index(
            (np.repeat(np.arange(kin.knots), sel.sum()), np.tile((kr[sel] - POS0) // 3, kin.knots),
             np.tile((kr[sel] - POS0) % 3, kin.knots), np.tile(kc[sel], kin.knots)), (K, 4, 3, nv))
        # constraints ---------------------------------------------------------------------
        base = np.r_[np.repeat(np.arange(6), 6), np.arange(6, 2 * nv)]
        bcol = np.r_[np.tile(np.arange(6), 6), np.arange(6, nv), nv + np.arange(nv)]
        self.c_init = con.add(2 * nv, base, np.r_[self.DQ[0], self.DV[0]][bcol])
        rows, cols = self._family_pattern(
            F["colloc"], lambda j: np.r_[self.DQ[j], self.DQ[j + 1], self.DV[j], self.DV[j + 1]])
        self.c_colloc = con.add(18 * K, rows, cols)
        rows, cols = self._family_pattern(
            F["dyn_full"], lambda j: np.r_[self.DQ[j], self.DV[j], self.DV[j + 1], self.LC[j],
                                           self.LH[j], self.U[j]])
        self.c_dyn_full = con.add(18 * nt, rows, cols)
        if "dyn_pass" in F:
            rows, cols = self._family_pattern(
                F["dyn_pass"], lambda j: np.r_[self.DQ[j + nt], self.DV[j + nt], self.DV[j + nt + 1],
                                               self.LC[j + nt], self.LH[j + nt]])
            self.c_dyn_pass = con.add(F["dyn_pass"].rows * (K - nt), rows, cols)
        # kinematics: 12 velocity rows + 4 heights per knot 1..K, from the kin buffer
        keep_row = np.r_[np.arange(POS0), POS0 + 3 * np.arange(4) + 2]
        new_row = -np.ones(KIN_ROWS, int)
        new_row[keep_row] = np.arange(KIN_CON)
        sel = new_row[kr] >= 0
        self._kin_con_src = (np.arange(K)[:, None] * len(kr) + np.flatnonzero(sel)[None]).ravel()
        rows = np.concatenate([new_row[kr[sel]] + KIN_CON * j for j in range(K)])
        cols = np.concatenate([np.r_[self.DQ[j + 1], self.DV[j + 1]][kc[sel]] for j in range(K)])
        self.c_kin = con.add(KIN_CON * K, rows, cols)
        self._kin_val_rows = (np.arange(K)[:, None] * KIN_ROWS + keep_row[None]).ravel()
        jl = self.DQ[1:, 6:].ravel()
        self.c_joint = con.add(len(jl), np.arange(len(jl)), jl)
        self.c_torque = con.add(self.U.size, np.arange(self.U.size), self.U.ravel())
        m = self.settings.mu / np.sqrt(2)
        #   rows per point: fz, fx - m fz, -fx - m fz, fy - m fz, -fy - m fz
        fr = np.array([0, 1, 1, 2, 2, 3, 3, 4, 4])
        fc = np.array([2, 0, 2, 0, 2, 1, 2, 1, 2])
        self._fric_vals = np.array([1, 1, -m, -1, -m, 1, -m, -1, -m])
        frows = np.concatenate([fr + 5 * p for p in range(4 * K)])
        fcols = np.concatenate([self.LC.reshape(4 * K, 3)[p][fc] for p in range(4 * K)])
        self.c_fric = con.add(20 * K, frows, fcols)
        self._dual_src = self._dual_shift_map(con.n)
        rr, rc = res.arrays()
        cr, cc = con.arrays()
        self.structure = NlpStructure(self.n_var, self.n_step, res.n, con.n, rr, rc, cr, cc)
        self.lo, self.hi = np.full(con.n, -INF), np.full(con.n, INF)
        self._const_C = np.zeros(con.nnz)
        self._const_C[self.c_joint[1]] = 1.0
        self._const_C[self.c_torque[1]] = 1.0
        self._const_C[self.c_fric[1]] = np.tile(self._fric_vals, 4 * K)
        self._init_C = np.r_[np.zeros(36), np.ones(nv - 6 + nv)]

    def _dual_shift_map(self, n_con: int) -> np.ndarray:
        """src with y_new = y_old[src] (src -1: zero) for a plan moved on by one knot."""
        K, nt = self.K, self.nt
        src = np.arange(n_con)

        def shift(block, knots):
            start, size = block[0].start, (block[0].stop - block[0].start) // knots
            j = np.arange(knots * size) // size
            r = np.arange(knots * size) % size
            src[start:start + knots * size] = start + np.minimum(j + 1, knots - 1) * size + r

        for block, knots in ((self.c_colloc, K), (self.c_dyn_full, nt), (self.c_kin, K),
                             (self.c_joint, K), (self.c_torque, nt), (self.c_fric, K)):
            shift(block, knots)
        if hasattr(self, "c_dyn_pass"):
            shift(self.c_dyn_pass, K - nt)
            last = self.c_dyn_full[0].start + 18 * (nt - 1)
            src[last:last + 18] = -1
            src[last + self.fn.unactuated] = self.c_dyn_pass[0].start + np.arange(len(self.fn.unactuated))
        return src

    def shift_duals(self, y: np.ndarray, knots: int = 1) -> np.ndarray:
        """Constraint multipliers of a plan moved on by ``knots`` knots (warm start)."""
        y = np.asarray(y, float)
        for _ in range(max(0, int(knots))):
            y = np.where(self._dual_src >= 0, y[np.maximum(self._dual_src, 0)], 0.0)
        return y

    def _nominal_pose(self) -> NominalPose:
        s, c = self.settings, self.cassie
        q = c.nominal_configuration(stance_width=s.stance_width, pelvis_height=s.pelvis_height)
        eq = c.static_equilibrium(q)
        return NominalPose(q, eq.lambda_h, eq.lambda_c, eq.u)

    # -- per tick -----------------------------------------------------------------------
    def update(self, t: float, q0: np.ndarray, v0: np.ndarray, guess: np.ndarray) -> None:
        """Numbers of the solve at gait time ``t`` from state (q0, v0): knot grid, contact
        schedule, references, weights and bounds. ``guess`` (the warm start) only decides
        the touchdown heights (the surface under its feet)."""
        s, K, nt, c = self.settings, self.K, self.nt, self.cassie
        w = s.weights
        self.t = float(t)
        self.q_init, self.v_init = np.array(q0, float), np.array(v0, float)
        times = self.gait.knot_times(t, K)
        h = np.diff(times)
        self.times, self.h = times, h
        contact = self.gait.contacts(times)
        self.contact = contact
        # references (8.24-8.25)
        foot, t_anchor = self.gait.anchor_time(t)
        feet = c.contact_positions(q0).reshape(2, 2, 3).mean(1)
        half = s.stance_width / 2
        if foot < 0:
            anchor = feet.mean(0)
        else:
            anchor = feet[foot] + np.array([0.0, -half if foot == 0 else half, 0.0])
        ground = float(self.terrain.height_under(anchor[None])[0])
        base = base_path(times, anchor[:2], t_anchor, s.velocity, s.pelvis_height, ground,
                         from_rest=foot < 0)
        qref = np.tile(self.nominal.q, (K + 1, 1))
        qref[:, :3] = base
        qref[:, 3:7] = [0.0, 0.0, 0.0, 1.0]
        vref = np.zeros((K + 1, self.nv))
        moving = (times > t_anchor) if foot < 0 else np.ones(K + 1, bool)
        vref[:, :2] = np.where(moving[:, None], np.array(s.velocity)[None], 0.0)
        self.qref, self.vref = qref, vref
        # state weights: trapezoid, terminal cost on the last knot (8.17-8.18a)
        wk = np.r_[h[0] / 2, (h[:-1] + h[1:]) / 2, h[-1] / 2]
        pq, pqT = np.array(w.q)[D2_TO_PIN], np.array(w.q_T)[D2_TO_PIN]
        WO = 2 * wk[:, None] * np.array(w.quat)[None]
        WQ = 2 * wk[:, None] * pq[None]
        WV = 2 * wk[:, None] * np.array(w.v)[D2V_TO_PIN][None]
        WO[-1] += 2 * np.array(w.quat_T)
        WQ[-1] += 2 * pqT
        WV[-1] += 2 * np.array(w.v_T)[D2V_TO_PIN]
        self._cost_par = [qref.T, vref.T, np.sqrt(WO).T, np.sqrt(WQ).T, np.sqrt(WV).T]
        lh, lc, u = self.nominal.stance_references(contact[:K], self.motor_side)
        wl = np.array(w.lam)
        # lambda weights are given as (rods, points): match them to (lambda_c, lambda_h)
        s_lc = np.sqrt(2 * h[:, None] * wl[None, 2:])
        s_lh = np.sqrt(2 * h[:, None] * wl[None, :2])
        s_u = np.sqrt(2 * h[:nt, None] * np.array(w.u)[None])
        self._lin_ref = np.r_[lc.ravel(), lh.ravel(), u[:nt].ravel()]
        self._lin_s = np.r_[s_lc.ravel(), s_lh.ravel(), s_u.ravel()]
        # swing clearance (8.16): alpha_k decays along the horizon
        frac = self.gait.swing_fraction(times[1:])                       # (K, 2)
        phi_des = clearance_profile(frac, s.swing_height)[:, [0, 0, 1, 1]]
        alpha = s.swing_decay ** np.arange(1, K + 1)
        swinging = ~np.isnan(frac)[:, [0, 0, 1, 1]]
        self._phi_des = phi_des
        self._s_swing = np.where(swinging, np.sqrt(2 * wk[1:, None] * alpha[:, None] * w.swing), 0.0)
        # touchdown target: half a stride ahead of the pelvis path, at the nominal width
        td = contact[1:, [0, 2]] & ~contact[:-1, [0, 2]]                  # (K, 2) feet
        stride = np.array(s.velocity) * (s.gait.t_ss + s.gait.t_ds) / 2
        target = np.zeros((K, 2, 2))
        for f, side in ((0, 1.0), (1, -1.0)):
            target[:, f] = base[1:, :2] + stride + np.array([0.0, side * half])
        self._foot_target = target.ravel()
        self._s_foot = np.repeat(np.where(td, np.sqrt(2 * w.foothold), 0.0), 2, 1).ravel()
        # bounds
        lo, hi = self.lo, self.hi
        lo[:], hi[:] = -INF, INF
        for sl in (self.c_init, self.c_colloc, self.c_dyn_full, getattr(self, "c_dyn_pass", None)):
            if sl is not None:
                lo[sl[0]] = hi[sl[0]] = 0.0
        kin_lo = np.full((K, KIN_CON), -INF)
        kin_hi = np.full((K, KIN_CON), INF)
        act = np.repeat(contact[1:, [0, 2]], 5, 1)                      # 5 no-slip rows per foot
        kin_lo[:, :10] = np.where(act, 0.0, -INF)
        kin_hi[:, :10] = np.where(act, 0.0, INF)
        kin_lo[:, 10:12] = kin_hi[:, 10:12] = 0.0
        touchdown = contact[1:] & ~contact[:-1]                        # (K, 4)
        if touchdown.any():
            qg = guess[self.zs[0]].reshape(K + 1, self.nq)
            for j, i in zip(*np.nonzero(touchdown)):
                p = c.contact_positions(qg[j + 1])[i]
                kin_lo[j, 12 + i] = kin_hi[j, 12 + i] = self.terrain.height_under(p[None])[0]
        lo[self.c_kin[0]], hi[self.c_kin[0]] = kin_lo.ravel(), kin_hi.ravel()
        lo[self.c_joint[0]] = np.tile(c.q_lower, K)
        hi[self.c_joint[0]] = np.tile(c.q_upper, K)
        lo[self.c_torque[0]] = np.tile(-c.u_limit, nt)
        hi[self.c_torque[0]] = np.tile(c.u_limit, nt)
        # friction rows keep their bounds (f_z >= 0, four rows <= 0); off contact the
        # pyramid's slope turns negative, |f_t| <= -f_z, which leaves only f = 0: zero force
        # without switching rows to equalities (see `cfmpfc.sqp.sparse_qp`, stable types)
        fl = np.full((K * 4, 5), -INF)
        fh = np.zeros((K * 4, 5))
        fl[:, 0], fh[:, 0] = 0.0, INF
        lo[self.c_fric[0]], hi[self.c_fric[0]] = fl.ravel(), fh.ravel()
        slope = np.where(contact[:K].ravel(), self.settings.mu / np.sqrt(2), -1.0)
        vals = np.tile(self._fric_vals, (4 * K, 1))
        vals[:, [2, 4, 6, 8]] = -slope[:, None]
        self._const_C[self.c_fric[1]] = vals.ravel()
        self._fric_slope = slope
        self.values_ready = True

    def evaluate(self, z: np.ndarray, out: NlpValues, derivatives: bool = True) -> None:
        if not self.values_ready:
            raise RuntimeError("WholeBodyNlp.update() must run before evaluate()")
        K, nt, nq, nv = self.K, self.nt, self.nq, self.nv
        F = self.fn.families
        Q = z[self.zs[0]].reshape(K + 1, nq).T
        V = z[self.zs[1]].reshape(K + 1, nv).T
        LC = z[self.zs[2]].reshape(K, 12).T
        LH = z[self.zs[3]].reshape(K, 2).T
        U = z[self.zs[4]].reshape(nt, self.nu).T
        H = self.h[None, :]

        def call(name, *args):
            fam = F[name]
            o = (fam.call_jac if derivatives else fam.call_value)(*args)
            return o[0], (o[1] if derivatives else None)

        r, R, c, C = out.r, out.R, out.c, out.C
        # residuals
        cr, cj = call("cost", Q, V, *self._cost_par)
        r[self.r_cost[0]] = cr
        lin = z[self.zs[2].start:]                  # [lambda_c | lambda_h | u], contiguous
        r[self.r_lin[0]] = self._lin_s * (lin - self._lin_ref)
        kr_, kj = call("kin", Q[:, 1:], V[:, 1:])
        pos = kr_.reshape(K, KIN_ROWS)[:, POS0:].reshape(K * 4, 3)
        phi, grad = self.terrain.distance(pos)
        psi = self._phi_des.ravel() - phi
        sw = self._s_swing.ravel() * (psi > 0)
        r[self.r_swing[0]] = sw * psi
        mid = pos.reshape(K, 2, 2, 3).mean(2)[..., :2].ravel()             # toe-heel midpoints
        r[self.r_foot[0]] = self._s_foot * (mid - self._foot_target)
        # constraints
        c[self.c_init[0]] = np.r_[pin.difference(self.model, self.q_init, Q[:, 0]),
                                  V[:, 0] - self.v_init]
        c1, j1 = call("colloc", Q[:, :-1], Q[:, 1:], V[:, :-1], V[:, 1:], H)
        c[self.c_colloc[0]] = c1
        c2, j2 = call("dyn_full", Q[:, :nt], V[:, :nt], V[:, 1:nt + 1], LC[:, :nt], LH[:, :nt], U,
                      H[:, :nt])
        c[self.c_dyn_full[0]] = c2
        if "dyn_pass" in F:
            c3, j3 = call("dyn_pass", Q[:, nt:K], V[:, nt:K], V[:, nt + 1:], LC[:, nt:],
                          LH[:, nt:], H[:, nt:])
            c[self.c_dyn_pass[0]] = c3
        c[self.c_kin[0]] = kr_[self._kin_val_rows]
        c[self.c_joint[0]] = Q[7:, 1:].T.ravel()
        c[self.c_torque[0]] = U.T.ravel()
        f = LC.T.reshape(4 * K, 3)
        fz = self._fric_slope * f[:, 2]
        c[self.c_fric[0]] = np.column_stack([f[:, 2], f[:, 0] - fz, -f[:, 0] - fz,
                                             f[:, 1] - fz, -f[:, 1] - fz]).ravel()
        out.lo[:], out.hi[:] = self.lo, self.hi
        if not derivatives:
            return
        R[self.r_cost[1]] = cj
        R[self.r_lin[1]] = self._lin_s
        Jp = np.zeros(K * 4 * 3 * nv)
        Jp[self._kin_pos_dst] = kj[self._kin_pos_src]
        rows = -(sw[:, None] * np.einsum("pa,pav->pv", grad, Jp.reshape(K * 4, 3, nv)))
        R[self.r_swing[1]] = rows.ravel()[self._swing_gather]
        Jm = Jp.reshape(K, 2, 2, 3, nv).mean(2)[:, :, :2]                   # (K, foot, xy, nv)
        R[self.r_foot[1]] = (self._s_foot[:, None] * Jm.reshape(K * 4, nv)).ravel()[self._foot_gather]
        Jd = pin.dDifference(self.model, self.q_init, Q[:, 0], pin.ARG1)
        C[self.c_init[1]] = np.r_[Jd[:6, :6].ravel(), np.ones(2 * nv - 6)]
        C[self.c_colloc[1]] = j1
        C[self.c_dyn_full[1]] = j2
        if "dyn_pass" in F:
            C[self.c_dyn_pass[1]] = j3
        C[self.c_kin[1]] = kj[self._kin_con_src]
        for sl in (self.c_joint, self.c_torque, self.c_fric):
            C[sl[1]] = self._const_C[sl[1]]

    def retract(self, z: np.ndarray, dz: np.ndarray) -> np.ndarray:
        """Knot-wise pinocchio.integrate for q, plain addition for the rest (8.29)."""
        out = np.empty_like(z)
        K, nq, nv = self.K, self.nq, self.nv
        Q = z[self.zs[0]].reshape(K + 1, nq)
        D = dz[self.ds[0]].reshape(K + 1, nv)
        Qn = out[self.zs[0]].reshape(K + 1, nq)
        for k in range(K + 1):
            Qn[k] = pin.integrate(self.model, Q[k], D[k])
        out[self.zs[1].start:] = z[self.zs[1].start:] + dz[self.ds[1].start:]
        return out

    # -- iterates -------------------------------------------------------------------------
    def pack(self, q, v, lambda_c, lambda_h, u) -> np.ndarray:
        return np.concatenate([np.ravel(q), np.ravel(v), np.ravel(lambda_c), np.ravel(lambda_h),
                               np.ravel(u)]).astype(float)

    def unpack(self, z: np.ndarray) -> Trajectory:
        K, nt = self.K, self.nt
        return Trajectory(self.times.copy(), z[self.zs[0]].reshape(K + 1, self.nq).copy(),
                          z[self.zs[1]].reshape(K + 1, self.nv).copy(),
                          z[self.zs[2]].reshape(K, 12).copy(), z[self.zs[3]].reshape(K, 2).copy(),
                          z[self.zs[4]].reshape(nt, self.nu).copy(), self.contact.copy())

    def reference_guess(self) -> np.ndarray:
        """The references as an iterate (after `update`): the cold start."""
        lc = self._lin_ref[:self.K * 12]
        lh = self._lin_ref[self.K * 12:self.K * 14]
        u = self._lin_ref[self.K * 14:]
        q = self.qref.copy()
        q[0], v = self.q_init, self.vref.copy()
        v[0] = self.v_init
        return self.pack(q, v, lc, lh, u)

    def shift(self, plan: Trajectory, t: float) -> np.ndarray:
        """Warm start for a solve at gait time ``t`` from an earlier plan: states
        interpolated at the new knot times (q on the manifold, v linearly), forces and
        torques held piecewise constant, beyond the old horizon the last knot is held."""
        times = self.gait.knot_times(t, self.K)
        old = plan.times
        q = np.empty((self.K + 1, self.nq))
        v = np.empty((self.K + 1, self.nv))
        for k, tk in enumerate(times):
            i = int(np.clip(np.searchsorted(old, tk, side="right") - 1, 0, len(old) - 2))
            a = float(np.clip((tk - old[i]) / (old[i + 1] - old[i]), 0.0, 1.0))
            q[k] = pin.interpolate(self.model, plan.q[i], plan.q[i + 1], a)
            v[k] = (1 - a) * plan.v[i] + a * plan.v[i + 1]
        idx = np.clip(np.searchsorted(old, times[:-1] + 1e-9, side="right") - 1, 0, len(old) - 2)
        lc, lh = plan.lambda_c[idx], plan.lambda_h[idx]
        u = plan.u[np.minimum(idx[:self.nt], len(plan.u) - 1)]
        return self.pack(q, v, lc, lh, u)
