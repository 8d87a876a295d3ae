"""Offline reruns that also record the innovations (numba kernels).

The estimates are those of the existing runs, bit for bit: these kernels call the same step
kernels in the same order (:func:`.full_ekf.full_ekf_run_aided`, :func:`.seed_ekf.seed_ekf_run`,
:func:`.altitude_kf.alt_kf_run`); they only read the prior before each update.

Innovation of a measurement group ``z`` (m rows) at step k, against the prior of that update:

    nu_k = z_k - h(x_k^-),   S_k = H_k P_k^- H_k^T + R_k,   NIS_k = nu_k^T S_k^-1 nu_k

For a consistent filter NIS_k is chi-square with m degrees of freedom. The negative
log-likelihood of the innovations (prediction-error decomposition) is
``NLL = 1/2 sum_k (NIS_k + log det S_k + m log 2 pi)``.

Groups:

* full EKF: accelerometer (m = 3; R the filter used, inflated by its |f| rule, or the aided R;
  NaN where the gate skipped the update) and magnetometer (m = 3, at the accelerometer
  posterior, as the filter fuses it; NaN without a fresh reading). The reading is normalised
  as the filter does.
* seed EKF: the 5 informative rows of (30) ``[a_x, a_y, phi_mag, theta_mag, N_z]`` (m = 5; the
  gyro rows of (31) are zero, their innovation ``g - u`` is 0 by construction and would only
  add 3 to the degrees of freedom). Rows whose measurement is NaN (no fresh magnetometer
  reading) are not fused and m is the number of rows fused. NIS is the sum of the sequential
  scalar terms ``nu_i^2 / s_i`` (each row linearised at the prior, as the kernel does), which
  equals ``nu^T S^-1 nu`` of the batch update; ``log det S = sum log s_i``.
* altitude KF (33)-(35): the barometric z (m = 1).

Arrays per step: ``nu`` (N, m), ``s_diag`` (N, m) the diagonal of S (for +-2 sigma bands),
``nis`` (N,), ``logdet`` (N,) and ``dof`` (N,) (0 where nothing was fused; NIS NaN there).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .altitude_kf import alt_kf_predict, alt_kf_update
from .full_ekf import (
    full_ekf_update_accel,
    full_ekf_update_accel_aided,
    full_ekf_update_mag,
    predict_or_reset_at_gap,
)
from .geometry import body_vector_and_jacobian, store_posterior
from .seed_ekf import _scalar_update_1state, seed_ekf_predict

LOG_2PI = math.log(2.0 * math.pi)


@njit(cache=True)
def _body_innovation(
    x: np.ndarray, P: np.ndarray, z0: float, z1: float, z2: float, n0: float, n1: float,
    n2: float, r0: float, r1: float, r2: float, h: np.ndarray, H: np.ndarray,
    nu: np.ndarray, sd: np.ndarray, s: np.ndarray, hp: np.ndarray,
) -> tuple[float, float]:
    """nu = z - S(x)^T n, S = H P_aa H^T + diag(r) (3 x 3) at x; writes nu and diag(S)
    (``s``, ``hp``: 3 x 3 scratch); returns (NIS, log det S)."""
    body_vector_and_jacobian(x[0], x[1], x[2], n0, n1, n2, h, H)
    nu[0], nu[1], nu[2] = z0 - h[0], z1 - h[1], z2 - h[2]
    # HP = H P_aa, S = HP H^T + R
    for i in range(3):
        for a in range(3):
            hp[i, a] = H[i, 0] * P[0, a] + H[i, 1] * P[1, a] + H[i, 2] * P[2, a]
    for i in range(3):
        for j in range(i, 3):
            v = hp[i, 0] * H[j, 0] + hp[i, 1] * H[j, 1] + hp[i, 2] * H[j, 2]
            s[i, j] = v
            s[j, i] = v
    s[0, 0] += r0
    s[1, 1] += r1
    s[2, 2] += r2
    sd[0], sd[1], sd[2] = s[0, 0], s[1, 1], s[2, 2]
    # 3 x 3 inverse by cofactors
    c00 = s[1, 1] * s[2, 2] - s[1, 2] * s[2, 1]
    c01 = s[1, 2] * s[2, 0] - s[1, 0] * s[2, 2]
    c02 = s[1, 0] * s[2, 1] - s[1, 1] * s[2, 0]
    det = s[0, 0] * c00 + s[0, 1] * c01 + s[0, 2] * c02
    c11 = s[0, 0] * s[2, 2] - s[0, 2] * s[2, 0]
    c12 = s[0, 1] * s[2, 0] - s[0, 0] * s[2, 1]
    c22 = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
    v0, v1, v2 = nu[0], nu[1], nu[2]
    q = (c00 * v0 * v0 + c11 * v1 * v1 + c22 * v2 * v2
         + 2.0 * (c01 * v0 * v1 + c02 * v0 * v2 + c12 * v1 * v2))
    return q / det, math.log(det)


@njit(cache=True)
def full_ekf_run_innov(
    x0: np.ndarray, P0: np.ndarray, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
    mag: np.ndarray, mag_mask: np.ndarray, n_I: np.ndarray, g: float, q_diag: np.ndarray,
    r_acc: np.ndarray, r_mag: np.ndarray, inflate_scale: float, gate: float,
    a_lin: np.ndarray, a_lin_mask: np.ndarray, a_lin_var: np.ndarray, r_acc_aided: np.ndarray,
    inflate_aided: float, gate_aided: float, max_gap: float,
):
    """:func:`.full_ekf.full_ekf_run_aided` (store_cov=False) with the innovations.

    Returns X (N, 6), P_diag (N, 6), acc_scale (N,), gaps, then for the accelerometer
    nu (N, 3), diag S (N, 3), NIS (N,), log det S (N,) and for the magnetometer the same four
    (NaN where the group was not fused)."""
    n = t.shape[0]
    X = np.empty((n, 6))
    PD = np.empty((n, 6))
    PP = np.empty((0, 6, 6))
    acc_scale = np.empty(n)
    a_nu = np.full((n, 3), np.nan)
    a_sd = np.full((n, 3), np.nan)
    a_nis = np.full(n, np.nan)
    a_ld = np.full(n, np.nan)
    m_nu = np.full((n, 3), np.nan)
    m_sd = np.full((n, 3), np.nan)
    m_nis = np.full(n, np.nan)
    m_ld = np.full(n, np.nan)
    work = np.zeros((8, 6))
    h = np.empty(3)
    H = np.empty((3, 3))
    nu = np.empty(3)
    sd = np.empty(3)
    s33 = np.empty((3, 3))
    hp = np.empty((3, 3))
    r_k = np.empty(3)
    xp = np.empty(6)
    Pp = np.empty((6, 6))
    x = x0.copy()
    P = P0.copy()
    gaps = 0
    for k in range(n):
        if k > 0 and predict_or_reset_at_gap(x, P, P0, gyro[k - 1], t[k] - t[k - 1], q_diag,
                                             max_gap, work):
            gaps += 1
        xp[:] = x
        Pp[:, :] = P
        f = accel[k]
        if a_lin_mask[k]:
            for i in range(3):
                r_k[i] = r_acc_aided[i] + a_lin_var[k]
            scale = full_ekf_update_accel_aided(
                x, P, f, a_lin[k], g, r_k, inflate_aided, gate_aided, work)
            n0, n1, n2 = a_lin[k, 0], a_lin[k, 1], a_lin[k, 2] - g
        else:
            for i in range(3):
                r_k[i] = r_acc[i]
            scale = full_ekf_update_accel(x, P, f, g, r_acc, inflate_scale, gate, work)
            n0, n1, n2 = 0.0, 0.0, -g
        acc_scale[k] = scale
        if scale != np.inf:
            q, ld = _body_innovation(xp, Pp, f[0], f[1], f[2], n0, n1, n2, r_k[0] * scale,
                                     r_k[1] * scale, r_k[2] * scale, h, H, nu, sd, s33, hp)
            a_nu[k] = nu
            a_sd[k] = sd
            a_nis[k] = q
            a_ld[k] = ld
        if mag_mask[k]:
            xp[:] = x
            Pp[:, :] = P
            if full_ekf_update_mag(x, P, mag[k], n_I, r_mag, work):
                m = mag[k]
                nrm = math.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])
                q, ld = _body_innovation(xp, Pp, m[0] / nrm, m[1] / nrm, m[2] / nrm, n_I[0],
                                         n_I[1], n_I[2], r_mag[0], r_mag[1], r_mag[2], h, H,
                                         nu, sd, s33, hp)
                m_nu[k] = nu
                m_sd[k] = sd
                m_nis[k] = q
                m_ld[k] = ld
        store_posterior(k, x, P, X, PD, PP, False)
    return X, PD, acc_scale, gaps, a_nu, a_sd, a_nis, a_ld, m_nu, m_sd, m_nis, m_ld


@njit(cache=True)
def _seed_row(x: np.ndarray, P: np.ndarray, j: int, c: float, residual: float, r: float,
               acc: np.ndarray) -> None:
    """One sequential scalar row of (31): accumulate nu_i^2 / s_i, log s_i and the count in
    ``acc``, then the kernel's own scalar update."""
    s = c * c * P[j, j] + r
    acc[0] += residual * residual / s
    acc[1] += math.log(s)
    acc[2] += 1.0
    _scalar_update_1state(x, P, j, c, residual, r)


@njit(cache=True)
def seed_ekf_run_innov(
    x0: np.ndarray, P0: np.ndarray, t: np.ndarray, gyro: np.ndarray, y: np.ndarray,
    q_diag: np.ndarray, r_diag: np.ndarray, g: float = 9.81,
):
    """:func:`.seed_ekf.seed_ekf_run` (store_cov=False) with the innovations of the 5
    informative rows [a_x, a_y, phi_mag, theta_mag, N_z] of (30). A NaN measurement row is not
    fused (e.g. no fresh magnetometer reading); with all rows finite the estimate is
    :func:`.seed_ekf.seed_ekf_run`'s.

    Returns X (N, 3), P_diag (N, 3), nu (N, 5) (prior innovations, NaN where not fused),
    diag S (N, 5) (at the prior), NIS (N,), log det S (N,), dof (N,)."""
    n = t.shape[0]
    X = np.empty((n, 3))
    PD = np.empty((n, 3))
    PP = np.empty((0, 3, 3))
    nu = np.full((n, 5), np.nan)
    sd = np.full((n, 5), np.nan)
    nis = np.full(n, np.nan)
    ld = np.full(n, np.nan)
    dof = np.zeros(n)
    acc = np.zeros(3)
    x = x0.copy()
    P = P0.copy()
    rows = (0, 1, 5, 6, 7)
    for k in range(n):
        if k > 0:
            seed_ekf_predict(x, P, gyro[k - 1], t[k] - t[k - 1], q_diag)
        yk = y[k]
        psi_prior = x[2]
        cz = -math.cos(psi_prior)
        # prior innovations and diag S (record only)
        prior = (-g * x[1], g * x[0], x[0], x[1], -math.sin(psi_prior))
        cols = (1, 0, 0, 1, 2)
        coef = (-g, g, 1.0, 1.0, cz)
        for i in range(5):
            if yk[rows[i]] == yk[rows[i]]:
                nu[k, i] = yk[rows[i]] - prior[i]
                sd[k, i] = coef[i] * coef[i] * P[cols[i], cols[i]] + r_diag[rows[i]]
        acc[:] = 0.0
        # the sequence of seed_ekf_update, rows skipped where y is NaN
        if yk[0] == yk[0]:  # a_x = -g theta (31, row 1)
            _seed_row(x, P, 1, -g, yk[0] - (-g * x[1]), r_diag[0], acc)
        if yk[1] == yk[1]:  # a_y = g phi (31, row 2)
            _seed_row(x, P, 0, g, yk[1] - g * x[0], r_diag[1], acc)
        if yk[5] == yk[5]:  # phi_mag = phi (31, row 6)
            _seed_row(x, P, 0, 1.0, yk[5] - x[0], r_diag[5], acc)
        if yk[6] == yk[6]:  # theta_mag = theta (31, row 7)
            _seed_row(x, P, 1, 1.0, yk[6] - x[1], r_diag[6], acc)
        if yk[7] == yk[7]:  # N_z = -sin(psi), linearised at the prior (31, row 8)
            hz = -math.sin(psi_prior) + cz * (x[2] - psi_prior)
            _seed_row(x, P, 2, cz, yk[7] - hz, r_diag[7], acc)
        if acc[2] > 0:
            nis[k] = acc[0]
            ld[k] = acc[1]
            dof[k] = acc[2]
        store_posterior(k, x, P, X, PD, PP, False)
    return X, PD, nu, sd, nis, ld, dof


@njit(cache=True)
def alt_kf_run_innov(
    x0: np.ndarray, P0: np.ndarray, t: np.ndarray, z_meas: np.ndarray, q_diag: np.ndarray,
    r_m2: float,
):
    """:func:`.altitude_kf.alt_kf_run` (store_cov=False) with the innovations of (34):
    nu = z - z^-, S = P^-_zz + R. Returns X (N, 2), P_diag (N, 2), nu (N,), S (N,)
    (NaN where z_meas is NaN)."""
    n = t.shape[0]
    X = np.empty((n, 2))
    PD = np.empty((n, 2))
    PP = np.empty((0, 2, 2))
    nu = np.full(n, np.nan)
    s = np.full(n, np.nan)
    x = x0.copy()
    P = P0.copy()
    for k in range(n):
        if k > 0:
            alt_kf_predict(x, P, t[k] - t[k - 1], q_diag)
        zk = z_meas[k]
        if zk == zk:
            nu[k] = zk - x[1]
            s[k] = P[1, 1] + r_m2
            alt_kf_update(x, P, zk, r_m2)
        store_posterior(k, x, P, X, PD, PP, False)
    return X, PD, nu, s
