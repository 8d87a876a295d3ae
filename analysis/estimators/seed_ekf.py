"""The seed's attitude EKF, equations (27)-(32), as numba kernels.

Model (seed section 3.2.1)
--------------------------
State ``x = [phi, theta, psi]`` (rad), input ``u = gyro`` (rad/s, body):

* predict (29): ``x_k = x_{k-1} + tau u_{k-1}``, ``F = I``, ``P = P + Q``. ``tau`` is the sample
  period (taken from the time stamps). This treats body rates as Euler-angle rates, the seed's
  near-hover simplification. The kernels take ``Q`` *per step* (rad^2). The default reads
  (32a) as a continuous density (rad^2/s) discretised as ``Q dt`` at the EKF's assumed rate,
  ``SEED_EKF_RATE_HZ`` = 250 Hz (the IMU's): ``Q_SEED = Q_SEED_PRINTED / 250``. Read per
  step instead, the filter passes its measurements through (gain 0.96 on roll and pitch,
  0.99 on yaw); docs/model.md compares the readings.
* measurement (30): ``y = [a_x, a_y, g_x, g_y, g_z, phi_mag, theta_mag, N_z]`` with the
  predicted measurement ``h(x) + D u``, ``D = [0_2x3; I_3; 0_3x3]`` and
  ``h(x) = [-g theta, g phi, 0, 0, 0, phi, theta, -sin(psi)]``, whose Jacobian at the prior
  ``x^-`` is exactly ``C_k`` of (31). To first order ``h(x^-) + C_k (x - x^-)`` is the seed's
  ``C_k x``.

How the measurement vector is read from the sensors (:func:`seed_measurement`)
------------------------------------------------------------------------------
* ``a = -f[0:2]``: the seed's accelerometer (17) is gravity in body axes ``S^T g``, i.e. the
  *negated* specific force ``f`` that PX4 reports; then ``a_x ~ -g theta``, ``a_y ~ g phi``
  (small-angle gravity model of (31)).
* the gyro passes through. Its rows of ``C_k`` are zero, so it carries no information about
  ``x``: the residual is ``g - u = 0`` and its Kalman gain column is zero. The kernels drop
  these rows; the estimate is identical to the 8-row batch EKF.
* ``n = A mag / |mag|``; ``phi_mag = atan2(n_y, n_z)`` (27), ``theta_mag = asin(-n_x)`` (28).
  These are roll and pitch only when the calibrated, normalised field is vertical (points
  along body z when level, SCIENCE.md). ``A`` is that calibration (2.5.3, "through proper
  calibration"): the rotation that takes the field measured level at the start onto body z
  (:func:`mag_level_alignment`). Near the calibration heading (27)-(28) then read roll and
  pitch; far from it, or without it (``A = I``) on an inclined field, they are biased: a raw
  50 deg dip puts about 40 deg into ``theta_mag``, which (32b) attenuates about 60 times
  (``1/0.054`` against ``g^2/0.093`` for ``a_x``) to a 0.6 deg pitch bias.
* ``N_z``: (31) gives its row as ``[0, 0, -cos(psi^-)]``, which is only consistent with a
  measurement whose model is ``-sin(psi)``. We therefore define ``N_z = -sin(psi_mag)`` with
  ``psi_mag`` the tilt-compensated magnetic heading: tilt from the accelerometer,
  ``roll_acc = atan2(-f_y, -f_z)``, ``pitch_acc = atan2(f_x, sqrt(f_y^2 + f_z^2))``, then
  ``m_level = Ry(pitch_acc) Rx(roll_acc) m`` and ``psi_mag = atan2(-m_y_level, m_x_level) +
  declination`` (declination positive east, true = magnetic + declination, as in WMM/PX4).
  Note: on an exactly vertical field the heading is undefined (no horizontal component);
  ``-sin`` also cannot tell ``psi`` from ``pi - psi``, and the row has no weight near
  ``psi = +-90 deg`` (``cos psi = 0``), where the filter runs on the gyro alone. The filter
  keeps the branch it starts on, so the initial yaw is taken from ``psi_mag`` itself.

Kernels
-------
``R`` is diagonal and each non-zero row of ``C_k`` touches one state, so sequential scalar
updates are exact. The non-linear ``N_z`` row stays linearised at the prior ``x^-``: its
residual is ``N_z - (h_8(x^-) + C_8 (x - x^-))`` with ``x`` the running estimate, so the result
equals the batch EKF (checked against filterpy in the tests).

* ``seed_ekf_predict(x, P, gyro, dt, q_diag)``: in place, (29).
* ``seed_ekf_update(x, P, y, r_diag, g=GRAVITY_M_S2, innovations=None, k=0)``: in place,
  y (8,), r_diag (8,). A row whose measurement is NaN (e.g. no fresh magnetometer reading) is
  not fused.
* ``seed_measurement_into(y, accel_f, gyro, mag, alignment, declination_rad, g)``: y (8,).
* ``seed_ekf_run(x0, P0, t, gyro, y, q_diag, r_diag, g=GRAVITY_M_S2, store_cov=True,
  innovations=None) -> (X (N,3), P_diag (N,3), P (N,3,3) or (0,3,3))``: offline.

Innovations (:mod:`.outputs`): the 5 informative rows of (30) ``[a_x, a_y, phi_mag,
theta_mag, N_z]`` (m = 5; the gyro rows of (31) are zero, their innovation ``g - u`` is 0 by
construction and would only add 3 to the degrees of freedom). Rows whose measurement is NaN
are not fused and dof is the number of rows fused. NIS is the sum of the sequential scalar
terms ``nu_i^2 / s_i`` (each row linearised at the prior, as the update is), which equals
``nu^T S^-1 nu`` of the batch update; ``log det S = sum log s_i``. ``nu`` and the diagonal of
S are those of the batch update, at the prior.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from analysis.model.airframe import GRAVITY_M_S2

from .geometry import accel_roll_pitch, tilt_compensated_heading
from .outputs import Innovations, store_posterior

Q_SEED_PRINTED = (0.02, 0.02, 5.0)  # (32a) as printed
#: Assumption (the seed gives no rate): the EKF steps on every IMU sample, 250 Hz.
SEED_EKF_RATE_HZ = 250.0
#: (32a) read as a density, Q dt per step at SEED_EKF_RATE_HZ (rad^2 per step).
Q_SEED = tuple(q / SEED_EKF_RATE_HZ for q in Q_SEED_PRINTED)
R_SEED = (0.093, 0.088, 0.245, 0.301, 0.196, 0.054, 0.054, 0.029)  # (32b)
P0_SEED = (0.1, 0.1, 0.1)  # not in the seed: 0.1 rad^2 (18 deg) on each angle


# --------------------------------------------------------------------------------------------
# Measurement vector from sensors
# --------------------------------------------------------------------------------------------
def mag_level_alignment(mag_level: np.ndarray) -> np.ndarray:
    """Calibration rotation A with A n = (0, 0, 1) for the unit field n measured level.

    The smallest rotation doing so (Rodrigues), so that heading is untouched at the start.
    """
    n = np.asarray(mag_level, dtype=np.float64)
    norm = float(np.linalg.norm(n))
    if not norm > 0.0:  # no field read: nothing to calibrate
        return np.eye(3)
    n = n / norm
    axis = np.cross(n, [0.0, 0.0, 1.0])
    s, c = np.linalg.norm(axis), float(n[2])
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * (kx @ kx)


@njit(cache=True)
def seed_measurement_into(
    y: np.ndarray, accel_f: np.ndarray, gyro: np.ndarray, mag: np.ndarray,
    alignment: np.ndarray, declination_rad: float, g: float,
) -> None:
    """Fill ``y`` (8,) = [a_x, a_y, g_x, g_y, g_z, phi_mag, theta_mag, N_z] from one sample.

    ``accel_f``: specific force (3,), m/s^2 body FRD; ``gyro`` (3,) rad/s; ``mag`` (3,), any
    unit; ``alignment`` (3, 3): the magnetometer calibration of (27)-(28) (identity for none).
    ``g`` is unused here (kept for a uniform signature with the model).
    """
    fx, fy, fz = accel_f[0], accel_f[1], accel_f[2]
    y[0] = -fx  # a = -f (17)
    y[1] = -fy
    y[2] = gyro[0]
    y[3] = gyro[1]
    y[4] = gyro[2]
    nrm = math.sqrt(mag[0] * mag[0] + mag[1] * mag[1] + mag[2] * mag[2])
    if not nrm > 0.0:  # no field read (a vehicle without a magnetometer): rows 6-8 not measured
        y[5] = y[6] = y[7] = math.nan
        return
    nx, ny, nz = mag[0] / nrm, mag[1] / nrm, mag[2] / nrm
    cx = alignment[0, 0] * nx + alignment[0, 1] * ny + alignment[0, 2] * nz
    cy = alignment[1, 0] * nx + alignment[1, 1] * ny + alignment[1, 2] * nz
    cz = alignment[2, 0] * nx + alignment[2, 1] * ny + alignment[2, 2] * nz
    y[5] = math.atan2(cy, cz)  # (27), calibrated field
    y[6] = math.asin(min(1.0, max(-1.0, -cx)))  # (28)
    roll_acc, pitch_acc = accel_roll_pitch(fx, fy, fz)
    psi_mag = tilt_compensated_heading(roll_acc, pitch_acc, nx, ny, nz, declination_rad)
    y[7] = -math.sin(psi_mag)  # model -sin(psi), row 8 of (31)


@njit(cache=True)
def _seed_measurements_kernel(
    accel_f: np.ndarray, gyro: np.ndarray, mag: np.ndarray, alignment: np.ndarray,
    declination_rad: float, g: float
) -> np.ndarray:
    n = accel_f.shape[0]
    y = np.empty((n, 8))
    for k in range(n):
        seed_measurement_into(y[k], accel_f[k], gyro[k], mag[k], alignment, declination_rad,
                               g)
    return y


def _alignment(alignment: np.ndarray | None) -> np.ndarray:
    if alignment is None:
        return np.eye(3)
    return np.ascontiguousarray(alignment, dtype=np.float64).reshape(3, 3)


def seed_measurement(
    accel_f: np.ndarray, gyro: np.ndarray, mag: np.ndarray,
    declination_rad: float = 0.0, g: float = GRAVITY_M_S2, alignment: np.ndarray | None = None,
) -> np.ndarray:
    """Measurement vector y (8,) of (30) from one sensor sample (see the module docstring)."""
    y = np.empty(8)
    seed_measurement_into(
        y, np.ascontiguousarray(accel_f, dtype=np.float64),
        np.ascontiguousarray(gyro, dtype=np.float64),
        np.ascontiguousarray(mag, dtype=np.float64), _alignment(alignment),
        float(declination_rad), float(g),
    )
    return y


def seed_measurements(
    accel_f: np.ndarray, gyro: np.ndarray, mag: np.ndarray,
    declination_rad: float = 0.0, g: float = GRAVITY_M_S2, alignment: np.ndarray | None = None,
) -> np.ndarray:
    """Vectorised :func:`seed_measurement`: (N, 3) arrays -> y (N, 8)."""
    a = np.ascontiguousarray(accel_f, dtype=np.float64).reshape(-1, 3)
    w = np.ascontiguousarray(gyro, dtype=np.float64).reshape(-1, 3)
    m = np.ascontiguousarray(mag, dtype=np.float64).reshape(-1, 3)
    if not (a.shape == w.shape == m.shape):
        raise ValueError("accel_f, gyro and mag must have the same shape (N, 3)")
    return _seed_measurements_kernel(a, w, m, _alignment(alignment), float(declination_rad),
                                      float(g))


def seed_initial_state(
    accel_f: np.ndarray, mag: np.ndarray, declination_rad: float = 0.0
) -> np.ndarray:
    """Initial [phi, theta, psi]: accelerometer roll/pitch and tilt-compensated heading."""
    f = np.asarray(accel_f, dtype=np.float64)
    m = np.asarray(mag, dtype=np.float64)
    norm = float(np.linalg.norm(m))
    roll, pitch = accel_roll_pitch(f[0], f[1], f[2])
    if not norm > 0.0:  # no field read: no heading to start from, north by convention
        return np.array([roll, pitch, 0.0])
    m = m / norm
    psi = tilt_compensated_heading(roll, pitch, m[0], m[1], m[2], float(declination_rad))
    return np.array([roll, pitch, psi])


# --------------------------------------------------------------------------------------------
# Step kernels
# --------------------------------------------------------------------------------------------
@njit(cache=True)
def seed_ekf_predict(
    x: np.ndarray, P: np.ndarray, gyro: np.ndarray, dt: float, q_diag: np.ndarray
) -> None:
    """Predict in place (29): x += dt * gyro; P = F P F^T + Q with F = I."""
    for i in range(3):
        x[i] += dt * gyro[i]
        P[i, i] += q_diag[i]


@njit(cache=True)
def _scalar_update_1state(
    x: np.ndarray, P: np.ndarray, j: int, c: float, residual: float, r: float
) -> float:
    """Scalar update with a measurement row that is ``c`` on state ``j`` and zero elsewhere.

    s = c^2 P_jj + r, K = P[:, j] c / s, x += K residual, P -= K c P[j, :] (symmetric form).
    Returns s.
    """
    p0j, p1j, p2j = P[0, j], P[1, j], P[2, j]
    s = c * c * P[j, j] + r
    a = c / s
    k0, k1, k2 = a * p0j, a * p1j, a * p2j
    x[0] += k0 * residual
    x[1] += k1 * residual
    x[2] += k2 * residual
    # P - K c P[j, :] = P - (c^2 / s) P[:, j] P[j, :]
    b = c * a
    P[0, 0] -= b * p0j * p0j
    P[1, 1] -= b * p1j * p1j
    P[2, 2] -= b * p2j * p2j
    v = b * p0j * p1j
    P[0, 1] -= v
    P[1, 0] = P[0, 1]
    v = b * p0j * p2j
    P[0, 2] -= v
    P[2, 0] = P[0, 2]
    v = b * p1j * p2j
    P[1, 2] -= v
    P[2, 1] = P[1, 2]
    return s


@njit(cache=True)
def _add_terms(sums: tuple[float, float, float], residual: float, s: float
               ) -> tuple[float, float, float]:
    """One row's terms of the NIS, log det S and rows fused: residual^2 / s, log s, 1."""
    return sums[0] + residual * residual / s, sums[1] + math.log(s), sums[2] + 1.0


# The informative rows of (30)-(31), in the order they are fused: the index in y, the state
# each one's C_k row touches.
_Y_ROWS = (0, 1, 5, 6, 7)
_STATE_OF_ROW = (1, 0, 0, 1, 2)


@njit(cache=True)
def _record_prior(innovations: Innovations, k: int, x: np.ndarray, P: np.ndarray,
                  y: np.ndarray, r_diag: np.ndarray, g: float, c_psi: float) -> None:
    """Step k's batch innovations at the prior, nu = y - h(x^-) and diag S = c^2 P^-_jj + r
    (30)-(31), for the rows that will be fused."""
    prior = (-g * x[1], g * x[0], x[0], x[1], -math.sin(x[2]))
    coef = (-g, g, 1.0, 1.0, c_psi)
    for i in range(5):
        row, j = _Y_ROWS[i], _STATE_OF_ROW[i]
        if not math.isnan(y[row]):
            innovations.nu[k, i] = y[row] - prior[i]
            innovations.s_diag[k, i] = coef[i] * coef[i] * P[j, j] + r_diag[row]


# inline='always': merged into the run loop when numba compiles it (a call between kernels
# costs reference counting on every array argument; the loop runs it once per sample)
@njit(cache=True, inline='always')
def _seed_update(x: np.ndarray, P: np.ndarray, y: np.ndarray, r_diag: np.ndarray, g: float,
                 innovations: Innovations | None, k: int) -> None:
    """:func:`seed_ekf_update` (the run loop calls this one, merged into it)."""
    psi_prior = x[2]
    c_psi = -math.cos(psi_prior)  # row 8 of C_k (31), at the prior
    if innovations is not None:
        _record_prior(innovations, k, x, P, y, r_diag, g, c_psi)
    sums = (0.0, 0.0, 0.0)  # of the rows' NIS terms (kept only when recording)
    if not math.isnan(y[0]):  # a_x = -g theta (31, row 1)
        res = y[0] - (-g * x[1])
        sums = _add_terms(sums, res, _scalar_update_1state(x, P, 1, -g, res, r_diag[0]))
    if not math.isnan(y[1]):  # a_y = g phi (31, row 2)
        res = y[1] - g * x[0]
        sums = _add_terms(sums, res, _scalar_update_1state(x, P, 0, g, res, r_diag[1]))
    if not math.isnan(y[5]):  # phi_mag = phi (31, row 6)
        res = y[5] - x[0]
        sums = _add_terms(sums, res, _scalar_update_1state(x, P, 0, 1.0, res, r_diag[5]))
    if not math.isnan(y[6]):  # theta_mag = theta (31, row 7)
        res = y[6] - x[1]
        sums = _add_terms(sums, res, _scalar_update_1state(x, P, 1, 1.0, res, r_diag[6]))
    if not math.isnan(y[7]):  # N_z = -sin(psi) (31, row 8), linearised at the prior
        res = y[7] - (-math.sin(psi_prior) + c_psi * (x[2] - psi_prior))
        sums = _add_terms(sums, res, _scalar_update_1state(x, P, 2, c_psi, res, r_diag[7]))
    if innovations is not None and sums[2] > 0.0:
        innovations.nis[k] = sums[0]
        innovations.logdet[k] = sums[1]
        innovations.dof[k] = sums[2]


@njit(cache=True)
def seed_ekf_update(
    x: np.ndarray, P: np.ndarray, y: np.ndarray, r_diag: np.ndarray, g: float = GRAVITY_M_S2,
    innovations: Innovations | None = None, k: int = 0,
) -> None:
    """EKF update in place with y (8,) of (30), C_k of (31) at the prior, R = diag(r_diag).

    Sequential scalar updates (exact: R diagonal); the gyro rows (2-4) are skipped (zero rows
    of C_k, zero gain), and so is a row whose measurement is NaN (not measured). The N_z row
    is linearised at the prior psi^-. ``innovations``: record step k's there (module
    docstring).
    """
    _seed_update(x, P, y, r_diag, g, innovations, k)


@njit(cache=True)
def seed_ekf_run(
    x0: np.ndarray, P0: np.ndarray, t: np.ndarray, gyro: np.ndarray, y: np.ndarray,
    q_diag: np.ndarray, r_diag: np.ndarray, g: float = GRAVITY_M_S2, store_cov: bool = True,
    innovations: Innovations | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offline run. Step 0: update the prior (x0, P0) with y[0]; step k >= 1: predict with
    gyro[k-1] over dt = t[k] - t[k-1] (29), update with y[k] (:func:`seed_ekf_update`).

    Returns the posteriors at each sample time: X (N, 3), the variances P_diag (N, 3) and,
    if store_cov, the full covariances P (N, 3, 3) (else an empty (0, 3, 3) array); fills
    ``innovations`` (``Innovations.empty(N, 5)``) if given."""
    n = t.shape[0]
    X = np.empty((n, 3))
    PD = np.empty((n, 3))
    PP = np.empty((n if store_cov else 0, 3, 3))
    x = x0.copy()
    P = P0.copy()
    for k in range(n):
        if k > 0:
            seed_ekf_predict(x, P, gyro[k - 1], t[k] - t[k - 1], q_diag)
        _seed_update(x, P, y[k], r_diag, g, innovations, k)
        store_posterior(k, x, P, X, PD, PP, store_cov)
    return X, PD, PP


# --------------------------------------------------------------------------------------------
# Typed Python API
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SeedEkfConfig:
    """Configuration of the seed attitude EKF. q: diag Q per step, rad^2 (default: (32a) as a
    density, times 1/SEED_EKF_RATE_HZ); r: diag R
    (32b), 8 entries in y's order; p0: diag P0 (not in the seed; 0.1 rad^2); x0: initial
    [phi, theta, psi] or None (accelerometer roll/pitch and tilt-compensated heading of the
    first sample); mag_calibration_samples: how many first magnetometer samples (taken as
    level, at the start) define the calibration of (27)-(28), 0 for none."""

    q: tuple[float, float, float] = Q_SEED
    r: tuple[float, ...] = R_SEED
    p0: tuple[float, float, float] = P0_SEED
    x0: tuple[float, float, float] | None = None
    g: float = GRAVITY_M_S2
    declination_rad: float = 0.0
    mag_calibration_samples: int = 50


@dataclass(frozen=True)
class SeedEkfResult:
    """Offline result: t (N,), x (N, 3) posterior [phi, theta, psi] (psi not wrapped),
    P_diag (N, 3) variances, P (N, 3, 3) covariances or None, y (N, 8) measurements, x0 (3,)
    the initial state used; innovations: those of the 5 informative rows, or None unless asked
    for."""

    t: np.ndarray
    x: np.ndarray
    P_diag: np.ndarray
    P: np.ndarray | None
    y: np.ndarray
    x0: np.ndarray
    innovations: Innovations | None = None

    @property
    def phi(self) -> np.ndarray:
        return self.x[:, 0]

    @property
    def theta(self) -> np.ndarray:
        return self.x[:, 1]

    @property
    def psi(self) -> np.ndarray:
        return self.x[:, 2]


def run_seed_ekf(
    config: SeedEkfConfig, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
    mag: np.ndarray, store_cov: bool = True, innovations: bool = False,
) -> SeedEkfResult:
    """Rerun the seed EKF over logged/simulated samples (all at the same time stamps t).
    ``store_cov=False`` keeps only the variances (saves memory on long logs); ``innovations``:
    record them too (:attr:`SeedEkfResult.innovations`)."""
    t = np.ascontiguousarray(t, dtype=np.float64)
    gyro = np.ascontiguousarray(gyro, dtype=np.float64)
    n_cal = min(config.mag_calibration_samples, len(mag))
    alignment = (mag_level_alignment(np.mean(np.asarray(mag[:n_cal]), axis=0)) if n_cal > 0
                 else None)
    y = seed_measurements(accel, gyro, mag, config.declination_rad, config.g, alignment)
    if len(config.r) != 8 or len(config.q) != 3 or len(config.p0) != 3:
        raise ValueError("SeedEkfConfig: q and p0 need 3 entries, r needs 8")
    if config.x0 is None:
        x0 = seed_initial_state(accel[0], mag[0], config.declination_rad)
    else:
        x0 = np.asarray(config.x0, dtype=np.float64)
    innov = Innovations.empty(t.shape[0], 5) if innovations else None
    X, PD, P = seed_ekf_run(
        x0, np.diag(np.asarray(config.p0, dtype=np.float64)), t, gyro, y,
        np.asarray(config.q, dtype=np.float64), np.asarray(config.r, dtype=np.float64),
        float(config.g), bool(store_cov), innov,
    )
    return SeedEkfResult(t=t, x=X, P_diag=PD, P=P if store_cov else None, y=y, x0=x0,
                         innovations=innov)
