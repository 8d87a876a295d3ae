"""Height from the barometer and a GNSS (or other absolute) height, with a barometer bias state.

PX4's EKF2 with ``EKF2_HGT_REF = 1`` (GPS) keeps its height on the GNSS height and learns the
barometer's offset as a state, so a barometer that drifts (temperature, the rotors' downwash,
weather) does not drift the altitude. This is that vertical channel, beside the seed's
barometer-only KF (33)-(35) (:mod:`.altitude_kf`), for logs that carry a GNSS fix.

Model
-----
State ``x = [z, z_dot, b]``: NED down position z (m) about the GNSS origin, its rate (m/s),
and the barometer's bias b (m, barometric z minus true z).

* predict, a constant velocity with white acceleration and a random-walk bias:
  ``z += dt z_dot``; ``F = [[1, dt, 0], [0, 1, 0], [0, 0, 1]]``,
  ``Q = [[q_w dt^3/3, q_w dt^2/2, 0], [q_w dt^2/2, q_w dt, 0], [0, 0, q_b dt]]``
  (densities: q_w in (m/s^2)^2 s = (m/s)^2/s, q_b in m^2/s).
* barometer: ``y_b = z + b`` (the barometric z of (20), :func:`.altitude_kf.baro_to_z`),
  ``H_b = [1, 0, 1]``, ``R_b = r_baro``.
* GNSS height: ``y_g = z`` (geodetic height as NED down about the first fix,
  :func:`.aiding.geodetic_to_ned`, WGS-84 through pymap3d), ``H_g = [1, 0, 0]``,
  ``R_g = max(epv, r_gps_min)^2`` per fix (the receiver's vertical accuracy), or
  ``r_gps`` where it reports none.

Both are fused in time order on one time base (the union of their stamps). The barometer
alone leaves b unobservable (its variance grows as q_b t): the estimate is then the
barometer's own, as (33)-(35).

Defaults (:class:`HeightKfConfig`)
---------------------------------
* ``q_w = 4 (m/s)^2/s``: a multirotor's vertical accelerations, 2 m/s^2 rms over a second
  (take-offs, altitude steps, a crash's last seconds). Measured against PX4's height on the
  real logs with a fix (docs/lab-notes.md, "Height filter"): 0.5 lagged in the climbs, and
  q_w from 0.5 to 8 moved corrupt_unregistered_msg_id from 0.59 to 0.39 m, sample_px4_events
  from 0.09 to 0.03 m, the others by at most 0.05 m.
* ``q_b = 0.13^2 m^2/s``: the barometer bias's density PX4's EKF2 uses (``baro_bias_nsd`` =
  0.13 m/s/sqrt(Hz), ``EKF/common.h``, no parameter): the bias wanders ~1.3 m in 100 s, so the
  GNSS height holds the long term (the downwash steps by tenths of a metre at take-off, and
  the barometer drifts with temperature). It was 1e-3 (0.3 m in 100 s).
* ``r_baro = 0.3^2 m^2``: MEMS barometer noise at 5-50 Hz (MS5611 ~0.1-0.3 m rms); PX4's
  3.5 m ``EKF2_BARO_NOISE`` also covers its ground effect, which this filter does not model.
* ``r_gps = 1.5^2 m^2`` where the fix reports no accuracy, ``r_gps_min = 0.5 m`` (PX4's
  ``EKF2_GPS_V_NOISE`` floor). GNSS height errors are correlated over seconds, not white:
  the generous R is what keeps the barometer in charge of the short term.
* ``p0 = diag(1, 1, 100)``: the bias starts unknown (the barometer's and the GNSS's origins
  differ by up to metres).

Steps: ``height_kf_predict(x, P, dt, q_w, q_b)``, ``height_kf_update(x, P, y, h, r,
innovations=None, k=0)`` (h the measurement row), ``height_kf_run(x0, P0, t, y, kind, r,
q_w, q_b, baro_innovations, gps_innovations, vz_innovations) -> (X (N, 3), P_diag (N, 3))``.
They are plain Python, not numba: the filter steps at the barometer's and the GNSS's rates
(a few thousand steps a flight, tens of milliseconds), and a kernel only logs with a fix
reach would be one more for the warm-up to compile. Innovations (:mod:`.outputs`, m = 1) per
source. A vertical velocity (``kind`` VZ: PX4's local-position vz where it is valid, as the
attitude's aiding uses it; ``R = r_vz``, 0.1 m/s) may join them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .outputs import Innovations, record_scalar

Q_W = 4.0
#: m/s/sqrt(Hz): PX4's EKF2 barometer-bias density (``baro_bias_nsd``, EKF/common.h; no
#: parameter), which the inertial EKF uses too
PX4_BARO_BIAS_NSD = 0.13
Q_B = PX4_BARO_BIAS_NSD**2
R_BARO = 0.09
R_GPS = 2.25
R_GPS_MIN_M = 0.5
P0_HEIGHT = (1.0, 1.0, 100.0)
R_VZ = 0.1**2
BARO, GNSS, VZ = 0, 1, 2


def height_kf_predict(x: np.ndarray, P: np.ndarray, dt: float, q_w: float, q_b: float) -> None:
    """In place: z += dt z_dot; P = F P F^T + Q (module docstring)."""
    x[0] += dt * x[1]
    # F P F^T with F = [[1, dt, 0], [0, 1, 0], [0, 0, 1]]
    p00 = P[0, 0] + dt * (P[1, 0] + P[0, 1]) + dt * dt * P[1, 1]
    p01 = P[0, 1] + dt * P[1, 1]
    p02 = P[0, 2] + dt * P[1, 2]
    P[0, 0] = p00 + q_w * dt * dt * dt / 3.0
    P[0, 1] = P[1, 0] = p01 + q_w * dt * dt / 2.0
    P[0, 2] = P[2, 0] = p02
    P[1, 1] += q_w * dt
    P[2, 2] += q_b * dt


def height_kf_update(x: np.ndarray, P: np.ndarray, y: float, h: np.ndarray, r: float,
                     innovations: Innovations | None = None, k: int = 0) -> bool:
    """In place: y = H x + v, R = r, with the row H = h (3,): [1, 0, 1] the barometer,
    [1, 0, 0] the GNSS height, [0, 1, 0] a vertical velocity; False for a NaN y (not fused).
    ``innovations``: step k's there (nu, S, NIS, log det S)."""
    if not math.isfinite(y):
        return False
    pht0 = P[0, 0] * h[0] + P[0, 1] * h[1] + P[0, 2] * h[2]
    pht1 = P[1, 0] * h[0] + P[1, 1] * h[1] + P[1, 2] * h[2]
    pht2 = P[2, 0] * h[0] + P[2, 1] * h[1] + P[2, 2] * h[2]
    s = h[0] * pht0 + h[1] * pht1 + h[2] * pht2 + r
    nu = y - (h[0] * x[0] + h[1] * x[1] + h[2] * x[2])
    if innovations is not None:
        record_scalar(innovations, k, nu, s)
    pht = (pht0, pht1, pht2)
    for i in range(3):
        x[i] += pht[i] / s * nu
    for i in range(3):
        for j in range(i, 3):
            v = P[i, j] - pht[i] * pht[j] / s
            P[i, j] = v
            P[j, i] = v
    return True


def height_kf_run(x0: np.ndarray, P0: np.ndarray, t: np.ndarray, y: np.ndarray,
                  kind: np.ndarray, r: np.ndarray, q_w: float, q_b: float,
                  baro_innovations: Innovations | None = None,
                  gps_innovations: Innovations | None = None,
                  vz_innovations: Innovations | None = None,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Offline run over measurements in time order (t (N,) non-decreasing, y (N,), kind (N,)
    BARO, GNSS or VZ, r (N,) their variances): predict to t[k] (from x0 at t[0]), then
    update. Returns the posterior X (N, 3) and its variances (N, 3)."""
    n = t.shape[0]
    X = np.empty((n, 3))
    PD = np.empty((n, 3))
    x = x0.copy()
    P = P0.copy()
    rows = np.array([[1.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # BARO, GNSS, VZ
    for k in range(n):
        if k > 0 and t[k] > t[k - 1]:
            height_kf_predict(x, P, t[k] - t[k - 1], q_w, q_b)
        if kind[k] == BARO:
            height_kf_update(x, P, y[k], rows[BARO], r[k], baro_innovations, k)
        elif kind[k] == GNSS:
            height_kf_update(x, P, y[k], rows[GNSS], r[k], gps_innovations, k)
        else:
            height_kf_update(x, P, y[k], rows[VZ], r[k], vz_innovations, k)
        for i in range(3):
            X[k, i] = x[i]
            PD[k, i] = P[i, i]
    return X, PD


@dataclass(frozen=True)
class HeightKfConfig:
    """The height filter's densities, variances and P0 (module docstring)."""

    q_w: float = Q_W
    q_b: float = Q_B
    r_baro: float = R_BARO
    r_gps: float = R_GPS
    r_gps_min_m: float = R_GPS_MIN_M
    r_vz: float = R_VZ
    p0: tuple[float, float, float] = P0_HEIGHT


@dataclass(frozen=True)
class HeightKfResult:
    """At the barometer's times: t (N,), z (N,) NED down (m, about the GNSS origin), z_dot
    (N,), baro_bias (N,) (m); the innovations of the barometer and of the GNSS height (at
    their own times: gps_t)."""

    t: np.ndarray
    z: np.ndarray
    z_dot: np.ndarray
    baro_bias: np.ndarray
    baro_innovations: Innovations
    gps_t: np.ndarray
    gps_innovations: Innovations


def run_height_kf(config: HeightKfConfig, baro_t: np.ndarray, baro_z: np.ndarray,
                  gps_t: np.ndarray, gps_z: np.ndarray,
                  gps_sigma_m: np.ndarray | None = None, vz_t: np.ndarray | None = None,
                  vz: np.ndarray | None = None) -> HeightKfResult:
    """The height filter over a barometric z (baro_t increasing, s; m, NED down) and a GNSS
    height (gps_t increasing; NED down about its origin, m; ``gps_sigma_m`` its vertical
    accuracy per fix, NaN or None where unknown). Starts at the first barometer sample with
    z = the GNSS height interpolated there (the first fix's before it), b = baro - z."""
    bt = np.ascontiguousarray(baro_t, dtype=np.float64)
    bz = np.ascontiguousarray(baro_z, dtype=np.float64)
    gt = np.ascontiguousarray(gps_t, dtype=np.float64)
    gz = np.ascontiguousarray(gps_z, dtype=np.float64)
    if bt.size < 1 or gt.size < 1:
        raise ValueError("the height filter needs barometer and GNSS heights")
    sig = np.full(gt.shape, np.nan) if gps_sigma_m is None else np.asarray(
        gps_sigma_m, dtype=np.float64)
    r_g = np.where(np.isfinite(sig) & (sig > 0), np.maximum(sig, config.r_gps_min_m) ** 2,
                   config.r_gps)
    vt = np.zeros(0) if vz_t is None or vz is None else np.asarray(vz_t, dtype=np.float64)
    vv = np.zeros(0) if vz_t is None or vz is None else np.asarray(vz, dtype=np.float64)
    t = np.concatenate([bt, gt, vt])
    y = np.concatenate([bz, gz, vv])
    kind = np.concatenate([np.full(bt.size, BARO), np.full(gt.size, GNSS),
                           np.full(vt.size, VZ)]).astype(np.int64)
    r = np.concatenate([np.full(bt.size, float(config.r_baro)), r_g,
                        np.full(vt.size, float(config.r_vz))])
    order = np.argsort(t, kind="stable")
    t, y, kind, r = t[order], y[order], kind[order], r[order]
    z0 = float(np.interp(bt[0], gt, gz))
    x0 = np.array([z0, 0.0, bz[0] - z0])
    b_in = Innovations.empty(t.size, 1)
    g_in = Innovations.empty(t.size, 1)
    v_in = Innovations.empty(t.size, 1)
    X, _ = height_kf_run(x0, np.diag(np.asarray(config.p0, dtype=np.float64)), t, y, kind, r,
                         float(config.q_w), float(config.q_b), b_in, g_in, v_in)
    at_b = kind == BARO
    at_g = kind == GNSS

    def pick(inn: Innovations, sel: np.ndarray) -> Innovations:
        return Innovations(inn.nu[sel], inn.s_diag[sel], inn.nis[sel], inn.logdet[sel],
                           inn.dof[sel])

    return HeightKfResult(t[at_b], X[at_b, 0], X[at_b, 1], X[at_b, 2], pick(b_in, at_b),
                          t[at_g], pick(g_in, at_g))
