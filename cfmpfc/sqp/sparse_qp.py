"""Sparse QPs of fixed sparsity for SQP: set up once, then refresh numbers only.

Why not `qp.py`'s adapters: those take whole matrices and rebuild CSC (and OSQP's
triangle) on every update, which costs more than the numbers themselves at SQP sizes
(~1k variables, ~15k nonzeros). Here the pattern is fixed at setup and the caller hands
over only value arrays in its CSC order; the solver's symbolic factorisation is reused.
Variables are scaled by the Hessian's diagonal before OSQP sees them (`FixedPatternQp`). Results and statuses are `qp.py`'s `QpResult` / `QpStatus`, so
both layers speak the same language.

Released rows keep their type (OSQP): OSQP gives equality rows a 1000x larger rho, so a row
switching between equality, inequality and "no bounds" changes the KKT diagonal and costs a
second factorisation on top of the one new matrix values cost anyway. An SQP whose contact
schedule moves by a knot per tick switches dozens of rows every tick. The adapter therefore
never hands OSQP a row with both bounds infinite: such a released row gets zero
coefficients and the bounds of the type it last had (``0 = 0`` or ``-1 <= 0 <= 1``), which
imposes nothing, exactly as no bounds do, and keeps the type (``stable_types``).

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

BACKENDS = ("osqp", "proxsuite", "hpipm")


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
    rho_is_vec: bool = True           # OSQP: a 1000x rho on equality rows (a row changing
                                      # type then costs a second factorisation)
    eps_prim_inf: float = 1e-4
    eps_dual_inf: float = 1e-4
    stable_types: bool = True         # released rows keep their OSQP type (module docstring)
    column_scaling: str = "jacobi"    # "jacobi": variables scaled by 1/sqrt(P_ii); "none"
    scaling_floor: float = 1e-7       # P_ii below this (regularisation only): left unscaled
    warm_start: bool = True
    warm_start_primal: bool = False   # False: start from x = 0 (an SQP step shrinks as it
                                      # converges) and the previous duals
    hpipm_mode: str = "robust"        # HPIPM: speed_abs, speed, balance or robust ("speed"
                                      # and "balance" stall on CF-MPFC QPs: MIN_STEP)
    hpipm_mu0: float = 0.0            # HPIPM's initial barrier parameter (0: its default)
    hpipm_eq_width: float = 1e-6      # HPIPM: general equality rows as |a'x - b| <= width
                                      # (cfmpfc.sqp.ocp_qp: the interior point needs one)
    hpipm_fallback: str = "osqp"      # HPIPM: the second solver of a QP it does not
                                      # finish (cfmpfc.sqp.ocp_qp): osqp, proxsuite or none
    verbose: bool = False

    def __post_init__(self):
        if self.backend not in BACKENDS:
            raise ValueError(f"SparseQpSettings.backend: expected one of {BACKENDS}, got {self.backend!r}")
        if self.hpipm_mode not in ("speed_abs", "speed", "balance", "robust"):
            raise ValueError("SparseQpSettings.hpipm_mode: expected speed_abs, speed, balance or "
                             f"robust, got {self.hpipm_mode!r}")
        if self.hpipm_fallback not in ("proxsuite", "osqp", "none"):
            raise ValueError("SparseQpSettings.hpipm_fallback: expected proxsuite, osqp or none, "
                             f"got {self.hpipm_fallback!r}")
        if not (isinstance(self.hpipm_mu0, (int, float)) and np.isfinite(self.hpipm_mu0)
                and self.hpipm_mu0 >= 0):
            raise ValueError(f"SparseQpSettings.hpipm_mu0: expected >= 0, got {self.hpipm_mu0!r}")
        if not (isinstance(self.hpipm_eq_width, (int, float)) and 0 <= self.hpipm_eq_width < 1e-3):
            raise ValueError("SparseQpSettings.hpipm_eq_width: expected in [0, 1e-3), got "
                             f"{self.hpipm_eq_width!r}")
        if self.column_scaling not in ("jacobi", "none"):
            raise ValueError("SparseQpSettings.column_scaling: expected 'jacobi' or 'none', "
                             f"got {self.column_scaling!r}")
        for name in ("eps_abs", "rho", "sigma", "alpha", "eps_prim_inf", "eps_dual_inf",
                     "scaling_floor"):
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
        """One QP per control tick: a fixed rho (OSQP's adaptation refactorises the KKT
        system mid-solve, ~2.5 ms each at whole-body size), a termination check every 15
        iterations, at most 30 iterations and 3 Ruiz passes (OSQP redoes its equilibration
        on every matrix update: 10 passes cost ~1 ms at whole-body size, and after the
        Jacobi column scaling 3 do as well). Measured with `cfmpfc profile sqp`: the plan
        walks at the commanded speed."""
        base = dict(adaptive_rho=False, rho=0.1, check_termination=15, max_iter=30, scaling=3)
        base.update(kw)
        return cls(**base)

    @classmethod
    def exact(cls, **kw) -> "SparseQpSettings":
        """The structure-exploiting interior point (`cfmpfc.sqp.ocp_qp`): every QP to
        HPIPM residuals of 1e-7, general equalities within 1e-6 (the sparse QP's own
        residuals then stay at or below 1e-6; the profiles measure them), at most 50
        iterations."""
        base = dict(backend="hpipm", eps_abs=1e-7, eps_rel=0.0, max_iter=50)
        base.update(kw)
        return cls(**base)

    @classmethod
    def fallback_of(cls, hpipm: "SparseQpSettings") -> "SparseQpSettings":
        """The second solver of an HPIPM QP (``hpipm.hpipm_fallback``), held to a tenth of
        the residual HPIPM's answers must meet (`cfmpfc.sqp.ocp_qp.HpipmQp.residual_tol`),
        with the same column scaling and no warm start (the QPs it gets are unrelated).
        Measured on the CF-MPFC QPs HPIPM stalls on: OSQP (polished) solves the feasible
        ones in 400-700 iterations; ProxSuite in 20-30, each ~5x dearer, and only with
        infeasibility tolerances of 1e-6 (at its default 1e-4 it calls a feasible,
        degenerate one infeasible). The caps bound the time spent on infeasible QPs (the
        touchdown QPs of a measured state, which no solver solves: 1000 OSQP iterations,
        about 60 ms, against 250 ms for 4000)."""
        tol = 0.1 * max(hpipm.eps_abs, hpipm.hpipm_eq_width)
        kw = dict(eps_abs=tol, eps_rel=0.0, column_scaling=hpipm.column_scaling,
                  scaling_floor=hpipm.scaling_floor, warm_start=False)
        if hpipm.hpipm_fallback == "osqp":
            return cls.accurate(max_iter=1000, **kw)
        return cls.accurate(backend="proxsuite", max_iter=200, eps_prim_inf=1e-6,
                            eps_dual_inf=1e-6, **kw)

    @classmethod
    def accurate(cls, **kw) -> "SparseQpSettings":
        base = dict(eps_abs=1e-8, eps_rel=1e-8, max_iter=20000, polishing=True,
                    check_termination=25, adaptive_rho_interval=0)
        base.update(kw)
        return cls(**base)


class FixedPatternQp:
    """min 1/2 x'Px + q'x s.t. l <= Ax <= u with P (upper triangle) and A CSC of fixed
    pattern; `update` takes value arrays in the CSC ``data`` order. The matrices passed in
    are only read (their patterns); values are copied.

    Column scaling (``column_scaling="jacobi"``): the backend solves for x~ = x / d with
    d_i = 1 / sqrt(P_ii), recomputed whenever P changes; a variable without curvature
    (P_ii below ``scaling_floor``: regularisation only, e.g. a footstep height no cost
    term sees) keeps d_i = 1, since its scale is unknown and a large d_i would weaken
    the equalities it appears in. Why: in a
    Gauss-Newton QP of a robot the curvature differs by five orders of magnitude between
    states (weights ~1) and forces or torques (weights ~1e-5); OSQP's Ruiz equilibration
    of the KKT matrix does not undo that, and at a real-time budget of ~45 ADMM iterations
    the unscaled step is off by ~95 % against ~5 % scaled (whole-body Cassie QPs).
    Multipliers are unchanged by a column scaling, so dual warm starts carry over."""

    def __init__(self, P: sp.csc_matrix, q, A: sp.csc_matrix, l, u,
                 settings: SparseQpSettings | None = None):
        self.settings = settings or SparseQpSettings()
        if self.settings.backend == "hpipm":
            raise ValueError("FixedPatternQp: backend 'hpipm' needs the stage structure; "
                             "use cfmpfc.sqp.ocp_qp.HpipmQp")
        self.n, self.m = P.shape[0], A.shape[0]
        self.P = sp.csc_matrix((P.data.copy(), P.indices.copy(), P.indptr.copy()), shape=P.shape)
        self.A = sp.csc_matrix((A.data.copy(), A.indices.copy(), A.indptr.copy()), shape=A.shape)
        self._Pu, self._Au = P.data.astype(float).copy(), A.data.astype(float).copy()
        self._qu = np.asarray(q, float).copy()
        self._pcol = np.repeat(np.arange(self.n), np.diff(P.indptr))
        self._acol = np.repeat(np.arange(self.n), np.diff(A.indptr))
        self._pdiag = np.flatnonzero(P.indices == self._pcol)
        self._diag_cols = self._pcol[self._pdiag]
        self.d = np.ones(self.n)
        self._rescale()
        self._row_of_nz = A.indices
        self._eq_kind = np.ones(self.m, bool)      # type of each row when last bound
        self._released = np.zeros(self.m, bool)
        self._setup_s = 0.0
        t0 = time.perf_counter()
        if self.settings.backend == "osqp":
            self._setup_osqp(l, u)
        else:
            self._setup_prox(l, u)
        self._setup_s = time.perf_counter() - t0

    # -- scaling -------------------------------------------------------------------------
    def _rescale(self) -> bool:
        """Recompute d from the current P; True if it changed."""
        if self.settings.column_scaling == "none":
            return False
        diag = np.zeros(self.n)
        diag[self._diag_cols] = self._Pu[self._pdiag]
        floor = self.settings.scaling_floor
        d = np.where(diag >= floor, 1.0 / np.sqrt(np.maximum(diag, floor)), 1.0)
        changed = not np.array_equal(d, self.d)
        self.d = d
        return changed

    def _scaled_P(self):
        return self._Pu * self.d[self.P.indices] * self.d[self._pcol]

    def _scaled_A(self):
        Ax = self._Au * self.d[self._acol]
        if self._released.any():
            Ax = np.where(self._released[self._row_of_nz], 0.0, Ax)
        return Ax

    # -- OSQP ----------------------------------------------------------------------------
    def _setup_osqp(self, l, u):
        import osqp
        s = self.settings
        l, u = self._stabilise(np.asarray(l, float), np.asarray(u, float))
        self.P.data[:] = self._scaled_P()
        self.A.data[:] = self._scaled_A()
        self._osqp = osqp.OSQP()
        self._osqp.setup(self.P, self.d * self._qu, self.A, l, u, eps_abs=s.eps_abs,
                         eps_rel=s.eps_rel, max_iter=s.max_iter, polishing=s.polishing,
                         rho=s.rho, sigma=s.sigma, alpha=s.alpha, adaptive_rho=s.adaptive_rho,
                         adaptive_rho_interval=s.adaptive_rho_interval,
                         check_termination=s.check_termination, scaling=s.scaling,
                         rho_is_vec=s.rho_is_vec, eps_prim_inf=s.eps_prim_inf,
                         eps_dual_inf=s.eps_dual_inf, warm_starting=s.warm_start,
                         verbose=s.verbose)
        S = osqp.SolverStatus
        self._status = {S.OSQP_SOLVED: QpStatus.SOLVED,
                        S.OSQP_SOLVED_INACCURATE: QpStatus.SOLVED_INACCURATE,
                        S.OSQP_PRIMAL_INFEASIBLE: QpStatus.INFEASIBLE,
                        S.OSQP_PRIMAL_INFEASIBLE_INACCURATE: QpStatus.INFEASIBLE,
                        S.OSQP_DUAL_INFEASIBLE: QpStatus.UNBOUNDED,
                        S.OSQP_DUAL_INFEASIBLE_INACCURATE: QpStatus.UNBOUNDED,
                        S.OSQP_MAX_ITER_REACHED: QpStatus.MAX_ITER}

    def _stabilise(self, l, u):
        """OSQP bounds with released rows type-stable (module docstring); sets the mask
        of released rows whose coefficients `_scaled_A` zeroes."""
        l, u = np.clip(l, -INF, INF), np.clip(u, -INF, INF)
        if not self.settings.stable_types:
            return l, u
        released = (l <= -INF) & (u >= INF)
        bound = ~released
        self._eq_kind[bound] = (u[bound] - l[bound]) < 1e-9
        eq = released & self._eq_kind
        ineq = released & ~self._eq_kind
        l, u = l.copy(), u.copy()
        l[eq] = u[eq] = 0.0
        l[ineq], u[ineq] = -1.0, 1.0
        self._released = released
        return l, u

    # -- ProxSuite (all rows as l <= Cx <= u, so switching a row between equality and
    #    inequality never changes the structure) -----------------------------------------
    def _setup_prox(self, l, u):
        import proxsuite
        s = self.settings
        self._full, self._full_map = _symmetric(self.P)              # ProxSuite wants all of H
        self._full.data[:] = self._scaled_P()[self._full_map]
        self.A.data[:] = self._scaled_A()
        self._qp = proxsuite.proxqp.sparse.QP(self.n, 0, self.m)
        st = self._qp.settings
        st.eps_abs, st.eps_rel, st.max_iter, st.verbose = s.eps_abs, s.eps_rel, s.max_iter, s.verbose
        st.eps_primal_inf, st.eps_dual_inf = s.eps_prim_inf, s.eps_dual_inf
        # warm_start False: every solve from scratch (the HPIPM fallback: its QPs are unrelated,
        # and a start from an infeasible QP's result has been seen to hang ProxSuite)
        G = proxsuite.proxqp.InitialGuess
        st.initial_guess = G.WARM_START_WITH_PREVIOUS_RESULT if s.warm_start else G.NO_INITIAL_GUESS
        self._qp.init(self._full, self.d * self._qu, None, None, self.A,
                      np.clip(l, -1e20, 1e20), np.clip(u, -1e20, 1e20))
        O = proxsuite.proxqp.QPSolverOutput
        self._status = {O.PROXQP_SOLVED: QpStatus.SOLVED,
                        O.PROXQP_PRIMAL_INFEASIBLE: QpStatus.INFEASIBLE,
                        O.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: QpStatus.INFEASIBLE,
                        O.PROXQP_DUAL_INFEASIBLE: QpStatus.UNBOUNDED,
                        O.PROXQP_MAX_ITER_REACHED: QpStatus.MAX_ITER}

    def update(self, Px=None, q=None, Ax=None, l=None, u=None) -> None:
        t0 = time.perf_counter()
        if (l is None) != (u is None):
            raise ValueError("FixedPatternQp.update: give l and u together")
        if Px is not None:
            self._Pu = np.array(Px, float)
        if q is not None:
            self._qu = np.array(q, float)
        if Ax is not None:
            self._Au = np.array(Ax, float)
        rescaled = self._rescale() if Px is not None else False
        new_P = Px is not None
        new_q = q is not None or rescaled
        new_A = Ax is not None or rescaled
        if self.settings.backend == "osqp":
            kw = {}
            if l is not None:
                before = self._released
                kw["l"], kw["u"] = self._stabilise(np.asarray(l, float), np.asarray(u, float))
                new_A = new_A or not np.array_equal(before, self._released)
            if new_q:
                kw["q"] = self.d * self._qu
            if new_P:
                kw["Px"] = self._scaled_P()
            if new_A:
                kw["Ax"] = self._scaled_A()
            self._osqp.update(**kw)
        else:
            kw = {}
            if new_P:
                self._full.data[:] = self._scaled_P()[self._full_map]
                kw["H"] = self._full
            if new_A:
                self.A.data[:] = self._scaled_A()
                kw["C"] = self.A
            if new_q:
                kw["g"] = self.d * self._qu
            if l is not None:
                kw["l"] = np.clip(l, -1e20, 1e20)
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
                x, y, it = self.d * np.array(r.x), np.array(r.y), int(r.info.iter)
            else:
                self._qp.solve()
                r = self._qp.results
                status = self._status.get(r.info.status, QpStatus.NUMERICAL_ERROR)
                x, y, it = self.d * np.array(r.x), np.array(r.z), int(r.info.iter)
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
