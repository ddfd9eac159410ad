"""The stage-wise (OCP) form of the real CF-MPFC and whole-body QPs, solved by HPIPM,
against the sparse QP solved tightly by OSQP and by ProxSuite."""
import numpy as np
import pytest

from cfmpfc.sqp.ocp_qp import HpipmQp, StageStructure, qp_residuals
from cfmpfc.sqp.sparse_qp import FixedPatternQp, SparseQpSettings
from cfmpfc.sqp.sqp import SqpSettings, SqpSolver

pytest.importorskip("casadi")


@pytest.fixture(scope="module")
def cassie():
    from cfmpfc.models.cassie import load_cassie
    return load_cassie()


def rollout_qp(cassie, swing_midpoint=0.0):
    """The QP of a real tick: an OSQP RTI rollout over stepping stones, 3 ticks in."""
    from cfmpfc.control.cfmpfc import CfMpfc, plan_state_at
    from cfmpfc.commands.profile.cfmpfc import terrain_of
    from cfmpfc.transcription.cascaded import CascadedNlp
    import dataclasses

    from cfmpfc.transcription.cascaded import CascadedSettings, with_swing_midpoint
    terrain, x0 = terrain_of("stones", 1)
    # table D.1's stance width: the instance these tests were set on
    base = with_swing_midpoint(CascadedSettings(), swing_midpoint)
    nlp = CascadedNlp(cassie, terrain, dataclasses.replace(
        base, whole_body=dataclasses.replace(base.whole_body, stance_width=0.2)))
    ctl = CfMpfc(nlp)
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    q[0] += x0
    v, t = np.zeros(cassie.nv), 0.0
    for _ in range(3):
        ctl.step(t, q, v, terrain.footholds)
        t += 0.05
        q, v = plan_state_at(ctl.plan, cassie.model, t)
    nlp.restrict(None)
    solver = SqpSolver(nlp, SqpSettings())
    return nlp, solver, solver.linearize(ctl.solver.nlp.z)


@pytest.fixture(scope="module")
def cascaded_qp(cassie):
    return rollout_qp(cassie)


@pytest.fixture(scope="module")
def cascaded_qp_mid(cassie):
    """The same with the between-knot clearance on: its Hessian couples knots k and k+1,
    which the OCP form folds into stage k through the transition."""
    return rollout_qp(cassie, swing_midpoint=4000.0)


def tight(P_up, q, A, l, u, backend="osqp"):
    s = (SparseQpSettings.accurate(max_iter=200000, polishing=False) if backend == "osqp" else
         SparseQpSettings.accurate(backend="proxsuite", eps_abs=1e-9, max_iter=20000))
    return FixedPatternQp(P_up, q, A, l, u, s).solve()


def objective(P_up, q, x):
    return float(0.5 * x @ (P_up @ x + P_up.T @ x - P_up.diagonal() * x) + q @ x)


def relaxation_bound(hq, y, l, u):
    """How far the optimum may drop when every general equality row gets the width w:
    by duality, at most w * sum |y| over those rows (plus round-off)."""
    eq = (hq.map.kind == 0) & (u - l <= 1e-12) & (np.abs(l) < 1e20)
    return hq.settings.hpipm_eq_width * float(np.abs(y[eq]).sum()) + 1e-7


@pytest.mark.parametrize("instance", ["cascaded_qp", "cascaded_qp_mid"])
def test_ocp_form_is_the_sparse_qp(instance, request):
    """OSQP's solution of the sparse QP satisfies the OCP transitions and has the same
    cost in the OCP blocks (so the two are one problem, variable for variable; with the
    cross-stage Hessian folded through the transitions too)."""
    nlp, solver, (P, q, A, l, u) = request.getfixturevalue(instance)
    st = nlp.stages
    hq = HpipmQp(st, solver.P, q, solver.A, l, u, SparseQpSettings.exact(column_scaling="none"))
    hq._pack()
    ref = tight(solver.P, q, solver.A, l, u)
    d, mp, B = ref.x, hq.map, hq.buf
    X = [d[s] for s in st.states]
    U = [d[s] for s in st.inputs]
    nA, nQ, nS = hq.sizes[0], int(mp.oQ[-1]), int(mp.oS[-1])
    worst, f = 0.0, 0.0
    for k in range(mp.N + 1):
        nx, nu = mp.nx[k], mp.nu[k]
        if k < mp.N:
            nx1 = mp.nx[k + 1]
            Ak = B["AB"][mp.oA[k]:mp.oA[k + 1]].reshape(nx, nx1).T
            Bk = B["AB"][nA + mp.oB[k]:nA + mp.oB[k + 1]].reshape(nu, nx1).T
            bk = B["b"][mp.ob[k]:mp.ob[k + 1]]
            worst = max(worst, float(np.abs(Ak @ X[k] + Bk @ U[k] + bk - X[k + 1]).max()))
        Q = B["cost"][mp.oQ[k]:mp.oQ[k + 1]].reshape(nx, nx).T
        S = B["cost"][nQ + mp.oS[k]:nQ + mp.oS[k + 1]].reshape(nx, nu).T
        R = B["cost"][nQ + nS + mp.oR[k]:nQ + nS + mp.oR[k + 1]].reshape(nu, nu).T
        qk = B["qr"][mp.ox[k]:mp.ox[k + 1]]
        rk = B["qr"][mp.ox[-1] + mp.ou[k]:mp.ox[-1] + mp.ou[k + 1]]
        f += 0.5 * X[k] @ Q @ X[k] + U[k] @ S @ X[k] + 0.5 * U[k] @ R @ U[k] + qk @ X[k] + rk @ U[k]
    assert worst < 1e-7
    assert f == pytest.approx(objective(solver.P, q, d), rel=1e-10, abs=1e-12)
    # every variable sits in some stage, transitions are square: N stages of the design
    assert mp.N == nlp.K + 1 + nlp.S
    assert np.all(mp.nx[1:nlp.K + 1] == 36 + 3)
    assert bool(mp.fold) == (instance == "cascaded_qp_mid")


@pytest.mark.parametrize("seed", [None, 0, 1])
def test_hpipm_equals_osqp_and_proxsuite_on_random_instances(cascaded_qp, seed):
    """The real QP (seed None) and the real QP with a random gradient and random
    inequality bounds tightened: the same minimiser and optimum as OSQP run tight (and
    ProxSuite on the real QP; it reports the tightened ones infeasible), residuals <=
    1e-6 on the sparse QP itself (multipliers are not unique here: swing-foot friction
    rows are degenerate, so duals are compared through the residual)."""
    nlp, solver, (P, q, A, l, u) = cascaded_qp
    check_hpipm_against_osqp(nlp, solver, P, q, A, l, u, seed)


def test_hpipm_with_a_cross_stage_hessian_equals_osqp(cascaded_qp_mid):
    """The between-knot clearance's Hessian couples stages; with it folded, HPIPM's
    solution and multipliers (the transition rows' given their folded term back) still
    meet 1e-6 residuals on the sparse QP and OSQP's optimum, on rows that are active."""
    nlp, solver, (P, q, A, l, u) = cascaded_qp_mid
    assert np.count_nonzero(solver.values.r[nlp.wb.r_swing_mid[0]]) >= 4
    check_hpipm_against_osqp(nlp, solver, P, q, A, l, u, None)


def check_hpipm_against_osqp(nlp, solver, P, q, A, l, u, seed):
    if seed is not None:
        rng = np.random.default_rng(seed)
        q = q + 0.05 * np.abs(q).max() * rng.standard_normal(len(q)) * (np.abs(q) > 0)
        ineq = (u - l > 1e-9) & (np.abs(l) < 1e20) & (np.abs(u) < 1e20)
        width = np.where(ineq, u - l, 0.0)
        l = np.where(ineq, l + 0.1 * rng.random(len(l)) * width, l)
    hq = HpipmQp(nlp.stages, solver.P, q, solver.A, l, u, SparseQpSettings.exact())
    r = hq.solve()
    assert r.status.ok and hq.info["fallback"] is None, hq.info     # HPIPM's own answer
    assert hq.info["ipm_iterations"] == r.iterations >= 1          # the profile's breakdown
    prim, dual = qp_residuals(solver.P, q, solver.A, l, u, r.x, r.y)
    assert prim <= 1.01e-6 and dual <= 1e-6
    fh = objective(solver.P, q, r.x)
    for backend in ("osqp", "proxsuite") if seed is None else ("osqp",):
        ref = tight(solver.P, q, solver.A, l, u, backend)
        assert ref.status.ok, backend
        fr = objective(solver.P, q, ref.x)
        assert abs(fh - fr) <= relaxation_bound(hq, ref.y, l, u), backend
        scale = np.maximum(1.0, np.abs(ref.x))
        assert np.max(np.abs(r.x - ref.x) / scale) < 2e-3, backend


def test_whole_body_qp_in_stage_form(cassie):
    from cfmpfc.terrain import flat
    from cfmpfc.transcription.whole_body import WholeBodyNlp
    nlp = WholeBodyNlp(cassie, flat())
    q0, v0 = nlp.nominal.q.copy(), np.zeros(cassie.nv)
    rough = nlp.pack(np.tile(q0, (nlp.K + 1, 1)), np.zeros((nlp.K + 1, nlp.nv)),
                     np.zeros((nlp.K, 12)), np.zeros((nlp.K, 2)), np.zeros((nlp.nt, nlp.nu)))
    nlp.update(0.3, q0, v0, rough)
    z = nlp.reference_guess()
    nlp.update(0.3, q0, v0, z)
    solver = SqpSolver(nlp, SqpSettings())
    P, q, A, l, u = solver.linearize(z)
    ref = tight(solver.P, q, solver.A, l, u)
    hq = HpipmQp(nlp.stages, solver.P, q, solver.A, l, u, SparseQpSettings.exact())
    r = hq.solve()
    assert r.status.ok
    prim, dual = qp_residuals(solver.P, q, solver.A, l, u, r.x, r.y)
    assert prim <= 1.01e-6 and dual <= 1e-6
    fr = objective(solver.P, q, ref.x)
    assert abs(objective(solver.P, q, r.x) - fr) <= relaxation_bound(hq, ref.y, l, u)


def test_bad_structures_and_data_are_named(cascaded_qp):
    nlp, solver, (P, q, A, l, u) = cascaded_qp
    st = nlp.stages
    with pytest.raises(ValueError, match="transition"):
        HpipmQp(StageStructure(st.states, st.inputs, (st.transitions[0][:-1],) + st.transitions[1:]),
                solver.P, q, solver.A, l, u)
    with pytest.raises(ValueError, match="in no stage"):
        HpipmQp(StageStructure(st.states, st.inputs[:-2] + (np.zeros(0, int), st.inputs[-1]),
                               st.transitions), solver.P, q, solver.A, l, u)
    with pytest.raises(ValueError, match="twice"):
        StageStructure((np.r_[0, 0], np.r_[1]), (np.zeros(0), np.zeros(0)), (np.r_[0],))
    hq = HpipmQp(st, solver.P, q, solver.A, l, u, SparseQpSettings.exact())
    with pytest.raises(ValueError, match="q needs shape"):
        hq.update(q=q[:-1])
    hq.update(q=np.where(np.arange(len(q)) == 5, np.nan, q))
    bad = hq.solve()                     # non-finite data: a status, never an exception
    assert not bad.status.ok and bad.x is None
    lo, hi = l.copy(), u.copy()          # infeasible: friction rows ask f_z >= 1 and <= -1
    rows = np.arange(nlp.wb.c_fric[0].start, nlp.wb.c_fric[0].stop)[1::5]
    lo[rows], hi[rows] = 1.0, -1.0
    hq.update(q=q, l=lo, u=hi)
    bad = hq.solve()
    assert not bad.status.ok and bad.x is None


def test_algorithm_3_on_hpipm_keeps_footsteps_in_their_stones(cassie, cascaded_qp):
    """CF-MPFC with the HPIPM backend (solve, project, polish): every tick ok, every QP's
    residuals measured on the sparse QP, and the polished footsteps inside their stones
    before any post-hoc correction (up to the 1e-6 equality width of the height row)."""
    from cfmpfc.commands.profile.cfmpfc import terrain_of
    from cfmpfc.commands.profile.sqp import QpRecorder
    from cfmpfc.control.cfmpfc import CfMpfc, CfmpfcSettings, plan_state_at
    from cfmpfc.transcription.cascaded import CascadedNlp
    terrain, x0 = terrain_of("stones", 1)
    nlp = CascadedNlp(cassie, terrain, None, cascaded_qp[0].wb.fn, cascaded_qp[0].fn)
    ctl = CfMpfc(nlp, CfmpfcSettings(backend="hpipm"))
    rec = QpRecorder(ctl.solver)
    ctl.solver.on_qp = rec
    q = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    q[0] += x0
    v, t = np.zeros(cassie.nv), 0.0
    for _ in range(3):
        tick = ctl.step(t, q, v, terrain.footholds)
        assert tick.status == "ok", tick.message
        assert tick.admm.polished and tick.admm.violation_before <= 2e-6
        assert tick.footsteps_inside
        t += 0.05
        q, v = plan_state_at(ctl.plan, cassie.model, t)
    assert max(rec.dual) <= 1e-6 and max(rec.primal) <= 1e-6  # HpipmQp checks it
