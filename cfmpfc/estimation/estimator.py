"""Cassie's floating-base estimator: contact detection + leg kinematics + invariant EKF.

``CassieStateEstimator.update(reading)`` runs one 2 kHz cycle and returns a
``StateEstimate`` with ``q``, ``v`` in Pinocchio's convention of the spring model (nq 23,
nv 22: pelvis position, quaternion ``[x, y, z, w]``, joints; free-flyer velocity in the
pelvis frame), the filter covariance and a status. It never raises on bad data:

- IMU missing or non-finite (dropout): propagate with the last good reading and the
  ``dropout_*_density`` noise, which stands for the unknown change of rate and specific
  force (the covariance widens, so leg kinematics carry the estimate); after
  ``max_dropout`` seconds assume zero acceleration and rotation instead (``imu_lost``);
- joint readings non-finite: no kinematic update, no contact change, last good joints out;
- a new contact joins the filter only once the contact point's kinematic velocity
  ``v + R (w x y + J qdot)`` has stayed below ``contact_speed`` for ``still_cycles``
  cycles (a swing foot flagged by an impact moves; a planted one does not); an active contact whose innovation fails the chi-square
  gate is left out of the update, and dropped after ``reject_cycles`` rejections in a row;
- a non-finite filter state is reset to the last good estimate with the initial covariance.

With spring-based contact detection (as on the robot) a loaded leg flags both ends of its
blade foot; when the foot is tilted (toe and heel heights differ by ``blade_tilt``) only
the lower end is taken to touch.

Two implementations of the same cycle (``EstimatorSettings.backend``): ``"numpy"`` is the
reference in Python (Pinocchio's ``computeJointJacobians`` and four frame placements and
Jacobians, the contact logic below, ``InvariantEKF``); ``"c"`` runs all of it in one
compiled call (:mod:`cfmpfc.estimation.estimator_kernel`), since the reference spends most
of its ~250 us a cycle on a slow core in Python and numpy call overhead. ``"auto"`` takes
the compiled cycle when a compiler is available. Tests check both agree to round-off.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from cfmpfc.estimation import estimator_kernel as ek
from cfmpfc.estimation.contact import ContactDetector, ContactSettings
from cfmpfc.estimation.imu import IMU_POSITION
from cfmpfc.estimation.inekf import CHI2_3DOF_999, InekfNoise, InvariantEKF
from cfmpfc.estimation.lie import cross, quat_xyzw_to_rot, rot_to_quat_xyzw
from cfmpfc.estimation.sensors import SensorNoise, SensorReading
from cfmpfc.models.cassie import Cassie, load_cassie

STATUSES = ("ok", "degraded", "lost")
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class EstimatorSettings:
    """Frozen estimator settings; sensor figures shared with the simulated sensors."""

    sensors: SensorNoise = field(default_factory=SensorNoise)
    contact: ContactSettings = field(default_factory=ContactSettings)
    contact_density: float = 0.01        # m/s/sqrt(Hz): contact-point random walk
    kinematic_std: float = 0.003         # m: foot-point model error (rolling blade, give)
    imu_position: tuple = IMU_POSITION   # pelvis frame
    gate: float = CHI2_3DOF_999          # per-contact innovation gate (Mahalanobis^2)
    reject_cycles: int = 10              # rejections in a row before a contact is dropped
    contact_speed: float = 0.3           # m/s: a new contact must be this still
    still_cycles: int = 3                # ... for this many cycles in a row
    dropout_gyro_density: float = 0.1    # rad/s/sqrt(Hz) while the IMU is out
    dropout_accel_density: float = 1.0   # m/s^2/sqrt(Hz): ~0.2 m/s over 50 ms
    max_dropout: float = 0.2             # s: then assume zero acceleration and rotation
    max_dt: float = 0.02                 # s: longer gaps are clamped and reported
    backend: str = "auto"                # the cycle: "auto", "c" (compiled) or "numpy"
    blade_tilt: float = 0.0015           # m: spring detection keeps the lower blade end

    def __post_init__(self):
        for name in ("contact_density", "kinematic_std", "gate", "contact_speed", "blade_tilt",
                     "dropout_gyro_density", "dropout_accel_density", "max_dropout", "max_dt"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"EstimatorSettings.{name}: expected a positive number, "
                                 f"got {value!r}")
        for name in ("reject_cycles", "still_cycles"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"EstimatorSettings.{name}: expected an int >= 1, got "
                                 f"{value!r}")
        if self.backend not in ("auto", "c", "numpy"):
            raise ValueError(f"EstimatorSettings.backend: expected 'auto', 'c' or 'numpy', "
                             f"got {self.backend!r}")
        r = np.asarray(self.imu_position, float)
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise ValueError(f"EstimatorSettings.imu_position: expected 3 finite numbers, "
                             f"got {self.imu_position!r}")

    @property
    def filter_noise(self) -> InekfNoise:
        return InekfNoise(imu=self.sensors.imu, contact_density=self.contact_density)


@dataclass
class StateEstimate:
    """One cycle's estimate. ``covariance`` is the filter's error covariance in
    ``InvariantEKF``'s layout (rotation, velocity, position of the IMU, contact points,
    biases); ``contacts`` the points in the filter, ``detected`` the detector's flags;
    ``timings`` the update's phases in seconds (they differ per backend; ``total`` in
    both)."""

    t: float
    q: np.ndarray
    v: np.ndarray
    covariance: np.ndarray
    contacts: np.ndarray
    detected: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    status: str = "ok"
    events: tuple = ()
    timings: dict = field(default_factory=dict)


def _finite_sample(imu) -> bool:
    """Finite (and not absurdly large) gyro and accelerometer values, cheaply."""
    g, a = np.asarray(imu.gyro, float), np.asarray(imu.accel, float)
    return g.shape == (3,) and a.shape == (3,) and math.isfinite(g @ g + a @ a)


class LegKinematics:
    """Toe/heel points in the IMU frame and their joint Jacobians, from joint angles."""

    def __init__(self, cassie: Cassie, imu_position):
        self.model = cassie.model
        self.data = cassie.model.createData()           # own data: no shared state
        self.frames = cassie.contact_frame_ids
        self.r = np.asarray(imu_position, float)
        self._q = pin.neutral(self.model)                # pelvis at the origin
        self.nj = cassie.nv - 6

    def __call__(self, q_joints) -> tuple[np.ndarray, np.ndarray]:
        """(y (4, 3), J (4, 3, n_joints)): points relative to the IMU, pelvis axes."""
        m, d = self.model, self.data
        self._q[7:] = q_joints
        pin.computeJointJacobians(m, d, self._q)
        y = np.empty((4, 3))
        J = np.empty((4, 3, self.nj))
        for k, f in enumerate(self.frames):
            y[k] = pin.updateFramePlacement(m, d, f).translation
            J[k] = pin.getFrameJacobian(m, d, f, LWA)[:3, 6:]
        return y - self.r, J


class CassieStateEstimator:
    """Contact-aided InEKF of Cassie's pelvis, fed by ``SensorReading`` each cycle."""

    def __init__(self, settings: EstimatorSettings | None = None,
                 cassie: Cassie | None = None):
        self.settings = s = settings or EstimatorSettings()
        self.cassie = cassie if cassie is not None else load_cassie(springs=True)
        if not self.cassie.spring_names:
            raise ValueError("cassie: the estimator needs the spring model (springs=True)")
        c = self.cassie
        self.kinematics = LegKinematics(c, s.imu_position)
        self.filter = InvariantEKF(4, s.filter_noise, s.backend)
        self.detector = ContactDetector(s.contact, c.spring_stiffness[:2])
        self._springs = [c.q_index(n) - 7 for n in c.spring_names]
        self._r = np.asarray(s.imu_position, float)
        enc = s.sensors.encoder_position ** 2
        self._enc_var, self._kin_var = enc, s.kinematic_std ** 2
        self._blade_rule = s.contact.source == "spring"
        self._eyes = [np.eye(3 * k) for k in range(5)]
        self._eye3 = self._eyes[1]
        self.t = None
        self._cycle = None
        if s.backend != "numpy":
            fns = ek.kernel(c)
            if fns is None and s.backend == "c":
                raise ValueError(f"backend 'c': the compiled cycle is unavailable "
                                 f"({ek.kernel_backend(c)})")
            if fns is not None:
                self._bind_kernel(fns[0])

    backend = property(lambda self: "c" if self._cycle is not None else "numpy")

    def _bind_kernel(self, cycle) -> None:
        """Buffers of the compiled cycle (layout in ``estimator_kernel``). The filter's
        mean, covariance and contact flags are shared with it, so ``self.filter`` stays
        the state; the detector's flags and counts, the reject and stillness counters,
        the held IMU sample and the last good joints live in these buffers (``detector``
        only keeps the settings and seeds the flags on :meth:`reset`)."""
        s, c, f = self.settings, self.cassie, self.filter
        nj = c.nv - 6
        on, off = s.contact.thresholds
        self._ip = np.array([nj, s.reject_cycles, s.still_cycles, self._blade_rule,
                             s.contact.source == "spring", s.contact.on_cycles,
                             s.contact.off_cycles, *self._springs], np.intc)
        imu = s.sensors.imu
        self._dp = np.array([*self._r, self._enc_var, self._kin_var, s.gate, s.contact_speed,
                             s.blade_tilt, s.max_dropout,
                             (s.dropout_gyro_density / imu.gyro_density) ** 2,
                             (s.dropout_accel_density / imu.accel_density) ** 2, on, off,
                             self.detector.k_knee, self.detector.k_heel])
        noise = f.noise
        self._fprm = np.array([noise.imu.gyro_density ** 2, noise.imu.accel_density ** 2,
                               noise.imu.gyro_bias_walk ** 2, noise.imu.accel_bias_walk ** 2,
                               noise.contact_density ** 2, *f.g])
        self._st = np.zeros(10 + 2 * nj)
        self._cnt = np.zeros(16, np.intc)
        self._in = np.zeros(18 + 2 * nj)
        self._out = np.zeros(31 + 2 * nj + 12 * nj)
        self._good_x = np.zeros(len(f._x))
        self._flags = np.zeros(8, np.uint8)
        self._q_joints, self._v_joints = self._st[10:10 + nj], self._st[10 + nj:]
        self._gyro_used = self._st[7:10]
        self._in_q, self._in_v, self._in_f = (self._in[6:6 + nj], self._in[6 + nj:6 + 2 * nj],
                                              self._in[6 + 2 * nj:])
        # one copy of out[:_n_out] a cycle holds q, v, b_g, b_a (views cut at _cuts)
        self._n_out = 19 + 2 * nj
        self._cuts = (7 + nj, 13 + 2 * nj, 16 + 2 * nj)
        self._force_source = s.contact.source == "force"
        self._cycle = cycle
        # buffer addresses, taken once (each .ctypes.data costs about a microsecond)
        self._bufs = np.array([a.ctypes.data for a in (
            self._ip, self._dp, self._fprm, f._x, f._P, f._active, self._st, self._cnt,
            self._in, self._out, self._good_x, self._flags)], np.uintp)
        self._bufs_ptr = self._bufs.ctypes.data

    @property
    def _good(self) -> np.ndarray:
        """The last finite filter mean (what a numerical failure restarts from)."""
        return self._good_x

    @_good.setter
    def _good(self, x) -> None:
        if self._cycle is None:
            self._good_x = x
        else:
            self._good_x[:] = x                 # the compiled cycle writes this buffer

    # --- life cycle -------------------------------------------------------------------
    def reset(self, t: float, q, v=None, contacts=None) -> None:
        """Start from a known pelvis state (Pinocchio q, v of the spring model).
        ``contacts`` (4 bools) seeds the detector; contact points join on the first update."""
        c = self.cassie
        q = c.check_q(q)
        v = np.zeros(c.nv) if v is None else c.check_v(v)
        R = quat_xyzw_to_rot(q[3:7])
        omega = v[3:6]
        self.filter.reset(R, R @ (v[:3] + cross(omega, self._r)), q[:3] + R @ self._r)
        self.detector.reset(contacts)
        self.t = float(t)
        self._good = self.filter.snapshot()
        if self._cycle is not None:
            st, cnt = self._st, self._cnt
            st[0:3], st[3:6], st[6], st[7:10] = omega, R.T @ -self.filter.g, 0.0, omega
            self._q_joints[:], self._v_joints[:] = q[7:], v[6:]
            cnt[:] = 0
            cnt[8:12] = self.detector.flags
            return
        self._last_gyro, self._last_accel = omega.copy(), R.T @ -self.filter.g
        self._dropout = 0.0
        self._q_joints, self._v_joints = q[7:].copy(), v[6:].copy()
        self._rejects = [0] * 4
        self._still = [0] * 4

    # --- one cycle --------------------------------------------------------------------
    def update(self, reading: SensorReading) -> StateEstimate:
        if self.t is None:
            raise ValueError("CassieStateEstimator.update: call reset() first")
        if self._cycle is not None:
            return self._update_compiled(reading)
        t0 = time.perf_counter()
        f = self.filter
        events: list[str] = []
        t = float(reading.t)
        dt = self._time_step(t, events)
        gyro = self._propagate(reading.imu, dt, events)
        t1 = time.perf_counter()

        qj, vj = np.asarray(reading.q_joints, float), np.asarray(reading.v_joints, float)
        nj = self.kinematics.nj
        joints_ok = (qj.shape == (nj,) and vj.shape == (nj,)
                     and math.isfinite(qj @ qj + vj @ vj))
        if joints_ok:
            self._q_joints, self._v_joints = qj, vj
            y, J = self.kinematics(qj)
            detected = self.detector.update(reading.contact_forces, qj[self._springs])
            if not detected.valid:
                events.append("contact_input_invalid")
            flags = detected.flags
            if self._blade_rule:
                flags = self._lower_end(flags, y)
            t2 = time.perf_counter()
            self._contacts(flags, y, J, gyro, vj, events)
        else:
            events.append("joints_invalid")
            detected = None
            t2 = time.perf_counter()

        if f.finite():
            self._good = f.snapshot()
        else:
            events.append("filter_reset")
            f.restore(self._good)
            self._rejects = [0] * 4
        t3 = time.perf_counter()
        est = self._estimate(t, gyro, self.detector.flags.copy(), tuple(events))
        t4 = time.perf_counter()
        est.timings = {"propagate": t1 - t0, "kinematics": t2 - t1, "correct": t3 - t2,
                       "output": t4 - t3, "total": t4 - t0}
        return est

    def _time_step(self, t: float, events: list) -> float:
        """The step to propagate over: 0 for a time that does not advance, clamped to
        ``max_dt``; the clock moves only forward."""
        dt = t - self.t if math.isfinite(t) else math.nan
        if not (dt > 0):
            events.append("bad_time")
            return 0.0
        self.t = t
        if dt > self.settings.max_dt:
            events.append("large_dt")
            return self.settings.max_dt
        return dt

    def _update_compiled(self, reading: SensorReading) -> StateEstimate:
        """The cycle of :meth:`update` in one compiled call: Python checks the shapes and
        turns the returned bits into the events, in the reference's order."""
        t0 = time.perf_counter()
        events: list[str] = []
        t = float(reading.t)
        dt = self._time_step(t, events)
        mode, nj = 0, len(self._in_q)
        imu = reading.imu
        if imu is not None:
            g, a = np.asarray(imu.gyro, float), np.asarray(imu.accel, float)
            if g.shape == (3,) and a.shape == (3,):
                self._in[0:3], self._in[3:6] = g, a
                mode = 1
        qj, vj = np.asarray(reading.q_joints, float), np.asarray(reading.v_joints, float)
        if qj.shape == (nj,) and vj.shape == (nj,):
            self._in_q[:], self._in_v[:] = qj, vj
            mode |= 2
        forces = reading.contact_forces
        if self._force_source and forces is not None:
            forces = np.asarray(forces, float)
            if forces.size == 12:
                self._in_f[:] = forces.reshape(-1)
                mode |= 4
        t1 = time.perf_counter()
        bits = self._cycle(self._bufs_ptr, mode, dt)
        t2 = time.perf_counter()
        if bits & ek.IMU_DROPOUT:
            events.append("imu_dropout")
        elif bits & ek.IMU_LOST:
            events.append("imu_lost")
        if bits & ek.JOINTS_INVALID:
            events.append("joints_invalid")
        elif bits & ek.CONTACT_INVALID:
            events.append("contact_input_invalid")
        if bits & ek.CONTACT_REJECTED:
            events.append("contact_rejected")
        if bits >> ek.DROPS_SHIFT:
            events.extend(["contact_dropped"] * (bits >> ek.DROPS_SHIFT))
        if bits & ek.CONTACT_MOVING:
            events.append("contact_moving")
        if bits & ek.NOT_FINITE:
            events.append("filter_reset")
            self.filter.restore(self._good)
            self._cnt[:4] = 0
            est = self._estimate(t, self._gyro_used.copy(), self._cnt[8:12].astype(bool),
                                 tuple(events))
        else:
            a, b, c = self._cuts
            out, flags = self._out[:self._n_out].copy(), self._flags.view(bool).copy()
            est = StateEstimate(t, out[:a], out[a:b], self.filter._P.copy(), flags[:4],
                                flags[4:], out[b:c], out[c:], _status(events), tuple(events))
        t3 = time.perf_counter()
        est.timings = {"inputs": t1 - t0, "kernel": t2 - t1, "output": t3 - t2,
                       "total": t3 - t0}
        return est

    def _lower_end(self, flags, y) -> np.ndarray:
        """Spring detection loads a whole leg; a tilted blade foot touches with one end
        only: keep the lower point when toe and heel heights differ by ``blade_tilt``."""
        z = y @ self.filter.R[2]                     # heights relative to the IMU
        out = flags.copy()
        for toe, heel in ((0, 1), (2, 3)):
            if flags[toe] and flags[heel] and abs(z[toe] - z[heel]) > self.settings.blade_tilt:
                out[heel if z[heel] > z[toe] else toe] = False
        return out

    def _propagate(self, imu, dt: float, events: list) -> np.ndarray:
        """IMU propagation with the dropout policy; returns the rate used (bias included)."""
        s, f = self.settings, self.filter
        if imu is not None and _finite_sample(imu):
            self._last_gyro, self._last_accel = np.asarray(imu.gyro, float), \
                np.asarray(imu.accel, float)
            self._dropout = 0.0
            if dt > 0:
                f.propagate(self._last_gyro, self._last_accel, dt)
            return self._last_gyro
        self._dropout += dt
        if self._dropout <= s.max_dropout:
            events.append("imu_dropout")
            gyro, accel = self._last_gyro, self._last_accel
        else:
            events.append("imu_lost")
            gyro, accel = f.bg.copy(), f.ba + f.R.T @ -f.g   # still: no rate, no acceleration
        if dt > 0:
            imu = s.sensors.imu
            f.propagate(gyro, accel, dt, (s.dropout_gyro_density / imu.gyro_density) ** 2,
                        (s.dropout_accel_density / imu.accel_density) ** 2)
        return gyro

    def _contacts(self, flags, y, J, gyro, vj, events: list) -> None:
        """Drop contacts that ended, correct with the held ones, add the new ones.
        (Four points: plain Python loops beat numpy's per-call cost here.)"""
        s, f = self.settings, self.filter
        on, active = flags.tolist(), f.active.tolist()
        rejects, still = self._rejects, self._still
        for i in range(4):
            if active[i] and not on[i]:
                f.remove(i)
                active[i], rejects[i] = 0, 0
        held = [i for i in range(4) if active[i]]
        if held:
            R = f.R
            RJ = np.matmul(R, J[held]).reshape(-1, J.shape[2])       # world axes
            N = self._enc_var * (RJ @ RJ.T) + self._kin_var * self._eyes[len(held)]
            res = f.correct(held, y[held], N, s.gate)
            for i, ok in zip(held, res.accepted.tolist()):
                if ok:
                    rejects[i] = 0
                    continue
                if "contact_rejected" not in events:
                    events.append("contact_rejected")
                rejects[i] += 1
                if rejects[i] >= s.reject_cycles:
                    f.remove(i)
                    rejects[i] = 0
                    events.append("contact_dropped")
        active = f.active.tolist()
        w = None
        for i in range(4):
            if not on[i] or active[i]:
                still[i] = 0
                continue
            if w is None:
                w, R = gyro - f.bg, f.R
            speed = np.linalg.norm(f.v + R @ (cross(w, y[i]) + J[i] @ vj))
            still[i] = still[i] + 1 if speed <= s.contact_speed else 0
            if still[i] >= s.still_cycles:
                RJ = R @ J[i]
                f.augment(i, y[i], self._enc_var * (RJ @ RJ.T) + self._kin_var * self._eye3)
                rejects[i] = still[i] = 0
            elif still[i] == 0 and "contact_moving" not in events:
                events.append("contact_moving")

    def _estimate(self, t, gyro, detected, events) -> StateEstimate:
        f, r, R = self.filter, self._r, self.filter.R
        w = gyro - f.bg
        q = np.empty(self.cassie.nq)
        q[:3] = f.p - R @ r
        q[3:7] = rot_to_quat_xyzw(R)
        q[7:] = self._q_joints
        v = np.empty(self.cassie.nv)
        v[:3] = R.T @ f.v - cross(w, r)
        v[3:6] = w
        v[6:] = self._v_joints
        return StateEstimate(t, q, v, f.P.copy(), f.active.astype(bool), detected, f.bg.copy(),
                             f.ba.copy(), _status(events), tuple(events))


_DEGRADING = ("imu_dropout", "joints_invalid", "contact_input_invalid", "contact_rejected",
              "bad_time", "large_dt")


def _status(events) -> str:
    if not events:
        return "ok"
    if "imu_lost" in events or "filter_reset" in events:
        return "lost"
    return "degraded" if any(e in events for e in _DEGRADING) else "ok"


__all__ = ["CassieStateEstimator", "EstimatorSettings", "LegKinematics", "STATUSES",
           "StateEstimate"]
