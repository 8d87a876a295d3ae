"""The simulated sensors' noise beside what the seed's R implies, and a choice between them.

The seed tunes its EKF's R (32b) and its altitude KF's R (35b) for sensors far noisier than
aliv's defaults (:class:`analysis.model.sensors.SensorConfig`, MEMS datasheet orders of
magnitude): its R, read as the measurement's variance, is

* accelerometer (rows a_x, a_y of (30)): 0.093 and 0.088 (m/s^2)^2, 0.30 m/s^2 (aliv: 0.1);
* the magnetometer's angles (phi_mag, theta_mag): 0.054 rad^2, 13 deg, which on the site's
  field ``|N_I|`` is ``sqrt(0.054) |N_I|`` gauss per axis (aliv: 0.002 G, 0.26 deg);
* the barometer (35b): 400 Pa^2, 20 Pa (aliv: 2 Pa).

The gyro rows of (30) are zero rows of C (31): their R says nothing about the gyro, so the gyro
keeps its default. ``--sensor-noise seed`` (:data:`SENSOR_NOISE`) simulates what R implies, so
that figs 8-9's filters see the noise they were tuned for.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from analysis.estimators.altitude_kf import R_ALT_PA2
from analysis.estimators.seed_ekf import R_SEED
from analysis.model.sensors import SensorConfig

#: ``--sensor-noise`` choices: aliv's defaults, or what the seed's R implies.
SENSOR_NOISE = ("default", "seed")


def seed_sensor_noise(base: SensorConfig | None = None) -> SensorConfig:
    """``base`` (default: the defaults) with the accelerometer's, the magnetometer's and the
    barometer's noise the seed's R implies (module doc)."""
    base = base or SensorConfig()
    field = float(np.linalg.norm(base.field_ned))
    return replace(base,
                   accel_noise_m_s2=math.sqrt(0.5 * (R_SEED[0] + R_SEED[1])),
                   mag_noise_gauss=math.sqrt(0.5 * (R_SEED[5] + R_SEED[6])) * field,
                   baro_noise_pa=math.sqrt(R_ALT_PA2))


def sensors_for(name: str, base: SensorConfig | None = None) -> SensorConfig:
    """The sensors of a ``--sensor-noise`` choice."""
    if name not in SENSOR_NOISE:
        raise ValueError(f"sensor noise {name!r}: one of {', '.join(SENSOR_NOISE)}")
    base = base or SensorConfig()
    return seed_sensor_noise(base) if name == "seed" else base


def noise_beside_r(sensors: SensorConfig) -> dict[str, dict[str, float]]:
    """Each sensor's simulated noise (1 sigma) beside the one the seed's R implies."""
    field = float(np.linalg.norm(sensors.field_ned))
    seed = seed_sensor_noise(sensors)
    return {
        "accel_m_s2": {"simulated": sensors.accel_noise_m_s2, "seed_r": seed.accel_noise_m_s2},
        "mag_angle_deg": {"simulated": math.degrees(sensors.mag_noise_gauss / field),
                          "seed_r": math.degrees(seed.mag_noise_gauss / field)},
        "baro_pa": {"simulated": sensors.baro_noise_pa, "seed_r": seed.baro_noise_pa},
    }
