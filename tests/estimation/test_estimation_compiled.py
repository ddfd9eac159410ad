"""The compiled estimator cycle against the numpy/Pinocchio reference.

References: Pinocchio's frame placements and Jacobians (``LegKinematics``) for the
generated leg kinematics, and the estimator's own numpy backend (Python contact logic,
``InvariantEKF`` on numpy) for the whole cycle, fed the same readings step by step:
statuses, events and contact flags must be equal, ``q``, ``v``, ``P`` and the biases
equal to round-off.
"""
import dataclasses

import numpy as np
import pytest

from cfmpfc.estimation import estimator_kernel as ek
from cfmpfc.estimation.contact import ContactSettings
from cfmpfc.estimation.estimator import CassieStateEstimator, EstimatorSettings, LegKinematics
from cfmpfc.estimation.evaluate import run_estimator
from cfmpfc.estimation.imu import ImuSample
from cfmpfc.estimation.lie import quat_xyzw_to_rot
from cfmpfc.estimation.sensors import SensorReading
from cfmpfc.models.cassie import load_cassie

DT = 5e-4
TOL = 1e-9


@pytest.fixture(scope="module")
def cassie():
    c = load_cassie(springs=True)
    if ek.kernel(c) is None:
        pytest.skip(f"compiled estimator cycle unavailable: {ek.kernel_backend(c)}")
    return c


def test_leg_points_match_pinocchio(cassie):
    """Points and LOCAL_WORLD_ALIGNED Jacobians on random joint configurations; the
    Jacobians are also the derivatives of the points (central differences)."""
    reference = LegKinematics(cassie, np.zeros(3))
    rng = np.random.default_rng(0)
    q0 = cassie.nominal_configuration()[7:]
    for _ in range(25):
        qj = q0 + rng.uniform(-1.0, 1.0, len(q0))
        y, J = ek.leg_points(cassie, qj)
        y_ref, J_ref = reference(qj)
        assert y == pytest.approx(y_ref, abs=1e-12)
        assert J == pytest.approx(J_ref, abs=1e-12)
    h, fd = 1e-6, np.zeros_like(J)
    for j in range(len(qj)):
        e = np.zeros(len(qj))
        e[j] = h
        fd[:, :, j] = (ek.leg_points(cassie, qj + e)[0] - ek.leg_points(cassie, qj - e)[0]) / (2 * h)
    assert J == pytest.approx(fd, abs=1e-8)
    assert np.abs(J).max() > 0.1


def synthetic_readings(cassie, source: str, seed: int = 0):
    """A standing robot (still IMU, noisy encoders, 80 N per point) whose right foot lifts
    and returns, whose left foot lifts and comes down on a swaying leg (moving candidates,
    then rejections and drops), with every input fault: IMU dropouts and a blackout, bad
    joints, bad forces, a repeated time stamp, a 30 ms gap. Returns (q0, readings, the
    step at which to blow the filter up)."""
    rng = np.random.default_rng(seed)
    q0 = cassie.nominal_configuration()
    R0 = quat_xyzw_to_rot(q0[3:7])
    nj = cassie.nv - 6
    springs = [cassie.q_index(n) - 7 for n in cassie.spring_names]
    sway = [cassie.q_index(n) - 7 for n in ("left_hip_pitch", "left_knee")]
    readings, t = [], 0.0
    for k in range(1, 1500):
        if 560 <= k < 620:                       # a 30 ms gap: large_dt
            continue
        t = k * DT if k != 550 else t            # a repeated time stamp: bad_time
        qj = q0[7:] + rng.normal(0, 2e-4, nj)
        vj = rng.normal(0, 0.05, nj)
        if 650 <= k < 850:                       # the left leg sways under a still body
            w = 2 * np.pi * 4.0
            qj[sway] += 0.03 * np.sin(w * (t - 0.325))
            vj[sway] += 0.03 * w * np.cos(w * (t - 0.325))
        fz = np.full(4, 80.0)
        if 300 <= k < 400:                       # the right foot lifts
            fz[2:] = 0.0
            qj[springs[2:]] = 0.0
        if 650 <= k < 700:                       # the left one too, then lands swaying
            fz[:2] = 0.0
            qj[springs[:2]] = 0.0
        forces = np.zeros((4, 3))
        forces[:, 2] = fz + rng.normal(0, 1.0, 4)
        if k in (450, 451):
            forces[1] = np.nan
        imu = ImuSample(t, rng.normal(0, 1e-3, 3), R0.T @ [0, 0, 9.81] + rng.normal(0, 1e-2, 3))
        if 500 <= k < 520 or 950 <= k < 1400:    # a dropout; a blackout (imu_lost)
            imu = None
        elif k == 530:
            imu = ImuSample(t, np.full(3, np.nan), imu.accel)
        if k == 540:
            qj = np.full(nj, np.nan)
        if k == 541:
            vj = np.zeros(3)
        readings.append(SensorReading(t, imu, qj, vj, forces if source == "force" else None))
    return q0, readings, len(readings) - 40


def assert_same(a, b, k):
    assert (a.status, a.events) == (b.status, b.events), k
    assert a.contacts.dtype == b.contacts.dtype == bool
    assert a.contacts.tolist() == b.contacts.tolist(), k
    assert a.detected.tolist() == b.detected.tolist(), k
    for name in ("q", "v", "gyro_bias", "accel_bias"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and np.abs(x - y).max() <= TOL, (k, name)
    scale = np.abs(a.covariance).max()
    assert np.abs(a.covariance - b.covariance).max() <= TOL * scale, k


@pytest.mark.parametrize("source", ["force", "spring"])
def test_compiled_cycle_equals_the_reference(cassie, source):
    settings = EstimatorSettings(contact=ContactSettings(source=source))
    ests = [CassieStateEstimator(dataclasses.replace(settings, backend=b), cassie)
            for b in ("numpy", "c")]
    assert [e.backend for e in ests] == ["numpy", "c"]
    q0, readings, blow_up = synthetic_readings(cassie, source)
    for e in ests:
        e.reset(0.0, q0, contacts=[True] * 4)
    events, contacts = set(), set()
    for k, reading in enumerate(readings):
        if k == blow_up:                          # a numerical failure inside the filter
            for e in ests:
                e.filter.P[4, 4] = np.nan
        a, b = (e.update(reading) for e in ests)
        assert_same(a, b, k)
        events.update(a.events)
        contacts.add(tuple(a.contacts))
    assert ests[0].filter._x == pytest.approx(ests[1].filter._x, abs=TOL)
    # the sequence exercised every branch of the cycle
    expected = {"bad_time", "large_dt", "imu_dropout", "imu_lost", "joints_invalid",
                "contact_rejected", "contact_dropped", "contact_moving", "filter_reset"}
    if source == "force":
        expected.add("contact_input_invalid")
    assert expected <= events, expected - events
    assert {(True,) * 4, (True, True, False, False)} <= contacts


@pytest.mark.slow
@pytest.mark.parametrize("source", ["force", "spring"])
def test_compiled_cycle_equals_the_reference_on_mujoco(cassie, source):
    """The foot-lift scenario (a foot really leaves and rejoins), with the protections'
    faults: a 50 ms IMU dropout and a late contact release (rejected, then dropped)."""
    from cfmpfc.sim.estimation_scenarios import record_scenario
    log = record_scenario("foot_lift", cassie=cassie)
    k0 = int(np.searchsorted(log.t, 0.5))

    def perturb(k, reading):
        if k0 <= k < k0 + 100:
            reading = dataclasses.replace(reading, imu=None)
        if 0.70 <= log.t[k] < 1.0:
            f = reading.contact_forces.copy()
            f[[2, 3], 2] = 300.0
            reading = dataclasses.replace(reading, contact_forces=f)
        return reading
    settings = EstimatorSettings(contact=ContactSettings(source=source))
    runs = [run_estimator(log, dataclasses.replace(settings, backend=b), perturb=perturb)
            for b in ("numpy", "c")]
    for k, (a, b) in enumerate(zip(runs[0].estimates, runs[1].estimates)):
        assert_same(a, b, k)
    assert runs[0].report.events == runs[1].report.events
    assert "imu_dropout" in runs[0].report.events
    if source == "force":
        assert {"contact_rejected", "contact_dropped"} <= set(runs[0].report.events)


def test_without_a_compiler_the_reference_runs(cassie, monkeypatch):
    monkeypatch.setattr(ek, "kernel", lambda c: None)
    est = CassieStateEstimator(cassie=cassie)
    assert est.backend == "numpy"
    q0, readings, _ = synthetic_readings(cassie, "force")
    est.reset(0.0, q0, contacts=[True] * 4)
    out = [est.update(r) for r in readings[:50]]
    assert out[-1].status == "ok" and out[-1].contacts.all()
    with pytest.raises(ValueError, match="compiled cycle is unavailable"):
        CassieStateEstimator(EstimatorSettings(backend="c"), cassie)
