"""A foot landing at knot 1 (CF-MPFC on stepping stones, t = 0.25 s: the right foot lands at
0.3 s): its pose is fixed by the measured state, so only its touchdown midpoint rows stay
and its footstep is decided (the foothold's plane only). The tick's QPs are feasible:
HPIPM solves them to 1e-6 on the sparse QP without its fallback, to the optimum ProxSuite
and OSQP find run tight, and p_1,xy is the landing foot's midpoint at knot 1."""
import numpy as np
import pytest

from cfmpfc.sqp.ocp_qp import HpipmQp, qp_residuals
from cfmpfc.sqp.qp import QpStatus
from cfmpfc.sqp.sparse_qp import SparseQpSettings
from cfmpfc.sqp.sqp import SqpSettings, SqpSolver
from tests.sqp import test_ocp_qp as base

pytest.importorskip("casadi")
pytest.importorskip("proxsuite")

cassie = base.cassie                                   # the fixture
objective, tight, relaxation_bound = base.objective, base.tight, base.relaxation_bound
T_LAND = 0.25          # walking clock: knots at 0.25, 0.30, ...; the right foot lands at 0.30


@pytest.fixture(scope="module")
def landing(cassie):
    """(nlp, terrain, the OSQP plan of t = 0.2, t, q, v): the OSQP RTI rollout over stones of
    `cfmpfc profile cfmpfc` up to the tick whose knot 1 is a touchdown."""
    from cfmpfc.commands.profile.cfmpfc import terrain_of
    from cfmpfc.control.cfmpfc import CfMpfc, plan_state_at
    from cfmpfc.transcription.cascaded import CascadedNlp
    terrain, x0 = terrain_of("stones", 1)
    nlp = CascadedNlp(cassie, terrain)
    ctl = CfMpfc(nlp)
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    q[0] += x0
    v, t = np.zeros(cassie.nv), 0.0
    for _ in range(5):
        assert ctl.step(t, q, v, terrain.footholds).status == "ok"
        t += 0.05
        q, v = plan_state_at(ctl.plan, cassie.model, t)
    assert abs(t - T_LAND) < 1e-12
    return nlp, terrain, ctl.plan, t, q, v


def midpoint(cassie, q, foot):
    return cassie.contact_positions(q)[2 * foot:2 * foot + 2].mean(0)


def landing_midpoint(cassie, q, v, h, foot=1):
    """Where the measured state puts the foot at knot 1: trapezoidal collocation with the
    foot's knot-1 velocity zero (no-slip) moves it by h/2 of its measured velocity (here
    -1.4 m/s down and -1.8 m/s sideways: 3.6 and 4.5 cm)."""
    import pinocchio as pin
    return midpoint(cassie, pin.integrate(cassie.model, q, h / 2 * v), foot)


def close(x, ref, footsteps):
    """HPIPM's 1e-6 equality width moves the step by up to 3.4e-3 relative (contact forces,
    nearly degenerate at a landing), the footsteps by 1e-6."""
    assert np.max(np.abs(x - ref) / np.maximum(1.0, np.abs(ref))) < 5e-3
    assert np.abs(x[footsteps] - ref[footsteps]).max() < 1e-5


def new_nlp(cassie, landing):
    """A fresh NLP of the scene, updated once for the tick (`shift` needs its clock)."""
    from cfmpfc.transcription.cascaded import CascadedNlp
    nlp0, terrain, plan, t, q, v = landing
    nlp = CascadedNlp(cassie, terrain, None, nlp0.wb.fn, nlp0.fn)
    z_wb = nlp.wb.shift(plan.trajectory, t)
    nlp.update(t, q, v, np.r_[z_wb, np.zeros(nlp.n_var - len(z_wb))])
    return nlp


def test_the_tick_lands_at_knot_1_and_its_footstep_is_decided(cassie, landing):
    """The bookkeeping of the tick: footstep 1 lands at knot 1 (right foot), its height rows
    are off and its midpoint rows on; `restrict` writes its plane alone."""
    from cfmpfc.transcription.cascaded_functions import TD_ROWS
    nlp = new_nlp(cassie, landing)
    _, terrain, plan, t, q, v = landing
    nlp.update(t, q, v, nlp.shift(plan, t))
    assert nlp.touchdowns[0] == (0, 1, 1) and nlp.decided == (1,)
    assert list(nlp.decided_groups()) == [0]
    r = 4 * 1 + np.arange(4)                               # knot 1, right foot
    assert np.all(np.isinf(nlp._td_lo[r[:2]])) and np.all(nlp._td_n[r[:2]] == 0)
    assert np.all(nlp._td_lo[r[2:]] == 0) and np.all(nlp._td_n[r[2:]] == 1)
    j, f, n = nlp.touchdowns[1]                            # footstep 2 keeps all four rows
    r2 = TD_ROWS * j + 4 * f + np.arange(4)
    assert j > 0 and n == 2 and np.all(nlp._td_lo[r2] == 0) and np.all(nlp._td_n[r2] == 2)
    nlp.footholds = terrain.footholds
    m = nlp.settings.slots + 4
    nlp.restrict((0, 0, 0))          # the ground box of the stones scene for every footstep
    lo, hi = nlp._mlo.reshape(-1, m), nlp._mhi.reshape(-1, m)
    elo, ehi = nlp._elo.reshape(-1, m), nlp._ehi.reshape(-1, m)
    assert np.all(np.abs(lo[0, :2]) >= 1e4) and np.all(np.abs(elo[0, :2]) >= 1e4)   # x, y open
    assert elo[0, 2] == ehi[0, 2] and lo[0, 2] < elo[0, 2] < hi[0, 2] < 1   # the plane kept
    assert np.all(np.abs(lo[1:, :2]) < 1e3) and np.all(np.abs(hi[1:, :2]) < 1e3)   # the others
    nlp.decided = ()
    nlp.restrict((0, 0, 0))
    assert np.all(np.abs(nlp._mlo.reshape(-1, m)[0, :2]) < 1e3)


def test_landing_qp_is_solved_by_hpipm_and_ties_p1_to_the_foot(cassie, landing):
    """The tick's QP (membership released): HPIPM alone solves it to 1e-6 on the sparse QP
    (before the release of the height rows it was infeasible by the foot's toe-heel height
    difference, and HPIPM failed), at ProxSuite's and OSQP's optimum, and p_1,xy after
    the step is the landing foot's toe-heel midpoint at knot 1 (the measured state's)."""
    nlp = new_nlp(cassie, landing)
    _, _, plan, t, q, v = landing
    z = nlp.shift(plan, t)
    nlp.update(t, q, v, z)
    nlp.restrict(None)
    solver = SqpSolver(nlp, SqpSettings())
    _, g, _, l, u = solver.linearize(z)
    hq = HpipmQp(nlp.stages, solver.P, g, solver.A, l, u, SparseQpSettings.exact())
    r = hq.solve()
    assert r.status is QpStatus.SOLVED and hq.info["fallback"] is None, hq.info
    prim, dual = qp_residuals(solver.P, g, solver.A, l, u, r.x, r.y)
    assert prim <= 1e-6 and dual <= 1e-6
    fh = objective(solver.P, g, r.x)
    for backend in ("proxsuite", "osqp"):
        ref = tight(solver.P, g, solver.A, l, u, backend)
        assert ref.status.ok, backend
        assert abs(fh - objective(solver.P, g, ref.x)) <= relaxation_bound(hq, ref.y, l, u), backend
        close(r.x, ref.x, nlp.Pd.ravel())
    p1 = z[nlp.Pz[1]] + r.x[nlp.Pd[1]]
    h = nlp.wb.times[1] - nlp.wb.times[0]
    assert np.abs(p1[:2] - landing_midpoint(cassie, q, v, h)[:2]).max() < 1e-4
    Q1 = nlp.retract(z, r.x)[nlp.wb.zs[0]].reshape(nlp.K + 1, nlp.wb.nq)[1]
    assert np.abs(p1[:2] - midpoint(cassie, Q1, 1)[:2]).max() < 1e-5      # the plan's foot


def test_algorithm_3_on_hpipm_at_the_landing_tick(cassie, landing):
    """The whole tick on the HPIPM backend, warm from the OSQP plan: ok, no QP handed to the
    fallback, every QP within 1e-6 on the sparse QP, the polishing QP at ProxSuite's
    optimum; the decided footstep is not projected, lies on its foothold's plane and at
    the foot's midpoint, the undecided ones inside their stones."""
    from cfmpfc.commands.profile.sqp import QpRecorder
    from cfmpfc.control.cfmpfc import CfMpfc, CfmpfcSettings
    nlp = new_nlp(cassie, landing)
    _, terrain, plan, t, q, v = landing
    ctl = CfMpfc(nlp, CfmpfcSettings(backend="hpipm"))
    ctl.plan = plan
    rec = QpRecorder(ctl.solver)
    qps = []

    def on_qp(Px, g, Ax, l, u, res):
        rec(Px, g, Ax, l, u, res)
        qps.append((Px.copy(), g.copy(), Ax.copy(), l.copy(), u.copy(), res))
    ctl.solver.on_qp = on_qp
    tick = ctl.step(t, q, v, terrain.footholds)
    assert tick.status == "ok", tick.message
    assert nlp.decided == (1,)
    assert ctl.solver.qp.fallbacks == 0 and len(qps) == 2 and tick.admm.polished
    assert max(rec.primal) <= 1e-6 and max(rec.dual) <= 1e-6
    # the polishing QP against ProxSuite run tight
    import scipy.sparse as sp
    Px, g, Ax, l, u, res = qps[-1]
    P = sp.csc_matrix((Px, ctl.solver.P.indices, ctl.solver.P.indptr), shape=ctl.solver.P.shape)
    A = sp.csc_matrix((Ax, ctl.solver.A.indices, ctl.solver.A.indptr), shape=ctl.solver.A.shape)
    ref = tight(P, g, A, l, u, "proxsuite")
    assert ref.status.ok
    hq = ctl.solver.qp
    assert abs(objective(P, g, res.x) - objective(P, g, ref.x)) <= relaxation_bound(hq, ref.y, l, u)
    close(res.x, ref.x, nlp.Pd.ravel())
    # the decided footstep: not projected, on its plane, at the foot
    admm, p = tick.admm, tick.plan.footsteps
    X0 = nlp.shift(plan, t)[nlp.Pz[1]] + admm.initial_step[nlp.Pd[1]]
    assert np.allclose(admm.projected[0], X0, rtol=0, atol=1e-12)
    fh = nlp.footholds[admm.regions[0]]
    assert abs(np.dot(fh.normal, p[1]) - fh.offset) <= 2e-6
    h = nlp.wb.times[1] - nlp.wb.times[0]
    assert np.abs(p[1, :2] - landing_midpoint(cassie, q, v, h)[:2]).max() < 1e-4
    assert admm.violation_before <= 2e-6
    for k in (2, 3):
        assert nlp.footholds[admm.regions[k - 1]].violation(p[k]) <= 2e-6
