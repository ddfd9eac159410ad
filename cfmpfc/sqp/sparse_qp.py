"""Sparse QPs of fixed sparsity for SQP: set up once, then refresh numbers only.

Why not `qp.py`'s adapters: those take whole matrices and rebuild CSC (and OSQP's
triangle) on every update, which costs more than the numbers themselves at SQP sizes
(~1k variables, ~15k nonzeros). Here the caller owns the CSC arrays, writes new values
into their ``data`` and hands over only the value arrays; the solver's symbolic
factorisation is reused. Results and statuses are `qp.py`'s `QpResult` / `QpStatus`, so
both layers speak the same language.

Presets: :meth:`SparseQpSettings.real_time` (OSQP at 1e-3 accuracy, no polishing, few
iterations: one real-time iteration per control tick) and :meth:`SparseQpSettings.accurate`
(tight tolerances and polishing: solve-to-tolerance).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from cfmpfc.sqp.qp import INF, QpResult, QpStatus

BACKENDS = ("osqp", "proxsuite")


@dataclass(frozen=True)
class SparseQpSettings:
    """Options of the fixed-pattern QP backends (OSQP's names; ProxSuite uses eps_*)."""

    backend: str = "osqp"
    eps_abs: float = 1e-3
    eps_rel: float = 1e-3
    max_iter: int = 50
    polishing: bool = False
    rho: float = 0.1
    sigma: float = 1e-6
    alpha: float = 1.6
    adaptive_rho: bool = True
    adaptive_rho_interval: int = 25
    check_termination: int = 5
    scaling: int = 10
    warm_start: bool = True
    warm_start_primal: bool = False   # False: start from x = 0 (an SQP step shrinks as it
                                      # converges) and the previous duals
    verbose: bool = False

    def __post_init__(self):
        if self.backend not in BACKENDS:
            raise ValueError(f"SparseQpSettings.backend: expected one of {BACKENDS}, got {self.backend!r}")
        for name in ("eps_abs", "rho", "sigma", "alpha"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"SparseQpSettings.{name}: expected > 0, got {v!r}")
        if not (np.isfinite(self.eps_rel) and self.eps_rel >= 0):
            raise ValueError(f"SparseQpSettings.eps_rel: expected >= 0, got {self.eps_rel!r}")
        if not 0 < self.alpha < 2:
            raise ValueError(f"SparseQpSettings.alpha: expected in (0, 2), got {self.alpha!r}")
        for name in ("max_iter", "adaptive_rho_interval", "check_termination", "scaling"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= (1 if name == "max_iter" else 0)):
                raise ValueError(f"SparseQpSettings.{name}: expected a non-negative int, got {v!r}")

    @classmethod
    def real_time(cls, **kw) -> "SparseQpSettings":
        return cls(**kw)

    @classmethod
    def accurate(cls, **kw) -> "SparseQpSettings":
        base = dict(eps_abs=1e-8, eps_rel=1e-8, max_iter=20000, polishing=True,
                    check_termination=25, adaptive_rho_interval=0)
        base.update(kw)
        return cls(**base)


class FixedPatternQp:
    """min 1/2 x'Px + q'x s.t. l <= Ax <= u with P (upper triangle) and A CSC of fixed
    pattern; `update` takes value arrays in the CSC ``data`` order."""

    def __init__(self, P: sp.csc_matrix, q, A: sp.csc_matrix, l, u,
                 settings: SparseQpSettings | None = None):
        self.settings = settings or SparseQpSettings()
        self.n, self.m = P.shape[0], A.shape[0]
        self.P, self.A = P, A
        self._setup_s = 0.0
        t0 = time.perf_counter()
        if self.settings.backend == "osqp":
            self._setup_osqp(q, l, u)
        else:
            self._setup_prox(q, l, u)
        self._setup_s = time.perf_counter() - t0

    # -- OSQP ----------------------------------------------------------------------------
    def _setup_osqp(self, q, l, u):
        import osqp
        s = self.settings
        self._osqp = osqp.OSQP()
        self._osqp.setup(self.P, np.asarray(q, float), self.A, np.clip(l, -INF, INF),
                         np.clip(u, -INF, INF), eps_abs=s.eps_abs, eps_rel=s.eps_rel,
                         max_iter=s.max_iter, polishing=s.polishing, rho=s.rho, sigma=s.sigma,
                         alpha=s.alpha, adaptive_rho=s.adaptive_rho,
                         adaptive_rho_interval=s.adaptive_rho_interval,
                         check_termination=s.check_termination, scaling=s.scaling,
                         warm_starting=s.warm_start, verbose=s.verbose)
        S = osqp.SolverStatus
        self._status = {S.OSQP_SOLVED: QpStatus.SOLVED,
                        S.OSQP_SOLVED_INACCURATE: QpStatus.SOLVED_INACCURATE,
                        S.OSQP_PRIMAL_INFEASIBLE: QpStatus.INFEASIBLE,
                        S.OSQP_PRIMAL_INFEASIBLE_INACCURATE: QpStatus.INFEASIBLE,
                        S.OSQP_DUAL_INFEASIBLE: QpStatus.UNBOUNDED,
                        S.OSQP_DUAL_INFEASIBLE_INACCURATE: QpStatus.UNBOUNDED,
                        S.OSQP_MAX_ITER_REACHED: QpStatus.MAX_ITER}

    # -- ProxSuite (all rows as l <= Cx <= u, so switching a row between equality and
    #    inequality never changes the structure) -----------------------------------------
    def _setup_prox(self, q, l, u):
        import proxsuite
        s = self.settings
        self._full, self._full_map = _symmetric(self.P)              # ProxSuite wants all of H
        self._qp = proxsuite.proxqp.sparse.QP(self.n, 0, self.m)
        st = self._qp.settings
        st.eps_abs, st.eps_rel, st.max_iter, st.verbose = s.eps_abs, s.eps_rel, s.max_iter, s.verbose
        st.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._qp.init(self._full, np.asarray(q, float), None, None, self.A,
                      np.clip(l, -1e20, 1e20), np.clip(u, -1e20, 1e20))
        O = proxsuite.proxqp.QPSolverOutput
        self._status = {O.PROXQP_SOLVED: QpStatus.SOLVED,
                        O.PROXQP_PRIMAL_INFEASIBLE: QpStatus.INFEASIBLE,
                        O.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: QpStatus.INFEASIBLE,
                        O.PROXQP_DUAL_INFEASIBLE: QpStatus.UNBOUNDED,
                        O.PROXQP_MAX_ITER_REACHED: QpStatus.MAX_ITER}

    def update(self, Px=None, q=None, Ax=None, l=None, u=None) -> None:
        t0 = time.perf_counter()
        if self.settings.backend == "osqp":
            kw = {}
            if q is not None:
                kw["q"] = q
            if l is not None:
                kw["l"] = np.clip(l, -INF, INF)
            if u is not None:
                kw["u"] = np.clip(u, -INF, INF)
            if Px is not None:
                kw["Px"] = Px
            if Ax is not None:
                kw["Ax"] = Ax
            self._osqp.update(**kw)
        else:
            kw = {}
            if Px is not None:
                self._full.data[:] = Px[self._full_map]
                kw["H"] = self._full
            if Ax is not None:
                self.A.data[:] = Ax
                kw["C"] = self.A
            if q is not None:
                kw["g"] = q
            if l is not None:
                kw["l"] = np.clip(l, -1e20, 1e20)
            if u is not None:
                kw["u"] = np.clip(u, -1e20, 1e20)
            self._qp.update(**kw, update_preconditioner=True)
        self._setup_s = time.perf_counter() - t0

    def solve(self, y0: np.ndarray | None = None) -> QpResult:
        """Solve; ``y0`` replaces the dual warm start (e.g. shifted multipliers)."""
        t0 = time.perf_counter()
        try:
            if self.settings.backend == "osqp":
                if y0 is not None:
                    self._osqp.warm_start(x=np.zeros(self.n), y=np.asarray(y0, float))
                elif self.settings.warm_start and not self.settings.warm_start_primal:
                    self._osqp.warm_start(x=np.zeros(self.n))
                r = self._osqp.solve(raise_error=False)
                import osqp
                status = self._status.get(osqp.SolverStatus(r.info.status_val),
                                          QpStatus.NUMERICAL_ERROR)
                x, y, it = np.array(r.x), np.array(r.y), int(r.info.iter)
            else:
                self._qp.solve()
                r = self._qp.results
                status = self._status.get(r.info.status, QpStatus.NUMERICAL_ERROR)
                x, y, it = np.array(r.x), np.array(r.z), int(r.info.iter)
        except Exception:  # a backend failure is a status, never an exception
            status, x, y, it = QpStatus.NUMERICAL_ERROR, None, None, 0
        if x is not None and not np.all(np.isfinite(x)):
            status = QpStatus.NUMERICAL_ERROR
        ok = status.ok or (status is QpStatus.MAX_ITER and x is not None)  # inexact, usable
        obj = float("nan")
        return QpResult(status, x if ok else None, y if ok else None, obj, it,
                        {"setup": self._setup_s, "solve": time.perf_counter() - t0},
                        self.settings.backend)


def _symmetric(upper: sp.csc_matrix) -> tuple[sp.csc_matrix, np.ndarray]:
    """The full symmetric CSC matrix of an upper triangle, and for each of its nonzeros the
    index of its value in ``upper.data`` (built from indices, so zeros never drop out)."""
    up = upper.tocoo()                       # keeps the CSC data order
    idx = np.arange(up.nnz)
    off = up.row != up.col
    rows = np.concatenate([up.row, up.col[off]])
    cols = np.concatenate([up.col, up.row[off]])
    tag = sp.csc_matrix((np.concatenate([idx, idx[off]]) + 1.0, (rows, cols)), shape=upper.shape)
    tag.sort_indices()
    mapping = tag.data.astype(int) - 1
    full = sp.csc_matrix((upper.data[mapping], tag.indices, tag.indptr), shape=upper.shape)
    return full, mapping


__all__ = ["SparseQpSettings", "FixedPatternQp", "BACKENDS"]
