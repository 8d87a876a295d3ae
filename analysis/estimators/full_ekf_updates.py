"""The full EKF's measurement updates (:mod:`.full_ekf` has the models and the defaults).

The accelerometer (17), plain (``a = 0``) and aided (the linear acceleration ``a`` known), with
its |f| rule (:func:`accel_r_scale`), and the magnetometer (19), with or without the
hard-iron states: each a body vector ``z = S(x)^T n + b + v`` fused as three exact sequential
scalar updates at the prior's linearisation (:func:`fuse_specific_force`, :func:`fuse_mag`,
merged into :func:`.full_ekf.full_ekf_run`; the callable kernels ``full_ekf_update_*``), which
record the group's innovations (:mod:`.outputs`) when given an :class:`Innovations` to fill.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .geometry import body_vector_and_jacobian
from .outputs import Innovations

#: The first of the magnetometer's bias states (x of 9: [angles, gyro biases, b_m]).
MAG_BIAS_INDEX = 6

#: A 3-vector as the update kernels pass it on: a tuple (no allocation, kept in registers).
Vector3 = tuple[float, float, float]


# Numba compiles each kernel on its own and a call to another one costs reference counting on
# every array argument, a few tens of ns: the kernels below marked inline='always' are merged
# into the run loop (and into the public update kernels) when numba compiles them.
@njit(cache=True, inline='always')
def _record_body_innovation(innovations: Innovations, k: int, P: np.ndarray, z: Vector3,
                            h: np.ndarray, H: np.ndarray, r: Vector3,
                            scratch: np.ndarray, nb: int) -> None:
    """Step k's innovations of z = S(x)^T n + b + v at the prior: nu = z - h(x^-) (h with
    the bias b at x[nb:nb + 3] when nb > 0), S = H P H^T + R (3 x 3; H = [H_a, 0, I] with
    the bias, [H_a, 0] without), NIS = nu^T S^-1 nu, log det S (``scratch``: 3 x >= 6)."""
    nu = innovations.nu[k]
    for i in range(3):
        nu[i] = z[i] - h[i]
    hp = scratch[:, 0:3]
    s = scratch[:, 3:6]
    for i in range(3):
        for a in range(3):
            hp[i, a] = H[i, 0] * P[0, a] + H[i, 1] * P[1, a] + H[i, 2] * P[2, a]
    for i in range(3):
        for j in range(i, 3):
            v = hp[i, 0] * H[j, 0] + hp[i, 1] * H[j, 1] + hp[i, 2] * H[j, 2]
            if nb > 0:  # + H_a P_ab + P_ba H_a^T + P_bb
                for a in range(3):
                    v += H[i, a] * P[a, nb + j] + P[nb + i, a] * H[j, a]
                v += P[nb + i, nb + j]
            s[i, j] = v
            s[j, i] = v
    for i in range(3):
        s[i, i] += r[i]
        innovations.s_diag[k, i] = s[i, i]
    # S^-1 by cofactors (S symmetric)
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
    innovations.nis[k] = q / det
    innovations.logdet[k] = math.log(det)
    innovations.dof[k] = 3.0


@njit(cache=True, inline='always')
def _fuse_body_vector(
    x: np.ndarray, P: np.ndarray, z: Vector3, n: Vector3, r: Vector3, work: np.ndarray,
    innovations: Innovations | None, k: int, nb: int = 0,
) -> None:
    """EKF update with z = S(x)^T n + b + v, R = diag(r), linearised at the prior, fused as
    three exact sequential scalar updates; b = x[nb:nb + 3] when nb > 0 (the magnetometer's
    bias states), else none. ``innovations``: record step k's there (at the prior, before
    the update)."""
    nx = x.shape[0]
    H = work[0:3]
    h = work[3]
    pht = work[4]
    phi0, th0, psi0 = x[0], x[1], x[2]
    body_vector_and_jacobian(phi0, th0, psi0, n[0], n[1], n[2], h, H)
    b_prior = (0.0, 0.0, 0.0)
    if nb > 0:
        b_prior = (x[nb], x[nb + 1], x[nb + 2])
        for i in range(3):
            h[i] += b_prior[i]
    if innovations is not None:
        _record_body_innovation(innovations, k, P, z, h, H, r, work[5:8], nb)
    for i in range(3):
        zi, ri = z[i], r[i]
        hi0, hi1, hi2 = H[i, 0], H[i, 1], H[i, 2]
        # h(x^-) + H (x - x^-); the bias part of h is linear: its current value
        pred = h[i] + hi0 * (x[0] - phi0) + hi1 * (x[1] - th0) + hi2 * (x[2] - psi0)
        if nb > 0:  # h holds b^-: the bias part moves by x_b - b^-
            pred += x[nb + i] - b_prior[i]
        res = zi - pred
        for m in range(nx):
            pht[m] = P[m, 0] * hi0 + P[m, 1] * hi1 + P[m, 2] * hi2
            if nb > 0:
                pht[m] += P[m, nb + i]
        s = hi0 * pht[0] + hi1 * pht[1] + hi2 * pht[2] + ri
        if nb > 0:
            s += pht[nb + i]
        inv_s = 1.0 / s
        for m in range(nx):
            x[m] += pht[m] * inv_s * res
        for m in range(nx):
            km = pht[m] * inv_s
            for ll in range(m, nx):
                v = P[m, ll] - km * pht[ll]
                P[m, ll] = v
                P[ll, m] = v


@njit(cache=True)
def accel_r_scale(f: np.ndarray, f_expected: float, inflate_scale: float, gate: float
                  ) -> float:
    """The accelerometer's R multiplier, the filter's one rule for it: 1 + (e / inflate_scale)^2
    with e = | |f| - f_expected | (f_expected = g, or |a - g_NED| when the linear acceleration
    a is known); inf when gate > 0 and e > gate (update skipped)."""
    e = abs(math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) - f_expected)
    if gate > 0.0 and e > gate:
        return np.inf
    if inflate_scale > 0.0:
        u = e / inflate_scale
        return 1.0 + u * u
    return 1.0


@njit(cache=True)
def accel_r_scales(accel: np.ndarray, f_expected: float, inflate_scale: float,
                   gate: float) -> np.ndarray:
    """:func:`accel_r_scale` of each row of accel (N, 3)."""
    out = np.empty(accel.shape[0])
    for k in range(accel.shape[0]):
        out[k] = accel_r_scale(accel[k], f_expected, inflate_scale, gate)
    return out


@njit(cache=True)
def expected_specific_force(a0: float, a1: float, a2: float, g: float
                            ) -> tuple[Vector3, float]:
    """n = a - g_NED, what the accelerometer reads (17) with the linear acceleration a (NED),
    and |n|."""
    n = (a0, a1, a2 - g)
    return n, math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])


@njit(cache=True, inline='always')
def fuse_specific_force(
    x: np.ndarray, P: np.ndarray, f: np.ndarray, n: Vector3, f_expected: float,
    r_acc: np.ndarray, inflate_scale: float, gate: float, work: np.ndarray,
    innovations: Innovations | None, k: int,
) -> float:
    """(17): f = S^T n + v with n = a - g_NED (|n| = f_expected), R = diag(r_acc) * the scale
    of :func:`accel_r_scale`. Returns the scale (inf: skipped by the gate)."""
    scale = accel_r_scale(f, f_expected, inflate_scale, gate)
    if scale == np.inf:
        return scale
    r = (r_acc[0] * scale, r_acc[1] * scale, r_acc[2] * scale)
    _fuse_body_vector(x, P, (f[0], f[1], f[2]), n, r, work, innovations, k)
    return scale


@njit(cache=True, inline='always')
def fuse_mag(x: np.ndarray, P: np.ndarray, mag: np.ndarray, n_I: np.ndarray,
             r_mag: np.ndarray, work: np.ndarray, innovations: Innovations | None,
             k: int, field_scale: float) -> bool:
    """(19): with 6 states on the normalised reading, h = S^T n_I; with the 9 of the
    magnetometer biases on the reading divided by ``field_scale`` (gauss; <= 0: by its own
    norm), h = S^T n_I + b (hard iron, in units of the field). False (no update) for a zero
    or non-finite reading."""
    nrm = math.sqrt(mag[0] * mag[0] + mag[1] * mag[1] + mag[2] * mag[2])
    if not (nrm > 0.0) or nrm == np.inf:
        return False
    nb = MAG_BIAS_INDEX if x.shape[0] >= MAG_BIAS_INDEX + 3 else 0
    d = field_scale if nb > 0 and field_scale > 0.0 else nrm
    z = (mag[0] / d, mag[1] / d, mag[2] / d)
    _fuse_body_vector(x, P, z, (n_I[0], n_I[1], n_I[2]), (r_mag[0], r_mag[1], r_mag[2]), work,
                      innovations, k, nb)
    return True


@njit(cache=True)
def full_ekf_update_accel(
    x: np.ndarray, P: np.ndarray, f: np.ndarray, g: float, r_acc: np.ndarray,
    inflate_scale: float, gate: float, work: np.ndarray,
    innovations: Innovations | None = None, k: int = 0,
) -> float:
    """Accelerometer update in place, h_a(x) = S^T (0, 0, -g), R = diag(r_acc) * scale.
    Returns the scale used (inf: update skipped by the gate). ``innovations``: record step
    k's there."""
    return fuse_specific_force(x, P, f, (0.0, 0.0, -g), g, r_acc, inflate_scale, gate,
                               work, innovations, k)


@njit(cache=True)
def full_ekf_update_accel_aided(
    x: np.ndarray, P: np.ndarray, f: np.ndarray, a_lin: np.ndarray, g: float,
    r_acc: np.ndarray, inflate_scale: float, gate: float, work: np.ndarray,
    innovations: Innovations | None = None, k: int = 0,
) -> float:
    """Accelerometer update in place with a known linear acceleration ``a_lin`` (NED, m/s^2):
    h_a(x) = S^T (a_lin - g_NED) (17), R = diag(r_acc) * scale, the scale from
    e = | |f| - |a_lin - g_NED| | (:func:`accel_r_scale`; ``a_lin = 0`` gives exactly
    :func:`full_ekf_update_accel`). Returns the scale used (inf: skipped by the gate)."""
    n, f_expected = expected_specific_force(a_lin[0], a_lin[1], a_lin[2], g)
    return fuse_specific_force(x, P, f, n, f_expected, r_acc, inflate_scale, gate, work,
                               innovations, k)


@njit(cache=True)
def full_ekf_update_mag(
    x: np.ndarray, P: np.ndarray, mag: np.ndarray, n_I: np.ndarray, r_mag: np.ndarray,
    work: np.ndarray, innovations: Innovations | None = None, k: int = 0,
    field_scale: float = 0.0,
) -> bool:
    """Magnetometer update in place, R = diag(r_mag): with 6 states the reading is
    normalised and h_m(x) = S^T n_I (unit NED field); with 9 (magnetometer biases,
    :mod:`.full_ekf`'s module docstring) it is divided by ``field_scale`` and
    h_m(x) = S^T n_I + b. Returns False (no update) for a zero or non-finite reading.
    ``innovations``: record step k's there."""
    return fuse_mag(x, P, mag, n_I, r_mag, work, innovations, k, field_scale)
