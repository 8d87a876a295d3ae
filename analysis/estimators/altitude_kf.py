"""The seed's altitude Kalman filter, equations (33)-(35), as numba kernels.

State ``x = [z_dot, z]`` with ``z`` the NED *down* position (m) and ``z_dot`` its rate (m/s),
so the estimate plugs straight into the controller's state (21).

* predict (33): ``F = [[1, 0], [tau, 1]]`` (``z_k = z_{k-1} + tau z_dot_{k-1}``),
  ``P = F P F^T + Q``. The kernels take ``Q`` per step; the default reads (35a)
  ``diag(45, 0.5)`` as a continuous density ((m/s)^2/s and m^2/s) discretised as ``Q dt`` at
  the KF's assumed rate, ``ALT_KF_RATE_HZ`` = 50 Hz (the barometer's): ``Q_ALT = (0.9, 0.01)``.
  Read per step, the velocity estimate is noise (0.6 m/s RMS on a still vehicle); as a
  density it lags the truth by about 0.26 s with little noise, as fig 9 says (docs/model.md).
* measurement (34): ``H = [0, 1]``, the barometer converted to ``z`` through (20):
  ``h = 44330 (1 - (p / p0)^(1 / 5.255))``, ``z = -(h - h_ref)`` (:func:`baro_to_z`).
* ``R`` (35b) is 400 Pa^2. It is converted to m^2 with the local slope of (20) at the
  reference pressure: ``dp/dh = -p0 (5.255 / 44330) (1 - h_ref / 44330)^4.255`` (about
  -12.0 Pa/m at sea level, so 400 Pa^2 -> 2.77 m^2), :func:`baro_r_to_m2`.
* ``P0 = I`` (35c), ``x0 = [0, z0]`` with ``z0`` the first barometric ``z``.

``h_ref`` (altitude of the NED origin above the ``p0`` reference) defaults to the mean
pressure altitude of the *first samples* (``AltitudeKfConfig.h_ref = None``, averaged over
``init_samples = 20``, 0.4 s at 50 Hz: one sample has ~1.7 m of noise at R = 400 Pa^2), so
``z`` starts near 0 at the start point (on the ground); pass a number to fix it (0 puts the
origin at the ``p0`` level).

Kernels
-------
* ``alt_kf_predict(x, P, dt, q_diag)``: in place, (33).
* ``alt_kf_update(x, P, z_meas, r_m2, innovations=None, k=0) -> bool``: in place, (34); a NaN
  ``z_meas`` (missing) is not fused (False).
* ``alt_kf_run(x0, P0, t, z_meas, q_diag, r_m2, store_cov=True, innovations=None)
  -> (X (N,2), P_diag (N,2), P (N,2,2) or (0,2,2))``: offline.

Innovations (:mod:`.outputs`, m = 1): the barometric z of (34), ``nu = z - z^-``,
``S = P^-_zz + R``, recorded where z_meas is not NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from analysis.model.sensors import BARO_EXPONENT, BARO_SCALE_M

from .outputs import Innovations, record_scalar, store_posterior

P0_SEA_LEVEL = 101325.0  # Pa, p0 of (20)
Q_ALT_PRINTED = (45.0, 0.5)  # (35a) as printed: (m/s)^2, m^2
#: Assumption (the seed gives no rate): the KF steps on every barometer sample, 50 Hz.
ALT_KF_RATE_HZ = 50.0
#: (35a) read as a density, Q dt per step at ALT_KF_RATE_HZ.
Q_ALT = tuple(q / ALT_KF_RATE_HZ for q in Q_ALT_PRINTED)
R_ALT_PA2 = 400.0  # (35b): Pa^2
P0_ALT = (1.0, 1.0)  # (35c)


@njit(cache=True)
def pressure_altitude(pressure, p0=P0_SEA_LEVEL):
    """Altitude h (m) above the p0 level from pressure (Pa, a float or an array), inverse
    of (20). A numba kernel, so the closed-loop simulation calls it too."""
    return BARO_SCALE_M * (1.0 - (pressure / p0) ** (1.0 / BARO_EXPONENT))


def baro_to_z(
    pressure: np.ndarray | float, p0: float = P0_SEA_LEVEL, h_ref: float = 0.0
) -> np.ndarray:
    """NED down position z = -(h - h_ref) (m) from barometric pressure (Pa) through (20)."""
    return -(pressure_altitude(np.asarray(pressure, dtype=np.float64), p0) - h_ref)


def baro_slope(h_ref: float = 0.0, p0: float = P0_SEA_LEVEL) -> float:
    """dp/dh of (20) at altitude h_ref (Pa/m, negative)."""
    return -p0 * BARO_EXPONENT / BARO_SCALE_M * (1.0 - h_ref / BARO_SCALE_M) ** (
        BARO_EXPONENT - 1.0)


def baro_r_to_m2(r_pa2: float = R_ALT_PA2, h_ref: float = 0.0,
                 p0: float = P0_SEA_LEVEL) -> float:
    """Convert a barometer variance in Pa^2 to m^2 with the local slope of (20) at h_ref."""
    return float(r_pa2) / baro_slope(h_ref, p0) ** 2


# --------------------------------------------------------------------------------------------
# Step kernels
# --------------------------------------------------------------------------------------------
@njit(cache=True)
def alt_kf_predict(x: np.ndarray, P: np.ndarray, dt: float, q_diag: np.ndarray) -> None:
    """Predict in place (33): z += dt z_dot; P = F P F^T + Q, F = [[1, 0], [dt, 1]]."""
    x[1] += dt * x[0]
    a, b, c = P[0, 0], P[0, 1], P[1, 1]
    P[0, 0] = a + q_diag[0]
    b1 = b + dt * a
    P[0, 1] = b1
    P[1, 0] = b1
    P[1, 1] = c + dt * b + dt * b1 + q_diag[1]


@njit(cache=True)
def alt_kf_update(x: np.ndarray, P: np.ndarray, z_meas: float, r_m2: float,
                  innovations: Innovations | None = None, k: int = 0) -> bool:
    """Update in place (34): H = [0, 1], R = r_m2 (m^2). A NaN z_meas (no reading) is not
    fused: returns False. ``innovations``: record step k's innovation there."""
    if math.isnan(z_meas):
        return False
    s = P[1, 1] + r_m2
    k0 = P[0, 1] / s
    k1 = P[1, 1] / s
    res = z_meas - x[1]
    if innovations is not None:
        record_scalar(innovations, k, res, s)
    x[0] += k0 * res
    x[1] += k1 * res
    a, b, c = P[0, 0], P[0, 1], P[1, 1]
    P[0, 0] = a - k0 * b
    b1 = b - k0 * c
    P[0, 1] = b1
    P[1, 0] = b1
    P[1, 1] = c - k1 * c
    return True


@njit(cache=True)
def alt_kf_run(
    x0: np.ndarray, P0: np.ndarray, t: np.ndarray, z_meas: np.ndarray, q_diag: np.ndarray,
    r_m2: float, store_cov: bool = True, innovations: Innovations | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offline run over barometer samples. Step 0: update (x0, P0) with z_meas[0]; step
    k >= 1: predict over dt = t[k] - t[k-1], update with z_meas[k]. A NaN z_meas[k] skips
    the update (predict only). Returns X (N, 2), P_diag (N, 2) and, if store_cov,
    P (N, 2, 2) (else an empty (0, 2, 2) array); fills ``innovations``
    (``Innovations.empty(N, 1)``) if given."""
    n = t.shape[0]
    X = np.empty((n, 2))
    PD = np.empty((n, 2))
    PP = np.empty((n if store_cov else 0, 2, 2))
    x = x0.copy()
    P = P0.copy()
    for k in range(n):
        if k > 0:
            alt_kf_predict(x, P, t[k] - t[k - 1], q_diag)
        alt_kf_update(x, P, z_meas[k], r_m2, innovations, k)
        store_posterior(k, x, P, X, PD, PP, store_cov)
    return X, PD, PP


# --------------------------------------------------------------------------------------------
# Typed Python API
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AltitudeKfConfig:
    """Configuration of the altitude KF. q: diag Q per step (default: (35a) as a density,
    times 1/ALT_KF_RATE_HZ); r_pa2: R in Pa^2 (35b);
    p0: diag P0 (35c); p_sea: p0 of (20) in Pa; h_ref: altitude (m above p_sea) of the NED
    origin, None = mean pressure altitude of the first ``init_samples`` samples; z0: initial
    z, None = first measured z (x0 = [0, z0] as in the seed)."""

    q: tuple[float, float] = Q_ALT
    r_pa2: float = R_ALT_PA2
    p0: tuple[float, float] = P0_ALT
    p_sea: float = P0_SEA_LEVEL
    h_ref: float | None = None
    z0: float | None = None
    init_samples: int = 20


@dataclass(frozen=True)
class AltitudeKfResult:
    """Offline result: t (N,), x (N, 2) = [z_dot, z] (NED down), P_diag (N, 2), P (N, 2, 2)
    or None, z_meas (N,) barometric z, h_ref (m) and the R used, in m^2; innovations: those of
    z (m = 1), or None unless asked for."""

    t: np.ndarray
    x: np.ndarray
    P_diag: np.ndarray
    P: np.ndarray | None
    z_meas: np.ndarray
    h_ref: float
    r_m2: float
    innovations: Innovations | None = None

    @property
    def z(self) -> np.ndarray:
        return self.x[:, 1]

    @property
    def z_dot(self) -> np.ndarray:
        return self.x[:, 0]


def run_altitude_kf(config: AltitudeKfConfig, t: np.ndarray, pressure: np.ndarray,
                    store_cov: bool = True, innovations: bool = False) -> AltitudeKfResult:
    """Rerun the altitude KF over barometer samples (t in s, pressure in Pa; NaN = missing).
    ``innovations``: record them too (:attr:`AltitudeKfResult.innovations`)."""
    t = np.ascontiguousarray(t, dtype=np.float64)
    pressure = np.ascontiguousarray(pressure, dtype=np.float64)
    if config.h_ref is None:
        first = pressure[np.isfinite(pressure)][: max(1, config.init_samples)]
        h_ref = float(np.mean(pressure_altitude(first, config.p_sea)))
    else:
        h_ref = float(config.h_ref)
    z_meas = np.ascontiguousarray(baro_to_z(pressure, config.p_sea, h_ref))
    r_m2 = baro_r_to_m2(config.r_pa2, h_ref, config.p_sea)
    z0 = float(z_meas[np.isfinite(z_meas)][0]) if config.z0 is None else float(config.z0)
    innov = Innovations.empty(t.shape[0], 1) if innovations else None
    X, PD, P = alt_kf_run(
        np.array([0.0, z0]), np.diag(np.asarray(config.p0, dtype=np.float64)), t, z_meas,
        np.asarray(config.q, dtype=np.float64), r_m2, bool(store_cov), innov,
    )
    return AltitudeKfResult(t=t, x=X, P_diag=PD, P=P if store_cov else None, z_meas=z_meas,
                            h_ref=h_ref, r_m2=r_m2, innovations=innov)
