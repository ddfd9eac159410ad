"""Fixed-pattern QPs: column scaling and type-stable released rows leave the optimum alone.

References: ProxSuite's dense solver on the same data (a second solver), and fresh QPs with
the released rows removed.
"""
import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from cfmpfc.sqp.qp import QpProblem, make_qp_solver
from cfmpfc.sqp.sparse_qp import FixedPatternQp, SparseQpSettings


def badly_scaled_qp(rng, n=24, m=18, neq=6):
    """A convex QP whose last third of the variables has ~1e-5 curvature and ~1e2
    magnitude (forces next to joint angles in a Gauss-Newton QP of a robot)."""
    M = rng.standard_normal((n, n))
    H = M @ M.T / n + 0.1 * np.eye(n)
    s = np.ones(n)
    s[2 * n // 3:] = 3e-3
    H = s[:, None] * H * s[None, :]
    q = rng.standard_normal(n) * s
    A = rng.standard_normal((m, n)) * np.where(rng.random((m, n)) < 0.4, 1.0, 0.0)
    A[:, 2 * n // 3:] *= 1e-2
    A[np.arange(m), np.arange(m) % n] += 1.0             # no empty rows
    l, u = -np.ones(m), np.ones(m)
    l[:neq] = u[:neq] = rng.uniform(-0.2, 0.2, neq)
    return H, q, A, l, u


def as_fixed(H, q, A, l, u, **kw):
    P = sp.triu(sp.csc_matrix(H)).tocsc()
    Acsc = sp.csc_matrix(A)
    Acsc.sort_indices()
    P.sort_indices()
    return FixedPatternQp(P, q, Acsc, l, u, SparseQpSettings.accurate(**kw)), P, Acsc


def reference(H, q, A, l, u):
    r = make_qp_solver("proxsuite_dense", QpProblem(H, q, A, l, u)).solve()
    assert r.status.ok
    return r


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("scaling", ["jacobi", "none"])
def test_column_scaling_keeps_primal_and_dual_solution(seed, scaling):
    H, q, A, l, u = badly_scaled_qp(np.random.default_rng(seed))
    ref = reference(H, q, A, l, u)
    qp, _, _ = as_fixed(H, q, A, l, u, column_scaling=scaling)
    r = qp.solve()
    assert r.status.ok
    assert np.allclose(r.x, ref.x, atol=1e-5 * (1 + np.abs(ref.x).max()))
    assert np.allclose(r.y, ref.y, atol=1e-4 * (1 + np.abs(ref.y).max()))
    if scaling == "jacobi":
        assert qp.d.max() / qp.d.min() > 100          # the scaling did something


def test_scaling_follows_new_hessian_values():
    rng = np.random.default_rng(7)
    H, q, A, l, u = badly_scaled_qp(rng)
    qp, P, Acsc = as_fixed(H, q, A, l, u)
    qp.solve()
    H2 = H * 4.0
    q2 = rng.standard_normal(len(q))
    P2 = sp.triu(sp.csc_matrix(H2)).tocsc()
    P2.sort_indices()
    qp.update(Px=P2.data, q=q2)
    r = qp.solve()
    ref = reference(H2, q2, A, l, u)
    assert np.allclose(r.x, ref.x, atol=1e-5 * (1 + np.abs(ref.x).max()))


def test_released_rows_impose_nothing_and_never_change_type(monkeypatch):
    """Releasing rows (both bounds infinite) equals removing them; OSQP never sees a
    row whose type (equality / inequality) differs from before."""
    seen = []
    original = osqp.OSQP.update

    def spy(self, **kw):
        if "l" in kw:
            seen.append((np.asarray(kw["l"]).copy(), np.asarray(kw["u"]).copy()))
        return original(self, **kw)

    monkeypatch.setattr(osqp.OSQP, "update", spy)
    rng = np.random.default_rng(3)
    H, q, A, l, u = badly_scaled_qp(rng)
    qp, _, _ = as_fixed(H, q, A, l, u)
    eq0 = np.abs(u - l) < 1e-9
    for released in ([0, 7], [1, 2, 9, 10], [], [0, 5, 11]):
        l2, u2 = l.copy(), u.copy()
        l2[released], u2[released] = -np.inf, np.inf
        qp.update(l=l2, u=u2)
        r = qp.solve()
        keep = np.setdiff1d(np.arange(len(l)), released)
        ref = reference(H, q, A[keep], l[keep], u[keep])
        assert np.allclose(r.x, ref.x, atol=1e-5 * (1 + np.abs(ref.x).max())), released
        assert np.allclose(r.y[keep], ref.y, atol=1e-4 * (1 + np.abs(ref.y).max()))
        assert np.allclose(r.y[released], 0.0, atol=1e-6)
    for lo, hi in seen:
        assert not np.any((lo <= -1e30) & (hi >= 1e30))   # no row ever goes loose
        assert np.array_equal(np.abs(hi - lo) < 1e-9, eq0)  # equalities stay equalities


def test_real_time_preset_and_validation():
    s = SparseQpSettings.real_time()
    assert not s.adaptive_rho and s.max_iter >= 1 and s.column_scaling == "jacobi"
    with pytest.raises(ValueError, match="column_scaling"):
        SparseQpSettings(column_scaling="ruiz")
    with pytest.raises(ValueError, match="scaling_floor"):
        SparseQpSettings(scaling_floor=0.0)
    H, q, A, l, u = badly_scaled_qp(np.random.default_rng(0))
    qp, _, _ = as_fixed(H, q, A, l, u)
    with pytest.raises(ValueError, match="l and u together"):
        qp.update(l=l)
