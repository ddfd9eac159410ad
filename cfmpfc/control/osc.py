"""Operational space control of Cassie over the spring model (thesis eq. 4.28).

One QP per control cycle, in the friction-cone form of :mod:`cfmpfc.sqp.cone_qp`, with the
variable order shared by the QP log files:

    z = [vdot (22), u (10), lambda_h (6), lambda_c (3 per contact point, 4 points), eps]

    minimise   sum_i ||J_i vdot + Jdot_i v - ydd_cmd,i||^2_{W_i}          task outputs
               + w_u ||u||^2 + w_du ||u - u_prev||^2 + sum_k w_k (u_k - u*_k)^2   inputs
               + w_a (m_p(lambda_c) - u_alip)^2            ankle torque (moment about p)
               + w_vdot ||vdot||^2 + w_lambda (||lambda_h||^2 + ||lambda_c||^2) + w_eps ||eps||^2
    subject to M vdot + h = B u + J_h' lambda_h + J_c' lambda_c            (4.28b)
               J_h vdot = -Jdot_h v                                        (4.28c)
               J_c,active vdot + eps = -Jdot_c,active v                    (4.28d)
               lambda_c,i in K(mu)                                         (4.28e)
               -u_max <= u <= u_max                                        (4.28f)
               vdot_j within what keeps joint j inside its limits      (joint limits)

(the objective handed to the solver is half of this sum: ``1/2 z'Qz + b'z``).

Springs: the plant's springs are joints with torque ``-k q``; the control model holds them
still (thesis footnote to 4.1) with four holonomic rows beside the two achilles-rod
closures. ``h`` includes the spring torques and joint damping, so the spring rows of
``lambda_h`` carry only the difference between the force that holds a spring still and
the spring's own.

Spring damping (a departure, see :class:`OscSettings`): the plant's leaf springs are
nearly undamped (0.1 and 0 N m s/rad, as in Agility's model). Feeding back load-side
velocities through an undamped series spring, as an OSC that holds the springs rigid does,
is non-collocated control: it excites the robot's ~12 Hz spring mode, and in MuJoCo
standing diverges within a second for any table-B.3 gains. The controller therefore adds
``c * v_knee_spring`` to each knee motor after the QP: the motor-side half of a damper
across the spring, invisible to the rigid model (so it does not fight the tasks) and
collocated (so it can only remove energy from the spring mode). c = 10 N m s/rad holds
standing and walking; the heel springs settle through their coupling to the knee.

Joint limits (not in eq. 4.28; the plant enforces them as hard stops, which the rigid model
cannot see): each non-spring joint's acceleration is bounded so that, over
``limit_horizon``, the joint stays ``limit_margin`` inside its range, the braking capped at
``limit_accel`` so the bounds cannot make the QP infeasible on their own. A swing leg that
would fold into its knee or ankle stop on a high step now slows down instead.

Contacts: every toe and heel point has three force variables, expressed like its rows in
the pelvis-yaw frame (tangent forward, tangent lateral, normal up; terrain faces are
horizontal, so the normal is world z). A swing foot's forces are fixed at zero by their
bounds and its rows are absent. A stance foot's toe point is active in y and z only and its
heel point in x, y and z (the reference controller's choice): the foot is a line, so a
second x row would be redundant; the toe's x force is fixed at zero with it. Each active
row has a slack ``eps`` (soft contact, weight 8e4 in simulation). A trailing foot's normal
forces can be capped (``normal_max``) to unload it over double stance. With
``contact_damping`` c > 0 a contact row asks for the point's acceleration -c times its
velocity instead of zero (Baumgarte's stabilisation of a contact constraint): on a foot
that holds, the velocity is near zero and nothing changes; on a foot that bounced off at
touchdown and is called a stance foot, zero acceleration would keep its velocity and let
it drift, while the damping stops it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from cfmpfc.control import osc_kernels
from cfmpfc.control.osc_kernels import check_kernels
from cfmpfc.sqp.cone_admm import ConeQpSettings, FrictionConeQp
from cfmpfc.sqp.cone_qp import ConeQpProblem
from cfmpfc.sqp.cone_qp_peers import ClarabelConeQp, PyramidQp

N_POINTS = 4            # left toe, left heel, right toe, right heel
SOLVERS = ("fccqp", "clarabel", "proxsuite_pyramid", "osqp_pyramid")


def make_cone_solver(name: str = "fccqp"):
    """The OSC's QP solver: ours (``fccqp``, the friction-cone ADMM of
    :mod:`cfmpfc.sqp.cone_admm`) or a peer: Clarabel on the exact cones, ProxSuite or
    OSQP on the 5-face pyramid."""
    if name == "fccqp":
        return FrictionConeQp(ConeQpSettings())
    if name == "clarabel":
        return ClarabelConeQp(tol=1e-8)
    if name in ("proxsuite_pyramid", "osqp_pyramid"):
        return PyramidQp(name.split("_")[0])
    raise ValueError(f"solver: expected one of {SOLVERS}, got {name!r}")


@dataclass(frozen=True)
class OscSettings:
    """QP weights and limits; defaults: the thesis's simulation and the reference controller."""

    friction: float = 0.8              # mu, simulation
    w_soft_contact: float = 8e4        # slack on the contact rows (sim; 8e3 on hardware)
    w_input: float = 0.0               # ||u||^2 (the reference uses none: smoothing only)
    w_input_smoothing: float = 1e-3    # ||u - u_prev||^2
    w_lambda: float = 1e-5             # contact force regularisation
    w_lambda_h: float = 0.0            # rod forces: fixed by the dynamics, and a cost on
                                       # these large forces would bias the torques
    w_spring_force: float = 0.0        # spring rows of lambda_h: force beyond the spring's own
    w_accel: float = 1e-6              # ||vdot||^2: keeps the QP strictly convex
    w_ankle: float = 10.0              # (moment about p - u_mpfc)^2, table B.3 "Ankle Torque"
    knee_spring_damping: float = 10.0  # N m s/rad: collocated damping of the knee springs
    limit_horizon: float = 0.03        # s: joint accelerations keep the joints inside their
    limit_margin: float = 0.03         # rad of margin to the limits over this horizon ...
    limit_accel: float = 400.0         # rad/s^2: ... braking at most this hard (feasibility)
    contact_damping: float = 0.0       # 1/s: a stance point's rows ask vdot = -this * v
    kernels: str = "compiled"          # QP assembly: compiled C or its numpy twin ("numpy")

    def __post_init__(self):
        if not (np.isfinite(self.friction) and self.friction > 0):
            raise ValueError(f"friction: expected a positive number, got {self.friction!r}")
        for name in ("w_soft_contact", "w_input", "w_input_smoothing", "w_lambda", "w_lambda_h",
                     "w_spring_force", "w_accel", "w_ankle", "knee_spring_damping",
                     "limit_horizon", "limit_margin", "limit_accel", "contact_damping"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: expected a finite non-negative weight, got {value!r}")
        check_kernels(self.kernels)
        if self.w_soft_contact <= 0:
            raise ValueError("w_soft_contact: must be positive (the contact rows are soft)")


@dataclass(frozen=True)
class ContactPoint:
    """An active contact point: index 0..3, whether its forward row is active, a force cap,
    and a contact damping of its own (1/s, added to ``OscSettings.contact_damping``)."""

    index: int
    forward_active: bool = True
    normal_max: float = np.inf
    damping: float = 0.0


@dataclass
class InputCost:
    """``weight * (u[index] - target)^2`` (the ankle-torque cost toward MPFC's command)."""

    index: int
    target: float
    weight: float


@dataclass
class MomentCost:
    """``weight * (m - target)^2`` with ``m`` the contact forces' moment about ``point``
    along the world unit ``axis``: the ALIP's ankle torque, exact in the forces (a toe
    torque target misses the horizontal force's moment arm under the ankle)."""

    point: np.ndarray
    axis: np.ndarray
    target: float
    weight: float


@dataclass
class ForceCost:
    """``weight * (sum(coeffs * lambda_c) - target)^2``, ``coeffs`` (4, 3) on the contact
    forces as the QP holds them (pelvis-yaw frame): e.g. the share of the weight a
    trailing foot keeps over double stance."""

    coeffs: np.ndarray
    target: float
    weight: float


@dataclass
class OscSolution:
    u: np.ndarray
    vdot: np.ndarray
    lambda_h: np.ndarray
    lambda_c: np.ndarray               # (4, 3) pelvis-yaw frame, rows in contact-point order
    eps: np.ndarray
    status: str
    ok: bool
    timings: dict = field(default_factory=dict)
    problem: ConeQpProblem | None = None


def _problem(Q, b, A, beq, lb, ub, friction, cone_start) -> ConeQpProblem:
    """A ConeQpProblem without the dataclass's validation (see :meth:`OscQp.build`)."""
    p = object.__new__(ConeQpProblem)
    p.Q, p.b, p.A_eq, p.b_eq, p.lb, p.ub = Q, b, A, beq, lb, ub
    p.friction, p.cone_start = friction, cone_start
    return p


def stance_contacts(feet, toe_forward: bool = False, normal_max=None,
                    damping=None) -> tuple[ContactPoint, ...]:
    """Contact points of the feet in ``feet`` (0 left, 1 right): toe (y, z), heel (x, y, z);
    ``normal_max`` and ``damping``: {foot: value} for some of them."""
    caps = {} if normal_max is None else dict(normal_max)
    damp = {} if damping is None else dict(damping)
    out = []
    for foot in feet:
        cap, c = caps.get(foot, np.inf), damp.get(foot, 0.0)
        out += [ContactPoint(2 * foot, toe_forward, cap, c),
                ContactPoint(2 * foot + 1, True, cap, c)]
    return tuple(out)


class OscQp:
    """Builds the QP of one cycle from the kinematics, the contacts and the task commands."""

    def __init__(self, cassie, settings: OscSettings = OscSettings()):
        self.settings = settings
        self.nq, self.nv, self.nu = cassie.nq, cassie.nv, cassie.nu
        self.B = cassie.B
        self.u_limit = np.asarray(cassie.u_limit, float)
        self.n_loops = len(cassie.loop_names)
        self.nh = self.n_loops + len(cassie.spring_names)
        self.i_u = self.nv
        self.i_h = self.nv + self.nu
        self.i_c = self.i_h + self.nh
        self.i_eps = self.i_c + 3 * N_POINTS
        self.friction = np.full(N_POINTS, settings.friction)
        springs = set(cassie.spring_names)
        joints = [n for n in cassie.joint_names if n not in springs]
        self._limit_v = np.array([cassie.v_index(n) for n in joints], int)
        self._limit_q = np.array([cassie.q_index(n) for n in joints], int)
        self._q_lo = np.array([cassie.q_lower[cassie.q_index(n) - 7] for n in joints])
        self._q_hi = np.array([cassie.q_upper[cassie.q_index(n) - 7] for n in joints])
        self._modes: dict = {}
        self._lib = osc_kernels.load() if settings.kernels == "compiled" else None
        if self._lib is not None:
            self._sett = np.concatenate(([settings.w_input_smoothing, settings.limit_horizon,
                                          settings.limit_margin, settings.limit_accel],
                                         self._q_lo, self._q_hi))
            self._tasks = np.zeros(64 * (self.nv + 2))
            self._x = np.zeros(0)
            nv, nh = self.nv, self.nh
            self._x_fixed = (nv * nv + nv + nh * nv + nh + 3 * N_POINTS * (nv + 2) + 9
                             + self.nq + nv + self.nu + N_POINTS)
            self._ptrs = [self._sett.ctypes.data, self._tasks.ctypes.data, 0]

    def contact_drift(self, kin, contacts=()) -> np.ndarray:
        """(4, 3) ``Jdot v`` of the contact points, plus their velocity ``J v`` times
        ``contact_damping`` and each contact's own ``damping`` (see the module docstring)."""
        base = self.settings.contact_damping
        if not base and not any(point.damping for point in contacts):
            return kin.contact_drift          # the 1 kHz default: nothing to add
        c = np.full(N_POINTS, base)
        for point in contacts:
            c[point.index] += point.damping
        return kin.contact_drift + c[:, None] * (kin.contact_jac @ kin.v)

    def joint_acceleration_bounds(self, q, v):
        """(lo, hi) on the non-spring joints' accelerations (see the module docstring)."""
        s = self.settings
        h, m, cap = s.limit_horizon, s.limit_margin, s.limit_accel
        qj, vj = q[self._limit_q], v[self._limit_v]
        hi = 2.0 * (self._q_hi - m - qj - vj * h) / (h * h)
        lo = 2.0 * (self._q_lo + m - qj - vj * h) / (h * h)
        return np.minimum(lo, cap), np.maximum(hi, -cap)

    def _mode(self, contacts):
        """Templates of one contact mode (which points, which rows): sizes, the constant
        parts of Q, A_eq and the bounds, and the row selection. Built once per mode."""
        key = tuple((c.index, c.forward_active) for c in contacts)
        mode = self._modes.get(key)
        if mode is not None:
            return mode
        s, nv, nu, nh = self.settings, self.nv, self.nu, self.nh
        point, axis = [], []
        for c in contacts:
            for a in ((0, 1, 2) if c.forward_active else (1, 2)):
                point.append(c.index); axis.append(a)
        ne = len(point)
        n, m = self.i_eps + ne, nv + nh + ne
        d = np.zeros(n)
        d[:nv] = s.w_accel
        d[self.i_u:self.i_u + nu] = s.w_input + s.w_input_smoothing
        d[self.i_h:self.i_h + self.n_loops] = s.w_lambda_h
        d[self.i_h + self.n_loops:self.i_c] = s.w_spring_force
        d[self.i_c:self.i_eps] = s.w_lambda
        d[self.i_eps:] = s.w_soft_contact
        A = np.zeros((m, n))
        A[:nv, self.i_u:self.i_u + nu] = -self.B
        A[nv + nh + np.arange(ne), self.i_eps + np.arange(ne)] = 1.0
        lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
        lb[self.i_u:self.i_u + nu], ub[self.i_u:self.i_u + nu] = -self.u_limit, self.u_limit
        lb[self.i_c:self.i_eps] = ub[self.i_c:self.i_eps] = 0.0      # absent points: no force
        for c in contacts:
            base = self.i_c + 3 * c.index
            lb[base:base + 3], ub[base:base + 3] = -np.inf, np.inf
            if not c.forward_active:
                lb[base] = ub[base] = 0.0
        mode = dict(n=n, m=m, ne=ne, Q0=np.diag(d), A=A, lb=lb, ub=ub, point=np.array(point),
                    axis=np.array(axis), normal=np.array([self.i_c + 3 * c.index + 2
                                                          for c in contacts]))
        if self._lib is not None:        # the compiled builder's template and layout
            normal = np.full(N_POINTS, -1)
            normal[[c.index for c in contacts]] = mode["normal"]
            mode["ints"] = np.concatenate((
                [nv, nu, nh, ne, 0, 0, 0, 0, len(self._limit_v), self.nq, n, m,
                 self.i_u, self.i_h, self.i_c, self.i_eps],
                point, axis, self._limit_v, self._limit_q, normal)).astype(np.intc)
            mode["tmpl"] = np.concatenate((d, A, lb, ub), axis=None)
            mode["out"] = np.zeros(n * n + n + m * n + m + 2 * n)
            mode["ptrs"] = (mode["ints"].ctypes.data, mode["tmpl"].ctypes.data,
                            mode["out"].ctypes.data)
            mode["cut"] = np.cumsum([n * n, n, m * n, m, n]).tolist()
        self._modes[key] = mode
        return mode

    def build(self, kin, contacts, tasks, u_prev, input_costs=(), moment_costs=()
              ) -> ConeQpProblem:
        """The cycle's :class:`ConeQpProblem`.

        ``tasks``: iterable of ``(J, Jdot v, ydd_cmd, W)`` (rows with W = 0 are dropped);
        ``contacts``: the active :class:`ContactPoint` s; ``u_prev``: last cycle's torque.
        The arrays are well formed by construction, so the dataclass validation is skipped
        (the tests validate built problems); non-finite numbers raise ValueError here.
        Assembled by the compiled kernel (``settings.kernels``), else by
        :meth:`build_numpy`, its reference.
        """
        if self._lib is None:
            return self.build_numpy(kin, contacts, tasks, u_prev, input_costs, moment_costs)
        nv, mode = self.nv, self._mode(contacts)
        n, m = mode["n"], mode["m"]
        Js, Jdvs, ydds, Ws = zip(*tasks)
        rows = sum(len(w) for w in Ws)
        buf = self._tasks
        if rows * (nv + 3) > len(buf):
            buf = self._tasks = np.zeros(2 * rows * (nv + 3))
            self._ptrs[1] = buf.ctypes.data
        a, b = rows * nv, rows * (nv + 1)
        np.concatenate(Js, out=buf[:a].reshape(rows, nv))
        np.concatenate(Jdvs, out=buf[a:b])
        np.concatenate(ydds, out=buf[b:b + rows])
        np.concatenate(Ws, out=buf[b + rows:b + 2 * rows])
        caps = [np.inf] * N_POINTS
        for c in contacts:
            caps[c.index] = c.normal_max
        extra, n_moment, n_force = [], 0, 0
        for cost in input_costs:
            extra += (cost.index, cost.target, cost.weight)
        for cost in moment_costs:                     # moment costs first, then force costs
            if not isinstance(cost, ForceCost):
                extra += (*cost.point, *cost.axis, cost.target, cost.weight)
                n_moment += 1
        for cost in moment_costs:
            if isinstance(cost, ForceCost):
                extra += (*np.asarray(cost.coeffs, float).ravel(), cost.target, cost.weight)
                n_force += 1
        parts = (kin.M, kin.h, kin.J_h, kin.Jdv_h, kin.contact_jac,
                 self.contact_drift(kin, contacts),
                 kin.R_yaw, kin.contact_pos, kin.q, kin.v, u_prev, caps, extra)
        size = self._x_fixed + len(extra)
        if size > len(self._x):
            self._x = np.zeros(size + 64)
            self._ptrs[2] = self._x.ctypes.data
        np.concatenate(parts, axis=None, out=self._x[:size])
        ints = mode["ints"]
        ints[4:8] = rows, len(input_costs), n_moment, n_force
        p_ints, p_tmpl, p_out = mode["ptrs"]
        if self._lib.osc_build(p_ints, self._ptrs[0], self._ptrs[2], self._ptrs[1], p_tmpl,
                               p_out):
            raise ValueError("non-finite kinematics or task commands")
        out = mode["out"].copy()
        cut = mode["cut"]
        return _problem(out[:cut[0]].reshape(n, n), out[cut[0]:cut[1]],
                        out[cut[1]:cut[2]].reshape(m, n), out[cut[2]:cut[3]],
                        out[cut[3]:cut[4]], out[cut[4]:], self.friction, self.i_c)

    def build_numpy(self, kin, contacts, tasks, u_prev, input_costs=(), moment_costs=()
                    ) -> ConeQpProblem:
        """:meth:`build` in numpy (the compiled kernel's reference)."""
        s, nv, nh = self.settings, self.nv, self.nh
        mode = self._mode(contacts)
        n, m = mode["n"], mode["m"]
        Js, rs, Ws = [], [], []
        for J, Jdv, ydd, W in tasks:
            keep = W > 0
            if keep.all():
                Js.append(J); rs.append(Jdv - ydd); Ws.append(W)
            elif keep.any():
                Js.append(J[keep]); rs.append((Jdv - ydd)[keep]); Ws.append(W[keep])
        J, r, W = np.vstack(Js), np.concatenate(rs), np.concatenate(Ws)
        WJ = W[:, None] * J
        Q = mode["Q0"].copy()
        Q[:nv, :nv] += J.T @ WJ
        b = np.zeros(n)
        b[:nv] = WJ.T @ r
        iu = self.i_u
        b[iu:iu + self.nu] = -s.w_input_smoothing * u_prev
        for cost in input_costs:
            k = iu + cost.index
            Q[k, k] += cost.weight
            b[k] -= cost.weight * cost.target
        for cost in moment_costs:        # m = sum_i (R lambda_i) . (axis x (r_i - p))
            a = np.zeros(n)
            if isinstance(cost, ForceCost):
                a[self.i_c:self.i_eps] = np.asarray(cost.coeffs, float).ravel()
            else:
                d = kin.contact_pos - cost.point
                ax, ay, az = cost.axis
                arm = np.column_stack((ay * d[:, 2] - az * d[:, 1], az * d[:, 0] - ax * d[:, 2],
                                       ax * d[:, 1] - ay * d[:, 0])) @ kin.R_yaw
                a[self.i_c:self.i_eps] = arm.ravel()
            Q += cost.weight * np.outer(a, a)
            b -= cost.weight * cost.target * a
        A = mode["A"].copy()
        beq = np.empty(m)
        Jc = np.einsum("ji,pjk->pik", kin.R_yaw, kin.contact_jac)    # R^T J per point
        A[:nv, :nv] = kin.M
        A[:nv, self.i_h:self.i_c] = -kin.J_h.T
        A[:nv, self.i_c:self.i_eps] = -Jc.reshape(3 * N_POINTS, nv).T
        A[nv:nv + nh, :nv] = kin.J_h
        A[nv + nh:, :nv] = Jc[mode["point"], mode["axis"]]
        beq[:nv] = -kin.h
        beq[nv:nv + nh] = -kin.Jdv_h
        drift = self.contact_drift(kin, contacts) @ kin.R_yaw
        beq[nv + nh:] = -drift[mode["point"], mode["axis"]]
        lb, ub = mode["lb"].copy(), mode["ub"].copy()
        if s.limit_horizon > 0:
            lb[self._limit_v], ub[self._limit_v] = self.joint_acceleration_bounds(kin.q, kin.v)
        for c, k in zip(contacts, mode["normal"]):
            if c.normal_max < np.inf:
                ub[k] = max(c.normal_max, 0.0)
        if not (np.isfinite(b).all() and np.isfinite(beq).all() and np.isfinite(Q).all()
                and np.isfinite(A[:, :nv]).all()):
            raise ValueError("non-finite kinematics or task commands")
        return _problem(Q, b, A, beq, lb, ub, self.friction, self.i_c)

    def unpack(self, z: np.ndarray):
        """(vdot, u, lambda_h, lambda_c (4, 3), eps) of a solution vector."""
        return (z[:self.nv], z[self.i_u:self.i_u + self.nu], z[self.i_h:self.i_c],
                z[self.i_c:self.i_eps].reshape(N_POINTS, 3), z[self.i_eps:])


class OperationalSpaceController:
    """Builds and solves eq. 4.28 each cycle; a failed solve returns ``ok=False`` (no raise).

    ``solver``: any object with ``solve(problem) -> result`` where ``result`` has
    ``status`` (with ``.usable``), ``z`` and ``timings`` (a :class:`cfmpfc.sqp.cone_qp.
    ConeQpResult`). ``record_qps``: keep every problem (for the QP benchmark).
    """

    def __init__(self, cassie, solver, settings: OscSettings = OscSettings(),
                 record_qps: bool = False):
        self.qp = OscQp(cassie, settings)
        self.settings = settings
        springs = [n for n in cassie.spring_names if n.endswith("_knee_spring")]
        self._knee_spring_v = np.array([cassie.v_index(n) for n in springs], int)
        self._knee_motor = np.array([cassie.motor_names.index(n[:-len("_spring")])
                                     for n in springs], int)
        self._neg_limit = -self.qp.u_limit
        self.solver = solver
        self.record_qps = record_qps
        self.recorded: list = []

    def solve(self, kin, contacts, tasks, u_prev, input_costs=(), moment_costs=()
              ) -> OscSolution:
        t0 = time.perf_counter()
        try:
            problem = self.qp.build(kin, contacts, tasks, u_prev, input_costs, moment_costs)
        except ValueError as exc:           # NaN in the kinematics or the references
            return self._failed(f"invalid QP data: {exc}", u_prev, t0)
        t1 = time.perf_counter()
        try:
            result = self.solver.solve(problem)
        except Exception as exc:            # a solver bug must not take the loop down
            return self._failed(f"solver raised {type(exc).__name__}: {exc}", u_prev, t0, problem)
        t2 = time.perf_counter()
        z = np.array(result.z, float)
        if self.record_qps:
            self.recorded.append((problem, z, t2 - t1))
        ok = bool(result.status.usable) and z.shape == (problem.n,) and np.isfinite(z).all()
        timings = {"build": t1 - t0, "solve": t2 - t1}
        if not ok:
            if hasattr(self.solver, "reset"):
                self.solver.reset()          # drop the warm start after a failure
            sol = self._failed(f"solver status {getattr(result.status, 'name', result.status)}",
                               u_prev, t0, problem)
            sol.timings.update(timings)
            return sol
        vdot, u, lh, lc, eps = self.qp.unpack(z)      # views of the solution's own copy
        return OscSolution(u, vdot, lh, lc, eps, result.status.name.lower(), True, timings,
                           problem)

    def spring_damping(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``u`` plus the collocated knee-spring damping, clipped to the effort limits."""
        out = np.array(u, float)
        if self.settings.knee_spring_damping and len(self._knee_motor):
            out[self._knee_motor] += self.settings.knee_spring_damping * v[self._knee_spring_v]
        return np.clip(out, self._neg_limit, self.qp.u_limit, out=out)

    def _failed(self, detail, u_prev, t0, problem=None) -> OscSolution:
        nv = self.qp.nv
        return OscSolution(np.array(u_prev, float), np.zeros(nv), np.zeros(self.qp.nh),
                           np.zeros((N_POINTS, 3)), np.zeros(0), detail, False,
                           {"build": time.perf_counter() - t0, "solve": 0.0}, problem)


__all__ = ["SOLVERS", "make_cone_solver", "ContactPoint", "ForceCost", "InputCost", "MomentCost",
           "OperationalSpaceController", "OscQp", "OscSettings",
           "OscSolution", "stance_contacts"]
