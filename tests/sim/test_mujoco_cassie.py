"""MuJoCo Cassie: same dynamics as Pinocchio, state conventions, terrain, standing."""
import dataclasses

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from cfmpfc.models.cassie import load_cassie
from cfmpfc.sim.mujoco_cassie import (CassieSim, build_mjcf, mujoco_to_pinocchio,
                                      pinocchio_to_mujoco)


@dataclasses.dataclass
class _Box:  # duck-typed stand-in for cfmpfc.terrain.Box
    center: np.ndarray
    size: np.ndarray
    yaw: float = 0.0


@pytest.fixture(scope="module")
def cassie():
    return load_cassie()


@pytest.fixture(scope="module")
def sim(cassie):
    return CassieSim(cassie)


def random_state(cassie, rng):
    pin.seed(int(rng.integers(1 << 31)))
    q = pin.randomConfiguration(cassie.model, np.r_[-np.ones(7), cassie.q_lower],
                                np.r_[np.ones(7), cassie.q_upper])
    return q, rng.standard_normal(cassie.nv)


def mass_matrices(sim, q):
    qpos, _ = pinocchio_to_mujoco(q, np.zeros(sim.cassie.nv))
    sim.data.qpos[:] = qpos
    mujoco.mj_forward(sim.model, sim.data)
    M_mj = np.zeros((sim.model.nv, sim.model.nv))
    mujoco.mj_fullM(sim.model, sim.data, M_mj)
    M = pin.crba(sim.cassie.model, sim.cassie.data, q)
    M = np.triu(M) + np.triu(M, 1).T
    T = np.eye(len(M))                       # v_pin = T qvel_mj (linear part rotated)
    T[:3, :3] = pin.Quaternion(q[3:7]).matrix().T
    return T.T @ M @ T, M_mj


@pytest.mark.parametrize("armature", [True, False])
def test_mass_matrix_and_total_mass_equal_pinocchio(armature):
    cassie = load_cassie(armature=armature)
    sim = CassieSim(cassie)
    assert (sim.model.nq, sim.model.nv, sim.model.nu) == (19, 18, 10)
    assert sim.model.body_mass.sum() == pytest.approx(cassie.total_mass, rel=1e-12)
    rng = np.random.default_rng(7)
    for _ in range(5):
        M_pin, M_mj = mass_matrices(sim, random_state(cassie, rng)[0])
        assert np.abs(M_pin - M_mj).max() <= 1e-6 * np.abs(M_mj).max()


def test_joint_and_motor_order_match_the_model(sim, cassie):
    names = tuple(sim.model.joint(i).name for i in range(1, sim.model.njnt))
    assert names == cassie.joint_names
    acts = tuple(sim.model.actuator(i).name for i in range(sim.model.nu))
    assert acts == cassie.motor_names
    assert sim.model.actuator_gear[:, 0] == pytest.approx(cassie.gear)


def test_state_conversion_round_trip_and_quaternion_order(cassie):
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, v = random_state(cassie, rng)
        qpos, qvel = pinocchio_to_mujoco(q, v)
        assert qpos[3:7] == pytest.approx(q[[6, 3, 4, 5]])          # w first in MuJoCo
        q2, v2 = mujoco_to_pinocchio(qpos, qvel)
        assert q2 == pytest.approx(q, abs=1e-14) and v2 == pytest.approx(v, abs=1e-12)


def test_velocity_convention_by_finite_differences(sim, cassie):
    """Integrate MuJoCo positions with qvel; Pinocchio's difference must give v back."""
    rng = np.random.default_rng(2)
    dt = 1e-7
    for _ in range(3):
        q, v = random_state(cassie, rng)
        qpos, qvel = pinocchio_to_mujoco(q, v)
        plus, minus = qpos.copy(), qpos.copy()
        mujoco.mj_integratePos(sim.model, plus, qvel, dt)
        mujoco.mj_integratePos(sim.model, minus, qvel, -dt)
        qp, _ = mujoco_to_pinocchio(plus, qvel)
        qm, _ = mujoco_to_pinocchio(minus, qvel)
        v_fd = pin.difference(cassie.model, qm, qp) / (2 * dt)
        assert np.abs(v_fd - v).max() < 1e-5
        # and MuJoCo's own pelvis-frame velocity (rot:lin, local axes) is Pinocchio's v[:6]
        sim.data.qpos[:], sim.data.qvel[:] = qpos, qvel
        mujoco.mj_forward(sim.model, sim.data)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(sim.model, sim.data, mujoco.mjtObj.mjOBJ_XBODY,
                                 sim.model.body("pelvis").id, vel, 1)
        assert vel[3:] == pytest.approx(v[:3], abs=1e-10)
        assert vel[:3] == pytest.approx(v[3:6], abs=1e-10)


def test_loop_closures_hold_at_the_nominal_pose(sim, cassie):
    q = cassie.nominal_configuration()
    sim.reset(q)
    assert np.abs(sim.loop_residual()).max() < 1e-9
    assert sim.state()[0] == pytest.approx(q, abs=1e-12)


def test_terrain_boxes_and_ground(cassie):
    boxes = [_Box(np.array([1.0, 0.0, 0.1]), np.array([0.5, 0.4, 0.2]), 0.3)]
    try:
        from cfmpfc.terrain import Box
        boxes.append(Box(np.array([2.0, 0.5, 0.05]), np.array([0.3, 0.3, 0.1]), 0.0))
    except ImportError:
        pass
    model = mujoco.MjModel.from_xml_string(build_mjcf(cassie, boxes, visual=False))
    assert model.geom("ground").type == mujoco.mjtGeom.mjGEOM_PLANE
    g = model.geom("terrain_box_0")
    assert g.size == pytest.approx([0.25, 0.2, 0.1])
    assert model.geom_pos[g.id] == pytest.approx([1.0, 0.0, 0.1])
    assert model.geom_quat[g.id] == pytest.approx([np.cos(0.15), 0, 0, np.sin(0.15)])
    assert model.opt.timestep == pytest.approx(5e-4)


def test_foot_on_a_box_is_supported(cassie):
    """A dropped robot lands on a box under its feet instead of the ground."""
    top = 0.1
    sim = CassieSim(cassie, terrain=[_Box(np.array([0, 0, top / 2]),
                                         np.array([0.6, 0.6, top]))])
    q = cassie.nominal_configuration()
    q[2] += top + 0.001
    sim.reset(q)
    sim.step(np.zeros(10), n=40)
    assert sim.contact_forces()[:, 2].sum() > 0
    assert np.min(cassie.contact_positions(sim.state()[0])[:, 2]) > top - 0.01


def test_bad_input_raises(sim, cassie):
    with pytest.raises(ValueError, match="u:"):
        sim.step(np.zeros(9))
    with pytest.raises(ValueError, match="u:"):
        sim.step(np.full(10, np.nan))
    with pytest.raises(ValueError, match="q:"):
        sim.reset(np.zeros(18))
    with pytest.raises(ValueError, match="qpos"):
        mujoco_to_pinocchio(np.zeros(19), np.zeros(17))
    with pytest.raises(ValueError, match="qvel"):
        mujoco_to_pinocchio(np.zeros(19), np.full(18, np.nan))
    with pytest.raises(ValueError, match="terrain box 0"):
        build_mjcf(cassie, [_Box(np.zeros(3), np.array([1.0, -1.0, 1.0]))])
    with pytest.raises(ValueError, match="terrain box 0"):
        build_mjcf(cassie, [object()])
    with pytest.raises(ValueError, match="timestep"):
        build_mjcf(cassie, timestep=0.01)


def stand(springs: bool, seconds: float):
    """Joint PD + static gravity compensation (least-norm u of eq. 8.24) at the nominal q."""
    cassie = load_cassie(springs=springs)
    sim = CassieSim(cassie)
    q0 = cassie.nominal_configuration()
    u_ff = cassie.static_equilibrium(q0).u
    iq = [cassie.q_index(n) for n in cassie.motor_names]
    iv = [cassie.v_index(n) for n in cassie.motor_names]
    kp = np.array([1500, 500, 1500, 1500, 400] * 2, float)
    kd = np.array([20, 10, 20, 20, 3] * 2, float)
    sim.reset(q0)
    worst = 0.0
    for _ in range(int(round(seconds / sim.model.opt.timestep))):
        q, v = sim.state()
        sim.step(u_ff + kp * (q0[iq] - q[iq]) - kd * v[iv])
        worst = max(worst, np.abs(cassie.phi(q)).max())
    return cassie, sim, q0, worst


@pytest.mark.slow
@pytest.mark.parametrize("springs", [False, True])
def test_stands_three_seconds_on_flat_ground(springs):
    cassie, sim, q0, worst_loop = stand(springs, 3.0)
    q, v = sim.state()
    assert sim.time == pytest.approx(3.0)
    assert worst_loop < 1e-3                               # achilles rods closed to 1 mm
    assert abs(q[2] - q0[2]) < 0.01 and np.linalg.norm(q[:2]) < 0.05
    assert np.abs(q[7:] - q0[7:]).max() < 0.05
    assert np.abs(v).max() < 0.1    # the undamped heel springs still ring a little
    fz = sim.contact_forces()[:, 2]
    assert np.all(fz > 0)
    assert fz.sum() == pytest.approx(cassie.total_mass * 9.81, rel=0.02)
