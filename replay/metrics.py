"""Estimates against a reference: RMSE, maximum error, lag, and the summary of a rerun.

* Attitude: compared at the sparser of the two time bases: at the reference's own samples,
  the estimate (continuous, yaw unwrapped) interpolated linearly onto them, when the
  reference is the slower (the usual case: a 20-50 Hz estimate against a 200-250 Hz IMU);
  else at the estimate's times, the reference's Euler angles turned into quaternions and
  interpolated (:func:`analysis.estimators.attitude_compare.interp_quaternions`, so yaw wraps
  and hemisphere flips are handled). Errors in degrees, yaw wrapped to [-180, 180).
  Compared on the overlap of the two spans minus the convergence window of
  :mod:`analysis.estimators.attitude_compare` (``min(5 s, 20 %)`` of the overlap) unless an
  explicit window is given (the held-back part of ``aliv tune``).
* Altitude: both the altitude KF's z and the reference's z (local_position z; truth: -alt_m)
  are relative altitudes with their own origins: the reference is shifted by the median of
  (z_est - z_ref) over the first second of the compared window (on the tuning windows: the
  same shift).
* Lag: the time shift ``tau`` minimising the RMSE of ``est(t) - ref(t - tau)`` over
  +-``MAX_LAG_S`` (10 ms grid, then 1 ms around the best, then a parabola through the three
  best points), on at most ``LAG_SAMPLES`` evenly spaced samples. Positive: the estimate is
  late. None when the best shift is at the edge of the range or the reference hardly moves
  (standard deviation below ``MIN_MOTION``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.estimators.attitude_compare import (
    CONVERGE_FRACTION,
    CONVERGE_S,
    interp_quaternions,
)
from analysis.estimators.results import Rerun
from analysis.model.frames import euler_to_quaternion, quaternion_to_euler, wrap_angle
from replay.consistency import NisStats, nis_stats, pooled_inside, rounded
from replay.references import Reference

ANGLES = ("roll", "pitch", "yaw")
MAX_LAG_S = 0.5
LAG_SAMPLES = 2000
MIN_MOTION = {"angle": math.radians(0.5), "z": 0.1}
ALIGN_S = 1.0


def euler_to_quat(angles: np.ndarray) -> np.ndarray:
    """Rows [phi, theta, psi] (..., 3) as [w, x, y, z] (..., 4): only the layout of the
    reference's angle table; the conversion is :func:`analysis.model.frames.euler_to_quaternion`.
    """
    a = np.asarray(angles, dtype=np.float64)
    return euler_to_quaternion(a[..., 0], a[..., 1], a[..., 2])


def reference_on(t: np.ndarray, ref: Reference) -> np.ndarray:
    """The reference attitude on times t (N, 3) rad (NaN outside its span)."""
    out = np.full((t.shape[0], 3), np.nan)
    if ref.angles is None or ref.t is None:
        return out
    inside = (t >= ref.t[0]) & (t <= ref.t[-1])
    if inside.any():
        q = interp_quaternions(ref.t, euler_to_quat(ref.angles), t[inside])
        out[inside] = quaternion_to_euler(q)
    return out


def compared_window(t: np.ndarray, t_ref: np.ndarray) -> tuple[float, float]:
    """Overlap of two spans minus the convergence window."""
    t0, t1 = max(t[0], t_ref[0]), min(t[-1], t_ref[-1])
    return t0 + min(CONVERGE_S, CONVERGE_FRACTION * max(0.0, t1 - t0)), t1


@dataclass(frozen=True)
class Errors:
    """RMSE, maximum |error| and mean error per channel, over ``n`` samples of
    [t_from, t_to]; lag_ms per channel (None where undefined)."""

    rmse: np.ndarray
    max_abs: np.ndarray
    mean: np.ndarray
    n: int
    t_from: float
    t_to: float
    lag_ms: tuple[float | None, ...]

    @property
    def roll(self) -> float:
        return float(self.rmse[0])

    @property
    def pitch(self) -> float:
        return float(self.rmse[1])


def _lag(t: np.ndarray, est: np.ndarray, t_ref: np.ndarray, ref: np.ndarray, wrap: bool,
         min_motion: float) -> float | None:
    """Lag (ms) of est against ref (module docstring); est at times t, ref (unwrapped) at
    t_ref."""
    if t.size < 10:
        return None
    inside = np.flatnonzero((t_ref >= t[0] - 2 * MAX_LAG_S) & (t_ref <= t[-1] + 2 * MAX_LAG_S))
    if inside.size < 3:
        return None
    t_ref, ref = t_ref[inside[0]:inside[-1] + 1], ref[inside[0]:inside[-1] + 1]
    if np.std(ref) < min_motion:
        return None
    k = np.linspace(0, t.size - 1, min(LAG_SAMPLES, t.size)).astype(np.int64)
    ts, es = t[k], est[k]

    def cost(tau: float) -> float:
        tt = ts - tau
        ok = (tt >= t_ref[0]) & (tt <= t_ref[-1])
        if np.count_nonzero(ok) < 10:
            return math.inf
        d = es[ok] - np.interp(tt[ok], t_ref, ref)
        if wrap:
            d = (d + math.pi) % (2.0 * math.pi) - math.pi
        return float(np.mean(d * d))

    coarse = np.arange(-MAX_LAG_S, MAX_LAG_S + 1e-9, 0.01)
    c = np.array([cost(x) for x in coarse])
    i = int(np.argmin(c))
    if i in (0, coarse.size - 1) or not math.isfinite(c[i]):
        return None
    fine = coarse[i] + np.arange(-0.01, 0.0101, 0.001)
    f = np.array([cost(x) for x in fine])
    j = int(np.argmin(f))
    best = fine[j]
    if 0 < j < fine.size - 1:
        a, b, cc = f[j - 1], f[j], f[j + 1]
        den = a - 2 * b + cc
        if den > 0:
            best += 0.001 * 0.5 * (a - cc) / den
    return round(float(1000.0 * best), 1)


def attitude_errors(res: Rerun, ref: Reference, window: tuple[float, float] | None = None,
                    lags: bool = True) -> Errors | None:
    """Roll, pitch, yaw errors (deg, yaw wrapped) of the rerun against the reference (and
    the lags, unless ``lags`` is False: None)."""
    if ref.angles is None or ref.t is None:
        return None
    t0, t1 = window if window is not None else compared_window(res.t, ref.t)
    t0, t1 = max(t0, ref.t[0]), min(t1, ref.t[-1])
    sel = np.flatnonzero((res.t >= t0) & (res.t <= t1))
    if sel.size == 0:
        return None
    ts = res.t[sel]
    est = res.angles[sel]
    rsel = np.flatnonzero((ref.t >= t0) & (ref.t <= t1))
    if 2 <= rsel.size < sel.size:  # the sparser times: the reference's own samples
        tr = ref.t[rsel]
        est_on = np.column_stack([np.interp(tr, ts, est[:, i]) for i in range(3)])
        err = np.degrees(est_on - ref.angles[rsel])
        n = int(rsel.size)
    else:
        err = np.degrees(est - reference_on(ts, ref))
        n = int(sel.size)
    err[:, 2] = wrap_angle(err[:, 2], 180.0)
    lag_ms: tuple[float | None, ...] = (None, None, None)
    if lags:
        ref_unwrapped = ref.angles.copy()
        ref_unwrapped[:, 2] = np.unwrap(ref_unwrapped[:, 2])
        lag_ms = tuple(_lag(ts, est[:, i], ref.t, ref_unwrapped[:, i], i == 2,
                            MIN_MOTION["angle"]) for i in range(3))
    return Errors(np.sqrt(np.mean(err**2, axis=0)), np.max(np.abs(err), axis=0),
                  err.mean(axis=0), n, float(t0), float(t1), lag_ms)


def altitude_offset(z_t: np.ndarray, z: np.ndarray, ref: Reference, t_from: float) -> float:
    """Shift added to the reference z: median of (z_est - z_ref) over ALIGN_S from t_from."""
    sel = (z_t >= t_from) & (z_t <= t_from + ALIGN_S)
    if np.count_nonzero(sel) < 1:
        sel = z_t >= t_from
    zr = np.interp(z_t[sel], ref.z_t, ref.z)
    return float(np.median(z[sel] - zr)) if zr.size else 0.0


def altitude_errors(res: Rerun, ref: Reference, window: tuple[float, float] | None = None,
                    align_from: float | None = None, lags: bool = True
                    ) -> tuple[Errors, float] | None:
    """Altitude errors (m) of the altitude KF against the reference, and the shift used."""
    if res.z is None or ref.z is None or ref.z_t is None:
        return None
    t0, t1 = window if window is not None else compared_window(res.z_t, ref.z_t)
    t0, t1 = max(t0, ref.z_t[0]), min(t1, ref.z_t[-1])
    sel = (res.z_t >= t0) & (res.z_t <= t1)
    if not sel.any():
        return None
    offset = altitude_offset(res.z_t, res.z, ref, t0 if align_from is None else align_from)
    ts, zs = res.z_t[sel], res.z[sel]
    err = zs - (np.interp(ts, ref.z_t, ref.z) + offset)
    lag = _lag(ts, zs, ref.z_t, ref.z + offset, False, MIN_MOTION["z"]) if lags else None
    return (Errors(np.array([math.sqrt(np.mean(err**2))]), np.array([np.max(np.abs(err))]),
                   np.array([err.mean()]), int(sel.sum()), float(t0), float(t1), (lag,)),
            offset)


@dataclass(frozen=True)
class Summary:
    """The figures of one rerun on one window (the JSON of ``aliv estimate``)."""

    reference: str | None
    attitude: Errors | None
    altitude: Errors | None
    altitude_offset_m: float | None
    nis: dict[str, NisStats]
    samples: int

    @property
    def roll_pitch_rmse_deg(self) -> float | None:
        """sqrt((RMSE_roll^2 + RMSE_pitch^2) / 2): the RMS of the roll and pitch errors
        pooled (the reference objective of ``aliv tune``)."""
        if self.attitude is None:
            return None
        return float(math.sqrt(0.5 * (self.attitude.rmse[0] ** 2 + self.attitude.rmse[1] ** 2)))

    def as_json(self) -> dict:
        att, alt = self.attitude, self.altitude
        pooled = pooled_inside(list(self.nis.values()))
        return {
            "samples": self.samples,
            "reference": self.reference,
            "attitude_rmse_deg": None if att is None else {
                a: rounded(att.rmse[i]) for i, a in enumerate(ANGLES)},
            "altitude_rmse_m": None if alt is None else rounded(alt.rmse[0]),
            "nis_inside_95": rounded(pooled),
            "attitude_max_deg": None if att is None else {
                a: rounded(att.max_abs[i]) for i, a in enumerate(ANGLES)},
            "attitude_mean_deg": None if att is None else {
                a: rounded(att.mean[i]) for i, a in enumerate(ANGLES)},
            "roll_pitch_rmse_deg": rounded(self.roll_pitch_rmse_deg),
            "altitude_max_m": None if alt is None else rounded(alt.max_abs[0]),
            "altitude_offset_m": rounded(self.altitude_offset_m),
            "lag_ms": {**({a: att.lag_ms[i] for i, a in enumerate(ANGLES)} if att else {}),
                       **({"z": alt.lag_ms[0]} if alt else {})},
            "compared_s": None if att is None else [rounded(att.t_from, 3), rounded(att.t_to, 3)],
            "nis": {k: v.as_dict() for k, v in self.nis.items()},
        }


def summarize(res: Rerun, ref: Reference | None, window: tuple[float, float] | None = None,
              align_from: float | None = None, lags: bool = True) -> Summary:
    """Errors against ``ref`` (if any) and the NIS statistics, on ``window`` (default: the
    whole rerun, minus the convergence window for the errors); ``lags=False`` skips the
    lags."""
    att = alt = None
    offset = None
    if ref is not None:
        att = attitude_errors(res, ref, window, lags)
        got = altitude_errors(res, ref, window, align_from, lags)
        if got is not None:
            alt, offset = got
    t0, t1 = window if window is not None else (-math.inf, math.inf)
    nis = {name: nis_stats(g, t0, t1) for name, g in res.groups.items()}
    samples = int(np.count_nonzero((res.t >= t0) & (res.t <= t1)))
    return Summary(None if ref is None else ref.kind, att, alt, offset, nis, samples)
