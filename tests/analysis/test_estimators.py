"""Tests of analysis.estimators: numba kernels against filterpy, and filter behaviour on
synthetic data from exact kinematics (:func:`tests.helpers.synth_attitude`; no other
analysis/ module is used)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from analysis.estimators import (
    AltitudeKfConfig,
    FullEkfConfig,
    SeedEkfConfig,
    accel_r_scale,
    alt_kf_predict,
    alt_kf_run,
    alt_kf_update,
    baro_r_to_m2,
    baro_slope,
    baro_to_z,
    estimate_earth_field,
    full_ekf_predict,
    full_ekf_run,
    full_ekf_update_accel,
    full_ekf_update_mag,
    full_ekf_workspace,
    full_initial_state,
    run_altitude_kf,
    run_full_ekf,
    run_seed_ekf,
    seed_ekf_predict,
    seed_ekf_run,
    seed_ekf_update,
    seed_initial_state,
    seed_measurement,
    seed_measurement_into,
    seed_measurements,
)
from analysis.estimators.geometry import body_vector_and_jacobian
from analysis.estimators.reference import (
    body_hx,
    body_jacobian,
    full_transition_jacobian,
    run_altitude_kf_filterpy,
    run_full_ekf_filterpy,
    run_seed_ekf_filterpy,
)
from analysis.estimators.seed_ekf import Q_SEED_PRINTED
from analysis.model.frames import wrap_angle
from tests.helpers import DT, G, earth_field, max_abs, synth_attitude

TOL = 1e-9  # kernels vs filterpy


# --------------------------------------------------------------------------------------------
# Geometry and measurement models
# --------------------------------------------------------------------------------------------
def test_body_vector_jacobian_matches_reference_and_finite_differences():
    rng = np.random.default_rng(3)
    h = np.empty(3)
    H = np.empty((3, 3))
    for _ in range(20):
        x = np.concatenate([rng.uniform(-1.2, 1.2, 2), rng.uniform(-np.pi, np.pi, 1),
                            np.zeros(3)])
        n = rng.standard_normal(3)
        body_vector_and_jacobian(x[0], x[1], x[2], n[0], n[1], n[2], h, H)
        assert max_abs(h, body_hx(x, n)) < 1e-14
        assert max_abs(H, body_jacobian(x, n)[:, :3]) < 1e-14
        eps = 1e-6
        for j in range(3):
            dx = np.zeros(6)
            dx[j] = eps
            fd = (body_hx(x + dx, n) - body_hx(x - dx, n)) / (2 * eps)
            assert max_abs(H[:, j], fd) < 1e-8


def test_full_transition_jacobian_matches_finite_differences():
    from analysis.estimators.reference import euler_T

    rng = np.random.default_rng(4)
    for _ in range(10):
        x = np.concatenate([rng.uniform(-1.0, 1.0, 3), rng.normal(0, 0.1, 3)])
        w = rng.normal(0, 2.0, 3)

        def f(xx, w=w):
            out = xx.copy()
            out[:3] += DT * euler_T(xx[0], xx[1]) @ (w - xx[3:])
            return out

        F = full_transition_jacobian(x, w, DT)
        eps = 1e-6
        for j in range(6):
            dx = np.zeros(6)
            dx[j] = eps
            assert max_abs(F[:, j], (f(x + dx) - f(x - dx)) / (2 * eps)) < 1e-9


def test_seed_measurement_reading():
    d = synth_attitude(500, amp=(0.4, 0.3), yaw_amp=1.0, n_I=[0.0, 0.0, 1.0], sig_gyro=0.0,
                       sig_acc=(0, 0, 0), sig_mag=0.0)
    y = seed_measurements(d["f_true"], d["omega"], d["m_true"])
    ang = d["angles"]
    # a = -f = S^T g (17): small-angle reading of (31)
    assert max_abs(y[:, 0], -G * np.sin(ang[:, 1])) < 1e-12  # a_x ~ -g theta
    assert max_abs(y[:, 1], G * np.sin(ang[:, 0]) * np.cos(ang[:, 1])) < 1e-12
    assert max_abs(y[:, 1], -d["f_true"][:, 1]) < 1e-15
    assert max_abs(y[:, 2:5], d["omega"]) == 0.0
    # vertical calibrated field: (27)-(28) are roll and pitch exactly
    assert max_abs(y[:, 5], ang[:, 0]) < 1e-12
    assert max_abs(y[:, 6], ang[:, 1]) < 1e-12
    # single-sample version agrees with the vectorised one
    assert max_abs(seed_measurement(d["f_true"][7], d["omega"][7], d["m_true"][7]), y[7]) == 0
    # inclined field: N_z = -sin(psi) from the tilt-compensated heading, exact without noise
    d2 = synth_attitude(500, amp=(0.4, 0.3), yaw_amp=2.5, n_I=earth_field(60.0),
                        sig_gyro=0.0, sig_acc=(0, 0, 0), sig_mag=0.0)
    y2 = seed_measurements(d2["f_true"], d2["omega"], d2["m_true"])
    assert max_abs(y2[:, 7], -np.sin(d2["angles"][:, 2])) < 1e-12
    x0 = seed_initial_state(d2["f_true"][0], d2["m_true"][0])
    assert max_abs(x0, d2["angles"][0]) < 1e-12
    # declination (positive east) shifts the heading: true = magnetic + declination
    dec = np.radians(10.0)
    d3 = synth_attitude(5, amp=(0.2, 0.1), n_I=earth_field(60.0, 10.0), sig_gyro=0.0,
                        sig_acc=(0, 0, 0), sig_mag=0.0)
    x3 = seed_initial_state(d3["f_true"][0], d3["m_true"][0], declination_rad=dec)
    assert max_abs(x3, d3["angles"][0]) < 1e-12


# --------------------------------------------------------------------------------------------
# Seed attitude EKF (29)-(32)
# --------------------------------------------------------------------------------------------
def test_seed_ekf_matches_filterpy():
    n = 12_000
    d = synth_attitude(n, amp=(0.3, 0.25), yaw_amp=0.8, n_I=earth_field(60.0), seed=11)
    cfg = SeedEkfConfig()
    y = seed_measurements(d["accel"], d["gyro"], d["mag"])
    x0 = seed_initial_state(d["accel"][0], d["mag"][0]) + np.array([0.05, -0.05, 0.1])
    rng = np.random.default_rng(0)
    A = rng.normal(0, 0.1, (3, 3))
    P0 = np.diag(cfg.p0) + A @ A.T  # a full P0 exercises the off-diagonal terms
    q, r = np.array(cfg.q), np.array(cfg.r)
    X, PD, P = seed_ekf_run(x0, P0, d["t"], d["gyro"], y, q, r, G, True)
    Xr, Pr = run_seed_ekf_filterpy(x0, P0, d["t"], d["gyro"], y, q, r, G)
    assert max_abs(X, Xr) < TOL
    assert max_abs(P, Pr) < TOL
    assert max_abs(PD, np.diagonal(Pr, axis1=1, axis2=2)) < TOL
    # the step kernels, called from Python one sample at a time, give the same
    x, Pk = x0.copy(), P0.copy()
    for k in range(200):
        if k:
            seed_ekf_predict(x, Pk, d["gyro"][k - 1], d["t"][k] - d["t"][k - 1], q)
        seed_ekf_update(x, Pk, y[k], r)
    assert max_abs(x, X[199]) < 1e-12 and max_abs(Pk, P[199]) < 1e-12
    # typed API, diagonal-only storage
    res = run_seed_ekf(SeedEkfConfig(x0=tuple(x0)), d["t"], d["gyro"], d["accel"],
                        d["mag"], store_cov=False)
    assert res.P is None and max_abs(res.P_diag[-1], np.diag(P[-1])) < TOL


def test_seed_ekf_tracks_slow_motion_vertical_field():
    """Roll and pitch on the seed's calibrated (vertical) field, accelerometer noise matching
    (32b): sqrt(0.093), sqrt(0.088) m/s^2. (32a) read per step (0.02 rad^2 at 250 Hz) makes
    the filter nearly memoryless, so the error is the accelerometer noise over g, about 1.7
    deg rms, which is what its own P says: the test checks both. The default reads (32a) as
    a density (Q dt, issue 13): the same filter then averages the noise down by half or more.
    (Yaw is unobservable from a vertical field; see the inclined-field test.)"""
    n = 12_000
    d = synth_attitude(n, amp=(0.15, 0.15), freq=(0.05, 0.04), yaw_amp=0.5,
                       n_I=[0.0, 0.0, 1.0], sig_acc=(0.305, 0.297, 0.3), seed=5)
    # the field is already the calibrated one: no calibration of our own
    default = run_seed_ekf(SeedEkfConfig(mag_calibration_samples=0), d["t"], d["gyro"],
                           d["accel"], d["mag"])
    res = run_seed_ekf(SeedEkfConfig(q=Q_SEED_PRINTED, mag_calibration_samples=0), d["t"],
                       d["gyro"], d["accel"], d["mag"])
    default_rms = np.sqrt(np.mean((default.x[:, :2] - d["angles"][:, :2]) ** 2, axis=0))
    assert np.all(np.degrees(default_rms) < 0.8), np.degrees(default_rms)
    err = res.x[:, :2] - d["angles"][:, :2]
    sig = np.sqrt(res.P_diag[:, :2])
    rms_deg = np.degrees(np.sqrt(np.mean(err**2, axis=0)))
    # measured over seeds 1-8: rms 1.63-1.68 deg, |mean| <= 0.04 deg, normalised rms
    # 0.964-0.977, largest normalised error 4.4
    assert np.all(rms_deg < 1.9), rms_deg
    assert np.all(np.abs(np.degrees(err.mean(axis=0))) < 0.1)  # no bias
    z = np.sqrt(np.mean((err / sig) ** 2, axis=0))
    assert np.all((z > 0.85) & (z < 1.15)), z  # P is consistent with the error
    assert np.max(np.abs(err / sig)) < 5.0


def test_seed_ekf_tracks_slow_motion_inclined_field_yaw():
    """All three angles with a 60 deg inclined field (needed for a heading). The heading from
    the tilt-compensated magnetometer inherits the accelerometer tilt noise times
    tan(inclination) (1.7 deg * 1.73 = 3 deg rms); phi_mag/theta_mag are biased by 30 deg
    here but enter about 60 times weaker than the accelerometer (~0.5 deg)."""
    n = 12_000
    d = synth_attitude(n, amp=(0.15, 0.15), freq=(0.05, 0.04), yaw_amp=0.8,
                       n_I=earth_field(60.0), sig_acc=(0.305, 0.297, 0.3), seed=6)
    res = run_seed_ekf(SeedEkfConfig(), d["t"], d["gyro"], d["accel"], d["mag"])
    err = np.degrees(wrap_angle(res.x - d["angles"]))
    rms = np.sqrt(np.mean(err**2, axis=0))
    # measured over seeds 1-8: roll/pitch rms <= 1.74 deg, means -0.2 / -0.45 deg (the
    # magnetic angles' bias, attenuated), yaw rms 3.0-3.1 deg, yaw max 12-15 deg
    assert np.all(rms[:2] < 2.0), rms
    assert np.all(np.abs(err[:, :2].mean(axis=0)) < 0.7)
    assert rms[2] < 3.6, rms
    assert np.max(np.abs(err[:, 2])) < 20.0  # stays on the right branch of -sin(psi)


# --------------------------------------------------------------------------------------------
# Altitude KF (33)-(35)
# --------------------------------------------------------------------------------------------
def pressure_from_altitude(h: np.ndarray, p0: float = 101325.0) -> np.ndarray:
    return p0 * (1.0 - np.asarray(h) / 44330.0) ** 5.255  # (20)


def test_baro_conversions():
    h = np.array([0.0, 12.5, 480.0, 1500.0])
    p = pressure_from_altitude(h)
    assert max_abs(baro_to_z(p, h_ref=480.0), -(h - 480.0)) < 1e-8
    assert baro_slope(0.0) == pytest.approx(-12.01, abs=0.01)
    assert baro_r_to_m2(400.0) == pytest.approx(2.773, abs=1e-3)
    eps = 0.01  # the slope is the derivative of (20)
    fd = (pressure_from_altitude(500 + eps) - pressure_from_altitude(500 - eps)) / (2 * eps)
    assert baro_slope(500.0) == pytest.approx(fd, rel=1e-8)


def test_alt_kf_matches_filterpy():
    n = 12_000
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.015, 0.025, n))  # jittered ~50 Hz barometer
    h = 20.0 * np.sin(0.2 * t) + 3.0 * np.sin(1.3 * t)
    z = np.ascontiguousarray(baro_to_z(pressure_from_altitude(h) + 20 * rng.standard_normal(n)))
    z[rng.random(n) < 0.05] = np.nan  # missing samples: predict only
    q, r = np.array([45.0, 0.5]), baro_r_to_m2(400.0)
    x0, P0 = np.array([0.0, 1.0]), np.eye(2)
    X, PD, P = alt_kf_run(x0, P0, t, z, q, r, True)
    Xr, Pr = run_altitude_kf_filterpy(x0, P0, t, z, q, r)
    assert max_abs(X, Xr) < TOL
    assert max_abs(P, Pr) < TOL
    x, Pk = x0.copy(), P0.copy()
    for k in range(100):
        if k:
            alt_kf_predict(x, Pk, t[k] - t[k - 1], q)
        if np.isfinite(z[k]):
            alt_kf_update(x, Pk, z[k], r)
    assert max_abs(x, X[99]) < 1e-12 and max_abs(Pk, P[99]) < 1e-12


def test_alt_kf_tracks_altitude_step():
    """A 5 m climb (z: 0 -> -5 m NED) in 0.5 s at 480 m site altitude, 50 Hz barometer with
    20 Pa noise (R of (35b), 1.7 m in altitude). The seed's Q (0.5 m^2 per step on z,
    45 (m/s)^2 on z_dot) makes the KF follow the barometer closely: z settles within the
    first second after the climb and its error is about 1 m rms (raw barometer 1.7 m).
    Measured over seeds 1-10: mean error after the step within 0.1 m, normalised rms
    0.68-0.95 (P is slightly conservative), settled mean over [6, 8] s within 0.31 m; the
    mean z_dot during the climb -5.9 to -8.2 m/s (true mean over the window -7.1 m/s). The
    velocity is very noisy with the seed's Q at 50 Hz (about 6 m/s rms at rest)."""
    rate = 50.0
    n = int(20 * rate)
    rng = np.random.default_rng(8)
    t = np.arange(n) / rate
    site = 480.0
    s = np.clip((t - 5.0) / 0.5, 0.0, 1.0)
    climb = 5.0 * (3 * s**2 - 2 * s**3)  # smooth step
    p = pressure_from_altitude(site + climb) + 20.0 * rng.standard_normal(n)
    res = run_altitude_kf(AltitudeKfConfig(), t, p)
    assert res.h_ref == pytest.approx(site, abs=1.5)  # first 20 samples: 0.37 m of noise
    assert res.r_m2 == pytest.approx(400.0 / baro_slope(site) ** 2, rel=1e-3)
    z_true = -(site + climb - res.h_ref)
    after = t > 6.0
    before = (t > 1.0) & (t < 5.0)
    err = res.z - z_true
    for w in (after, before):
        assert abs(err[w].mean()) < 0.6
        zs = np.sqrt(np.mean(err[w] ** 2 / res.P_diag[w, 1]))
        assert 0.55 < zs < 1.2, zs
    rms = np.sqrt(np.mean(err[after] ** 2))
    raw = np.sqrt(np.mean((res.z_meas - z_true)[after] ** 2))
    assert rms < 1.3 and rms < 0.75 * raw, (rms, raw)
    assert abs(res.z[(t > 6.0) & (t < 8.0)].mean() - z_true[-1]) < 0.5
    # the velocity sees the climb: negative (up) during it, ~0 on average afterwards
    assert res.z_dot[(t > 5.0) & (t < 5.7)].mean() < -3.0
    assert abs(res.z_dot[after].mean()) < 0.3


# --------------------------------------------------------------------------------------------
# Full-model EKF
# --------------------------------------------------------------------------------------------
def _full_args(cfg: FullEkfConfig):
    return (np.array(cfg.q), np.array(cfg.r_acc), np.array(cfg.r_mag), cfg.inflate_scale,
            cfg.gate)


def test_full_ekf_matches_filterpy():
    n = 10_000
    d = synth_attitude(n, amp=(0.5, 0.5), yaw_rate=2 * np.pi / 20, n_I=earth_field(50.0),
                       bias=(0.03, -0.02, 0.015), a_lin=1.5, seed=12)
    accel = d["accel"].copy()
    accel[::997] *= 1.8  # a few large accelerations: gated (skipped)
    mask = np.zeros(n, dtype=np.bool_)
    mask[::5] = True  # magnetometer at 50 Hz
    cfg = FullEkfConfig()
    x0 = full_initial_state(accel[0], d["mag"][0], d["n_I"]) + 0.05
    rng = np.random.default_rng(2)
    A = rng.normal(0, 0.05, (6, 6))
    P0 = np.diag(cfg.p0) + A @ A.T
    q, ra, rm, inflate, gate = _full_args(cfg)
    X, PD, P, scale, _ = full_ekf_run(x0, P0, d["t"], d["gyro"], accel, d["mag"], mask,
                                      d["n_I"], G, q, ra, rm, inflate, gate, True)
    assert np.isinf(scale).sum() >= 8  # the gate was exercised
    assert np.nanmax(scale[np.isfinite(scale)]) > 2.0  # and the inflation
    Xr, Pr = run_full_ekf_filterpy(x0, P0, d["t"], d["gyro"], accel, d["mag"], mask,
                                   d["n_I"], G, q, ra, rm, inflate, gate)
    assert max_abs(X, Xr) < TOL
    assert max_abs(P, Pr) < TOL
    assert max_abs(PD, np.diagonal(Pr, axis1=1, axis2=2)) < TOL
    # step kernels from Python
    x, Pk, work = x0.copy(), P0.copy(), full_ekf_workspace()
    for k in range(300):
        if k:
            full_ekf_predict(x, Pk, d["gyro"][k - 1], d["t"][k] - d["t"][k - 1], q, work)
        full_ekf_update_accel(x, Pk, accel[k], G, ra, inflate, gate, work)
        if mask[k]:
            full_ekf_update_mag(x, Pk, d["mag"][k], d["n_I"], rm, work)
    assert max_abs(x, X[299]) < 1e-12 and max_abs(Pk, P[299]) < 1e-12


def _bias_scenario(seed: int, **noise) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    n = 16_000  # 1 s at rest, then 63 s of motion
    bias = np.array([0.03, -0.02, 0.015])  # (1.7, -1.1, 0.9) deg/s
    d = synth_attitude(n, amp=(np.radians(30), np.radians(30)), yaw_rate=2 * np.pi / 20,
                       n_I=earth_field(50.0), bias=bias, rest_s=1.0, seed=seed, **noise)
    mask = np.zeros(n, dtype=np.bool_)
    mask[::5] = True  # magnetometer at 50 Hz
    return d, bias, mask


def test_full_ekf_tracks_inclined_field_and_gyro_bias():
    """Roll/pitch sinusoids of 30 deg (0.11 and 0.07 Hz), yaw turning through 360 deg every
    20 s, on a 50 deg inclined field estimated (with the initial state) from the first 1 s
    at rest, as on a log; a constant gyro bias of (1.7, -1.1, 0.9) deg/s; noise: gyro
    0.01 rad/s, accelerometer 0.3 m/s^2, magnetometer 0.5 % at 50 Hz.

    Measured over seeds 21-30, from 10 s after the motion starts: angle errors 0.08-0.14 deg
    rms, at most 0.51 deg; bias error at most 1.2e-3 rad/s, its mean over the last 10 s
    below 5e-4 rad/s; inclination of the estimated field within 0.21 deg. The tolerances
    leave a factor of about 2. The sensors here are quieter than the default R, so the
    filter's P must bound the error (normalised rms below 1; measured at most 0.53)."""
    d, bias, mask = _bias_scenario(21)
    res = run_full_ekf(FullEkfConfig(init_samples=250), d["t"], d["gyro"], d["accel"],
                       d["mag"], mask, store_cov=False)
    assert abs(np.degrees(np.arcsin(res.n_I[2])) - 50.0) < 0.5
    assert max_abs(np.degrees(res.x0[:3]), np.degrees(d["angles"][0])) < 1.0
    settled = d["t"] > 11.0
    err = np.degrees(wrap_angle(res.angles - d["angles"]))[settled]
    rms = np.sqrt(np.mean(err**2, axis=0))
    assert np.all(rms < 0.3), rms
    assert np.all(np.max(np.abs(err), axis=0) < 1.0), np.max(np.abs(err), axis=0)
    b_err = res.gyro_bias[settled] - bias
    assert np.all(np.abs(b_err[-2500:].mean(axis=0)) < 1e-3), b_err[-2500:].mean(axis=0)
    assert np.all(np.max(np.abs(b_err), axis=0) < 2.5e-3)
    sig = np.degrees(np.sqrt(res.P_diag[settled, :3]))
    assert np.all(np.sqrt(np.mean((err / sig) ** 2, axis=0)) < 1.0)


def test_full_ekf_is_consistent_when_noise_matches_defaults():
    """Same motion, with the sensors as noisy as the defaults assume: accelerometer
    0.5 m/s^2 (r_acc), magnetometer 10 % of the field (r_mag), gyro 0.05 rad/s per 250 Hz
    sample, i.e. a density of 0.05^2 * 0.004 = 1e-5 rad^2/s = q_angle. Then the roll/pitch
    errors normalised by the filter's own sigma have an rms near 1 (measured 0.79-1.19 over
    seeds 21-30; yaw 0.49-1.43, as its error also depends on the field estimated from 1 s
    of noisy magnetometer; roll/pitch rms <= 0.25 deg, yaw <= 0.85 deg, bias error
    <= 3e-3 rad/s)."""
    d, bias, mask = _bias_scenario(22, sig_acc=(0.5, 0.5, 0.5), sig_mag=0.1, sig_gyro=0.05)
    res = run_full_ekf(FullEkfConfig(init_samples=250), d["t"], d["gyro"], d["accel"],
                       d["mag"], mask, store_cov=False)
    settled = d["t"] > 11.0
    err = wrap_angle(res.angles - d["angles"])[settled]
    z = np.sqrt(np.mean(err**2 / res.P_diag[settled, :3], axis=0))
    assert np.all((z[:2] > 0.65) & (z[:2] < 1.4)), z
    assert z[2] < 1.8, z
    rms = np.degrees(np.sqrt(np.mean(err**2, axis=0)))
    assert np.all(rms[:2] < 0.5) and rms[2] < 1.5, rms
    assert np.all(np.abs(res.gyro_bias[settled] - bias).max(axis=0) < 5e-3)


def test_full_ekf_accel_rule_and_earth_field():
    f = np.array([0.0, 0.0, -G])
    assert accel_r_scale(f, G, 1.0, 4.9) == 1.0
    assert accel_r_scale(f * 1.2, G, 1.0, 4.9) == pytest.approx(1.0 + (0.2 * G) ** 2)
    assert np.isinf(accel_r_scale(f * 1.6, G, 1.0, 4.9))
    assert accel_r_scale(f * 1.6, G, 0.0, 0.0) == 1.0
    d = synth_attitude(50, amp=(0.2, -0.3), psi0=2.0, n_I=earth_field(64.0, 5.0),
                       sig_gyro=0.0, sig_acc=(0, 0, 0), sig_mag=0.0)
    n_I = estimate_earth_field(d["f_true"][:1], d["m_true"][:1], np.radians(5.0))
    assert max_abs(n_I, d["n_I"]) < 1e-12
    x0 = full_initial_state(d["f_true"][0], d["m_true"][0], n_I)
    assert max_abs(x0[:3], d["angles"][0]) < 1e-12


@njit(cache=True)
def _closed_loop_like(gyro, accel, mag, baro_z, dt, n_I, qp, rp, qf, ra, rm, qa, r_alt):
    """What the simulator does: call the step kernels from inside an njit loop."""
    x = np.zeros(3)
    P = np.eye(3) * 0.1
    xf = np.zeros(6)
    Pf = np.eye(6) * 0.01
    xa = np.zeros(2)
    Pa = np.eye(2)
    work = np.zeros((8, 6))
    y = np.empty(8)
    from_seed = np.empty((gyro.shape[0], 3))
    for k in range(gyro.shape[0]):
        if k:
            seed_ekf_predict(x, P, gyro[k - 1], dt, qp)
            full_ekf_predict(xf, Pf, gyro[k - 1], dt, qf, work)
            alt_kf_predict(xa, Pa, dt, qa)
        seed_measurement_into(y, accel[k], gyro[k], mag[k], np.eye(3), 0.0, 9.81)
        seed_ekf_update(x, P, y, rp)
        full_ekf_update_accel(xf, Pf, accel[k], 9.81, ra, 1.0, 4.9, work)
        full_ekf_update_mag(xf, Pf, mag[k], n_I, rm, work)
        alt_kf_update(xa, Pa, baro_z[k], r_alt)
        from_seed[k] = x
    return from_seed, xf, xa


def test_step_kernels_callable_from_njit():
    n = 2_000
    d = synth_attitude(n, amp=(0.1, 0.1), n_I=earth_field(60.0), seed=3)
    pc, fc = SeedEkfConfig(), FullEkfConfig()
    baro_z = np.full(n, -2.0)
    xp, xf, xa = _closed_loop_like(
        d["gyro"], d["accel"], d["mag"], baro_z, DT, d["n_I"], np.array(pc.q),
        np.array(pc.r), np.array(fc.q), np.array(fc.r_acc), np.array(fc.r_mag),
        np.array([45.0, 0.5]), 2.77)
    y = seed_measurements(d["accel"], d["gyro"], d["mag"])
    X, _, _ = seed_ekf_run(np.zeros(3), np.eye(3) * 0.1, d["t"], d["gyro"], y,
                            np.array(pc.q), np.array(pc.r), G, False)
    assert max_abs(xp, X) < 1e-12
    assert abs(xa[1] + 2.0) < 1e-6
    assert max_abs(wrap_angle(xf[:3] - d["angles"][-1]), 0.0) < math.radians(2.0)
