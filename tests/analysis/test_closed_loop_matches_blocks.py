"""The offline closed loop and a Python wiring of the live blocks fly the same trajectory.

:func:`analysis.simulation.closed_loop.run_closed_loop` is one compiled loop. Here the same
flight is wired from the live Python blocks, at the same rates, sample for sample:
:class:`~analysis.model.simulated_airframe.SimulatedAirframe` (plant and sensors; 10 m up,
so its ground never acts) replaying the offline run's pre-drawn noise (``run_noise``,
``SimulatedAirframe(noise=...)``), :class:`~analysis.estimators.live.LiveEstimator` with the
seed's EKF, and the LQR :class:`~analysis.control.feedback.Controller`, acting once per IMU
sample (control rate = IMU rate = 250 Hz, as ``FlightController`` runs). The truth, the
feedback and the PWM of the two must agree at every control instant.

Where the two are configured to agree (they are meant to be the same there; elsewhere they
differ by design):

- Estimator start: the live estimator initialises from its first ``init_samples`` readings
  at rest (attitude from accelerometer and magnetometer, ``h_ref`` from the barometer), the
  offline loop from a configured prior. Both get the same explicit prior (``x0``, ``z0``,
  ``h_ref``) and ``init_samples=1``: the first sample starts both, updates begin with the
  second.
- Magnetometer calibration (2.5.3): the offline loop makes it from the noise-free field at
  the start (an ideal calibration), the live estimator from the mean of its first samples.
  With sensor noise it is switched off in both (``mag_calibration_samples=0``); the
  noise-free case keeps it, as both then see the same field.
- Declination and gravity: the offline loop tells its EKF the site's declination (the
  field's) and the airframe's gravity; the live EKF is configured with the same values.
- Feedback: the offline loop feeds the seed's known u, v, x, y from the plant (3.1) and the
  body rates from the gyroscope; the wiring below composes it the same way.
  ``FlightController`` instead builds u, v from a GPS-like NED velocity turned by its
  estimated heading and adds its modes (arming, take-off, hold), the full EKF by default and
  a resting initialisation: that is the vehicle's, and not compared here.

Tolerance: both wirings call the same numba functions (plant step, sensors step, EKF and KF
predict/update, LQR law) on the same inputs, except that the live estimator takes its time
steps from time stamps summed in floats (dt differs from 4 ms in the last bits) and
publishes its yaw wrapped to [-pi, pi) (which rounds). The wirings therefore agree to
round-off, which the stable loop does not grow: measured, at most 2e-12 in the motor states
and the PWM (about 1300 us, whose last bit is 2e-13 us) and 4e-14 in the fed-back
estimates; with the truth fed back they are bit for bit equal. ``ATOL`` = 1e-9 (rad, m,
m/s, us) is far above that and far below any real difference in the wiring, each of which
was tried: predicting the EKF with the current gyro instead of the previous one (29) parts
the estimates by 4e-6 rad and the PWM by 8e-4 us; reading the magnetometer one IMU sample
early, by 3e-2 rad; a hard-coded 9.81 in the offline EKF on the g = 11 airframe, by 1e-2
rad and 16 us.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from analysis.control.feedback import Controller
from analysis.control.linear_model import seed_model
from analysis.control.lqr import SIMULATION_WEIGHTS, ControllerGains, design_controller
from analysis.estimators import AltitudeKfConfig, SeedEkfConfig
from analysis.estimators.live import LiveEstimator, LiveEstimatorConfig
from analysis.model.airframe import ALIV3, Airframe
from analysis.model.sensors import SensorConfig
from analysis.model.simulated_airframe import SimulatedAirframe
from analysis.model.state import PHI, PSI, THETA, W_VEL, Z_POS
from analysis.simulation.closed_loop import (
    ClosedLoopLog,
    SimulationConfig,
    run_closed_loop,
    run_noise,
)

ATOL = 1e-9
START_ALTITUDE_M = 10.0
DURATION_S = 3.0
DEG = math.pi / 180.0
HEAVY = replace(ALIV3, gravity_m_s2=11.0)  # a non-default gravity (hover at 1303 us)
NOISE_FREE = SensorConfig(accel_noise_m_s2=0.0, gyro_noise_rad_s=0.0, mag_noise_gauss=0.0,
                          baro_noise_pa=0.0)


def attitude_steps(t: np.ndarray) -> np.ndarray:
    """Hover 10 m up; roll 5 deg at 0.5 s, pitch -4 deg at 1.2 s, yaw 6 deg at 1.8 s."""
    ref = np.zeros((t.size, 12))
    ref[:, Z_POS] = -START_ALTITUDE_M
    ref[:, PHI] = np.where(t >= 0.5, 5 * DEG, 0.0)
    ref[:, THETA] = np.where(t >= 1.2, -4 * DEG, 0.0)
    ref[:, PSI] = np.where(t >= 1.8, 6 * DEG, 0.0)
    return ref


def config_for(sensors: SensorConfig, calibrate: bool) -> SimulationConfig:
    """Offline rates as the live blocks run (control at the IMU rate), explicit priors."""
    return SimulationConfig(
        plant_rate_hz=500.0, control_rate_hz=sensors.imu_rate_hz, sensors=sensors,
        attitude_ekf=SeedEkfConfig(x0=(0.0, 0.0, 0.0),
                                   mag_calibration_samples=50 if calibrate else 0),
        altitude_kf=AltitudeKfConfig(h_ref=0.0, z0=-START_ALTITUDE_M),
    )


def fly_blocks(airframe: Airframe, gains: ControllerGains, time_s: np.ndarray, feedback: str,
               seed: int, config: SimulationConfig) -> ClosedLoopLog:
    """The same flight through the Python blocks (module docstring), logged as the offline
    loop logs it: at each control instant, before the plant moves."""
    sensors = config.sensors
    body = SimulatedAirframe(airframe, sensors, plant_rate_hz=config.plant_rate_hz,
                             start_altitude_m=START_ALTITUDE_M,
                             noise=run_noise(config, time_s.size / sensors.imu_rate_hz, seed))
    field = sensors.field_ned
    estimator = LiveEstimator(LiveEstimatorConfig(
        kind="seed",
        seed=replace(config.attitude_ekf, g=airframe.gravity_m_s2,
                     declination_rad=math.atan2(field[1], field[0])),
        altitude=config.altitude_kf, init_samples=1))
    controller = Controller(gains, airframe)
    reference = attitude_steps(time_s)
    truth = np.empty((time_s.size, 20))
    estimate = np.empty((time_s.size, 12))
    pwm = np.empty((time_s.size, 8))
    for j in range(time_s.size):
        readings = body.readings
        assert readings.time_s == pytest.approx(time_s[j], abs=1e-12)
        estimator.update(readings)
        x = body.truth
        x[0:3] = readings.gyro_rad_s
        if feedback == "estimators":
            x[PHI:PSI + 1] = estimator.attitude
            x[W_VEL] = estimator.altitude[0]
            x[Z_POS] = estimator.altitude[1]
        truth[j], estimate[j] = body.state, x
        pwm[j] = controller.update(x, reference[j])
        body.advance(pwm[j])
    return ClosedLoopLog(time_s, truth, estimate, reference, pwm)


def both(airframe: Airframe, feedback: str, sensors: SensorConfig, calibrate: bool,
         seed: int = 5) -> tuple[ClosedLoopLog, ClosedLoopLog]:
    gains = design_controller(seed_model(airframe), SIMULATION_WEIGHTS)
    config = config_for(sensors, calibrate)
    offline = run_closed_loop(airframe, gains, attitude_steps, DURATION_S, START_ALTITUDE_M,
                              feedback, seed, config)
    return offline, fly_blocks(airframe, gains, offline.time_s, feedback, seed, config)


def assert_same_flight(offline: ClosedLoopLog, blocks: ClosedLoopLog) -> None:
    np.testing.assert_allclose(blocks.truth, offline.truth, rtol=0, atol=ATOL)
    np.testing.assert_allclose(blocks.estimate, offline.estimate, rtol=0, atol=ATOL)
    np.testing.assert_allclose(blocks.pwm_us, offline.pwm_us, rtol=0, atol=ATOL)


@pytest.mark.parametrize(("airframe", "feedback", "sensors", "calibrate"), [
    (ALIV3, "truth", SensorConfig(), False),
    (ALIV3, "estimators", SensorConfig(), False),
    (ALIV3, "estimators", NOISE_FREE, True),
    # the airframe's gravity reaches the offline EKF: with 9.81 there, the tilted steps
    # update it differently and the two part by ~1e-2 rad
    (HEAVY, "estimators", SensorConfig(), False),
], ids=["truth", "estimators", "estimators-noise-free-calibrated", "estimators-g11"])
def test_offline_loop_flies_as_the_blocks(airframe, feedback, sensors, calibrate):
    offline, blocks = both(airframe, feedback, sensors, calibrate)
    assert_same_flight(offline, blocks)
    # not a trivial agreement: the steps are flown, and the estimators really feed back
    last = offline.time_s >= 2.8
    assert np.all(offline.truth[last, PHI] > 2.5 * DEG)
    assert np.all(offline.truth[last, THETA] < -2.0 * DEG)
    error = np.abs(offline.estimate[:, PHI:PSI + 1] - offline.truth[:, PHI:PSI + 1])
    if feedback == "estimators" and sensors is not NOISE_FREE:
        assert error.max() > 1e-3
    elif feedback == "truth":
        assert error.max() == 0.0
        np.testing.assert_array_equal(blocks.truth, offline.truth)  # bit for bit
        np.testing.assert_array_equal(blocks.pwm_us, offline.pwm_us)


def test_the_blocks_differ_when_the_noise_differs():
    """The comparison can fail: another noise seed on one side parts them far beyond ATOL."""
    gains = design_controller(seed_model(ALIV3), SIMULATION_WEIGHTS)
    config = config_for(SensorConfig(), calibrate=False)
    offline = run_closed_loop(ALIV3, gains, attitude_steps, DURATION_S, START_ALTITUDE_M,
                              "estimators", 5, config)
    blocks = fly_blocks(ALIV3, gains, offline.time_s, "estimators", 6, config)
    assert np.abs(blocks.estimate - offline.estimate).max() > 1e3 * ATOL
