"""Standing: joint PD to the nominal pose on top of a balancing static feedforward.

The simplest real controller of the protocol, for exercising the closed-loop runner, its
recorder and its fall detection, and for starting a run from a settled stance. Each tick

    u = u_static(q, W) + Kp (q_ref - q) - Kd v        (motor joints)

where ``u_static(q, W)`` is the least-norm solution of the static balance of thesis eq.
8.24 at the *measured* q (``Cassie.static_equilibrium``'s system) with a desired wrench
``W`` on the pelvis added: a horizontal PD pulling the CoM over the middle of the feet and
a PD levelling the pelvis. Joint PD alone cannot hold Cassie: its feet are line contacts
and the springs let it sway, so it slowly tips sideways; the recomputed feedforward and
the CoM term stand it indefinitely and reject moderate pushes.

Bad input never raises: a non-finite measurement gives the last good torque decayed
(``fallback``), and after ``max_bad_s`` of bad measurements the controller stops.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cfmpfc.control.protocol import Command, Measurement


@dataclass(frozen=True)
class StandingSettings:
    """Joint PD gains per leg motor (hip roll, hip yaw, hip pitch, knee, toe), joint side,
    and the balance PD on the CoM (horizontal) and the pelvis orientation."""

    kp: tuple = (1500.0, 500.0, 1500.0, 1500.0, 400.0)
    kd: tuple = (20.0, 10.0, 20.0, 20.0, 3.0)
    com_kp: float = 800.0           # [N/m]
    com_kd: float = 300.0           # [N s/m]
    tilt_kp: float = 300.0          # [N m/rad]
    tilt_kd: float = 30.0           # [N m s/rad]
    rate_hz: float = 1000.0
    decay_s: float = 0.05           # fallback torque decays with this time constant
    max_bad_s: float = 0.02         # stop after this long without a good measurement

    def __post_init__(self):
        for name in ("kp", "kd"):
            g = getattr(self, name)
            if len(g) != 5 or not all(math.isfinite(x) and x >= 0 for x in g):
                raise ValueError(f"{name}: expected 5 finite gains >= 0, got {g!r}")
        for name in ("com_kp", "com_kd", "tilt_kp", "tilt_kd"):
            x = getattr(self, name)
            if not (math.isfinite(x) and x >= 0):
                raise ValueError(f"{name}: expected a finite gain >= 0, got {x!r}")
        for name in ("rate_hz", "decay_s", "max_bad_s"):
            x = getattr(self, name)
            if not (math.isfinite(x) and x > 0):
                raise ValueError(f"{name}: expected a positive value, got {x!r}")


class StandingController:
    """Balancing static feedforward + joint PD around a standing pose (module docstring)."""

    def __init__(self, cassie, settings: StandingSettings | None = None, q_ref=None):
        self.cassie, self.settings = cassie, settings or StandingSettings()
        self.rate_hz = self.settings.rate_hz
        self.q_ref = cassie.nominal_configuration() if q_ref is None else cassie.check_q(q_ref)
        self._iq = np.array([cassie.q_index(n) for n in cassie.motor_names])
        self._iv = np.array([cassie.v_index(n) for n in cassie.motor_names])
        self.kp = np.tile(self.settings.kp, 2)
        self.kd = np.tile(self.settings.kd, 2)
        self._S = np.zeros((cassie.nv, len(cassie.spring_names)))
        for k, name in enumerate(cassie.spring_names):
            self._S[cassie.v_index(name), k] = 1.0
        self._data = cassie.model.createData()
        self.u_ff = cassie.static_equilibrium(self.q_ref).u
        self.reset(0.0, None)

    def reset(self, t: float, measurement: Measurement | None) -> None:
        self._last_u, self._last_good_t, self.com_ref = self.u_ff.copy(), t, None
        self.vcom_ref = np.zeros(2)                  # a moving reference (a sway) sets both
        if measurement is not None and np.all(np.isfinite(measurement.q)):
            feet = self.cassie.contact_positions(measurement.q)
            self.com_ref = feet[:, :2].mean(0)       # over the middle of the feet

    def balance_torque(self, q, v) -> np.ndarray:
        """Least-norm static motor torques at ``q`` that also put the balance wrench on
        the pelvis: B u + J_h^T l_h + J_c^T l_c + S tau_s = g(q) + W."""
        c, s = self.cassie, self.settings
        com = pin.centerOfMass(c.model, self._data, q, v)
        vcom = self._data.vcom[0]
        if self.com_ref is None:
            self.com_ref = c.contact_positions(q)[:, :2].mean(0)
        R = pin.Quaternion(q[3:7]).matrix()
        force = np.zeros(3)
        force[:2] = s.com_kp * (self.com_ref - com[:2]) + s.com_kd * (self.vcom_ref - vcom[:2])
        torque = -s.tilt_kp * pin.log3(R) - s.tilt_kd * (R @ v[3:6])
        W = np.zeros(c.nv)
        W[:3], W[3:6] = R.T @ force, R.T @ torque          # free-flyer rows: pelvis frame
        g = pin.computeGeneralizedGravity(c.model, c.data, q)
        A = np.hstack([c.B, c.phi_jacobian(q).T, c.contact_jacobian(q).T, self._S])
        return np.linalg.lstsq(A, g + W, rcond=None)[0][:c.nu]

    def step(self, t: float, measurement: Measurement) -> Command:
        t0 = time.perf_counter()
        q, v = np.asarray(measurement.q, float), np.asarray(measurement.v, float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            bad = t - self._last_good_t
            u = self._last_u * math.exp(-bad / self.settings.decay_s)
            stop = bad >= self.settings.max_bad_s
            return Command(u, status="bad_measurement", fallback=True, stop=stop,
                           detail=f"non-finite measurement for {bad * 1e3:.1f} ms",
                           timings={"pd": time.perf_counter() - t0})
        u = self.balance_torque(q, v) + self.kp * (self.q_ref[self._iq] - q[self._iq]) \
            - self.kd * v[self._iv]
        self._last_u, self._last_good_t = u, t
        return Command(u, timings={"pd": time.perf_counter() - t0})


class ZeroTorqueController:
    """Commands no torque: the robot collapses (a fall test for the runner)."""

    def __init__(self, nu: int = 10, rate_hz: float = 1000.0):
        self.nu, self.rate_hz = nu, rate_hz

    def reset(self, t: float, measurement: Measurement) -> None:
        pass

    def step(self, t: float, measurement: Measurement) -> Command:
        return Command(np.zeros(self.nu))


__all__ = ["StandingController", "StandingSettings", "ZeroTorqueController"]
