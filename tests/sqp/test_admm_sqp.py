"""ADMM inside SQP (algorithm 3 over the sparse QP) on a small robot-free NLP."""
import numpy as np
import pytest

from cfmpfc.sqp.admm import AdmmSettings
from cfmpfc.sqp.admm_sqp import (AdmmSqpSettings, AdmmSqpSolver, Membership,
                                 solve_project_polish)
from cfmpfc.sqp.sparse_qp import SparseQpSettings
from cfmpfc.sqp.sqp import NlpStructure, SqpSettings

W = np.array([0.3, 1.0])       # W'W diagonal per group (2-D points here)
SLOTS = 4


class Boxes:
    """Union of axis-aligned boxes: exact weighted projection, H-form rows."""

    def __init__(self, lo, hi):
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)

    def project(self, points):
        P = np.asarray(points, float)
        cand = np.clip(P[:, None, :], self.lo[None], self.hi[None])          # (G, B, 2)
        d = np.sum(W * (cand - P[:, None, :]) ** 2, axis=2)
        idx = np.argmin(d, axis=1)
        return cand[np.arange(len(P)), idx], idx

    def rows(self, i):
        A = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
        return A, np.r_[self.hi[i, 0], -self.lo[i, 0], self.hi[i, 1], -self.lo[i, 1]]


class FootstepToy:
    """Two 2-D 'footsteps' p1, p2 and a scalar s (a nonlinear coupling):
    min |p1 - a|^2 + |p2 - b|^2 + |p2 - p1 - step|^2 + (s - 1)^2
    s.t. s^2 - p1_x = 0 (nonlinear row), p in the union of boxes (slot rows)."""

    def __init__(self, boxes, a=(0.5, 0.3), b=(1.4, -0.2), step=(0.6, 0.0)):
        self.boxes, self.a, self.b, self.step = boxes, np.array(a), np.array(b), np.array(step)
        n = 5
        res_rows = np.r_[0, 1, 2, 3, 4, 4, 5, 5, 6]
        res_cols = np.r_[0, 1, 2, 3, 0, 2, 1, 3, 4]
        mrows = np.repeat(np.arange(1, 1 + 2 * SLOTS), 2)
        mcols = np.r_[np.tile([0, 1], SLOTS), np.tile([2, 3], SLOTS)]
        self.structure = NlpStructure(n, n, 7, 1 + 2 * SLOTS, res_rows, res_cols,
                                      np.r_[0, 0, mrows], np.r_[4, 0, mcols])
        steps = np.array([[0, 1], [2, 3]])
        self.membership = Membership(steps, steps, slice(1, 1 + 2 * SLOTS), np.arange(2, 2 + 4 * SLOTS))
        self._mC = np.zeros(4 * SLOTS)
        self._mlo, self._mhi = np.full(2 * SLOTS, -np.inf), np.full(2 * SLOTS, np.inf)
        self.regions = None

    def restrict(self, regions):
        self._mC[:] = 0
        self._mlo[:], self._mhi[:] = -np.inf, np.inf
        self.regions = None if regions is None else tuple(int(i) for i in regions)
        if regions is None:
            return
        for g, i in enumerate(regions):
            A, c = self.boxes.rows(i)
            self._mC[8 * g:8 * g + 8] = A.ravel()
            self._mhi[4 * g:4 * g + 4] = c

    def restriction_values(self):
        return self._mC, self._mlo, self._mhi

    def group_points(self, z):
        return z[self.membership.values]

    def evaluate(self, z, out, derivatives=True):
        p1, p2, s = z[0:2], z[2:4], z[4]
        out.r[:] = np.r_[p1 - self.a, p2 - self.b, p2 - p1 - self.step, s - 1.0]
        out.c[0] = s * s - p1[0]
        out.c[1:] = np.r_[[self._mC[2 * r:2 * r + 2] @ (p1 if r < SLOTS else p2)
                           for r in range(2 * SLOTS)]]
        out.lo[0] = out.hi[0] = 0.0
        out.lo[1:], out.hi[1:] = self._mlo, self._mhi
        if derivatives:
            out.R[:] = np.r_[1, 1, 1, 1, -1, 1, -1, 1, 1]
            out.C[:] = np.r_[2 * s, -1.0, self._mC]

    def retract(self, z, dz):
        return z + dz


def boxes():
    return Boxes([[0.0, -0.2], [0.9, -0.5], [1.55, -0.1]], [[0.35, 0.2], [1.2, 0.5], [1.9, 0.3]])


def accurate(m=0, rho=0.1):
    return AdmmSqpSettings(sqp=SqpSettings(max_iter=1, qp=SparseQpSettings.accurate()),
                           admm=AdmmSettings(iterations=m, rho=rho, weights=tuple(W)),
                           polish_eps=1e-9, polish_max_iter=20000, skip_polish_tol=0.0)


def test_m0_equals_solve_project_polish():
    nlp = FootstepToy(boxes())
    bx = nlp.boxes
    solver = AdmmSqpSolver(nlp, accurate(0), project=bx.project)
    z0 = np.array([0.2, 0.0, 1.0, 0.0, 0.5])
    res = solver.solve(z0)
    assert res.status.ok, res.message
    step = solver.last
    # by hand on fresh accurate QPs, from the same linearisation
    nlp.restrict(None)
    Pm, q, A, l, u = solver.linearize(z0)
    import scipy.sparse as sp
    Pu = sp.triu(Pm).tocsc()
    Pu.sort_indices()
    Px = Pu.data if Pu.nnz == solver.P.nnz else solver.P.data
    d_ref, regions_ref = solve_project_polish(solver, Px, q, A.data, l, u)
    assert step.regions == regions_ref
    beta = res.log[0].beta
    assert beta == pytest.approx(1.0)
    assert np.allclose(res.z - z0, d_ref, atol=1e-6)
    # independently: projection of the unconstrained optimum by hand, polished point in its box
    assert np.array_equal(np.asarray(step.regions), bx.project(z0[[[0, 1], [2, 3]]] + step.initial_step[[[0, 1], [2, 3]]])[1])
    for g, i in enumerate(step.regions):
        p = res.z[2 * g:2 * g + 2]
        assert np.all(p >= bx.lo[i] - 1e-9) and np.all(p <= bx.hi[i] + 1e-9)
    assert step.residuals == []


def test_more_iterations_shrink_the_consensus_residual():
    nlp = FootstepToy(boxes())
    solver = AdmmSqpSolver(nlp, accurate(m=12, rho=20.0), project=nlp.boxes.project)
    res = solver.solve(np.array([0.2, 0.0, 1.0, 0.0, 0.5]))
    r = np.asarray(solver.last.residuals)
    assert res.status.ok and len(r) == 12
    assert r[-1] < 1e-2 * r[0]
    assert np.all(np.diff(r) <= 1e-7)                  # falls at every iteration
    # and the polished point still lies in its box
    for g, i in enumerate(solver.last.regions):
        p = res.z[2 * g:2 * g + 2]
        assert np.all(p >= nlp.boxes.lo[i] - 1e-9) and np.all(p <= nlp.boxes.hi[i] + 1e-9)


def test_projector_failures_are_statuses_not_exceptions():
    nlp = FootstepToy(boxes())

    def broken(points):
        raise ValueError("no footholds")

    res = AdmmSqpSolver(nlp, accurate(0), project=broken).solve(np.zeros(5))
    assert not res.status.ok and "no footholds" in res.message
    res = AdmmSqpSolver(nlp, accurate(0), project=lambda p: (p, np.full(len(p), -1))).solve(np.zeros(5))
    assert not res.status.ok and "no region" in res.message


def test_timings_split_out_the_projection():
    nlp = FootstepToy(boxes())
    res = AdmmSqpSolver(nlp, accurate(0), project=nlp.boxes.project).solve(np.zeros(5))
    assert {"setup", "projection", "solve", "line_search", "total"} <= set(res.timings)
    assert res.timings["projection"] > 0


def test_engine_stays_robot_agnostic():
    import cfmpfc.sqp.admm_sqp as mod
    src = open(mod.__file__).read()
    for banned in ("cfmpfc.models", "cfmpfc.terrain", "cfmpfc.control", "pinocchio"):
        assert banned not in src.split('"""', 2)[2]


def test_box_membership_correction_is_the_weighted_projection():
    """The clip `_enforce` uses for boxes equals the weighted projection DAQP computes."""
    import daqp
    from cfmpfc.sqp.admm_sqp import box_bounds
    rng = np.random.default_rng(5)
    Wd = np.array([0.3, 1.0, 0.3])
    for _ in range(20):
        lo, hi = -rng.uniform(0.1, 1, 3), rng.uniform(0.1, 1, 3)
        scale = rng.choice([-2.0, 1.0, 3.0], 3)          # rows a_k x_k in [lo, hi] scaled
        A = np.diag(scale)
        blo, bhi = np.where(scale > 0, lo * scale, hi * scale), np.where(scale > 0, hi * scale, lo * scale)
        x = rng.uniform(-2, 2, 3)
        lo_c, hi_c = box_bounds(A, blo, bhi, 3)
        ref, _, flag, _ = daqp.solve(np.diag(Wd), -Wd * x, A, bhi, blo, np.zeros(3, np.int32))
        assert flag in (1, 2)
        assert np.allclose(np.clip(x, lo_c, hi_c), ref, atol=1e-9)
    assert box_bounds(np.array([[1.0, 1.0, 0.0]]), np.array([0.0]), np.array([1.0]), 3) is None
