"""Inertial navigation EKF: the accelerometer as an input, as PX4's EKF2 uses it.

Why a second full-model filter
------------------------------
The full EKF (:mod:`.full_ekf`) fuses the accelerometer as a *measurement* of gravity (17),
with the vehicle's acceleration taken out from the derivative of a logged velocity. What
that R has to cover (the vehicle's unsensed accelerations, vibration, the derivative's
error) is neither white nor Gaussian, so its innovations cannot be consistent (issue 13,
docs/lab-notes.md: NIS inside its 95 % bounds 5-37 % of the time). Here the accelerometer
and the gyro drive the prediction (strapdown mechanisation), and what is measured are the
sensors whose errors *are* close to white: the NED velocity, the barometric and GNSS
heights and the magnetometer. The vehicle's accelerations are then modelled, not noise.

State (nominal ``x``, 17 values; error state ``dx``, 16)
-----------------------------------------------------------
``x = [q (4, body to NED, w x y z), v (3, NED m/s), p (3, NED m), b_g (3, rad/s),
b_a (3, m/s^2), b_baro (1, m)]``;
``dx = [dtheta (3, rad, NED frame), dv (3), dp (3), db_g (3), db_a (3), db_baro (1)]`` with
the attitude error defined in the NED frame: ``S_true = (I + [dtheta x]) S``.

Predict, from IMU sample k-1 to k (``tau = t_k - t_{k-1}``; the input of sample k-1, as
the full EKF's forward Euler):

* ``omega' = omega - b_g``, ``f' = f - b_a``, ``a = S f' + (0, 0, g)`` (17 solved for a);
* ``p += v tau + a tau^2 / 2``, ``v += a tau``, ``q = q (x) exp(omega' tau / 2)`` (16);
* ``F = I + tau A``: ``dtheta' = -S db_g``, ``dv' = -[S f' x] dtheta - S db_a``,
  ``dp' = dv``; biases random walks;
* ``Q`` per step, as PX4's EKF2 sets it from its parameters (``EKF2_GYR_NOISE`` etc.: a
  standard deviation per step of EKF2's own filter period, ``EKF2_PREDICT_US``, 10 ms; so a
  density ``sigma^2 T``, applied here as ``sigma' = sigma sqrt(T / tau_IMU)`` per IMU step
  of the log, so that the values mean what they mean on the vehicle and can be pushed back
  to it): ``(sigma_g tau)^2`` on each
  angle, ``(sigma_a tau)^2`` on each velocity, ``(sigma_bg tau)^2``, ``(sigma_ba tau)^2`` on
  the IMU biases (``EKF/covariance.cpp``, ``predictCovariance``) and ``nsd^2 tau`` on the
  barometer's (EKF2's height bias estimator).

Measurements (each a batch EKF update at the prior, Joseph form; the error state is then
injected into the nominal state and set back to zero):

* velocity (NED, 3, or the 2 horizontal rows where the down velocity is NaN, as from
  GPS_RAW_INT's ground speed and course): ``h = v``, ``R = diag(sigma_v^2, sigma_v^2,
  (1.5 sigma_v)^2)`` (below);
* barometric height (z down, about the first readings' mean, (20)): ``h = p_z + b_baro``;
* GNSS height (z down, WGS-84, put in the barometer's frame by the caller,
  :func:`replay.rerun.gnss_heights_on_baro`): ``h = p_z``;
* magnetometer (3, in gauss, (19)): ``h = S^T B_I``, ``H_dtheta = S^T [B_I x]``, with
  ``B_I = |B| n_I`` (the field strength the first readings measure). Not normalised: a
  normalised reading has lost its noise along the field, so with ``R = sigma^2 I`` its NIS has
  two degrees of freedom, not three (measured: mean NIS 0.67 per row on a demo recording);
* where no velocity has come for ``noaid_after_s``, a fake horizontal position, held where the
  filter is when it starts (``noaid_after_s`` after the last velocity), every 0.2 s, as PX4's EKF2
  does without aiding (``fake_pos_control.cpp``):
  sigma 0.5 m on the ground, ``EKF2_NOAID_NOISE`` (10 m) in flight (``flying``, the rotors'
  vibration, :func:`.full_ekf.in_flight_mask`). It bounds the velocity's drift without
  holding a moving vehicle still: on the ground before the velocity is valid, in a dropout,
  on a flight with no velocity at all.

A measurement is rejected when one of its rows has a test ratio ``nu_i^2 / (gate^2 S_ii)``
over 1 (its innovation is still recorded), as EKF2 rejects the whole vector
(``updateAidSourceStatus`` in ``EKF/ekf.h``; gates ``EKF2_*_GATE``).

Observation noise as EKF2 forms it (``aid_sources/gnss/gps_control.cpp``,
``gnss_height_control.cpp``, ``mag_control.cpp``): velocity ``max(sacc, EKF2_GPS_V_NOISE)``
per axis, the down axis times 1.5; GNSS height ``max(epv, 1.5 EKF2_GPS_P_NOISE)``;
magnetometer ``EKF2_MAG_NOISE`` per axis (EKF2 also floors it at 0.01 G; here not, so that
a quieter sensor, such as the simulator's 0.002 G, is weighted as it is).

Kernels (``@njit(cache=True)``, in place, float64)
--------------------------------------------------
* ``ins_predict(x, P, gyro, accel, dt, g, noise)``: ``noise`` = [sigma_g, sigma_a,
  sigma_bg, sigma_ba, nsd_bb] (per-sample standard deviations, bias walks, the barometer
  bias's density);
* ``ins_update(x, P, nu, H, r_diag, gate, innovations, k) -> bool`` (fused or gated);
* ``ins_velocity_h``, ``ins_height_h``, ``ins_mag_h``: the measurement models;
* ``ins_run(x0, P0, samples, aiding, settings, innovations)``: the offline loop, recording
  the innovations per group (its inputs grouped in the NamedTuples ``InsSamples``,
  ``InsAiding``, ``InsSettings`` and ``InsInnovations``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from numba import njit

from analysis.estimators.full_ekf import full_initial_state, is_gap
from analysis.estimators.height_kf import PX4_BARO_BIAS_NSD
from analysis.estimators.ins_external import ExternalInnovations, InsExternal, fuse_external
from analysis.estimators.ins_kernels import (
    ATT,
    BA,
    BB,
    BG,
    N_ERROR,
    N_NOMINAL,
    POS,
    VEL,
    ins_height_h,
    ins_mag_h,
    ins_predict,
    ins_update,
    ins_velocity_h,
    reset_state,
)
from analysis.estimators.outputs import Innovations
from analysis.model.airframe import GRAVITY_M_S2
from analysis.model.frames import euler_to_quaternion, quaternion_to_euler

#: PX4 EKF2's parameter defaults (src/modules/ekf2/module.yaml, v1.14-1.16), which
#: :meth:`InsEkfConfig.from_px4_params` replaces by a log's own values.
GYRO_NOISE = 0.015  # EKF2_GYR_NOISE, rad/s
ACCEL_NOISE = 0.35  # EKF2_ACC_NOISE, m/s^2
GYRO_BIAS_NOISE = 0.001  # EKF2_GYR_B_NOISE, rad/s^2
ACCEL_BIAS_NOISE = 0.003  # EKF2_ACC_B_NOISE, m/s^3
MAG_NOISE_GAUSS = 0.05  # EKF2_MAG_NOISE
BARO_NOISE_M = 3.5  # EKF2_BARO_NOISE
GPS_VEL_NOISE = 0.3  # EKF2_GPS_V_NOISE, m/s (a floor under the receiver's own accuracy)
GPS_POS_NOISE = 0.5  # EKF2_GPS_P_NOISE, m (a floor under epv)
VERTICAL_VELOCITY_RATIO = 1.5  # EKF2: the GNSS down velocity's sigma is 1.5 times the horizontal
GNSS_HEIGHT_FLOOR_RATIO = 1.5  # EKF2: "1.5 as a typical ratio of vacc/hacc" on EKF2_GPS_P_NOISE
NOAID_AFTER_S = 5.0  # EKF2_NOAID_TOUT (5 s): dead reckoning this long, then the fake position
NOAID_NOISE_M = 10.0  # EKF2_NOAID_NOISE: the fake position's sigma in flight
NOAID_GROUND_M = 0.5  # EKF2's fake position on the ground (not at rest: 0.5 m)
NOAID_PERIOD_S = 0.2  # EKF2 fuses its fake position every 0.2 s
FILTER_PERIOD_S = 0.01  # EKF2_PREDICT_US = 10000: EKF2 steps at 100 Hz on a downsampled IMU
RESET_AFTER_S = 5.0  # s: a group rejected this long resets its states (EKF2: 5-7 s timeouts)
GATE_SIGMAS = 5.0  # EKF2_GPS_V_GATE, EKF2_BARO_GATE; the magnetometer's (EKF2_MAG_GATE) is 3

PX4_PARAMS = {
    "gyro_noise": "EKF2_GYR_NOISE", "accel_noise": "EKF2_ACC_NOISE",
    "gyro_bias_noise": "EKF2_GYR_B_NOISE", "accel_bias_noise": "EKF2_ACC_B_NOISE",
    "mag_noise_gauss": "EKF2_MAG_NOISE", "baro_noise_m": "EKF2_BARO_NOISE",
    "gps_vel_noise": "EKF2_GPS_V_NOISE", "gps_pos_noise": "EKF2_GPS_P_NOISE",
    "noaid_noise": "EKF2_NOAID_NOISE",
}
#: The initial bias uncertainties, entries of :attr:`InsEkfConfig.p0`.
P0_PX4_PARAMS = {4: "EKF2_GBIAS_INIT", 5: "EKF2_ABIAS_INIT"}


# The run's inputs, by role. numba takes a NamedTuple as a typed struct: each field keeps its
# own type (arrays with their layout, bools, floats, an Innovations or None), a field is read
# at a fixed place in the struct resolved when the kernel is compiled (no look-up by name at
# run time), the arrays in it are the caller's, and a kernel taking one is cached
# (cache=True), as ``Innovations`` already is. Its one cost: typing the structs when the kernel
# is called, some microseconds once per run. One float64 parameter vector would carry the
# scalars only (not the per-sample arrays, the masks, the innovations); a kernel taking a
# jitclass cannot be cached (numba issue 3588).
class InsSamples(NamedTuple):
    """The IMU time base: t (N,) s, gyro (N, 3) rad/s, accel (N, 3) m/s^2, and flying (N,)
    where the rotors spin (the fake position's sigma without aiding)."""

    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    flying: np.ndarray


class InsAiding(NamedTuple):
    """The measurements on the IMU time base, each with the mask of its fresh samples:
    velocity (N, 3) NED with its R (N, 3), barometric and GNSS heights (N,) NED down with the
    GNSS's R (N,), the magnetometer (N, 3) and the earth field (3,) NED in its unit."""

    vel: np.ndarray
    vel_mask: np.ndarray
    r_vel: np.ndarray
    baro_z: np.ndarray
    baro_mask: np.ndarray
    gnss_z: np.ndarray
    gnss_mask: np.ndarray
    r_gnss: np.ndarray
    mag: np.ndarray
    mag_mask: np.ndarray
    field_I: np.ndarray


class InsSettings(NamedTuple):
    """Gravity (m/s^2); the prediction's noise (5,), as :func:`ins_predict` takes it; the
    barometer's and the magnetometer's R (m^2, the field's unit squared); the gates (4,)
    [velocity, baro, gnss, mag] in sigmas; the fake position without aiding (after how many
    seconds, its sigma on the ground and in flight, m); the longest IMU step integrated (s);
    how long a group may be rejected before it resets its states (s).

    A step longer than ``max_gap`` (> 0) is not integrated: the state is held, and the attitude
    and velocity variances grow by one step's noise variance taken as a rad^2 and (m/s)^2 (a
    gap's length says nothing about how the vehicle moved in it; the next measurements restore
    them). A group rejected for longer than ``reset_after_s`` (> 0) since it last passed resets
    its states to the measurement: the velocity, the barometer's bias, the height (EKF2 does so
    after EKF2_NOAID_TOUT-like timeouts, ``reset_timeout_max``). The magnetometer has no reset:
    a yaw its 3-sigma gate rejects for good stays off."""

    g: float
    noise: np.ndarray
    r_baro: float
    r_mag: float
    gates: np.ndarray
    noaid_after_s: float
    noaid_ground: float
    noaid_flight: float
    max_gap: float
    reset_after_s: float


class InsInnovations(NamedTuple):
    """What the run records per group (None: nothing), the keys of
    :attr:`InsEkfResult.innovations`."""

    velocity: Innovations | None
    baro: Innovations | None
    gps_height: Innovations | None
    mag: Innovations | None


@njit(cache=True)
def ins_run(x0: np.ndarray, P0: np.ndarray, samples: InsSamples, aiding: InsAiding,
            settings: InsSettings, innovations: InsInnovations, external: InsExternal,
            external_innovations: ExternalInnovations,
            ) -> tuple[np.ndarray, np.ndarray, int, int, int]:
    """The offline run over N IMU samples (:class:`InsSamples`), the measurements
    (:class:`InsAiding`, and the logged external aiding: :class:`.ins_external.InsExternal`)
    fused on the IMU time base where their masks say they are fresh, as the settings say
    (:class:`InsSettings`: gaps, resets); the first velocity resets the velocity to it, as
    EKF2 does when its GNSS fusion starts (a log may start in flight). Each group of the
    innovations that is not None is filled in place.

    Returns (X (N, 17) the posteriors, PD (N, 16) their variances, gaps, rejected, resets)."""
    t, gyro, accel, flying = samples.t, samples.gyro, samples.accel, samples.flying
    vel, vel_mask, r_vel = aiding.vel, aiding.vel_mask, aiding.r_vel
    baro_z, baro_mask = aiding.baro_z, aiding.baro_mask
    gnss_z, gnss_mask, r_gnss = aiding.gnss_z, aiding.gnss_mask, aiding.r_gnss
    mag, mag_mask, field_I = aiding.mag, aiding.mag_mask, aiding.field_I
    g, noise, gates = settings.g, settings.noise, settings.gates
    r_baro, r_mag = settings.r_baro, settings.r_mag
    noaid_after_s, max_gap = settings.noaid_after_s, settings.max_gap
    noaid_ground, noaid_flight = settings.noaid_ground, settings.noaid_flight
    reset_after_s = settings.reset_after_s
    vel_innov, baro_innov = innovations.velocity, innovations.baro
    gnss_innov, mag_innov = innovations.gps_height, innovations.mag
    n = t.shape[0]
    X = np.empty((n, N_NOMINAL))
    PD = np.empty((n, N_ERROR))
    x, P = x0.copy(), P0.copy()
    nu3, nu1, r3, r1 = np.empty(3), np.empty(1), np.empty(3), np.empty(1)
    H3, H1 = np.empty((3, N_ERROR)), np.empty((1, N_ERROR))
    H2 = np.zeros((2, N_ERROR))  # the fake position's rows: the horizontal position
    H2[0, POS], H2[1, POS + 1] = 1.0, 1.0
    nu2, r2 = np.empty(2), np.empty(2)
    held = np.zeros(2)  # the fake position: where the aiding stopped
    last_vel_t = -1e300
    last_noaid_t = -1e300
    passed = np.full(3, t[0] if n else 0.0)  # velocity, baro, gnss: last accepted (or start)
    ext_passed, ext_started = passed.copy(), np.zeros(3, dtype=np.bool_)
    gaps = 0
    rejected = 0
    resets = 0
    for k in range(n):
        if k > 0:
            dt = t[k] - t[k - 1]
            if is_gap(dt, max_gap):
                gaps += 1
                for i in range(3):
                    P[ATT + i, ATT + i] += noise[0] ** 2
                    P[VEL + i, VEL + i] += noise[1] ** 2
            elif dt > 0.0:
                ins_predict(x, P, gyro[k - 1], accel[k - 1], dt, g, noise)
        if vel_mask[k] and last_vel_t < -1e299:  # the first velocity: reset to it, as EKF2
            for i in range(3 if math.isfinite(vel[k, 2]) else 2):  # does when GNSS starts
                reset_state(x, P, VEL + i, vel[k, i], r_vel[k, i])
            passed[0] = t[k]
            last_vel_t = t[k]
        elif vel_mask[k]:
            # a receiver that gives ground speed and course: the horizontal rows only
            rows = 3 if math.isfinite(vel[k, 2]) else 2
            ins_velocity_h(x, vel[k], nu3, H3)
            r3[:] = r_vel[k]
            if ins_update(x, P, nu3[:rows], H3[:rows], r3[:rows], gates[0], vel_innov, k):
                passed[0] = t[k]
            else:
                rejected += 1
                if reset_after_s > 0.0 and t[k] - passed[0] > reset_after_s:
                    for i in range(rows):
                        reset_state(x, P, VEL + i, vel[k, i], r3[i])
                    passed[0] = t[k]
                    resets += 1
            last_vel_t = t[k]
        elif t[k] - last_vel_t > noaid_after_s and t[k] - last_noaid_t >= NOAID_PERIOD_S:
            if last_noaid_t < last_vel_t or last_noaid_t < -1e299:  # aiding just stopped
                held[0], held[1] = x[7], x[8]
            nu2[0], nu2[1] = held[0] - x[7], held[1] - x[8]
            sigma = noaid_flight if flying[k] else noaid_ground
            r2[:] = sigma * sigma
            ins_update(x, P, nu2, H2, r2, 0.0, None, k)
            last_noaid_t = t[k]
        if baro_mask[k]:
            ins_height_h(x, baro_z[k], True, nu1, H1)
            r1[0] = r_baro
            if ins_update(x, P, nu1, H1, r1, gates[1], baro_innov, k):
                passed[1] = t[k]
            else:
                rejected += 1
                if reset_after_s > 0.0 and t[k] - passed[1] > reset_after_s:
                    reset_state(x, P, BB, baro_z[k] - x[9], r_baro)
                    passed[1] = t[k]
                    resets += 1
        if gnss_mask[k]:
            ins_height_h(x, gnss_z[k], False, nu1, H1)
            r1[0] = r_gnss[k]
            if ins_update(x, P, nu1, H1, r1, gates[2], gnss_innov, k):
                passed[2] = t[k]
            else:
                rejected += 1
                if reset_after_s > 0.0 and t[k] - passed[2] > reset_after_s:
                    reset_state(x, P, POS + 2, gnss_z[k], r_gnss[k])
                    passed[2] = t[k]
                    resets += 1
        if mag_mask[k]:
            ins_mag_h(x, mag[k], field_I, nu3, H3)
            r3[:] = r_mag
            if not ins_update(x, P, nu3, H3, r3, gates[3], mag_innov, k):
                rejected += 1
        ext_rejected, ext_resets = fuse_external(x, P, k, t[k], external, ext_passed,
                                                 ext_started, reset_after_s,
                                                 external_innovations)
        rejected, resets = rejected + ext_rejected, resets + ext_resets
        for i in range(N_NOMINAL):
            X[k, i] = x[i]
        for i in range(N_ERROR):
            PD[k, i] = P[i, i]
    return X, PD, gaps, rejected, resets


# --------------------------------------------------------------------------------------------
# Typed Python API
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class InsEkfConfig:
    """Noise of the inertial EKF, in PX4 EKF2's terms and units (its defaults; a log's own
    ``EKF2_*`` values through :meth:`from_px4_params`).

    gyro_noise (rad/s), accel_noise (m/s^2): standard deviation per step of
    ``filter_period_s`` (EKF2_PREDICT_US), i.e. densities ``noise^2 T`` (Q of the prediction);
    gyro_bias_noise (rad/s^2), accel_bias_noise (m/s^3): the biases' random
    walks, per step ``(noise tau)^2``; baro_bias_nsd (m/s/sqrt(Hz)): the barometer bias's
    density, per step ``nsd^2 tau``; mag_noise_gauss: per axis; baro_noise_m, gps_vel_noise
    (m/s, a floor under the log's own velocity accuracy), gps_pos_noise (m, 1.5 times it is
    the floor under epv); gates in sigmas; p0: the initial
    standard deviations [tilt (rad), yaw (rad), velocity (m/s), height (m), gyro bias (rad/s),
    accel bias (m/s^2), baro bias (m)]; noaid_after_s, noaid_ground_m, noaid_noise (m,
    EKF2_NOAID_NOISE): the fake position without aiding (module docstring)."""

    gyro_noise: float = GYRO_NOISE
    accel_noise: float = ACCEL_NOISE
    gyro_bias_noise: float = GYRO_BIAS_NOISE
    accel_bias_noise: float = ACCEL_BIAS_NOISE
    baro_bias_nsd: float = PX4_BARO_BIAS_NSD  # m/s/sqrt(Hz): EKF2's baro_bias_nsd
    mag_noise_gauss: float = MAG_NOISE_GAUSS
    baro_noise_m: float = BARO_NOISE_M
    gps_vel_noise: float = GPS_VEL_NOISE
    gps_pos_noise: float = GPS_POS_NOISE
    velocity_gate: float = GATE_SIGMAS
    baro_gate: float = GATE_SIGMAS
    gnss_gate: float = GATE_SIGMAS
    mag_gate: float = 3.0
    p0: tuple[float, ...] = (0.1, 0.5, 0.5, 1.0, 0.02, 0.2, 1.0)
    noaid_after_s: float = NOAID_AFTER_S
    noaid_ground_m: float = NOAID_GROUND_M
    noaid_noise: float = NOAID_NOISE_M
    max_gap_s: float = 0.5
    reset_after_s: float = RESET_AFTER_S
    #: s: EKF2_PREDICT_US, the period the noise parameters are per step of (None: the log's
    #: IMU period, i.e. per sample)
    filter_period_s: float | None = FILTER_PERIOD_S
    g: float = GRAVITY_M_S2
    init_samples: int = 50

    #: Fields set on purpose (a configuration file's ``[ins]`` keys): a log's parameters do
    #: not replace them.
    fixed: tuple[str, ...] = ()

    @classmethod
    def from_px4_params(cls, params: dict[str, float], base: InsEkfConfig | None = None,
                        keep: tuple[str, ...] = ()) -> tuple[InsEkfConfig, tuple[str, ...]]:
        """``base`` (default: PX4's defaults) with the log's ``EKF2_*`` noise values where it
        has them (finite and positive), except the fields ``keep`` names; returns the config
        and the parameters taken."""
        base = base or cls()
        names: list[str] = []

        def positive(param: str) -> float | None:
            """The log's value of ``param`` where it is finite and positive (and noted)."""
            value = params.get(param)
            if value is None or not (math.isfinite(float(value)) and float(value) > 0):
                return None
            names.append(param)
            return float(value)

        taken: dict[str, float] = {}
        for field_name, param in PX4_PARAMS.items():
            if field_name not in keep and (value := positive(param)) is not None:
                taken[field_name] = value
        if "filter_period_s" not in keep and (period := positive("EKF2_PREDICT_US")) is not None:
            taken["filter_period_s"] = period * 1e-6
        p0 = list(base.p0)
        for index, param in P0_PX4_PARAMS.items():
            if "p0" not in keep and (value := positive(param)) is not None:
                p0[index] = value
        return replace(base, **taken, p0=tuple(p0)), tuple(names)

    def fixing(self, fields: Iterable[str]) -> InsEkfConfig:
        """This configuration with ``fields`` fixed too: a log's EKF2_* no longer replaces them."""
        return replace(self, fixed=tuple(sorted(set(self.fixed) | set(fields))))

    def noise_vector(self, imu_period_s: float | None = None) -> np.ndarray:
        """[gyro, accel, gyro bias, accel bias] per IMU step of ``imu_period_s`` (EKF2's
        densities: each times sqrt(filter period / IMU period)), and the barometer bias's
        density."""
        scale = 1.0
        if self.filter_period_s is not None and imu_period_s is not None and imu_period_s > 0:
            scale = math.sqrt(self.filter_period_s / imu_period_s)
        return np.array([self.gyro_noise * scale, self.accel_noise * scale,
                         self.gyro_bias_noise * scale, self.accel_bias_noise * scale,
                         self.baro_bias_nsd])

    def p0_matrix(self) -> np.ndarray:
        tilt, yaw, vel, hgt, bg, ba, bb = self.p0
        d = np.zeros(N_ERROR)
        d[ATT:ATT + 2] = tilt ** 2
        d[ATT + 2] = yaw ** 2
        d[VEL:VEL + 3] = vel ** 2
        d[POS:POS + 2] = 1.0
        d[POS + 2] = hgt ** 2
        d[BG:BG + 3] = bg ** 2
        d[BA:BA + 3] = ba ** 2
        d[BB] = bb ** 2
        return np.diag(d)


@dataclass(frozen=True)
class InsEkfResult:
    """angles (N, 3) roll, pitch, yaw (rad, yaw unwrapped), velocity (N, 3), z (N,) NED down,
    gyro_bias, accel_bias (N, 3), baro_bias (N,), variances (N, 16), the innovation groups that
    were fused (velocity, baro, gps_height, mag), gaps, rejected and reset counts."""

    t: np.ndarray
    angles: np.ndarray
    velocity: np.ndarray
    z: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    baro_bias: np.ndarray
    variances: np.ndarray
    innovations: dict[str, Innovations]
    gaps: int
    rejected: int
    resets: int = 0


def initial_state(accel: np.ndarray, mag_unit: np.ndarray | None, n_I: np.ndarray,
                  v0: np.ndarray, z0: float) -> np.ndarray:
    """x0 from samples at rest: roll and pitch from the mean specific force, yaw turning the
    levelled field onto n_I (0 without a magnetometer), the first velocity and height."""
    if mag_unit is not None:
        roll, pitch, yaw = full_initial_state(accel, mag_unit, n_I)[:3]
    else:
        f = np.asarray(accel).reshape(-1, 3).mean(axis=0)
        roll, pitch = math.atan2(-f[1], -f[2]), math.atan2(f[0], math.hypot(f[1], f[2]))
        yaw = 0.0
    x0 = np.zeros(N_NOMINAL)
    x0[0:4] = euler_to_quaternion(roll, pitch, yaw)
    if x0[0] < 0:
        x0[0:4] = -x0[0:4]
    x0[4:7] = v0
    x0[9] = z0
    return x0


def imu_period(t: np.ndarray) -> float | None:
    """The IMU's period: the median step of ``t`` (None with fewer than two samples)."""
    steps = np.diff(np.asarray(t, dtype=np.float64))
    steps = steps[steps > 0]
    return float(np.median(steps)) if steps.size else None


def euler_of(X: np.ndarray) -> np.ndarray:
    """(N, 3) roll, pitch, yaw (unwrapped) of the posteriors' quaternions."""
    out = quaternion_to_euler(X[:, 0:4])
    out[:, 2] = np.unwrap(out[:, 2])
    return out


def run_ins_ekf(config: InsEkfConfig, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                n_I: np.ndarray, *, vel: np.ndarray, vel_mask: np.ndarray, vel_sigma: np.ndarray,
                baro_z: np.ndarray | None = None, baro_mask: np.ndarray | None = None,
                gnss_z: np.ndarray | None = None, gnss_mask: np.ndarray | None = None,
                gnss_sigma: np.ndarray | None = None, mag: np.ndarray | None = None,
                mag_mask: np.ndarray | None = None, field_gauss: float = 0.0,
                x0: np.ndarray | None = None, flying: np.ndarray | None = None,
                vel_variance: np.ndarray | None = None, external: InsExternal | None = None
                ) -> InsEkfResult:
    """The inertial EKF over a flight's arrays, all on the IMU times ``t`` (N,) (s): gyro,
    accel (N, 3); vel (N, 3) NED with vel_mask its fresh samples and vel_sigma (N,) their
    accuracy (m/s; the config's floor applies); baro_z, gnss_z (N,) NED down with masks and
    gnss_sigma (N,) (NaN: the floor); mag (N, 3) raw with mag_mask; n_I the unit earth
    field; field_gauss the field strength for R (0: the mean norm of the readings); flying
    (N,) where the rotors spin (the fake position's sigma without aiding; None: nowhere)."""
    n = t.shape[0]
    none = np.zeros(n, dtype=np.bool_)
    zeros = np.zeros(n)
    baro_mask = none if baro_mask is None else baro_mask
    gnss_mask = none if gnss_mask is None else gnss_mask
    mag_mask = none if mag_mask is None or mag is None else mag_mask
    baro_z = zeros if baro_z is None else baro_z
    gnss_z = zeros if gnss_z is None else gnss_z
    mag = np.zeros((n, 3)) if mag is None else mag
    gsig = np.full(n, np.nan) if gnss_sigma is None else gnss_sigma
    gnss_floor = GNSS_HEIGHT_FLOOR_RATIO * config.gps_pos_noise
    r_gnss = np.maximum(np.nan_to_num(gsig, nan=gnss_floor), gnss_floor) ** 2
    r_vel_axis = np.maximum(np.nan_to_num(vel_sigma, nan=config.gps_vel_noise),
                            config.gps_vel_noise) ** 2
    r_vel = (np.column_stack([r_vel_axis, r_vel_axis, VERTICAL_VELOCITY_RATIO ** 2 * r_vel_axis])
             if vel_variance is None else np.ascontiguousarray(vel_variance, dtype=np.float64))
    fresh_mag = np.flatnonzero(mag_mask)
    if field_gauss <= 0.0 and fresh_mag.size:
        field_gauss = float(np.mean(np.linalg.norm(mag[fresh_mag[:config.init_samples]],
                                                   axis=1)))
    r_mag = config.mag_noise_gauss ** 2
    field_I = np.asarray(n_I, dtype=np.float64) * (field_gauss if field_gauss > 0 else 1.0)
    if x0 is None:
        k_init = np.arange(min(n, config.init_samples))
        m_init = fresh_mag[fresh_mag < max(config.init_samples, 1)]
        if m_init.size == 0:
            m_init = fresh_mag[:1]
        fv = np.flatnonzero(vel_mask)
        v0 = (np.nan_to_num(vel[fv[0]]) if fv.size and fv[0] < config.init_samples
              else np.zeros(3))
        fb = np.flatnonzero(baro_mask)
        z0 = float(baro_z[fb[0]]) if fb.size else 0.0
        x0 = initial_state(accel[k_init], mag[m_init] if m_init.size else None, n_I, v0, z0)
    innov = {"velocity": Innovations.empty(n, 3), "baro": Innovations.empty(n, 1),
             "gps_height": Innovations.empty(n, 1), "mag": Innovations.empty(n, 3)}
    gates = np.array([config.velocity_gate, config.baro_gate, config.gnss_gate,
                      config.mag_gate])
    samples = InsSamples(
        np.asarray(t, dtype=np.float64), np.ascontiguousarray(gyro, dtype=np.float64),
        np.ascontiguousarray(accel, dtype=np.float64),
        np.zeros(n, dtype=np.bool_) if flying is None else np.asarray(flying, dtype=np.bool_))
    aiding = InsAiding(
        np.ascontiguousarray(vel, dtype=np.float64), np.asarray(vel_mask, dtype=np.bool_),
        r_vel, np.asarray(baro_z, dtype=np.float64), np.asarray(baro_mask, dtype=np.bool_),
        np.asarray(gnss_z, dtype=np.float64), np.asarray(gnss_mask, dtype=np.bool_), r_gnss,
        np.ascontiguousarray(mag, dtype=np.float64), np.asarray(mag_mask, dtype=np.bool_),
        field_I)
    settings = InsSettings(
        float(config.g), config.noise_vector(imu_period(t)), float(config.baro_noise_m ** 2),
        float(r_mag), gates, float(config.noaid_after_s), float(config.noaid_ground_m),
        float(config.noaid_noise), float(config.max_gap_s), float(config.reset_after_s))
    ext_innov = {"ext_pos": Innovations.empty(n, 2), "ext_height": Innovations.empty(n, 1),
                 "ext_yaw": Innovations.empty(n, 1)}
    X, PD, gaps, rejected, resets = ins_run(
        np.asarray(x0, dtype=np.float64), config.p0_matrix(), samples, aiding, settings,
        InsInnovations(**innov), InsExternal.none(n) if external is None else external,
        ExternalInnovations(ext_innov["ext_pos"], ext_innov["ext_height"],
                            ext_innov["ext_yaw"]))
    innov.update(ext_innov)
    return InsEkfResult(t, euler_of(X), X[:, 4:7], X[:, 9], X[:, 10:13], X[:, 13:16],
                        X[:, 16], PD, innov, int(gaps), int(rejected), int(resets))
