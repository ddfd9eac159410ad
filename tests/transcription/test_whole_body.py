"""Whole-body NLP (8.18) and its controller: exact linearisation, a converged solution that
Pinocchio's numeric dynamics agree with, a walking gait under real-time iterations, and
statuses (never exceptions) on bad input."""
import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from cfmpfc.control.whole_body_mpc import WholeBodyMpc, WholeBodyMpcSettings, plan_state
from cfmpfc.models.cassie import load_cassie
from cfmpfc.sqp.codegen import CodegenSettings
from cfmpfc.sqp.sparse_qp import SparseQpSettings
from cfmpfc.sqp.sqp import NlpValues, SqpSettings, SqpSolver, SqpStatus
from cfmpfc.terrain import Box, Terrain, flat
from cfmpfc.transcription.whole_body import (CostWeights, WholeBodyFunctions, WholeBodyNlp,
                                             WholeBodySettings)


@pytest.fixture(scope="session")
def cassie():
    return load_cassie()


@pytest.fixture(scope="session")
def settings(tmp_path_factory):
    cache = tmp_path_factory.getbasetemp() / "wb-codegen"       # shared by the test files
    return WholeBodySettings(codegen=CodegenSettings(flags=("-O0", "-fPIC", "-shared"),
                                                     cache_dir=str(cache)))


@pytest.fixture(scope="session")
def functions(cassie, settings):
    return WholeBodyFunctions(cassie, settings)


@pytest.fixture(scope="session")
def nlp(cassie, settings, functions):
    return WholeBodyNlp(cassie, flat(), settings, functions)


@pytest.fixture(scope="session")
def nlp_mid(cassie, settings, functions):
    """The same problem with the between-knot clearance on (CostWeights.swing_midpoint)."""
    weights = dataclasses.replace(settings.weights, swing_midpoint=4000.0)
    return WholeBodyNlp(cassie, flat(), dataclasses.replace(settings, weights=weights), functions)


def standing_start(nlp, t=0.0):
    q0, v0 = nlp.nominal.q.copy(), np.zeros(nlp.nv)
    rough = nlp.pack(np.tile(q0, (nlp.K + 1, 1)), np.zeros((nlp.K + 1, nlp.nv)),
                     np.zeros((nlp.K, 12)), np.zeros((nlp.K, 2)), np.zeros((nlp.nt, nlp.nu)))
    nlp.update(t, q0, v0, rough)
    z = nlp.reference_guess()
    nlp.update(t, q0, v0, z)
    return q0, v0, z


def dense(structure, vals):
    R = np.zeros((structure.n_res, structure.n_step))
    C = np.zeros((structure.n_con, structure.n_step))
    R[structure.res_rows, structure.res_cols] = vals.R
    C[structure.con_rows, structure.con_cols] = vals.C
    return R, C


def central_differences(nlp, z, rows, eps=1e-6):
    """(len(rows), n_step): the residual rows' derivative along each step direction."""
    s = nlp.structure
    plus, minus = NlpValues.allocate(s), NlpValues.allocate(s)
    out = np.zeros((len(rows), s.n_step))
    for c in range(s.n_step):
        e = np.zeros(s.n_step)
        e[c] = eps
        nlp.evaluate(nlp.retract(z, e), plus, False)
        nlp.evaluate(nlp.retract(z, -e), minus, False)
        out[:, c] = (plus.r[rows] - minus.r[rows]) / (2 * eps)
    return out


def test_settings_validate_and_name_the_field():
    for kw, field in (({"knots": 1}, "knots"), ({"torque_knots": 40}, "torque_knots"),
                      ({"mu": -0.1}, "mu"), ({"swing_decay": 1.5}, "swing_decay"),
                      ({"velocity": (0.5,)}, "velocity"), ({"swing_height": 0.9}, "swing_height"),
                      ({"min_separation": -0.1}, "min_separation")):
        with pytest.raises(ValueError, match=field):
            WholeBodySettings(**kw)
    with pytest.raises(ValueError, match="CostWeights.q"):
        CostWeights(q=(1.0,) * 18)
    with pytest.raises(ValueError, match="CostWeights.foothold"):
        CostWeights(foothold=-1.0)
    with pytest.raises(ValueError, match="CostWeights.separation"):
        CostWeights(separation=float("nan"))


def test_problem_layout(nlp, cassie):
    s = nlp.structure
    K, nt = nlp.K, nlp.nt
    assert s.n_step == (K + 1) * 2 * cassie.nv + K * 14 + nt * cassie.nu
    assert s.n_var == s.n_step + K + 1                     # one extra quaternion entry per knot
    # full inverse dynamics while torques exist, the 8 unactuated rows afterwards
    assert nlp.c_dyn_full[0].stop - nlp.c_dyn_full[0].start == 18 * nt
    assert nlp.c_dyn_pass[0].stop - nlp.c_dyn_pass[0].start == 8 * (K - nt)
    assert nlp.fn.unactuated.tolist() == [0, 1, 2, 3, 4, 5, cassie.v_index("left_ankle"),
                                          cassie.v_index("right_ankle")]


def test_compiled_functions_equal_casadi(functions):
    rng = np.random.default_rng(3)
    for fam in functions.families.values():
        f = fam.jac.map(fam.knots)
        args = [rng.normal(size=(f.size1_in(i), fam.knots)) for i in range(f.n_in())]
        for a, (name, kind) in zip(args, fam.args):
            if kind == "q":
                a[3:7] /= np.linalg.norm(a[3:7], axis=0)
            if name == "h":
                a[:] = 0.05
        ref = [np.asarray(ca_out.nonzeros()) for ca_out in f(*args)]
        out = fam.call_jac(*args)
        for x, y in zip(out, ref):
            assert np.allclose(x, y, rtol=1e-10, atol=1e-10), fam.name


def test_linearised_qp_equals_finite_differences(nlp_mid, cassie):
    """At a random iterate in single stance, R and C (hence the QP) match central
    differences along every step direction (the between-knot clearance rows too, along
    both knots of their interval), and the QP is the Gauss-Newton one of R."""
    nlp = nlp_mid
    rng = np.random.default_rng(1)
    standing_start(nlp, t=0.3)
    z = nlp.reference_guess()
    K = nlp.K
    Q = z[nlp.zs[0]].reshape(K + 1, cassie.nq)
    for k in range(K + 1):
        Q[k] = pin.integrate(cassie.model, Q[k], 0.05 * rng.standard_normal(cassie.nv))
    for sl, scale in zip(nlp.zs[1:], (0.2, 20.0, 20.0, 5.0)):
        z[sl] += scale * rng.standard_normal(z[sl].size)
    s = nlp.structure
    vals = NlpValues.allocate(s)
    nlp.evaluate(z, vals, True)
    R, C = dense(s, vals)
    plus, minus = NlpValues.allocate(s), NlpValues.allocate(s)
    Rf, Cf = np.zeros_like(R), np.zeros_like(C)
    eps = 1e-6
    for j in range(s.n_step):
        e = np.zeros(s.n_step)
        e[j] = eps
        nlp.evaluate(nlp.retract(z, e), plus, False)
        nlp.evaluate(nlp.retract(z, -e), minus, False)
        Rf[:, j] = (plus.r - minus.r) / (2 * eps)
        Cf[:, j] = (plus.c - minus.c) / (2 * eps)
    tol = 1e-6 * max(1.0, np.abs(Rf).max())
    assert np.abs(R - Rf).max() <= tol
    # the between-knot clearance rows are exercised, with both knots of their interval
    mid = np.arange(s.n_res)[nlp.r_swing_mid[0]]
    L = nlp.layout
    for j in range(1, K):
        rows = mid[4 * (j - 1):4 * j]
        for knot in (j, j + 1):
            cols = np.r_[L.DQ[knot], L.DV[knot]]
            if np.abs(Rf[np.ix_(rows, cols)]).max() > 0:
                assert np.abs(R[np.ix_(rows, cols)]).max() > 0
    active = np.abs(Rf[mid]).max(1) > 0
    assert active.sum() >= 4
    assert any(np.abs(Rf[np.ix_(mid[4 * (j - 1):4 * j], np.r_[L.DQ[j], L.DV[j]])]).max() > 0
               for j in range(1, K))            # ... including their start knot's columns
    assert np.abs(C - Cf).max() <= 1e-6 * max(1.0, np.abs(Cf).max())
    solver = SqpSolver(nlp, SqpSettings(regularization=1e-8))
    P, q, A, l, u = solver.linearize(z)
    assert np.allclose(P.toarray(), R.T @ R + 1e-8 * np.eye(s.n_step), atol=1e-6)
    assert np.allclose(q, R.T @ vals.r, atol=1e-6)
    assert np.allclose(A.toarray(), Cf, atol=1e-6 * np.abs(Cf).max())
    assert np.allclose(l, vals.lo - vals.c) and np.allclose(u, vals.hi - vals.c)


def pinocchio_dynamics_residual(cassie, q, v, a, lc, lh, u):
    """M a + h - J_c' lambda_c - J_h' lambda_h - B u by pin.rnea with external forces."""
    model, data = cassie.model, cassie.model.createData()
    pin.framesForwardKinematics(model, data, q)
    fext = [pin.Force.Zero() for _ in range(model.njoints)]
    for i, fid in enumerate(cassie.contact_frame_ids):
        f = lc[3 * i:3 * i + 3]
        p = data.oMf[fid].translation
        joint = model.frames[fid].parentJoint
        fext[joint] += data.oMi[joint].actInv(pin.Force(f, np.cross(p, f)))
    tau = pin.rnea(model, data, q, v, a, fext)
    return tau - cassie.phi_jacobian(q).T @ lh - cassie.B @ u


def test_converged_solution_satisfies_pinocchio_dynamics_and_limits(nlp, cassie):
    q0, v0, z = standing_start(nlp, t=0.0)
    res = SqpSolver(nlp, SqpSettings(max_iter=20, qp=SparseQpSettings.accurate())).solve(z)
    assert res.status is SqpStatus.CONVERGED, res.table()
    assert res.iterations <= 20 and res.violation <= 1e-6
    plan = nlp.unpack(res.z)
    h = np.diff(plan.times)
    mu = nlp.settings.mu
    for k in range(nlp.K):
        a = (plan.v[k + 1] - plan.v[k]) / h[k]
        u = plan.u[k] if k < nlp.nt else np.zeros(cassie.nu)
        r = pinocchio_dynamics_residual(cassie, plan.q[k], plan.v[k], a, plan.lambda_c[k],
                                        plan.lambda_h[k], u)
        rows = slice(None) if k < nlp.nt else nlp.fn.unactuated
        assert np.abs(r[rows]).max() <= 1e-6, (k, np.abs(r[rows]).max())
        f = plan.lambda_c[k].reshape(4, 3)
        for i in range(4):
            if plan.contact[k, i]:
                assert f[i, 2] >= -1e-6
                assert np.all(np.abs(f[i, :2]) <= mu / np.sqrt(2) * f[i, 2] + 1e-6)
            else:
                assert np.abs(f[i]).max() <= 1e-6
    for k in range(1, nlp.K + 1):
        assert np.all(plan.q[k, 7:] >= cassie.q_lower - 1e-6)
        assert np.all(plan.q[k, 7:] <= cassie.q_upper + 1e-6)
        assert np.abs(cassie.phi_jacobian(plan.q[k]) @ plan.v[k]).max() <= 1e-6
        active = plan.contact[k]
        if active.any():
            vel = cassie.contact_jacobian(plan.q[k]) @ plan.v[k]
            assert np.abs(vel.reshape(4, 3)[active]).max() <= 1e-5
    assert np.all(np.abs(plan.u) <= cassie.u_limit + 1e-6)
    assert np.allclose(plan.q[0], q0) and np.allclose(plan.v[0], v0)


def rolling(cassie, functions, settings, terrain, ticks, qp):
    nlp = WholeBodyNlp(cassie, terrain, settings, functions)
    mpc = WholeBodyMpc(nlp, WholeBodyMpcSettings(sqp=SqpSettings(max_iter=1, qp=qp)))
    q, v, t = nlp.nominal.q.copy(), np.zeros(cassie.nv), 0.0
    tick = mpc.step(t, q, v, iterations=10)
    log = []
    for _ in range(ticks):
        assert tick.status == "ok", tick.message
        dt = tick.plan.times[1] - tick.plan.times[0]
        q, v = plan_state(tick.plan, cassie.model, tick.plan.times[0] + dt)
        t += dt
        log.append((t, q.copy(), cassie.contact_positions(q)[:, 2]))
        tick = mpc.step(t, q, v)
    return nlp, mpc, log


@pytest.mark.parametrize("budget", ["accurate", "real_time"])
def test_real_time_iterations_walk(cassie, functions, settings, budget):
    """Rolling the state along the plan, one SQP iteration per tick: the feet alternate on
    the schedule and the pelvis advances at the commanded speed (within 20 %), both with
    accurate QPs and with the real-time preset (30 OSQP iterations per tick)."""
    walk = dataclasses.replace(settings, weights=CostWeights(foothold=10.0))
    qp = (SparseQpSettings.real_time(eps_abs=1e-4, eps_rel=1e-4, max_iter=4000)
          if budget == "accurate" else SparseQpSettings.real_time())
    nlp, _, log = rolling(cassie, functions, walk, flat(), 40, qp)
    times = np.array([e[0] for e in log])
    x = np.array([e[1][0] for e in log])
    z = np.array([e[2] for e in log])
    gait = nlp.gait
    for t, heights in zip(times, z):
        contact = gait.phase(t + 1e-9).contact     # a boundary knot belongs to the next phase
        for foot in (0, 1):
            if contact[foot]:
                assert heights[2 * foot:2 * foot + 2].max() < 0.015, (t, heights)
    for start in (0.2, 0.6, 1.0, 1.4):       # every swing lifts its foot
        during = (times > start + 0.1) & (times < start + 0.2)
        foot = gait.phase(start + 0.01).contact.index(False)
        assert z[during][:, 2 * foot].max() > 0.03, start
    walking = times >= 0.6
    speed = np.polyfit(times[walking], x[walking], 1)[0]
    assert speed == pytest.approx(walk.velocity[0], rel=0.2)


def test_bad_input_gives_a_status_not_an_exception(cassie, functions, settings):
    nlp = WholeBodyNlp(cassie, flat(), settings, functions)
    mpc = WholeBodyMpc(nlp)
    q, v = nlp.nominal.q.copy(), np.zeros(cassie.nv)
    bad = q.copy()
    bad[9] = np.nan
    tick = mpc.step(0.0, bad, v)
    assert tick.status == "invalid_state" and "NaN" in tick.message and tick.plan is None
    assert mpc.step(0.0, q, np.full(cassie.nv, np.inf)).status == "invalid_state"
    assert mpc.step(np.nan, q, v).status == "invalid_state"
    assert mpc.step(0.0, q[:5], v).status == "invalid_state"
    out = q.copy()
    out[7 + cassie.joint_names.index("left_knee")] = cassie.q_upper[3] + 0.3
    tick = mpc.step(0.0, out, v)
    assert tick.status == "joint_limits" and "left_knee" in tick.message
    good = mpc.step(0.0, q, v)
    assert good.status == "ok" and good.plan is not None
    tick = mpc.step(0.05, bad, v)                  # keeps the previous plan and says so
    assert tick.status == "invalid_state" and tick.used_previous_plan and tick.plan is good.plan


def test_infeasible_qp_gives_a_status(cassie, functions, settings):
    """A 1.5 m wall where the right foot must land: the touchdown rows cannot be met
    within the joint limits, so the QP is infeasible -- reported, the old plan kept."""
    wall = Terrain("wall", (Box([0.0, 0.0, -0.25], [4.0, 4.0, 0.5]),
                            Box([0.0, -0.15, 0.75], [1.0, 0.2, 1.5])), goal_x=1.0)
    nlp = WholeBodyNlp(cassie, wall, settings, functions)
    mpc = WholeBodyMpc(nlp, WholeBodyMpcSettings(sqp=SqpSettings(
        max_iter=1, qp=SparseQpSettings.accurate())))
    tick = mpc.step(0.0, nlp.nominal.q.copy(), np.zeros(cassie.nv))
    assert tick.status == "solver_failed", tick.message
    assert tick.sqp is not None and tick.sqp.status is SqpStatus.QP_FAILED
    assert tick.plan is None and not tick.used_previous_plan


def test_solve_to_tolerance_converges_with_the_between_knot_clearance(nlp_mid):
    """With the rows on (their Jacobian spans two knots, so HPIPM's OCP form folds the
    cross-stage Hessian through the transition), a solve to tolerance converges on OSQP
    and on HPIPM, to the same solution, while the rows are active."""
    from cfmpfc.sqp.sqp import SqpStatus
    nlp = nlp_mid
    _, _, z = standing_start(nlp, t=0.3)
    out = {}
    for backend, qp in (("osqp", SparseQpSettings.accurate()), ("hpipm", SparseQpSettings.exact())):
        res = SqpSolver(nlp, SqpSettings(max_iter=30, qp=qp)).solve(z.copy())
        assert res.status is SqpStatus.CONVERGED, (backend, res.status, res.message)
        out[backend] = res
    a, b = out["osqp"], out["hpipm"]
    assert b.cost == pytest.approx(a.cost, rel=1e-4)     # both stop at tol_step / tol_cost
    assert np.abs(a.z - b.z).max() < 1e-2 * max(1.0, np.abs(a.z).max())
    vals = NlpValues.allocate(nlp.structure)
    nlp.evaluate(b.z, vals, False)
    assert np.count_nonzero(vals.r[nlp.r_swing_mid[0]]) >= 2


def test_swing_clearance_between_knots_is_the_trapezoidal_midpoint(nlp_mid, cassie):
    """The midpoint rows of intervals 1..K-1 from Pinocchio: toe and heel positions at both
    knots and their world velocities (getFrameVelocity, LOCAL_WORLD_ALIGNED), combined as
    the trapezoidal interpolation's midpoint, (p_k + p_k+1)/2 + h_k/8 (v_k - v_k+1), and
    measured against flat ground with the clearance profile at the interval's middle."""
    nlp = nlp_mid
    rng = np.random.default_rng(3)
    standing_start(nlp, t=0.3)
    z = nlp.reference_guess()
    K, s = nlp.K, nlp.structure
    Q = z[nlp.zs[0]].reshape(K + 1, cassie.nq)
    V = z[nlp.zs[1]].reshape(K + 1, cassie.nv)
    V += 0.3 * rng.standard_normal(V.shape)
    vals = NlpValues.allocate(s)
    nlp.evaluate(z, vals, True)
    model, data = cassie.model, cassie.model.createData()

    def points(k):
        pin.forwardKinematics(model, data, Q[k], V[k])
        pin.updateFramePlacements(model, data)
        vel = [pin.getFrameVelocity(model, data, f, pin.LOCAL_WORLD_ALIGNED).linear
               for f in cassie.contact_frame_ids]
        return cassie.contact_positions(Q[k]).reshape(4, 3), np.array(vel)

    w, sett = nlp.settings.weights.swing_midpoint, nlp.settings
    frac = nlp.gait.swing_fraction((nlp.times[1:-1] + nlp.times[2:]) / 2)
    got = vals.r[nlp.r_swing_mid[0]].reshape(K - 1, 4)
    swinging = 0
    for j in range(1, K):
        (p0, v0), (p1, v1) = points(j), points(j + 1)
        h = nlp.h[j]
        mid = (p0 + p1) / 2 + h / 8 * (v0 - v1)
        for i in range(4):
            fr = frac[j - 1, i // 2]
            if np.isnan(fr):
                want = 0.0
            else:
                swinging += 1
                weight = np.sqrt(2 * h * sett.swing_decay ** (j + 0.5) * w)
                want = weight * max(0.0, sett.swing_height * np.sin(np.pi * fr) - mid[i, 2])
            assert got[j - 1, i] == pytest.approx(want, rel=1e-7, abs=1e-10), (j, i)
    assert swinging >= 8 and np.count_nonzero(got) >= 4


def test_swing_foot_keeps_its_lateral_gap_from_the_stance_foot(nlp, cassie):
    """The separation hinge on a swinging foot's y row: its value from Pinocchio's foot
    points, zero where the gap is wide enough, and its Jacobian (both feet's columns)
    equal to central differences."""
    standing_start(nlp, t=0.3)
    z = nlp.reference_guess()
    K, s = nlp.K, nlp.structure
    Q = z[nlp.zs[0]].reshape(K + 1, cassie.nq)
    swinging = ~nlp.contact[1:, [0, 2]]                        # (K, foot) at knots 1..K
    assert swinging.any() and not swinging.all()
    sw_foot = int(np.flatnonzero(swinging.any(0))[0])
    roll = cassie.q_index(("left", "right")[sw_foot] + "_hip_roll")
    for k in range(1, K + 1):                                  # swing leg adducted: feet close
        Q[k, roll] += -0.2 if sw_foot == 0 else 0.2
    vals = NlpValues.allocate(s)
    nlp.evaluate(z, vals, True)
    w, gap_min = nlp.settings.weights.separation, nlp.settings.min_separation
    wk = np.r_[nlp.h[0] / 2, (nlp.h[:-1] + nlp.h[1:]) / 2, nlp.h[-1] / 2]
    y_rows = vals.r[nlp.r_foot[0]].reshape(K, 2, 2)[:, :, 1]
    active = 0
    for j in range(K):
        mid = cassie.contact_positions(Q[j + 1]).reshape(2, 2, 3).mean(1)
        hinge = gap_min - (mid[0, 1] - mid[1, 1])
        for f in range(2):
            want = np.sqrt(2 * wk[j + 1] * w) * max(hinge, 0.0) if swinging[j, f] else 0.0
            assert y_rows[j, f] == pytest.approx(want, rel=1e-9, abs=1e-12), (j, f)
            active += swinging[j, f] and hinge > 0
    assert active >= 3                                           # the test exercises the hinge
    R, _ = dense(s, vals)
    rows = np.arange(s.n_res)[nlp.r_foot[0]].reshape(K, 2, 2)[:, :, 1][swinging]
    Rf = central_differences(nlp, z, rows)
    assert np.abs(R[rows] - Rf).max() <= 1e-6 * max(1.0, np.abs(Rf).max())


def test_tarsus_clearance_rows_from_pinocchio_and_their_jacobian(cassie, settings, functions):
    """CostWeights.swing_shank: at knots 1..K, N_SHANK rows per knot, sqrt(2 w_k W) max(0,
    SHANK_CLEARANCE - phi) at SHANK_POINTS on each tarsus placed by Pinocchio (oMf), phi
    the terrain's signed distance; the Jacobian equals central differences; at weight 0
    the rows do not exist (the default layout)."""
    from cfmpfc.transcription.reference import TerrainDistance
    from cfmpfc.transcription.whole_body_costs import N_SHANK, SHANK_CLEARANCE, SHANK_POINTS
    # a slab ahead of the feet, its top 1.4 cm under the tarsi's lower points as they pass
    ledge = Terrain("ledge", (Box([1.0, 0.0, -0.5], [4.0, 2.0, 1.0]),
                              Box([0.33, 0.0, -0.39], [0.54, 2.0, 1.0])), goal_x=2.0, margin=0.04)
    W = 4000.0
    on = dataclasses.replace(settings, weights=dataclasses.replace(settings.weights,
                                                                   swing_shank=W))
    nlp = WholeBodyNlp(cassie, ledge, on, functions)
    plain = WholeBodyNlp(cassie, ledge, settings, functions)
    assert nlp.structure.n_res == plain.structure.n_res + N_SHANK * nlp.K
    assert not hasattr(plain, "r_shank")
    standing_start(nlp, t=0.3)
    z = nlp.reference_guess()
    K, s = nlp.K, nlp.structure
    Q = z[nlp.zs[0]].reshape(K + 1, cassie.nq)
    vals = NlpValues.allocate(s)
    nlp.evaluate(z, vals, True)
    model, data = cassie.model, cassie.model.createData()
    td = TerrainDistance(ledge)
    wk = np.r_[nlp.h[0] / 2, (nlp.h[:-1] + nlp.h[1:]) / 2, nlp.h[-1] / 2]
    got = vals.r[nlp.r_shank[0]].reshape(K, N_SHANK)
    for j in range(K):
        pin.framesForwardKinematics(model, data, Q[j + 1])
        pts = [data.oMf[model.getFrameId(f"{side}_tarsus")].act(np.array(p))
               for side in ("left", "right") for p in SHANK_POINTS]
        phi = td.distance(np.array(pts))[0]
        want = np.sqrt(2 * wk[j + 1] * W) * np.maximum(0.0, SHANK_CLEARANCE - phi)
        assert got[j] == pytest.approx(want, rel=1e-9, abs=1e-12), j
    assert np.count_nonzero(got) >= 4                   # the ledge reaches the lower points
    R, _ = dense(s, vals)
    rows = np.arange(s.n_res)[nlp.r_shank[0]][got.ravel() > 0]
    Rf = central_differences(nlp, z, rows)
    assert np.abs(R[rows] - Rf).max() <= 1e-6 * max(1.0, np.abs(Rf).max())


def test_tarsus_points_lie_on_the_simulated_tarsus_capsule_axis(cassie):
    """SHANK_POINTS against MuJoCo's own geometry: on the axis of each tarsus capsule, in
    a standing pose and in a bent one."""
    mujoco = pytest.importorskip("mujoco")
    from cfmpfc.sim.mujoco_cassie import CassieSim, pinocchio_to_mujoco
    from cfmpfc.transcription.whole_body_costs import SHANK_POINTS
    sim = CassieSim(cassie, flat())
    m, d = sim.model, sim.data
    model, data = cassie.model, cassie.model.createData()
    q0 = cassie.nominal_configuration(stance_width=0.2, pelvis_height=0.95)
    bent = q0.copy()
    for side in ("left", "right"):
        bent[cassie.q_index(f"{side}_hip_pitch")] += 0.3
        bent[cassie.q_index(f"{side}_knee")] -= 0.3
    for q in (q0, bent):
        d.qpos[:], _ = pinocchio_to_mujoco(q, np.zeros(cassie.nv))
        mujoco.mj_forward(m, d)
        pin.framesForwardKinematics(model, data, q)
        for side in ("left", "right"):
            body = m.body(f"{side}_tarsus").id
            (g,) = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body
                    and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
            c, axis, half = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3)[:, 2], m.geom_size[g][1]
            for p in SHANK_POINTS:
                x = data.oMf[model.getFrameId(f"{side}_tarsus")].act(np.array(p))
                t = float(np.dot(x - c, axis))
                assert abs(t) <= half + 1e-3                       # within the capsule's length
                assert np.linalg.norm(x - c - t * axis) < 0.005    # on its axis
