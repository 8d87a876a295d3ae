"""The physical side of a simulated vehicle, stepped in real time: plant, sensors, ground.

:class:`SimulatedAirframe` is the plant block of :mod:`analysis.model.plant` with the sensor models
of :mod:`analysis.model.sensors` and a ground to stand on. It advances one IMU period per call and
returns the sensor readings due at its end, with PX4's HIL_SENSOR ``fields_updated`` bits
saying which are new. The simulated PX4 (SITL) and the HIL bridge both step it.

The sensors step is written once, as the numba functions :func:`read_imu`, :func:`read_mag`
and :func:`read_baro`: this block calls them from Python, and the offline closed loop
(:mod:`analysis.simulation.closed_loop`) calls the same functions inside its compiled loop,
on the same schedule (the IMU every period; the magnetometer and the barometer at the first
IMU sample at or after they are due, as HIL_SENSOR carries them). Given the offline loop's
pre-drawn noise (``noise=``), this block reproduces its readings sample for sample
(``tests/analysis/test_closed_loop_matches_blocks.py``).

Ground: the NED origin is on the ground (z = 0, altitude = -z). Touching it while moving down
stops the vehicle level; the ground pushes back whatever the rotors do not carry, so the
accelerometer reads (0, 0, -g) at rest with the motors off, as a real one does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from analysis.model.airframe import ALIV3, Airframe
from analysis.model.frames import body_to_ned
from analysis.model.plant import hover_state, plant_step, plant_wrench
from analysis.model.rigid_body import rigid_body_derivative
from analysis.model.sensors import (
    SensorConfig,
    SensorNoise,
    accelerometer,
    barometer,
    magnetometer,
)
from analysis.model.state import MOTOR0, N_STATE, P_GRAVITY, PHI, PSI, THETA, U_VEL, Z_POS

# HIL_SENSOR fields_updated bits (MAVLink common)
ACCEL_UPDATED = 0b111
GYRO_UPDATED = 0b111 << 3
MAG_UPDATED = 0b111 << 6
PRESSURE_UPDATED = (1 << 9) | (1 << 11)  # abs_pressure and pressure_alt
TEMPERATURE_UPDATED = 1 << 12
IMU_UPDATED = ACCEL_UPDATED | GYRO_UPDATED | TEMPERATURE_UPDATED

STANDARD_TEMPERATURE_C = 15.0


# --- the sensors step, shared with the offline closed loop ---------------------------------
@njit(cache=True)
def specific_force_reading(state: np.ndarray, params: np.ndarray, on_ground: bool,
                           deriv: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """Noise-free accelerometer reading (17) at the plant state, at the airframe's IMU
    position; standing on the ground, friction holds it and the ground carries what the
    rotors do not, so it reads (0, 0, -g) at rest. ``deriv`` (N_STATE,) and ``wrench`` (6,)
    are workspaces.

    The PWM command does not enter: the rotors push with their lagged state, so only the
    plant's wrench (rotors and drag) and the rigid body's derivative are needed (not the
    actuators')."""
    plant_wrench(state, params, wrench)
    rigid_body_derivative(state, wrench, params, deriv)
    f = accelerometer(state, deriv[0:3], wrench[0:3], params)
    if on_ground:
        f[0] = 0.0
        f[1] = 0.0
        f[2] = min(f[2], -params[P_GRAVITY])
    return f


@njit(cache=True)
def read_imu(state: np.ndarray, params: np.ndarray, on_ground: bool, sigma_accel: float,
             sigma_gyro: float, accel_noise: np.ndarray, gyro_noise: np.ndarray,
             accel: np.ndarray, gyro: np.ndarray, deriv: np.ndarray, wrench: np.ndarray) -> None:
    """Write one accelerometer (17) and gyroscope (18) sample into ``accel`` and ``gyro``;
    ``accel_noise`` and ``gyro_noise`` are standard-normal draws (3,) scaled by the sigmas."""
    f = specific_force_reading(state, params, on_ground, deriv, wrench)
    for a in range(3):
        accel[a] = f[a] + sigma_accel * accel_noise[a]
        gyro[a] = state[a] + sigma_gyro * gyro_noise[a]


@njit(cache=True)
def read_mag(state: np.ndarray, field_ned: np.ndarray, sigma: float, noise: np.ndarray,
             mag: np.ndarray) -> None:
    """Write one magnetometer sample (19) into ``mag``; ``noise`` standard normal (3,)."""
    m = magnetometer(state, field_ned)
    for a in range(3):
        mag[a] = m[a] + sigma * noise[a]


@njit(cache=True)
def read_baro(state: np.ndarray, sea_level_pa: float, site_altitude_m: float, sigma: float,
              noise: float) -> float:
    """One barometer sample (20), Pa; ``noise`` standard normal."""
    return barometer(state, sea_level_pa, site_altitude_m) + sigma * noise


@dataclass
class SensorReadings:
    """The latest value of every sensor; ``updated`` says which are new this period."""

    time_s: float
    accel_m_s2: np.ndarray  # specific force, body FRD
    gyro_rad_s: np.ndarray
    mag_gauss: np.ndarray
    pressure_pa: float
    temperature_c: float = STANDARD_TEMPERATURE_C
    updated: int = 0

    @property
    def has_mag(self) -> bool:
        return bool(self.updated & MAG_UPDATED)

    @property
    def has_baro(self) -> bool:
        return bool(self.updated & PRESSURE_UPDATED)


@dataclass
class SimulatedAirframe:
    """Plant, sensors and ground, advanced one IMU period at a time.

    ``seed`` fixes the sensor noise: the same seed and the same PWM sequence give the same
    readings and trajectory. ``noise``, if given, replaces the seeded draws by pre-drawn ones
    (sample i of each sensor takes row i, as the offline closed loop reads them), so the
    block can replay the noise of an offline run; it raises IndexError when they run out.
    """

    airframe: Airframe = ALIV3
    sensors: SensorConfig = field(default_factory=SensorConfig)
    seed: int = 0
    plant_rate_hz: float = 500.0
    start_altitude_m: float = 0.0
    noise: SensorNoise | None = None

    def __post_init__(self) -> None:
        ratio = self.plant_rate_hz / self.sensors.imu_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise ValueError(f"imu_rate_hz {self.sensors.imu_rate_hz} must divide "
                             f"plant_rate_hz {self.plant_rate_hz}")
        self.substeps = round(ratio)
        self.imu_period_s = 1.0 / self.sensors.imu_rate_hz
        self.params = self.airframe.as_array()
        self.rng = np.random.default_rng(self.seed)
        self.state = hover_state(self.airframe, self.start_altitude_m)
        if self.start_altitude_m <= 0.0:
            self.state[MOTOR0:MOTOR0 + 4] = 0.0  # on the ground, motors stopped
        self.time_s = 0.0
        self.pwm_us = np.zeros(8)
        self.pwm_us[4:] = self.airframe.servo_centre_us
        self.on_ground = self.start_altitude_m <= 0.0
        self._next_mag_s = 0.0
        self._next_baro_s = 0.0
        self._field = self.sensors.field_ned
        self._deriv, self._wrench = np.empty(N_STATE), np.empty(6)
        self._samples = [0, 0, 0]  # IMU, magnetometer, barometer samples taken
        self.readings = self._sample(initial=True)

    # --- stepping ----------------------------------------------------------------------
    def advance(self, pwm_us: np.ndarray) -> SensorReadings:
        """Hold ``pwm_us`` (seed input order) for one IMU period; return the readings."""
        self.pwm_us = np.asarray(pwm_us, dtype=float).copy()
        dt = 1.0 / self.plant_rate_hz
        for _ in range(self.substeps):
            plant_step(self.state, self.pwm_us, self.params, dt, 1)
            self._ground_contact()
        self.time_s += self.imu_period_s
        self.readings = self._sample()
        return self.readings

    def _ground_contact(self) -> None:
        s = body_to_ned(self.state[PHI], self.state[THETA], self.state[PSI])
        down_speed = (s @ self.state[U_VEL:U_VEL + 3])[2]
        if self.state[Z_POS] >= 0.0 and down_speed >= 0.0:
            self.state[Z_POS] = 0.0
            self.state[0:6] = 0.0  # stopped: no rates, no velocity
            self.state[PHI] = self.state[THETA] = 0.0  # standing level on its legs
            self.on_ground = True
        elif self.state[Z_POS] < -0.02:
            self.on_ground = False

    # --- sensors -----------------------------------------------------------------------
    def specific_force(self) -> np.ndarray:
        """Noise-free accelerometer reading (17), with the ground's push when standing."""
        return specific_force_reading(self.state, self.params, self.on_ground, self._deriv,
                                      self._wrench)

    def _draw(self, sensor: int, size: int) -> np.ndarray:
        """Standard-normal noise for the next sample of ``sensor`` (0 IMU accelerometer and
        gyroscope, 1 magnetometer, 2 barometer): seeded draws, or the pre-drawn rows."""
        if self.noise is None:
            return self.rng.standard_normal(size)
        i = self._samples[sensor]
        if sensor == 0:
            return np.concatenate((self.noise.accel[i], self.noise.gyro[i]))
        return self.noise.mag[i] if sensor == 1 else self.noise.baro[i:i + 1]

    def _sample(self, initial: bool = False) -> SensorReadings:
        cfg = self.sensors
        t = self.time_s
        updated = IMU_UPDATED
        # the seeded draws keep their order (accelerometer, gyroscope, magnetometer,
        # barometer), so that a seed gives the flight it always gave
        imu_noise = self._draw(0, 6)
        accel, gyro = np.empty(3), np.empty(3)
        read_imu(self.state, self.params, self.on_ground, cfg.accel_noise_m_s2,
                 cfg.gyro_noise_rad_s, imu_noise[:3], imu_noise[3:], accel, gyro, self._deriv,
                 self._wrench)
        self._samples[0] += 1
        prev = None if initial else self.readings
        if initial or t + 1e-9 >= self._next_mag_s:
            mag = np.empty(3)
            read_mag(self.state, self._field, cfg.mag_noise_gauss, self._draw(1, 3), mag)
            self._samples[1] += 1
            self._next_mag_s += 1.0 / cfg.mag_rate_hz
            updated |= MAG_UPDATED
        else:
            mag = prev.mag_gauss
        if initial or t + 1e-9 >= self._next_baro_s:
            pressure = read_baro(self.state, cfg.sea_level_pressure_pa, cfg.site_altitude_m,
                                 cfg.baro_noise_pa, float(self._draw(2, 1)[0]))
            self._samples[2] += 1
            self._next_baro_s += 1.0 / cfg.baro_rate_hz
            updated |= PRESSURE_UPDATED
        else:
            pressure = prev.pressure_pa
        return SensorReadings(t, accel, gyro, mag, float(pressure), STANDARD_TEMPERATURE_C,
                              updated)

    # --- truth -------------------------------------------------------------------------
    @property
    def truth(self) -> np.ndarray:
        """The 12 rigid-body states (seed order), the ground truth."""
        return self.state[:12].copy()

    @property
    def ned_velocity(self) -> np.ndarray:
        s = body_to_ned(self.state[PHI], self.state[THETA], self.state[PSI])
        return s @ self.state[U_VEL:U_VEL + 3]
