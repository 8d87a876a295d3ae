"""Plain filterpy references for the numba estimators (used by the tests and the bench).

These are written independently of the kernels, in numpy, with the textbook batch update of
``filterpy`` (all rows at once, Joseph form), so that agreement checks the kernels' algebra
(sequential scalar updates, dropped gyro rows, structured predict). What is not algebra but
a rule, the full EKF's accelerometer weighting and gate, is the filter's own
(:func:`.full_ekf_updates.accel_r_scale`), so that the twins apply the same rule.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter
from scipy.spatial.transform import Rotation

from analysis.model.airframe import GRAVITY_M_S2

from .full_ekf_updates import accel_r_scale


# --------------------------------------------------------------------------------------------
# Seed EKF (29)-(32)
# --------------------------------------------------------------------------------------------
def seed_hx(x: np.ndarray, u: np.ndarray, g: float) -> np.ndarray:
    """h(x) + D u of (30): [-g theta, g phi, u, phi, theta, -sin(psi)]."""
    return np.array([-g * x[1], g * x[0], u[0], u[1], u[2], x[0], x[1], -math.sin(x[2])])


def seed_jacobian(x: np.ndarray, g: float) -> np.ndarray:
    """C_k of (31) at x."""
    C = np.zeros((8, 3))
    C[0, 1] = -g
    C[1, 0] = g
    C[5, 0] = 1.0
    C[6, 1] = 1.0
    C[7, 2] = -math.cos(x[2])
    return C


def run_seed_ekf_filterpy(
    x0: np.ndarray, P0: np.ndarray, t: np.ndarray, gyro: np.ndarray, y: np.ndarray,
    q_diag: np.ndarray, r_diag: np.ndarray, g: float = GRAVITY_M_S2,
) -> tuple[np.ndarray, np.ndarray]:
    """The seed EKF with filterpy's ExtendedKalmanFilter, same schedule as seed_ekf_run."""
    kf = ExtendedKalmanFilter(dim_x=3, dim_z=8)
    kf.x = np.array(x0, dtype=np.float64)
    kf.P = np.array(P0, dtype=np.float64)
    kf.F = np.eye(3)  # (29)
    kf.Q = np.diag(q_diag)
    kf.R = np.diag(r_diag)
    n = len(t)
    X = np.empty((n, 3))
    PP = np.empty((n, 3, 3))
    for k in range(n):
        if k > 0:
            kf.B = (t[k] - t[k - 1]) * np.eye(3)
            kf.predict(u=gyro[k - 1])
        kf.update(y[k], seed_jacobian, seed_hx, args=(g,), hx_args=(gyro[k], g))
        X[k] = kf.x
        PP[k] = kf.P
    return X, PP


# --------------------------------------------------------------------------------------------
# Altitude KF (33)-(35)
# --------------------------------------------------------------------------------------------
def run_altitude_kf_filterpy(
    x0: np.ndarray, P0: np.ndarray, t: np.ndarray, z_meas: np.ndarray, q_diag: np.ndarray,
    r_m2: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The altitude KF with filterpy's KalmanFilter, same schedule as alt_kf_run."""
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.x = np.array(x0, dtype=np.float64)
    kf.P = np.array(P0, dtype=np.float64)
    kf.H = np.array([[0.0, 1.0]])  # (34)
    kf.Q = np.diag(q_diag)
    kf.R = np.array([[r_m2]])
    n = len(t)
    X = np.empty((n, 2))
    PP = np.empty((n, 2, 2))
    for k in range(n):
        if k > 0:
            kf.F = np.array([[1.0, 0.0], [t[k] - t[k - 1], 1.0]])  # (33)
            kf.predict()
        if np.isfinite(z_meas[k]):
            kf.update(np.array([z_meas[k]]))
        X[k] = kf.x
        PP[k] = kf.P
    return X, PP


# --------------------------------------------------------------------------------------------
# Full EKF
# --------------------------------------------------------------------------------------------
def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _drx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[0.0, 0.0, 0.0], [0.0, -s, -c], [0.0, c, -s]])


def _dry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, 0.0, c], [0.0, 0.0, 0.0], [-c, 0.0, -s]])


def _drz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


def dcm(phi: float, theta: float, psi: float) -> np.ndarray:
    """S = Rz(psi) Ry(theta) Rx(phi) (15), body -> NED."""
    return _rz(psi) @ _ry(theta) @ _rx(phi)


def euler_T(phi: float, theta: float) -> np.ndarray:
    """T (16): body rates -> Euler-angle rates."""
    sf, cf, tt, sec = math.sin(phi), math.cos(phi), math.tan(theta), 1.0 / math.cos(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf * sec, cf * sec]])


def body_hx(x: np.ndarray, n: np.ndarray) -> np.ndarray:
    """S(x)^T n."""
    return dcm(x[0], x[1], x[2]).T @ n


def body_jacobian(x: np.ndarray, n: np.ndarray) -> np.ndarray:
    """d (S^T n) / d x, 3 x len(x) (zero on the biases), by the product rule on (15)."""
    phi, theta, psi = x[0], x[1], x[2]
    H = np.zeros((3, len(x)))
    H[:, 0] = (_rz(psi) @ _ry(theta) @ _drx(phi)).T @ n
    H[:, 1] = (_rz(psi) @ _dry(theta) @ _rx(phi)).T @ n
    H[:, 2] = (_drz(psi) @ _ry(theta) @ _rx(phi)).T @ n
    return H


def full_transition_jacobian(x: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """F = I + dt d f / d x for f = [T(phi, theta) (omega - b), 0] (16), analytically."""
    phi, theta = x[0], x[1]
    w = omega - x[3:6]
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sec = 1.0 / ct
    a = sf * w[1] + cf * w[2]
    b = cf * w[1] - sf * w[2]
    J = np.zeros((len(x), len(x)))  # 6 states, or 9 with the magnetometer biases (F = I)
    J[0, 0] = st * sec * b
    J[0, 1] = a * sec**2
    J[1, 0] = -a
    J[2, 0] = b * sec
    J[2, 1] = a * st * sec**2
    J[0:3, 3:6] = -euler_T(phi, theta)
    return np.eye(len(x)) + dt * J


class FullEkfFilterpy(ExtendedKalmanFilter):
    """The full-model EKF on filterpy: predict_x does the non-linear kinematics (16)."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray, n_I: np.ndarray, g: float = GRAVITY_M_S2,
                 field_scale: float = 0.0):
        super().__init__(dim_x=len(x0), dim_z=3)
        self.field_scale = field_scale
        self.x = np.array(x0, dtype=np.float64)
        self.P = np.array(P0, dtype=np.float64)
        self.n_I = np.asarray(n_I, dtype=np.float64)
        self.g = g

    def predict_x(self, u=0) -> None:
        omega, dt = u
        x = self.x.copy()
        x[0:3] = self.x[0:3] + dt * euler_T(self.x[0], self.x[1]) @ (omega - self.x[3:6])
        self.x = x

    def step_predict(self, omega: np.ndarray, dt: float, q_diag: np.ndarray) -> None:
        self.F = full_transition_jacobian(self.x, omega, dt)
        self.Q = np.diag(q_diag) * dt
        self.predict(u=(omega, dt))

    def update_accel(self, f: np.ndarray, r_acc: np.ndarray, scale: float) -> None:
        n = np.array([0.0, 0.0, -self.g])
        self.update(f, body_jacobian, body_hx, R=np.diag(r_acc) * scale, args=(n,),
                    hx_args=(n,))

    def update_mag(self, mag: np.ndarray, r_mag: np.ndarray) -> None:
        if len(self.x) == 9:  # hard iron: z = m / |B|, h = S^T n_I + b, H = [H_a, 0, I]
            d = self.field_scale if self.field_scale > 0 else np.linalg.norm(mag)
            self.update(mag / d, mag_bias_jacobian, mag_bias_hx, R=np.diag(r_mag),
                        args=(self.n_I,), hx_args=(self.n_I,))
            return
        m = mag / np.linalg.norm(mag)
        self.update(m, body_jacobian, body_hx, R=np.diag(r_mag), args=(self.n_I,),
                    hx_args=(self.n_I,))


def mag_bias_hx(x: np.ndarray, n: np.ndarray) -> np.ndarray:
    """S(x)^T n + b, b = x[6:9] (the magnetometer's hard iron, units of the field)."""
    return body_hx(x, n) + x[6:9]


def mag_bias_jacobian(x: np.ndarray, n: np.ndarray) -> np.ndarray:
    """d (S^T n + b) / d x, 3 x 9: the body-vector Jacobian and I on b."""
    H = body_jacobian(x, n)
    H[:, 6:9] = np.eye(3)
    return H


def run_full_ekf_filterpy(
    x0: np.ndarray, P0: np.ndarray, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
    mag: np.ndarray, mag_mask: np.ndarray, n_I: np.ndarray, g: float, q_diag: np.ndarray,
    r_acc: np.ndarray, r_mag: np.ndarray, inflate_scale: float, gate: float,
    field_scale: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The full EKF on filterpy, same schedule and arguments as full_ekf_run (x0 of 6
    states, or 9 with the magnetometer biases)."""
    kf = FullEkfFilterpy(x0, P0, n_I, g, field_scale)
    n = len(t)
    nx = len(x0)
    X = np.empty((n, nx))
    PP = np.empty((n, nx, nx))
    for k in range(n):
        if k > 0:
            kf.step_predict(gyro[k - 1], t[k] - t[k - 1], q_diag)
        scale = accel_r_scale(accel[k], g, inflate_scale, gate)
        if np.isfinite(scale):
            kf.update_accel(accel[k], r_acc, scale)
        if mag_mask[k]:
            kf.update_mag(mag[k], r_mag)
        X[k] = kf.x
        PP[k] = kf.P
    return X, PP


# --------------------------------------------------------------------------------------------
# Height filter (barometer, GNSS height, barometer bias)
# --------------------------------------------------------------------------------------------
#: Measurement rows of the height filter, by kind (BARO, GNSS, VZ of .height_kf).
HEIGHT_ROWS = np.array([[1.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def run_height_kf_filterpy(
    x0: np.ndarray, P0: np.ndarray, t: np.ndarray, y: np.ndarray, kind: np.ndarray,
    r: np.ndarray, q_w: float, q_b: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The height filter with filterpy's KalmanFilter, same schedule as height_kf_run:
    F = [[1, dt, 0], [0, 1, 0], [0, 0, 1]], Q from the white-acceleration densities."""
    kf = KalmanFilter(dim_x=3, dim_z=1)
    kf.x = np.array(x0, dtype=np.float64)
    kf.P = np.array(P0, dtype=np.float64)
    n = len(t)
    X = np.empty((n, 3))
    PP = np.empty((n, 3, 3))
    for k in range(n):
        dt = t[k] - t[k - 1] if k > 0 else 0.0
        if dt > 0:
            kf.F = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
            kf.Q = np.array([[q_w * dt**3 / 3, q_w * dt**2 / 2, 0.0],
                             [q_w * dt**2 / 2, q_w * dt, 0.0], [0.0, 0.0, q_b * dt]])
            kf.predict()
        if np.isfinite(y[k]):
            kf.update(np.array([y[k]]), R=np.array([[r[k]]]),
                      H=HEIGHT_ROWS[int(kind[k])].reshape(1, 3))
        X[k] = kf.x
        PP[k] = kf.P
    return X, PP


# --------------------------------------------------------------------------------------------
# Inertial EKF (error state, accelerometer and gyro as inputs)
# --------------------------------------------------------------------------------------------
def skew(v: np.ndarray) -> np.ndarray:
    """[v x]: skew(v) @ u == np.cross(v, u)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def ins_transition(S: np.ndarray, f_corrected: np.ndarray, dt: float) -> np.ndarray:
    """F = I + dt A of the 16 error states [dtheta, dv, dp, db_g, db_a, db_baro] from the
    inertial EKF's docstring: dtheta' = -S db_g, dv' = -[S f' x] dtheta - S db_a, dp' = dv."""
    A = np.zeros((16, 16))
    A[0:3, 9:12] = -S
    A[3:6, 0:3] = -skew(S @ f_corrected)
    A[3:6, 12:15] = -S
    A[6:9, 3:6] = np.eye(3)
    return np.eye(16) + dt * A


def ins_process_noise(noise: np.ndarray, dt: float) -> np.ndarray:
    """Q per step, PX4 EKF2's way, for noise = [sigma_g, sigma_a, sigma_bg, sigma_ba,
    nsd_baro]: (sigma dt)^2 on the angles, velocities, gyro and accel biases (standard
    deviations per IMU sample), nsd^2 dt on the baro bias (a spectral density)."""
    sg, sa, sbg, sba = (float(s) * dt for s in noise[:4])
    d = np.concatenate([np.full(3, sg**2), np.full(3, sa**2), np.zeros(3), np.full(3, sbg**2),
                        np.full(3, sba**2), [float(noise[4]) ** 2 * dt]])
    return np.diag(d)


class InsEkfFilterpy:
    """The inertial EKF with scipy's rotations for the nominal state and filterpy's
    KalmanFilter on the error state (x = 0 before each step, injected and reset after each
    update): the kernels' twin, written from the module docstring of :mod:`.ins_ekf`."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray):
        x0 = np.asarray(x0, dtype=np.float64)
        self.attitude = Rotation.from_quat(x0[[1, 2, 3, 0]])  # scipy: scalar last
        self.v = x0[4:7].copy()
        self.p = x0[7:10].copy()
        self.b_g = x0[10:13].copy()
        self.b_a = x0[13:16].copy()
        self.b_baro = float(x0[16])
        self.kf = KalmanFilter(dim_x=16, dim_z=3)
        self.kf.P = np.array(P0, dtype=np.float64)

    @property
    def S(self) -> np.ndarray:
        """Body to NED."""
        return self.attitude.as_matrix()

    def state(self) -> np.ndarray:
        """The nominal state in the kernels' layout (quaternion w, x, y, z with w >= 0)."""
        q = self.attitude.as_quat()
        q = np.array([q[3], q[0], q[1], q[2]])
        if q[0] < 0:
            q = -q
        return np.concatenate([q, self.v, self.p, self.b_g, self.b_a, [self.b_baro]])

    def predict(self, gyro: np.ndarray, accel: np.ndarray, dt: float, g: float,
                noise: np.ndarray) -> None:
        """Strapdown over dt with one IMU sample, and P through filterpy's predict."""
        S = self.S
        f = np.asarray(accel) - self.b_a
        a = S @ f + np.array([0.0, 0.0, g])
        self.p = self.p + self.v * dt + a * dt**2 / 2
        self.v = self.v + a * dt
        self.attitude = self.attitude * Rotation.from_rotvec((gyro - self.b_g) * dt)
        self.kf.x = np.zeros(16)
        self.kf.predict(F=ins_transition(S, f, dt), Q=ins_process_noise(noise, dt))

    def update(self, nu: np.ndarray, H: np.ndarray, r_diag: np.ndarray) -> np.ndarray:
        """filterpy's batch update of the error state (z = the innovation, at x = 0), then
        the injection; returns dx."""
        self.kf.x = np.zeros(16)
        self.kf.update(np.asarray(nu, dtype=np.float64), R=np.diag(r_diag), H=H)
        dx = self.kf.x.copy()
        self.attitude = Rotation.from_rotvec(dx[0:3]) * self.attitude  # NED-frame error
        self.v = self.v + dx[3:6]
        self.p = self.p + dx[6:9]
        self.b_g = self.b_g + dx[9:12]
        self.b_a = self.b_a + dx[12:15]
        self.b_baro += dx[15]
        self.kf.x = np.zeros(16)
        return dx

    def velocity_rows(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """nu, H of a NED velocity: its finite rows only (a NaN down velocity: two rows)."""
        rows = np.flatnonzero(np.isfinite(v))
        H = np.zeros((3, 16))
        H[:, 3:6] = np.eye(3)
        return (np.asarray(v) - self.v)[rows], H[rows]

    def height_rows(self, z: float, with_bias: bool) -> tuple[np.ndarray, np.ndarray]:
        """nu, H of a height (NED z): p_z + b_baro for the barometer, p_z for the GNSS."""
        H = np.zeros((1, 16))
        H[0, 8] = 1.0
        if with_bias:
            H[0, 15] = 1.0
        return np.array([z - self.p[2] - (self.b_baro if with_bias else 0.0)]), H

    def mag_rows(self, m: np.ndarray, field_I: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """nu, H of a magnetometer reading: h = S^T B_I; S_true = (I + [dtheta x]) S gives
        h = S^T (B_I - dtheta x B_I) = S^T B_I + S^T [B_I x] dtheta."""
        S = self.S
        H = np.zeros((3, 16))
        H[:, 0:3] = S.T @ skew(field_I)
        return np.asarray(m) - S.T @ field_I, H
