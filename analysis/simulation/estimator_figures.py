"""Figs 8 and 9: the seed's estimators run open loop over the sensors of a flown trajectory.

The vehicle flies a scenario on the truth (the controller sees the plant's state), and the
closed loop records what its sensors read (:attr:`ClosedLoopLog.sensors`). The seed's attitude
EKF (27)-(32) and altitude KF (33)-(35) are then rerun over those readings, through their
offline APIs as ``aliv estimate`` reruns them over a log, and compared with the truth:

* **RMSE** of each estimate against the truth;
* **noise**: the RMS of the error's fast part, ``e - savgol(e)`` over ``NOISE_WINDOW_S``
  (a quadratic Savitzky-Golay fit keeps a smooth error, a lag's, and leaves the noise);
* **lag**: the shift of the peak of the cross-correlation of the estimate with the truth
  (positive: the estimate comes later), and the RMSE left once shifted back by it;
* the **unfiltered measurement** for comparison: roll and pitch from the accelerometer, yaw
  from the tilt-compensated magnetometer heading, z from the barometer through (20) and its
  finite-difference rate for the vertical velocity.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from analysis.estimators.altitude_kf import AltitudeKfConfig, baro_to_z, run_altitude_kf
from analysis.estimators.geometry import accel_roll_pitch, tilt_compensated_heading
from analysis.estimators.seed_ekf import SeedEkfConfig, run_seed_ekf
from analysis.model.airframe import Airframe
from analysis.model.frames import wrap_angle
from analysis.model.sensors import SensorConfig
from analysis.model.state import PHI, PSI, THETA, Z_POS
from analysis.simulation.closed_loop import ClosedLoopLog

DEG = np.pi / 180.0
NOISE_WINDOW_S = 0.2  # short next to the manoeuvres (seconds), long next to a sample
MAX_LAG_S = 1.0


@dataclass(frozen=True)
class SignalFigures:
    """How well an estimate follows the truth (units of the signal)."""

    rmse: float
    noise: float
    lag_s: float
    rmse_lag_removed: float

    def as_dict(self, prefix: str, unit: str) -> dict[str, float]:
        return {f"{prefix}_rmse_{unit}": self.rmse, f"{prefix}_noise_{unit}": self.noise,
                f"{prefix}_lag_s": self.lag_s,
                f"{prefix}_rmse_lag_removed_{unit}": self.rmse_lag_removed}


def noise_rms(t: np.ndarray, error: np.ndarray, window_s: float = NOISE_WINDOW_S) -> float:
    """RMS of the fast part of ``error``: what a quadratic fit over ``window_s`` leaves."""
    dt = float(np.median(np.diff(t)))
    n = max(5, int(round(window_s / dt)) | 1)
    if error.size <= n:
        return float(np.std(error))
    # here, not at the top: scipy.signal takes a second to import, and every aliv command
    # that names the scenarios (flight-test's --scenario) would pay it at start
    from scipy.signal import savgol_filter

    return float(np.sqrt(np.mean((error - savgol_filter(error, n, 2)) ** 2)))


def lag_s(t: np.ndarray, estimate: np.ndarray, truth: np.ndarray,
          max_lag_s: float = MAX_LAG_S) -> float:
    """Delay of ``estimate`` behind ``truth`` at the peak of their cross-correlation
    (the correlation coefficient over each lag's overlap; uniform samples; refined between
    samples by a parabola through the peak)."""
    dt = float(np.median(np.diff(t)))
    n_lag = min(int(round(max_lag_s / dt)), t.size // 4)
    lags = np.arange(-n_lag, n_lag + 1)

    def pearson(a: np.ndarray, b: np.ndarray) -> float:
        # over the overlap only: a plain dot product would favour short lags
        a, b = a - a.mean(), b - b.mean()
        d = np.sqrt(np.dot(a, a) * np.dot(b, b))
        return float(np.dot(a, b) / d) if d > 0 else 0.0

    corr = np.array([pearson(estimate[k:], truth[:truth.size - k]) if k >= 0
                     else pearson(estimate[:k], truth[-k:]) for k in lags])
    i = int(np.argmax(corr))
    shift = float(lags[i])
    if 0 < i < lags.size - 1:
        c0, c1, c2 = corr[i - 1], corr[i], corr[i + 1]
        denom = c0 - 2 * c1 + c2
        if denom < 0:
            shift += 0.5 * (c0 - c2) / denom
    return shift * dt


def signal_figures(t: np.ndarray, estimate: np.ndarray, truth: np.ndarray,
                   wrap: bool = False) -> SignalFigures:
    err = estimate - truth
    if wrap:
        err = wrap_angle(err)
    lag = lag_s(t, estimate, truth)
    shifted = np.interp(t - lag, t, truth)  # the truth delayed by the lag
    err_lag = estimate - shifted
    if wrap:
        err_lag = wrap_angle(err_lag)
    keep = t >= t[0] + max(lag, 0.0)  # where the delayed truth is defined
    return SignalFigures(rmse=float(np.sqrt(np.mean(err**2))), noise=noise_rms(t, err),
                         lag_s=lag, rmse_lag_removed=float(np.sqrt(np.mean(err_lag[keep]**2))))


@dataclass
class OpenLoopEstimates:
    """The estimators rerun over a flown trajectory's sensors, with the truth beside them."""

    t: np.ndarray  # IMU sample times
    attitude: np.ndarray  # (M, 3) EKF [phi theta psi]
    attitude_truth: np.ndarray  # (M, 3)
    attitude_measured: np.ndarray  # (M, 3) accelerometer roll, pitch; magnetometer heading
    t_baro: np.ndarray  # barometer sample times
    z: np.ndarray  # KF z (NED down), at the barometer samples
    z_dot: np.ndarray  # KF z' (m/s)
    z_truth: np.ndarray
    z_dot_truth: np.ndarray
    z_measured: np.ndarray  # barometric z (20)
    z_dot_measured: np.ndarray  # its finite difference

    def figures(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for i, name in enumerate(("roll", "pitch", "yaw")):
            wrap = name == "yaw"
            est = signal_figures(self.t, self.attitude[:, i] / DEG,
                                 self.attitude_truth[:, i] / DEG, wrap=wrap)
            out.update(est.as_dict(name, "deg"))
            err = self.attitude_measured[:, i] - self.attitude_truth[:, i]
            if wrap:
                err = wrap_angle(err)
            out[f"{name}_measurement_rmse_deg"] = float(np.sqrt(np.mean(err**2)) / DEG)
            out[f"{name}_measurement_noise_deg"] = noise_rms(self.t, err / DEG)
        z = signal_figures(self.t_baro, self.z, self.z_truth)
        out.update(z.as_dict("z", "m"))
        out["z_measurement_rmse_m"] = float(np.sqrt(np.mean((self.z_measured - self.z_truth)
                                                            ** 2)))
        w = signal_figures(self.t_baro, self.z_dot, self.z_dot_truth)
        out.update(w.as_dict("w", "m_s"))
        out["w_truth_std_m_s"] = float(np.std(self.z_dot_truth))
        out["w_measurement_rmse_m_s"] = float(np.sqrt(np.mean(
            (self.z_dot_measured - self.z_dot_truth) ** 2)))
        return out


def seed_accelerometer_readings(log: ClosedLoopLog, airframe: Airframe, sensors: SensorConfig,
                                seed: int) -> np.ndarray:
    """The accelerometer as the seed's (17) models it, level r = 0: gravity alone in body
    axes (as PX4's specific force, ``-S^T g``), with the same noise the run drew (the first
    draws of ``default_rng(seed)``, as :class:`SensorNoise` takes them). The rotors' force,
    which the plant's accelerometer sees, is not in it: near hover the seed calibrates it
    away (2.5.1)."""
    t = log.imu_time_s
    phi = np.interp(t, log.time_s, log.truth[:, PHI])
    theta = np.interp(t, log.time_s, log.truth[:, THETA])
    g = airframe.gravity_m_s2
    f = np.column_stack([g * np.sin(theta), -g * np.sin(phi) * np.cos(theta),
                         -g * np.cos(phi) * np.cos(theta)])
    noise = np.random.default_rng(seed).standard_normal((t.size, 3))
    return f + sensors.accel_noise_m_s2 * noise


def run_estimators_open_loop(log: ClosedLoopLog, airframe: Airframe, sensors: SensorConfig,
                             ekf: SeedEkfConfig, kf: AltitudeKfConfig,
                             seed_accelerometer: bool = False, seed: int = 0,
                             ) -> OpenLoopEstimates:
    """Rerun the seed's EKF and KF over what ``log``'s sensors read (module docstring).
    ``seed_accelerometer``: feed the EKF the seed's (17) accelerometer instead of the plant's
    (:func:`seed_accelerometer_readings`, with the run's ``seed``).

    The EKF is told the airframe's gravity and the site's declination, as a configured
    autopilot is; the KF's NED origin is the site (``h_ref``), so its z compares with the
    plant's. Each steps on its sensor's own samples: the EKF on every IMU sample with the
    latest magnetometer reading, the KF on each new barometer sample.
    """
    s = log.sensors
    t = log.imu_time_s
    field = sensors.field_ned
    declination = float(np.arctan2(field[1], field[0]))
    ekf = replace(ekf, g=airframe.gravity_m_s2, declination_rad=declination)
    accel, gyro, mag = s[:, 0:3], s[:, 3:6], s[:, 6:9]
    if seed_accelerometer:
        accel = seed_accelerometer_readings(log, airframe, sensors, seed)
    att = run_seed_ekf(ekf, t, gyro, accel, mag, store_cov=False).x
    truth = np.column_stack([np.interp(t, log.time_s, log.truth[:, i])
                             for i in (PHI, THETA, PSI)])
    measured = np.empty((t.size, 3))
    for k in range(t.size):
        f = accel[k]
        roll, pitch = accel_roll_pitch(f[0], f[1], f[2])
        m = mag[k] / np.linalg.norm(mag[k])
        measured[k] = (roll, pitch,
                       tilt_compensated_heading(roll, pitch, m[0], m[1], m[2], declination))

    new_baro = s[:, 11] > 0.5
    tb = t[new_baro]
    pressure = s[new_baro, 9]
    kf = replace(kf, h_ref=sensors.site_altitude_m, p_sea=sensors.sea_level_pressure_pa)
    alt = run_altitude_kf(kf, tb, pressure, store_cov=False)
    z_truth_fine = log.truth[:, Z_POS]
    z_dot_fine = np.gradient(z_truth_fine, log.time_s)
    z_meas = baro_to_z(pressure, sensors.sea_level_pressure_pa, sensors.site_altitude_m)
    z_dot_meas = np.gradient(z_meas, tb)
    return OpenLoopEstimates(
        t=t, attitude=att, attitude_truth=truth, attitude_measured=measured, t_baro=tb,
        z=alt.z, z_dot=alt.z_dot, z_truth=np.interp(tb, log.time_s, z_truth_fine),
        z_dot_truth=np.interp(tb, log.time_s, z_dot_fine), z_measured=z_meas,
        z_dot_measured=z_dot_meas)
