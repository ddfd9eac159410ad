"""QP adapters behind one small interface, plus the dense condensing every engine shares.

Problem: ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u`` (a row is an equality when l == u,
bounds may be +-inf).  Each adapter follows OSQP's pattern -- ``setup`` once, ``update``
numbers per tick, ``solve`` -- and never raises on a solver failure: it returns a status.
Duals follow OSQP's sign convention, ``P x + q + A' y = 0`` (y > 0 on an active upper bound).

Why several: OSQP (ADMM, sparse, cheap low-accuracy solves), ProxSuite (proximal augmented
Lagrangian, dense or sparse backend, accurate and robust to degeneracy), DAQP (dense dual
active set, the fastest choice for the small dense problems of MPFC, tens of variables).
"""
from __future__ import annotations

import enum
import functools
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack

INF = 1e30  # what DAQP and OSQP treat as infinity


class QpStatus(enum.Enum):
    SOLVED = "solved"
    SOLVED_INACCURATE = "solved_inaccurate"
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    MAX_ITER = "max_iter"
    NUMERICAL_ERROR = "numerical_error"
    INVALID_INPUT = "invalid_input"
    NOT_SETUP = "not_setup"

    @property
    def ok(self) -> bool:
        return self in (QpStatus.SOLVED, QpStatus.SOLVED_INACCURATE)


def _dense(M) -> np.ndarray:
    return np.asarray(M.toarray() if sp.issparse(M) else M, dtype=float)


@dataclass(frozen=True)
class QpProblem:
    """``min 1/2 x'Px + q'x  s.t.  l <= A x <= u``; P, A dense arrays or scipy.sparse."""

    P: Any
    q: np.ndarray
    A: Any
    l: np.ndarray
    u: np.ndarray

    def __post_init__(self):
        n = np.shape(self.q)[0]
        if np.shape(self.P) != (n, n):
            raise ValueError(f"P: shape {np.shape(self.P)} != ({n}, {n})")
        m = np.shape(self.l)[0]
        if np.shape(self.A) != (m, n):
            raise ValueError(f"A: shape {np.shape(self.A)} != ({m}, {n})")
        if np.shape(self.u) != (m,):
            raise ValueError(f"u: shape {np.shape(self.u)} != ({m},)")

    @property
    def n(self) -> int:
        return int(np.shape(self.q)[0])

    @property
    def m(self) -> int:
        return int(np.shape(self.l)[0])

    def has_nan(self) -> bool:
        vals = [np.asarray(self.q, float), np.asarray(self.l, float), np.asarray(self.u, float)]
        for M in (self.P, self.A):
            vals.append(M.data if sp.issparse(M) else np.asarray(M, float))
        return any(np.isnan(v).any() for v in vals) or bool(np.isinf(vals[0]).any())

    def objective(self, x: np.ndarray) -> float:
        return float(0.5 * x @ (self.P @ x) + np.asarray(self.q) @ x)


@dataclass(frozen=True)
class QpResult:
    status: QpStatus
    x: np.ndarray | None
    y: np.ndarray | None
    objective: float
    iterations: int
    timings: dict
    solver: str


def _validate(settings, positive=(), nonneg=(), choices=None):
    for name in positive:
        v = getattr(settings, name)
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
            raise ValueError(f"{type(settings).__name__}.{name} must be > 0, got {v!r}")
    for name in nonneg:
        v = getattr(settings, name)
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
            raise ValueError(f"{type(settings).__name__}.{name} must be >= 0, got {v!r}")
    for name, allowed in (choices or {}).items():
        if getattr(settings, name) not in allowed:
            raise ValueError(f"{type(settings).__name__}.{name} must be one of {allowed}")


@dataclass(frozen=True)
class OsqpSettings:
    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    max_iter: int = 10000
    polishing: bool = True
    rho: float = 0.1
    verbose: bool = False

    def __post_init__(self):
        _validate(self, positive=("eps_abs", "rho", "max_iter"), nonneg=("eps_rel",))


@dataclass(frozen=True)
class ProxsuiteSettings:
    eps_abs: float = 1e-9
    eps_rel: float = 0.0
    max_iter: int = 10000
    backend: str = "dense"
    verbose: bool = False

    def __post_init__(self):
        _validate(self, positive=("eps_abs", "max_iter"), nonneg=("eps_rel",),
                  choices={"backend": ("dense", "sparse")})


@dataclass(frozen=True)
class DaqpSettings:
    primal_tol: float = 1e-9
    dual_tol: float = 1e-12
    iter_limit: int = 1000
    eps_prox: float = -1e-6  # < 0: proximal regularisation only when P is singular

    def __post_init__(self):
        _validate(self, positive=("primal_tol", "dual_tol", "iter_limit"))
        if not np.isfinite(self.eps_prox):
            raise ValueError("DaqpSettings.eps_prox must be finite")


class QpSolver:
    """Common plumbing: validation, timings and the never-raise contract."""

    name = "base"
    settings_type: type = object

    def __init__(self):
        self.problem: QpProblem | None = None
        self.settings = None
        self._invalid = False
        self._setup_time = 0.0

    def setup(self, problem: QpProblem, settings=None) -> QpStatus:
        self.settings = settings if settings is not None else self.settings_type()
        if not isinstance(self.settings, self.settings_type):
            raise ValueError(f"settings: expected {self.settings_type.__name__}")
        self.problem = problem
        self._invalid = problem.has_nan()
        t0 = time.perf_counter()
        ok = QpStatus.INVALID_INPUT
        if not self._invalid:
            try:
                self._setup()
                ok = QpStatus.SOLVED
            except Exception:  # a backend that refuses the data: report, never raise
                self._invalid = True
        self._setup_time = time.perf_counter() - t0
        return ok

    def update(self, q=None, l=None, u=None, P=None, A=None) -> None:
        """New numbers on the same structure (P and A as full matrices of the same shape)."""
        if self.problem is None:
            raise RuntimeError("update() before setup()")
        pb = self.problem
        self.problem = QpProblem(pb.P if P is None else P, pb.q if q is None else q,
                                 pb.A if A is None else A, pb.l if l is None else l,
                                 pb.u if u is None else u)
        self._invalid = self.problem.has_nan()
        if not self._invalid:
            t0 = time.perf_counter()
            try:
                self._update(q=q, l=l, u=u, P=P, A=A)
            except Exception:
                self._invalid = True
            self._setup_time = time.perf_counter() - t0

    def solve(self, warm_start: bool = True) -> QpResult:
        if self.problem is None:
            return QpResult(QpStatus.NOT_SETUP, None, None, np.inf, 0, {}, self.name)
        if self._invalid:
            return QpResult(QpStatus.INVALID_INPUT, None, None, np.inf, 0,
                            {"setup": self._setup_time, "solve": 0.0}, self.name)
        t0 = time.perf_counter()
        try:
            status, x, y, it = self._solve(warm_start)
        except Exception:
            status, x, y, it = QpStatus.NUMERICAL_ERROR, None, None, 0
        t1 = time.perf_counter()
        if x is not None and not np.all(np.isfinite(x)):
            status, x = QpStatus.NUMERICAL_ERROR, None
        obj = self.problem.objective(x) if (x is not None and status.ok) else np.inf
        return QpResult(status, x if status.ok else None, y if status.ok else None, obj, int(it),
                        {"setup": self._setup_time, "solve": t1 - t0}, self.name)

    # backends implement these
    def _setup(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def _update(self, **kw):
        self._setup()

    def _solve(self, warm_start):  # pragma: no cover - abstract
        raise NotImplementedError


class OsqpSolver(QpSolver):
    name = "osqp"
    settings_type = OsqpSettings

    def _setup(self):
        import osqp
        s, pb = self.settings, self.problem
        self._P = sp.triu(sp.csc_matrix(pb.P), format="csc")
        self._A = sp.csc_matrix(pb.A)
        self._solver = osqp.OSQP()
        self._solver.setup(self._P, np.asarray(pb.q, float), self._A,
                           np.clip(pb.l, -INF, INF), np.clip(pb.u, -INF, INF),
                           eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=int(s.max_iter),
                           polishing=s.polishing, rho=s.rho, verbose=s.verbose,
                           warm_starting=True)

    def _update(self, q=None, l=None, u=None, P=None, A=None):
        kw = {}
        if q is not None:
            kw["q"] = np.asarray(q, float)
        if l is not None:
            kw["l"] = np.clip(l, -INF, INF)
        if u is not None:
            kw["u"] = np.clip(u, -INF, INF)
        for key, M, old in (("Px", P, "_P"), ("Ax", A, "_A")):
            if M is not None:
                new = sp.triu(sp.csc_matrix(M), format="csc") if key == "Px" else sp.csc_matrix(M)
                ref = getattr(self, old)
                if new.shape != ref.shape or new.nnz != ref.nnz or \
                        not (np.array_equal(new.indices, ref.indices) and np.array_equal(new.indptr, ref.indptr)):
                    self._setup()  # sparsity changed: OSQP needs a fresh setup
                    return
                kw[key] = new.data
                setattr(self, old, new)
        if kw:
            self._solver.update(**kw)

    def _solve(self, warm_start):
        import osqp
        if not warm_start:
            self._solver.warm_start(x=np.zeros(self.problem.n), y=np.zeros(self.problem.m))
        r = self._solver.solve(raise_error=False)
        S = osqp.SolverStatus
        st = {S.OSQP_SOLVED: QpStatus.SOLVED, S.OSQP_SOLVED_INACCURATE: QpStatus.SOLVED_INACCURATE,
              S.OSQP_PRIMAL_INFEASIBLE: QpStatus.INFEASIBLE,
              S.OSQP_PRIMAL_INFEASIBLE_INACCURATE: QpStatus.INFEASIBLE,
              S.OSQP_DUAL_INFEASIBLE: QpStatus.UNBOUNDED,
              S.OSQP_DUAL_INFEASIBLE_INACCURATE: QpStatus.UNBOUNDED,
              S.OSQP_MAX_ITER_REACHED: QpStatus.MAX_ITER}.get(
            S(r.info.status_val), QpStatus.NUMERICAL_ERROR)
        return st, np.array(r.x), np.array(r.y), r.info.iter


class ProxsuiteSolver(QpSolver):
    """ProxQP; equality rows (l == u) go to its ``A x = b`` block, the rest to ``l <= C x <= u``."""

    name = "proxsuite"
    settings_type = ProxsuiteSettings

    def _setup(self):
        import proxsuite
        pb, s = self.problem, self.settings
        l, u = np.asarray(pb.l, float), np.asarray(pb.u, float)
        self._eq = l == u
        dense = s.backend == "dense"
        conv = _dense if dense else (lambda M: sp.csc_matrix(M))
        A = conv(pb.A)
        Aeq, Cin = A[self._eq], A[~self._eq]
        n, neq, nin = pb.n, int(self._eq.sum()), int((~self._eq).sum())
        mod = proxsuite.proxqp.dense if dense else proxsuite.proxqp.sparse
        self._qp = mod.QP(n, neq, nin)
        st = self._qp.settings
        st.eps_abs, st.eps_rel, st.max_iter, st.verbose = s.eps_abs, s.eps_rel, int(s.max_iter), s.verbose
        st.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        P = conv(pb.P)
        self._qp.init(P, np.asarray(pb.q, float), Aeq if neq else None, u[self._eq] if neq else None,
                      Cin if nin else None, np.clip(l[~self._eq], -1e20, 1e20) if nin else None,
                      np.clip(u[~self._eq], -1e20, 1e20) if nin else None)
        self._fresh = True

    def _update(self, q=None, l=None, u=None, P=None, A=None):
        pb = self.problem
        if (np.asarray(pb.l) == np.asarray(pb.u)).tolist() != self._eq.tolist() or P is not None \
                or A is not None:
            self._setup()  # which rows are equalities changed, or matrices: re-initialise
            return
        kw = {}
        if q is not None:
            kw["g"] = np.asarray(q, float)
        if l is not None or u is not None:
            lv, uv = np.asarray(pb.l, float), np.asarray(pb.u, float)
            if self._eq.any():
                kw["b"] = uv[self._eq]
            if (~self._eq).any():
                kw["l"] = np.clip(lv[~self._eq], -1e20, 1e20)
                kw["u"] = np.clip(uv[~self._eq], -1e20, 1e20)
        if kw:
            self._qp.update(**kw)

    def _solve(self, warm_start):
        import proxsuite
        IG = proxsuite.proxqp.InitialGuess
        self._qp.settings.initial_guess = (IG.WARM_START_WITH_PREVIOUS_RESULT if warm_start
                                           else IG.NO_INITIAL_GUESS)
        self._qp.solve()
        r = self._qp.results
        O = proxsuite.proxqp.QPSolverOutput
        st = {O.PROXQP_SOLVED: QpStatus.SOLVED,
              O.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: QpStatus.INFEASIBLE,
              O.PROXQP_PRIMAL_INFEASIBLE: QpStatus.INFEASIBLE,
              O.PROXQP_DUAL_INFEASIBLE: QpStatus.UNBOUNDED,
              O.PROXQP_MAX_ITER_REACHED: QpStatus.MAX_ITER}.get(r.info.status, QpStatus.NUMERICAL_ERROR)
        y = np.zeros(self.problem.m)
        y[self._eq] = r.y
        y[~self._eq] = r.z
        return st, np.array(r.x), y, r.info.iter


_DAQP_STATUS = {1: QpStatus.SOLVED, 2: QpStatus.SOLVED, -1: QpStatus.INFEASIBLE,
                -3: QpStatus.UNBOUNDED, -4: QpStatus.MAX_ITER}


def daqp_status(flag: int) -> QpStatus:
    return _DAQP_STATUS.get(int(flag), QpStatus.NUMERICAL_ERROR)


class DaqpSolver(QpSolver):
    """DAQP through its reusable ``Model`` workspace; cold start resets the active set."""

    name = "daqp"
    settings_type = DaqpSettings

    def _setup(self):
        import daqp
        pb, s = self.problem, self.settings
        l, u = np.asarray(pb.l, float), np.asarray(pb.u, float)
        self._sense = np.where(l == u, 5, 0).astype(np.int32)
        self._m = daqp.Model()
        self._m.settings = {"primal_tol": s.primal_tol, "dual_tol": s.dual_tol,
                            "iter_limit": int(s.iter_limit), "eps_prox": s.eps_prox}
        flag, _ = self._m.setup(_dense(pb.P), np.asarray(pb.q, float), _dense(pb.A),
                                np.clip(u, -INF, INF), np.clip(l, -INF, INF), self._sense.copy())
        if flag < 0:
            raise RuntimeError(f"daqp setup failed: {flag}")

    def _update(self, q=None, l=None, u=None, P=None, A=None):
        pb = self.problem
        sense = np.where(np.asarray(pb.l) == np.asarray(pb.u), 5, 0).astype(np.int32)
        kw = {}
        if not np.array_equal(sense, self._sense):
            self._sense = sense
            kw["sense"] = sense.copy()
        if q is not None:
            kw["f"] = np.asarray(q, float)
        if l is not None:
            kw["blower"] = np.clip(np.asarray(pb.l, float), -INF, INF)
        if u is not None:
            kw["bupper"] = np.clip(np.asarray(pb.u, float), -INF, INF)
        if P is not None:
            kw["H"] = _dense(P)
        if A is not None:
            kw["A"] = _dense(A)
        if kw and self._m.update(**kw) < 0:
            raise RuntimeError("daqp update failed")

    def _solve(self, warm_start):
        if not warm_start:
            self._m.update(sense=self._sense.copy())
        x, _, flag, info = self._m.solve()
        return daqp_status(flag), np.array(x), np.array(info["lam"]), info["iterations"]


SOLVERS = {"osqp": OsqpSolver, "proxsuite": ProxsuiteSolver, "proxsuite_dense": ProxsuiteSolver,
           "proxsuite_sparse": ProxsuiteSolver, "daqp": DaqpSolver}


def make_qp_solver(name: str, problem: QpProblem | None = None, settings=None, **overrides) -> QpSolver:
    """``make_qp_solver("daqp", problem, primal_tol=1e-8)``; keyword overrides build the settings."""
    if name not in SOLVERS:
        raise ValueError(f"name: unknown QP solver {name!r}; choose from {sorted(SOLVERS)}")
    cls = SOLVERS[name]
    if name.startswith("proxsuite_"):
        overrides.setdefault("backend", name.split("_", 1)[1])
    if settings is None:
        settings = cls.settings_type(**overrides)
    elif overrides:
        raise ValueError("settings: give either a settings object or keyword overrides")
    solver = cls()
    solver.settings = settings
    if problem is not None:
        solver.setup(problem, settings)
    return solver


# --------------------------------------------------------------------------------------
# Dense condensing, shared by the MIQP and ADMM engines.

@dataclass
class CondensedQp:
    """Equality rows eliminated once: ``x = x0 + Z v``; what is left are inequality rows.

    Why: the small MPFC QPs carry ~12 dynamics equalities; removing them at setup leaves a
    smaller, inequality-only QP that every branch-and-bound node or ADMM step reuses.
    ``consistent`` is False when the equality rows have no solution.
    """

    x0: np.ndarray
    Z: np.ndarray
    H: np.ndarray        # Z' H Z
    f: np.ndarray        # Z' (H x0 + f)
    const: float         # objective at v = 0
    A: np.ndarray        # inequality rows in v
    lo: np.ndarray
    hi: np.ndarray
    sense: np.ndarray    # 0 inequality, 5 equality (only when not condensing)
    consistent: bool = True
    extra: dict = field(default_factory=dict)
    identity: bool = False   # Z is the identity and x0 = 0 (nothing was eliminated): v is x

    def to_x(self, v: np.ndarray) -> np.ndarray:
        return np.array(v, dtype=float) if self.identity else self.x0 + self.Z @ v


@functools.lru_cache(maxsize=8)
def _eye_zeros(n: int):
    """Read-only identity and zero vector of size n, shared by every identity condensing."""
    I, z = np.eye(n), np.zeros(n)
    I.flags.writeable = z.flags.writeable = False
    return I, z


def _null_space(Aeq, beq, tol):
    """(Z, x0, consistent): null space of Aeq and the least-norm solution of Aeq x = beq.
    Householder QR (fast for these sizes); SVD when the rows are rank deficient."""
    me, n = Aeq.shape
    if me <= n:
        qr, tau, _, info = lapack.dgeqrf(Aeq.T)
        d = np.abs(qr.diagonal()[:me])
        if info == 0 and d.min() > tol * max(1.0, d.max()):
            Rt = qr[:me].T  # lower triangle of R'; the rest is ignored by dtrtrs
            y, info1 = lapack.dtrtrs(Rt, beq, lower=1)
            W = np.zeros((n, n), order="F")
            W[:, :me] = qr
            Q, _, info2 = lapack.dorgqr(W, tau, overwrite_a=1)
            if info1 == 0 and info2 == 0:
                return Q[:, me:], Q[:, :me] @ y, True  # full row rank: always consistent
    U, s, Vt = np.linalg.svd(Aeq, full_matrices=True)
    r = int((s > tol * max(1.0, s[0])).sum())
    x0 = Vt[:r].T @ ((U[:, :r].T @ beq) / s[:r])
    return Vt[r:].T, x0, bool(np.abs(Aeq @ x0 - beq).max() <= 1e-8 * (1.0 + np.abs(beq).max()))


def condense(H, f, A, lA, uA, lb, ub, *, eliminate: bool = True, tol: float = 1e-10) -> CondensedQp:
    """Bounds become rows; equality rows (lo == hi) are eliminated through a QR null space
    when ``eliminate``, else kept as DAQP equality rows (sense 5).  Infinite bounds are
    clipped to +-1e30 (DAQP's infinity).  Written with few numpy calls: at these sizes each
    call's overhead costs more than its arithmetic."""
    n = f.shape[0]
    I, z = _eye_zeros(n)
    fin = np.isfinite(lb)
    fin |= np.isfinite(ub)
    fin_b = np.flatnonzero(fin)
    rows = np.concatenate((A, I[fin_b]))
    lo = np.concatenate((lA, lb[fin_b]))
    hi = np.concatenate((uA, ub[fin_b]))
    eq = lo == hi
    if not eliminate or not eq.any():
        sense = np.zeros(eq.shape[0], np.int32)
        sense[eq] = 5
        np.maximum(lo, -INF, out=lo)
        np.minimum(hi, INF, out=hi)
        return CondensedQp(z, I, H, f, 0.0, rows, lo, hi, sense, identity=True)
    Aeq, beq = rows[eq], hi[eq]
    Z, x0, consistent = _null_space(Aeq, beq, tol)
    ne = ~eq
    Ain = rows[ne]
    Ax0 = Ain @ x0
    HZ = H @ Z
    K = Z.T @ HZ
    Hx0f = H @ x0 + f
    return CondensedQp(x0, Z, 0.5 * (K + K.T), Z.T @ Hx0f, float(x0 @ (Hx0f - 0.5 * (Hx0f - f))),
                       Ain @ Z, np.maximum(lo[ne] - Ax0, -INF), np.minimum(hi[ne] - Ax0, INF),
                       np.zeros(Ain.shape[0], np.int32), consistent)
