"""The OSC QP of eq. 4.28: its solution satisfies the dynamics, holonomic and soft contact
rows (4.28b-d) evaluated with independent Pinocchio calls, lies in the friction cones and
the effort limits, and equals the exact conic reference (Clarabel)."""
import numpy as np
import pinocchio as pin
import pytest

from cfmpfc.control.osc import (InputCost, OperationalSpaceController, OscQp, OscSettings,
                                make_cone_solver, stance_contacts)
from cfmpfc.control.osc_outputs import (ComOutput, Gains, JointOutput, PelvisOrientationOutput,
                                        RelativeFootOutput, rotation_log, yaw_rotation)
from cfmpfc.models.cassie import LWA, load_cassie
from cfmpfc.models.cassie_kinematics import CassieKinematics
from cfmpfc.sqp.cone_qp import objective, violations

MU = 0.8


@pytest.fixture(scope="module")
def cassie():
    return load_cassie(springs=True)


def random_case(cassie, rng):
    """A perturbed standing state with a yawed pelvis and random task commands."""
    q = cassie.nominal_configuration()
    q[7:] += 0.05 * rng.standard_normal(cassie.nq - 7)
    q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(0.05 * rng.standard_normal(),
                                                0.05 * rng.standard_normal(),
                                                rng.uniform(-np.pi, np.pi))).coeffs()
    v = 0.3 * rng.standard_normal(cassie.nv)
    kin = CassieKinematics(cassie).update(q, v)
    com = ComOutput("com", Gains((0, 0, 10), (0, 0, 80), (0, 0, 10)))
    com.world_reference(kin, kin.com + [0, 0, 0.02 * rng.standard_normal()])
    pelvis = PelvisOrientationOutput("pelvis", Gains((2, 4, 0.02), (200, 200, 0), (10, 10, 10)))
    pelvis.set_target(yaw_rotation(kin.pelvis_yaw), [0, 0, 0.2])
    swing = RelativeFootOutput("swing", Gains((4, 4, 2), (400, 400, 400), (20, 20, 25)))
    swing.set_feet(1, 0)
    p, _, _ = kin.ankle_terms(1)
    swing.world_reference(kin, p - kin.foot_point(0) + 0.03 * rng.standard_normal(3),
                          np.zeros(3), np.zeros(3))
    toe = JointOutput("toe", Gains((1,), (1500,), (10,)), cassie.q_index("right_toe"),
                      cassie.v_index("right_toe"))
    toe.set_reference([q[cassie.q_index("right_toe")] + 0.05])
    return q, v, kin, [com, pelvis, swing, toe]


def independent_terms(cassie, q, v):
    """M, h, J_h, Jdot_h v, J_c, Jdot_c v (world axes) from separate Pinocchio calls."""
    m, d = cassie.model, cassie.model.createData()
    M = pin.crba(m, d, q)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.rnea(m, d, q, v, np.zeros(cassie.nv))
    joints = cassie.description["joints"]
    for name in cassie.joint_names:
        h[cassie.v_index(name)] += float(joints[name].get("damping", 0.0)) * v[cassie.v_index(name)]
    for name, k in zip(cassie.spring_names, cassie.spring_stiffness):
        h[cassie.v_index(name)] += k * q[cassie.q_index(name)]
    pin.forwardKinematics(m, d, q, v, np.zeros(cassie.nv))
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    Jc = np.array([pin.getFrameJacobian(m, d, f, LWA)[:3] for f in cassie.contact_frame_ids])
    ac = np.array([pin.getFrameClassicalAcceleration(m, d, f, LWA).linear
                   for f in cassie.contact_frame_ids])
    rows, drift = [], []
    for a, b in cassie.loop_frame_ids:
        r = d.oMf[a].translation - d.oMf[b].translation
        J = pin.getFrameJacobian(m, d, a, LWA)[:3] - pin.getFrameJacobian(m, d, b, LWA)[:3]
        acc = (pin.getFrameClassicalAcceleration(m, d, a, LWA).linear
               - pin.getFrameClassicalAcceleration(m, d, b, LWA).linear)
        n = r / np.linalg.norm(r)
        w = J @ v
        rows.append(n @ J)
        drift.append(n @ acc + (w @ w - (n @ w) ** 2) / np.linalg.norm(r))
    for name in cassie.spring_names:
        e = np.zeros(cassie.nv)
        e[cassie.v_index(name)] = 1.0
        rows.append(e)
        drift.append(0.0)
    return M, h, np.array(rows), np.array(drift), Jc, ac


@pytest.mark.parametrize("feet", [(0, 1), (0,), (1,)])
def test_solution_satisfies_4_28_and_matches_the_conic_reference(cassie, feet):
    rng = np.random.default_rng(11 + len(feet) + feet[0])
    clarabel = make_cone_solver("clarabel")
    for trial in range(4):
        q, v, kin, outputs = random_case(cassie, rng)
        osc = OperationalSpaceController(cassie, make_cone_solver("fccqp"), OscSettings())
        caps = {1: 150.0} if len(feet) == 2 else None
        contacts = stance_contacts(feet, normal_max=caps)
        tasks = [o.command(kin) for o in outputs]
        u_prev = rng.uniform(-20, 20, cassie.nu)
        costs = [InputCost(4, 3.0, 10.0)]
        sol = osc.solve(kin, contacts, tasks, u_prev, costs)
        assert sol.ok, sol.status
        problem = sol.problem
        problem.validate()                           # the fast builder makes valid data
        M, h, Jh, dh, Jc, ac = independent_terms(cassie, q, v)
        R = yaw_rotation(kin.pelvis_yaw)
        f_world = sol.lambda_c @ R.T                 # pelvis-yaw frame -> world
        scale = 1.0 + np.abs(h).max()
        dyn = M @ sol.vdot + h - cassie.B @ sol.u - Jh.T @ sol.lambda_h - \
            np.einsum("pik,pi->k", Jc, f_world)
        assert np.abs(dyn).max() <= 1e-6 * scale                            # 4.28b
        assert np.abs(Jh @ sol.vdot + dh).max() <= 1e-6                      # 4.28c
        k = 0
        for c in contacts:                                                   # 4.28d
            axes = (0, 1, 2) if c.forward_active else (1, 2)
            row = (R.T @ (Jc[c.index] @ sol.vdot + ac[c.index]))[list(axes)]
            assert np.abs(row + sol.eps[k:k + len(axes)]).max() <= 1e-6
            k += len(axes)
        t, n = np.hypot(sol.lambda_c[:, 0], sol.lambda_c[:, 1]), sol.lambda_c[:, 2]
        assert np.all(t <= MU * n + 1e-6 * (1 + np.abs(n)))                  # 4.28e
        assert np.all(np.abs(sol.u) <= cassie.u_limit + 1e-6)                # 4.28f
        active = {c.index for c in contacts}
        for p in range(4):
            if p not in active:
                assert np.abs(sol.lambda_c[p]).max() <= 1e-9
        if caps:
            assert sol.lambda_c[2:, 2].max() <= 150.0 + 1e-6
        ref = clarabel.solve(problem)
        assert ref.status.usable
        eq, cone, bound = violations(problem, ref.z)
        assert max(eq, cone, bound) < 1e-6
        z = np.r_[sol.vdot, sol.u, sol.lambda_h, sol.lambda_c.ravel(), sol.eps]
        assert objective(problem, z) == pytest.approx(objective(problem, ref.z), rel=1e-5,
                                                      abs=1e-6)
        assert sol.u == pytest.approx(ref.z[22:32], abs=2e-2 * (1 + np.abs(ref.z[22:32]).max()))


@pytest.mark.parametrize("kernels", ["compiled", "numpy"])
def test_contact_damping_asks_stance_points_to_stop(cassie, kernels):
    """With contact_damping c (and a contact's own damping d) the contact rows of 4.28d
    read J_c vdot + eps = -(Jdot_c v + (c + d) J_c v) (Pinocchio's terms, in the
    pelvis-yaw frame); with c = d = 0 the rows are eq. 4.28d itself."""
    rng = np.random.default_rng(5)
    q, v, kin, outputs = random_case(cassie, rng)
    tasks = [o.command(kin) for o in outputs]
    contacts = stance_contacts((0, 1))
    M, h, Jh, dh, Jc, ac = independent_terms(cassie, q, v)
    R = yaw_rotation(kin.pelvis_yaw)
    per_foot = stance_contacts((0, 1), damping={1: 40.0})      # the right foot's own
    assert [p.damping for p in per_foot] == [0.0, 0.0, 40.0, 40.0]
    for c, points in ((0.0, contacts), (25.0, contacts), (0.0, per_foot), (25.0, per_foot)):
        qp = OscQp(cassie, OscSettings(contact_damping=c, kernels=kernels))
        problem = qp.build(kin, points, tasks, np.zeros(cassie.nu))
        rows = problem.b_eq[cassie.nv + qp.nh:]
        want = []
        for pt in points:
            axes = [0, 1, 2] if pt.forward_active else [1, 2]
            want.extend(-(R.T @ (ac[pt.index] + (c + pt.damping) * Jc[pt.index] @ v))[axes])
        assert rows == pytest.approx(np.array(want), abs=1e-8 * (1 + np.abs(want).max()))


def test_tasks_are_tracked_when_nothing_conflicts(cassie):
    """With one task, a double stance and no input smoothing, the commanded CoM-height
    acceleration is met (only the tiny regularisations stand in its way)."""
    rng = np.random.default_rng(2)
    q, v, kin, outputs = random_case(cassie, rng)
    osc = OperationalSpaceController(cassie, make_cone_solver("fccqp"),
                                     OscSettings(w_input_smoothing=0.0))
    J, Jdv, ydd, W = outputs[0].command(kin)
    sol = osc.solve(kin, stance_contacts((0, 1)), [(J, Jdv, ydd, W)], np.zeros(cassie.nu))
    assert sol.ok
    assert (J @ sol.vdot + Jdv)[2] == pytest.approx(ydd[2], abs=5e-3 * (1 + abs(ydd[2])))


def test_joint_acceleration_bounds_keep_joints_inside_their_limits(cassie):
    osc = OperationalSpaceController(cassie, make_cone_solver("fccqp"), OscSettings())
    qp = osc.qp
    q = cassie.nominal_configuration()
    v = np.zeros(cassie.nv)
    iq, iv = cassie.q_index("left_knee"), cassie.v_index("left_knee")
    q[iq] = cassie.q_lower[iq - 7] + 0.01              # inside the margin, at rest
    v[iv] = -5.0                                       # and moving toward the stop
    lo, hi = qp.joint_acceleration_bounds(q, v)
    k = list(qp._limit_v).index(iv)
    assert lo[k] > 0                                   # must accelerate away from the stop
    assert lo[k] <= OscSettings().limit_accel


def test_spring_damping_acts_on_the_knee_motors_only(cassie):
    osc = OperationalSpaceController(cassie, make_cone_solver("fccqp"), OscSettings())
    v = np.zeros(cassie.nv)
    v[cassie.v_index("left_knee_spring")] = 1.0
    v[cassie.v_index("right_heel_spring")] = 1.0
    u = osc.spring_damping(np.zeros(cassie.nu), v)
    expected = np.zeros(cassie.nu)
    expected[cassie.motor_names.index("left_knee")] = OscSettings().knee_spring_damping
    assert u == pytest.approx(expected)


def test_failed_or_raising_solver_returns_the_previous_torque(cassie):
    class Raising:
        def solve(self, problem):
            raise RuntimeError("boom")
    rng = np.random.default_rng(4)
    q, v, kin, outputs = random_case(cassie, rng)
    osc = OperationalSpaceController(cassie, Raising(), OscSettings())
    u_prev = np.arange(10.0)
    sol = osc.solve(kin, stance_contacts((0, 1)), [o.command(kin) for o in outputs], u_prev)
    assert not sol.ok and "RuntimeError" in sol.status
    assert sol.u == pytest.approx(u_prev)
    kin.h[0] = np.nan                                  # NaN kinematics: no raise either
    sol = osc.solve(kin, stance_contacts((0, 1)), [o.command(kin) for o in outputs], u_prev)
    assert not sol.ok and "invalid" in sol.status


def test_rotation_log_inverts_the_exponential():
    rng = np.random.default_rng(0)
    for _ in range(5):
        w = rng.standard_normal(3)
        w *= rng.uniform(0, 3.0) / np.linalg.norm(w)
        assert rotation_log(pin.exp3(w)) == pytest.approx(w, abs=1e-9)
    assert rotation_log(np.eye(3)) == pytest.approx(np.zeros(3))


def test_settings_validate():
    with pytest.raises(ValueError, match="friction"):
        OscSettings(friction=0.0)
    with pytest.raises(ValueError, match="w_soft_contact"):
        OscSettings(w_soft_contact=0.0)
    with pytest.raises(ValueError, match="contact_damping"):
        OscSettings(contact_damping=-1.0)
    with pytest.raises(ValueError, match="solver"):
        make_cone_solver("gurobi")
    with pytest.raises(ValueError, match="Gains"):
        Gains((1.0, 2.0), (1.0,), (1.0,))
