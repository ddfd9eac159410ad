"""The data of the exact MIQP "each group lies in exactly one of its convex regions":
regions, groups, the problem, its status and result, and the shared input checks.

They live below every solver module (``bnb``, ``miqp_peers``, ``admm``) so that none of
them imports another to get the types; ``cfmpfc.sqp.miqp`` is the public face that
re-exports them with the solvers (see its docstring for the method).
"""
from __future__ import annotations

import enum
import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from cfmpfc.sqp.qp import QpProblem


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
        stack = (rows, np.concatenate([b, beq]), np.r_[np.zeros(A.shape[0], bool), np.ones(Aeq.shape[0], bool)],
                 np.concatenate([rows, -Aeq]), np.concatenate([b, beq, -beq]))
        for arr in stack + (self.A, self.b, self.Aeq, self.beq):
            arr.flags.writeable = False  # immutable: solvers cache work keyed on the region
        object.__setattr__(self, "_stack", stack)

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
            lo, hi = (np.array(_arr(v, (len(self.index),), "Group.box")) for v in self.box)
            lo.flags.writeable = hi.flags.writeable = False  # immutable, like the regions
            object.__setattr__(self, "box", (lo, hi))


    @functools.cached_property
    def searchable(self) -> bool:
        """Has regions, all finite, and a NaN-free box (cached: groups are immutable)."""
        return bool(self.regions) and all(r.finite for r in self.regions) and (
            self.box is None or not (np.isnan(self.box[0]).any() or np.isnan(self.box[1]).any()))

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
        out = (np.concatenate([t[0] for t in st]), np.concatenate([t[1] for t in st]),
               np.concatenate([t[2] for t in st]), n, np.concatenate([t[3] for t in st]),
               np.concatenate([t[4] for t in st]), nv[:-1])
        for arr in out:
            arr.flags.writeable = False
        return out


@dataclass(frozen=True)
class MiqpProblem:
    """``min 1/2 x'Hx + f'x + constant  s.t.  lA <= A x <= uA, lb <= x <= ub, x[g.index] in U g.regions``.

    ``constant`` changes no minimiser; it makes ``objective`` the full cost (e.g. the
    thesis's J), so that relative gaps and agreement tolerances mean what they say."""

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray | None = None
    lA: np.ndarray | None = None
    uA: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    groups: tuple = ()
    constant: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "constant", float(self.constant))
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
        total = float(self.H.sum() + self.f.sum() + self.A.sum() + self.constant)  # nan/inf propagate
        return bool(np.isnan(bnds).any()) or not np.isfinite(total)

    def objective(self, x: np.ndarray) -> float:
        return float(0.5 * x @ self.H @ x + self.f @ x) + self.constant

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
    NODE_LIMIT = "node_limit"    # node budget spent: x is the best incumbent, if any was found
    TIME_LIMIT = "time_limit"    # wall-clock budget spent: likewise
    NUMERICAL_ERROR = "numerical_error"
    INVALID_INPUT = "invalid_input"
    UNAVAILABLE = "unavailable"


# statuses of a search stopped by its budget (a real-time user takes the incumbent)
BUDGET_LIMITED = (MiqpStatus.NODE_LIMIT, MiqpStatus.TIME_LIMIT)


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
    node_retries: int = 0      # node QPs the first QP solver failed on, solved by a second one
    node_failures: int = 0     # node QPs both failed on: the result is then not OPTIMAL
    bound: float = float("nan")  # a budget-limited search: lower bound on the optimum (full objective)

    @property
    def budget_limited(self) -> bool:
        """The search stopped at its node or time budget (``x`` is the incumbent, if any)."""
        return self.status in BUDGET_LIMITED


def failed_result(status, message, solver, t0, nodes=0, qps=0) -> MiqpResult:
    return MiqpResult(status, None, np.inf, None, nodes, qps, {"total": time.perf_counter() - t0},
                      solver, message)


def check_problem(problem: MiqpProblem):
    """(status, message) when the problem cannot be searched, else None.

    Fast path first (a few calls: NaN fails every comparison, inf/NaN propagate through sums);
    only a problem failing it takes the detailed checks."""
    p = problem
    if ((p.lA <= p.uA).all() and (p.lb <= p.ub).all()
            and math.isfinite(p.H.sum() + p.f.sum() + p.A.sum() + p.constant)
            and all(g.searchable for g in p.groups)):
        return None
    if problem.has_nan():
        return MiqpStatus.INVALID_INPUT, "NaN or inf in problem data"
    if np.any(problem.lA > problem.uA) or np.any(problem.lb > problem.ub):
        return MiqpStatus.INFEASIBLE, "lower bound above upper bound"
    for k, g in enumerate(problem.groups):
        if not g.regions:
            return MiqpStatus.INFEASIBLE, f"group {k} has no regions"
    return None


__all__ = ["Region", "Group", "MiqpProblem", "MiqpStatus", "MiqpResult", "BUDGET_LIMITED",
           "check_problem", "failed_result"]
