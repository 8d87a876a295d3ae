"""Rerun the attitude EKF and the altitude KF over a flight's sensors (``aliv estimate``).

A :class:`~flightdata.flight.Flight` (topics of :mod:`flightdata.schema`) is turned into the
estimators' inputs (:func:`sensor_inputs`), the chosen attitude EKF ("full": the full-model
EKF with gyro biases and velocity aiding; "seed": the seed's (27)-(32)) and the seed's
altitude KF (33)-(35) are rerun with their innovations (:func:`rerun`), and the estimates are
compared with a reference (:func:`references`, :mod:`replay.consistency` for the statistics).

Inputs taken from the flight
----------------------------
* ``imu``: accel_x.. (specific force), gyro_x.. (rows with both finite; RAW_IMU counts, i.e.
  ``raw_counts == 1``, are left out; with several ``imu_id`` the one with the most rows).
  Required: without it the run stops with :class:`MissingSensors` naming the topic.
* magnetometer: the ``mag`` topic if the flight has one, else imu's mag_x.. where finite;
  a reading is fresh where it changes (a held value is not fused twice), placed on the IMU
  times with :func:`analysis.estimators.aiding.hold_onto`. Optional (yaw then from the gyro
  alone).
* barometer: ``baro`` pressure_pa, else imu's pressure_pa (positive, finite values only).
  Optional: without it there is no altitude estimate.
* velocity (full EKF aiding): ``local_position`` vx, vy, vz where its validity columns (if
  any: v_xy_valid, v_z_valid) say so (0.02 m/s per sample), else the ``gps`` topic's vn, ve, vd
  where vel_valid and a 3D fix, at >= 2 Hz (the receiver's median speed accuracy, else
  0.1 m/s). Optional.
* ``gyro_interval_mean`` for ULog (PX4 sensor_combined's gyro is the mean over the interval
  ending at its stamp).
* the earth field, as PX4 gets it: at the first 3D GNSS fix the World Magnetic Model's
  field there, on the fix's date (:func:`analysis.estimators.aiding.earth_field_wmm`); its
  declination is used unless the log's EKF2_DECL_TYPE clears bit 0 (geo lookup off). Without
  a fix: EKF2_MAG_DECL (deg, PX4's saved value) or COMPASS_DEC (rad, ArduPilot), else 0.
  ``declination_source`` says which. PX4's logged ``vehicle_magnetometer`` is already
  calibrated (CAL_MAG*: not applied again); on PX4 1.11-1.12 the learned hard iron is saved
  apart, as EKF2_MAGBIAS_X/Y/Z for the sensor EKF2_MAGBIAS_ID: the start of the full EKF's
  magnetometer bias states there.

Times are seconds from the first IMU sample (``t0`` in the flight's own time base).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from analysis.estimators.aiding import (
    EarthField,
    decimal_year,
    earth_field_wmm,
    geodetic_to_ned,
    hold_onto,
)
from analysis.estimators.aiding import monotonic as _sorted_unique
from analysis.estimators.altitude_kf import AltitudeKfConfig, baro_to_z, run_altitude_kf
from analysis.estimators.full_ekf import FullEkfConfig, run_full_ekf
from analysis.estimators.height_kf import HeightKfConfig, run_height_kf
from analysis.estimators.ins_ekf import InsEkfConfig
from analysis.estimators.kinds import ESTIMATORS, INS, canonical_estimator
from analysis.estimators.outputs import Innovations
from analysis.estimators.seed_ekf import (
    SeedEkfConfig,
    mag_level_alignment,
    seed_ekf_run,
    seed_initial_state,
    seed_measurements,
)

SIGMA_LOCAL_POSITION = 0.02  # m/s per sample (analysis.estimators.aiding)
SIGMA_GNSS = 0.1  # m/s: a receiver's velocity where it reports no accuracy
MIN_VELOCITY_RATE_HZ = 2.0
#: the boot clock's rate against the flight's t beyond which the estimators read the boot clock
#: (a real vehicle's drifts by parts per million; a busy demo's simulator ran at 0.97)
CLOCK_RATE_TOLERANCE = 0.005
#: s: the GNSS heights go into the barometer's frame over this first span (gnss_heights_on_baro)
GNSS_HEIGHT_ORIGIN_S = 5.0
#: deg: a calibrated magnetometer measures the WMM's dip to about a degree (the model's own
#: error is ~0.2 deg); more than this says the reading is not the site's field
INCLINATION_MISMATCH_DEG = 2.0
ACC = ("accel_x", "accel_y", "accel_z")
GYRO = ("gyro_x", "gyro_y", "gyro_z")
MAG = ("mag_x", "mag_y", "mag_z")


def monotonic(t: np.ndarray, *columns: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`analysis.estimators.aiding.monotonic`, without the sort when t already
    increases (the readers' topics are sorted)."""
    t = np.asarray(t)
    if t.shape[0] < 2 or bool(np.all(t[1:] > t[:-1])):
        return (t, *(np.asarray(c) for c in columns))
    return _sorted_unique(t, *columns)


class FlightLike(Protocol):
    """What is used of :class:`flightdata.flight.Flight`."""

    format: str
    topics: dict[str, dict[str, np.ndarray]]
    parameters: dict[str, float]
    warnings: list[str]

    def has(self, topic: str, *columns: str) -> bool: ...


class MissingSensors(ValueError):
    """The flight lacks what an estimator needs; the message is one line naming the topics."""


@dataclass(frozen=True)
class Configs:
    """The three estimators' configurations (``aliv estimate --config`` tables)."""

    seed: SeedEkfConfig = field(default_factory=SeedEkfConfig)
    full: FullEkfConfig = field(default_factory=FullEkfConfig)
    altitude: AltitudeKfConfig = field(default_factory=AltitudeKfConfig)
    height: HeightKfConfig = field(default_factory=HeightKfConfig)
    ins: InsEkfConfig = field(default_factory=InsEkfConfig)


@dataclass(frozen=True)
class SensorInputs:
    """The estimators' inputs, times in s from the first IMU sample (``t0`` in the flight's
    time base). mag (N, 3) held on the IMU times with mag_mask its fresh samples, or None;
    baro_t, pressure_pa or None; velocity_t, velocity_ned, velocity_valid or None."""

    t0: float
    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    mag: np.ndarray | None
    mag_mask: np.ndarray | None
    mag_source: str | None
    baro_t: np.ndarray | None
    pressure_pa: np.ndarray | None
    velocity_t: np.ndarray | None
    velocity_ned: np.ndarray | None
    velocity_valid: np.ndarray | None
    velocity_sigma: float
    gyro_interval_mean: bool
    declination_rad: float
    notes: tuple[str, ...] = ()
    declination_source: str = "none"
    earth_field: EarthField | None = None
    position: tuple[float, float, float] | None = None
    mag_bias0_gauss: tuple[float, float, float] | None = None
    gps_height_t: np.ndarray | None = None
    gps_height_z: np.ndarray | None = None
    gps_height_sigma: np.ndarray | None = None
    #: The receiver's own velocity (the INS EKF's measurement): times, NED (M, 3) with vd NaN
    #: where the receiver gives only ground speed and course (GPS_RAW_INT), and the accuracy
    #: it reports (M,) (NaN: none). None without a 3D fix with a velocity.
    gnss_velocity_t: np.ndarray | None = None
    gnss_velocity_ned: np.ndarray | None = None
    gnss_velocity_sigma: np.ndarray | None = None
    #: The log's PX4 EKF2 noise parameters (``EKF2_*``), which the INS EKF starts from.
    ekf2_params: dict[str, float] = field(default_factory=dict)
    #: The first IMU sample on the log's own time base, and how fast the clock the inputs are
    #: on (the vehicle's) ran against it: ``t_log = t0_log + t / clock_rate``.
    t0_log: float | None = None
    clock_rate: float = 1.0

    def log_time(self, t: np.ndarray) -> np.ndarray:
        """Times relative to the first IMU sample (s) on the log's own time base."""
        t0 = self.t0 if self.t0_log is None else self.t0_log
        return t0 + np.asarray(t, dtype=np.float64) / self.clock_rate

    @property
    def samples(self) -> int:
        return int(self.t.shape[0])

    def window(self, t_to: float) -> SensorInputs:
        """The inputs up to ``t_to`` (s, relative): the tuning part of a flight."""
        k = int(np.searchsorted(self.t, t_to, side="right"))

        def cut(tt: np.ndarray | None, *arrays: np.ndarray | None) -> list:
            if tt is None:
                return [None] * (1 + len(arrays))
            j = int(np.searchsorted(tt, t_to, side="right"))
            return [tt[:j], *(None if a is None else a[:j] for a in arrays)]

        bt, bp = cut(self.baro_t, self.pressure_pa)
        vt, vv, vok = cut(self.velocity_t, self.velocity_ned, self.velocity_valid)
        gt, gz, gs = cut(self.gps_height_t, self.gps_height_z, self.gps_height_sigma)
        gvt, gv, gvs = cut(self.gnss_velocity_t, self.gnss_velocity_ned,
                           self.gnss_velocity_sigma)
        return replace(self, t=self.t[:k], gyro=self.gyro[:k], accel=self.accel[:k],
                       mag=None if self.mag is None else self.mag[:k],
                       mag_mask=None if self.mag_mask is None else self.mag_mask[:k],
                       baro_t=bt, pressure_pa=bp, velocity_t=vt, velocity_ned=vv,
                       velocity_valid=vok, gps_height_t=gt, gps_height_z=gz,
                       gps_height_sigma=gs, gnss_velocity_t=gvt, gnss_velocity_ned=gv,
                       gnss_velocity_sigma=gvs)


@dataclass(frozen=True)
class Reference:
    """A reference: ``kind`` "truth" (simulator) or "onboard" (the vehicle's own estimate);
    attitude t (M,) and angles (M, 3) rad, or None; altitude z_t, z (NED down, m) or None."""

    kind: str
    t: np.ndarray | None
    angles: np.ndarray | None
    z_t: np.ndarray | None = None
    z: np.ndarray | None = None


@dataclass(frozen=True)
class InnovationGroup:
    """Innovations of one measurement group: times t (K,), nu (K, m), the diagonal of S
    (K, m), NIS (K,), log det S (K,) and the degrees of freedom per sample (K,)."""

    name: str
    t: np.ndarray
    nu: np.ndarray
    s_diag: np.ndarray
    nis: np.ndarray
    logdet: np.ndarray
    dof: np.ndarray
    labels: tuple[str, ...]

    @classmethod
    def fused(cls, name: str, t: np.ndarray, innovations: Innovations,
              labels: tuple[str, ...]) -> InnovationGroup:
        """The group at the steps (times t) where a run kernel fused it."""
        k = innovations.fused()
        return cls(name, t[k], innovations.nu[k], innovations.s_diag[k], innovations.nis[k],
                   innovations.logdet[k], innovations.dof[k], labels)


@dataclass(frozen=True)
class Rerun:
    """The estimates: attitude at the IMU times t (N,) [phi, theta, psi] rad (psi unwrapped),
    gyro_bias (N, 3) or None, altitude z, z_dot at z_t (the barometer times) or None; the
    innovation groups by name; the inputs that entered the filters."""

    estimator: str
    t: np.ndarray
    angles: np.ndarray
    gyro_bias: np.ndarray | None
    z_t: np.ndarray | None
    z: np.ndarray | None
    z_dot: np.ndarray | None
    groups: dict[str, InnovationGroup]
    inputs_used: tuple[str, ...]
    notes: tuple[str, ...] = ()
    #: full EKF: the fraction of IMU samples whose accelerometer was weighted by each of its
    #: noise settings (``r_acc``: unaided on the ground, ``r_acc_aided``: with the velocity
    #: aiding, ``r_acc_flight``: unaided in flight); empty for the other filters.
    accel_weighting: dict[str, float] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# Flight -> inputs
# --------------------------------------------------------------------------------------------
def _col(flight: FlightLike, topic: str, name: str) -> np.ndarray:
    return np.asarray(flight.topics[topic][name], dtype=np.float64)


def boot_clock_rate(flight: FlightLike) -> float | None:
    """How fast the vehicle's boot clock ran against the flight's time base ``t``, on the IMU
    rows, when the two differ by more than :data:`CLOCK_RATE_TOLERANCE` (else None).

    A recording's ``t`` is the ground's clock; a simulator run faster than real time (``aliv
    sim --speed 4``) stamps its samples on its own, faster, boot clock, which the recording
    keeps in ``t_boot_s``. The estimators integrate the IMU over the time between samples, so
    they must read the clock the samples were taken on. A real vehicle's clock drifts by parts
    per million, and a reboot (the boot clock going back) leaves ``t`` in charge."""
    imu = flight.topics.get("imu")
    if imu is None or "t_boot_s" not in imu:
        return None
    t = np.asarray(imu["t"], dtype=np.float64)
    tb = np.asarray(imu["t_boot_s"], dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(tb)
    if np.count_nonzero(ok) < 2 or np.count_nonzero(ok) < 0.99 * ok.size:
        return None
    t, tb = t[ok], tb[ok]
    if np.any(np.diff(tb) < 0) or t[-1] <= t[0]:
        return None
    rate = float((tb[-1] - tb[0]) / (t[-1] - t[0]))
    return rate if abs(rate - 1.0) > CLOCK_RATE_TOLERANCE else None


class VehicleClockFlight:
    """A flight seen on the vehicle's boot clock (:func:`on_vehicle_clock`): every topic's
    ``t`` is its ``t_boot_s``, and for rows without one (messages with no stamp) ``t``
    carried onto the boot clock through the IMU's rows; everything else is the flight's own."""

    def __init__(self, flight: FlightLike, rate: float) -> None:
        self._flight = flight
        self.clock_rate = rate
        imu = flight.topics["imu"]
        ground = np.asarray(imu["t"], dtype=np.float64)
        boot = np.asarray(imu["t_boot_s"], dtype=np.float64)
        ok = np.isfinite(ground) & np.isfinite(boot)
        self._boot, self._ground = _sorted_unique(boot[ok], ground[ok])
        self.topics = {name: {**cols, "t": self._boot_times(cols)}
                       for name, cols in flight.topics.items() if "t" in cols}

    def _boot_times(self, cols: dict[str, np.ndarray]) -> np.ndarray:
        carried = np.interp(np.asarray(cols["t"], dtype=np.float64), self._ground, self._boot)
        tb = cols.get("t_boot_s")
        if tb is None:
            return carried
        tb = np.asarray(tb, dtype=np.float64)
        return np.where(np.isfinite(tb), tb, carried)

    def log_time(self, boot_t: float) -> float:
        """A boot-clock time on the flight's own time base."""
        return float(np.interp(boot_t, self._boot, self._ground))

    def has(self, topic: str, *columns: str) -> bool:
        cols = self.topics.get(topic)
        return cols is not None and all(c in cols for c in columns)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._flight, name)


def on_vehicle_clock(flight: FlightLike) -> FlightLike:
    """The flight on the clock its samples were taken on: itself, or where the recording's
    clock ran at another rate than the vehicle's (:func:`boot_clock_rate`) a view whose times
    are the boot clock's. Every analysis that integrates or differentiates over time reads
    the flight through it (the reruns' inputs and references, identification, vibration);
    a view is returned as it is."""
    if isinstance(flight, VehicleClockFlight):
        return flight
    rate = boot_clock_rate(flight)
    return flight if rate is None else VehicleClockFlight(flight, rate)


def topic_times(flight: FlightLike, topic: str) -> np.ndarray:
    """A topic's times on the clock :func:`on_vehicle_clock` chooses."""
    return np.asarray(on_vehicle_clock(flight).topics[topic]["t"], dtype=np.float64)


def _xyz(flight: FlightLike, topic: str, names: tuple[str, ...]) -> np.ndarray:
    return np.column_stack([_col(flight, topic, c) for c in names])


def _first_columns(flight: FlightLike, topic: str,
                   *options: tuple[str, ...]) -> tuple[str, ...] | None:
    for names in options:
        if flight.has(topic, *names):
            return names
    return None


def sensor_inputs(flight: FlightLike, name: str = "") -> SensorInputs:
    """The estimators' inputs from a flight (module docstring); MissingSensors without an
    IMU."""
    label = f"{name}: " if name else ""
    if not flight.has("imu", *ACC, *GYRO):
        have = sorted(flight.topics)
        raise MissingSensors(
            f"{label}missing topics: imu ({', '.join(ACC + GYRO)}) - the attitude EKF needs "
            f"the accelerometer and gyroscope; the log has {', '.join(have) or 'no topics'}")
    notes: list[str] = []
    flight = on_vehicle_clock(flight)  # every time below on the clock the samples were taken on
    rate = getattr(flight, "clock_rate", None)
    t = _col(flight, "imu", "t")
    acc, gyr = _xyz(flight, "imu", ACC), _xyz(flight, "imu", GYRO)
    keep = np.all(np.isfinite(acc), axis=1) & np.all(np.isfinite(gyr), axis=1) & np.isfinite(t)
    if flight.has("imu", "raw_counts"):
        raw = _col(flight, "imu", "raw_counts") == 1
        if np.any(raw & keep):
            notes.append(f"imu: {int(np.sum(raw & keep))} rows of RAW_IMU counts left out")
        keep &= ~raw
    if flight.has("imu", "imu_id") and np.any(keep):
        ids = _col(flight, "imu", "imu_id")
        vals, counts = np.unique(ids[keep & np.isfinite(ids)], return_counts=True)
        if vals.size > 1:
            best = vals[np.argmax(counts)]
            keep &= ids == best
            notes.append(f"imu: {vals.size} instances, using imu_id {best:g}")
    if np.count_nonzero(keep) < 2:
        why = (" (only RAW_IMU counts, which are not SI)" if any("RAW_IMU" in n for n in notes)
               else "")
        raise MissingSensors(f"{label}missing topics: imu has no rows with SI accelerometer "
                             f"and gyroscope values{why}")
    if rate is not None:
        notes.append(f"time: the vehicle's boot clock ran {rate:.2f} times the recording's "
                     "(a simulator faster or slower than real time): the estimators read the "
                     "boot clock")
    rows = np.flatnonzero(keep)
    ts, acc, gyr, rows = monotonic(t[rows], acc[rows], gyr[rows], rows)
    t0 = float(ts[0])
    trel = ts - t0
    t0_log = None if rate is None else flight.log_time(t0)  # on the log's own time base

    # magnetometer: the mag topic, else imu's columns
    mag = mag_mask = mag_source = None
    mag_cols = _first_columns(flight, "mag", MAG, ("x", "y", "z"))
    if mag_cols is not None:
        tm, m = _col(flight, "mag", "t"), _xyz(flight, "mag", mag_cols)
        mag_source = "mag"
        if flight.has("mag", "mag_id"):
            ids = _col(flight, "mag", "mag_id")
            vals, counts = np.unique(ids[np.isfinite(ids)], return_counts=True)
            if vals.size > 1:
                sel = ids == vals[np.argmax(counts)]
                tm, m = tm[sel], m[sel]
                notes.append(f"mag: {vals.size} instances, using mag_id "
                             f"{vals[np.argmax(counts)]:g}")
        calibrated = (_col(flight, "mag", "calibrated") if flight.has("mag", "calibrated")
                      else np.zeros(0))
        said = calibrated[np.isfinite(calibrated)]  # NaN: the log does not say
        if said.size and np.max(said) == 0:
            notes.append("mag: raw sensor output (not calibrated): heading and the full EKF's "
                         "use of it suffer from hard/soft-iron offsets")
    elif flight.has("imu", *MAG):
        tm, m = t, _xyz(flight, "imu", MAG)
        mag_source = "imu"
    if mag_source is not None:
        good = np.all(np.isfinite(m), axis=1) & (np.linalg.norm(np.nan_to_num(m), axis=1) > 0)
        tm, m = monotonic(tm[good], m[good])
        if m.shape[0] > 1:  # a held reading (repeated exactly) is not a new one
            fresh = np.concatenate([[True], np.any(np.diff(m, axis=0) != 0, axis=1)])
            tm, m = tm[fresh], m[fresh]
        if m.shape[0] > 0:
            mag, mag_mask = hold_onto(trel, tm - t0, m)
        else:
            mag_source = None
            notes.append("magnetometer: no valid reading (yaw from the gyro alone)")

    # barometer
    baro_t = pressure = None
    for topic in ("baro", "imu"):
        if flight.has(topic, "pressure_pa"):
            p = _col(flight, topic, "pressure_pa")
            tb = _col(flight, topic, "t")
            ok = np.isfinite(p) & (p > 1000.0) & (p < 2.0e5) & np.isfinite(tb)
            if np.count_nonzero(ok) >= 2:
                tb, p = monotonic(tb[ok], p[ok])
                if p.shape[0] > 1:
                    fresh = np.concatenate([[True], np.diff(p) != 0])
                    tb, p = tb[fresh], p[fresh]
                baro_t, pressure = tb - t0, p
                break
            if np.any(np.isfinite(p)):
                notes.append(f"{topic}.pressure_pa: no plausible values (0 or absent)")

    # velocity for aiding: local_position, else a GNSS velocity at >= 2 Hz
    vel_t = vel = vel_ok = None
    vel_sigma = SIGMA_LOCAL_POSITION
    if flight.has("local_position", "vx", "vy", "vz"):
        tv = _col(flight, "local_position", "t")
        v = _xyz(flight, "local_position", ("vx", "vy", "vz"))
        ok = np.all(np.isfinite(v), axis=1)
        for key in ("v_xy_valid", "v_z_valid"):
            if flight.has("local_position", key):
                flag = _col(flight, "local_position", key)
                ok &= np.where(np.isfinite(flag), flag > 0, True)
        tv, v, ok = monotonic(tv, v, ok)
        if ok.any():
            vel_t, vel, vel_ok = tv - t0, v, ok
        else:
            notes.append("local_position: velocity never valid (not used for aiding)")
    gv_t, gv, gv_s = gnss_velocity(flight)
    if vel_t is None and gv_t is not None:  # the receiver's, where it gives a down velocity
        down = np.isfinite(gv[:, 2])
        tok = gv_t[down]
        rate = (tok.size - 1) / (tok[-1] - tok[0]) if tok.size > 2 and tok[-1] > tok[0] else 0.0
        if rate >= MIN_VELOCITY_RATE_HZ:
            vel_t, vel, vel_ok = tok - t0, gv[down], np.ones(tok.size, dtype=bool)
            good = gv_s[down]
            good = good[np.isfinite(good)]
            vel_sigma = float(np.median(good)) if good.size else SIGMA_GNSS
            notes.append(f"velocity aiding from the GNSS velocity ({vel_sigma:.2f} m/s)")

    params = flight.parameters or {}
    position, utc = first_fix(flight)
    field = None
    if position is not None:
        year = None if utc is None else decimal_year(utc)
        field = earth_field_wmm(*position, year)
        notes.append(f"earth field: {field.model} at {position[0]:.4f}, {position[1]:.4f} "
                     f"({'no date in the log: ' if year is None else ''}{field.year:.1f}): "
                     f"declination {math.degrees(field.declination_rad):.2f} deg, inclination "
                     f"{math.degrees(field.inclination_rad):.1f} deg, "
                     f"{field.total_gauss:.3f} G")
    geo_lookup = "EKF2_DECL_TYPE" not in params or int(params["EKF2_DECL_TYPE"]) & 1 == 1
    if field is not None and geo_lookup:
        decl, decl_source = field.declination_rad, "wmm"
    elif "EKF2_MAG_DECL" in params:
        decl, decl_source = math.radians(float(params["EKF2_MAG_DECL"])), "EKF2_MAG_DECL"
    elif "COMPASS_DEC" in params:
        decl, decl_source = float(params["COMPASS_DEC"]), "COMPASS_DEC"
    else:
        decl, decl_source = 0.0, "none"
    bias0 = None
    if mag_source is not None and int(params.get("EKF2_MAGBIAS_ID", 0) or 0) != 0:
        b = tuple(float(params.get(f"EKF2_MAGBIAS_{a}", 0.0)) for a in "XYZ")
        if all(math.isfinite(v) for v in b) and any(v != 0.0 for v in b):
            bias0 = b
            notes.append("mag: PX4's saved hard iron EKF2_MAGBIAS_X/Y/Z "
                         f"({b[0]:.3f}, {b[1]:.3f}, {b[2]:.3f}) G starts the bias states")
    gh_t = gh_z = gh_s = None
    if position is not None:
        gh_t, gh_z, gh_s = gnss_height(flight, position)
        if gh_t is not None:
            gh_t = gh_t - t0
    ekf2 = {k: float(v) for k, v in params.items() if str(k).startswith("EKF2_")
            and isinstance(v, int | float)}
    return SensorInputs(
        t0=t0, t=trel, gyro=np.ascontiguousarray(gyr), accel=np.ascontiguousarray(acc),
        mag=mag, mag_mask=mag_mask, mag_source=mag_source, baro_t=baro_t, pressure_pa=pressure,
        velocity_t=vel_t, velocity_ned=vel, velocity_valid=vel_ok, velocity_sigma=vel_sigma,
        gyro_interval_mean=flight.format == "ulog", declination_rad=decl, notes=tuple(notes),
        declination_source=decl_source, earth_field=field, position=position,
        mag_bias0_gauss=bias0, gps_height_t=gh_t, gps_height_z=gh_z, gps_height_sigma=gh_s,
        gnss_velocity_t=None if gv_t is None else gv_t - t0, gnss_velocity_ned=gv,
        gnss_velocity_sigma=gv_s, ekf2_params=ekf2, t0_log=t0_log,
        clock_rate=1.0 if rate is None else rate)


def gnss_velocity(flight: FlightLike
                  ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """The receiver's velocity on its 3D fixes: times (the flight's time base), NED (M, 3)
    (vd NaN where the log has only ground speed and course, as GPS_RAW_INT: its decoder
    writes vd NaN and ``vel_valid`` 0) and the reported speed accuracy (M,), NaN where none;
    Nones without ten such fixes. A row with a down velocity that the receiver marks invalid
    (a ULog's ``vel_ned_valid`` 0) is left out whole."""
    if not flight.has("gps", "vn", "ve"):
        return None, None, None
    tg = _col(flight, "gps", "t")
    v = np.column_stack([_col(flight, "gps", c) if flight.has("gps", c) else
                         np.full(tg.shape, np.nan) for c in ("vn", "ve", "vd")])
    ok = np.isfinite(tg) & np.isfinite(v[:, 0]) & np.isfinite(v[:, 1])
    if flight.has("gps", "fix_type"):
        ok &= _col(flight, "gps", "fix_type") >= 3
    if flight.has("gps", "vel_valid"):
        ok &= (_col(flight, "gps", "vel_valid") > 0) | ~np.isfinite(v[:, 2])
    acc = (_col(flight, "gps", "speed_accuracy_m_s") if flight.has("gps", "speed_accuracy_m_s")
           else np.full(tg.shape, np.nan))
    acc = np.where(np.isfinite(acc) & (acc > 0), acc, np.nan)
    if np.count_nonzero(ok) < 10:
        return None, None, None
    tg, v, acc = _sorted_unique(tg[ok], v[ok], acc[ok])
    return tg, v, acc


def gnss_height(flight: FlightLike, origin: tuple[float, float, float]
                ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """The 3D fixes' height as NED down (m) about ``origin`` (WGS-84, pymap3d), with their
    times (the flight's time base) and vertical accuracy (epv, NaN where absent); Nones
    without two fixes. The height filters put them in the barometer's frame
    (:func:`gnss_heights_on_baro`)."""
    if not flight.has("gps", "alt_m"):
        return None, None, None
    lat, lon = _col(flight, "gps", "lat_deg"), _col(flight, "gps", "lon_deg")
    alt, tg = _col(flight, "gps", "alt_m"), _col(flight, "gps", "t")
    ok = (np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt) & np.isfinite(tg)
          & ((lat != 0) | (lon != 0)))
    if flight.has("gps", "fix_type"):
        ok &= _col(flight, "gps", "fix_type") >= 3
    epv = _col(flight, "gps", "epv_m") if flight.has("gps", "epv_m") else np.full(
        lat.shape, np.nan)
    if np.count_nonzero(ok) < 2:
        return None, None, None
    tg, lat, lon, alt, epv = monotonic(tg[ok], lat[ok], lon[ok], alt[ok], epv[ok])
    ned = geodetic_to_ned(lat, lon, alt, *origin)
    return tg, ned[:, 2], epv


def baro_heights(inputs: SensorInputs, altitude: AltitudeKfConfig
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    """The barometric heights (20) as NED z about the mean of the first
    ``altitude.init_samples`` readings, at the barometer's times; None without a barometer."""
    if inputs.pressure_pa is None or inputs.pressure_pa.size < 2:
        return None
    p = inputs.pressure_pa
    h_ref = -float(np.mean(baro_to_z(p[:max(1, altitude.init_samples)], altitude.p_sea)))
    return inputs.baro_t, baro_to_z(p, altitude.p_sea, h_ref)


def gnss_heights_on_baro(inputs: SensorInputs, baro: tuple[np.ndarray, np.ndarray] | None
                         ) -> np.ndarray | None:
    """The GNSS heights shifted into the barometer's frame: by the median of their difference
    over the first :data:`GNSS_HEIGHT_ORIGIN_S` of fixes (None without GNSS heights).

    Both are relative heights and the filters take them as one frame at the start. About the
    first fix alone, that fix's own error (about a metre vertically, on a 0.8 m epv) would put
    the frames that far apart, which the barometer's bias state then takes seconds to absorb
    (and the start of a comparison with a reference with it). The difference, not the heights,
    is averaged, so that a vehicle already climbing does not shift them. PX4 sets its GNSS
    height origin from its current height for the same reason."""
    if inputs.gps_height_t is None or inputs.gps_height_t.size < 2:
        return None
    z = inputs.gps_height_z
    if baro is None:
        return z
    bt, bz = baro
    tg = inputs.gps_height_t
    first = (tg <= tg[0] + GNSS_HEIGHT_ORIGIN_S) & (tg >= bt[0]) & (tg <= bt[-1])
    if not first.any():
        return z
    return z - float(np.median(z[first] - np.interp(tg[first], bt, bz)))


def first_fix(flight: FlightLike) -> tuple[tuple[float, float, float] | None, float | None]:
    """The first 3D GNSS fix: ((lat deg, lon deg, alt m), its UTC time in s or None), or
    (None, None). A fix is fix_type >= 3 (where the log says), finite and not (0, 0)."""
    if not flight.has("gps", "lat_deg", "lon_deg"):
        return None, None
    lat, lon = _col(flight, "gps", "lat_deg"), _col(flight, "gps", "lon_deg")
    alt = _col(flight, "gps", "alt_m") if flight.has("gps", "alt_m") else np.zeros(lat.shape)
    ok = np.isfinite(lat) & np.isfinite(lon) & ((lat != 0) | (lon != 0)) & (np.abs(lat) <= 90)
    if flight.has("gps", "fix_type"):
        ok &= _col(flight, "gps", "fix_type") >= 3
    k = np.flatnonzero(ok)
    if k.size == 0:
        return None, None
    i = int(k[0])
    a = float(alt[i]) if math.isfinite(alt[i]) else 0.0
    utc = None
    if flight.has("gps", "time_utc_s"):
        u = _col(flight, "gps", "time_utc_s")[k]
        u = u[np.isfinite(u) & (u > 1e9)]  # after 2001: a real date
        utc = float(u[0]) if u.size else None
    return (float(lat[i]), float(lon[i]), a), utc


def _euler_reference(flight: FlightLike, topic: str, t0: float
                     ) -> tuple[np.ndarray, np.ndarray] | None:
    if not flight.has(topic, "roll", "pitch", "yaw"):
        return None
    t = _col(flight, topic, "t")
    a = _xyz(flight, topic, ("roll", "pitch", "yaw"))
    ok = np.all(np.isfinite(a), axis=1) & np.isfinite(t)
    if np.count_nonzero(ok) < 2:
        return None
    tt, a = monotonic(t[ok], a[ok])
    return tt - t0, a


def _z_reference(flight: FlightLike, topic: str, column: str, sign: float, t0: float
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    if not flight.has(topic, column):
        return None
    t, z = _col(flight, topic, "t"), sign * _col(flight, topic, column)
    ok = np.isfinite(z) & np.isfinite(t)
    if np.count_nonzero(ok) < 2:
        return None
    tt, z = monotonic(t[ok], z[ok])
    return tt - t0, z


def references(flight: FlightLike, t0: float) -> dict[str, Reference]:
    """The references the flight has: "truth" (simulator: truth roll/pitch/yaw, z from
    -alt_m) and "onboard" (the vehicle's attitude, local_position z), by kind, on the clock
    :func:`on_vehicle_clock` chooses (as the inputs)."""
    flight = on_vehicle_clock(flight)
    out: dict[str, Reference] = {}
    for kind, att_topic, z_spec in (("truth", "truth", ("truth", "alt_m", -1.0)),
                                    ("onboard", "attitude", ("local_position", "z", 1.0))):
        att = _euler_reference(flight, att_topic, t0)
        zr = _z_reference(flight, *z_spec, t0)
        if att is None and zr is None:
            continue
        out[kind] = Reference(kind, *(att if att is not None else (None, None)),
                              *(zr if zr is not None else (None, None)))
    return out


def preferred_reference(refs: dict[str, Reference]) -> Reference | None:
    """Truth when the flight has it, else the vehicle's own estimate, else None."""
    for kind in ("truth", "onboard"):
        ref = refs.get(kind)
        if ref is not None and ref.angles is not None:
            return ref
    return refs.get("truth") or refs.get("onboard")


# --------------------------------------------------------------------------------------------
# Reruns
# --------------------------------------------------------------------------------------------
def rerun_full(inputs: SensorInputs, config: FullEkfConfig, use_mag: bool = True,
               use_velocity: bool = True) -> Rerun:
    """The full EKF with its innovations: :func:`analysis.estimators.full_ekf.run_full_ekf`
    on the flight's inputs."""
    cfg = replace(config, declination_rad=inputs.declination_rad) if (
        config.declination_rad == 0.0) else config
    if cfg.mag_bias0_gauss is None and inputs.mag_bias0_gauss is not None:
        cfg = replace(cfg, mag_bias0_gauss=inputs.mag_bias0_gauss)
    t = inputs.t
    have_mag = use_mag and inputs.mag is not None and bool(inputs.mag_mask.any())
    velocity = use_velocity and inputs.velocity_ned is not None
    res = run_full_ekf(
        cfg, t, inputs.gyro, inputs.accel, inputs.mag if have_mag else None,
        inputs.mag_mask if have_mag else None, store_cov=False,
        velocity_t=inputs.velocity_t if velocity else None,
        velocity_ned=inputs.velocity_ned if velocity else None,
        velocity_valid=inputs.velocity_valid if velocity else None,
        velocity_sigma=inputs.velocity_sigma, gyro_interval_mean=inputs.gyro_interval_mean,
        innovations=True)
    n = t.size
    aided = res.aided if res.aided is not None else np.zeros(n, dtype=bool)
    flying = (res.in_flight if res.in_flight is not None else np.zeros(n, dtype=bool)) & ~aided
    weighting = {"r_acc": float(np.mean(~aided & ~flying)) if n else 0.0,
                 "r_acc_aided": float(np.mean(aided)) if n else 0.0,
                 "r_acc_flight": float(np.mean(flying)) if n else 0.0}
    groups = {}
    for gname, innov, labels in (("accel", res.accel_innovations, ("f_x", "f_y", "f_z")),
                                 ("mag", res.mag_innovations, ("m_x", "m_y", "m_z"))):
        group = InnovationGroup.fused(gname, t, innov, labels)
        if group.t.size:
            groups[gname] = group
    notes = ([f"full EKF: {res.gaps} gaps in the IMU times (> {cfg.max_gap_s:g} s)"]
             if res.gaps else [])
    if not have_mag:
        notes.append("full EKF: no magnetometer, yaw from the gyro alone (starts at 0)")
    elif inputs.earth_field is not None and cfg.n_I is None and cfg.inclination_rad is None:
        measured = math.degrees(math.asin(max(-1.0, min(1.0, float(res.n_I[2])))))
        wmm = math.degrees(inputs.earth_field.inclination_rad)
        if abs(measured - wmm) > INCLINATION_MISMATCH_DEG:
            notes.append(f"mag: the field's inclination at rest is {measured:.1f} deg, the WMM's "
                         f"at the fix {wmm:.1f} deg: the magnetometer does not read the site's "
                         "field (calibration, mounting, or a simulator's own field), so the "
                         "heading against true north is uncertain")
    if "velocity" in res.inputs_used:
        notes.append(f"full EKF: velocity aiding on {100 * res.aided_fraction:.0f} % of the "
                     "samples")
    if res.in_flight is not None:
        notes.append(f"full EKF: unaided in flight (rotor vibration) on "
                     f"{100 * res.in_flight.mean():.0f} % of the samples: accelerometer R "
                     f"{cfg.r_acc_flight:g} (m/s^2)^2")
    return Rerun("full", t, res.angles, res.gyro_bias, None, None, None, groups,
                 res.inputs_used, tuple(notes), weighting)


def seed_measurement_rows(inputs: SensorInputs, config: SeedEkfConfig,
                           use_mag: bool = True) -> tuple[np.ndarray, np.ndarray, bool]:
    """y (N, 8) of (30) for the seed EKF, its x0, and whether the magnetometer is used.

    The magnetometer rows (phi_mag, theta_mag, N_z) are NaN where no fresh reading arrived
    (R is per reading); the calibration A of (27)-(28) is the alignment of the mean of the
    first ``mag_calibration_samples`` fresh readings (taken as level, at the start)."""
    n = inputs.samples
    have_mag = use_mag and inputs.mag is not None and bool(inputs.mag_mask.any())
    if have_mag:
        fresh = np.flatnonzero(inputs.mag_mask)
        n_cal = min(config.mag_calibration_samples, fresh.size)
        align = mag_level_alignment(inputs.mag[fresh[:n_cal]].mean(axis=0)) if n_cal else None
        mag = np.where(inputs.mag_mask[:, None], inputs.mag, inputs.mag[fresh[0]])
        y = seed_measurements(inputs.accel, inputs.gyro, mag, config.declination_rad,
                               config.g, align)
        y[~inputs.mag_mask, 5:8] = np.nan
        k0 = int(fresh[0])
        x0 = seed_initial_state(inputs.accel[k0], inputs.mag[k0], config.declination_rad)
    else:
        y = seed_measurements(inputs.accel, inputs.gyro, np.tile([1.0, 0.0, 0.0], (n, 1)),
                               config.declination_rad, config.g)
        y[:, 5:8] = np.nan
        f = inputs.accel[0]
        x0 = np.array([math.atan2(-f[1], -f[2]), math.atan2(f[0], math.hypot(f[1], f[2])),
                       0.0])
    if config.x0 is not None:
        x0 = np.asarray(config.x0, dtype=np.float64)
    return np.ascontiguousarray(y), x0, have_mag


def rerun_seed(inputs: SensorInputs, config: SeedEkfConfig, use_mag: bool = True) -> Rerun:
    """The seed EKF (27)-(32) with the innovations of its 5 informative rows."""
    if len(config.r) != 8 or len(config.q) != 3 or len(config.p0) != 3:
        raise ValueError("seed EKF configuration: q and p0 need 3 entries, r needs 8")
    cfg = replace(config, declination_rad=inputs.declination_rad) if (
        config.declination_rad == 0.0) else config
    y, x0, have_mag = seed_measurement_rows(inputs, cfg, use_mag)
    innov = Innovations.empty(inputs.samples, 5)
    X, _, _ = seed_ekf_run(
        x0, np.diag(np.asarray(cfg.p0, dtype=np.float64)), inputs.t, inputs.gyro, y,
        np.asarray(cfg.q, dtype=np.float64), np.asarray(cfg.r, dtype=np.float64),
        float(cfg.g), False, innov)
    groups = {"seed": InnovationGroup.fused(
        "seed", inputs.t, innov, ("a_x", "a_y", "phi_mag", "theta_mag", "N_z"))}
    used = ("gyro", "accel", "mag") if have_mag else ("gyro", "accel")
    notes = () if have_mag else ("seed EKF: no magnetometer: rows phi_mag, theta_mag, N_z "
                                 "not fused, yaw from the gyro alone",)
    return Rerun("seed", inputs.t, X, None, None, None, None, groups, used, notes)


def rerun_altitude(inputs: SensorInputs, config: AltitudeKfConfig
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, InnovationGroup]
                              ] | None:
    """The altitude KF over the barometer: (t, z, z_dot, {"baro": innovations}) or None
    without one."""
    if inputs.pressure_pa is None or inputs.pressure_pa.size < 2:
        return None
    res = run_altitude_kf(config, inputs.baro_t, inputs.pressure_pa, store_cov=False,
                          innovations=True)
    group = InnovationGroup.fused("baro", res.t, res.innovations, ("z",))
    return res.t, res.z, res.z_dot, {"baro": group}


AltitudeRun = tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, InnovationGroup]]


def rerun_height(inputs: SensorInputs, config: HeightKfConfig, altitude: AltitudeKfConfig,
                 use_velocity: bool = True) -> AltitudeRun | None:
    """The height filter (:mod:`analysis.estimators.height_kf`: barometer, GNSS height and
    the barometer's bias) where the flight has both, else None. The barometric z is (20)
    about the mean of the first ``altitude.init_samples`` readings, as the altitude KF's, and
    the GNSS heights are put in its frame (:func:`gnss_heights_on_baro`)."""
    baro = baro_heights(inputs, altitude)
    gnss_z = gnss_heights_on_baro(inputs, baro)
    if baro is None or gnss_z is None:
        return None
    bz = baro[1]
    vz_t = vz = None
    if use_velocity and inputs.velocity_ned is not None and inputs.velocity_valid is not None:
        ok = inputs.velocity_valid & np.isfinite(inputs.velocity_ned[:, 2])
        vz_t, vz = inputs.velocity_t[ok], inputs.velocity_ned[ok, 2]
    res = run_height_kf(config, inputs.baro_t, bz, inputs.gps_height_t, gnss_z,
                        inputs.gps_height_sigma, vz_t, vz)
    groups = {"baro": InnovationGroup.fused("baro", res.t, res.baro_innovations, ("z",)),
              "gps_height": InnovationGroup.fused("gps_height", res.gps_t,
                                                  res.gps_innovations, ("z",))}
    return res.t, res.z, res.z_dot, groups


def rerun(inputs: SensorInputs, estimator: str, configs: Configs | None = None,
          use_mag: bool = True, use_velocity: bool = True, altitude: bool = True) -> Rerun:
    """The attitude EKF ``estimator`` ("full" or "seed") and the altitude KF, or the INS EKF
    ("ins"), which estimates the height itself."""
    configs = configs or Configs()
    estimator = canonical_estimator(estimator)
    if estimator == INS:
        from replay.rerun_ins import rerun_ins  # it builds on this module's types

        return rerun_ins(inputs, configs.ins, configs.altitude, use_mag, use_velocity)
    if estimator == "full":
        res = rerun_full(inputs, configs.full, use_mag, use_velocity)
    elif estimator == "seed":
        res = rerun_seed(inputs, configs.seed, use_mag)
    else:
        raise ValueError(f"estimator {estimator!r}: expected one of {', '.join(ESTIMATORS)}")
    alt = None
    if altitude and estimator == "full":
        alt = rerun_height(inputs, configs.height, configs.altitude, use_velocity)
    if altitude and alt is None:
        alt = rerun_altitude(inputs, configs.altitude)
    if alt is None:
        notes = res.notes + (("altitude KF: no barometer in the log",) if altitude else ())
        return replace(res, notes=notes)
    zt, z, zd, groups = alt
    used = ("baro", "gps_height") if "gps_height" in groups else ("baro",)
    notes = res.notes + (("height: barometer with its bias on the GNSS height (WGS-84)",)
                         if "gps_height" in groups else ())
    return replace(res, z_t=zt, z=z, z_dot=zd, groups={**res.groups, **groups},
                   inputs_used=res.inputs_used + used, notes=notes)


def describe_inputs(inputs: SensorInputs) -> dict[str, Any]:
    """What the flight offered (for JSON and the report)."""
    def rate(t: np.ndarray | None) -> float | None:
        if t is None or t.size < 2 or t[-1] <= t[0]:
            return None
        return round(float((t.size - 1) / (t[-1] - t[0])), 2)

    mag_t = None if inputs.mag_mask is None else inputs.t[inputs.mag_mask]
    return {"imu_hz": rate(inputs.t), "mag_hz": rate(mag_t), "mag_source": inputs.mag_source,
            "baro_hz": rate(inputs.baro_t), "velocity_hz": rate(inputs.velocity_t),
            "gyro_interval_mean": inputs.gyro_interval_mean,
            "declination_deg": round(math.degrees(inputs.declination_rad), 3),
            "declination_source": inputs.declination_source,
            "inclination_deg": None if inputs.earth_field is None else round(
                math.degrees(inputs.earth_field.inclination_rad), 2),
            "position": None if inputs.position is None else [round(v, 6)
                                                              for v in inputs.position]}
