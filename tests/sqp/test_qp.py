"""QP adapters agree with each other and with scipy; failures come back as statuses."""
import numpy as np
import pytest
from scipy.optimize import minimize

from cfmpfc.sqp.qp import (DaqpSettings, OsqpSettings, ProxsuiteSettings, QpProblem, QpStatus,
                           condense, make_qp_solver)

NAMES = ["osqp", "proxsuite_dense", "proxsuite_sparse", "daqp"]


def random_qp(rng, n=8, m=10, neq=2):
    M = rng.standard_normal((n, n))
    P = M @ M.T + 0.1 * np.eye(n)
    q = rng.standard_normal(n)
    A = rng.standard_normal((m, n))
    l, u = -np.ones(m), np.ones(m)
    l[:neq] = u[:neq] = rng.uniform(-0.3, 0.3, neq)
    l[neq] = -np.inf
    return QpProblem(P, q, A, l, u)


def scipy_reference(pb):
    cons = [{"type": "ineq", "fun": lambda x, i=i: pb.u[i] - pb.A[i] @ x} for i in range(pb.m)
            if np.isfinite(pb.u[i]) and pb.l[i] != pb.u[i]]
    cons += [{"type": "ineq", "fun": lambda x, i=i: pb.A[i] @ x - pb.l[i]} for i in range(pb.m)
             if np.isfinite(pb.l[i]) and pb.l[i] != pb.u[i]]
    cons += [{"type": "eq", "fun": lambda x, i=i: pb.A[i] @ x - pb.u[i]} for i in range(pb.m)
             if pb.l[i] == pb.u[i]]
    r = minimize(pb.objective, np.zeros(pb.n), jac=lambda x: pb.P @ x + pb.q, constraints=cons,
                 method="SLSQP", options={"ftol": 1e-12, "maxiter": 500})
    return r.fun


@pytest.mark.parametrize("seed", range(8))
def test_adapters_agree_with_scipy(seed):
    pb = random_qp(np.random.default_rng(seed))
    ref = scipy_reference(pb)
    for name in NAMES:
        r = make_qp_solver(name, pb).solve()
        assert r.status.ok, name
        assert abs(r.objective - ref) <= 1e-4 * (1 + abs(ref)), name
        # OSQP's dual convention for every adapter: P x + q + A' y = 0
        assert np.linalg.norm(pb.P @ r.x + pb.q + pb.A.T @ r.y) < 1e-3, name
        assert np.all(pb.A @ r.x <= pb.u + 1e-4) and np.all(pb.A @ r.x >= pb.l - 1e-4), name
        assert r.timings["solve"] >= 0 and "setup" in r.timings


def test_update_equals_fresh_setup():
    rng = np.random.default_rng(11)
    pb = random_qp(rng)
    q2, u2 = rng.standard_normal(pb.n), pb.u + 0.5
    fresh = QpProblem(pb.P, q2, pb.A, pb.l, np.where(pb.l == pb.u, pb.u, u2))
    for name in NAMES:
        s = make_qp_solver(name, pb)
        s.solve()
        s.update(q=q2, u=fresh.u)
        r = s.solve(warm_start=True)
        r0 = make_qp_solver(name, fresh).solve()
        assert r.status.ok and abs(r.objective - r0.objective) < 1e-4 * (1 + abs(r0.objective)), name


def test_infeasible_gives_status():
    rng = np.random.default_rng(3)
    pb = random_qp(rng, neq=0)
    bad = QpProblem(pb.P, pb.q, np.vstack([pb.A[:1], pb.A[:1]]), np.array([1.0, -np.inf]),
                    np.array([2.0, 0.0]))
    for name in NAMES:
        r = make_qp_solver(name, bad, max_iter=2000) if name != "daqp" else make_qp_solver(name, bad)
        res = r.solve()
        assert not res.status.ok and res.x is None, name
    assert make_qp_solver("daqp", bad).solve().status is QpStatus.INFEASIBLE
    assert make_qp_solver("osqp", bad).solve().status is QpStatus.INFEASIBLE


def test_nan_gives_invalid_input():
    pb = random_qp(np.random.default_rng(4))
    q = pb.q.copy()
    q[0] = np.nan
    for name in NAMES:
        assert make_qp_solver(name, QpProblem(pb.P, q, pb.A, pb.l, pb.u)).solve().status \
            is QpStatus.INVALID_INPUT


def test_settings_validated_and_names():
    with pytest.raises(ValueError, match="eps_abs"):
        OsqpSettings(eps_abs=-1)
    with pytest.raises(ValueError, match="backend"):
        ProxsuiteSettings(backend="gpu")
    with pytest.raises(ValueError, match="iter_limit"):
        DaqpSettings(iter_limit=0)
    with pytest.raises(ValueError, match="name"):
        make_qp_solver("cplex")
    with pytest.raises(ValueError, match="P"):
        QpProblem(np.eye(2), np.zeros(3), np.zeros((0, 3)), np.zeros(0), np.zeros(0))


def test_condense_preserves_objective_and_rows():
    rng = np.random.default_rng(5)
    pb = random_qp(rng, n=9, m=7, neq=3)
    lb, ub = np.full(9, -np.inf), np.full(9, np.inf)
    lb[2] = ub[2] = 0.25
    cq = condense(pb.P, pb.q, pb.A, pb.l, pb.u, lb, ub)
    v = rng.standard_normal(cq.Z.shape[1])
    x = cq.to_x(v)
    assert np.allclose(pb.A[:3] @ x, pb.u[:3]) and np.isclose(x[2], 0.25)
    assert np.isclose(pb.objective(x), 0.5 * v @ cq.H @ v + cq.f @ v + cq.const)
