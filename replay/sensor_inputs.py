"""A flight's sensors as the estimators' inputs (``aliv estimate``, ``aliv tune``).

A :class:`~flightdata.flight.Flight` (topics of :mod:`flightdata.schema`) is turned into
:class:`~analysis.estimators.inputs.SensorInputs` (:func:`sensor_inputs`), which every
registered estimator reruns on (:func:`analysis.estimators.offline.rerun`); the references
they are compared with are :mod:`replay.references`'.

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
from dataclasses import dataclass

import numpy as np

from analysis.estimators.aiding import (
    EarthField,
    decimal_year,
    earth_field_wmm,
    geodetic_to_ned,
    hold_onto,
)
from analysis.estimators.aiding import monotonic as _sorted_unique
from analysis.estimators.inputs import (
    LOGGED_AID_OF_SOURCE,
    SIGMA_LOCAL_POSITION,
    LoggedAid,
    SensorInputs,
)
from flightdata import schema
from flightdata.flight import FlightLike, JsonValue
from replay.columns import column, first_columns, monotonic, stacked
from replay.reference_sources import onboard_fused
from replay.vehicle_clock import on_vehicle_clock

SIGMA_GNSS = 0.1  # m/s: a receiver's velocity where it reports no accuracy
MIN_VELOCITY_RATE_HZ = 2.0
ACC = ("accel_x", "accel_y", "accel_z")
GYRO = ("gyro_x", "gyro_y", "gyro_z")
MAG = ("mag_x", "mag_y", "mag_z")


class MissingSensors(ValueError):
    """The flight lacks what an estimator needs; the message is one line naming the topics."""


@dataclass(frozen=True)
class _Imu:
    """The IMU rows kept: times (on the samples' clock), accelerometer, gyroscope."""

    t: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray


def _imu(flight: FlightLike, label: str, notes: list[str]) -> _Imu:
    """The IMU's SI rows with both sensors finite (RAW_IMU counts out; of several instances
    the one with the most rows), in time order."""
    if not flight.has("imu", *ACC, *GYRO):
        have = sorted(flight.topics)
        raise MissingSensors(
            f"{label}missing topics: imu ({', '.join(ACC + GYRO)}) - the attitude EKF needs "
            f"the accelerometer and gyroscope; the log has {', '.join(have) or 'no topics'}")
    t = column(flight, "imu", "t")
    acc, gyr = stacked(flight, "imu", ACC), stacked(flight, "imu", GYRO)
    keep = np.all(np.isfinite(acc), axis=1) & np.all(np.isfinite(gyr), axis=1) & np.isfinite(t)
    if flight.has("imu", "raw_counts"):
        raw = column(flight, "imu", "raw_counts") == 1
        if np.any(raw & keep):
            notes.append(f"imu: {int(np.sum(raw & keep))} rows of RAW_IMU counts left out")
        keep &= ~raw
    if flight.has("imu", "imu_id") and np.any(keep):
        ids = column(flight, "imu", "imu_id")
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
    rows = np.flatnonzero(keep)
    ts, acc, gyr, rows = monotonic(t[rows], acc[rows], gyr[rows], rows)
    return _Imu(ts, acc, gyr)


def _magnetometer(flight: FlightLike, trel: np.ndarray, t0: float, notes: list[str]
                  ) -> tuple[np.ndarray | None, np.ndarray | None, str | None]:
    """The magnetometer held on the IMU times, its fresh samples and its source: the mag
    topic, else imu's columns; a held reading (repeated exactly) is not a new one."""
    mag = mag_mask = mag_source = None
    mag_cols = first_columns(flight, "mag", MAG, ("x", "y", "z"))
    if mag_cols is not None:
        tm, m = column(flight, "mag", "t"), stacked(flight, "mag", mag_cols)
        mag_source = "mag"
        if flight.has("mag", "mag_id"):
            ids = column(flight, "mag", "mag_id")
            vals, counts = np.unique(ids[np.isfinite(ids)], return_counts=True)
            if vals.size > 1:
                sel = ids == vals[np.argmax(counts)]
                tm, m = tm[sel], m[sel]
                notes.append(f"mag: {vals.size} instances, using mag_id "
                             f"{vals[np.argmax(counts)]:g}")
        calibrated = (column(flight, "mag", "calibrated") if flight.has("mag", "calibrated")
                      else np.zeros(0))
        said = calibrated[np.isfinite(calibrated)]  # NaN: the log does not say
        if said.size and np.max(said) == 0:
            notes.append("mag: raw sensor output (not calibrated): heading and the full EKF's "
                         "use of it suffer from hard/soft-iron offsets")
    elif flight.has("imu", *MAG):
        tm, m = column(flight, "imu", "t"), stacked(flight, "imu", MAG)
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
    return mag, mag_mask, mag_source


def _barometer(flight: FlightLike, t0: float, notes: list[str]
               ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The barometer's fresh, plausible pressures: ``baro``, else imu's."""
    for topic in ("baro", "imu"):
        if flight.has(topic, "pressure_pa"):
            p = column(flight, topic, "pressure_pa")
            tb = column(flight, topic, "t")
            ok = np.isfinite(p) & (p > 1000.0) & (p < 2.0e5) & np.isfinite(tb)
            if np.count_nonzero(ok) >= 2:
                tb, p = monotonic(tb[ok], p[ok])
                if p.shape[0] > 1:
                    fresh = np.concatenate([[True], np.diff(p) != 0])
                    tb, p = tb[fresh], p[fresh]
                return tb - t0, p
            if np.any(np.isfinite(p)):
                notes.append(f"{topic}.pressure_pa: no plausible values (0 or absent)")
    return None, None


@dataclass(frozen=True)
class _Velocity:
    """The aiding velocity (times from t0, NED, valid) and its sigma per sample."""

    t: np.ndarray | None = None
    ned: np.ndarray | None = None
    valid: np.ndarray | None = None
    sigma: float = SIGMA_LOCAL_POSITION


def _aiding_velocity(flight: FlightLike, t0: float, gnss: tuple[np.ndarray | None, ...],
                     notes: list[str]) -> _Velocity:
    """The velocity for aiding: local_position where its validity says so, else the GNSS
    receiver's where it gives a down velocity at >= :data:`MIN_VELOCITY_RATE_HZ`."""
    if flight.has("local_position", "vx", "vy", "vz"):
        tv = column(flight, "local_position", "t")
        v = stacked(flight, "local_position", ("vx", "vy", "vz"))
        ok = np.all(np.isfinite(v), axis=1)
        for key in ("v_xy_valid", "v_z_valid"):
            if flight.has("local_position", key):
                flag = column(flight, "local_position", key)
                ok &= np.where(np.isfinite(flag), flag > 0, True)
        tv, v, ok = monotonic(tv, v, ok)
        if ok.any():
            return _Velocity(tv - t0, v, ok)
        notes.append("local_position: velocity never valid (not used for aiding)")
    gv_t, gv, gv_s = gnss
    if gv_t is not None:  # the receiver's, where it gives a down velocity
        down = np.isfinite(gv[:, 2])
        tok = gv_t[down]
        rate = (tok.size - 1) / (tok[-1] - tok[0]) if tok.size > 2 and tok[-1] > tok[0] else 0.0
        if rate >= MIN_VELOCITY_RATE_HZ:
            good = gv_s[down]
            good = good[np.isfinite(good)]
            sigma = float(np.median(good)) if good.size else SIGMA_GNSS
            notes.append(f"velocity aiding from the GNSS velocity ({sigma:.2f} m/s)")
            return _Velocity(tok - t0, gv[down], np.ones(tok.size, dtype=bool), sigma)
    return _Velocity()


def _earth_field(flight: FlightLike, position: tuple[float, float, float] | None,
                 utc: float | None, notes: list[str]
                 ) -> tuple[EarthField | None, float, str]:
    """The World Magnetic Model's field at the first fix, and the declination with its
    source: the WMM's unless EKF2_DECL_TYPE clears bit 0, else EKF2_MAG_DECL or COMPASS_DEC,
    else 0."""
    params = flight.parameters or {}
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
        return field, field.declination_rad, "wmm"
    if "EKF2_MAG_DECL" in params:
        return field, math.radians(float(params["EKF2_MAG_DECL"])), "EKF2_MAG_DECL"
    if "COMPASS_DEC" in params:
        return field, float(params["COMPASS_DEC"]), "COMPASS_DEC"
    return field, 0.0, "none"


def _saved_mag_bias(params: dict[str, float], notes: list[str]
                    ) -> tuple[float, float, float] | None:
    """PX4 1.11-1.12's learned hard iron, saved as EKF2_MAGBIAS_X/Y/Z."""
    if int(params.get("EKF2_MAGBIAS_ID", 0) or 0) == 0:
        return None
    b = tuple(float(params.get(f"EKF2_MAGBIAS_{a}", 0.0)) for a in "XYZ")
    if all(math.isfinite(v) for v in b) and any(v != 0.0 for v in b):
        notes.append("mag: PX4's saved hard iron EKF2_MAGBIAS_X/Y/Z "
                     f"({b[0]:.3f}, {b[1]:.3f}, {b[2]:.3f}) G starts the bias states")
        return b
    return None


def sensor_inputs(flight: FlightLike, name: str = "") -> SensorInputs:
    """The estimators' inputs from a flight (module docstring); MissingSensors without an
    IMU."""
    label = f"{name}: " if name else ""
    notes: list[str] = []
    flight = on_vehicle_clock(flight)  # every time below on the clock the samples were taken on
    rate = getattr(flight, "clock_rate", None)
    imu = _imu(flight, label, notes)
    if rate is not None:
        notes.append(f"time: the vehicle's boot clock ran {rate:.2f} times the recording's "
                     "(a simulator faster or slower than real time): the estimators read the "
                     "boot clock")
    t0 = float(imu.t[0])
    trel = imu.t - t0
    t0_log = None if rate is None else flight.log_time(t0)  # on the log's own time base
    mag, mag_mask, mag_source = _magnetometer(flight, trel, t0, notes)
    baro_t, pressure = _barometer(flight, t0, notes)
    gv_t, gv, gv_s = gnss_velocity(flight)
    velocity = _aiding_velocity(flight, t0, (gv_t, gv, gv_s), notes)
    params = flight.parameters or {}
    position, utc = first_fix(flight)
    field, decl, decl_source = _earth_field(flight, position, utc, notes)
    bias0 = _saved_mag_bias(params, notes) if mag_source is not None else None
    gh_t = gh_z = gh_s = None
    if position is not None:
        gh_t, gh_z, gh_s = gnss_height(flight, position)
        if gh_t is not None:
            gh_t = gh_t - t0
    ekf2 = {k: float(v) for k, v in params.items() if str(k).startswith("EKF2_")
            and isinstance(v, int | float)}
    return SensorInputs(
        t0=t0, t=trel, gyro=np.ascontiguousarray(imu.gyro), accel=np.ascontiguousarray(imu.accel),
        mag=mag, mag_mask=mag_mask, mag_source=mag_source, baro_t=baro_t, pressure_pa=pressure,
        velocity_t=velocity.t, velocity_ned=velocity.ned, velocity_valid=velocity.valid,
        velocity_sigma=velocity.sigma, gyro_interval_mean=flight.format == "ulog",
        declination_rad=decl, notes=tuple(notes), declination_source=decl_source,
        earth_field=field, position=position, mag_bias0_gauss=bias0, gps_height_t=gh_t,
        gps_height_z=gh_z, gps_height_sigma=gh_s,
        gnss_velocity_t=None if gv_t is None else gv_t - t0, gnss_velocity_ned=gv,
        gnss_velocity_sigma=gv_s, ekf2_params=ekf2, t0_log=t0_log,
        clock_rate=1.0 if rate is None else rate, logged_aid=logged_aid(flight, t0),
        onboard_fused=onboard_fused(flight))


def logged_aid(flight: FlightLike, t0: float) -> dict[str, LoggedAid]:
    """The observations the vehicle's EKF logged it fused from the sources aliv's INS EKF can
    take from a log (topics ``aid_<name>``: external vision, a GNSS heading, a range finder),
    at their sample times from ``t0``; a source with no finite observation is left out."""
    dims = {name: dim for name, dim, _, _ in schema.AID_SOURCES}
    out: dict[str, LoggedAid] = {}
    for name in sorted(set(LOGGED_AID_OF_SOURCE.values())):
        topic = f"{schema.AID_TOPIC_PREFIX}{name}"
        axes = schema.aid_columns(dims[name])
        if not flight.has(topic, "t", *(f"observation{a}" for a in axes)):
            continue
        t = column(flight, topic, "t")
        obs = np.column_stack([column(flight, topic, f"observation{a}") for a in axes])
        var = np.column_stack([column(flight, topic, f"observation_variance{a}") for a in axes])
        fused = (column(flight, topic, "fused") > 0.5 if flight.has(topic, "fused")
                 else np.ones(t.shape, dtype=bool))
        ok = np.isfinite(t) & np.all(np.isfinite(obs), axis=1) & np.all(var > 0, axis=1)
        if np.count_nonzero(ok) < 2:
            continue
        t, obs, var, fused = _sorted_unique(t[ok], obs[ok], var[ok], fused[ok])
        out[name] = LoggedAid(t - t0, obs, var, fused)
    return out


def gnss_velocity(flight: FlightLike
                  ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """The receiver's velocity on its 3D fixes: times (the flight's time base), NED (M, 3)
    (vd NaN where the log has only ground speed and course, as GPS_RAW_INT: its decoder
    writes vd NaN and ``vel_valid`` 0) and the reported speed accuracy (M,), NaN where none;
    Nones without ten such fixes. A row with a down velocity that the receiver marks invalid
    (a ULog's ``vel_ned_valid`` 0) is left out whole."""
    if not flight.has("gps", "vn", "ve"):
        return None, None, None
    tg = column(flight, "gps", "t")
    v = np.column_stack([column(flight, "gps", c) if flight.has("gps", c) else
                         np.full(tg.shape, np.nan) for c in ("vn", "ve", "vd")])
    ok = np.isfinite(tg) & np.isfinite(v[:, 0]) & np.isfinite(v[:, 1])
    if flight.has("gps", "fix_type"):
        ok &= column(flight, "gps", "fix_type") >= 3
    if flight.has("gps", "vel_valid"):
        ok &= (column(flight, "gps", "vel_valid") > 0) | ~np.isfinite(v[:, 2])
    acc = (column(flight, "gps", "speed_accuracy_m_s") if flight.has("gps", "speed_accuracy_m_s")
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
    lat, lon = column(flight, "gps", "lat_deg"), column(flight, "gps", "lon_deg")
    alt, tg = column(flight, "gps", "alt_m"), column(flight, "gps", "t")
    ok = (np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt) & np.isfinite(tg)
          & ((lat != 0) | (lon != 0)))
    if flight.has("gps", "fix_type"):
        ok &= column(flight, "gps", "fix_type") >= 3
    epv = column(flight, "gps", "epv_m") if flight.has("gps", "epv_m") else np.full(
        lat.shape, np.nan)
    if np.count_nonzero(ok) < 2:
        return None, None, None
    tg, lat, lon, alt, epv = monotonic(tg[ok], lat[ok], lon[ok], alt[ok], epv[ok])
    ned = geodetic_to_ned(lat, lon, alt, *origin)
    return tg, ned[:, 2], epv


def first_fix(flight: FlightLike) -> tuple[tuple[float, float, float] | None, float | None]:
    """The first 3D GNSS fix: ((lat deg, lon deg, alt m), its UTC time in s or None), or
    (None, None). A fix is fix_type >= 3 (where the log says), finite and not (0, 0)."""
    if not flight.has("gps", "lat_deg", "lon_deg"):
        return None, None
    lat, lon = column(flight, "gps", "lat_deg"), column(flight, "gps", "lon_deg")
    alt = column(flight, "gps", "alt_m") if flight.has("gps", "alt_m") else np.zeros(lat.shape)
    ok = np.isfinite(lat) & np.isfinite(lon) & ((lat != 0) | (lon != 0)) & (np.abs(lat) <= 90)
    if flight.has("gps", "fix_type"):
        ok &= column(flight, "gps", "fix_type") >= 3
    k = np.flatnonzero(ok)
    if k.size == 0:
        return None, None
    i = int(k[0])
    a = float(alt[i]) if math.isfinite(alt[i]) else 0.0
    utc = None
    if flight.has("gps", "time_utc_s"):
        u = column(flight, "gps", "time_utc_s")[k]
        u = u[np.isfinite(u) & (u > 1e9)]  # after 2001: a real date
        utc = float(u[0]) if u.size else None
    return (float(lat[i]), float(lon[i]), a), utc


def describe_inputs(inputs: SensorInputs) -> dict[str, JsonValue]:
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
