"""The full EKF rerun on real PX4 logs, against PX4's own attitude estimate.

The logs live in ``../shared/flights/ulog/`` beside the clone (never in the repository); the
tests that need them are marked ``reallogs`` and skip only when that folder is absent. They
are read by the product's reader (:func:`replay.formats.reader.open_log`);
:func:`load_px4_log` turns the :class:`~flightdata.flight.Flight` into the arrays
:func:`analysis.estimators.full_ekf.run_full_ekf` takes.

What the figures mean. PX4's ``vehicle_attitude`` is PX4's estimate, not the truth: on the
SITL logs it can be compared with the simulator's ground truth, and on
6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg it is 1.7 deg off in pitch while the rerun is within
0.1 deg of the truth. On quadrotor_local.ulg (no GNSS fix: PX4 dead-reckons, its horizontal
velocity is flagged invalid and drifts to 18 m/s) PX4's tilt and the accelerometer's
long-term gravity direction differ by 1-2.5 deg in the second half of the flight; a filter
that takes the accelerometer as gravity at ~1 s cannot follow PX4 there to 1 deg (see
``test_quadrotor_local_gap_to_px4``); weighted as in flight while the rotors spin
(full_ekf module docstring) the rerun is within 0.8 deg.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from analysis.estimators.aiding import (
    hold_onto,
    linear_accel_from_velocity,
    monotonic,
)
from analysis.estimators.attitude_compare import (
    AttitudeErrors,
    attitude_rmse,
    interp_quaternions,
)
from analysis.estimators.full_ekf import (
    FullEkfConfig,
    FullEkfResult,
    full_ekf_run,
    full_ekf_workspace,
    full_initial_state,
    run_full_ekf,
)
from analysis.estimators.full_ekf_updates import (
    full_ekf_update_accel,
    full_ekf_update_accel_aided,
)
from analysis.estimators.reference import FullEkfFilterpy, body_hx, body_jacobian, dcm
from analysis.model.frames import quaternion_to_euler as quat_to_euler_zyx
from replay.formats.reader import open_log
from tests.helpers import flight_path

G = 9.81

# Local-position velocity is PX4's smoothed output (sample-to-sample noise <= 0.02 m/s on
# these logs, from second differences); raw GNSS velocity is noisier: the receiver's own
# speed accuracy (s_variance_m_s) is used, 0.1 m/s where it reports none.
SIGMA_LOCAL_POSITION = 0.02
SIGMA_GNSS = 0.1
MIN_VELOCITY_RATE_HZ = 2.0


# --------------------------------------------------------------------------------------------
# Flight -> arrays
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LogInputs:
    """A PX4 log as estimator inputs, times in s from the first IMU sample.

    t, gyro (rad/s), accel (m/s^2, specific force) (N, 3) from the flight's imu; mag (N, 3)
    (gauss) held on the IMU times with mag_mask the fresh samples, or None; att_t, att_q:
    PX4's vehicle_attitude (q = [w x y z], body FRD -> NED); velocity_t, velocity_ned,
    velocity_valid: the NED velocity used for aiding, or None (velocity_source names it);
    declination_rad: PX4's EKF2_MAG_DECL (0 if absent); truth_t, truth_q: the simulator's
    vehicle_attitude_groundtruth (SITL only) or None; notes: the reader's warnings and what
    the choice of velocity noticed."""

    name: str
    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    mag: np.ndarray | None
    mag_mask: np.ndarray | None
    mag_source: str | None
    att_t: np.ndarray
    att_q: np.ndarray
    velocity_t: np.ndarray | None
    velocity_ned: np.ndarray | None
    velocity_valid: np.ndarray | None
    velocity_source: str | None
    velocity_sigma: float
    declination_rad: float
    truth_t: np.ndarray | None
    truth_q: np.ndarray | None
    notes: tuple[str, ...]

    @property
    def imu_rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t)))


def _rate(t: np.ndarray) -> float:
    return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else 0.0


def load_px4_log(path: Path | str) -> LogInputs:
    """The estimator inputs of a PX4 ULog, read by the product's reader
    (:func:`replay.formats.reader.open_log`, whose :class:`~flightdata.flight.Flight` has
    already put every topic in time order without repeated stamps, the accelerometer on the
    gyro's times, the magnetometer from vehicle_magnetometer or old sensor_combined).

    IMU: the flight's imu (sensor_combined instance 0), rows with a finite gyro and
    accelerometer. Magnetometer: the flight's mag unless read from sensor_mag (raw, not
    calibrated), placed on the IMU times with :func:`hold_onto`. Velocity:
    local_position (vx, vy, vz) where both v_xy_valid and v_z_valid are set, else the gps
    topic's vn/ve/vd from vehicle_gps_position where vel_valid and a 3D fix, at >= 2 Hz; None
    if neither. PX4's ax/ay/az are not used: they are PX4's attitude applied to the
    accelerometer, so fusing them would copy PX4's tilt into the rerun."""
    path = Path(path)
    flight = open_log(path)
    if "imu" not in flight.topics:
        raise ValueError(f"{path.name}: no IMU in the flight ({'; '.join(flight.warnings)})")
    if "attitude_quaternion" not in flight.topics:
        raise ValueError(f"{path.name}: no vehicle_attitude in the log")
    notes = list(flight.warnings)

    def xyz(topic: str, *names: str) -> np.ndarray:
        return np.column_stack([flight.column(topic, n) for n in names])

    t_imu = flight.column("imu", "t")
    gyro = xyz("imu", "gyro_x", "gyro_y", "gyro_z")
    accel = xyz("imu", "accel_x", "accel_y", "accel_z")
    finite = np.all(np.isfinite(gyro), axis=1) & np.all(np.isfinite(accel), axis=1)
    t_imu, gyro, accel = t_imu[finite], gyro[finite], accel[finite]
    t0 = t_imu[0]
    t = t_imu - t0

    mag = mag_mask = mag_source = None
    if "mag" in flight.topics and flight.sources.get("mag") != "sensor_mag":
        m = xyz("mag", "mag_x", "mag_y", "mag_z")
        good = np.all(np.isfinite(m), axis=1) & (np.linalg.norm(np.nan_to_num(m), axis=1) > 0)
        if good.any():
            mag, mag_mask = hold_onto(t, flight.column("mag", "t")[good] - t0, m[good])
            mag_source = flight.sources["mag"]
    att_t = flight.column("attitude_quaternion", "t") - t0
    att_q = xyz("attitude_quaternion", "q_w", "q_x", "q_y", "q_z")

    vel_t = vel = vel_ok = vel_source = None
    sigma = SIGMA_LOCAL_POSITION
    if flight.has("local_position", "vx", "vy", "vz"):
        v = xyz("local_position", "vx", "vy", "vz")
        ok = np.all(np.isfinite(v), axis=1)
        for key in ("v_xy_valid", "v_z_valid"):
            if flight.has("local_position", key):
                ok &= flight.column("local_position", key) > 0
        if ok.any():
            vel_t, vel, vel_ok = flight.column("local_position", "t") - t0, v, ok
            vel_source = "vehicle_local_position"
        else:
            notes.append("vehicle_local_position: horizontal velocity never valid (vx, vy "
                         f"reach {np.nanmax(np.abs(v[:, :2])):.1f} m/s, dead reckoning)")
    if (vel_source is None and flight.sources.get("gps") == "vehicle_gps_position"
            and flight.has("gps", "vn", "ve", "vd")):
        tg = flight.column("gps", "t") - t0
        v = xyz("gps", "vn", "ve", "vd")
        ok = (flight.column("gps", "vel_valid") > 0) & (flight.column("gps", "fix_type") >= 3)
        rate = _rate(tg[ok]) if ok.sum() > 2 else 0.0
        if rate >= MIN_VELOCITY_RATE_HZ:
            vel_t, vel, vel_ok, vel_source = tg, v, ok, "vehicle_gps_position"
            # the receiver's own speed accuracy where it reports one
            s_ok = flight.column("gps", "speed_accuracy_m_s")[ok]
            sigma = float(np.median(s_ok)) if np.any(s_ok > 0) else SIGMA_GNSS
        elif ok.any():
            notes.append(f"vehicle_gps_position: valid velocity at {rate:.1f} Hz only")
    decl = flight.parameters.get("EKF2_MAG_DECL")
    truth_t = truth_q = None
    if flight.has("truth", "q_w"):
        truth_t = flight.column("truth", "t") - t0
        truth_q = xyz("truth", "q_w", "q_x", "q_y", "q_z")
    return LogInputs(
        name=path.name, t=t, gyro=gyro, accel=accel, mag=mag, mag_mask=mag_mask,
        mag_source=mag_source, att_t=att_t, att_q=att_q, velocity_t=vel_t, velocity_ned=vel,
        velocity_valid=vel_ok, velocity_source=vel_source, velocity_sigma=sigma,
        declination_rad=math.radians(decl) if decl is not None else 0.0,
        truth_t=truth_t, truth_q=truth_q, notes=tuple(notes))


def rerun(log: LogInputs, aided: bool = True, use_mag: bool = True,
          config: FullEkfConfig | None = None) -> FullEkfResult:
    """The full EKF on a log with the shared defaults (declination from the log)."""
    cfg = replace(config or FullEkfConfig(), declination_rad=log.declination_rad)
    kw: dict = {}
    if aided and log.velocity_ned is not None:
        kw = dict(velocity_t=log.velocity_t, velocity_ned=log.velocity_ned,
                  velocity_valid=log.velocity_valid, velocity_sigma=log.velocity_sigma)
    return run_full_ekf(cfg, log.t, log.gyro, log.accel, log.mag if use_mag else None,
                        log.mag_mask if use_mag else None, store_cov=False,
                        gyro_interval_mean=True, **kw)


def vs_px4(log: LogInputs, res: FullEkfResult) -> AttitudeErrors:
    return attitude_rmse(res.t, res.angles, log.att_t, log.att_q)


@functools.cache
def _log(name: str) -> LogInputs:
    return load_px4_log(flight_path(f"ulog/{name}"))


@functools.cache
def _rerun(name: str, aided: bool = True) -> FullEkfResult:
    return rerun(_log(name), aided=aided)


# --------------------------------------------------------------------------------------------
# Kernels and helpers (no logs needed)
# --------------------------------------------------------------------------------------------
def _synthetic(n: int = 4000, seed: int = 5) -> dict[str, np.ndarray]:
    """A vehicle swinging in roll/pitch while accelerating horizontally (a_N = 2 sin(0.6 t)),
    yaw turning; exact specific force S^T (a - g_NED), field on a 60 deg dip, small noise."""
    rng = np.random.default_rng(seed)
    dt = 0.004
    t = np.arange(n) * dt
    phi, theta = 0.3 * np.sin(0.7 * t), 0.25 * np.sin(0.5 * t + 0.4)
    psi = 0.2 + 0.3 * t
    dphi, dtheta, dpsi = 0.21 * np.cos(0.7 * t), 0.125 * np.cos(0.5 * t + 0.4), 0.3 + 0 * t
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    omega = np.stack([dphi - st * dpsi, cf * dtheta + sf * ct * dpsi,
                      -sf * dtheta + cf * ct * dpsi], axis=1)
    S = np.stack([dcm(a, b, c) for a, b, c in zip(phi, theta, psi, strict=True)])
    a_ned = np.zeros((n, 3))
    a_ned[:, 0] = 2.0 * np.sin(0.6 * t)
    a_ned[:, 1] = 1.0 * np.cos(0.9 * t)
    v_ned = np.stack([-2.0 / 0.6 * np.cos(0.6 * t), 1.0 / 0.9 * np.sin(0.9 * t), 0 * t], axis=1)
    f = np.einsum("nij,ni->nj", S, a_ned - np.array([0.0, 0.0, G]))
    inc = math.radians(60.0)
    n_I = np.array([math.cos(inc), 0.0, math.sin(inc)])
    m = np.einsum("nij,i->nj", S, n_I)
    return {"t": t, "angles": np.stack([phi, theta, psi], axis=1),
            "gyro": omega + 0.002 * rng.standard_normal((n, 3)),
            "accel": f + 0.05 * rng.standard_normal((n, 3)),
            "mag": m + 0.002 * rng.standard_normal((n, 3)), "a_ned": a_ned, "v_ned": v_ned,
            "n_I": n_I}


def test_aided_accel_update_matches_filterpy_and_reduces_to_plain():
    d = _synthetic(300)
    cfg = FullEkfConfig()
    rng = np.random.default_rng(1)
    x0 = full_initial_state(d["accel"][0], d["mag"][0], d["n_I"]) + 0.03
    A = rng.normal(0, 0.05, (6, 6))
    P0 = np.diag(cfg.p0) + A @ A.T
    r = np.array([0.7, 0.9, 1.1])
    work = full_ekf_workspace()
    for k in (0, 50, 299):
        x, P = x0.copy(), P0.copy()
        s = full_ekf_update_accel_aided(x, P, d["accel"][k], d["a_ned"][k], G, r, 0.0, 0.0,
                                        work)
        assert s == 1.0
        kf = FullEkfFilterpy(x0, P0, d["n_I"], G)
        n = d["a_ned"][k] - np.array([0.0, 0.0, G])
        kf.update(d["accel"][k], body_jacobian, body_hx, R=np.diag(r), args=(n,), hx_args=(n,))
        assert np.max(np.abs(x - kf.x)) < 1e-9 and np.max(np.abs(P - kf.P)) < 1e-9
        # a = 0: exactly the plain update, scale rule included
        xa, Pa, xb, Pb = x0.copy(), P0.copy(), x0.copy(), P0.copy()
        sa = full_ekf_update_accel_aided(xa, Pa, d["accel"][k] * 1.1, np.zeros(3), G, r,
                                         1.0, 4.9, work)
        sb = full_ekf_update_accel(xb, Pb, d["accel"][k] * 1.1, G, r, 1.0, 4.9, work)
        assert sa == sb and np.array_equal(xa, xb) and np.array_equal(Pa, Pb)


@njit(cache=True)
def _aided_loop(x, P, accel, a_ned, r):
    work = np.zeros((8, 6))
    for k in range(accel.shape[0]):
        full_ekf_update_accel_aided(x, P, accel[k], a_ned[k], 9.81, r, 0.0, 0.0, work)
    return x


def test_aided_kernel_callable_from_njit():
    d = _synthetic(100)
    x = full_initial_state(d["accel"][0], d["mag"][0], d["n_I"])
    out = _aided_loop(x.copy(), np.diag(FullEkfConfig().p0), d["accel"], d["a_ned"],
                      np.ones(3))
    assert np.all(np.isfinite(out))


def test_run_without_aiding_equals_plain_kernel():
    d = _synthetic()
    cfg = FullEkfConfig()
    mask = np.zeros(len(d["t"]), dtype=np.bool_)
    mask[::5] = True
    res = run_full_ekf(cfg, d["t"], d["gyro"], d["accel"], d["mag"], mask)
    X, PD, P, scale, _ = full_ekf_run(
        res.x0, np.diag(cfg.p0), d["t"], d["gyro"], d["accel"], d["mag"], mask, res.n_I, G,
        np.array(cfg.q), np.array(cfg.r_acc), np.array(cfg.r_mag), cfg.inflate_scale, cfg.gate,
        True)
    assert np.array_equal(res.x, X) and np.array_equal(res.P, P)
    assert np.array_equal(res.accel_r_scale, scale)
    assert res.inputs_used == ("gyro", "accel", "mag") and res.aided is None and res.gaps == 0


def test_aiding_takes_out_linear_acceleration():
    """Swinging +-17 deg with up to 2.2 m/s^2 of horizontal acceleration: the plain update
    tilts by up to ~|a|/g; given the velocity (10 Hz, 2 cm/s noise) the rerun is within 0.2 deg
    rms of the truth; without the magnetometer it still is (yaw from the aided
    accelerometer)."""
    d = _synthetic(15000)
    rng = np.random.default_rng(3)
    mask = np.zeros(len(d["t"]), dtype=np.bool_)
    mask[::5] = True
    tv = d["t"][::25]
    vv = d["v_ned"][::25] + 0.02 * rng.standard_normal((len(tv), 3))
    cfg = FullEkfConfig(n_I=tuple(d["n_I"]))
    plain = run_full_ekf(cfg, d["t"], d["gyro"], d["accel"], d["mag"], mask, store_cov=False)
    aided = run_full_ekf(cfg, d["t"], d["gyro"], d["accel"], d["mag"], mask, store_cov=False,
                         velocity_t=tv, velocity_ned=vv)
    settled = d["t"] > 5.0

    def rms(res: FullEkfResult) -> np.ndarray:
        e = np.degrees(res.angles[settled] - d["angles"][settled])
        return np.sqrt(np.mean(e**2, axis=0))

    assert aided.inputs_used == ("gyro", "accel", "mag", "velocity")
    assert aided.aided_fraction > 0.98
    assert np.all(rms(plain)[:2] > 1.5), rms(plain)
    assert np.all(rms(aided)[:2] < 0.2), rms(aided)
    exact = run_full_ekf(cfg, d["t"], d["gyro"], d["accel"], d["mag"], mask, store_cov=False,
                         linear_accel_ned=d["a_ned"])
    assert exact.inputs_used == ("gyro", "accel", "mag", "linear_accel")
    assert np.all(rms(exact)[:2] < 0.1), rms(exact)
    no_mag = run_full_ekf(replace(cfg, x0=tuple(aided.x0)), d["t"], d["gyro"], d["accel"],
                          None, store_cov=False, velocity_t=tv, velocity_ned=vv)
    assert no_mag.inputs_used == ("gyro", "accel", "velocity")
    assert np.all(rms(no_mag) < 0.5), rms(no_mag)


def test_linear_accel_from_velocity_zero_lag_and_gaps():
    tv = np.arange(0.0, 20.0, 0.1)
    v = np.stack([np.sin(tv), 2.0 * tv, 0.0 * tv], axis=1)
    valid = ~((tv > 8.0) & (tv < 9.0))  # an invalid stretch
    t = np.arange(0.0, 20.0, 0.005)
    la = linear_accel_from_velocity(tv, v, t, valid, window_s=0.5, sigma_v=0.02)
    inside = la.mask & (t > 1.0) & (t < 19.0) & ((t < 7.7) | (t > 9.3))  # full windows
    assert abs(la.fraction - 0.945) < 0.01  # 1 s invalid, the last 0.1 s beyond the data
    assert not la.mask[(t > 8.2) & (t < 8.8)].any()
    # the slope over +-0.25 s of sin is cos * sin(x)/x-like: no lag, < 1.1 % amplitude loss
    assert np.max(np.abs(la.a[inside, 0] - np.cos(t[inside]))) < 0.03
    assert np.max(np.abs(la.a[inside, 1] - 2.0)) < 1e-9
    assert np.all(la.var[inside] > 0)
    shifted = linear_accel_from_velocity(tv, v, t, valid, window_s=0.5, delay_s=0.1)
    k = np.flatnonzero(inside & shifted.mask)
    assert np.max(np.abs(shifted.a[k, 0] - np.cos(t[k] + 0.1))) < 0.03


def test_time_helpers():
    t, a = monotonic(np.array([3, 1, 2, 2, 5, 4]), np.array([30, 10, 20, 21, 50, 40]))
    assert t.tolist() == [1, 2, 3, 4, 5] and a.tolist() == [10, 20, 30, 40, 50]
    v, fresh = hold_onto(np.array([0.0, 1.0, 2.0, 3.0]), np.array([0.5, 0.9, 2.0]),
                         np.array([[1.0], [2.0], [3.0]]))
    assert fresh.tolist() == [False, True, True, False]
    assert v[:, 0].tolist() == [0.0, 2.0, 3.0, 3.0]


def test_quaternion_helpers():
    e = np.array([[0.3, -0.2, 2.5]])
    S = dcm(*e[0])
    # quaternion of S (body -> NED), w > 0
    w = math.sqrt(1.0 + np.trace(S)) / 2.0
    q = np.array([[w, (S[2, 1] - S[1, 2]) / (4 * w), (S[0, 2] - S[2, 0]) / (4 * w),
                   (S[1, 0] - S[0, 1]) / (4 * w)]])
    assert np.max(np.abs(quat_to_euler_zyx(q) - e)) < 1e-12
    qq = interp_quaternions(np.array([0.0, 1.0]), np.vstack([q, -q]), np.array([0.5]))
    assert np.max(np.abs(quat_to_euler_zyx(qq) - e)) < 1e-12  # sign flip handled


def test_gaps_reset_and_count():
    """A 30 s hole in the log: not predicted over; the attitude is re-acquired (roll/pitch
    within 0.5 deg of the run without the hole 2 s later)."""
    d = _synthetic(3000)
    t = d["t"].copy()
    t[1000:] += 30.0
    cfg = FullEkfConfig(n_I=tuple(d["n_I"]))
    kw = dict(velocity_ned=d["v_ned"][::25], store_cov=False)
    res = run_full_ekf(cfg, t, d["gyro"], d["accel"], d["mag"], velocity_t=t[::25], **kw)
    ref = run_full_ekf(cfg, d["t"], d["gyro"], d["accel"], d["mag"], velocity_t=d["t"][::25],
                       **kw)
    assert res.gaps == 1 and ref.gaps == 0 and np.all(np.isfinite(res.x))
    assert np.all(np.abs(np.degrees(res.angles[-1, :2] - ref.angles[-1, :2])) < 0.5)


# --------------------------------------------------------------------------------------------
# Real logs
# --------------------------------------------------------------------------------------------
# Roll and pitch RMSE <= 1 deg against PX4, with the inputs each log offers (shared defaults,
# no per-log tuning). Measured (roll, pitch) deg, aided where a velocity is valid:
TARGET_LOGS = {
    "sample_log_small.ulg": (0.07, 0.07),  # 6.5 s hop; GNSS velocity too poor (0.58 m/s)
    "14_19_29.ulg": (0.05, 0.08),  # SITL, local-position velocity 70 % of the time
    "sample.ulg": (0.03, 0.08),  # bench, moved by hand, no velocity
    "sample_unordered.ulg": (0.03, 0.08),  # sample.ulg with a backward stamp
    "sample_appended_multiple.ulg": (0.04, 0.01),  # bench, appended data
    "sample_px4_events.ulg": (0.04, 0.03),  # SITL, epoch stamps, velocity 69 %
    "corrupt_unregistered_msg_id.ulg": (0.24, 0.55),  # real flight, velocity 99 %
    "corrupt_actuator_armed_wrong_size.ulg": (0.90, 0.74),  # real, 12 s compared, no velocity,
    # in flight (rotor vibration) 25 % of the samples: 0.19 / 0.74 (0.37 / 0.65 without)
}


@pytest.mark.reallogs
@pytest.mark.parametrize("name", list(TARGET_LOGS))
def test_rerun_within_one_degree_of_px4(name):
    log = _log(name)
    err = vs_px4(log, _rerun(name))
    assert err.roll <= 1.0 and err.pitch <= 1.0, (name, err.rmse_deg)
    expected = TARGET_LOGS[name]
    assert err.roll <= expected[0] + 0.1 and err.pitch <= expected[1] + 0.1, err.rmse_deg


@pytest.mark.reallogs
def test_aiding_makes_the_difference_on_a_real_flight():
    """corrupt_unregistered_msg_id.ulg: a real 95 s flight (FMU-V6XRT) with a valid
    local-position velocity and accelerations up to ~3 m/s^2: 2-4 deg from PX4 on the
    accelerometer alone (3.7 / 3.2 taken as gravity throughout, 2.1 / 1.8 with the in-flight
    weighting of the unaided accelerometer), within 1 deg with the velocity."""
    name = "corrupt_unregistered_msg_id.ulg"
    log = _log(name)
    aided, plain = _rerun(name, True), _rerun(name, False)
    assert "velocity" in aided.inputs_used and aided.aided_fraction > 0.95
    assert plain.inputs_used == ("gyro", "accel", "mag")
    e_aided, e_plain = vs_px4(log, aided), vs_px4(log, plain)
    assert min(e_plain.roll, e_plain.pitch) > 1.5, e_plain.rmse_deg
    assert max(e_aided.roll, e_aided.pitch) < 1.0, e_aided.rmse_deg


@pytest.mark.reallogs
def test_quadrotor_local_within_one_degree():
    """Unaided, in flight (rotor vibration) the accelerometer is weighted with r_acc_flight
    (full_ekf module docstring): 0.79 / 0.63 deg from PX4 (1.18 / 1.38 with r_acc
    throughout); without the rule the 1 deg target is missed."""
    log = _log("quadrotor_local.ulg")
    res = _rerun("quadrotor_local.ulg")
    assert res.in_flight is not None and 0.85 < res.in_flight.mean() < 0.95
    assert not res.in_flight[log.t < 5.5].any()  # motors off on the ground: r_acc as before
    err = vs_px4(log, res)
    assert err.roll <= 1.0 and err.pitch <= 1.0, err.rmse_deg
    off = rerun(log, config=FullEkfConfig(flight_vibration=0.0))
    e_off = vs_px4(log, off)
    assert e_off.roll > 1.0 and e_off.pitch > 1.0, e_off.rmse_deg


@pytest.mark.reallogs
def test_quadrotor_local_gap_to_px4():
    """quadrotor_local.ulg: no valid velocity (v_xy_valid never set, no GNSS fix), so the rerun
    is unaided: 0.79 / 0.63 deg from PX4 with the in-flight accelerometer weighting, 1.18 /
    1.38 without it (regression bounds below; ``test_quadrotor_local_within_one_degree``).

    Why PX4 and the accelerometer part there. On the ground, motors off (0.5-5.5 s), the
    rerun sits on the accelerometer's tilt, which differs from PX4 by PX4's learned
    accelerometer bias (estimator_sensor_bias (-0.073, -0.091) m/s^2, i.e. (0.53, -0.43) deg).
    When the motors spin up on the ground (6-11 s) the accelerometer's pitch moves by 0.45 deg
    while the gyro turns by under 0.1 deg: a motor-induced accelerometer offset, which
    PX4's gyro-dominated estimate (gravity fused with EKF2_GRAV_NOISE = 1 on the unit
    vector, a time constant of about a minute) does not follow. In flight the two part by
    1-2.5 deg."""
    log = _log("quadrotor_local.ulg")
    assert log.velocity_ned is None
    assert any("never valid" in s for s in log.notes)
    res = _rerun("quadrotor_local.ulg")
    assert res.inputs_used == ("gyro", "accel", "mag")
    err = vs_px4(log, res)
    assert err.roll < 0.9 and err.pitch < 0.75, err.rmse_deg
    t = log.t
    ref = quat_to_euler_zyx(interp_quaternions(log.att_t, log.att_q, t))
    off = (t > 0.5) & (t < 5.5)
    d_off = np.degrees(np.mean(res.angles[off, :2] - ref[off, :2], axis=0))
    assert np.all(np.abs(d_off - [0.53, -0.43]) < 0.1), d_off

    def accel_pitch(a: float, b: float) -> float:
        f = log.accel[(t > a) & (t < b)].mean(axis=0)
        return math.degrees(math.atan2(f[0], math.hypot(f[1], f[2])))

    spin = (t >= 5.5) & (t <= 11.0)
    gyro_pitch = np.degrees(np.sum((log.gyro[spin, 1] - log.gyro[off, 1].mean())
                                   * np.diff(t, prepend=t[0])[spin]))
    assert accel_pitch(10.5, 11.5) - accel_pitch(5.0, 6.0) > 0.3
    assert abs(gyro_pitch) < 0.1


@pytest.mark.reallogs
def test_px4_is_not_the_truth_on_sitl():
    """The SITL logs carry the simulator's attitude: there the rerun is closer to the truth
    than PX4 is on 6ba1abc7 (PX4 1.7 deg off in pitch on the ground), and within 0.2 deg of it
    on 14_19_29."""
    for name, ours_max, px4_min in (("6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg", 0.2, 1.5),
                                    ("14_19_29.ulg", 0.2, 0.0)):
        log = _log(name)
        assert log.truth_t is not None
        res = _rerun(name)
        ours = attitude_rmse(res.t, res.angles, log.truth_t, log.truth_q)
        px4 = attitude_rmse(log.att_t, quat_to_euler_zyx(log.att_q), log.truth_t, log.truth_q)
        assert max(ours.roll, ours.pitch) < ours_max, (name, ours.rmse_deg)
        assert max(px4.roll, px4.pitch) >= px4_min, (name, px4.rmse_deg)


@pytest.mark.reallogs
@pytest.mark.parametrize("name", ["corrupt_format_not_utf8.ulg", "motor_failure.ulg",
                                  "sample_px4_events.ulg", "sample_unordered.ulg"])
def test_awkward_logs_rerun_cleanly(name):
    """Out-of-order segments with 170 s and 16 s holes (corrupt_format_not_utf8), an 8.6 Hz
    IMU (motor_failure), epoch stamps (sample_px4_events), a backward stamp
    (sample_unordered): the reader and the rerun give finite estimates."""
    log = _log(name)
    assert np.all(np.diff(log.t) > 0)
    res = _rerun(name)
    assert np.all(np.isfinite(res.x))
    if name == "corrupt_format_not_utf8.ulg":
        assert res.gaps == 2
    if name == "motor_failure.ulg":
        assert log.imu_rate_hz < 10.0


@pytest.mark.reallogs
def test_logs_without_imu_say_so():
    path = flight_path("ulog/ekf_selector_whipsaw.ulg")
    with pytest.raises(ValueError, match="no sensor_combined"):
        load_px4_log(path)
