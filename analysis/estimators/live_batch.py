"""The live estimators stepped over a batch of IMU samples: one kernel call per batch.

The ground station receives about 250 IMU samples a second per vehicle and steps two live
estimators on each (:mod:`groundstation.ground_estimate`). One sample at a time
(:meth:`.live.LiveEstimator.update`) the filters' arithmetic is under a microsecond, but the
Python around each small kernel call (one call per predict and per update, the arrays and
:class:`SensorReadings` made for it) is tens of microseconds. So the station stages the
samples into one array (one row per sample, :data:`STAGED_COLUMNS` wide) and steps a batch of
them with one call of the kernels below, one per kind of estimator, which write each sample's
estimate into a row of ``out`` (:data:`OUT_COLUMNS`).

Per sample the kernels do exactly what :meth:`~.live.LiveEstimator.update` does, with the same
step kernels, in the same order:

* predict over ``dt`` = this sample's time minus the previous one's, with the previous gyro,
  when ``dt > 0``: the seed's (29), or the full model's (16);
* the attitude update: the seed's measurement (30) from the accelerometer, gyro and latest
  magnetometer, fused with C_k of (31) and R of (32b); or the full model's accelerometer (17)
  (aided with the staged linear acceleration when there is one) and magnetometer (19) when
  the reading is new;
* the altitude KF on a new barometer reading: predict (33) over the time since the last one,
  update (34) with z of (20);
* the estimate: roll, pitch, yaw (wrapped into [-pi, pi)), z and z_dot.

The state (x, P, the altitude KF's, the previous gyro) stays in the estimator's arrays between
batches, updated in place; the two times the next step needs (the previous sample's and the
last barometer reading's) are returned.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from analysis.model.frames import wrap_angle
from analysis.model.simulated_airframe import MAG_UPDATED, PRESSURE_UPDATED, SensorReadings

from .altitude_kf import alt_kf_predict, alt_kf_update, pressure_altitude
from .full_ekf import full_ekf_predict
from .full_ekf_updates import (
    full_ekf_update_accel,
    full_ekf_update_accel_aided,
    full_ekf_update_mag,
)
from .seed_ekf import seed_ekf_predict, seed_ekf_update, seed_measurement_into

# --- a staged sample: one row of floats ------------------------------------------------------
#: the vehicle's time (s), the filters' time stamp
T = 0
#: specific force (m/s^2, body FRD), body rates (rad/s), the latest magnetometer reading (any
#: unit), each 3 columns from here
ACCEL, GYRO, MAG = 1, 4, 7
#: the latest barometer reading (Pa), the temperature (deg C)
PRESSURE, TEMPERATURE = 10, 11
#: SensorReadings.updated: which readings are new (MAG_UPDATED, PRESSURE_UPDATED bits)
UPDATED = 12
#: 1.0 when the linear acceleration (NED m/s^2, 3 columns at A_LIN) is known, else 0.0
AIDED, A_LIN = 13, 14
#: the ground's time of the sample (s): the rows' ``t``; the kernels do not read it
T_GROUND = 17
STAGED_COLUMNS = 18

# --- a sample's estimate: one row of out -----------------------------------------------------
#: [phi, theta, psi (wrapped)] rad, z (m, NED down, relative to the start), z_dot (m/s)
ROLL, PITCH, YAW, Z, Z_DOT = 0, 1, 2, 3, 4
OUT_COLUMNS = 5


def staged_readings(s: np.ndarray) -> SensorReadings:
    """One staged sample as the per-sample API takes it (copies: the row is reused)."""
    return SensorReadings(float(s[T]), s[ACCEL:ACCEL + 3].copy(), s[GYRO:GYRO + 3].copy(),
                          s[MAG:MAG + 3].copy(), float(s[PRESSURE]), float(s[TEMPERATURE]),
                          int(s[UPDATED]))


def staged_linear_accel(s: np.ndarray) -> np.ndarray | None:
    """The staged sample's linear acceleration (NED m/s^2), or None when it is not known."""
    return s[A_LIN:A_LIN + 3].copy() if s[AIDED] else None


@njit(cache=True)
def _altitude_step(kf_x: np.ndarray, kf_P: np.ndarray, s: np.ndarray, last_baro_t: float,
                   q_alt: np.ndarray, r_alt: float, h_ref: float, p_sea: float) -> float:
    """The altitude KF on sample s, when its barometer reading is new: predict (33) over the
    time since the last reading, update (34) with z = -(h - h_ref), h of (20). Returns the
    time of the last reading."""
    if not int(s[UPDATED]) & PRESSURE_UPDATED:
        return last_baro_t
    t = s[T]
    dt = t - last_baro_t
    if dt > 0.0:
        alt_kf_predict(kf_x, kf_P, dt, q_alt)
    z = -(pressure_altitude(s[PRESSURE], p_sea) - h_ref)
    alt_kf_update(kf_x, kf_P, z, r_alt)
    return t


@njit(cache=True)
def _store(out: np.ndarray, x: np.ndarray, kf_x: np.ndarray) -> None:
    out[ROLL] = x[0]
    out[PITCH] = x[1]
    out[YAW] = wrap_angle(x[2])
    out[Z] = kf_x[1]
    out[Z_DOT] = kf_x[0]


@njit(cache=True)
def seed_live_batch(
    staged: np.ndarray, start: int, stop: int, out: np.ndarray,
    x: np.ndarray, P: np.ndarray, kf_x: np.ndarray, kf_P: np.ndarray, last_gyro: np.ndarray,
    last_t: float, last_baro_t: float, y: np.ndarray, alignment: np.ndarray,
    declination_rad: float, g: float, q_seed: np.ndarray, r_seed: np.ndarray,
    q_alt: np.ndarray, r_alt: float, h_ref: float, p_sea: float,
) -> tuple[float, float]:
    """The seed's EKF (27)-(32) and the altitude KF on staged samples start..stop-1 (module
    docstring), in place; ``y`` (8,) is scratch. Returns (last_t, last_baro_t)."""
    for k in range(start, stop):
        s = staged[k]
        t = s[T]
        dt = t - last_t
        if dt > 0.0:
            seed_ekf_predict(x, P, last_gyro, dt, q_seed)  # (29)
        gyro = s[GYRO:GYRO + 3]
        seed_measurement_into(y, s[ACCEL:ACCEL + 3], gyro, s[MAG:MAG + 3], alignment,
                              declination_rad, g)  # (30), (27)-(28)
        seed_ekf_update(x, P, y, r_seed, g)  # C_k of (31), R of (32b)
        last_baro_t = _altitude_step(kf_x, kf_P, s, last_baro_t, q_alt, r_alt, h_ref, p_sea)
        _store(out[k], x, kf_x)
        last_t = t
        last_gyro[:] = gyro
    return last_t, last_baro_t


@njit(cache=True)
def full_live_batch(
    staged: np.ndarray, start: int, stop: int, out: np.ndarray,
    x: np.ndarray, P: np.ndarray, kf_x: np.ndarray, kf_P: np.ndarray, last_gyro: np.ndarray,
    last_t: float, last_baro_t: float, work: np.ndarray, n_I: np.ndarray, g: float,
    q_full: np.ndarray, r_acc: np.ndarray, inflate_scale: float, gate: float, aided: bool,
    r_acc_aided: np.ndarray, aided_inflate_scale: float, aided_gate: float,
    r_mag: np.ndarray, q_alt: np.ndarray, r_alt: float, h_ref: float, p_sea: float,
) -> tuple[float, float]:
    """The full-model EKF and the altitude KF on staged samples start..stop-1 (module
    docstring), in place; ``aided``: take the staged linear acceleration where there is one.
    Returns (last_t, last_baro_t)."""
    for k in range(start, stop):
        s = staged[k]
        t = s[T]
        dt = t - last_t
        if dt > 0.0:
            full_ekf_predict(x, P, last_gyro, dt, q_full, work)  # (16)
        f = s[ACCEL:ACCEL + 3]
        if aided and s[AIDED] != 0.0:  # (17) with the linear acceleration a kept
            full_ekf_update_accel_aided(x, P, f, s[A_LIN:A_LIN + 3], g, r_acc_aided,
                                        aided_inflate_scale, aided_gate, work)
        else:  # (17), a = 0
            full_ekf_update_accel(x, P, f, g, r_acc, inflate_scale, gate, work)
        if int(s[UPDATED]) & MAG_UPDATED:  # (19)
            full_ekf_update_mag(x, P, s[MAG:MAG + 3], n_I, r_mag, work)
        last_baro_t = _altitude_step(kf_x, kf_P, s, last_baro_t, q_alt, r_alt, h_ref, p_sea)
        _store(out[k], x, kf_x)
        last_t = t
        last_gyro[:] = s[GYRO:GYRO + 3]
    return last_t, last_baro_t
