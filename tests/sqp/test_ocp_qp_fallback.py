"""HPIPM's fallback: a QP the interior point does not finish is re-solved by a second exact
solver on the same sparse QP, checked on the sparse QP's own residuals and reported; a QP
both fail stays a status."""
import numpy as np
import pytest

from cfmpfc.sqp.ocp_qp import HpipmQp, qp_residuals
from cfmpfc.sqp.qp import QpStatus
from cfmpfc.sqp.sparse_qp import SparseQpSettings
from tests.sqp import test_ocp_qp as base

cassie, cascaded_qp = base.cassie, base.cascaded_qp     # the fixtures: a real CF-MPFC QP
objective, tight = base.objective, base.tight

pytest.importorskip("casadi")
pytest.importorskip("proxsuite")


@pytest.mark.parametrize("fallback, reference", [("proxsuite", "osqp"), ("osqp", "proxsuite")])
def test_a_stopped_interior_point_is_solved_by_the_fallback(cascaded_qp, fallback, reference):
    """One HPIPM iteration (iter_max 1) on a real CF-MPFC QP: HPIPM stops at its cap, the
    fallback's answer has residuals <= 1e-6 on the sparse QP and the optimum of the
    other solver run tight (the fallback solves the exact QP: no equality band)."""
    nlp, solver, (P, q, A, l, u) = cascaded_qp
    hq = HpipmQp(nlp.stages, solver.P, q, solver.A, l, u,
                 SparseQpSettings.exact(max_iter=1, hpipm_fallback=fallback))
    r = hq.solve()
    assert hq.info["hpipm_status_name"] == "max_iter"
    assert hq.info["ipm_iterations"] == 1 and r.iterations > 1     # HPIPM's own, then the fallback's
    assert hq.info["fallback"] == fallback and r.solver == f"hpipm+{fallback}"
    assert r.status is QpStatus.SOLVED, hq.info
    assert (hq.fallbacks, hq.fallbacks_solved) == (1, 1) and "fallback" in r.timings
    prim, dual = qp_residuals(solver.P, q, solver.A, l, u, r.x, r.y)
    assert prim <= 1e-6 and dual <= 1e-6
    assert hq.info["residuals"] == pytest.approx((prim, dual), rel=1e-9, abs=1e-15)
    ref = tight(solver.P, q, solver.A, l, u, reference)
    assert ref.status.ok
    f, fr = objective(solver.P, q, r.x), objective(solver.P, q, ref.x)
    assert abs(f - fr) <= 1e-6 * max(1.0, abs(fr))
    scale = np.maximum(1.0, np.abs(ref.x))
    assert np.max(np.abs(r.x - ref.x) / scale) < 2e-3
    # the next QP of the same pattern: HPIPM alone finishes it, no fallback
    hq2 = HpipmQp(nlp.stages, solver.P, q, solver.A, l, u, SparseQpSettings.exact())
    r2 = hq2.solve()
    assert r2.status is QpStatus.SOLVED and hq2.info["fallback"] is None and hq2.fallbacks == 0
    assert max(qp_residuals(solver.P, q, solver.A, l, u, r2.x, r2.y)) <= 1e-6


def test_a_qp_both_fail_stays_a_status(cascaded_qp):
    """Every contact point asked f_z >= 1 N: the swing foot's friction rows (slope -1) say
    f_z <= 0, so the QP is infeasible with l <= u on every row. HPIPM stalls, the
    fallback (OSQP, the default) gets it, both fail: no x, a failed status, counted,
    never an exception."""
    nlp, solver, (P, q, A, l, u) = cascaded_qp
    fz = np.arange(nlp.wb.c_fric[0].start, nlp.wb.c_fric[0].stop)[0::5]
    lo = l.copy()
    lo[fz] = 1.0
    assert np.all(lo <= u)
    hq = HpipmQp(nlp.stages, solver.P, q, solver.A, lo, u, SparseQpSettings.exact())
    r = hq.solve()
    assert not r.status.ok and r.x is None and r.y is None
    assert hq.info["hpipm_status_name"] != "success"
    assert hq.info["fallback"] == "osqp" and hq.info["fallback_status"] != "solved"
    assert (hq.fallbacks, hq.fallbacks_solved) == (1, 0)
    # back to the feasible data: the same workspace solves it again
    hq.update(l=l, u=u)
    r = hq.solve()
    assert r.status is QpStatus.SOLVED
    assert max(qp_residuals(solver.P, q, solver.A, l, u, r.x, r.y)) <= 1e-6


def test_fallback_none_and_bad_settings(cascaded_qp):
    nlp, solver, (P, q, A, l, u) = cascaded_qp
    hq = HpipmQp(nlp.stages, solver.P, q, solver.A, l, u,
                 SparseQpSettings.exact(max_iter=1, hpipm_fallback="none"))
    r = hq.solve()
    assert r.status is QpStatus.MAX_ITER and r.x is None and hq.info["fallback"] is None
    with pytest.raises(ValueError, match="hpipm_fallback"):
        SparseQpSettings(hpipm_fallback="daqp")


def test_an_inaccurate_fallback_is_no_solution(cascaded_qp):
    """A fallback that reports "solved inaccurate" gives no x: the status must not be ok
    (an SQP took ok for a step and failed on the missing x in closed loop)."""
    import dataclasses

    nlp, solver, (P, q, A, l, u) = cascaded_qp
    hq = HpipmQp(nlp.stages, solver.P, q, solver.A, l, u,
                 SparseQpSettings.exact(max_iter=1, hpipm_fallback="osqp"))
    assert hq.solve().status is QpStatus.SOLVED                 # builds the fallback
    second = hq._second
    real = second.solve
    second.solve = lambda *a, **k: dataclasses.replace(real(*a, **k),
                                                       status=QpStatus.SOLVED_INACCURATE)
    r = hq.solve()
    assert r.x is None and not r.status.ok
    assert hq.info["fallback_status"] == QpStatus.NUMERICAL_ERROR.value
