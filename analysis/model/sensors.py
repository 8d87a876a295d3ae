"""Sensor models (17)-(20) with seeded Gaussian noise.

Conventions (PX4's, so the simulated vehicle's telemetry reads like a Pixhawk's):
- Accelerometer: specific force at the IMU in body FRD, m/s^2; level at rest it reads
  (0, 0, -g). The seed's (17) writes the gravity part as +S^T g, which is the negated
  specific force of a vehicle at rest; the seed EKF negates it back (analysis.estimators).
  In flight the accelerometer also sees what the rotors do (F/m), including the horizontal
  force of tilted rotors: that is the corruption the seed uses the magnetometer against (3.2.1).
  F is every non-gravitational force, the drag's too (PX4's EKF2 reads the wind from it).
  r is the airframe's IMU position (``Airframe.imu_position_*_m``, packed in the parameters).
      f = F/m + Omega' x r + Omega x (Omega x r) + mu_a                 (17)
- Gyroscope: Omega + mu_g (18), rad/s.
- Magnetometer: S^T N_I + mu_m (19), gauss, with N_I inclined as at a real site.
- Barometer: p = p0 (1 - h/44330)^5.255 + mu_b (20), Pa, h = site altitude - z.

The noise levels are our assumptions (MEMS datasheet orders of magnitude plus some vibration);
the seed does not give them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from analysis.model.frames import body_to_ned
from analysis.model.state import P_IMU_POS, P_MASS, PHI, PSI, THETA, Z_POS

#: The standard atmosphere of (20): p = p0 (1 - h / BARO_SCALE_M)^BARO_EXPONENT (the
#: barometer here, its inverse in analysis.estimators.altitude_kf)
BARO_EXPONENT = 5.255
BARO_SCALE_M = 44330.0


def earth_field_ned(total_gauss: float, inclination_deg: float,
                    declination_deg: float) -> tuple[float, float, float]:
    """Earth magnetic field in NED from its total intensity, inclination (dip) and declination."""
    inc, dec = math.radians(inclination_deg), math.radians(declination_deg)
    horizontal = total_gauss * math.cos(inc)
    return (horizontal * math.cos(dec), horizontal * math.sin(dec), total_gauss * math.sin(inc))


#: Lisbon (where ALIV was built): the World Magnetic Model WMM-2025 at the simulator's home
#: (38.7369 N, 9.1395 W, 100 m; groundstation.hil.messages) for 2026.0, rounded:
#: 0.4403 G, dip 52.66 deg, declination -1.01 deg. It is what PX4 (and ``aliv estimate``)
#: looks up from the GNSS position, so a recording's heading and the simulated field agree
#: (tests/analysis/test_full_ekf_wmm.py checks it against pygeomag).
LISBON_FIELD_NED_GAUSS = earth_field_ned(0.4403, 52.66, -1.01)


#: The simulated GNSS receiver's 1-sigma noise per axis, which its GPS_RAW_INT reports as
#: h_acc, v_acc and vel_acc (a u-blox M8/M9 class receiver in the open sky).
GNSS_H_ACC_M = 0.5
GNSS_V_ACC_M = 0.8
GNSS_VEL_ACC_M_S = 0.1


@dataclass(frozen=True)
class SensorConfig:
    """Rates, noise and site of the simulated sensors."""

    imu_rate_hz: float = 250.0
    mag_rate_hz: float = 100.0
    baro_rate_hz: float = 50.0
    accel_noise_m_s2: float = 0.1
    gyro_noise_rad_s: float = 0.005
    mag_noise_gauss: float = 0.002
    baro_noise_pa: float = 2.0
    #: Earth field N_I in NED, gauss (inclined by default, as at any real site).
    earth_field_ned_gauss: tuple[float, float, float] = LISBON_FIELD_NED_GAUSS
    sea_level_pressure_pa: float = 101325.0
    #: Altitude of the NED origin above sea level, m.
    site_altitude_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("imu_rate_hz", "mag_rate_hz", "baro_rate_hz", "sea_level_pressure_pa"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be positive, got {getattr(self, name)!r}")
        for name in ("accel_noise_m_s2", "gyro_noise_rad_s", "mag_noise_gauss", "baro_noise_pa"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: must not be negative, got {getattr(self, name)!r}")

    @property
    def field_ned(self) -> np.ndarray:
        return np.array(self.earth_field_ned_gauss, dtype=float)

    @property
    def baro_noise_m(self) -> float:
        """The barometer's noise as a height (m): its Pa over dp/dh of (20) at the site."""
        h = self.site_altitude_m
        dp_dh = (self.sea_level_pressure_pa * BARO_EXPONENT / BARO_SCALE_M
                 * (1.0 - h / BARO_SCALE_M) ** (BARO_EXPONENT - 1.0))
        return self.baro_noise_pa / dp_dh


@njit(cache=True)
def accelerometer(state: np.ndarray, omega_dot: np.ndarray, force: np.ndarray,
                  params: np.ndarray) -> np.ndarray:
    """Noise-free specific force at the IMU (17), body FRD, m/s^2: ``force`` (the
    non-gravitational force, N) over the mass, and the IMU's motion about the centre of
    gravity at r (the airframe's IMU position)."""
    omega = state[0:3]
    r = params[P_IMU_POS:P_IMU_POS + 3]
    return force / params[P_MASS] + np.cross(omega_dot, r) + np.cross(omega, np.cross(omega, r))


@njit(cache=True)
def magnetometer(state: np.ndarray, field_ned: np.ndarray) -> np.ndarray:
    """Noise-free body-frame field S^T N_I (19)."""
    s = body_to_ned(state[PHI], state[THETA], state[PSI])
    return s.T @ field_ned


@njit(cache=True)
def pressure_at_altitude(altitude_m: float, sea_level_pa: float) -> float:
    """International standard atmosphere, as (20): p0 (1 - h/44330)^5.255."""
    return sea_level_pa * (1.0 - altitude_m / BARO_SCALE_M) ** BARO_EXPONENT


@njit(cache=True)
def barometer(state: np.ndarray, sea_level_pa: float, site_altitude_m: float) -> float:
    """Noise-free static pressure (20) at the vehicle, Pa."""
    return pressure_at_altitude(site_altitude_m - state[Z_POS], sea_level_pa)


@dataclass
class SensorNoise:
    """Pre-drawn standard-normal noise for a whole run, from one seed (deterministic)."""

    accel: np.ndarray
    gyro: np.ndarray
    mag: np.ndarray
    baro: np.ndarray

    @classmethod
    def draw(cls, seed: int, imu_samples: int, mag_samples: int,
             baro_samples: int) -> SensorNoise:
        rng = np.random.default_rng(seed)
        return cls(
            accel=rng.standard_normal((imu_samples, 3)),
            gyro=rng.standard_normal((imu_samples, 3)),
            mag=rng.standard_normal((mag_samples, 3)),
            baro=rng.standard_normal(baro_samples),
        )
