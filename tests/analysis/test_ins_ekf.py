"""Tests of the inertial EKF (analysis.estimators.ins_ekf): its kernels against the filterpy
twin (reference.InsEkfFilterpy), its consistency on a flight whose sensors follow the filter's
own noise model, and the PX4 parameters it takes from a log."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from analysis.estimators.ins_ekf import (
    GNSS_HEIGHT_FLOOR_RATIO,
    GYRO_NOISE,
    P0_PX4_PARAMS,
    PX4_PARAMS,
    VERTICAL_VELOCITY_RATIO,
    InsEkfConfig,
    InsEkfResult,
    run_ins_ekf,
)
from analysis.estimators.ins_kernels import (
    N_ERROR,
    inject,
    ins_height_h,
    ins_mag_h,
    ins_predict,
    ins_update,
    ins_velocity_h,
)
from analysis.estimators.outputs import Innovations
from analysis.estimators.reference import InsEkfFilterpy, ins_transition
from analysis.model.airframe import GRAVITY_M_S2 as G

TOL = 1e-9  # kernels vs filterpy (relative to the largest entry)
NOISE = np.array([0.02, 0.4, 0.003, 0.01, 0.02])  # sigma_g, sigma_a, sigma_bg, sigma_ba, nsd_bb


def _field(strength: float = 0.5, inclination_deg: float = 60.0,
           declination_deg: float = 5.0) -> np.ndarray:
    """An earth field in NED (gauss)."""
    i, d = math.radians(inclination_deg), math.radians(declination_deg)
    return strength * np.array([math.cos(i) * math.cos(d), math.cos(i) * math.sin(d),
                                math.sin(i)])


def _random_start(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A nominal state off every axis and a full (correlated) P0."""
    q = Rotation.from_euler("ZYX", [2.1, -0.3, 0.4]).as_quat()
    x = np.concatenate([[q[3]], q[:3], [3.0, -2.0, 0.5], [10.0, 5.0, -20.0],
                        [0.01, -0.02, 0.015], [0.1, -0.2, 0.15], [0.8]])
    if x[0] < 0:
        x[0:4] = -x[0:4]
    L = rng.normal(size=(N_ERROR, N_ERROR)) * 0.05
    sd = np.array([0.1, 0.1, 0.4, 0.5, 0.5, 0.5, 1, 1, 2, 0.02, 0.02, 0.02, 0.2, 0.2, 0.2, 1])
    P = np.diag(sd) @ (L @ L.T + np.eye(N_ERROR)) @ np.diag(sd)
    return x, P


def _attitude(x: np.ndarray) -> Rotation:
    return Rotation.from_quat(x[[1, 2, 3, 0]])


def _injected(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """The dx a kernel injected: the NED rotation from the attitude before to after, and the
    differences of the rest."""
    dtheta = (_attitude(after) * _attitude(before).inv()).as_rotvec()
    return np.concatenate([dtheta, after[4:] - before[4:]])


def _close(a: np.ndarray, b: np.ndarray, tol: float = TOL) -> bool:
    return bool(np.max(np.abs(a - b)) <= tol * max(1.0, np.max(np.abs(b))))


# --------------------------------------------------------------------------------------------
# 1. The kernels against the filterpy twin
# --------------------------------------------------------------------------------------------
def test_predict_and_every_update_kind_match_the_filterpy_twin():
    """ins_predict + ins_update give filterpy's P, dx (and NIS, log det S) for velocity (3 and
    2 rows), barometer with its bias, GNSS height and magnetometer, each after a predict."""
    rng = np.random.default_rng(7)
    x, P = _random_start(rng)
    twin = InsEkfFilterpy(x, P)
    B = _field()
    v_nan = np.array([3.2, -1.9, np.nan])
    kinds = ["velocity3", "velocity2", "baro", "gnss", "mag", "velocity3", "mag", "baro"]
    innov = Innovations.empty(len(kinds), 3)
    nu = np.empty(3)
    H = np.empty((3, N_ERROR))
    for k, kind in enumerate(kinds):
        gyro = np.array([0.3, -0.2, 0.5]) + rng.normal(size=3) * 0.1
        accel = np.array([1.0, 0.5, -G]) + rng.normal(size=3)
        dt = 0.004 + 0.002 * k
        ins_predict(x, P, gyro, accel, dt, G, NOISE)
        twin.predict(gyro, accel, dt, G, NOISE)
        assert _close(P, twin.kf.P), kind
        assert _close(x, twin.state()), kind
        if kind == "velocity3":
            z = twin.v + rng.normal(size=3) * 0.3
            ins_velocity_h(x, z, nu, H)
            nu_k, H_k, r = nu, H, np.full(3, 0.09)
            nu_t, H_t = twin.velocity_rows(z)
        elif kind == "velocity2":
            ins_velocity_h(x, v_nan, nu, H)
            nu_k, H_k, r = nu[:2].copy(), H[:2].copy(), np.full(2, 0.04)
            nu_t, H_t = twin.velocity_rows(v_nan)
        elif kind in ("baro", "gnss"):
            with_bias = kind == "baro"
            z = twin.p[2] + rng.normal() * 0.5
            nu_k, H_k, r = np.empty(1), np.empty((1, N_ERROR)), np.array([0.25])
            ins_height_h(x, z, with_bias, nu_k, H_k)
            nu_t, H_t = twin.height_rows(z, with_bias)
        else:
            m = twin.S.T @ B + rng.normal(size=3) * 0.02
            ins_mag_h(x, m, B, nu, H)
            nu_k, H_k, r = nu, H, np.full(3, 4e-4)
            nu_t, H_t = twin.mag_rows(m, B)
        assert _close(nu_k, nu_t) and _close(H_k, H_t), kind
        before = x.copy()
        assert ins_update(x, P, nu_k, H_k, r, 0.0, innov, k)
        dx = twin.update(nu_t, H_t, r)
        assert _close(_injected(before, x), dx), kind
        assert _close(P, twin.kf.P), kind
        assert _close(x, twin.state()), kind
        m_rows = len(r)
        assert innov.dof[k] == m_rows
        assert math.isclose(innov.nis[k], float(twin.kf.y @ twin.kf.SI @ twin.kf.y),
                            rel_tol=1e-9)
        assert math.isclose(innov.logdet[k], math.log(np.linalg.det(twin.kf.S)), rel_tol=1e-9)
        assert np.allclose(innov.s_diag[k, :m_rows], np.diag(twin.kf.S), rtol=1e-12)
        assert np.isnan(innov.nu[k, m_rows:]).all()


def test_the_docstrings_transition_is_the_first_order_error_dynamics():
    """The F the twin builds from the docstring is how a small error state propagates through
    the strapdown step itself (finite differences of ins_predict's nominal state): what F
    leaves out is second order in dt (the position's dt^2 / 2 [S f' x] dtheta and the like)."""
    x, _ = _random_start(np.random.default_rng(3))
    gyro, accel = np.array([0.4, -0.1, 0.3]), np.array([1.5, -0.8, -G + 0.5])
    S = _attitude(x).as_matrix()

    def residual(dt: float) -> float:
        def stepped(dx: np.ndarray) -> np.ndarray:
            xs = x.copy()
            inject(xs, dx)
            ins_predict(xs, np.eye(N_ERROR), gyro, accel, dt, G, NOISE)
            return xs

        ref = stepped(np.zeros(N_ERROR))
        F_num = np.empty((N_ERROR, N_ERROR))
        eps = 1e-6
        for j in range(N_ERROR):
            d = np.zeros(N_ERROR)
            d[j] = eps
            F_num[:, j] = (_injected(ref, stepped(d)) - _injected(ref, stepped(-d))) / (2 * eps)
        return float(np.max(np.abs(ins_transition(S, accel - x[13:16], dt) - F_num)))

    coarse, fine = residual(0.005), residual(0.0025)
    assert 3.6 < coarse / fine < 4.4  # halving dt quarters it: no first-order term differs
    assert coarse < np.linalg.norm(accel) * 0.005**2  # about |f'| dt^2 / 2


def test_magnetometer_jacobian_matches_finite_differences():
    """ins_mag_h's H is d h / d dtheta with the error injected as an NED rotation."""
    x, _ = _random_start(np.random.default_rng(5))
    B = _field()
    nu, H = np.empty(3), np.empty((3, N_ERROR))
    m = np.zeros(3)
    ins_mag_h(x, m, B, nu, H)
    eps = 1e-6
    for j in range(3):
        d = np.zeros(N_ERROR)
        d[j] = eps
        hp, hm = np.empty(3), np.empty(3)
        for sign, out in ((1, hp), (-1, hm)):
            xs = x.copy()
            inject(xs, sign * d)
            ins_mag_h(xs, m, B, out, np.empty((3, N_ERROR)))
        # nu = m - h, so d nu = -d h
        assert np.allclose(-(hp - hm) / (2 * eps), H[:, j], atol=1e-8)
    assert not H[:, 3:].any()


def test_one_row_beyond_its_gate_rejects_the_measurement_and_is_recorded():
    """EKF2's test ratio per row: one velocity row at 5.5 sigma (the whole vector's NIS, 30,
    well under 5^2 * 3) rejects the three rows; the innovation is recorded all the same."""
    x, _ = _random_start(np.random.default_rng(11))
    P = np.diag(np.full(N_ERROR, 0.01))
    r = np.full(3, 0.03)  # S = 0.04 on each velocity row
    nu, H = np.empty(3), np.empty((3, N_ERROR))
    ins_velocity_h(x, x[4:7] + np.array([5.5 * 0.2, 0.0, 0.0]), nu, H)
    innov = Innovations.empty(2, 3)
    x0, P0 = x.copy(), P.copy()
    assert not ins_update(x, P, nu, H, r, 5.0, innov, 0)
    assert np.array_equal(x, x0) and np.array_equal(P, P0)
    assert innov.dof[0] == 3 and math.isclose(innov.nis[0], 5.5**2)
    ins_velocity_h(x, x[4:7] + np.array([4.5 * 0.2, 4.5 * 0.2, 4.5 * 0.2]), nu, H)
    assert ins_update(x, P, nu, H, r, 5.0, innov, 1)  # every row inside: NIS 61 is fused
    assert math.isclose(innov.nis[1], 3 * 4.5**2)


# --------------------------------------------------------------------------------------------
# 2. Consistency on a flight that follows the filter's own model
# --------------------------------------------------------------------------------------------
RATE_HZ = 200
DURATION_S = 60.0
VEL_EVERY, BARO_EVERY, GNSS_EVERY, MAG_EVERY = 20, 8, 20, 4  # 10, 25, 10, 50 Hz
TRUE_GYRO_BIAS = np.array([0.012, -0.009, 0.006])
TRUE_ACCEL_BIAS = np.array([0.15, -0.12, 0.2])
TRUE_BARO_BIAS = 1.2
FIELD_GAUSS = 0.5
SIM = InsEkfConfig(gyro_noise=0.015, accel_noise=0.35, gyro_bias_noise=0.001,
                   accel_bias_noise=0.003, baro_bias_nsd=0.02, mag_noise_gauss=0.01,
                   baro_noise_m=0.4, gps_vel_noise=0.2, gps_pos_noise=0.4,
                   p0=(0.05, 0.3, 0.3, 1.0, 0.02, 0.2, 1.5),
                   filter_period_s=None)  # the noise per IMU sample, as simulated here
VEL_SIGMA = np.array([1.0, 1.0, VERTICAL_VELOCITY_RATIO]) * SIM.gps_vel_noise  # EKF2's R
GNSS_HEIGHT_SIGMA = 0.8  # the receiver's epv, over EKF2's floor of 1.5 EKF2_GPS_P_NOISE


@dataclass(frozen=True)
class Flight:
    """A simulated flight: the truth on the IMU times and the sensors."""

    t: np.ndarray
    attitude: Rotation
    v: np.ndarray
    p: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    vel: np.ndarray
    vel_mask: np.ndarray
    baro: np.ndarray
    baro_mask: np.ndarray
    gnss: np.ndarray
    gnss_mask: np.ndarray
    mag: np.ndarray
    mag_mask: np.ndarray
    n_I: np.ndarray


def _simulate(seed: int = 2) -> Flight:
    """Two seconds at rest, then turns, climbs and tilts, from exact kinematics: the
    attitudes and velocities are smooth functions of time sampled at the IMU times, and the
    true rate and acceleration of each IMU period are the constant ones that carry one sample
    exactly onto the next (the filter's own mechanisation with the true inputs). The sensors
    add the filter's own noise: white per sample, constant biases."""
    rng = np.random.default_rng(seed)
    tau = 1.0 / RATE_HZ
    n = int(DURATION_S * RATE_HZ) + 1
    t = np.arange(n) * tau
    env = np.clip((t - 2.0) / 3.0, 0.0, 1.0)
    env = env * env * (3 - 2 * env)  # smoothstep: at rest, then the manoeuvres fade in
    w = 2 * np.pi
    roll = env * (0.35 * np.sin(w * t / 7.0) + 0.1 * np.sin(w * t / 2.3))
    pitch = env * (0.3 * np.sin(w * t / 9.0 + 1.0) + 0.08 * np.sin(w * t / 3.1))
    turn = np.clip((t - 20.0) / 15.0, 0.0, 1.0)
    yaw = 0.7 + env * 1.2 * np.sin(w * t / 17.0) + 2 * np.pi * turn * turn * (3 - 2 * turn)
    attitude = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))
    v = np.column_stack([env * 6.0 * np.sin(w * t / 20.0),
                         env * 4.0 * (1 - np.cos(w * t / 15.0)),
                         -env * 1.5 * np.sin(w * t / 12.0)])
    omega = np.empty((n, 3))
    omega[:-1] = (attitude[:-1].inv() * attitude[1:]).as_rotvec() / tau
    omega[-1] = omega[-2]
    a = np.empty((n, 3))
    a[:-1] = np.diff(v, axis=0) / tau
    a[-1] = a[-2]
    p = np.zeros((n, 3))
    p[1:] = np.cumsum(v[:-1] * tau + a[:-1] * tau**2 / 2, axis=0)
    f = attitude.inv().apply(a - np.array([0.0, 0.0, G]))
    gyro = omega + TRUE_GYRO_BIAS + rng.normal(size=(n, 3)) * SIM.gyro_noise
    accel = f + TRUE_ACCEL_BIAS + rng.normal(size=(n, 3)) * SIM.accel_noise
    n_I = _field(1.0)
    idx = np.arange(n)
    return Flight(
        t, attitude, v, p, gyro, accel,
        v + rng.normal(size=(n, 3)) * VEL_SIGMA, idx % VEL_EVERY == 0,
        p[:, 2] + TRUE_BARO_BIAS + rng.normal(size=n) * SIM.baro_noise_m,
        idx % BARO_EVERY == 3,
        p[:, 2] + rng.normal(size=n) * GNSS_HEIGHT_SIGMA, idx % GNSS_EVERY == 5,
        attitude.inv().apply(FIELD_GAUSS * n_I) + rng.normal(size=(n, 3)) * SIM.mag_noise_gauss,
        idx % MAG_EVERY == 1, n_I)


def _start_drawn_from_p0(fl: Flight, config: InsEkfConfig, seed: int) -> np.ndarray:
    """x0: the truth at t = 0 with an error drawn from the config's P0 (zero biases, so the
    bias errors are the true biases, which are inside P0's sigmas)."""
    rng = np.random.default_rng(seed)
    sd = np.sqrt(np.diag(config.p0_matrix()))
    e = rng.normal(size=N_ERROR) * sd
    est = Rotation.from_rotvec(-e[0:3]) * fl.attitude[0]  # S_true = exp(e) S_est
    q = est.as_quat()
    x0 = np.zeros(17)
    x0[0:4] = [q[3], q[0], q[1], q[2]]
    if x0[0] < 0:
        x0[0:4] = -x0[0:4]
    x0[4:7] = fl.v[0] - e[3:6]
    x0[7:10] = fl.p[0] - e[6:9]
    return x0


def _run(fl: Flight, config: InsEkfConfig, vel: np.ndarray,
         x0: np.ndarray | None) -> InsEkfResult:
    n = fl.t.size
    return run_ins_ekf(config, fl.t, fl.gyro, fl.accel, fl.n_I, vel=vel, vel_mask=fl.vel_mask,
                       vel_sigma=np.full(n, config.gps_vel_noise), baro_z=fl.baro,
                       baro_mask=fl.baro_mask, gnss_z=fl.gnss, gnss_mask=fl.gnss_mask,
                       gnss_sigma=np.full(n, GNSS_HEIGHT_SIGMA), mag=fl.mag,
                       mag_mask=fl.mag_mask, field_gauss=FIELD_GAUSS, x0=x0)


def _attitude_errors(fl: Flight, res: InsEkfResult) -> np.ndarray:
    """dtheta (N, 3) with S_true = exp(dtheta) S_est, from the result's Euler angles."""
    est = Rotation.from_euler("ZYX", res.angles[:, ::-1])
    return (fl.attitude * est.inv()).as_rotvec()


def _nis_figures(innov: Innovations, after: int) -> tuple[float, float]:
    """(fraction of the fused steps after ``after`` inside the two-sided 95 % chi-square
    bounds of their dof, mean NIS per dof)."""
    k = innov.fused()
    k = k[k >= after]
    nis, dof = innov.nis[k], innov.dof[k]
    inside = (nis >= chi2.ppf(0.025, dof)) & (nis <= chi2.ppf(0.975, dof))
    return float(inside.mean()), float(nis.sum() / dof.sum())


@pytest.fixture(scope="module")
def flight() -> Flight:
    return _simulate()


@pytest.fixture(scope="module")
def consistent_run(flight: Flight) -> InsEkfResult:
    assert GNSS_HEIGHT_FLOOR_RATIO * SIM.gps_pos_noise < GNSS_HEIGHT_SIGMA  # R: the sim's
    return _run(flight, SIM, flight.vel, _start_drawn_from_p0(flight, SIM, seed=102))


WARMUP = 5 * RATE_HZ  # the first seconds: the initial errors linearised (yaw 0.3 rad)


@pytest.mark.parametrize("group,dof", [("velocity", 3), ("baro", 1), ("gps_height", 1),
                                       ("mag", 3)])
def test_innovations_are_consistent_when_the_sensors_follow_the_model(
        consistent_run: InsEkfResult, group: str, dof: int):
    innov = consistent_run.innovations[group]
    assert set(np.unique(innov.dof[innov.fused()])) == {dof}
    inside, mean_per_dof = _nis_figures(innov, WARMUP)
    assert 0.90 <= inside <= 0.99, (group, inside)
    assert 0.8 <= mean_per_dof <= 1.25, (group, mean_per_dof)


def test_only_the_rows_beyond_their_gates_are_rejected(consistent_run: InsEkfResult):
    """What the per-row gates reject of consistent sensors: the magnetometer's 3-sigma gate
    about 0.8 % of its vectors (1 - 0.9973^3), the 5-sigma gates next to nothing."""
    res = consistent_run
    gates = {"velocity": SIM.velocity_gate, "baro": SIM.baro_gate,
             "gps_height": SIM.gnss_gate, "mag": SIM.mag_gate}
    beyond = {}
    for group, gate in gates.items():
        innov = res.innovations[group]
        k = innov.fused()
        beyond[group] = int(np.any(innov.nu[k] ** 2 > gate**2 * innov.s_diag[k], axis=1).sum())
    assert res.gaps == 0 and res.rejected == sum(beyond.values())
    assert beyond["mag"] <= 0.02 * res.innovations["mag"].fused().size
    assert beyond["velocity"] + beyond["baro"] + beyond["gps_height"] <= 2


def test_attitude_errors_match_their_variances(flight: Flight, consistent_run: InsEkfResult):
    e = _attitude_errors(flight, consistent_run)[WARMUP:]
    sd = np.sqrt(consistent_run.variances[WARMUP:, 0:3])
    rms = np.sqrt(np.mean((e / sd) ** 2, axis=0))
    assert np.all((rms > 0.5) & (rms < 2.0)), rms
    assert np.degrees(np.abs(e)).max() < 3.0


def test_biases_are_recovered(consistent_run: InsEkfResult):
    res = consistent_run
    end = slice(-RATE_HZ, None)  # the last second
    for est, true, rows in ((res.gyro_bias, TRUE_GYRO_BIAS, slice(9, 12)),
                            (res.accel_bias, TRUE_ACCEL_BIAS, slice(12, 15)),
                            (res.baro_bias[:, None], np.array([TRUE_BARO_BIAS]),
                             slice(15, 16))):
        err = est[end].mean(axis=0) - true
        sd = np.sqrt(res.variances[-1, rows])
        assert np.all(np.abs(err) < 3 * sd + 1e-4), (true, err, sd)
        assert np.all(sd < np.abs(true) / 3), (true, sd)  # learned, not just allowed


def test_a_velocity_without_its_down_row_fuses_two_rows(flight: Flight):
    """GPS_RAW_INT's ground speed and course: vd NaN. Two rows per update, still consistent,
    from the filter's own initialisation (at rest: accelerometer, magnetometer, first
    velocity and baro height)."""
    vel = flight.vel.copy()
    vel[:, 2] = np.nan
    res = _run(flight, SIM, vel, None)
    innov = res.innovations["velocity"]
    k = innov.fused()
    assert k.size == flight.vel_mask.sum() - 1  # the first one resets the velocity to it
    assert np.all(innov.dof[k] == 2) and np.isnan(innov.nu[k, 2]).all()
    inside, mean_per_dof = _nis_figures(innov, WARMUP)
    assert 0.90 <= inside <= 0.99 and 0.8 <= mean_per_dof <= 1.25, (inside, mean_per_dof)
    e = _attitude_errors(flight, res)[WARMUP:]
    assert np.degrees(np.abs(e)).max() < 3.0
    vd_err = res.velocity[WARMUP:, 2] - flight.v[WARMUP:, 2]
    assert np.sqrt(np.mean(vd_err**2)) < 0.3  # the heights hold the down velocity


# --------------------------------------------------------------------------------------------
# 3. PX4's parameters from a log
# --------------------------------------------------------------------------------------------
def test_from_px4_params_takes_the_logs_positive_values_and_names_them():
    base = replace(InsEkfConfig(), mag_gate=4.0, baro_noise_m=2.0)
    params = {"EKF2_GYR_NOISE": 0.02, "EKF2_ACC_NOISE": 1,  # an int, as ULog may store
              "EKF2_MAG_NOISE": 0.0, "EKF2_BARO_NOISE": -1.0, "EKF2_GPS_V_NOISE": math.nan,
              "EKF2_GPS_P_NOISE": 0.7, "EKF2_ABIAS_INIT": 0.3, "EKF2_GBIAS_INIT": -0.1,
              "EKF2_MAG_GATE": 9.0, "MPC_XY_VEL_MAX": 12.0}
    config, taken = InsEkfConfig.from_px4_params(params, base)
    assert taken == ("EKF2_GYR_NOISE", "EKF2_ACC_NOISE", "EKF2_GPS_P_NOISE", "EKF2_ABIAS_INIT")
    assert (config.gyro_noise, config.accel_noise, config.gps_pos_noise) == (0.02, 1.0, 0.7)
    assert config.p0 == base.p0[:5] + (0.3,) + base.p0[6:]
    kept = ("mag_noise_gauss", "baro_noise_m", "gps_vel_noise", "gyro_bias_noise",
            "accel_bias_noise", "baro_bias_nsd", "mag_gate")
    assert all(getattr(config, f) == getattr(base, f) for f in kept)
    assert config.mag_gate == 4.0 and config.baro_noise_m == 2.0  # the base's, not PX4's


def test_from_px4_params_leaves_the_kept_fields_alone():
    every = {param: 0.5 for param in (*PX4_PARAMS.values(), *P0_PX4_PARAMS.values())}
    config, taken = InsEkfConfig.from_px4_params(every, keep=("gyro_noise", "p0"))
    assert "EKF2_GYR_NOISE" not in taken and not set(P0_PX4_PARAMS.values()) & set(taken)
    assert config.gyro_noise == GYRO_NOISE and config.p0 == InsEkfConfig().p0
    assert all(getattr(config, f) == 0.5 for f in PX4_PARAMS if f != "gyro_noise")


def test_from_px4_params_without_a_base_starts_from_px4s_defaults():
    config, taken = InsEkfConfig.from_px4_params({})
    assert taken == () and config == InsEkfConfig()
    every = {param: 0.5 for param in (*PX4_PARAMS.values(), *P0_PX4_PARAMS.values())}
    config, taken = InsEkfConfig.from_px4_params(every)
    assert set(taken) == set(every) and len(taken) == len(every)
    assert all(getattr(config, f) == 0.5 for f in PX4_PARAMS)
    assert all(config.p0[i] == 0.5 for i in P0_PX4_PARAMS)
