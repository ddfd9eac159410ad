"""State estimation (thesis chapter 7): measurements in, robot state out.

- ``inekf``: the contact-aided invariant EKF of Hartley et al. (2020), robot-free, with its
  compiled kernel (``inekf_kernel``) and Lie-group helpers (``lie``);
- ``estimator``: Cassie's floating-base estimator around it (leg kinematics, contact
  detection from ``contact``, IMU dropout and false-contact handling), one
  ``update(SensorReading) -> StateEstimate`` per 2 kHz cycle, run as one compiled call
  (``estimator_kernel``) where a compiler is available;
- ``alip_kf``: the ALIP Kalman filter of section 7.3;
- ``imu``, ``sensors``: the IMU error model and the sensor packet;
- ``evaluate``: replay a ground-truth ``SensorLog`` and measure drift, velocity error,
  NEES and update cost.

In the loop (the runner in ``cfmpfc.sim``)::

    sensors = MujocoSensors(sim, SensorNoise(), rng)      # cfmpfc.sim.imu
    estimator = CassieStateEstimator()
    estimator.reset(t0, q0, v0, contacts=forces[:, 2] > 40)
    ...
    sim.step(u)
    est = estimator.update(sensors.read())                # est.q, est.v, est.status
"""
from cfmpfc.estimation.alip_kf import AlipEstimate, AlipKalmanFilter, AlipKfSettings
from cfmpfc.estimation.contact import ContactDetector, ContactSettings
from cfmpfc.estimation.estimator import CassieStateEstimator, EstimatorSettings, StateEstimate
from cfmpfc.estimation.evaluate import (EstimationReport, SensorLog, monte_carlo_nees,
                                        run_estimator)
from cfmpfc.estimation.imu import IMU_POSITION, ImuErrorModel, ImuNoise, ImuSample
from cfmpfc.estimation.inekf import InekfNoise, InvariantEKF
from cfmpfc.estimation.sensors import NoisySensors, SensorNoise, SensorReading

__all__ = ["AlipEstimate", "AlipKalmanFilter", "AlipKfSettings", "CassieStateEstimator",
           "ContactDetector", "ContactSettings", "EstimationReport", "EstimatorSettings",
           "IMU_POSITION", "ImuErrorModel", "ImuNoise", "ImuSample", "InekfNoise",
           "InvariantEKF", "NoisySensors", "SensorLog", "SensorNoise", "SensorReading",
           "StateEstimate", "monte_carlo_nees", "run_estimator"]
