"""The offline closed loop: plant, sensors, estimators and controller wired in one fast loop.

One wiring of the blocks, compiled whole so that a scenario runs hundreds of times faster than
real time; ``run_closed_loop`` is the way in. It calls the blocks' own numba functions:
the plant (:mod:`analysis.model.plant`), the sensors step of the simulated airframe
(:func:`~analysis.model.simulated_airframe.read_imu`, ``read_mag``, ``read_baro``), the
estimators' predict and update kernels (:mod:`analysis.estimators`) and the LQR law
(:func:`analysis.control.feedback.lqr_control`). SITL and HIL wire the same functions through
the Python blocks (``SimulatedAirframe``, ``LiveEstimator``, ``Controller``); what is left
written twice is the order of the calls, and ``tests/analysis/test_closed_loop_matches_blocks.py``
proves that this loop and the Python wiring of the blocks give the same trajectory.

Timing: the plant advances in fixed RK4 steps at ``plant_rate_hz``; the controller runs at
``control_rate_hz`` with the PWM held in between; every rate must divide the plant rate.
The IMU is read every IMU period; the magnetometer and the barometer at the first IMU
sample at or after they are due (as the simulated airframe reads them, and as HIL_SENSOR
carries them), so neither may be faster than the IMU. The attitude EKF steps on each IMU
sample with the latest magnetometer sample and the altitude KF on each new barometer
sample, as on the vehicle; the first sample (t = 0) only starts them (the prior is the
configured x0, P0), the updates begin with the next.

Gravity is the airframe's (``Airframe.gravity_m_s2``): the plant's, and the one the attitude
EKF is told (a configured autopilot knows its site's gravity), so ``SeedEkfConfig.g`` is not
used here.

Feedback: the body rates always come from the gyroscope (noisy, as on any autopilot). With
``feedback="truth"`` the other states are the plant's; with ``feedback="estimators"`` the
angles come from the seed's attitude EKF, w and z from the altitude KF, and u, v, x, y stay
known, as the seed assumes in 3.1 ("can't be obtained and will be assumed as known").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from analysis.control.feedback import lqr_control
from analysis.control.lqr import ControllerGains
from analysis.estimators.altitude_kf import (
    AltitudeKfConfig,
    alt_kf_predict,
    alt_kf_update,
    baro_r_to_m2,
    pressure_altitude,
)
from analysis.estimators.seed_ekf import (
    SeedEkfConfig,
    mag_level_alignment,
    seed_ekf_predict,
    seed_ekf_update,
    seed_measurement_into,
)
from analysis.model.actuators import saturate_pwm
from analysis.model.airframe import Airframe
from analysis.model.plant import hover_state, plant_step
from analysis.model.sensors import (
    SensorConfig,
    SensorNoise,
    magnetometer,
    pressure_at_altitude,
)
from analysis.model.simulated_airframe import read_baro, read_imu, read_mag
from analysis.model.state import (
    N_RIGID,
    N_STATE,
    P_GRAVITY,
    P_PWM_MAX,
    P_PWM_MIN,
    PHI,
    W_VEL,
    Z_POS,
)

FEEDBACK_MODES = {"truth": 0, "estimators": 1}


@dataclass(frozen=True)
class SimulationConfig:
    """Rates and estimator settings of an offline closed-loop run."""

    plant_rate_hz: float = 500.0
    control_rate_hz: float = 250.0
    sensors: SensorConfig = field(default_factory=SensorConfig)
    attitude_ekf: SeedEkfConfig = field(default_factory=SeedEkfConfig)
    altitude_kf: AltitudeKfConfig = field(default_factory=AltitudeKfConfig)

    def divider(self, rate_hz: float, name: str) -> int:
        ratio = self.plant_rate_hz / rate_hz
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"{name}: {rate_hz} Hz must divide the plant rate "
                             f"{self.plant_rate_hz} Hz")
        return round(ratio)

    def sensor_dividers(self) -> tuple[int, int, int]:
        """Plant steps per IMU, magnetometer and barometer sample (read at IMU samples, so
        neither of the last two may be faster than the IMU)."""
        s = self.sensors
        div_imu = self.divider(s.imu_rate_hz, "imu_rate_hz")
        div_mag = self.divider(s.mag_rate_hz, "mag_rate_hz")
        div_baro = self.divider(s.baro_rate_hz, "baro_rate_hz")
        for name, div in (("mag_rate_hz", div_mag), ("baro_rate_hz", div_baro)):
            if div < div_imu:
                raise ValueError(f"{name}: must not exceed imu_rate_hz {s.imu_rate_hz} Hz "
                                 "(sensors are read at IMU samples)")
        return div_imu, div_mag, div_baro


def run_noise(config: SimulationConfig, duration_s: float, seed: int) -> SensorNoise:
    """The standard-normal sensor noise a run of ``duration_s`` draws from ``seed`` (row i of
    each sensor is its i-th sample): what :func:`run_closed_loop` uses, and what a wiring of
    the Python blocks replays (``SimulatedAirframe(noise=...)``) to fly the same run."""
    div_imu, div_mag, div_baro = config.sensor_dividers()
    n_steps = round(duration_s * config.plant_rate_hz)
    return SensorNoise.draw(seed, n_steps // div_imu + 1, n_steps // div_mag + 1,
                            n_steps // div_baro + 1)


@dataclass
class ClosedLoopLog:
    """Everything a run produced, sampled at the control rate."""

    time_s: np.ndarray  # (N,)
    truth: np.ndarray  # (N, 20) plant state
    estimate: np.ndarray  # (N, 12) what the controller was fed
    reference: np.ndarray  # (N, 12)
    pwm_us: np.ndarray  # (N, 8) commands, seed input order, after saturation
    #: what the sensors read at each IMU sample (M, 12): accel (specific force) 0:3, gyro 3:6,
    #: the latest magnetometer 6:9 and pressure 9, and whether the magnetometer (10) and the
    #: barometer (11) gave a new sample then (1.0) or not (0.0)
    sensors: np.ndarray = field(default_factory=lambda: np.empty((0, 12)))
    imu_time_s: np.ndarray = field(default_factory=lambda: np.empty(0))


# --- the kernel's inputs, by role -----------------------------------------------------------
# numba takes a NamedTuple as a typed struct: each field keeps its own type (arrays with their
# layout, ints, bools), a field is read at a fixed place in the struct resolved when the kernel
# is compiled (no look-up by name at run time), the arrays in it are the caller's (written in
# place), and a kernel taking one is cached (cache=True) as the estimators' ``Innovations``
# is. Its one cost: typing the structs when the kernel is called, some microseconds once per
# run. One float64 parameter vector would carry the scalars only, and turn the counts and flags
# into floats; a kernel taking a jitclass cannot be cached (numba issue 3588).
class LoopTiming(NamedTuple):
    """The schedule, in plant steps: the plant's step (s), the steps to run, and the steps per
    control update and per IMU, magnetometer and barometer sample."""

    plant_dt: float
    n_steps: int
    div_control: int
    div_imu: int
    div_mag: int
    div_baro: int


class LoopControl(NamedTuple):
    """The LQR law: the reference (N, 12) at the control instants, the attitude, altitude and
    position gains, the trim PWM (8,), what the controller is fed (``FEEDBACK_MODES``'s
    number), whether the position loop is closed, and the PWM the actuators add unknown to the
    controller (8,)."""

    reference: np.ndarray
    k_att: np.ndarray
    k_alt: np.ndarray
    k_pos: np.ndarray
    trim: np.ndarray
    feedback: int
    position_loop: bool
    pwm_offset: np.ndarray


class LoopSensors(NamedTuple):
    """The sensors step's settings: the earth field (NED, gauss), the sea-level pressure (Pa)
    and the site's altitude (m); the noise sigmas [accel, gyro, mag, baro] and the
    standard-normal draws of each sensor (row i: its i-th sample). The IMU's position is the
    airframe's, in the packed parameters."""

    field_ned: np.ndarray
    sea_level_pa: float
    site_altitude_m: float
    sigma: np.ndarray
    noise_accel: np.ndarray
    noise_gyro: np.ndarray
    noise_mag: np.ndarray
    noise_baro: np.ndarray


class LoopEstimators(NamedTuple):
    """The seed's attitude EKF (state, P, diag Q, diag R, the magnetometer calibration, the
    declination) and the altitude KF (state, P, diag Q, R in m^2, the reference altitude of
    the NED origin); the states and P are stepped in place."""

    ekf_x: np.ndarray
    ekf_p: np.ndarray
    ekf_q: np.ndarray
    ekf_r: np.ndarray
    mag_alignment: np.ndarray
    declination: float
    kf_x: np.ndarray
    kf_p: np.ndarray
    kf_q: np.ndarray
    kf_r_m2: float
    baro_h_ref: float


class LoopLog(NamedTuple):
    """What the kernel writes: at each control instant the truth (N, 20), the feedback
    (N, 12) and the PWM (N, 8); at each IMU sample the sensors (M, 12, as
    :attr:`ClosedLoopLog.sensors`)."""

    truth: np.ndarray
    estimate: np.ndarray
    pwm: np.ndarray
    sensors: np.ndarray


@njit(cache=True)
def _closed_loop_kernel(
    state: np.ndarray, params: np.ndarray, timing: LoopTiming, control: LoopControl,
    sensors: LoopSensors, estimators: LoopEstimators, log: LoopLog,
) -> None:
    plant_dt, n_steps = timing.plant_dt, timing.n_steps
    div_control, div_imu = timing.div_control, timing.div_imu
    div_mag, div_baro = timing.div_mag, timing.div_baro
    reference, trim, pwm_offset = control.reference, control.trim, control.pwm_offset
    k_att, k_alt, k_pos = control.k_att, control.k_alt, control.k_pos
    feedback, position_loop = control.feedback, control.position_loop
    field_ned = sensors.field_ned
    sea_level_pa, site_altitude_m = sensors.sea_level_pa, sensors.site_altitude_m
    sigma, noise_accel, noise_gyro = sensors.sigma, sensors.noise_accel, sensors.noise_gyro
    noise_mag, noise_baro = sensors.noise_mag, sensors.noise_baro
    ekf_x, ekf_p, ekf_q, ekf_r = (estimators.ekf_x, estimators.ekf_p, estimators.ekf_q,
                                  estimators.ekf_r)
    mag_alignment, declination = estimators.mag_alignment, estimators.declination
    kf_x, kf_p, kf_q = estimators.kf_x, estimators.kf_p, estimators.kf_q
    kf_r_m2, baro_h_ref = estimators.kf_r_m2, estimators.baro_h_ref
    log_truth, log_estimate, log_pwm, log_sensors = (log.truth, log.estimate, log.pwm,
                                                     log.sensors)
    g = params[P_GRAVITY]
    lo = params[P_PWM_MIN:P_PWM_MIN + 8]
    hi = params[P_PWM_MAX:P_PWM_MAX + 8]
    pwm = saturate_pwm(trim, params)
    deriv = np.empty(N_STATE)
    wrench = np.empty(6)
    accel = np.zeros(3)
    gyro = np.zeros(3)
    last_gyro = np.zeros(3)
    mag = np.zeros(3)
    pressure = 0.0
    y = np.empty(8)
    i_imu = 0
    i_mag = 0
    i_baro = 0
    next_mag = 0  # plant step at which the next magnetometer sample is due
    next_baro = 0
    last_baro = 0
    imu_dt = plant_dt * div_imu
    for k in range(n_steps):
        if k % div_imu == 0:
            # --- sensors: the simulated airframe's sensors step, on its schedule ---------
            read_imu(state, params, False, sigma[0], sigma[1], noise_accel[i_imu],
                     noise_gyro[i_imu], accel, gyro, deriv, wrench)
            i_imu += 1
            new_mag = k >= next_mag
            if new_mag:
                read_mag(state, field_ned, sigma[2], noise_mag[i_mag], mag)
                i_mag += 1
                next_mag += div_mag
            new_baro = k >= next_baro
            if new_baro:
                pressure = read_baro(state, sea_level_pa, site_altitude_m, sigma[3],
                                     noise_baro[i_baro])
                i_baro += 1
                next_baro += div_baro
            # what was read, for the estimators run open loop afterwards (est-* scenarios)
            row = log_sensors[i_imu - 1]
            row[0:3] = accel
            row[3:6] = gyro
            row[6:9] = mag
            row[9] = pressure
            row[10] = 1.0 if new_mag else 0.0
            row[11] = 1.0 if new_baro else 0.0
            # --- estimators, as the live estimator steps them ------------------------
            # (the first sample only starts them; predict with the previous gyro, (29))
            if feedback == 1 and k > 0:
                seed_ekf_predict(ekf_x, ekf_p, last_gyro, imu_dt, ekf_q)
                seed_measurement_into(y, accel, gyro, mag, mag_alignment, declination, g)
                seed_ekf_update(ekf_x, ekf_p, y, ekf_r, g)
                if new_baro:
                    alt_kf_predict(kf_x, kf_p, (k - last_baro) * plant_dt, kf_q)
                    z_meas = -(pressure_altitude(pressure, sea_level_pa) - baro_h_ref)
                    alt_kf_update(kf_x, kf_p, z_meas, kf_r_m2)
                    last_baro = k
            last_gyro[:] = gyro
        # --- controller -----------------------------------------------------------------
        if k % div_control == 0:
            j = k // div_control
            x_fb = state[:N_RIGID].copy()
            x_fb[0:3] = gyro
            if feedback == 1:
                x_fb[PHI:PHI + 3] = ekf_x
                x_fb[W_VEL] = kf_x[0]
                x_fb[Z_POS] = kf_x[1]
            pwm = lqr_control(x_fb, reference[j], k_att, k_alt, k_pos, trim, lo, hi,
                              position_loop)
            log_truth[j] = state
            log_estimate[j] = x_fb
            log_pwm[j] = pwm
        # a fault the controller does not know of (trim-fault): the actuators see pwm + offset
        plant_step(state, pwm + pwm_offset, params, plant_dt, 1)


def run_closed_loop(
    airframe: Airframe,
    gains: ControllerGains,
    reference: Callable[[np.ndarray], np.ndarray],
    duration_s: float,
    start_altitude_m: float = 10.0,
    feedback: str = "truth",
    seed: int = 0,
    config: SimulationConfig | None = None,
    position_loop: bool = True,
    pwm_offset_us: np.ndarray | None = None,
) -> ClosedLoopLog:
    """Fly ``duration_s`` seconds from hover at ``start_altitude_m`` following ``reference``.

    ``reference(t)`` gives the 12-state reference (N x 12) at the control instants ``t``.
    ``position_loop=False`` leaves x and y uncontrolled (to show what the position loop does).
    ``pwm_offset_us`` (8,): what the actuators add to every command, unknown to the
    controller (a servo whose trim point is off, seed 4.2); the log keeps the commands.
    """
    config = config or SimulationConfig()
    if feedback not in FEEDBACK_MODES:
        raise ValueError(f"feedback: one of {', '.join(FEEDBACK_MODES)}, got {feedback!r}")
    sensors = config.sensors
    div_control = config.divider(config.control_rate_hz, "control_rate_hz")
    div_imu, div_mag, div_baro = config.sensor_dividers()
    plant_dt = 1.0 / config.plant_rate_hz
    n_steps = round(duration_s * config.plant_rate_hz)
    n_log = (n_steps + div_control - 1) // div_control
    time_s = np.arange(n_log) * div_control * plant_dt
    ref = np.ascontiguousarray(reference(time_s), dtype=float)

    noise = run_noise(config, duration_s, seed)
    sigma = np.array([sensors.accel_noise_m_s2, sensors.gyro_noise_rad_s,
                      sensors.mag_noise_gauss, sensors.baro_noise_pa])
    state = hover_state(airframe, start_altitude_m)

    ekf = config.attitude_ekf
    ekf_x = np.zeros(3) if ekf.x0 is None else np.array(ekf.x0, dtype=float)
    ekf_p = np.diag(np.array(ekf.p0, dtype=float))
    # the seed's magnetometer calibration (2.5.3), done level at the start (noise-free here)
    mag_alignment = (mag_level_alignment(magnetometer(state, sensors.field_ned))
                     if ekf.mag_calibration_samples > 0 else np.eye(3))
    # the EKF knows the site's declination (the field's), as a configured autopilot does
    declination = float(np.arctan2(sensors.field_ned[1], sensors.field_ned[0]))
    kf = config.altitude_kf
    h_ref = sensors.site_altitude_m if kf.h_ref is None else kf.h_ref
    p_start = pressure_at_altitude(sensors.site_altitude_m + start_altitude_m,
                                   sensors.sea_level_pressure_pa)
    z_start = -(pressure_altitude(p_start, sensors.sea_level_pressure_pa) - h_ref)
    kf_x = np.array([0.0, z_start if kf.z0 is None else kf.z0])  # x0 = [0, z0] (35)
    kf_p = np.diag(np.array(kf.p0, dtype=float))
    r_m2 = baro_r_to_m2(kf.r_pa2, h_ref, sensors.sea_level_pressure_pa)

    log_truth = np.empty((n_log, N_STATE))
    log_estimate = np.empty((n_log, N_RIGID))
    log_pwm = np.empty((n_log, 8))
    n_imu = (n_steps + div_imu - 1) // div_imu
    log_sensors = np.empty((n_imu, 12))
    timing = LoopTiming(plant_dt, n_steps, div_control, div_imu, div_mag, div_baro)
    control = LoopControl(
        ref, np.ascontiguousarray(gains.attitude.K), np.ascontiguousarray(gains.altitude.K),
        np.ascontiguousarray(gains.position.K), np.asarray(gains.trim_pwm_us, dtype=float),
        FEEDBACK_MODES[feedback], bool(position_loop),
        np.zeros(8) if pwm_offset_us is None else np.asarray(pwm_offset_us, dtype=float))
    sensor_inputs = LoopSensors(
        sensors.field_ned, float(sensors.sea_level_pressure_pa),
        float(sensors.site_altitude_m), sigma, noise.accel, noise.gyro, noise.mag, noise.baro)
    estimators = LoopEstimators(
        ekf_x, ekf_p, np.array(ekf.q, dtype=float), np.array(ekf.r, dtype=float),
        mag_alignment, declination, kf_x, kf_p, np.array(kf.q, dtype=float), float(r_m2),
        float(h_ref))
    _closed_loop_kernel(state, airframe.as_array(), timing, control, sensor_inputs,
                        estimators, LoopLog(log_truth, log_estimate, log_pwm, log_sensors))
    return ClosedLoopLog(time_s, log_truth, log_estimate, ref, log_pwm, log_sensors,
                         np.arange(n_imu) * div_imu * plant_dt)
