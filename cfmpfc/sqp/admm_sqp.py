"""SQP whose subproblems carry a non-convex set membership, solved by Algorithm 3 (thesis 8.26-8.27).

Each SQP iteration linearises the NLP exactly as `cfmpfc.sqp.sqp.SqpSolver` does; the QP
subproblem (8.27) additionally asks ``z_g + d_g`` to lie in a union of convex regions for
every group g (footsteps). It is solved with thesis algorithm 3 over the sparse QP:

  1. the QP with the membership rows open (``x_0 = z_0``, ``w_0 = 0``);
  2. ``m`` ADMM iterations (8.5): z <- project(z_g + d_g + w), w <- w + (z_g + d_g) - z,
     d <- argmin QP + rho/2 sum_g |W_g (z_g + d_g - z + w)|^2 (the penalty is the
     diagonal rho W'W added to P's diagonal and a linear term: same sparsity);
     ``m = 0`` (the thesis choice) skips this: solve, project, polish;
  3. projection of the final ``z_g + d_g`` (the weighted norm of `AdmmSettings.weights`,
     the diagonal of W'W), then the polishing QP with every group restricted to its chosen
     region: the NLP writes that region's halfspaces and plane into fixed row slots (same
     pattern, only values and bounds change).

Polish cost and accuracy (the thesis needed 1000 OSQP iterations here and calls it its
bottleneck). (i) No refactorisation: the polish differs from step 1 in bounds only. Box
footholds are bounds on the identity rows of each footstep; the height row is an equality
in both QPs (step 1 holds the iterate's height, `open_bounds(current)`, the polish the
foothold's plane), because a row changing type makes OSQP refactorise its KKT system
(`cfmpfc.sqp.sparse_qp`) and because equality rows get OSQP's 1000x larger rho, which
makes the height converge in tens rather than a thousand iterations. (ii) The polish runs
on the same OSQP workspace, warm-started from step 1's primal and dual solution, at
real-time accuracy (``polish_eps`` 1e-3, at most ``polish_max_iter`` iterations, OSQP's
active-set polishing off by default: ``polish_active_set``). (iii) Membership is then
made exact: each group whose polished point still violates its rows is replaced by its
weighted projection onto them (a clip for boxes, else a 3-variable QP solved by DAQP;
`_enforce`). The correction is reported (``last.correction``; `cfmpfc profile cfmpfc`
prints its mean and maximum per scene) and so is the violation after it
(``last.violation``, 0 up to round-off); a step whose violation still exceeds
``membership_tol`` is reported as a failed QP. The rows the correction perturbs
(touchdown equalities, by the same amount) are restored by the next iterations.
When step 1's points already lie in their chosen regions up to ``skip_polish_tol`` (1 mm;
0 makes this exact: a convex QP whose optimum satisfies the added rows keeps that optimum)
the polishing QP is skipped and only the membership correction applied (m = 0 only).

Robot-agnostic by contract (imports nothing of models or terrain): the NLP provides
``membership`` (a :class:`Membership`), ``group_points(z)``, ``restrict(regions | None)``
and ``restriction_values()``; the caller provides the projector
``project(points (G, d)) -> (points, regions)`` as in `cfmpfc.sqp.admm`.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from cfmpfc.sqp.admm import AdmmSettings
from cfmpfc.sqp.ocp_qp import HpipmQp
from cfmpfc.sqp.qp import QpResult, QpStatus
from cfmpfc.sqp.sparse_qp import FixedPatternQp, SparseQpSettings
from cfmpfc.sqp.sqp import SqpResult, SqpSettings, SqpSolver

Projector = Callable[[np.ndarray], tuple]


@dataclass(frozen=True)
class Membership:
    """Where the set membership lives: group step / iterate indices (G, d) of Euclidean
    variables, the slot rows of the convex restriction and their Jacobian nonzeros."""

    steps: np.ndarray
    values: np.ndarray
    rows: slice
    nnz: np.ndarray


@dataclass(frozen=True)
class AdmmSqpSettings:
    """ADMM inside SQP. ``admm``: m (iterations), rho, W'W diagonal (thesis: 0, 0.1,
    (0.3, 1, 0.3)). ``polish_eps`` / ``polish_max_iter``: accuracy and budget of the
    polishing QP. ``membership_tol``: the largest membership-row violation of a polished
    step that counts as inside.

    Real-time defaults (one SQP iteration per tick): 20 OSQP iterations for step 1 and 20
    for the polish, rho 0.03 rather than the whole-body preset's 0.1 (the footstep,
    touchdown and ALIP rows converge better at this budget; chosen on the open-loop
    rollouts over stones and blocks of `tests/control/test_cfmpfc.py`)."""

    sqp: SqpSettings = field(default_factory=lambda: SqpSettings(
        max_iter=1, qp=SparseQpSettings.real_time(rho=0.03, max_iter=20, check_termination=20)))
    admm: AdmmSettings = field(default_factory=AdmmSettings)
    polish_eps: float = 1e-3
    polish_max_iter: int = 20
    membership_tol: float = 1e-3
    skip_polish_tol: float = 1e-3
    polish_active_set: bool = False       # OSQP's active-set polish inside the polishing QP

    def __post_init__(self):
        if not isinstance(self.sqp, SqpSettings):
            raise ValueError("AdmmSqpSettings.sqp: expected SqpSettings")
        if not isinstance(self.admm, AdmmSettings):
            raise ValueError("AdmmSqpSettings.admm: expected AdmmSettings")
        if not (isinstance(self.skip_polish_tol, (int, float)) and 0 <= self.skip_polish_tol < np.inf):
            raise ValueError(f"AdmmSqpSettings.skip_polish_tol: expected >= 0, got {self.skip_polish_tol!r}")
        for name in ("polish_eps", "membership_tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"AdmmSqpSettings.{name}: expected > 0, got {v!r}")
        if not (isinstance(self.polish_max_iter, int) and self.polish_max_iter >= 1):
            raise ValueError("AdmmSqpSettings.polish_max_iter: expected an int >= 1")


@dataclass
class AdmmStep:
    """What the last subproblem did."""

    regions: tuple | None = None
    residuals: list = field(default_factory=list)    # weighted |x_g - z_g| per ADMM iteration
    violation: float = np.nan                        # membership violation of the polished step
    correction: float = 0.0                           # largest exact-membership correction
    violation_before: float = np.nan                  # membership violation before it [m]
    unconstrained_violation: float = np.nan            # of step 1's point w.r.t. its region
    polished: bool = True                              # False: step 1 was already a member
    projected: np.ndarray | None = None               # projection of the unconstrained step
    initial_step: np.ndarray | None = None            # d of step 1 (no membership)
    qp_iterations: tuple = ()
    message: str = ""


class _Recorder:
    """The NLP seen by SqpSolver: remembers the iterate of the last linearisation."""

    def __init__(self, nlp):
        self.nlp, self.structure, self.z = nlp, nlp.structure, None

    def evaluate(self, z, out, derivatives=True):
        if derivatives:
            self.z = z
        self.nlp.evaluate(z, out, derivatives)

    def retract(self, z, dz):
        return self.nlp.retract(z, dz)


class AdmmSqpSolver(SqpSolver):
    """`SqpSolver` with algorithm 3 as its QP step; ``project`` set per tick."""

    def __init__(self, nlp, settings: AdmmSqpSettings | None = None, project: Projector | None = None):
        self.admm_settings = settings or AdmmSqpSettings()
        sq = self.admm_settings.sqp
        # the first QP is always given its dual guess (x reset to 0 there), so the
        # workspace may keep its primal: the polish then starts from the first QP's solution
        sq = dataclasses.replace(sq, qp=dataclasses.replace(sq.qp, warm_start=True,
                                                            warm_start_primal=True))
        self.inner = nlp
        super().__init__(_Recorder(nlp), sq, stages=getattr(nlp, "stages", None)
                         if sq.qp.backend == "hpipm" else None)
        self.project = project
        m = nlp.membership
        self._rows = np.arange(m.rows.start, m.rows.stop)
        self._slot_csc = np.argsort(self._aperm)[m.nnz]
        s = self.structure
        pos = {int(col): i for i, col in enumerate(np.ravel(m.steps))}
        self._slot_row = s.con_rows[m.nnz] - m.rows.start
        self._slot_var = np.array([pos[int(c)] for c in s.con_cols[m.nnz]])
        self._gdiag = self._pdiag_of(np.ravel(m.steps))
        self._W = np.asarray(self.admm_settings.admm.weights, float)
        if self._W.shape != (m.steps.shape[1],):
            raise ValueError("AdmmSqpSettings.admm.weights: one weight per group coordinate")
        self.last = AdmmStep()
        self._t_proj = 0.0
        self._y_prev = None

    def _pdiag_of(self, cols):
        """Positions of P's diagonal entries (cols, cols) in its CSC data."""
        P = self.P
        out = []
        for c in cols:
            lo, hi = P.indptr[c], P.indptr[c + 1]
            out.append(lo + int(np.flatnonzero(P.indices[lo:hi] == c)[0]))
        return np.array(out)

    # -- algorithm 3 on one linearisation ---------------------------------------------
    def _qp_solve(self, Px, q, Ax, l, u, y0=None):
        st = self.admm_settings
        t_proj = 0.0
        self.last = info = AdmmStep()
        try:
            if self.project is None:
                raise RuntimeError("no projector set")
            rows = self._rows
            steps = self.inner.membership.steps
            zg = np.asarray(self.inner.group_points(self._fn_z()), float)
            l0, u0 = l.copy(), u.copy()
            if hasattr(self.inner, "open_bounds"):   # released rows that keep their type
                c_now = np.bincount(self._slot_row, Ax[self._slot_csc] * zg.ravel()[self._slot_var],
                                    minlength=len(rows))
                lo_o, hi_o = self.inner.open_bounds(c_now)
                l0[rows], u0[rows] = lo_o - c_now, hi_o - c_now
            else:
                l0[rows], u0[rows] = -np.inf, np.inf
            if y0 is None or len(y0) != len(l):
                y0 = self._y_prev if self._y_prev is not None and len(self._y_prev) == len(l) \
                    else np.zeros(len(l))
            res = super()._qp_solve(Px, q, Ax, l0, u0, y0)
            iters = [res.iterations]
            if res.x is None:
                info.message = f"initial QP: {res.status.value}"
                return res
            d = res.x
            info.initial_step = d.copy()
            X = zg + d[steps]
            a = st.admm
            if a.iterations:
                zc, w = X.copy(), np.zeros_like(X)
                Pr = Px.copy()
                Pr[self._gdiag] += a.rho * np.tile(self._W, len(steps))
                for k in range(a.iterations):
                    if k:   # k = 0: z_0 = x_0, w_0 = 0 make the x-update return x_0 itself
                        qk = q.copy()
                        qk[np.ravel(steps)] += (a.rho * self._W * (zg - zc + w)).ravel()
                        self.qp.update(Px=Pr, q=qk, l=l0, u=u0)
                        r = self.qp.solve(np.zeros(len(l)))
                        iters.append(r.iterations)
                        if r.x is None:
                            info.message = f"x-update QP: {r.status.value}"
                            return r
                        d = r.x
                        X = zg + d[steps]
                    t0 = time.perf_counter()
                    zc = np.asarray(self.project(X + w)[0], float)
                    t_proj += time.perf_counter() - t0
                    w = w + X - zc
                    info.residuals.append(float(np.sqrt(np.sum(self._W * (X - zc) ** 2))))
                self.qp.update(Px=Px, q=q)
            t0 = time.perf_counter()
            pts, regions = self.project(X)
            regions = tuple(int(i) for i in regions)
            info.projected, info.regions = np.asarray(pts, float), regions
            if min(regions, default=0) < 0:
                raise RuntimeError("projection found no region")
            try:   # an NLP may use the projections to guess the active faces
                self.inner.restrict(regions, projected=info.projected)
            except TypeError:
                self.inner.restrict(regions)
            Cv, lo_a, hi_a = self.inner.restriction_values()
            t_proj += time.perf_counter() - t0
            c_slot = np.bincount(self._slot_row, Cv * zg.ravel()[self._slot_var],
                                 minlength=len(rows))
            Xv = zg.ravel()[self._slot_var] + d[np.ravel(steps)][self._slot_var]
            v0 = np.bincount(self._slot_row, Cv * Xv, minlength=len(rows))
            norm = self._row_norms(Cv)
            info.unconstrained_violation = float(np.max(np.r_[0.0, (v0 - hi_a) / norm,
                                                               (lo_a - v0) / norm]))
            if info.unconstrained_violation <= st.skip_polish_tol and a.iterations == 0:
                # already a member (up to the tolerance): the polish QP's optimum is this step
                info.polished = False
            else:
                l2, u2 = l.copy(), u.copy()
                l2[rows], u2[rows] = lo_a - c_slot, hi_a - c_slot
                Ax2 = Ax
                if np.array_equal(Ax[self._slot_csc], Cv):   # bounds only: no refactorisation
                    self.qp.update(l=l2, u=u2)
                else:
                    Ax2 = Ax.copy()
                    Ax2[self._slot_csc] = Cv
                    self.qp.update(Ax=Ax2, l=l2, u=u2)
                res = self._polish()
                if self.on_qp is not None:
                    self.on_qp(Px, q, Ax2, l2, u2, res)
                iters.append(res.iterations)
            info.qp_iterations = tuple(iters)
            if res.x is None:
                info.message = f"polish QP: {res.status.value}"
                return res
            x = res.x.copy()
            if hasattr(self.inner, "restriction_exact"):
                Cv, lo_a, hi_a = self.inner.restriction_exact()
            info.violation, info.correction = self._enforce(x, zg, Cv, lo_a, hi_a)
            self._y_prev = res.y
            if not info.violation <= st.membership_tol:
                info.message = f"polished step leaves its region by {info.violation:.2e}"
                return QpResult(QpStatus.NUMERICAL_ERROR, None, None, np.inf, res.iterations,
                                res.timings, res.solver)
            res = dataclasses.replace(res, x=x) if dataclasses.is_dataclass(res) else res
            return res
        except Exception as exc:  # noqa: BLE001 - a status, never an exception in the loop
            info.message = f"{type(exc).__name__}: {exc}"
            self.qp = self.qp if isinstance(self.qp, (FixedPatternQp, HpipmQp)) else None
            return QpResult(QpStatus.NUMERICAL_ERROR, None, None, np.inf, 0, {}, "admm")
        finally:
            self._t_proj += t_proj

    def _row_norms(self, Cv):
        """Euclidean norm of every membership row (1 for empty rows): violations are
        reported as distances, whatever scale the NLP writes its rows in."""
        n = np.sqrt(np.bincount(self._slot_row, Cv * Cv, minlength=len(self._rows)))
        return np.where(n > 0, n, 1.0)

    def _enforce(self, x, zg, Cv, lo_a, hi_a):
        """Make every group's point exactly a member of its restriction: a group whose
        polished point violates its rows is replaced by its weighted projection onto them
        (a clip when the rows are bounds on coordinates, since W is diagonal; else a
        3-variable QP solved by DAQP). Returns (violation after, largest correction |dx|);
        ``x`` is corrected in place."""
        steps = self.inner.membership.steps
        G, dim = steps.shape
        nrow = len(self._rows) // G
        A = np.zeros((len(self._rows), dim))
        A[self._slot_row, self._slot_var % dim] = Cv
        X = zg + x[steps]
        used = np.any(A != 0, axis=1) & (np.isfinite(lo_a) | np.isfinite(hi_a))
        v = np.einsum("grd,gd->gr", A.reshape(G, nrow, dim), X).ravel()
        norm = self._row_norms(Cv)
        with np.errstate(invalid="ignore"):
            viol = np.where(used, np.maximum(v - hi_a, lo_a - v) / norm, 0.0).reshape(G, nrow)
        self.last.violation_before = float(max(np.max(viol, initial=0.0), 0.0))
        worst, corr = 0.0, 0.0
        for g in np.flatnonzero(viol.max(axis=1) > 1e-12):
            r = slice(g * nrow, (g + 1) * nrow)
            keep = used[r]
            Ag, lo, hi = A[r][keep], lo_a[r][keep], hi_a[r][keep]
            box = box_bounds(Ag, lo, hi, dim)
            if box is not None:                    # bounds on coordinates (a box)
                lo_c, hi_c = box
                ok = bool(np.all(lo_c <= hi_c))
                xg = np.clip(X[g], lo_c, hi_c)
            else:
                import daqp
                eq = np.isfinite(lo) & np.isfinite(hi) & (np.abs(hi - lo) < 1e-12)
                sense = np.where(eq, 5, 0).astype(np.int32)
                xg, _, flag, _ = daqp.solve(np.diag(self._W), -self._W * X[g], Ag,
                                            np.where(np.isfinite(hi), hi, 1e30),
                                            np.where(np.isfinite(lo), lo, -1e30), sense)
                ok = flag in (1, 2)
            if not ok:
                worst = max(worst, float(viol[g].max()))
                continue
            corr = max(corr, float(np.abs(xg - X[g]).max()))
            x[steps[g]] = xg - zg[g]
            vg = Ag @ xg
            ng = norm[r][keep]
            worst = max(worst, float(((vg - hi) / ng).max()), float(((lo - vg) / ng).max()))
        return worst, corr

    def _polish(self) -> QpResult:
        """The polishing solve: ``polish_eps``, ``polish_max_iter`` and (optionally)
        OSQP's active-set polish, warm from the first QP's solution, settings restored
        afterwards."""
        st, qp = self.admm_settings, self.qp
        osqp_ws = getattr(qp, "_osqp", None)
        if osqp_ws is None:
            return qp.solve()
        base = self.settings.qp
        osqp_ws.update_settings(eps_abs=st.polish_eps, eps_rel=st.polish_eps,
                                max_iter=st.polish_max_iter, polishing=st.polish_active_set)
        try:
            return qp.solve()
        finally:
            osqp_ws.update_settings(eps_abs=base.eps_abs, eps_rel=base.eps_rel,
                                    max_iter=base.max_iter, polishing=base.polishing)

    def _fn_z(self):
        return self.nlp.z

    def solve(self, z0, max_iter=None, duals=None) -> SqpResult:
        """`SqpSolver.solve` with ``timings["projection"]`` split out of ``"solve"``."""
        self._t_proj = 0.0
        if duals is None:
            res = super().solve(z0, max_iter)
        else:
            res = super().solve(z0, max_iter, duals)
        res.timings["projection"] = self._t_proj
        res.timings["solve"] = max(0.0, res.timings["solve"] - self._t_proj)
        if self.last.message and not res.message:
            res.message = self.last.message
        return res


def box_bounds(A, lo, hi, dim):
    """(lower, upper) per coordinate if every row of ``lo <= A x <= hi`` bounds a single
    coordinate, else None (plain Python: a handful of rows)."""
    lo_c, hi_c = [-np.inf] * dim, [np.inf] * dim
    for row, l, h in zip(A.tolist(), lo.tolist(), hi.tolist()):
        nz = [k for k in range(dim) if row[k] != 0.0]
        if len(nz) != 1:
            return None
        k = nz[0]
        a = row[k]
        b_lo, b_hi = (l / a, h / a) if a > 0 else (h / a, l / a)
        lo_c[k] = max(lo_c[k], b_lo)
        hi_c[k] = min(hi_c[k], b_hi)
    return np.array(lo_c), np.array(hi_c)


def solve_project_polish(solver: AdmmSqpSolver, Px, q, Ax, l, u):
    """Reference path for tests: the three steps of m = 0 done by hand on fresh QPs
    (tight tolerance each), returning (step, regions)."""
    import scipy.sparse as sp
    nlp = solver.inner
    m = nlp.membership
    rows = np.arange(m.rows.start, m.rows.stop)
    l0, u0 = l.copy(), u.copy()
    l0[rows], u0[rows] = -np.inf, np.inf
    acc = SparseQpSettings.accurate()
    P = sp.csc_matrix((Px, solver.P.indices, solver.P.indptr), shape=solver.P.shape)
    A = sp.csc_matrix((Ax, solver.A.indices, solver.A.indptr), shape=solver.A.shape)
    d = FixedPatternQp(P, q, A, l0, u0, acc).solve().x
    zg = nlp.group_points(solver.nlp.z)
    _, regions = solver.project(zg + d[m.steps])
    nlp.restrict(regions)
    Cv, lo_a, hi_a = nlp.restriction_values()
    c_slot = np.bincount(solver._slot_row, Cv * zg.ravel()[solver._slot_var], minlength=len(rows))
    A2 = A.copy()
    A2.data[solver._slot_csc] = Cv
    l2, u2 = l.copy(), u.copy()
    l2[rows], u2[rows] = lo_a - c_slot, hi_a - c_slot
    return FixedPatternQp(P, q, A2, l2, u2, acc).solve().x, tuple(int(i) for i in regions)


__all__ = ["AdmmSqpSolver", "AdmmSqpSettings", "AdmmStep", "Membership", "Projector",
           "solve_project_polish"]
