"""Exact mixed-integer QP for "each group lies in exactly one of its convex regions".

Problem (dense numpy; MPFC has 10-60 variables): ``min 1/2 x'Hx + f'x`` subject to
``lA <= A x <= uA``, ``lb <= x <= ub`` and, for every group g, ``x[g.index]`` in one of
``g.regions`` (each region ``{z : A z <= b, Aeq z = beq}``, rows normalised to unit norm).

Why a dedicated branch and bound instead of a generic MIQP solver: the integer structure is
"pick one region per group", so a node is a partial assignment and its relaxation is the QP
with the unassigned groups free (or in an optional hull box).  Everything that does not
change between nodes is done once at setup: equality rows are condensed away
(``x = x0 + Z v``), every region's rows are mapped to the reduced space, and the reduced
Hessian is factorised.  The factorisation gives a cheap, *valid* bound for a child without a
QP: if ``v*`` solves the parent relaxation, every feasible ``v`` of the child satisfies
``J(v) >= J* + 1/2 (v - v*)' H (v - v*)``, and over one violated halfspace
``gamma' v <= h`` that quadratic is at least ``r^2 / (2 gamma' H^+ gamma)`` (``r`` the
violation).  Children far from the parent's point are pruned without solving anything; the
rest are solved best-first with DAQP.  A good incumbent comes first (each group in the region
nearest its relaxed point), and a relaxation whose free groups already sit in regions closes
its subtree at once.

Peers share the interface (``available()``, ``setup(problem)``, ``solve()``): Gurobi and
DAQP's own binary branch and bound on the big-M formulation of thesis eq. 5.6, and a
brute-force enumerator (every assignment, another QP solver) as the tests' reference.
"""
from __future__ import annotations

import enum
import functools
import heapq
import itertools
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import lapack

from cfmpfc.sqp.qp import INF, CondensedQp, QpProblem, QpStatus, condense, daqp_status, make_qp_solver


# ---------------------------------------------------------------------------- data

def _arr(x, shape=None, name="array"):
    a = np.asarray(x, dtype=float)
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name}: shape {a.shape} != {shape}")
    return a


@dataclass(frozen=True)
class Region:
    """Convex region ``{z : A z <= b, Aeq z = beq}``; rows are normalised on construction."""

    A: np.ndarray
    b: np.ndarray
    Aeq: np.ndarray | None = None
    beq: np.ndarray | None = None

    def __post_init__(self):
        A = np.atleast_2d(_arr(self.A, name="Region.A"))
        d = A.shape[1]
        b = _arr(self.b, (A.shape[0],), "Region.b")
        Aeq = np.zeros((0, d)) if self.Aeq is None else np.atleast_2d(_arr(self.Aeq, name="Region.Aeq"))
        beq = np.zeros(0) if self.beq is None else _arr(self.beq, (Aeq.shape[0],), "Region.beq")
        if Aeq.shape[1] != d:
            raise ValueError(f"Region.Aeq: {Aeq.shape[1]} columns, A has {d}")
        for M, v, nm in ((A, b, "A"), (Aeq, beq, "Aeq")):
            s = np.linalg.norm(M, axis=1)
            s = np.where(s > 1e-12, s, 1.0)
            object.__setattr__(self, nm, M / s[:, None])
            object.__setattr__(self, "b" if nm == "A" else "beq", v / s)
        object.__setattr__(self, "finite", bool(np.isfinite(A).all() and np.isfinite(b).all()
                                                and np.isfinite(Aeq).all() and np.isfinite(beq).all()))
        # stacked once per region (regions outlive ticks): rows, rhs, plane mask, and the
        # violation rows where each plane row also appears negated
        A, b, Aeq, beq = self.A, self.b, self.Aeq, self.beq
        if A.shape[0] + Aeq.shape[0] == 0:  # whole space: one trivially true row
            A, b = np.zeros((1, d)), np.ones(1)
        rows = np.concatenate([A, Aeq])
        object.__setattr__(self, "_stack", (
            rows, np.concatenate([b, beq]), np.r_[np.zeros(A.shape[0], bool), np.ones(Aeq.shape[0], bool)],
            np.concatenate([rows, -Aeq]), np.concatenate([b, beq, -beq])))

    @property
    def dim(self) -> int:
        return self.A.shape[1]

    def violation(self, z: np.ndarray) -> float:
        """Largest row violation (metres for normalised rows); <= 0 inside."""
        v = [np.max(self.A @ z - self.b)] if self.A.shape[0] else [-np.inf]
        if self.Aeq.shape[0]:
            v.append(np.max(np.abs(self.Aeq @ z - self.beq)))
        return float(max(v))


@dataclass(frozen=True)
class Group:
    """Variables ``x[index]`` must lie in exactly one of ``regions``.

    ``box`` optionally bounds the convex hull of the regions, ``(lo, hi)``; the relaxation of an
    unassigned group then keeps the group inside it (a tighter, still valid, relaxation).
    """

    index: tuple
    regions: tuple
    box: tuple | None = None

    def __post_init__(self):
        object.__setattr__(self, "index", tuple(int(i) for i in self.index))
        object.__setattr__(self, "regions", tuple(self.regions))
        for r in self.regions:
            if not isinstance(r, Region) or r.dim != len(self.index):
                raise ValueError("Group.regions: each must be a Region of the group's dimension")
        if self.box is not None:
            lo, hi = (_arr(v, (len(self.index),), "Group.box") for v in self.box)
            object.__setattr__(self, "box", (lo, hi))


    @functools.cached_property
    def stacked(self):
        """All regions' rows stacked: (rows, rhs, is_plane_row, region starts (+ end),
        violation rows, their rhs, their region starts).  Cached on the group."""
        st = [r._stack for r in self.regions]
        if not st:
            d = len(self.index)
            z = np.zeros(0, int)
            return np.zeros((0, d)), np.zeros(0), np.zeros(0, bool), z, np.zeros((0, d)), np.zeros(0), z
        n = np.cumsum([0] + [t[0].shape[0] for t in st])
        nv = np.cumsum([0] + [t[3].shape[0] for t in st])
        return (np.concatenate([t[0] for t in st]), np.concatenate([t[1] for t in st]),
                np.concatenate([t[2] for t in st]), n, np.concatenate([t[3] for t in st]),
                np.concatenate([t[4] for t in st]), nv[:-1])


@dataclass(frozen=True)
class MiqpProblem:
    """``min 1/2 x'Hx + f'x  s.t.  lA <= A x <= uA, lb <= x <= ub, x[g.index] in U g.regions``."""

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray | None = None
    lA: np.ndarray | None = None
    uA: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    groups: tuple = ()

    def __post_init__(self):
        f = _arr(self.f, name="MiqpProblem.f")
        n = f.shape[0]
        object.__setattr__(self, "f", f)
        object.__setattr__(self, "H", _arr(self.H, (n, n), "MiqpProblem.H"))
        A = np.zeros((0, n)) if self.A is None else np.atleast_2d(_arr(self.A, name="MiqpProblem.A"))
        if A.shape[1] != n:
            raise ValueError(f"MiqpProblem.A: {A.shape[1]} columns, expected {n}")
        m = A.shape[0]
        object.__setattr__(self, "A", A)
        for nm, default in (("lA", -np.inf), ("uA", np.inf)):
            v = getattr(self, nm)
            object.__setattr__(self, nm, np.full(m, default) if v is None else _arr(v, (m,), nm))
        for nm, default in (("lb", -np.inf), ("ub", np.inf)):
            v = getattr(self, nm)
            object.__setattr__(self, nm, np.full(n, default) if v is None else _arr(v, (n,), nm))
        object.__setattr__(self, "groups", tuple(self.groups))
        for g in self.groups:
            if not isinstance(g, Group) or max(g.index, default=-1) >= n or min(g.index, default=0) < 0:
                raise ValueError("MiqpProblem.groups: Group with indices inside [0, n)")

    @property
    def n(self) -> int:
        return self.f.shape[0]

    def has_nan(self) -> bool:
        if not all(r.finite for g in self.groups for r in g.regions):
            return True
        bnds = np.concatenate([self.lA, self.uA, self.lb, self.ub]
                              + [b for g in self.groups if g.box for b in g.box])
        total = float(self.H.sum() + self.f.sum() + self.A.sum())  # nan/inf propagate
        return bool(np.isnan(bnds).any()) or not np.isfinite(total)

    def objective(self, x: np.ndarray) -> float:
        return float(0.5 * x @ self.H @ x + self.f @ x)

    def with_assignment(self, assignment) -> QpProblem:
        """The convex QP of one complete assignment (used by the enumerator and tests)."""
        n = self.n
        rows, lo, hi = [self.A, np.eye(n)], [self.lA, self.lb], [self.uA, self.ub]
        for g, i in zip(self.groups, assignment):
            r, S = g.regions[i], np.zeros((len(g.index), n))
            S[np.arange(len(g.index)), g.index] = 1.0
            rows += [r.A @ S, r.Aeq @ S]
            lo += [np.full(r.b.shape, -np.inf), r.beq]
            hi += [r.b, r.beq]
        return QpProblem(self.H, self.f, np.vstack(rows), np.concatenate(lo), np.concatenate(hi))

    def max_violation(self, x: np.ndarray, assignment) -> float:
        """Largest violation of the assigned regions at ``x`` (<= 0 inside)."""
        return max((g.regions[i].violation(x[list(g.index)]) for g, i in zip(self.groups, assignment)),
                   default=-np.inf)


class MiqpStatus(enum.Enum):
    OPTIMAL = "optimal"          # certified global optimum
    SOLVED = "solved"            # feasible, not certified (local solvers such as ADMM)
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    NODE_LIMIT = "node_limit"
    NUMERICAL_ERROR = "numerical_error"
    INVALID_INPUT = "invalid_input"
    UNAVAILABLE = "unavailable"


@dataclass(frozen=True)
class MiqpResult:
    status: MiqpStatus
    x: np.ndarray | None
    objective: float
    assignment: np.ndarray | None
    nodes: int = 0
    qp_solves: int = 0
    timings: dict = field(default_factory=dict)
    solver: str = ""
    message: str = ""


def _fail(status, message, solver, t0, nodes=0, qps=0) -> MiqpResult:
    return MiqpResult(status, None, np.inf, None, nodes, qps, {"total": time.perf_counter() - t0},
                      solver, message)


@dataclass(frozen=True)
class BnbSettings:
    rel_gap: float = 1e-8        # prune when bound >= incumbent - (abs_gap + rel_gap |incumbent|)
    abs_gap: float = 1e-10
    feas_tol: float = 1e-9       # a relaxed group within this of a region counts as inside
    max_nodes: int = 100000
    condense: bool = True        # eliminate equality rows once at setup
    metric_bounds: bool = True   # prune children by the quadratic-growth bound
    flat_reg: float = 1e-9       # curvature added on flat, linear-term-free directions (x max eig)
    primal_tol: float = 1e-9     # DAQP tolerance

    def __post_init__(self):
        for nm in ("rel_gap", "abs_gap", "feas_tol", "primal_tol", "flat_reg"):
            v = getattr(self, nm)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"BnbSettings.{nm} must be finite and >= 0, got {v!r}")
        if not (isinstance(self.max_nodes, int) and self.max_nodes >= 1):
            raise ValueError("BnbSettings.max_nodes must be an int >= 1")


def _check(problem: MiqpProblem):
    """(status, message) when the problem cannot be searched, else None."""
    if problem.has_nan():
        return MiqpStatus.INVALID_INPUT, "NaN or inf in problem data"
    if np.any(problem.lA > problem.uA) or np.any(problem.lb > problem.ub):
        return MiqpStatus.INFEASIBLE, "lower bound above upper bound"
    for k, g in enumerate(problem.groups):
        if not g.regions:
            return MiqpStatus.INFEASIBLE, f"group {k} has no regions"
    return None


# ---------------------------------------------------------------------------- reduced form

@dataclass
class _GroupRows:
    """One group's regions mapped to the reduced variables v (precomputed at setup)."""

    C: np.ndarray          # z = C v + c
    c: np.ndarray
    G: np.ndarray          # all region rows in v (node QPs take slices of these)
    h: np.ndarray
    lo: np.ndarray         # h on plane rows, -inf elsewhere
    sense: np.ndarray      # DAQP sense: 5 on plane rows
    starts: np.ndarray     # region i owns rows starts[i]:ends[i]
    ends: np.ndarray
    Gv: np.ndarray         # the same rows with every plane row also negated: violation = Gv v - hv
    hv: np.ndarray
    vstarts: np.ndarray    # reduceat offsets into Gv
    inv2s: np.ndarray      # per Gv row, 1 / (2 gamma' H^+ gamma) (0 where no bound)


class ReducedMiqp:
    """The condensed problem with per-region row blocks; shared by B&B and ADMM."""

    def __init__(self, problem: MiqpProblem, *, eliminate: bool = True, metric: bool = True,
                 boxes: bool = True, flat_reg: float = 1e-9):
        p = problem
        self.problem = p
        cq: CondensedQp = condense(p.H, p.f, p.A, p.lA, p.uA, p.lb, p.ub, eliminate=eliminate)
        self.cq = cq
        A, lo, hi, sense = [cq.A], [cq.lo], [cq.hi], [cq.sense]
        self.groups: list[_GroupRows] = []
        shared = {}
        for g in p.groups:
            idx = list(g.index)
            C, c = cq.Z[idx], cq.x0[idx]
            if boxes and g.box is not None:
                A.append(C)
                lo.append(g.box[0] - c)
                hi.append(g.box[1] - c)
                sense.append(np.zeros(len(idx), np.int32))
            key = id(g.regions)
            if key not in shared:  # MPFC gives every footstep the same foothold list
                shared[key] = g.stacked
            R, rb, e, starts, Rv, rbv, vstarts = shared[key]
            G, h = R @ C, rb - R @ c
            Gv, hv = Rv @ C, rbv - Rv @ c
            self.groups.append(_GroupRows(C, c, G, h, np.where(e, h, -INF), np.where(e, 5, 0).astype(np.int32),
                                          starts[:-1], starts[1:], Gv, hv, vstarts, np.zeros(len(hv))))
        if len(A) > 1:
            self.A, self.lo, self.hi = np.concatenate(A), np.concatenate(lo), np.concatenate(hi)
            self.sense = np.concatenate(sense).astype(np.int32)
        else:
            self.A, self.lo, self.hi, self.sense = cq.A, cq.lo, cq.hi, cq.sense
        if self.A.shape[0] == 0:  # DAQP wants at least one row
            self.A, self.lo, self.hi = np.zeros((1, cq.f.shape[0])), -np.ones(1), np.ones(1)
            self.sense = np.zeros(1, np.int32)
        self.metric_ok = False
        self.H = cq.H
        if cq.H.shape[0] == 0:
            return
        w, V, info = lapack.dsyev(cq.H)
        if info != 0:
            return
        top = max(float(np.abs(w).max()), 1e-300)
        pos = w > 1e-9 * top
        if not pos.all() and flat_reg > 0:
            # Flat directions without a linear term (e.g. a footstep height the cost ignores):
            # a tiny curvature there keeps DAQP on its fast path, changing the optimum by at
            # most flat_reg * top / 2 * |v_flat|^2.  Bounds then use the same curvature.
            N = V[:, ~pos]
            flat = np.abs(N.T @ cq.f) <= 1e-12 * (1.0 + np.abs(cq.f).max())
            if flat.any():
                self.H = cq.H + (flat_reg * top) * (N[:, flat] @ N[:, flat].T)
                w = w.copy()
                w[np.nonzero(~pos)[0][flat]] += flat_reg * top
                pos = w > 1e-9 * top * flat_reg
        if metric and self.groups:
            self._metric(w, V, pos)

    def _metric(self, w, V, pos):
        """Per region row, the curvature of the objective along it (see module docstring)."""
        Gall = np.concatenate([gr.Gv for gr in self.groups])
        Y = Gall @ V
        sig = (Y[:, pos] ** 2) @ (1.0 / w[pos])
        if not pos.all():
            null = (Y[:, ~pos] ** 2).sum(axis=1)
            ok = null <= 1e-14 * (Gall ** 2).sum(axis=1)
        else:
            ok = sig > 0
        inv = np.where(ok, 0.5 / np.where(ok, sig, 1.0), 0.0) * (1.0 - 1e-9)
        k = 0
        for gr in self.groups:
            gr.inv2s = inv[k:k + len(gr.hv)]
            k += len(gr.hv)
        self.metric_ok = True

    def node_qp(self, assignment):
        """Rows of the relaxation where group g is in region assignment[g] (or free if < 0)."""
        A, lo, hi, se = [self.A], [self.lo], [self.hi], [self.sense]
        for gr, i in zip(self.groups, assignment):
            if i >= 0:
                s0, s1 = gr.starts[i], gr.ends[i]
                A.append(gr.G[s0:s1])
                lo.append(gr.lo[s0:s1])
                hi.append(gr.h[s0:s1])
                se.append(gr.sense[s0:s1])
        if len(A) == 1:
            return self.A, self.lo, self.hi, self.sense
        return np.concatenate(A), np.concatenate(lo), np.concatenate(hi), np.concatenate(se)

    def solve_node(self, assignment, primal_tol=1e-9):
        """(status, v, objective incl. constant); the QP in v, one DAQP call."""
        A, lo, hi, se = self.node_qp(assignment)
        v, fv, flag, _ = _daqp_solve(self.H, self.cq.f, A, hi, lo, se, primal_tol=primal_tol)
        if flag == 1 or flag == 2:
            return QpStatus.SOLVED, v, fv + self.cq.const
        return daqp_status(flag), v, np.inf

    def violations(self, g: int, v: np.ndarray):
        """Per-row (plane rows twice, both signs) and per-region violation of group g at v."""
        gr = self.groups[g]
        r = gr.Gv @ v - gr.hv
        return r, np.maximum.reduceat(r, gr.vstarts)

    def child_bounds(self, g: int, rows_viol: np.ndarray):
        """Quadratic-growth lower bound increment for each region of group g."""
        gr = self.groups[g]
        if not self.metric_ok:
            return np.zeros(len(gr.vstarts))
        q = np.maximum(rows_viol, 0.0)
        return np.maximum.reduceat(q * q * gr.inv2s, gr.vstarts)


def _daqp_solve(*args, **kw):
    import daqp
    global _daqp_solve
    _daqp_solve = daqp.solve  # bind once: the call sits on every node's path
    return daqp.solve(*args, **kw)


# ---------------------------------------------------------------------------- branch and bound

class BranchAndBound:
    """Best-first B&B over group assignments (see module docstring)."""

    name = "bnb"

    @staticmethod
    def available() -> bool:
        try:
            import daqp  # noqa: F401
            return True
        except ImportError:
            return False

    def __init__(self, settings: BnbSettings | None = None):
        self.settings = settings or BnbSettings()
        self._bad = None
        self._red = None

    def setup(self, problem: MiqpProblem) -> None:
        t0 = time.perf_counter()
        self.problem = problem
        self._bad = _check(problem)
        self._red = None
        if self._bad is None:
            try:
                self._red = ReducedMiqp(problem, eliminate=self.settings.condense,
                                        metric=self.settings.metric_bounds,
                                        flat_reg=self.settings.flat_reg)
                if not self._red.cq.consistent:
                    self._bad = (MiqpStatus.INFEASIBLE, "equality rows inconsistent")
            except (np.linalg.LinAlgError, ValueError) as e:
                self._bad = (MiqpStatus.NUMERICAL_ERROR, f"setup: {e}")
        self._setup_time = time.perf_counter() - t0

    def solve(self) -> MiqpResult:
        t0 = time.perf_counter()
        if self._bad is not None:
            r = _fail(*self._bad, self.name, t0)
            r.timings["setup"] = self._setup_time
            return r
        s, red = self.settings, self._red
        G = len(red.groups)
        nodes = qps = 0
        st, v, J = red.solve_node((-1,) * G, s.primal_tol)
        qps += 1
        nodes += 1
        t_root = time.perf_counter() - t0
        if st is not QpStatus.SOLVED:
            status = {QpStatus.INFEASIBLE: MiqpStatus.INFEASIBLE,
                      QpStatus.UNBOUNDED: MiqpStatus.UNBOUNDED}.get(st, MiqpStatus.NUMERICAL_ERROR)
            if status is MiqpStatus.UNBOUNDED:  # relaxation unbounded: fall back to enumeration
                return self._finish(*self._enumerate(), t0, t_root)
            return _fail(status, f"root relaxation: {st.value}", self.name, t0, nodes, qps)
        UB, best_v, best_a = np.inf, None, None

        def cut():  # prune a bound at or above this
            return UB - (s.abs_gap + s.rel_gap * abs(UB)) if np.isfinite(UB) else np.inf

        # incumbent: every group in the region nearest its relaxed point
        viol = [red.violations(g, v) for g in range(G)]
        guess = tuple(int(np.argmin(rv)) for _, rv in viol)
        st2, v2, J2 = red.solve_node(guess, s.primal_tol)
        qps += 1
        if st2 is QpStatus.SOLVED:
            UB, best_v, best_a = J2, v2, guess
        # global pre-pruning of regions by the root bound
        cand = []
        for g in range(G):
            lbs = J + red.child_bounds(g, viol[g][0])
            keep = np.nonzero(lbs < cut())[0]
            if best_a is not None and best_a[g] not in keep:
                keep = np.append(keep, best_a[g])
            cand.append(keep)
        heap, counter = [], itertools.count()

        def expand(a, v, J):
            """Push children of node (a, v, J); may close the node with a leaf."""
            nonlocal UB, best_v, best_a, qps
            free = [g for g in range(G) if a[g] < 0]
            info, inside = [], {}
            for g in free:
                rows, reg = red.violations(g, v)
                c = cand[g]
                if c.size == 0:
                    return
                k = c[np.argmin(reg[c])]
                if reg[k] <= s.feas_tol:
                    inside[g] = int(k)
                info.append((g, rows, reg))
            if len(inside) == len(free):  # relaxation already feasible: its subtree is solved
                leaf = tuple(inside.get(g, a[g]) for g in range(G))
                st3, v3, J3 = red.solve_node(leaf, s.primal_tol)
                qps += 1
                if st3 is QpStatus.SOLVED:
                    if J3 < UB:
                        UB, best_v, best_a = J3, v3, leaf
                    if J3 <= J + s.abs_gap + s.rel_gap * abs(J3):
                        return
            best = None
            for g, rows, reg in info:
                c = cand[g]
                lbs = J + red.child_bounds(g, rows)[c]
                live = lbs < cut()
                key = (int(live.sum()), -float(np.min(reg[c])))
                if best is None or key < best[0]:
                    best = (key, g, c[live], lbs[live], reg[c][live])
            _, g, kids, lbs, reg = best
            for i in np.argsort(reg, kind="stable"):
                child = a[:g] + (int(kids[i]),) + a[g + 1:]
                heapq.heappush(heap, (float(lbs[i]), next(counter), child))

        expand((-1,) * G, v, J)
        limited = False
        while heap:
            lb, _, a = heapq.heappop(heap)
            if lb >= cut():
                break
            if nodes >= s.max_nodes:
                limited = True
                break
            st, v, Jn = red.solve_node(a, s.primal_tol)
            nodes += 1
            qps += 1
            if st is not QpStatus.SOLVED or Jn >= cut():
                continue
            if min(a) >= 0:
                UB, best_v, best_a = Jn, v, a
                continue
            expand(a, v, Jn)
        if best_v is None:
            status = MiqpStatus.NODE_LIMIT if limited else MiqpStatus.INFEASIBLE
            return _fail(status, "no feasible assignment", self.name, t0, nodes, qps)
        status = MiqpStatus.NODE_LIMIT if limited else MiqpStatus.OPTIMAL
        return self._finish(status, best_v, best_a, nodes, qps, t0, t_root)

    def _enumerate(self):
        red, nodes, best = self._red, 0, (np.inf, None, None)
        for a in itertools.product(*[range(len(g.regions)) for g in self.problem.groups]):
            st, v, J = red.solve_node(a, self.settings.primal_tol)
            nodes += 1
            if st is QpStatus.SOLVED and J < best[0]:
                best = (J, v, a)
        status = MiqpStatus.OPTIMAL if best[1] is not None else MiqpStatus.INFEASIBLE
        return status, best[1], best[2], nodes, nodes

    def _finish(self, status, v, a, nodes, qps, t0, t_root):
        t = {"setup": self._setup_time, "root": t_root}
        if v is None:
            return MiqpResult(status, None, np.inf, None, nodes, qps, t, self.name)
        x = self._red.cq.to_x(v)
        t["total"] = time.perf_counter() - t0
        t["search"] = t["total"] - t_root
        return MiqpResult(status, x, self.problem.objective(x), np.asarray(a, int), nodes, qps, t,
                          self.name)


# ---------------------------------------------------------------------------- reference and peers

class BruteForce:
    """Every assignment as its own convex QP (independent QP solver): the tests' reference."""

    name = "brute_force"

    def __init__(self, qp_solver: str = "proxsuite", **qp_settings):
        self.qp_solver, self.qp_settings = qp_solver, qp_settings or {"eps_abs": 1e-10}

    @staticmethod
    def available() -> bool:
        return True

    def setup(self, problem: MiqpProblem) -> None:
        self.problem = problem

    def solve(self) -> MiqpResult:
        t0 = time.perf_counter()
        p = self.problem
        bad = _check(p)
        if bad is not None:
            return _fail(*bad, self.name, t0)
        best, n = (np.inf, None, None), 0
        for a in itertools.product(*[range(len(g.regions)) for g in p.groups]):
            r = make_qp_solver(self.qp_solver, p.with_assignment(a), **self.qp_settings).solve(False)
            n += 1
            if r.status.ok and r.objective < best[0]:
                best = (r.objective, r.x, a)
        if best[1] is None:
            return _fail(MiqpStatus.INFEASIBLE, "no feasible assignment", self.name, t0, n, n)
        return MiqpResult(MiqpStatus.OPTIMAL, best[1], best[0], np.asarray(best[2]), n, n,
                          {"total": time.perf_counter() - t0}, self.name)


def big_m_rows(problem: MiqpProblem, big_m: float):
    """Thesis eq. 5.6 on ``[x; mu]``: region rows relaxed by M (1 - mu), plus sum(mu_g) = 1.

    Returns (A, lo, hi, n_binaries).
    """
    n = problem.n
    nb = sum(len(g.regions) for g in problem.groups)
    rows, lo, hi = [], [], []
    k = n
    for g in problem.groups:
        idx = list(g.index)
        one = np.zeros(n + nb)
        for r in g.regions:
            R = np.vstack([r.A, r.Aeq, -r.Aeq])
            rb = np.concatenate([r.b, r.beq, -r.beq])
            blk = np.zeros((R.shape[0], n + nb))
            blk[:, idx] = R
            blk[:, k] = big_m
            rows.append(blk)
            lo.append(np.full(len(rb), -np.inf))
            hi.append(rb + big_m)
            one[k] = 1.0
            k += 1
        rows.append(one[None])
        lo.append(np.ones(1))
        hi.append(np.ones(1))
    Ax = np.hstack([problem.A, np.zeros((problem.A.shape[0], nb))])
    A = np.vstack([Ax] + rows) if rows else Ax
    return A, np.concatenate([problem.lA] + lo), np.concatenate([problem.uA] + hi), nb


def _assignment_from_mu(problem, mu):
    out, k = [], 0
    for g in problem.groups:
        m = len(g.regions)
        out.append(int(np.argmax(mu[k:k + m])))
        k += m
    return np.asarray(out, int)


@dataclass(frozen=True)
class PeerSettings:
    big_m: float = 10.0          # thesis: 10 on normalised rows
    threads: int = 1
    mip_gap: float = 1e-9
    int_feas_tol: float = 1e-9
    feas_tol: float = 1e-9
    time_limit: float = 60.0

    def __post_init__(self):
        for nm in ("big_m", "mip_gap", "int_feas_tol", "feas_tol", "time_limit"):
            v = getattr(self, nm)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"PeerSettings.{nm} must be finite and > 0, got {v!r}")
        if not (isinstance(self.threads, int) and self.threads >= 1):
            raise ValueError("PeerSettings.threads must be an int >= 1")


class GurobiMiqp:
    """Gurobi on the big-M model.  Variables and environment are built once; ``setup`` with a
    problem of the same sizes only replaces bounds, objective and constraints."""

    name = "gurobi"

    @staticmethod
    def available() -> bool:
        try:
            import gurobipy as gp
            with gp.Env(params={"OutputFlag": 0}):
                return True
        except Exception:
            return False

    def __init__(self, settings: PeerSettings | None = None):
        self.settings = settings or PeerSettings()
        self._model, self._shape = None, None

    def setup(self, problem: MiqpProblem) -> None:
        t0 = time.perf_counter()
        self.problem = problem
        self._bad = _check(problem)
        self._err = ""
        if self._bad is None:
            try:
                self._build(problem)
            except ImportError:
                self._bad = (MiqpStatus.UNAVAILABLE, "gurobipy is not installed (pip install gurobipy)")
            except Exception as e:  # licence or size limit
                self._bad = (MiqpStatus.UNAVAILABLE, f"gurobi: {e}")
        self._setup_time = time.perf_counter() - t0

    def _build(self, p):
        import gurobipy as gp
        s = self.settings
        A, lo, hi, nb = big_m_rows(p, s.big_m)
        shape = (p.n, nb)
        if self._model is None or self._shape != shape:
            if self._model is not None:
                self._model.dispose()
                self._env.dispose()
            self._env = gp.Env(params={"OutputFlag": 0})
            m = gp.Model(env=self._env)
            for k, v in (("Threads", s.threads), ("MIPGap", s.mip_gap), ("MIPGapAbs", 1e-10),
                         ("IntFeasTol", s.int_feas_tol), ("FeasibilityTol", s.feas_tol),
                         ("OptimalityTol", 1e-9), ("TimeLimit", s.time_limit)):
                m.setParam(k, v)
            self._x = m.addMVar(p.n, lb=-gp.GRB.INFINITY)
            self._mu = m.addMVar(nb, vtype=gp.GRB.BINARY)
            self._model, self._shape, self._cons = m, shape, []
        m = self._model
        for c in self._cons:
            m.remove(c)
        self._x.lb = np.maximum(p.lb, -gp.GRB.INFINITY)
        self._x.ub = np.minimum(p.ub, gp.GRB.INFINITY)
        xv = gp.MVar.fromlist(self._x.tolist() + self._mu.tolist()) if nb else self._x
        m.setMObjective(np.pad(p.H, ((0, nb), (0, nb))) * 0.5, np.r_[p.f, np.zeros(nb)], 0.0, xv,
                        xv, xv, gp.GRB.MINIMIZE)
        eq = lo == hi
        self._cons = []
        fin_hi, fin_lo = np.isfinite(hi) & ~eq, np.isfinite(lo) & ~eq
        if eq.any():
            self._cons.append(m.addMConstr(A[eq], xv, "=", hi[eq]))
        if fin_hi.any():
            self._cons.append(m.addMConstr(A[fin_hi], xv, "<", hi[fin_hi]))
        if fin_lo.any():
            self._cons.append(m.addMConstr(A[fin_lo], xv, ">", lo[fin_lo]))
        self._nb = nb

    def solve(self) -> MiqpResult:
        t0 = time.perf_counter()
        if self._bad is not None:
            return _fail(*self._bad, self.name, t0)
        import gurobipy as gp
        m = self._model
        m.reset()
        m.optimize()
        t1 = time.perf_counter()
        timings = {"setup": self._setup_time, "solve": t1 - t0, "runtime": m.Runtime, "total": t1 - t0}
        S = gp.GRB.Status
        if m.Status in (S.INFEASIBLE, S.INF_OR_UNBD) or (m.Status == S.TIME_LIMIT and m.SolCount == 0):
            st = MiqpStatus.INFEASIBLE if m.Status != S.TIME_LIMIT else MiqpStatus.NODE_LIMIT
            return MiqpResult(st, None, np.inf, None, int(m.NodeCount), 0, timings, self.name)
        if m.SolCount == 0:
            return MiqpResult(MiqpStatus.NUMERICAL_ERROR, None, np.inf, None, 0, 0, timings, self.name,
                              f"gurobi status {m.Status}")
        x = np.array(self._x.X)
        mu = np.array(self._mu.X) if self._nb else np.zeros(0)
        st = MiqpStatus.OPTIMAL if m.Status == S.OPTIMAL else MiqpStatus.NODE_LIMIT
        return MiqpResult(st, x, self.problem.objective(x), _assignment_from_mu(self.problem, mu),
                          int(m.NodeCount), 0, timings, self.name)


class DaqpBnb:
    """DAQP's own binary branch and bound (open source) on the big-M model.

    It gets the same condensed, regularised dense QP as ``BranchAndBound`` (so the comparison
    is about the search, not the linear algebra), with binaries ``mu`` appended.  The binaries
    carry a tiny curvature eps * mu^2 that DAQP needs; with sum(mu_g) = 1 it adds the same
    constant eps * G to every integer point."""

    name = "daqp_bnb"

    @staticmethod
    def available() -> bool:
        return BranchAndBound.available()

    def __init__(self, settings: PeerSettings | None = None):
        self.settings = settings or PeerSettings()

    def setup(self, problem: MiqpProblem) -> None:
        t0 = time.perf_counter()
        self.problem, self._bad = problem, _check(problem)
        if self._bad is None:
            red = ReducedMiqp(problem, metric=False, boxes=False)
            self._red = red
            if not red.cq.consistent:
                self._bad = (MiqpStatus.INFEASIBLE, "equality rows inconsistent")
        if self._bad is None:
            M, nv = self.settings.big_m, red.cq.f.shape[0]
            nb = sum(len(g.regions) for g in problem.groups)
            rows, hi, k = [], [], nv
            one_rows = []
            for gr, g in zip(red.groups, problem.groups):
                one = np.zeros(nv + nb)
                for i in range(len(g.regions)):
                    s0, s1 = gr.vstarts[i], (gr.vstarts[i + 1] if i + 1 < len(gr.vstarts) else len(gr.hv))
                    blk = np.zeros((s1 - s0, nv + nb))
                    blk[:, :nv] = gr.Gv[s0:s1]
                    blk[:, k] = M
                    rows.append(blk)
                    hi.append(gr.hv[s0:s1] + M)
                    one[k] = 1.0
                    k += 1
                one_rows.append(one)
            base = np.zeros((red.A.shape[0], nv + nb))
            base[:, :nv] = red.A
            A = np.concatenate([base] + rows + [np.array(one_rows)])
            top = max(float(np.abs(np.diag(red.H)).max()), 1.0)
            H = np.zeros((nv + nb, nv + nb))
            H[:nv, :nv] = red.H
            H[nv:, nv:] = np.eye(nb) * 1e-8 * top
            f = np.r_[red.cq.f, np.zeros(nb)]
            nr = sum(r.shape[0] for r in rows)
            G = len(one_rows)
            bu = np.r_[np.ones(nb), red.hi, np.concatenate(hi) if rows else [], np.ones(G)]
            bl = np.r_[np.zeros(nb), red.lo, np.full(nr, -INF), np.ones(G)]
            sense = np.zeros(len(bu), np.int32)
            sense[:nb] = 16
            sense[nb:nb + red.A.shape[0]] = red.sense
            sense[-G:] = 5
            # DAQP reads leading bounds as simple bounds on the first variables: put mu first
            perm = np.r_[np.arange(nv, nv + nb), np.arange(nv)]
            self._perm, self._nv, self._nb = perm, nv, nb
            self._data = (H[np.ix_(perm, perm)], f[perm], A[:, perm], bu, bl, sense)
        self._setup_time = time.perf_counter() - t0

    def solve(self) -> MiqpResult:
        import daqp
        t0 = time.perf_counter()
        if self._bad is not None:
            return _fail(*self._bad, self.name, t0)
        y, _, flag, info = daqp.solve(*self._data, primal_tol=self.settings.feas_tol)
        t1 = time.perf_counter()
        timings = {"setup": self._setup_time, "solve": t1 - t0, "total": t1 - t0}
        p, nb = self.problem, self._nb
        if flag < 1:
            ms = {-1: MiqpStatus.INFEASIBLE}.get(int(flag), MiqpStatus.NUMERICAL_ERROR)
            return MiqpResult(ms, None, np.inf, None, int(info.get("nodes", 0)), 0, timings, self.name,
                              f"daqp exit flag {flag}")
        y = np.asarray(y)
        x = self._red.cq.to_x(y[nb:])
        return MiqpResult(MiqpStatus.OPTIMAL, x, p.objective(x), _assignment_from_mu(p, y[:nb]),
                          int(info.get("nodes", 0)), 0, timings, self.name)


MIQP_SOLVERS = {"bnb": BranchAndBound, "gurobi": GurobiMiqp, "daqp_bnb": DaqpBnb,
                "brute_force": BruteForce}


def make_miqp_solver(name: str, settings=None):
    """A solver with ``available()``, ``setup(problem)`` and ``solve() -> MiqpResult``."""
    if name not in MIQP_SOLVERS:
        raise ValueError(f"name: unknown MIQP solver {name!r}; choose from {sorted(MIQP_SOLVERS)}")
    cls = MIQP_SOLVERS[name]
    return cls() if settings is None else cls(settings)


def solve_miqp(problem: MiqpProblem, solver: str = "bnb", settings=None) -> MiqpResult:
    s = make_miqp_solver(solver, settings)
    s.setup(problem)
    return s.solve()
