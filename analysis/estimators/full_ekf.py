"""Full-model attitude EKF with gyro biases, for inclined earth fields (real sites, PX4 logs).

Model
-----
State ``x = [phi, theta, psi, b_gx, b_gy, b_gz]`` (rad, rad/s). Input: gyro ``omega`` (rad/s).

* predict, Euler kinematics (16) discretised with the sample period ``tau`` (forward Euler):
  ``Phi_k = Phi_{k-1} + tau T(phi, theta) (omega_{k-1} - b_{k-1})``, ``b_k = b_{k-1}``;
  ``F = I + tau d f / d x`` at ``x_{k-1}``; ``P = F P F^T + Q tau``. ``Q`` is a continuous
  *density*: ``q = [q_phi, q_theta, q_psi, q_bx, q_by, q_bz]`` in rad^2/s and
  (rad/s)^2/s, multiplied by the step ``tau`` so the filter does not depend on the rate.
* accelerometer (17, no lever arm, vehicle not accelerating):
  ``h_a(x) = S(x)^T (0, 0, -g)`` (specific force, PX4 convention), ``R_a = diag(r_acc)``.
* magnetometer (19): ``h_m(x) = S(x)^T n_I``, with ``n_I`` the unit earth field in NED and the
  reading normalised (``mag / |mag|``), ``R_m = diag(r_mag)`` (unit-less). Optional per step
  (mask), because on logs the magnetometer runs slower than the IMU.

Each update is a standard EKF update linearised at the current prior; inside one update the
three rows are fused as sequential scalar updates (exact for diagonal R: each row keeps the
linearisation point of the prior, i.e. the residual is ``z_i - h_i(x^-) - H_i (x - x^-)``).
The accelerometer update comes first, then the magnetometer (relinearised at the
accelerometer posterior), as two ``filterpy`` ``update`` calls would do.

Accelerometer robustness
------------------------
``e = | |f| - g |`` measures how far the vehicle is from "not accelerating". The accelerometer
covariance is inflated ``R_a,eff = R_a (1 + (e / inflate_scale)^2)``, and the update is skipped
when ``e > gate`` (``inflate_scale <= 0`` disables the inflation, ``gate <= 0`` the gate). The
rule is :func:`.full_ekf_updates.accel_r_scale`, the one place it is written: the plain, the
aided (with ``|a - g_NED|`` for g) and the in-flight weighting (:func:`flight_weighting`) all
call it. This only sees accelerations that change |f|; a centripetal acceleration
perpendicular to gravity of the same size passes (e.g. in a coordinated turn) - it is a
detector, not a cure.

Defaults (:class:`FullEkfConfig`)
---------------------------------
* ``q_angle = 1e-5 rad^2/s`` per axis (0.18 deg/sqrt(s)), the angle random walk of a gyro
  with 0.05 rad/s of white noise per 250 Hz sample (0.05^2 * 0.004). A quiet MPU-6000 class
  gyro is about 0.015 rad/s (PX4 ``EKF2_GYR_NOISE``); in flight, vibration, forward-Euler
  integration, scale-factor and timing errors add to it, so the default is ten times the
  sensor-only density. With ``r_acc`` below it puts the crossover of gyro and accelerometer
  at about 1 s at 250 Hz, the usual complementary-filter choice. With the sensors exactly as
  noisy as the defaults assume, the filter is consistent (normalised roll/pitch errors of
  rms ~1, tested).
* ``q_bias = 1e-7 (rad/s)^2/s`` (bias random walk 3e-4 rad/s/sqrt(s), ~1 deg/s per hour):
  slow enough for a steady bias estimate (it settles to 2e-3 rad/s within 10 s of motion in
  the tests and then wanders by ~1e-4 rad/s), fast enough to follow thermal drift.
* ``r_acc = 0.5^2 (m/s^2)^2`` per axis: sensor noise (~0.05 m/s^2) is small next to vibration
  and the vehicle's own accelerations; PX4 uses 0.35 m/s^2.
* ``r_mag = 0.1^2`` (normalised field, ~6 deg of direction): PX4's ``EKF2_MAG_NOISE`` of
  0.05 gauss on a ~0.5 gauss field; motor currents and hard/soft-iron residuals on small
  multirotors. The magnetometer also constrains roll and pitch through ``S^T n_I``; with this
  R it weighs about 4 times less than one accelerometer sample there (20 times less with a
  50 Hz magnetometer and a 250 Hz IMU), so an error in ``n_I`` or a field disturbance tilts
  the estimate only a little.
* ``inflate_scale = 1.0 m/s^2`` (~0.1 g), ``gate = 4.9 m/s^2`` (0.5 g).
* ``p0 = [0.1^2] * 3 + [0.05^2] * 3``: initial angles from the first sample are good to a few
  degrees; MEMS turn-on gyro bias is a few deg/s (0.05 rad/s = 2.9 deg/s).

Kernels (all in place, float64, ``work`` is scratch of shape (8, 9) from
:func:`full_ekf_workspace`, allocated once by the caller)
----------------------------------------------------------------------------------------
* ``full_ekf_predict(x, P, gyro, dt, q_diag, work)``
* in :mod:`.full_ekf_updates`, the measurement updates:
* ``accel_r_scale(f, f_expected, inflate_scale, gate) -> float`` (inf when gated)
* ``full_ekf_update_accel(x, P, f, g, r_acc, inflate_scale, gate, work, innovations=None,
  k=0) -> float`` (scale used)
* ``full_ekf_update_accel_aided(x, P, f, a_lin, g, r_acc, inflate_scale, gate, work,
  innovations=None, k=0) -> float``
* ``full_ekf_update_mag(x, P, mag, n_I, r_mag, work, innovations=None, k=0,
  field_scale=0.0) -> bool`` (x of 6 states, or 9 with the magnetometer biases; every
  kernel takes either)
* ``is_gap(dt, max_gap) -> bool`` and ``restart_angle_covariance(P, P0)``: the gap rule
* ``full_ekf_run(x0, P0, t, gyro, accel, mag, mag_mask, n_I, g, q_diag, r_acc, r_mag,
  inflate_scale, gate, store_cov=True, aiding=None, max_gap=0.0, accel_innovations=None,
  mag_innovations=None) -> (X (N,6), P_diag (N,6), P (N,6,6) or (0,6,6), acc_scale (N,),
  gaps)``: the offline run, the only one; ``aiding`` an :class:`AccelAiding` (or None: the
  plain accelerometer update on every sample).

Innovations (:mod:`.outputs`; the run and the update kernels fill the
``Innovations.empty(N, 3)`` they are given): the accelerometer (m = 3; R the filter used,
inflated by its |f| rule, or the aided R; NaN where the gate skipped the update) and the
magnetometer (m = 3, at the accelerometer posterior, as the filter fuses it; NaN without a
fresh reading), each reading as the filter fuses it (the magnetometer normalised). S is the
batch ``H P^- H^T + R`` of the group and NIS ``nu^T S^-1 nu``.

Aided accelerometer (vehicle accelerating, linear acceleration known)
---------------------------------------------------------------------
(17) with the vehicle's linear acceleration ``a`` (NED, m/s^2) kept:
``h_a(x) = S(x)^T (a - g_NED)``, ``g_NED = (0, 0, g)``; ``a = 0`` is the update above. ``a`` comes
from the derivative of a logged NED velocity (:mod:`.aiding`). Its Jacobian is that of
``S^T n`` with ``n = a - g_NED``, so the same body-vector fusion applies, and with ``a`` known
the accelerometer also sees yaw (through the horizontal part of ``a``). On aided samples
``R = diag(r_acc_aided) + var(a)`` per axis, ``var(a)`` the variance the velocity derivative
reports; the |f| inflation and gate are off by default there (``inflate_aided = gate_aided = 0``):
with ``a`` known, ``| |f| - |a - g_NED| |`` is mostly vibration, and weighting samples by it
biased the tilt on a strongly vibrating real flight (docs/lab-notes.md). Samples without a
known ``a`` use the update above.

* ``r_acc_aided = 1.0^2 (m/s^2)^2`` per axis: in flight the accelerometer's vibration is
  0.5-5 m/s^2 rms on the real logs; the derivative of a 10 Hz velocity over 0.5 s adds its
  own error (reported in ``var(a)``). The figures hardly depend on it (docs/lab-notes.md).

Unaided accelerometer in flight (motors spinning)
-------------------------------------------------
``a = 0`` assumes the vehicle is not accelerating. At rest on the ground that is true: the
accelerometer is a good gravity reference and keeps ``r_acc`` (crossover ~1 s). A flying
multirotor's accelerometer, however, reads the rotors' thrust and the drag divided by the
mass, not gravity: in hover ``f = S^T (a - g_NED)`` with the rotor thrust along body z, so
any horizontal acceleration ``a`` (every attitude change of a multirotor is one: it tilts to
accelerate) shows up as a tilt of ``atan(|a_h| / g)`` (0.3 m/s^2 -> 1.75 deg), and |f| stays
near g during it, so the |f| inflation does not see it. Without a velocity (no GNSS, no
valid local position) ``a`` cannot be taken out; PX4's EKF2 then leans on the gyro (its
accelerometer enters only through velocity states held by a weak fake-position constraint).
The gyro can carry the attitude because its bias was learned on the ground, at rest, where
the accelerometer is a good gravity reference (the bias block of P is small when the motors
start, and the residual bias error, ~1e-3 rad/s, integrates to well under a degree over the
crossover), so in flight the unaided accelerometer only has to bound the slow drift.

Rule (:func:`in_flight_mask`, the same for every log): a sample is "in flight" when the
accelerometer's high-frequency vibration - the rms per axis of its sample-to-sample
difference divided by sqrt(2), over the trailing ``flight_window_s`` (1 s) - exceeds
``flight_vibration`` (0.1 m/s^2) and 4 times (``FLIGHT_FLOOR_RATIO``) its value over the first
window, at rest (the accelerometer's own noise floor: white sensor noise alone is not
rotors). It is the signature of spinning rotors, which the log always carries; the armed
flag does not say thrust (docs/lab-notes.md has the vibration levels measured at rest, on the
ground, in flight and moved by hand, and the logs whose armed flag misleads). On
unaided samples in flight the accelerometer R is ``r_acc_flight * (1 + (e / inflate_scale)^2)``
per axis (same gate), ``r_acc_flight = 9 (m/s^2)^2``: sigma 3 m/s^2 (0.3 g), the size of a
multirotor's unsensed manoeuvring accelerations plus vibration, 36 times ``r_acc``: the
crossover goes from ~1 s to ~7 s. It is not made longer (tens of seconds, as PX4) because
the magnetometer update (19) also constrains tilt, and in flight the motor currents disturb
the field: with the accelerometer weighted much less the magnetometer's tilt dominates
(docs/lab-notes.md: the pitch error against PX4 for values from 9 to 400). Aided samples
are unaffected (``a`` known); ``flight_vibration <= 0`` turns
the rule off. In the kernels the in-flight samples take the aided update with ``a = 0`` and
``var(a) = r_acc_flight * scale - r_acc_aided`` (the same h, the R above).

Earth field and magnetometer biases (hard iron)
-----------------------------------------------
``n_I``'s declination is the site's: ``aliv estimate`` takes it, as PX4 does, from the World
Magnetic Model at the first GNSS fix (:func:`.aiding.earth_field_wmm`), else from the log's
EKF2_MAG_DECL; the inclination stays the one the calibrated sensor measures at rest
(``inclination_rad`` gives the WMM's instead: on the real logs it changed no figure by more
than 0.3 deg, docs/lab-notes.md). With ``p0_mag_bias > 0`` :func:`run_full_ekf` adds three
states b (the hard iron, in units of the field strength B, ``field_gauss``):

* magnetometer (19) with a bias: ``z = m / B``, ``h_m(x) = S(x)^T n_I + b``,
  ``H = [H_a, 0, I]`` (the same sequential scalar fusion; the innovations' S is the full
  ``H P H^T + R``); predict: ``b_k = b_{k-1}``, ``Q_b = q_mag_bias tau`` per axis;
  ``x0_b = mag_bias0_gauss / B`` (PX4 1.11's saved EKF2_MAGBIAS_*, else 0).
* ``q_mag_bias = 4e-8 /s`` (PX4's EKF2_MAG_B_NOISE of 1e-4 G/s on a 0.5 G field),
  ``p0_mag_bias`` (0.01 = 0.05 G, PX4's EKF2_MAG_NOISE, when on).

The default is ``p0_mag_bias = 0``: no states, the saved hard iron (if any) taken out of the
readings. On the real logs the states moved the yaw against PX4 both ways (better on three,
worse on three) and cost 0.2-0.4 deg of roll and pitch on quadrotor_local, where the
magnetometer's tilt information, which the bias states partly absorb, is what keeps the
unaided filter within 1 deg of PX4 (docs/lab-notes.md). The live filter keeps 6 states.

Gaps (log dropouts, appended segments): a step longer than ``max_gap`` (s, 0.5 by default in
:class:`FullEkfConfig`) is not predicted over (:func:`is_gap`); the angle block of P is reset
to P0's (the biases are kept, :func:`restart_angle_covariance`) and the measurements
re-acquire the attitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from analysis.model.airframe import GRAVITY_M_S2
from analysis.model.frames import wrap_angle

from .aiding import (
    MAX_ACCEL_SIGMA,
    VELOCITY_SIGMA,
    VELOCITY_WINDOW_S,
    linear_accel_from_velocity,
)
from .full_ekf_updates import (
    MAG_BIAS_INDEX,
    accel_r_scales,
    expected_specific_force,
    fuse_mag,
    fuse_specific_force,
)
from .geometry import accel_roll_pitch, level_field
from .outputs import Innovations, store_posterior

Q_ANGLE = 1e-5
Q_BIAS = 1e-7
Q_FULL = (Q_ANGLE, Q_ANGLE, Q_ANGLE, Q_BIAS, Q_BIAS, Q_BIAS)
R_ACC = (0.25, 0.25, 0.25)
R_MAG = (0.01, 0.01, 0.01)
P0_FULL = (0.01, 0.01, 0.01, 0.0025, 0.0025, 0.0025)
INFLATE_SCALE = 1.0
ACCEL_GATE = 4.9
R_ACC_AIDED = (1.0, 1.0, 1.0)
MAX_GAP_S = 0.5
R_ACC_FLIGHT = 9.0
FLIGHT_VIBRATION = 0.1
FLIGHT_WINDOW_S = 1.0
FLIGHT_FLOOR_RATIO = 4.0
Q_MAG_BIAS = 4e-8
P0_MAG_BIAS = 0.0


def full_ekf_workspace() -> np.ndarray:
    """Scratch array for the full-EKF step kernels (allocate once, reuse); wide enough for the
    9 states with the magnetometer biases."""
    return np.zeros((8, 9))


class AccelAiding(NamedTuple):
    """The aided accelerometer update's inputs (module docstring), per IMU sample: a_lin
    (N, 3) the linear acceleration in NED (m/s^2), mask (N,) bool where it is known (the aided
    update there, the plain one elsewhere), var (N,) its variance ((m/s^2)^2, added to each
    axis of r_acc); r_acc (3,) ((m/s^2)^2), inflate_scale and gate: the aided R and |f| rule."""

    a_lin: np.ndarray
    mask: np.ndarray
    var: np.ndarray
    r_acc: np.ndarray
    inflate_scale: float
    gate: float


# --------------------------------------------------------------------------------------------
# Step kernels
# --------------------------------------------------------------------------------------------
@njit(cache=True)
def full_ekf_predict(
    x: np.ndarray, P: np.ndarray, gyro: np.ndarray, dt: float, q_diag: np.ndarray,
    work: np.ndarray,
) -> None:
    """Predict in place: Phi += dt T(phi, theta) (omega - b) (16); P = F P F^T + Q dt.
    x has 6 states, or 9 with the magnetometer biases (random walks: F = I there)."""
    nx = x.shape[0]
    cf, sf = math.cos(x[0]), math.sin(x[0])
    ct, st = math.cos(x[1]), math.sin(x[1])
    sec = 1.0 / ct
    tt = st * sec
    w0 = gyro[0] - x[3]
    w1 = gyro[1] - x[4]
    w2 = gyro[2] - x[5]
    # T (16)
    t01, t02 = sf * tt, cf * tt
    t11, t12 = cf, -sf
    t21, t22 = sf * sec, cf * sec
    a = sf * w1 + cf * w2
    b = cf * w1 - sf * w2
    # F = I + dt [[J, -T], [0, 0]], J = d(T w)/d(phi, theta, psi); angle rows in work[0:3]
    F = work[0:3]
    F[0, 0] = 1.0 + dt * tt * b
    F[0, 1] = dt * a * sec * sec
    F[0, 2] = 0.0
    F[1, 0] = -dt * a
    F[1, 1] = 1.0
    F[1, 2] = 0.0
    F[2, 0] = dt * b * sec
    F[2, 1] = dt * a * st * sec * sec
    F[2, 2] = 1.0
    F[0, 3], F[0, 4], F[0, 5] = -dt, -dt * t01, -dt * t02
    F[1, 3], F[1, 4], F[1, 5] = 0.0, -dt * t11, -dt * t12
    F[2, 3], F[2, 4], F[2, 5] = 0.0, -dt * t21, -dt * t22
    for i in range(3):
        for j in range(6, nx):
            F[i, j] = 0.0
    # state (16)
    x[0] += dt * (w0 + t01 * w1 + t02 * w2)
    x[1] += dt * (t11 * w1 + t12 * w2)
    x[2] += dt * (t21 * w1 + t22 * w2)
    # G = F_angles P (3 x nx)
    G = work[3:6]
    for i in range(3):
        for m in range(nx):
            acc = 0.0
            for ll in range(6):
                acc += F[i, ll] * P[ll, m]
            G[i, m] = acc
    # angle-angle block G F^T, angle-bias blocks G[:, 3:], bias blocks unchanged
    for i in range(3):
        for j in range(i, 3):
            acc = 0.0
            for ll in range(6):
                acc += G[i, ll] * F[j, ll]
            P[i, j] = acc
            P[j, i] = acc
        for j in range(3, nx):
            P[i, j] = G[i, j]
            P[j, i] = G[i, j]
    for i in range(nx):
        P[i, i] += q_diag[i] * dt


@njit(cache=True)
def is_gap(dt: float, max_gap: float) -> bool:
    """The offline runs' gap rule: a step longer than max_gap (> 0) is a gap in the log (a
    dropout, an appended segment), not predicted over (:func:`restart_angle_covariance`)."""
    return max_gap > 0.0 and dt > max_gap


@njit(cache=True)
def restart_angle_covariance(P: np.ndarray, P0: np.ndarray) -> None:
    """After a gap: the angles' covariance restarts from P0's, uncorrelated with the biases
    (the biases keep theirs); the measurements re-acquire the attitude."""
    for i in range(3):
        for j in range(P.shape[0]):
            P[i, j] = 0.0
            P[j, i] = 0.0
    for i in range(3):
        for j in range(3):
            P[i, j] = P0[i, j]


@njit(cache=True)
def full_ekf_run(
    x0: np.ndarray, P0: np.ndarray, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
    mag: np.ndarray, mag_mask: np.ndarray, n_I: np.ndarray, g: float, q_diag: np.ndarray,
    r_acc: np.ndarray, r_mag: np.ndarray, inflate_scale: float, gate: float,
    store_cov: bool = True, aiding: AccelAiding | None = None, max_gap: float = 0.0,
    accel_innovations: Innovations | None = None, mag_innovations: Innovations | None = None,
    field_scale: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Offline run. Step 0 updates (x0, P0); step k >= 1 predicts with gyro[k-1] over
    dt = t[k] - t[k-1] (not across a gap, :func:`is_gap`, nor over dt <= 0); then the
    accelerometer update with accel[k] (the aided one where ``aiding.mask[k]``, with
    R = aiding.r_acc + aiding.var[k] per axis and the aiding's |f| rule), then the
    magnetometer update with mag[k] where mag_mask[k]. ``accel_innovations`` /
    ``mag_innovations`` (``Innovations.empty(N, 3)``): filled with the groups' innovations
    when given. x0 of 9 states: with the magnetometer biases (``field_scale``: the reading's
    divisor, :func:`.full_ekf_updates.full_ekf_update_mag`).

    Returns X (N, nx), P_diag (N, nx), P (N, nx, nx) if store_cov (else an empty (0, nx, nx)
    array), the accelerometer R scale per step (inf: skipped) and the number of gaps
    (nx = 6 or 9, x0's)."""
    n = t.shape[0]
    nx = x0.shape[0]
    X = np.empty((n, nx))
    PD = np.empty((n, nx))
    PP = np.empty((n if store_cov else 0, nx, nx))
    acc_scale = np.empty(n)
    work = np.zeros((8, nx))
    r_aided = np.empty(3)
    x = x0.copy()
    P = P0.copy()
    gaps = 0
    for k in range(n):
        if k > 0:
            dt = t[k] - t[k - 1]
            if is_gap(dt, max_gap):
                restart_angle_covariance(P, P0)
                gaps += 1
            elif dt > 0.0:
                full_ekf_predict(x, P, gyro[k - 1], dt, q_diag, work)
        # the accelerometer (17): aided (a known) or plain (a = 0), through one update
        if aiding is not None and aiding.mask[k]:
            n_f, f_expected = expected_specific_force(
                aiding.a_lin[k, 0], aiding.a_lin[k, 1], aiding.a_lin[k, 2], g)
            for i in range(3):
                r_aided[i] = aiding.r_acc[i] + aiding.var[k]
            r_f, inflate_f, gate_f = r_aided, aiding.inflate_scale, aiding.gate
        else:
            n_f, f_expected = (0.0, 0.0, -g), g
            r_f, inflate_f, gate_f = r_acc, inflate_scale, gate
        acc_scale[k] = fuse_specific_force(x, P, accel[k], n_f, f_expected, r_f, inflate_f,
                                           gate_f, work, accel_innovations, k)
        if mag_mask[k]:
            fuse_mag(x, P, mag[k], n_I, r_mag, work, mag_innovations, k, field_scale)
        store_posterior(k, x, P, X, PD, PP, store_cov)
    return X, PD, PP, acc_scale, gaps


# --------------------------------------------------------------------------------------------
# Earth field and initial state from the first samples
# --------------------------------------------------------------------------------------------
def _mean_unit_field(mag: np.ndarray) -> np.ndarray | None:
    """The mean of the unit field vectors of the readings that have one (a zero reading is
    none: a vehicle without a magnetometer sends zeros); None when no reading has."""
    m = np.asarray(mag, dtype=np.float64).reshape(-1, 3)
    norms = np.linalg.norm(m, axis=1)
    read = norms > 0.0
    if not read.any():
        return None
    return (m[read] / norms[read, None]).mean(axis=0)


def estimate_earth_field(
    accel_f: np.ndarray, mag: np.ndarray, declination_rad: float = 0.0
) -> np.ndarray:
    """Unit earth field n_I in NED from samples taken at rest (e.g. the first second of a log).

    The mean specific force gives roll/pitch, the mean normalised field is levelled with them;
    its inclination I = atan2(m_down, |m_horizontal|) gives
    ``n_I = (cos I cos D, cos I sin D, sin I)`` with D the declination (positive east; D = 0
    makes psi a magnetic heading). Without a field read (every sample zero: no
    magnetometer), the inclination is taken as 0."""
    f = np.asarray(accel_f, dtype=np.float64).reshape(-1, 3).mean(axis=0)
    m = _mean_unit_field(mag)
    d = float(declination_rad)
    if m is None:
        return np.array([math.cos(d), math.sin(d), 0.0])
    roll, pitch = accel_roll_pitch(f[0], f[1], f[2])
    lx, ly, lz = level_field(roll, pitch, m[0], m[1], m[2])
    inc = math.atan2(lz, math.hypot(lx, ly))
    return np.array([math.cos(inc) * math.cos(d), math.cos(inc) * math.sin(d), math.sin(inc)])


def full_initial_state(accel_f: np.ndarray, mag: np.ndarray, n_I: np.ndarray) -> np.ndarray:
    """Initial x = [roll, pitch, psi, 0, 0, 0] from one (or the mean of a few) samples:
    accelerometer roll/pitch, and the heading that turns the levelled field onto n_I (north,
    0, without a field read)."""
    f = np.asarray(accel_f, dtype=np.float64).reshape(-1, 3).mean(axis=0)
    m = _mean_unit_field(mag)
    roll, pitch = accel_roll_pitch(f[0], f[1], f[2])
    if m is None:
        return np.array([roll, pitch, 0.0, 0.0, 0.0, 0.0])
    lx, ly, _ = level_field(roll, pitch, m[0], m[1], m[2])
    n = np.asarray(n_I, dtype=np.float64)
    psi = math.atan2(-ly, lx) + math.atan2(n[1], n[0])
    return np.array([roll, pitch, float(wrap_angle(psi)), 0.0, 0.0, 0.0])


# --------------------------------------------------------------------------------------------
# Typed Python API
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FullEkfConfig:
    """Configuration of the full-model EKF (see the module docstring for the defaults).

    q: process densities [angles (rad^2/s) x3, biases ((rad/s)^2/s) x3]; r_acc ((m/s^2)^2)
    and r_mag (normalised field) diagonals; p0: diag P0; n_I: unit earth field in NED, None =
    estimated from the first ``init_samples`` IMU samples, vehicle at rest (accelerometer
    and the magnetometer samples among them, :func:`estimate_earth_field`); x0: initial
    state, None = :func:`full_initial_state` on the same samples.

    Aiding and logs (used only when :func:`run_full_ekf` gets a velocity or a linear
    acceleration, or the time stamps have gaps): r_acc_aided ((m/s^2)^2) and the aided |f|
    rule (aided_inflate_scale, aided_gate; 0 = off); velocity_window_s (s), velocity_sigma
    (m/s per sample), velocity_delay_s (s) and velocity_max_accel_sigma (m/s^2) for the
    velocity derivative (:func:`.aiding.linear_accel_from_velocity`); max_gap_s: a longer
    step is a gap (no predict, angle covariance reset; <= 0: never).

    Magnetometer biases (hard iron; :func:`run_full_ekf` only, the live filter keeps 6
    states): p0_mag_bias > 0 adds the three states b (in units of the field strength);
    q_mag_bias their random walk (1/s), mag_bias0_gauss their start (gauss, e.g. PX4's
    saved EKF2_MAGBIAS_*; None: 0); field_gauss the field strength the reading is divided
    by (0: the mean norm of the first readings). inclination_rad: the field's dip (WMM at
    the flight's position, :func:`.aiding.earth_field_wmm`); None: measured from the first
    samples (:func:`estimate_earth_field`)."""

    q: tuple[float, ...] = Q_FULL
    r_acc: tuple[float, float, float] = R_ACC
    r_mag: tuple[float, float, float] = R_MAG
    p0: tuple[float, ...] = P0_FULL
    n_I: tuple[float, float, float] | None = None
    x0: tuple[float, ...] | None = None
    g: float = GRAVITY_M_S2
    inflate_scale: float = INFLATE_SCALE
    gate: float = ACCEL_GATE
    declination_rad: float = 0.0
    init_samples: int = 50
    r_acc_aided: tuple[float, float, float] = R_ACC_AIDED
    aided_inflate_scale: float = 0.0
    aided_gate: float = 0.0
    velocity_window_s: float = VELOCITY_WINDOW_S
    velocity_sigma: float = VELOCITY_SIGMA
    velocity_delay_s: float = 0.0
    velocity_max_accel_sigma: float = MAX_ACCEL_SIGMA
    max_gap_s: float = MAX_GAP_S
    r_acc_flight: float = R_ACC_FLIGHT
    flight_vibration: float = FLIGHT_VIBRATION
    flight_window_s: float = FLIGHT_WINDOW_S
    q_mag_bias: float = Q_MAG_BIAS
    p0_mag_bias: float = P0_MAG_BIAS
    mag_bias0_gauss: tuple[float, float, float] | None = None
    field_gauss: float = 0.0
    inclination_rad: float | None = None


def initial_field_and_state(config: FullEkfConfig, accel: np.ndarray, mag: np.ndarray,
                            mag_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The earth field n_I (unit, NED) and the initial state x0 the filter starts from:
    ``config``'s when it gives them, else from the first ``init_samples`` IMU samples (at rest)
    and the magnetometer samples among them (the first one anywhere if none is there); without
    a magnetometer sample, accelerometer roll/pitch with yaw 0 (n_I then unused)."""
    n = accel.shape[0]
    has_mag = bool(mag_mask.any())
    a_idx = np.arange(min(n, max(1, config.init_samples)))
    m_idx = np.flatnonzero(mag_mask[a_idx])
    if m_idx.size == 0:
        m_idx = np.flatnonzero(mag_mask)[:1]
    if config.n_I is not None:
        n_I = np.asarray(config.n_I, dtype=np.float64)
        n_I = n_I / np.linalg.norm(n_I)
    elif has_mag and config.inclination_rad is not None:
        inc, d = float(config.inclination_rad), float(config.declination_rad)
        n_I = np.array([math.cos(inc) * math.cos(d), math.cos(inc) * math.sin(d),
                        math.sin(inc)])
    elif has_mag:
        n_I = estimate_earth_field(accel[a_idx], mag[m_idx], config.declination_rad)
    else:
        n_I = np.array([1.0, 0.0, 0.0])
    if config.x0 is not None:
        x0 = np.asarray(config.x0, dtype=np.float64)
    elif has_mag:
        x0 = full_initial_state(accel[a_idx], mag[m_idx], n_I)
    else:
        f = accel[a_idx].mean(axis=0)
        x0 = np.array([*accel_roll_pitch(f[0], f[1], f[2]), 0.0, 0.0, 0.0, 0.0])
    return n_I, x0


def mean_field_norm(mag: np.ndarray, mask: np.ndarray, init_samples: int) -> float:
    """The field strength (gauss) the biased filter divides the readings by: the mean norm of
    the fresh readings among the first ``init_samples`` IMU samples (at rest, as n_I and x0),
    else of the first five anywhere."""
    fresh = np.flatnonzero(mask)
    first = fresh[fresh < max(1, init_samples)]
    if first.size == 0:
        first = fresh[:5]
    norms = np.linalg.norm(mag[first], axis=1)
    norms = norms[np.isfinite(norms) & (norms > 0)]
    return float(norms.mean()) if norms.size else 1.0


def accel_vibration(t: np.ndarray, accel: np.ndarray, window_s: float = FLIGHT_WINDOW_S
                    ) -> np.ndarray:
    """High-frequency accelerometer vibration (m/s^2) per sample: the rms per axis of the
    sample-to-sample difference divided by sqrt(2) (white noise of sigma s gives s), over the
    trailing window (t[k] - window_s, t[k]] (causal: usable on board)."""
    t = np.asarray(t, dtype=np.float64)
    a = np.asarray(accel, dtype=np.float64)
    n = t.shape[0]
    if n < 2:
        return np.zeros(n)
    d = np.diff(a, axis=0)
    e2 = np.empty(n)
    e2[0] = 0.0
    e2[1:] = np.einsum("ij,ij->i", d, d) / 6.0
    c = np.cumsum(e2)
    k = np.searchsorted(t, t - window_s, side="right")
    k = np.minimum(k, np.arange(n))
    cnt = np.arange(n) - k
    prev = np.where(k > 0, c[np.maximum(k - 1, 0)], 0.0)
    # samples k..i: sum e2[k..i]; drop e2[k] (its difference reaches before the window) if more
    s = c - prev - np.where(cnt > 0, e2[k], 0.0)
    return np.sqrt(np.maximum(s, 0.0) / np.maximum(cnt, 1))


def in_flight_mask(config: FullEkfConfig, t: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """(N,) bool: samples with the rotors spinning (module docstring, "Unaided accelerometer
    in flight"): :func:`accel_vibration` > ``config.flight_vibration``; all False when that is
    <= 0."""
    n = np.asarray(t).shape[0]
    if not config.flight_vibration > 0.0 or n < 2:
        return np.zeros(n, dtype=np.bool_)
    vib = accel_vibration(t, accel, config.flight_window_s)
    # the noise floor at rest: the first window (the filter's start assumes rest, as n_I/x0)
    k0 = int(np.searchsorted(t, t[0] + config.flight_window_s, side="right")) - 1
    floor = float(vib[max(k0, 1)])
    return vib > max(config.flight_vibration, FLIGHT_FLOOR_RATIO * floor)


def flight_weighting(
    config: FullEkfConfig, t: np.ndarray, accel: np.ndarray, a_lin: np.ndarray,
    a_mask: np.ndarray, a_var: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The aided-update inputs with the in-flight rule folded in: unaided samples in flight
    (not gated) take the aided update with a = 0 and var = r_acc_flight * scale - r_acc_aided,
    i.e. R = r_acc_flight (1 + (e / inflate_scale)^2). Returns (a_lin, mask, var, in_flight)
    (in_flight: the samples so weighted); unchanged when no sample is in flight."""
    a_mask = np.asarray(a_mask, dtype=np.bool_)
    if a_mask.all() or not config.flight_vibration > 0.0:  # nothing unaided: nothing to do
        return a_lin, a_mask, a_var, np.zeros(a_mask.shape[0], dtype=np.bool_)
    fl = in_flight_mask(config, t, accel) & ~a_mask
    if not fl.any():
        return a_lin, a_mask, a_var, fl
    scale = accel_r_scales(np.ascontiguousarray(accel, dtype=np.float64), float(config.g),
                           float(config.inflate_scale), float(config.gate))
    fl &= np.isfinite(scale)  # gated samples stay on the plain update (skipped)
    var = np.maximum(float(config.r_acc_flight) * scale - min(config.r_acc_aided), 0.0)
    return (np.ascontiguousarray(np.where(fl[:, None], 0.0, a_lin)),
            np.ascontiguousarray(a_mask | fl), np.ascontiguousarray(np.where(fl, var, a_var)),
            fl)


@dataclass(frozen=True)
class FullEkfResult:
    """Offline result: t (N,), x (N, 6) = [phi, theta, psi, b_gx, b_gy, b_gz] (psi is not
    wrapped), or (N, 9) with the magnetometer biases [b_mx, b_my, b_mz] (units of
    field_gauss, the field strength the readings were divided by; :attr:`mag_bias_gauss`),
    P_diag (N, nx), P (N, nx, nx) or None, accel_r_scale (N,) (inf = accelerometer
    skipped), n_I (3,) the earth field used, x0 (nx,) the initial state used; inputs_used:
    the inputs that entered the filter, in order, from ("gyro", "accel", "mag", "velocity",
    "linear_accel"); aided (N,) bool: the samples with the aided accelerometer update, or
    None; gaps: the number of gaps in t (steps longer than max_gap_s); in_flight (N,) bool:
    the unaided samples weighted as in flight (r_acc_flight), or None; accel_innovations and
    mag_innovations: the groups' innovations (module docstring), or None unless asked for."""

    t: np.ndarray
    x: np.ndarray
    P_diag: np.ndarray
    P: np.ndarray | None
    accel_r_scale: np.ndarray
    n_I: np.ndarray
    x0: np.ndarray
    inputs_used: tuple[str, ...] = ("gyro", "accel", "mag")
    aided: np.ndarray | None = None
    gaps: int = 0
    in_flight: np.ndarray | None = None
    accel_innovations: Innovations | None = None
    mag_innovations: Innovations | None = None
    field_gauss: float = 0.0

    @property
    def angles(self) -> np.ndarray:
        return self.x[:, 0:3]

    @property
    def gyro_bias(self) -> np.ndarray:
        return self.x[:, 3:6]

    @property
    def mag_bias_gauss(self) -> np.ndarray | None:
        """The magnetometer's hard-iron estimate (N, 3) in gauss, or None (6 states)."""
        if self.x.shape[1] < MAG_BIAS_INDEX + 3:
            return None
        return self.x[:, MAG_BIAS_INDEX:MAG_BIAS_INDEX + 3] * self.field_gauss

    @property
    def aided_fraction(self) -> float:
        return 0.0 if self.aided is None or self.aided.size == 0 else float(self.aided.mean())


def _as3(a: np.ndarray, n: int, name: str) -> np.ndarray:
    out = np.ascontiguousarray(a, dtype=np.float64)
    if out.shape != (n, 3):
        raise ValueError(f"{name}: expected shape ({n}, 3), got {out.shape}")
    return out


def run_full_ekf(
    config: FullEkfConfig, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
    mag: np.ndarray | None = None, mag_mask: np.ndarray | None = None, store_cov: bool = True,
    *, velocity_t: np.ndarray | None = None, velocity_ned: np.ndarray | None = None,
    velocity_valid: np.ndarray | None = None, velocity_sigma: float | None = None,
    linear_accel_ned: np.ndarray | None = None, linear_accel_mask: np.ndarray | None = None,
    linear_accel_var: np.ndarray | None = None, gyro_interval_mean: bool = False,
    innovations: bool = False,
) -> FullEkfResult:
    """Rerun the full EKF over IMU samples (t (N,) increasing, gyro/accel/mag (N, 3)).
    ``mag_mask`` (N,) bool marks the samples with a fresh magnetometer reading (default: all);
    ``mag=None``: no magnetometer (yaw from the gyro alone, starting at 0).

    Aiding (keyword-only, optional): either a NED velocity on its own time base
    (``velocity_t`` (M,) s, ``velocity_ned`` (M, 3) m/s, ``velocity_valid`` (M,) bool,
    ``velocity_sigma`` m/s per sample, default ``config.velocity_sigma``), differentiated by
    :func:`.aiding.linear_accel_from_velocity`, or a linear acceleration already on the IMU
    times (``linear_accel_ned`` (N, 3) m/s^2, ``linear_accel_mask`` (N,) bool, default all,
    ``linear_accel_var`` (N,) (m/s^2)^2, default 0). Where it is known the accelerometer update
    is the aided one (module docstring); elsewhere the plain one, or, in flight
    (:func:`in_flight_mask`), the plain one with ``r_acc_flight``.

    ``gyro_interval_mean``: gyro[k] is the mean rate over (t[k-1], t[k]] (PX4 sensor_combined
    ``gyro_rad``, an integral over ``gyro_integral_dt`` divided by it); the step to t[k] then
    uses gyro[k] instead of the held previous sample gyro[k-1].

    ``innovations``: record the accelerometer's and the magnetometer's innovations too
    (:attr:`FullEkfResult.accel_innovations`, ``mag_innovations``).

    Without aiding, with increasing t, no gaps and no sample in flight (or
    ``flight_vibration <= 0``), the result equals :func:`full_ekf_run`."""
    t = np.ascontiguousarray(t, dtype=np.float64)
    n = t.shape[0]
    gyro = _as3(gyro, n, "gyro")
    accel = _as3(accel, n, "accel")
    if len(config.q) != 6 or len(config.p0) != 6:
        raise ValueError("FullEkfConfig: q and p0 need 6 entries")
    if n > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("t must increase (see aiding.monotonic)")
    if mag is None:
        mag = np.zeros((n, 3))
        mask = np.zeros(n, dtype=np.bool_)
    else:
        mag = _as3(mag, n, "mag")
        mask = np.ones(n, dtype=np.bool_) if mag_mask is None else np.ascontiguousarray(
            mag_mask, dtype=np.bool_)
    has_mag = bool(mask.any())
    mag_bias = has_mag and config.p0_mag_bias > 0.0
    b0 = np.zeros(3) if config.mag_bias0_gauss is None else np.asarray(
        config.mag_bias0_gauss, dtype=np.float64)
    if has_mag and not mag_bias and np.any(b0 != 0.0):
        mag = np.ascontiguousarray(mag - b0)  # a known hard iron, no states: taken out
    n_I, x0 = initial_field_and_state(config, accel, mag - b0 if mag_bias else mag, mask)
    q = np.asarray(config.q, dtype=np.float64)
    p0 = np.asarray(config.p0, dtype=np.float64)
    field = 0.0
    if mag_bias:  # the hard-iron states (module docstring): x = [angles, b_g, b_m]
        field = float(config.field_gauss) if config.field_gauss > 0.0 else mean_field_norm(
            mag - b0, mask, config.init_samples)
        if x0.shape[0] == 6:
            x0 = np.concatenate([x0, b0 / field])
        q = np.concatenate([q, np.full(3, float(config.q_mag_bias))])
        p0 = np.concatenate([p0, np.full(3, float(config.p0_mag_bias))])

    inputs = ["gyro", "accel"] + (["mag"] if has_mag else [])
    a_lin = np.zeros((n, 3))
    a_mask = np.zeros(n, dtype=np.bool_)
    a_var = np.zeros(n)
    if velocity_ned is not None and linear_accel_ned is not None:
        raise ValueError("give a velocity or a linear acceleration, not both")
    if velocity_ned is not None:
        if velocity_t is None:
            raise ValueError("velocity_ned needs velocity_t")
        la = linear_accel_from_velocity(
            velocity_t, velocity_ned, t, velocity_valid, config.velocity_window_s,
            config.velocity_sigma if velocity_sigma is None else float(velocity_sigma),
            config.velocity_delay_s, max_sigma=config.velocity_max_accel_sigma)
        a_lin, a_mask, a_var = la.a, la.mask, la.var
        if a_mask.any():
            inputs.append("velocity")
    elif linear_accel_ned is not None:
        a_lin = _as3(linear_accel_ned, n, "linear_accel_ned")
        a_mask = np.all(np.isfinite(a_lin), axis=1)
        if linear_accel_mask is not None:
            a_mask &= np.ascontiguousarray(linear_accel_mask, dtype=np.bool_).reshape(n)
        a_lin = np.ascontiguousarray(np.where(a_mask[:, None], a_lin, 0.0))
        if linear_accel_var is not None:
            a_var = np.ascontiguousarray(linear_accel_var, dtype=np.float64).reshape(n)
        if a_mask.any():
            inputs.append("linear_accel")
    if gyro_interval_mean and n > 1:
        gyro = np.ascontiguousarray(np.vstack([gyro[1:], gyro[-1:]]))
    aided = a_mask
    a_lin, a_mask, a_var, flying = flight_weighting(config, t, accel, a_lin, a_mask, a_var)

    # always an aiding (its mask may be all False): one compiled run for both cases
    aiding = AccelAiding(
        np.ascontiguousarray(a_lin, dtype=np.float64), np.ascontiguousarray(a_mask),
        np.ascontiguousarray(a_var, dtype=np.float64),
        np.asarray(config.r_acc_aided, dtype=np.float64), float(config.aided_inflate_scale),
        float(config.aided_gate))
    acc_innov = Innovations.empty(n, 3) if innovations else None
    mag_innov = Innovations.empty(n, 3) if innovations else None
    X, PD, P, scale, gaps = full_ekf_run(
        np.ascontiguousarray(x0, dtype=np.float64), np.diag(p0), t, gyro, accel, mag, mask,
        n_I, float(config.g), q, np.asarray(config.r_acc, dtype=np.float64),
        np.asarray(config.r_mag, dtype=np.float64), float(config.inflate_scale),
        float(config.gate), bool(store_cov), aiding, float(config.max_gap_s), acc_innov,
        mag_innov, field,
    )
    return FullEkfResult(t=t, x=X, P_diag=PD, P=P if store_cov else None,
                         accel_r_scale=scale, n_I=n_I, x0=x0, inputs_used=tuple(inputs),
                         aided=aided if aided.any() else None, gaps=int(gaps),
                         in_flight=flying if flying.any() else None,
                         accel_innovations=acc_innov, mag_innovations=mag_innov,
                         field_gauss=field)
