"""The physical side of a simulated vehicle, stepped in real time: plant, sensors, ground.

:class:`SimulatedAirframe` is the plant block of :mod:`analysis.model.plant` with the sensor models
of :mod:`analysis.model.sensors` and a ground to stand on. It advances one IMU period per call and
returns the sensor readings due at its end, with PX4's HIL_SENSOR ``fields_updated`` bits
saying which are new. The simulated PX4 (SITL) and the HIL bridge both step it; the offline
closed loop (:mod:`analysis.simulation.closed_loop`) wires the same kernels in one compiled loop.

Ground: the NED origin is on the ground (z = 0, altitude = -z). Touching it while moving down
stops the vehicle level; the ground pushes back whatever the rotors do not carry, so the
accelerometer reads (0, 0, -g) at rest with the motors off, as a real one does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from analysis.model.actuators import saturate_pwm
from analysis.model.airframe import ALIV3, Airframe
from analysis.model.frames import body_to_ned
from analysis.model.plant import hover_state, plant_derivative, plant_step
from analysis.model.sensors import SensorConfig, accelerometer, barometer, magnetometer
from analysis.model.state import MOTOR0, N_STATE, PHI, PSI, THETA, U_VEL, Z_POS

# HIL_SENSOR fields_updated bits (MAVLink common)
ACCEL_UPDATED = 0b111
GYRO_UPDATED = 0b111 << 3
MAG_UPDATED = 0b111 << 6
PRESSURE_UPDATED = (1 << 9) | (1 << 11)  # abs_pressure and pressure_alt
TEMPERATURE_UPDATED = 1 << 12
IMU_UPDATED = ACCEL_UPDATED | GYRO_UPDATED | TEMPERATURE_UPDATED

STANDARD_TEMPERATURE_C = 15.0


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
    readings and trajectory.
    """

    airframe: Airframe = ALIV3
    sensors: SensorConfig = field(default_factory=SensorConfig)
    seed: int = 0
    plant_rate_hz: float = 500.0
    start_altitude_m: float = 0.0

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
        self._lever = self.sensors.lever_arm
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
        deriv, wrench = np.empty(N_STATE), np.empty(6)
        pwm = saturate_pwm(self.pwm_us, self.params)
        plant_derivative(self.state, pwm, self.params, deriv, wrench)
        f = accelerometer(self.state, deriv[0:3], wrench[0:3], self.params, self._lever)
        if self.on_ground:
            g = self.airframe.gravity_m_s2
            f[0] = f[1] = 0.0  # friction holds it
            f[2] = min(f[2], -g)  # the ground carries what the rotors do not
        return f

    def _sample(self, initial: bool = False) -> SensorReadings:
        cfg = self.sensors
        rng = self.rng
        t = self.time_s
        updated = IMU_UPDATED
        accel = self.specific_force() + cfg.accel_noise_m_s2 * rng.standard_normal(3)
        gyro = self.state[0:3] + cfg.gyro_noise_rad_s * rng.standard_normal(3)
        prev = None if initial else self.readings
        if initial or t + 1e-9 >= self._next_mag_s:
            mag = magnetometer(self.state, self._field) + cfg.mag_noise_gauss * (
                rng.standard_normal(3))
            self._next_mag_s += 1.0 / cfg.mag_rate_hz
            updated |= MAG_UPDATED
        else:
            mag = prev.mag_gauss
        if initial or t + 1e-9 >= self._next_baro_s:
            pressure = barometer(self.state, cfg.sea_level_pressure_pa, cfg.site_altitude_m)
            pressure += cfg.baro_noise_pa * rng.standard_normal()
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
