"""Throughput of the estimator kernels (analysis.estimators), compile time excluded.

``run(quick)`` returns samples per second of the offline reruns (full covariances stored, as
the default API does) and the speed-up of the seed EKF kernel over filterpy's
ExtendedKalmanFilter on the same data. Run: ``python -m bench.estimators [--quick]``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from analysis.estimators import seed_measurements
from analysis.estimators.altitude_kf import alt_kf_run, baro_r_to_m2, baro_to_z
from analysis.estimators.full_ekf import FullEkfConfig, full_ekf_run
from analysis.estimators.reference import run_full_ekf_filterpy, run_seed_ekf_filterpy
from analysis.estimators.seed_ekf import SeedEkfConfig, seed_ekf_run
from analysis.model.airframe import GRAVITY_M_S2

DT = 0.004  # 250 Hz IMU


def _imu(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Synthetic IMU samples of a vehicle rotating in place (exact kinematics plus noise)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    phi = 0.3 * np.sin(2 * np.pi * 0.11 * t)
    theta = 0.3 * np.sin(2 * np.pi * 0.07 * t + 0.7)
    psi = 0.2 * t
    dphi = 0.3 * 2 * np.pi * 0.11 * np.cos(2 * np.pi * 0.11 * t)
    dtheta = 0.3 * 2 * np.pi * 0.07 * np.cos(2 * np.pi * 0.07 * t + 0.7)
    dpsi = np.full(n, 0.2)
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    sp, cp = np.sin(psi), np.cos(psi)
    gyro = np.stack([dphi - st * dpsi, cf * dtheta + sf * ct * dpsi,
                     -sf * dtheta + cf * ct * dpsi], axis=1)
    # rows of S^T: S^T v for v = (0, 0, -g) and the unit field n_I
    S = np.empty((n, 3, 3))
    S[:, 0, 0], S[:, 0, 1], S[:, 0, 2] = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    S[:, 1, 0], S[:, 1, 1], S[:, 1, 2] = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    S[:, 2, 0], S[:, 2, 1], S[:, 2, 2] = -st, ct * sf, ct * cf
    inc = np.radians(60.0)
    n_I = np.array([np.cos(inc), 0.0, np.sin(inc)])
    accel = np.einsum("nij,i->nj", S, np.array([0.0, 0.0, -GRAVITY_M_S2]))
    mag = 0.5 * np.einsum("nij,i->nj", S, n_I)
    return {
        "t": t,
        "gyro": gyro + 0.01 * rng.standard_normal((n, 3)),
        "accel": accel + 0.3 * rng.standard_normal((n, 3)),
        "mag": mag + 0.005 * rng.standard_normal((n, 3)),
        "n_I": n_I,
    }


def _best_rate(fn, n: int, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def run(quick: bool = False) -> dict[str, float]:
    """Measure the kernels. quick: 2e5 samples instead of 1e6 (filterpy subset 5,000)."""
    n = 200_000 if quick else 1_000_000
    n_fp = 5_000 if quick else 20_000
    repeats = 2 if quick else 3
    d = _imu(n)
    t, gyro, accel, mag = d["t"], d["gyro"], d["accel"], d["mag"]
    out: dict[str, float] = {"n_samples": float(n), "n_filterpy": float(n_fp)}

    # --- seed EKF (29)-(32) ---
    pc = SeedEkfConfig()
    q, r = np.array(pc.q), np.array(pc.r)
    x0, P0 = np.zeros(3), np.diag(pc.p0)
    y = seed_measurements(accel, gyro, mag)
    seed_ekf_run(x0, P0, t[:10], gyro[:10], y[:10], q, r, GRAVITY_M_S2, True)  # warm up
    seed_ekf_run(x0, P0, t[:10], gyro[:10], y[:10], q, r, GRAVITY_M_S2, False)
    rate = _best_rate(
        lambda: seed_ekf_run(x0, P0, t, gyro, y, q, r, GRAVITY_M_S2, True), n, repeats)
    out["ekf_samples_per_s"] = rate
    out["ekf_samples_per_s_diag_only"] = _best_rate(
        lambda: seed_ekf_run(x0, P0, t, gyro, y, q, r, GRAVITY_M_S2, False), n, repeats)
    out["ekf_measurement_build_samples_per_s"] = _best_rate(
        lambda: seed_measurements(accel, gyro, mag), n, repeats)
    fp_rate = _best_rate(
        lambda: run_seed_ekf_filterpy(x0, P0, t[:n_fp], gyro[:n_fp], y[:n_fp], q, r),
        n_fp, 1)
    out["ekf_filterpy_samples_per_s"] = fp_rate
    out["ekf_speedup_vs_filterpy"] = rate / fp_rate

    # --- full EKF ---
    fc = FullEkfConfig()
    mask = np.zeros(n, dtype=np.bool_)
    mask[::5] = True  # magnetometer at 50 Hz
    args = (np.zeros(6), np.diag(fc.p0))
    rest = (d["n_I"], GRAVITY_M_S2, np.array(fc.q), np.array(fc.r_acc), np.array(fc.r_mag),
            fc.inflate_scale, fc.gate)
    full_ekf_run(*args, t[:10], gyro[:10], accel[:10], mag[:10], mask[:10], *rest, True)
    full_ekf_run(*args, t[:10], gyro[:10], accel[:10], mag[:10], mask[:10], *rest, False)
    full_rate = _best_rate(
        lambda: full_ekf_run(*args, t, gyro, accel, mag, mask, *rest, True), n, repeats)
    out["ekf_full_samples_per_s"] = full_rate
    out["ekf_full_samples_per_s_diag_only"] = _best_rate(
        lambda: full_ekf_run(*args, t, gyro, accel, mag, mask, *rest, False), n, repeats)
    n_ffp = n_fp // 4
    ffp_rate = _best_rate(
        lambda: run_full_ekf_filterpy(*args, t[:n_ffp], gyro[:n_ffp], accel[:n_ffp],
                                      mag[:n_ffp], mask[:n_ffp], *rest), n_ffp, 1)
    out["ekf_full_filterpy_samples_per_s"] = ffp_rate
    out["ekf_full_speedup_vs_filterpy"] = full_rate / ffp_rate

    # --- altitude KF (33)-(35), barometer at the IMU rate for the count ---
    rng = np.random.default_rng(1)
    pressure = 101325.0 * (1.0 - 10.0 * np.sin(0.1 * t) / 44330.0) ** 5.255
    pressure = pressure + 20.0 * rng.standard_normal(n)
    z = np.ascontiguousarray(baro_to_z(pressure, h_ref=0.0))
    qa, ra = np.array([45.0, 0.5]), baro_r_to_m2(400.0)
    xa, Pa = np.array([0.0, z[0]]), np.eye(2)
    alt_kf_run(xa, Pa, t[:10], z[:10], qa, ra, True)
    out["altkf_samples_per_s"] = _best_rate(
        lambda: alt_kf_run(xa, Pa, t, z, qa, ra, True), n, repeats)
    return out


if __name__ == "__main__":
    for key, value in run(quick="--quick" in sys.argv).items():
        print(f"{key:40s} {value:14.1f}")
