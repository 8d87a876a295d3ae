"""The inertial EKF's kernels (:mod:`analysis.estimators.ins_ekf` says the model): the error
state's layout, the quaternion geometry, the strapdown prediction, the batch update with its
gate, the measurement models (velocity, height, magnetometer, yaw) and the resets.

All ``@njit(cache=True)``, in place, float64; the run loop (:func:`.ins_ekf.ins_run`) and the
external aiding (:mod:`.ins_external`) call them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from analysis.estimators.outputs import Innovations

N_NOMINAL = 17
N_ERROR = 16
#: error-state offsets
ATT, VEL, POS, BG, BA, BB = 0, 3, 6, 9, 12, 15


# --------------------------------------------------------------------------------------------
# Geometry (quaternion w, x, y, z; body to NED)
# --------------------------------------------------------------------------------------------
@njit(cache=True)
def quat_to_dcm(q: np.ndarray, S: np.ndarray) -> None:
    """S (3, 3) body to NED from the unit quaternion q."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    S[0, 0] = 1 - 2 * (y * y + z * z)
    S[0, 1] = 2 * (x * y - w * z)
    S[0, 2] = 2 * (x * z + w * y)
    S[1, 0] = 2 * (x * y + w * z)
    S[1, 1] = 1 - 2 * (x * x + z * z)
    S[1, 2] = 2 * (y * z - w * x)
    S[2, 0] = 2 * (x * z - w * y)
    S[2, 1] = 2 * (y * z + w * x)
    S[2, 2] = 1 - 2 * (x * x + y * y)


@njit(cache=True)
def _quat_mul_rotvec(q: np.ndarray, r0: float, r1: float, r2: float, left: bool) -> None:
    """q <- q (x) exp(r / 2) (``left`` False: a body-frame rotation r) or exp(r / 2) (x) q
    (``left`` True: an NED-frame rotation), normalised."""
    angle = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if angle > 1e-12:
        s = math.sin(angle / 2) / angle
        dw, dx, dy, dz = math.cos(angle / 2), r0 * s, r1 * s, r2 * s
    else:
        dw, dx, dy, dz = 1.0, r0 / 2, r1 / 2, r2 / 2
    if left:
        aw, ax, ay, az, bw, bx, by, bz = dw, dx, dy, dz, q[0], q[1], q[2], q[3]
    else:
        aw, ax, ay, az, bw, bx, by, bz = q[0], q[1], q[2], q[3], dw, dx, dy, dz
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0:  # one sign: the scalar part non-negative
        n = -n
    q[0], q[1], q[2], q[3] = w / n, x / n, y / n, z / n


# --------------------------------------------------------------------------------------------
# Predict and update
# --------------------------------------------------------------------------------------------
@njit(cache=True)
def ins_predict(x: np.ndarray, P: np.ndarray, gyro: np.ndarray, accel: np.ndarray, dt: float,
                g: float, noise: np.ndarray) -> None:
    """Strapdown mechanisation over ``dt`` with the IMU sample (gyro, accel), and
    ``P = F P F^T + Q`` (module docstring)."""
    q = x[0:4]
    S = np.empty((3, 3))
    quat_to_dcm(q, S)
    w0, w1, w2 = gyro[0] - x[10], gyro[1] - x[11], gyro[2] - x[12]
    f = np.empty(3)
    f[0], f[1], f[2] = accel[0] - x[13], accel[1] - x[14], accel[2] - x[15]
    sf = S @ f  # the specific force in NED
    a = sf.copy()
    a[2] += g
    for i in range(3):
        x[7 + i] += x[4 + i] * dt + 0.5 * a[i] * dt * dt
        x[4 + i] += a[i] * dt
    _quat_mul_rotvec(x, w0 * dt, w1 * dt, w2 * dt, False)
    # F = I + dt A (error state)
    F = np.eye(N_ERROR)
    for i in range(3):
        for j in range(3):
            F[ATT + i, BG + j] = -S[i, j] * dt
            F[VEL + i, BA + j] = -S[i, j] * dt
        F[POS + i, VEL + i] = dt
    # -[sf x] dtheta
    F[VEL + 0, ATT + 1] = sf[2] * dt
    F[VEL + 0, ATT + 2] = -sf[1] * dt
    F[VEL + 1, ATT + 0] = -sf[2] * dt
    F[VEL + 1, ATT + 2] = sf[0] * dt
    F[VEL + 2, ATT + 0] = sf[1] * dt
    F[VEL + 2, ATT + 1] = -sf[0] * dt
    P[:, :] = F @ P @ F.T
    d_ang = (noise[0] * dt) ** 2
    d_vel = (noise[1] * dt) ** 2
    d_bg = (noise[2] * dt) ** 2
    d_ba = (noise[3] * dt) ** 2
    for i in range(3):
        P[ATT + i, ATT + i] += d_ang
        P[VEL + i, VEL + i] += d_vel
        P[BG + i, BG + i] += d_bg
        P[BA + i, BA + i] += d_ba
    P[BB, BB] += noise[4] ** 2 * dt  # a spectral density, as EKF2's baro_bias_nsd


@njit(cache=True)
def inject(x: np.ndarray, dx: np.ndarray) -> None:
    """Add the error state to the nominal state (the attitude error is an NED rotation)."""
    _quat_mul_rotvec(x, dx[0], dx[1], dx[2], True)
    for i in range(3, N_ERROR):
        x[i + 1] += dx[i]


@njit(cache=True)
def ins_update(x: np.ndarray, P: np.ndarray, nu: np.ndarray, H: np.ndarray,
               r_diag: np.ndarray, gate: float, innovations: Innovations | None,
               k: int) -> bool:
    """One batch EKF update of m rows (``nu = z - h(x^-)``, H (m, 16), R diagonal), recorded
    at step k; skipped (returns False) when a row's test ratio ``nu_i^2 / (gate^2 S_ii)``
    exceeds 1 (gate <= 0: never)."""
    m = nu.shape[0]
    PHt = P @ H.T
    Smat = H @ PHt
    for i in range(m):
        Smat[i, i] += r_diag[i]
    Sinv = np.linalg.inv(Smat)
    nis = 0.0
    for i in range(m):
        for j in range(m):
            nis += nu[i] * Sinv[i, j] * nu[j]
    if innovations is not None:
        for i in range(m):
            innovations.nu[k, i] = nu[i]
            innovations.s_diag[k, i] = Smat[i, i]
        innovations.nis[k] = nis
        innovations.logdet[k] = math.log(np.linalg.det(Smat))
        innovations.dof[k] = m
    if gate > 0.0:  # EKF2's test ratio nu_i^2 / (gate^2 S_ii): one row over 1 rejects all
        for i in range(m):
            if nu[i] * nu[i] > gate * gate * Smat[i, i]:
                return False
    K = PHt @ Sinv
    dx = K @ nu
    IKH = np.eye(N_ERROR) - K @ H
    P[:, :] = IKH @ P @ IKH.T + (K * r_diag) @ K.T
    inject(x, dx)
    return True


@njit(cache=True)
def ins_velocity_h(x: np.ndarray, v: np.ndarray, nu: np.ndarray, H: np.ndarray) -> None:
    """Velocity NED: nu = v_meas - v, H = [0 I 0 0 0 0]."""
    H[:, :] = 0.0
    for i in range(3):
        nu[i] = v[i] - x[4 + i]
        H[i, VEL + i] = 1.0


@njit(cache=True)
def ins_height_h(x: np.ndarray, z: float, with_bias: bool, nu: np.ndarray,
                 H: np.ndarray) -> None:
    """A height as NED z: ``p_z + b_baro`` (barometer, ``with_bias``) or ``p_z`` (GNSS)."""
    H[:, :] = 0.0
    H[0, POS + 2] = 1.0
    pred = x[9]
    if with_bias:
        H[0, BB] = 1.0
        pred += x[16]
    nu[0] = z - pred


@njit(cache=True)
def ins_mag_h(x: np.ndarray, m: np.ndarray, n_I: np.ndarray, nu: np.ndarray,
              H: np.ndarray) -> None:
    """Magnetometer (19): h = S^T n_I, H_dtheta = S^T [n_I x] (n_I the earth field in the
    reading's unit)."""
    S = np.empty((3, 3))
    quat_to_dcm(x[0:4], S)
    h = S.T @ n_I
    nx = np.zeros((3, 3))
    nx[0, 1], nx[0, 2] = -n_I[2], n_I[1]
    nx[1, 0], nx[1, 2] = n_I[2], -n_I[0]
    nx[2, 0], nx[2, 1] = -n_I[1], n_I[0]
    Hd = S.T @ nx
    H[:, :] = 0.0
    for i in range(3):
        nu[i] = m[i] - h[i]
        for j in range(3):
            H[i, ATT + j] = Hd[i, j]


@njit(cache=True)
def reset_state(x: np.ndarray, P: np.ndarray, error_index: int, value: float,
                variance: float) -> None:
    """Set one state to ``value`` (nominal index = error index + 1: the quaternion has four
    entries for three errors) with ``variance`` and no correlation to the others: EKF2's reset
    of a state whose measurements its gate has rejected for too long."""
    x[error_index + 1] = value
    for j in range(N_ERROR):
        P[error_index, j] = 0.0
        P[j, error_index] = 0.0
    P[error_index, error_index] = variance


@njit(cache=True)
def ins_yaw_h(x: np.ndarray, yaw: float, nu: np.ndarray, H: np.ndarray) -> None:
    """A heading (external vision's, a dual-antenna GNSS's) as the 3-2-1 Euler yaw
    ``psi = atan2(S10, S00)``: ``nu = wrap(yaw - psi)`` and its derivative by the NED-frame
    attitude error (``S_true = (I + [dtheta x]) S``, so ``dS00 = dy S20 - dz S10``,
    ``dS10 = dz S00 - dx S20``): ``H = [-S00 S20, -S10 S20, S00^2 + S10^2] / (S00^2 + S10^2)``,
    which is ``[0, 0, 1]`` when level, as EKF2's yaw observation."""
    S = np.empty((3, 3))
    quat_to_dcm(x[0:4], S)
    s00, s10, s20 = S[0, 0], S[1, 0], S[2, 0]
    horizontal = s00 * s00 + s10 * s10
    H[:, :] = 0.0
    H[0, ATT + 0] = -s00 * s20 / horizontal
    H[0, ATT + 1] = -s10 * s20 / horizontal
    H[0, ATT + 2] = 1.0
    d = yaw - math.atan2(s10, s00)
    nu[0] = math.atan2(math.sin(d), math.cos(d))


@njit(cache=True)
def reset_yaw(x: np.ndarray, P: np.ndarray, yaw: float, variance: float) -> None:
    """Turn the attitude about NED down onto heading ``yaw`` (roll and pitch kept) with
    ``variance`` on the yaw error and no correlation to the others: EKF2's
    ``resetQuatStateYaw`` when a heading source starts, or after its gate has rejected it too
    long."""
    S = np.empty((3, 3))
    quat_to_dcm(x[0:4], S)
    d = yaw - math.atan2(S[1, 0], S[0, 0])
    _quat_mul_rotvec(x, 0.0, 0.0, math.atan2(math.sin(d), math.cos(d)), True)
    for j in range(N_ERROR):
        P[ATT + 2, j] = 0.0
        P[j, ATT + 2] = 0.0
    P[ATT + 2, ATT + 2] = variance
