"""The estimators fed one sensor reading at a time: on the vehicle, and live on the ground.

The kernels of :mod:`analysis.estimators` wired for streaming: the attitude EKF (the seed's,
or the full model) steps on each IMU sample using the latest magnetometer reading, and the
altitude KF steps on each new barometer reading, as on the vehicle. The first
``init_samples`` IMU samples, taken at rest, initialise them: the earth field (full EKF), the
magnetometer calibration (seed EKF), the barometric reference and the starting attitude.

Two ways to step: :meth:`LiveEstimator.update` on one :class:`SensorReadings` (the simulated
vehicle, the HIL bridge), or :meth:`LiveEstimator.update_batch` on many staged samples at once
(the ground station, :mod:`.live_batch`: one kernel call for the batch, the same estimates).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from analysis.estimators import (
    AltitudeKfConfig,
    FullEkfConfig,
    SeedEkfConfig,
    alt_kf_predict,
    alt_kf_update,
    baro_r_to_m2,
    estimate_earth_field,
    full_ekf_predict,
    full_ekf_update_accel,
    full_ekf_update_accel_aided,
    full_ekf_update_mag,
    full_ekf_workspace,
    full_initial_state,
    mag_level_alignment,
    pressure_altitude,
    seed_ekf_predict,
    seed_ekf_update,
    seed_initial_state,
    seed_measurement_into,
)
from analysis.estimators.entry import LiveSettings
from analysis.estimators.live_batch import (
    PITCH,
    ROLL,
    YAW,
    Z_DOT,
    Z,
    full_live_batch,
    seed_live_batch,
    staged_readings,
)
from analysis.model.frames import wrap_angle
from analysis.model.simulated_airframe import SensorReadings

ESTIMATOR_KINDS = ("seed", "full")


@dataclass(frozen=True)
class LiveEstimatorConfig:
    kind: str = "full"  # "seed": the seed's EKF (27)-(32); "full": the full-model EKF
    seed: SeedEkfConfig = field(default_factory=SeedEkfConfig)
    full: FullEkfConfig = field(default_factory=FullEkfConfig)
    altitude: AltitudeKfConfig = field(default_factory=AltitudeKfConfig)
    init_samples: int = 50

    def __post_init__(self) -> None:
        if self.kind not in ESTIMATOR_KINDS:
            raise ValueError(f"estimator: one of {', '.join(ESTIMATOR_KINDS)}, got {self.kind!r}")

    @classmethod
    def for_kind(cls, kind: str, settings: LiveSettings) -> LiveEstimatorConfig:
        """The defaults of ``kind``, started as ``settings`` say (the registry's live block)."""
        config = cls(kind=kind, init_samples=settings.init_samples)
        g = settings.gravity_m_s2
        if g is None:
            return config
        return replace(config, seed=replace(config.seed, g=g), full=replace(config.full, g=g))


class LiveEstimator:
    """Attitude EKF and altitude KF, stepped by :class:`SensorReadings`."""

    def __init__(self, config: LiveEstimatorConfig | None = None) -> None:
        self.config = config or LiveEstimatorConfig()
        self._cache_weights()
        self.reset()

    def reset(self) -> None:
        """Start again (after a vehicle reboot, say): the next samples initialise."""
        self._init: list[SensorReadings] = []
        self.ready = False
        self._last_t: float | None = None
        self._last_gyro = np.zeros(3)
        self.attitude = np.zeros(3)  # [phi theta psi], psi wrapped
        self.gyro_bias = np.zeros(3)
        self.altitude = np.zeros(2)  # [z_dot z], NED down, relative to the start
        self._work = full_ekf_workspace()
        self._y = np.empty(8)

    def set_config(self, config: LiveEstimatorConfig) -> None:
        """New weights take effect at the next step; a new kind restarts the filters."""
        restart = config.kind != self.config.kind
        self.config = config
        self._cache_weights()
        if restart:
            self.reset()

    def _cache_weights(self) -> None:
        """The weights as float arrays, made once (the kernels want arrays, every step)."""
        cfg = self.config

        def arr(values) -> np.ndarray:
            return np.asarray(values, dtype=float)

        self._q_full, self._q_seed = arr(cfg.full.q), arr(cfg.seed.q)
        self._r_acc, self._r_mag = arr(cfg.full.r_acc), arr(cfg.full.r_mag)
        self._r_seed, self._q_alt = arr(cfg.seed.r), arr(cfg.altitude.q)
        self._r_acc_aided = arr(cfg.full.r_acc_aided)
        # the batch kernels' scalars as floats: an int in a configuration would compile them
        # again for other argument types
        f, p = cfg.full, cfg.seed
        self._full_scalars = (float(f.g), float(f.inflate_scale), float(f.gate))
        self._aided_scalars = (float(f.aided_inflate_scale), float(f.aided_gate))
        self._seed_scalars = (float(p.declination_rad), float(p.g))
        self._p_sea = float(cfg.altitude.p_sea)

    # --- stepping ----------------------------------------------------------------------
    def update(self, r: SensorReadings, linear_accel_ned: np.ndarray | None = None) -> None:
        """Step on one IMU sample. ``linear_accel_ned`` (m/s^2), when known (from GPS or
        motion-capture velocity), is taken out of the accelerometer by the full EKF, as
        PX4's estimator does: a multirotor's accelerometer sees thrust, not gravity, while
        it accelerates."""
        if not self.ready:
            self._init.append(r)
            if len(self._init) >= max(1, self.config.init_samples):
                self._initialise()
            else:
                self.attitude[:2] = _accel_tilt(r.accel_m_s2)
            return
        dt = r.time_s - self._last_t
        if dt > 0:
            self._predict(dt)
        self._correct(r, linear_accel_ned)
        self._last_t = r.time_s
        self._last_gyro = np.asarray(r.gyro_rad_s, dtype=float).copy()

    def update_batch(self, staged: np.ndarray, n: int, out: np.ndarray,
                     aided: bool = True) -> int:
        """Step on the staged samples ``staged[:n]`` (rows of :mod:`.live_batch`'s columns)
        as :meth:`update` would on each in turn (``aided``: with the staged linear
        acceleration where there is one), and write each sample's estimate into ``out[k]``
        (roll, pitch, yaw, z, z_dot). Returns the first sample with an estimate: the filters
        initialise on the first ``init_samples`` samples since the start (n: still then)."""
        k = 0
        while k < n and not self.ready:  # the initialisation, once per start: in Python
            self.update(staged_readings(staged[k]))  # (takes no linear acceleration)
            k += 1
        if not self.ready:
            return n
        first = k - 1 if k else 0  # k > 0: staged[k - 1] initialised, its estimate is out
        if k:
            a, z = self.attitude, self.altitude
            row = out[k - 1]
            row[ROLL], row[PITCH], row[YAW], row[Z], row[Z_DOT] = a[0], a[1], a[2], z[1], z[0]
        if k == n:
            return first
        if self.config.kind == "full":
            g, inflate_scale, gate = self._full_scalars
            aided_inflate_scale, aided_gate = self._aided_scalars
            self._last_t, self._last_baro_t = full_live_batch(
                staged, k, n, out, self._x, self._P, self._kf_x, self._kf_P, self._last_gyro,
                self._last_t, self._last_baro_t, self._work, self._n_I, g, self._q_full,
                self._r_acc, inflate_scale, gate, aided, self._r_acc_aided,
                aided_inflate_scale, aided_gate, self._r_mag, self._q_alt, self._r_alt,
                self._h_ref, self._p_sea)
        else:
            declination_rad, g = self._seed_scalars
            self._last_t, self._last_baro_t = seed_live_batch(
                staged, k, n, out, self._x, self._P, self._kf_x, self._kf_P, self._last_gyro,
                self._last_t, self._last_baro_t, self._y, self._alignment, declination_rad,
                g, self._q_seed, self._r_seed, self._q_alt, self._r_alt, self._h_ref,
                self._p_sea)
        # the estimate of the batch's last sample, as _publish makes it from the state (the
        # kernel wrapped the yaw already)
        self.attitude = out[n - 1, ROLL:YAW + 1].copy()
        if self.config.kind == "full":
            self.gyro_bias = self._x[3:6].copy()
        self.altitude = self._kf_x.copy()
        return first

    def _initialise(self) -> None:
        cfg = self.config
        accel = np.array([s.accel_m_s2 for s in self._init])
        mags = np.array([s.mag_gauss for s in self._init if s.has_mag] or
                        [self._init[-1].mag_gauss])
        baros = np.array([s.pressure_pa for s in self._init if s.has_baro] or
                         [self._init[-1].pressure_pa])
        if cfg.kind == "full":
            f = cfg.full
            self._n_I = (estimate_earth_field(accel, mags, f.declination_rad) if f.n_I is None
                         else np.asarray(f.n_I, dtype=float) / np.linalg.norm(f.n_I))
            self._x = (full_initial_state(accel, mags, self._n_I) if f.x0 is None
                       else np.asarray(f.x0, dtype=float).copy())
            self._P = np.diag(np.asarray(f.p0, dtype=float))
        else:
            p = cfg.seed
            self._alignment = (mag_level_alignment(mags.mean(axis=0))
                               if p.mag_calibration_samples > 0 else np.eye(3))
            self._x = (seed_initial_state(accel.mean(axis=0), mags.mean(axis=0),
                                           p.declination_rad) if p.x0 is None
                       else np.asarray(p.x0, dtype=float).copy())
            self._P = np.diag(np.asarray(p.p0, dtype=float))
        a = cfg.altitude
        self._h_ref = (float(np.mean(pressure_altitude(baros, a.p_sea))) if a.h_ref is None
                       else float(a.h_ref))
        self._r_alt = baro_r_to_m2(a.r_pa2, self._h_ref, a.p_sea)
        self._kf_x = np.array([0.0, 0.0 if a.z0 is None else float(a.z0)])
        self._kf_P = np.diag(np.asarray(a.p0, dtype=float))
        self._last_baro_t = self._init[-1].time_s
        self._last_t = self._init[-1].time_s
        self._last_gyro = np.asarray(self._init[-1].gyro_rad_s, dtype=float).copy()
        self._init = []
        self.ready = True
        self._publish()

    def _predict(self, dt: float) -> None:
        if self.config.kind == "full":
            full_ekf_predict(self._x, self._P, self._last_gyro, dt, self._q_full, self._work)
        else:
            seed_ekf_predict(self._x, self._P, self._last_gyro, dt, self._q_seed)

    def _correct(self, r: SensorReadings, linear_accel_ned: np.ndarray | None) -> None:
        cfg = self.config
        accel = np.asarray(r.accel_m_s2, dtype=float)
        mag = np.asarray(r.mag_gauss, dtype=float)
        if cfg.kind == "full":
            f = cfg.full
            if linear_accel_ned is None:
                full_ekf_update_accel(self._x, self._P, accel, f.g, self._r_acc,
                                      f.inflate_scale, f.gate, self._work)
            else:
                full_ekf_update_accel_aided(self._x, self._P, accel,
                                            np.asarray(linear_accel_ned, dtype=float), f.g,
                                            self._r_acc_aided, f.aided_inflate_scale,
                                            f.aided_gate, self._work)
            if r.has_mag:
                full_ekf_update_mag(self._x, self._P, mag, self._n_I, self._r_mag, self._work)
        else:
            p = cfg.seed
            seed_measurement_into(self._y, accel, np.asarray(r.gyro_rad_s, dtype=float), mag,
                                   self._alignment, p.declination_rad, p.g)
            seed_ekf_update(self._x, self._P, self._y, self._r_seed, p.g)
        if r.has_baro:
            a = cfg.altitude
            dt = r.time_s - self._last_baro_t
            if dt > 0:
                alt_kf_predict(self._kf_x, self._kf_P, dt, self._q_alt)
            z = -(float(pressure_altitude(r.pressure_pa, a.p_sea)) - self._h_ref)
            alt_kf_update(self._kf_x, self._kf_P, z, self._r_alt)
            self._last_baro_t = r.time_s
        self._publish()

    def _publish(self) -> None:
        self.attitude = self._x[:3].copy()
        self.attitude[2] = wrap_angle(self.attitude[2])
        if self.config.kind == "full":
            self.gyro_bias = self._x[3:6].copy()
        self.altitude = self._kf_x.copy()

    @property
    def attitude_covariance(self) -> np.ndarray:
        return self._P[:3, :3].copy() if self.ready else np.full((3, 3), np.nan)


def _accel_tilt(f: np.ndarray) -> np.ndarray:
    return np.array([math.atan2(-f[1], -f[2]), math.atan2(f[0], math.hypot(f[1], f[2]))])


def live_block(kind: str) -> Callable[[LiveSettings], LiveEstimator]:
    """The registry's live block of ``kind`` ("seed" or "full"): a :class:`LiveEstimator`
    with that kind's defaults, started as the settings say."""
    def start(settings: LiveSettings) -> LiveEstimator:
        return LiveEstimator(LiveEstimatorConfig.for_kind(kind, settings))

    return start
