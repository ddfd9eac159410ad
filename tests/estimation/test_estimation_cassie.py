"""Cassie's estimator on MuJoCo trajectories: accuracy, consistency, faults.

Ground truth comes from ``cfmpfc.sim.estimation_scenarios`` (a balance controller standing,
pushed, lifting a foot, falling); the estimator sees it through the IMU error model and
noisy encoders. Fault runs are compared with the same run without the fault, and with the
protections switched off where they matter.
"""
import dataclasses

import numpy as np
import pytest

from cfmpfc.estimation.contact import ContactSettings
from cfmpfc.estimation.estimator import CassieStateEstimator, EstimatorSettings
from cfmpfc.estimation.evaluate import monte_carlo_nees, run_estimator
from cfmpfc.estimation.imu import ImuSample
from cfmpfc.estimation.lie import quat_xyzw_to_rot
from cfmpfc.estimation.sensors import SensorReading
from cfmpfc.models.cassie import load_cassie
from cfmpfc.sim.estimation_scenarios import record_scenario

NAIVE = EstimatorSettings(contact_speed=1e9, gate=1e12)     # no contact protections


@pytest.fixture(scope="module")
def cassie():
    return load_cassie(springs=True)


@pytest.fixture(scope="module")
def logs(cassie):
    return {}


def scenario(logs, cassie, name):
    if name not in logs:
        logs[name] = record_scenario(name, cassie=cassie)
    return logs[name]


@pytest.fixture(scope="module")
def estimator(cassie):
    return CassieStateEstimator(cassie=cassie)


def with_forces(log, t0, t1, points, fz=300.0):
    """A perturbation that reports ``fz`` on ``points`` between t0 and t1 (false contact)."""
    def perturb(k, reading):
        if t0 <= log.t[k] < t1:
            f = reading.contact_forces.copy()
            f[points, 2] = fz
            return dataclasses.replace(reading, contact_forces=f)
        return reading
    return perturb


@pytest.mark.slow
@pytest.mark.parametrize("name", ["foot_lift", "stand_push"])
def test_accuracy_and_monte_carlo_consistency(logs, cassie, estimator, name):
    log = scenario(logs, cassie, name)
    if name == "foot_lift":        # the right foot really leaves and rejoins the ground
        assert (log.contact_forces[:, 2:, 2].max(axis=1) < 1).any()
    mc = monte_carlo_nees(log, seeds=range(4), estimator=estimator)
    for rep in mc["runs"]:
        assert rep.velocity_rms < 0.03 and rep.velocity_p99 < 0.12       # m/s
        assert rep.position_drift < 0.03                                  # m over 2-3 s
        assert abs(rep.yaw_drift) < np.radians(0.5)
        assert rep.statuses == {"ok": len(log.t) - 1}
    # NEES of rotation, velocity and position averaged over the 4 runs: in the 95 % band
    # of chi2(36)/4 on most steps; the observable part (roll, pitch, velocity) is never
    # overconfident (the filter is somewhat pessimistic there)
    assert mc["nees"]["in_band"] >= 0.8
    assert mc["nees5"]["below_upper"] >= 0.95


@pytest.mark.slow
def test_spring_based_contact_detection(logs, cassie):
    """Contact from the leaf-spring load as on the robot (both blade ends of a loaded leg,
    the lower one when the foot is tilted): less precise than force sensing, still good."""
    log = scenario(logs, cassie, "stand_push")
    spring = EstimatorSettings(contact=ContactSettings(source="spring"))
    run = run_estimator(log, spring)
    assert run.report.velocity_rms < 0.04 and run.report.position_drift < 0.03
    assert any(e.contacts.all() for e in run.estimates)
    blind = run_estimator(log, dataclasses.replace(spring, blade_tilt=1.0))   # no rule
    assert blind.report.velocity_rms > run.report.velocity_rms


@pytest.mark.slow
def test_imu_dropout_of_50_ms_widens_the_covariance_and_recovers(logs, cassie, estimator):
    log = scenario(logs, cassie, "foot_lift")
    base = run_estimator(log, estimator=estimator)
    k0 = int(np.searchsorted(log.t, 0.8))
    run = run_estimator(log, estimator=estimator, perturb=lambda k, r: dataclasses.replace(
        r, imu=None) if k0 <= k < k0 + 100 else r)
    window = run.estimates[k0 - 1:k0 + 99]
    assert all(e.status == "degraded" and "imu_dropout" in e.events for e in window)
    assert run.report.statuses["degraded"] == 100
    std_before = np.sqrt(run.estimates[k0 - 2].covariance[3, 3])
    std_end = np.sqrt(window[-1].covariance[3, 3])
    assert std_end > 5 * std_before
    err = run.velocity_error
    assert err[k0 - 1:k0 + 99].max() < 0.15                 # m/s, bounded while blind
    assert err[k0 + 400:].max() < base.velocity_error[k0 + 400:].max() + 0.02   # recovered
    assert np.all(np.isfinite([e.q for e in run.estimates]))


@pytest.mark.slow
def test_impact_false_positive_of_a_moving_foot_never_enters(logs, cassie, estimator):
    """Contact reported on all four points of a falling robot (feet at ~1 m/s): the
    contact-speed check keeps them out; without it the velocity estimate is dragged."""
    log = scenario(logs, cassie, "free_fall")
    base = run_estimator(log, estimator=estimator)
    fake = with_forces(log, 0.08, 0.16, [0, 1, 2, 3])
    run = run_estimator(log, estimator=estimator, perturb=fake)
    assert not any(e.contacts.any() for e in run.estimates)
    assert any(e.detected.all() for e in run.estimates)
    assert "contact_moving" in run.report.events
    assert run.velocity_error.max() <= base.velocity_error.max() + 1e-9
    naive = run_estimator(log, NAIVE, perturb=fake)
    assert naive.velocity_error.max() > 0.5


@pytest.mark.slow
def test_late_contact_release_is_rejected_by_the_innovation_gate(logs, cassie, estimator):
    """The right foot's contact stays reported while it lifts (an active contact that
    moves): the gate rejects its updates and drops it."""
    log = scenario(logs, cassie, "foot_lift")
    base = run_estimator(log, estimator=estimator)
    late = with_forces(log, 0.70, 1.0, [2, 3])
    run = run_estimator(log, estimator=estimator, perturb=late)
    assert {"contact_rejected", "contact_dropped"} <= set(run.report.events)
    k = int(np.searchsorted(log.t, 0.86))
    assert run.estimates[k].detected[2:].all() and not run.estimates[k].contacts[2:].any()
    assert run.velocity_error.max() < base.velocity_error.max() + 0.02
    naive = run_estimator(log, NAIVE, perturb=late)
    assert naive.velocity_error.max() > 2 * run.velocity_error.max()


@pytest.mark.slow
def test_short_impact_spike_is_debounced(logs, cassie, estimator):
    log = scenario(logs, cassie, "free_fall")
    run = run_estimator(log, estimator=estimator,
                        perturb=with_forces(log, 0.08, 0.08 + 2.5e-3, [0, 1, 2, 3]))
    assert not any(e.detected.any() or e.contacts.any() for e in run.estimates)


def test_non_finite_inputs_give_statuses_never_exceptions(cassie):
    est = CassieStateEstimator(cassie=cassie)
    q0 = cassie.nominal_configuration()
    est.reset(0.0, q0, contacts=[True] * 4)
    f_stand = np.zeros((4, 3))
    f_stand[:, 2] = 80.0
    still = ImuSample(0.0, np.zeros(3), quat_xyzw_to_rot(q0[3:7]).T @ [0, 0, 9.81])

    def reading(t, **kw):
        base = dict(t=t, imu=dataclasses.replace(still, t=t) if np.isfinite(t) else still, q_joints=q0[7:].copy(),
                    v_joints=np.zeros(cassie.nv - 6), contact_forces=f_stand)
        base.update(kw)
        return SensorReading(**base)
    dt = 5e-4
    for k in range(1, 20):
        out = est.update(reading(t=k * dt))
    assert out.status == "ok" and out.contacts.all()
    nan3 = np.full(3, np.nan)
    cases = [
        (dict(imu=ImuSample(20 * dt, nan3, nan3)), "imu_dropout", "degraded"),
        (dict(imu=None), "imu_dropout", "degraded"),
        (dict(q_joints=np.full(cassie.nv - 6, np.nan)), "joints_invalid", "degraded"),
        (dict(v_joints=np.zeros(3)), "joints_invalid", "degraded"),
        (dict(contact_forces=np.full((4, 3), np.nan)), "contact_input_invalid", "degraded"),
        (dict(t=np.nan), "bad_time", "degraded"),
        (dict(t=0.0), "bad_time", "degraded"),
        (dict(imu=ImuSample(0.0, np.zeros(3), np.array([1e300, 0, 0]))), "imu_dropout",
         "degraded"),                                            # absurd: as a dropout
        ("blow-up", "filter_reset", "lost"),
    ]
    t = 20 * dt
    for kw, event, status in cases:
        if kw == "blow-up":                 # a numerical failure inside the filter
            est.filter.P[0, 0] = np.nan
            kw = {}
        if "t" not in kw:
            t += dt
            kw = dict(kw, t=t)
        out = est.update(reading(**kw))
        assert event in out.events and out.status == status, (kw, out.events)
        assert np.all(np.isfinite(out.q)) and np.all(np.isfinite(out.v))
        assert np.all(np.isfinite(out.covariance))
        assert out.q[7:] == pytest.approx(q0[7:], abs=1e-12)      # last good joints
    for _ in range(600):                                          # a long blackout
        t += dt
        out = est.update(reading(t=t, imu=None))
    assert out.status == "lost" and "imu_lost" in out.events
    assert np.linalg.norm(out.q[:3] - q0[:3]) < 0.05              # held by the legs


def test_estimate_follows_pinocchio_conventions(cassie):
    """Pelvis pose and local-frame velocity out equal the state the filter was reset to."""
    est = CassieStateEstimator(cassie=cassie)
    rng = np.random.default_rng(3)
    q = cassie.nominal_configuration()
    q[3:7] = rng.normal(size=4)
    q[3:7] /= np.linalg.norm(q[3:7])
    v = rng.normal(size=cassie.nv)
    est.reset(0.0, q, v)
    out = est._estimate(0.0, v[3:6], np.zeros(4, bool), ())
    sign = np.sign(out.q[6] * q[6])
    assert out.q[:3] == pytest.approx(q[:3]) and out.q[3:7] * sign == pytest.approx(q[3:7])
    assert out.v[:6] == pytest.approx(v[:6])


def test_bad_settings_raise():
    with pytest.raises(ValueError, match="contact_speed"):
        EstimatorSettings(contact_speed=0.0)
    with pytest.raises(ValueError, match="still_cycles"):
        EstimatorSettings(still_cycles=0)
    with pytest.raises(ValueError, match="imu_position"):
        EstimatorSettings(imu_position=(0.0, 0.0))
    with pytest.raises(ValueError, match="spring model"):
        CassieStateEstimator(cassie=load_cassie(springs=False))
