"""Aiding inputs for the full EKF, prepared from logged arrays (no file I/O here).

A multirotor's accelerometer reads the specific force ``f = S^T (a - g_NED)`` (17), not only
gravity: in a manoeuvre ``a != 0`` and an accelerometer-only tilt is off by about
``|a_horizontal| / g`` rad. Where a log carries a velocity in NED (PX4
``vehicle_local_position`` vx, vy, vz, or a GNSS ``vehicle_gps_position`` vel_n/e/d), its
derivative is the linear acceleration ``a`` that the full EKF's aided accelerometer update
takes out (:func:`analysis.estimators.full_ekf_updates.full_ekf_update_accel_aided`).

* :func:`monotonic`: time stamps sorted, repeated or backward ones dropped (logs with appended
  or out-of-order data, see the replay notes).
* :func:`hold_onto`: a slower topic (magnetometer) placed on the IMU time base: each reading
  goes to the first IMU sample at or after its own time stamp and is flagged fresh there.
* :func:`linear_accel_from_velocity`: a = dv/dt as the slope of a least-squares line through
  the velocity samples within +-window/2 of each velocity sample (a first-derivative
  Savitzky-Golay filter on irregular samples: zero phase, so no lag), linearly interpolated
  onto the IMU times, with the slope's variance for the EKF's R.
* :func:`earth_field_wmm`: the earth field (direction, declination, inclination, intensity)
  at a position and date from the World Magnetic Model (pygeomag), as PX4 looks it up from
  its GNSS position (EKF2_DECL_TYPE bit 0).
* :func:`geodetic_to_ned`: GNSS positions as NED metres about a reference point on the
  WGS-84 ellipsoid (pymap3d), for the height aiding (:mod:`.height_kf`).

Slope variance. With white velocity noise sigma_v per sample the least-squares slope has
variance ``sigma_v^2 / sum_i (t_i - t_mean)^2``. Its error is common to all accelerometer
samples fused within one window, so :func:`linear_accel_from_velocity` reports it multiplied
by the number of IMU samples per window (``window / dt_imu``): fused as white noise on each
sample, it then carries the information of one window, not of ``window / dt_imu`` of them.
Where the slope's standard deviation exceeds ``max_sigma`` (0.3 m/s^2, about 2 deg of tilt)
the derivative is not used: a hovering multirotor's own accelerations are smaller than that
most of the time, so assuming ``a = 0`` there is the better model (a 5 Hz GNSS velocity, for
one, gives a derivative good to only about 2 m/s^2: docs/lab-notes.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d
from pygeomag import GeoMag

VELOCITY_WINDOW_S = 0.5
VELOCITY_SIGMA = 0.02  # m/s per sample: PX4's local-position velocity (GNSS: ~0.1)
MAX_ACCEL_SIGMA = 0.3  # m/s^2: a noisier derivative is worse than assuming a = 0
MIN_POINTS = 3


def monotonic(t: np.ndarray, *columns: np.ndarray) -> tuple[np.ndarray, ...]:
    """Sort by time (stable) and drop samples whose time does not increase.

    Returns ``(t, *columns)`` with the same rows kept in each array."""
    t = np.asarray(t)
    order = np.argsort(t, kind="stable")
    ts = t[order]
    keep = np.ones(ts.shape[0], dtype=np.bool_)
    if ts.shape[0] > 1:
        keep[1:] = np.diff(ts) > 0
    return (ts[keep], *(np.asarray(c)[order][keep] for c in columns))


def hold_onto(t: np.ndarray, t_src: np.ndarray, values: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Place readings of a slower topic on the time base ``t`` (both increasing).

    Reading j goes to the first sample k with ``t[k] >= t_src[j]`` (when several land on the
    same k the last one wins); ``fresh[k]`` marks those samples. Returns ``(v (N, m), fresh
    (N,))``; ``v`` is held (zero-order hold) between fresh samples and zero before the
    first one."""
    t = np.asarray(t, dtype=np.float64)
    vals = np.asarray(values, dtype=np.float64)
    vals2 = vals.reshape(vals.shape[0], -1)
    n = t.shape[0]
    k = np.searchsorted(t, np.asarray(t_src, dtype=np.float64), side="left")
    inside = k < n
    fresh = np.zeros(n, dtype=np.bool_)
    fresh[k[inside]] = True
    src_at = np.full(n, -1, dtype=np.int64)
    np.maximum.at(src_at, k[inside], np.flatnonzero(inside))  # the last j wins on a shared k
    last = np.maximum.accumulate(src_at)
    out = np.zeros((n, vals2.shape[1]))
    have = last >= 0
    out[have] = vals2[last[have]]
    return out.reshape((n, *vals.shape[1:])), fresh


@dataclass(frozen=True)
class LinearAccel:
    """Linear acceleration on the IMU time base: ``a`` (N, 3) NED m/s^2, ``mask`` (N,) where
    it is known, ``var`` (N,) its variance per accelerometer sample ((m/s^2)^2, see the module
    docstring)."""

    a: np.ndarray
    mask: np.ndarray
    var: np.ndarray

    @property
    def fraction(self) -> float:
        return float(self.mask.mean()) if self.mask.size else 0.0


def linear_accel_from_velocity(
    t_vel: np.ndarray, v_ned: np.ndarray, t: np.ndarray, valid: np.ndarray | None = None,
    window_s: float = VELOCITY_WINDOW_S, sigma_v: float = VELOCITY_SIGMA,
    delay_s: float = 0.0, min_points: int = MIN_POINTS, max_sigma: float = MAX_ACCEL_SIGMA,
) -> LinearAccel:
    """``a = dv/dt`` on the IMU times ``t`` from velocity samples (``t_vel`` increasing, s;
    ``v_ned`` (M, 3) m/s; ``valid`` (M,) bool, default all).

    ``delay_s``: the velocity stamped ``t_vel`` describes the vehicle at ``t_vel - delay_s``
    (0 for PX4's ``timestamp_sample``). ``a`` is known (``mask``) on IMU samples lying between
    two usable velocity samples (a window with at least ``min_points`` valid samples and a
    slope standard deviation of at most ``max_sigma`` m/s^2, <= 0: no limit) that are at most
    one window apart; elsewhere (no velocity, invalid stretches, gaps) ``mask`` is False and
    ``a`` is 0."""
    t = np.asarray(t, dtype=np.float64)
    n = t.shape[0]
    none = LinearAccel(np.zeros((n, 3)), np.zeros(n, dtype=np.bool_), np.zeros(n))
    tv = np.asarray(t_vel, dtype=np.float64) - float(delay_s)
    v = np.asarray(v_ned, dtype=np.float64).reshape(-1, 3)
    ok = np.all(np.isfinite(v), axis=1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=np.bool_)
    tv, v = tv[ok], v[ok]
    m = tv.shape[0]
    if m < min_points or n == 0:
        return none
    half = 0.5 * float(window_s)
    lo = np.searchsorted(tv, tv - half, side="left")
    hi = np.searchsorted(tv, tv + half, side="right")
    tc = tv - tv[0]

    def csum(a: np.ndarray) -> np.ndarray:
        return np.concatenate([np.zeros((1, *a.shape[1:])), np.cumsum(a, axis=0)])

    s1, st, stt = csum(np.ones(m)), csum(tc), csum(tc * tc)
    sv, stv = csum(v), csum(tc[:, None] * v)
    cnt = s1[hi] - s1[lo]
    w_t, w_tt = st[hi] - st[lo], stt[hi] - stt[lo]
    w_v, w_tv = sv[hi] - sv[lo], stv[hi] - stv[lo]
    sxx = w_tt - w_t * w_t / np.maximum(cnt, 1.0)  # sum (t - t_mean)^2 in the window
    good = (cnt >= min_points) & (sxx > 1e-12)
    if max_sigma > 0.0:
        good &= sigma_v * sigma_v <= max_sigma * max_sigma * np.where(good, sxx, 0.0)
    if np.count_nonzero(good) < 2:
        return none
    # least-squares slope (dv/dt) and its variance sigma_v^2 / sxx
    slope = (w_tv[good] - w_t[good, None] * w_v[good] / cnt[good, None]) / sxx[good, None]
    var = sigma_v * sigma_v / sxx[good]
    tg = tv[good]
    a = np.column_stack([np.interp(t, tg, slope[:, i]) for i in range(3)])
    var_t = np.interp(t, tg, var)
    # known between two usable samples at most one window apart
    k = np.clip(np.searchsorted(tg, t, side="right"), 1, tg.shape[0] - 1)
    mask = (t >= tg[0]) & (t <= tg[-1]) & (tg[k] - tg[k - 1] <= float(window_s) + 1e-9)
    dt = np.diff(t)
    dt_imu = float(np.median(dt)) if dt.size else 0.0
    per_window = max(1.0, float(window_s) / dt_imu) if dt_imu > 0.0 else 1.0
    a[~mask] = 0.0
    var_t = np.where(mask, var_t * per_window, 0.0)
    return LinearAccel(a=a, mask=mask, var=var_t)


# --------------------------------------------------------------------------------------------
# Earth field (World Magnetic Model) and geodesy
# --------------------------------------------------------------------------------------------
#: The WMM coefficient files pygeomag ships, by epoch (each valid for five years).
WMM_MODELS = ((2010.0, "wmm/WMM_2010.COF"), (2015.0, "wmm/WMM_2015v2.COF"),
              (2020.0, "wmm/WMM_2020.COF"), (2025.0, "wmm/WMM_2025.COF"))
#: Used when the log has no date (no GNSS time): the newest model at its epoch. Secular
#: variation is at most a few tenths of a degree per year at mid latitudes.
WMM_DEFAULT_YEAR = 2025.0


@dataclass(frozen=True)
class EarthField:
    """The earth field at a site: ``n_I`` (3,) unit vector in NED; declination (positive
    east) and inclination (positive down) in rad; total intensity in gauss; the model
    (file) and the decimal year used."""

    n_I: np.ndarray
    declination_rad: float
    inclination_rad: float
    total_gauss: float
    model: str
    year: float

    @property
    def ned_gauss(self) -> np.ndarray:
        return self.n_I * self.total_gauss


def decimal_year(unix_s: float) -> float:
    """A UNIX time (s) as a decimal year (days / 365.25 from 1970: ample for the field)."""
    return 1970.0 + float(unix_s) / (365.25 * 86400.0)


def earth_field_wmm(lat_deg: float, lon_deg: float, alt_m: float = 0.0,
                    year: float | None = None) -> EarthField:
    """The WMM field at a geodetic position (alt above the ellipsoid or MSL, m: the
    difference is far below the model's error) and decimal ``year`` (None:
    :data:`WMM_DEFAULT_YEAR`). The model is the one whose five years hold the date, else the
    nearest (extrapolated with its secular variation)."""
    yr = WMM_DEFAULT_YEAR if year is None or not math.isfinite(year) else float(year)
    model = WMM_MODELS[0][1]
    for epoch, name in WMM_MODELS:
        if yr >= epoch:
            model = name
    res = GeoMag(coefficients_file=model).calculate(
        glat=float(lat_deg), glon=float(lon_deg), alt=float(alt_m) / 1000.0, time=yr,
        allow_date_outside_lifespan=True)
    d, i = math.radians(res.d), math.radians(res.i)
    n_I = np.array([math.cos(i) * math.cos(d), math.cos(i) * math.sin(d), math.sin(i)])
    return EarthField(n_I, d, i, float(res.f) * 1e-5, model.split("/")[-1], yr)  # nT -> G


def geodetic_to_ned(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray,
                    lat0_deg: float, lon0_deg: float, alt0_m: float) -> np.ndarray:
    """Geodetic positions (deg, deg, m) as NED metres (N, 3) about (lat0, lon0, alt0) on the
    WGS-84 ellipsoid (pymap3d.geodetic2ned: the earth's curvature kept, so a GNSS height is
    not bent by a flat-earth approximation over long legs)."""
    n, e, d = pymap3d.geodetic2ned(np.asarray(lat_deg, dtype=np.float64),
                                   np.asarray(lon_deg, dtype=np.float64),
                                   np.asarray(alt_m, dtype=np.float64),
                                   float(lat0_deg), float(lon0_deg), float(alt0_m))
    return np.column_stack([np.atleast_1d(n), np.atleast_1d(e), np.atleast_1d(d)])
