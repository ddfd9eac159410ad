"""SymbolicModel against Pinocchio's numeric algorithms on random states."""
import importlib.util

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from cfmpfc.models.symbolic import SymbolicModel, pinocchio_casadi_model

TOL = 1e-9


def odd_model() -> pin.Model:
    """Free-flyer chain with unaligned revolute/prismatic axes, unbounded and spherical joints."""
    rng = np.random.default_rng(7)
    pin.seed(7)

    def axis():
        a = rng.normal(size=3)
        return a / np.linalg.norm(a)

    model = pin.Model()
    parent = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Random(), "root")
    model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    joints = [pin.JointModelRevoluteUnaligned(axis()), pin.JointModelPrismaticUnaligned(axis()),
              pin.JointModelRX(), pin.JointModelPY(), pin.JointModelRUBZ(),
              pin.JointModelSpherical(), pin.JointModelRZ(), pin.JointModelPZ()]
    branch = parent
    for k, joint in enumerate(joints):
        # two branches off the root so the backward pass sums children
        parent = model.addJoint(branch if k != 5 else 1, joint, pin.SE3.Random(), f"j{k}")
        model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Random())
        model.addFrame(pin.Frame(f"tip{k}", parent, 0, pin.SE3.Random(), pin.FrameType.OP_FRAME))
        branch = parent
    model.armature[:] = rng.uniform(0.0, 0.3, model.nv)
    model.lowerPositionLimit[:] = -2.0
    model.upperPositionLimit[:] = 2.0
    return model


def cassie_model():
    try:
        from cfmpfc.models.cassie import load_cassie
    except ImportError as exc:
        pytest.skip(f"cfmpfc.models.cassie not available: {exc}")
    return load_cassie().model


def humanoid_model():
    pin.seed(3)
    return pin.buildSampleModelHumanoidRandom()


MODELS = {"humanoid": humanoid_model, "odd": odd_model, "cassie": cassie_model}
_CACHE: dict = {}


@pytest.fixture(params=list(MODELS), scope="module")
def case(request):
    if request.param not in _CACHE:
        model = MODELS[request.param]()
        _CACHE[request.param] = (model, SymbolicModel(model))
    return _CACHE[request.param]


def states(model, n=3, seed=0):
    rng = np.random.default_rng(seed)
    pin.seed(seed)
    lo = np.where(np.abs(model.lowerPositionLimit) < 1e6, model.lowerPositionLimit, -1.0)
    hi = np.where(np.abs(model.upperPositionLimit) < 1e6, model.upperPositionLimit, 1.0)
    for _ in range(n):
        yield (pin.randomConfiguration(model, lo, hi), rng.normal(size=model.nv),
               rng.normal(size=model.nv))


def frames_of(model):
    ids = [i for i, f in enumerate(model.frames) if f.parentJoint > 0]
    return ids[:: max(1, len(ids) // 6)] + [ids[-1]]


def close(x, y, tol=TOL):
    x = np.asarray(ca.DM(x).full() if isinstance(x, (ca.DM, ca.SX)) else x, dtype=float)
    err = np.max(np.abs(x.reshape(np.shape(y)) - y))
    assert err < tol * max(1.0, np.max(np.abs(y))), err


def test_rnea_gravity_nle(case):
    model, sym = case
    data = model.createData()
    f = sym.rnea_function()
    g = ca.Function("g", [sym.q], [sym.gravity_torque(sym.q)])
    h = ca.Function("h", [sym.q, sym.v], [sym.nonlinear_effects(sym.q, sym.v)])
    for q, v, a in states(model):
        close(f(q, v, a), pin.rnea(model, data, q, v, a))
        close(g(q), pin.computeGeneralizedGravity(model, data, q))
        close(h(q, v), pin.nonLinearEffects(model, data, q, v))


def test_rnea_external_forces(case):
    """Point forces and wrenches in world axes == pinocchio's joint-local fext."""
    model, sym = case
    data = model.createData()
    fids = frames_of(model)[:3]
    f3 = sym.rnea_function(fids)
    f6 = sym.rnea_function(fids, wrench=True)
    rng = np.random.default_rng(1)
    for q, v, a in states(model):
        pin.framesForwardKinematics(model, data, q)
        wrenches = [rng.normal(size=6) for _ in fids]
        for func, size in ((f3, 3), (f6, 6)):
            fext = [pin.Force.Zero() for _ in range(model.njoints)]
            for fid, w in zip(fids, wrenches):
                frame = model.frames[fid]
                torque = w[3:] if size == 6 else np.zeros(3)
                # wrench about the frame origin in world axes -> joint frame
                world = pin.Force(w[:3], torque + np.cross(data.oMf[fid].translation, w[:3]))
                fext[frame.parentJoint] += data.oMi[frame.parentJoint].actInv(world)
            expected = pin.rnea(model, data, q, v, a, fext)
            close(func(q, v, a, *[w[:size] for w in wrenches]), expected)


def test_frames(case):
    model, sym = case
    data = model.createData()
    for fid in frames_of(model):
        funcs = {ref: sym.frame_function(fid, ref)
                 for ref in (pin.LOCAL_WORLD_ALIGNED, pin.LOCAL, pin.WORLD)}
        for q, v, _ in states(model, 2):
            pin.forwardKinematics(model, data, q, v)
            pin.updateFramePlacements(model, data)
            for ref, func in funcs.items():
                pos, rot, vel, jac = func(q, v)
                close(pos, data.oMf[fid].translation)
                close(rot, data.oMf[fid].rotation)
                close(vel, pin.getFrameVelocity(model, data, fid, ref).vector)
                close(jac, pin.computeFrameJacobian(model, data, q, fid, ref))


def test_com_and_momentum(case):
    model, sym = case
    data = model.createData()
    func = sym.centroidal_function()
    rng = np.random.default_rng(2)
    for q, v, _ in states(model):
        point = rng.normal(size=3)
        com, hg, lp = func(q, v, point)
        close(com, pin.centerOfMass(model, data, q))
        pin.computeCentroidalMomentum(model, data, q, v)
        close(hg, data.hg.vector)
        c = data.com[0]
        close(lp, data.hg.angular + np.cross(c - point, data.hg.linear))


def test_integrate_and_velocity_map(case):
    model, sym = case
    integ = sym.integrate_function()
    nmap = sym.velocity_map_function()
    for q, v, _ in states(model):
        for dt in (0.7, 1e-3, 1e-7, 0.0):
            close(integ(q, v, dt), pin.integrate(model, q, v * dt))
        h = 1e-6
        fd = (pin.integrate(model, q, h * v) - pin.integrate(model, q, -h * v)) / (2 * h)
        close(nmap(q) @ v, fd, 1e-7)


def test_integrate_smooth_at_zero(case):
    """d(q (+) v)/dv at v = 0 is N(q), and second derivatives stay finite."""
    model, sym = case
    q_next = sym.integrate(sym.q, sym.v)
    jac = ca.Function("j", [sym.q, sym.v], [ca.jacobian(q_next, sym.v)])
    hess = ca.Function("h", [sym.q, sym.v], [ca.hessian(ca.sumsqr(q_next), sym.v)[0]])
    nmap = sym.velocity_map_function()
    for q, _, _ in states(model, 2):
        close(jac(q, np.zeros(model.nv)), nmap(q).full())
        assert np.all(np.isfinite(hess(q, np.zeros(model.nv)).full()))


def test_rnea_derivatives(case):
    model, sym = case
    data = model.createData()
    func = sym.rnea_derivatives_function()
    for q, v, a in states(model, 2):
        dq, dv, da = pin.computeRNEADerivatives(model, data, q, v, a)
        ours = func(q, v, a)
        for x, y in zip(ours, (dq, dv, da)):
            close(x, y, 1e-8)
        # and against central finite differences in the tangent space
        h, fd = 1e-6, np.zeros((model.nv, model.nv))
        for k in range(model.nv):
            e = np.zeros(model.nv)
            e[k] = h
            fd[:, k] = (pin.rnea(model, data, pin.integrate(model, q, e), v, a)
                        - pin.rnea(model, data, pin.integrate(model, q, -e), v, a)) / (2 * h)
        close(ours[0], fd, 1e-5)


def test_unsupported_joint_raises():
    model = pin.Model()
    model.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), "planar")
    with pytest.raises(NotImplementedError, match="Planar"):
        SymbolicModel(model)


@pytest.mark.skipif(importlib.util.find_spec("pinocchio.casadi") is None,
                    reason="pinocchio.casadi is not part of this Pinocchio build (PyPI pin)")
def test_pinocchio_casadi_backend_agrees():
    model = humanoid_model()
    ours, theirs = SymbolicModel(model), pinocchio_casadi_model(model)
    fid = frames_of(model)[-1]
    for q, v, a in states(model, 2):
        for method, args in (("rnea", (q, v, a)), ("com", (q,)), ("integrate", (q, v)),
                             ("frame_jacobian", (q, fid))):
            close(ca.evalf(getattr(theirs, method)(*args)), ca.evalf(getattr(ours, method)(*args)).full())
