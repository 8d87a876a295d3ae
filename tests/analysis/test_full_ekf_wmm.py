"""Heading and height as PX4 gets them: the World Magnetic Model's field at the flight's
position, the magnetometer's hard-iron states, the log's own declination and saved bias, and
the height filter (barometer, GNSS height on WGS-84, barometer bias). The kernels are checked
against their filterpy twins (analysis/estimators/reference.py); the per-log figures are in
docs/lab-notes.md."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.estimators.aiding import earth_field_wmm, geodetic_to_ned
from analysis.estimators.full_ekf import (
    FullEkfConfig,
    full_ekf_predict,
    full_ekf_run,
    full_ekf_workspace,
    full_initial_state,
    run_full_ekf,
)
from analysis.estimators.full_ekf_updates import full_ekf_update_accel, full_ekf_update_mag
from analysis.estimators.height_kf import (
    BARO,
    GNSS,
    VZ,
    HeightKfConfig,
    height_kf_run,
    run_height_kf,
)
from analysis.estimators.outputs import Innovations
from analysis.estimators.reference import (
    mag_bias_hx,
    mag_bias_jacobian,
    run_full_ekf_filterpy,
    run_height_kf_filterpy,
)
from analysis.model.sensors import LISBON_FIELD_NED_GAUSS
from tests.helpers import G, earth_field, flight_path, max_abs, synth_attitude

TOL = 1e-9
HARD_IRON = np.array([0.06, -0.04, 0.03])  # gauss, on a 0.5 G field


def _magbias_data(n: int = 12_000, seed: int = 4) -> tuple[dict, np.ndarray]:
    d = synth_attitude(n, amp=(0.3, 0.3), yaw_rate=2 * np.pi / 15, n_I=earth_field(60.0),
                       bias=(0.01, -0.01, 0.005), field_gauss=0.5, seed=seed)
    d["mag"] = d["mag"] + HARD_IRON
    mask = np.zeros(n, dtype=np.bool_)
    mask[::5] = True
    return d, mask


def test_mag_bias_kernels_match_filterpy():
    d, mask = _magbias_data(1500)
    cfg = FullEkfConfig()
    x0 = np.concatenate([full_initial_state(d["accel"][0], d["mag"][0], d["n_I"]) + 0.03,
                         [0.01, -0.02, 0.0]])
    q = np.concatenate([cfg.q, [1e-6] * 3])
    P0 = np.diag(np.concatenate([cfg.p0, [0.01] * 3]))
    args = (d["n_I"], G, q, np.array(cfg.r_acc), np.array(cfg.r_mag), cfg.inflate_scale,
            cfg.gate)
    X, _, P, _, _ = full_ekf_run(x0, P0, d["t"], d["gyro"], d["accel"], d["mag"], mask, *args,
                                 True, None, 0.0, None, None, 0.5)
    Xr, Pr = run_full_ekf_filterpy(x0, P0, d["t"], d["gyro"], d["accel"], d["mag"], mask,
                                   *args, field_scale=0.5)
    assert X.shape == (1500, 9)
    assert max_abs(X, Xr) < TOL and max_abs(P, Pr) < TOL
    # the step kernels agree with the run, and the innovations use the full H P H^T
    x, Pk, work = x0.copy(), P0.copy(), full_ekf_workspace()
    inn = Innovations.empty(1, 3)
    for k in range(200):
        if k:
            full_ekf_predict(x, Pk, d["gyro"][k - 1], d["t"][k] - d["t"][k - 1], q, work)
        full_ekf_update_accel(x, Pk, d["accel"][k], G, np.array(cfg.r_acc), cfg.inflate_scale,
                              cfg.gate, work)
        if mask[k]:
            prior_x, prior_P = x.copy(), Pk.copy()
            full_ekf_update_mag(x, Pk, d["mag"][k], d["n_I"], np.array(cfg.r_mag), work, inn,
                                0, 0.5)
    assert max_abs(x, X[199]) < 1e-12
    # the last magnetometer innovation: nu = z - h(x^-), S = H P^- H^T + R with H = [H_a, 0, I]
    H = mag_bias_jacobian(prior_x, d["n_I"])
    k = int(np.flatnonzero(mask[:200])[-1])
    assert max_abs(inn.nu[0], d["mag"][k] / 0.5 - mag_bias_hx(prior_x, d["n_I"])) < 1e-12
    S = H @ prior_P @ H.T + np.diag(cfg.r_mag)
    assert max_abs(inn.s_diag[0], np.diag(S)) < 1e-12
    nu = inn.nu[0]
    assert abs(inn.nis[0] - nu @ np.linalg.solve(S, nu)) < 1e-9


def test_mag_bias_states_recover_a_hard_iron():
    """A 0.06/-0.04/0.03 G hard iron on a 0.5 G field (7 deg of heading if ignored): the
    states recover it while the vehicle turns, and the heading error goes away."""
    d, mask = _magbias_data()
    on = run_full_ekf(FullEkfConfig(p0_mag_bias=0.01, field_gauss=0.5,
                                    n_I=tuple(d["n_I"])), d["t"], d["gyro"], d["accel"],
                      d["mag"], mask)
    off = run_full_ekf(FullEkfConfig(n_I=tuple(d["n_I"])), d["t"], d["gyro"], d["accel"],
                       d["mag"], mask)
    last = slice(-2500, None)
    assert on.x.shape[1] == 9 and off.x.shape[1] == 6
    assert np.all(np.abs(on.mag_bias_gauss[last].mean(axis=0) - HARD_IRON) < 0.01)

    def yaw_rms(res):
        e = np.degrees(res.angles[last, 2] - d["angles"][last, 2])
        return float(np.sqrt(np.mean(((e + 180) % 360 - 180) ** 2)))

    assert yaw_rms(on) < 1.0 < yaw_rms(off)
    # a known (saved) hard iron, without the states, is taken out of the readings
    known = run_full_ekf(FullEkfConfig(n_I=tuple(d["n_I"]), mag_bias0_gauss=tuple(HARD_IRON)),
                         d["t"], d["gyro"], d["accel"], d["mag"], mask)
    assert known.x.shape[1] == 6 and yaw_rms(known) < 1.0


def test_height_kernels_match_filterpy_and_learn_the_baro_bias():
    rng = np.random.default_rng(3)
    tb = np.arange(0.0, 120.0, 0.05)  # 20 Hz barometer
    tg = np.arange(0.0, 120.0, 0.2)  # 5 Hz GNSS
    z_true = lambda tt: -5.0 * np.sin(2 * np.pi * tt / 40.0)  # noqa: E731
    drift = 0.02 * tb + 1.0  # the barometer drifts 2.4 m over the flight
    bz = z_true(tb) + drift + 0.2 * rng.standard_normal(tb.size)
    gz = z_true(tg) + 0.5 * rng.standard_normal(tg.size)
    res = run_height_kf(HeightKfConfig(), tb, bz, tg, gz, np.full(tg.size, 0.5))
    late = res.t > 30
    assert np.sqrt(np.mean((res.z[late] - z_true(res.t[late])) ** 2)) < 0.3
    assert np.abs(res.baro_bias[late] - np.interp(res.t[late], tb, drift)).mean() < 0.3
    # the baro-only KF's error would be the drift itself: > 1 m
    assert np.mean(np.abs(drift[tb > 30])) > 1.0
    # kernel vs filterpy, with all three kinds
    t = np.concatenate([tb[:400], tg[:100], tg[:100] + 0.01])
    y = np.concatenate([bz[:400], gz[:100], np.zeros(100)])
    kind = np.concatenate([np.full(400, BARO), np.full(100, GNSS), np.full(100, VZ)])
    order = np.argsort(t, kind="stable")
    t, y, kind = t[order], y[order], kind[order].astype(np.int64)
    r = np.where(kind == BARO, 0.09, np.where(kind == GNSS, 0.25, 0.01))
    x0, P0 = np.array([0.0, 0.0, 1.0]), np.diag([1.0, 1.0, 100.0])
    X, PD = height_kf_run(x0, P0, t, y, kind, r, 0.5, 1e-3)
    Xr, Pr = run_height_kf_filterpy(x0, P0, t, y, kind, r, 0.5, 1e-3)
    assert max_abs(X, Xr) < TOL and max_abs(PD, np.diagonal(Pr, axis1=1, axis2=2)) < TOL


def test_wmm_field_and_the_simulated_site():
    # pygeomag's own documented value (the Space Needle, WMM-2025, 2025.25): 15.07 deg
    f = earth_field_wmm(47.6205, -122.3493, 0.0, 2025.25)
    assert f.model == "WMM_2025.COF" and abs(math.degrees(f.declination_rad) - 15.0656) < 0.01
    assert abs(np.linalg.norm(f.n_I) - 1.0) < 1e-12
    # an old date uses the model of its time
    assert earth_field_wmm(47.4, 8.5, 400.0, 2018.5).model == "WMM_2015v2.COF"
    # the simulator's field is the WMM's at its home, so a demo recording's heading is true
    home = earth_field_wmm(38.7369, -9.1395, 100.0, 2026.0)
    sim = np.asarray(LISBON_FIELD_NED_GAUSS)
    assert abs(math.atan2(sim[1], sim[0]) - home.declination_rad) < math.radians(0.02)
    assert np.linalg.norm(sim / np.linalg.norm(sim) - home.n_I) < 1e-3
    assert abs(np.linalg.norm(sim) - home.total_gauss) < 1e-3


def test_geodesy_keeps_the_earths_curvature():
    """10 km due north at the same ellipsoidal height is 7.8 m below the tangent plane: a
    flat earth would put it at 0."""
    ned = geodetic_to_ned(np.array([47.0 + 10_000 / 111_200]), np.array([8.0]),
                          np.array([500.0]), 47.0, 8.0, 500.0)
    assert abs(ned[0, 0] - 10_000) < 30 and 7.0 < ned[0, 2] < 8.5


# --------------------------------------------------------------------------------------------
# Real logs
# --------------------------------------------------------------------------------------------
def _estimate(name: str):
    from replay.estimate import estimate
    from replay.formats.reader import open_log

    return estimate(open_log(flight_path(f"ulog/{name}")), "full", name=name)


@pytest.mark.reallogs
def test_declination_and_saved_bias_as_px4_gets_them():
    e = _estimate("sample_log_small.ulg")  # Trondheim, 2021-04, EKF2_DECL_TYPE 7
    assert e.inputs.declination_source == "wmm"
    assert abs(math.degrees(e.inputs.declination_rad) - 4.15) < 0.05
    assert e.inputs.mag_bias0_gauss is not None  # PX4 1.11's EKF2_MAGBIAS_*
    assert "gps_height" in e.rerun.inputs_used
    q = _estimate("quadrotor_local.ulg")  # no fix: PX4's saved EKF2_MAG_DECL
    assert q.inputs.declination_source == "EKF2_MAG_DECL"
    assert abs(math.degrees(q.inputs.declination_rad) - 3.031) < 1e-3
    assert "gps_height" not in q.rerun.inputs_used


#: (log, yaw RMSE against PX4 at most, altitude RMSE at most, roll, pitch at most): the
#: figures of docs/lab-notes.md ("Heading and height as PX4 gets them") plus a margin.
FIGURES = {
    "sample_log_small.ulg": (11.0, 0.2, 0.1, 0.1),
    "corrupt_unregistered_msg_id.ulg": (1.5, 0.65, 0.2, 0.5),
    "sample_px4_events.ulg": (0.4, 0.15, 0.1, 0.1),
    "6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg": (2.7, 0.05, 0.2, 1.8),
    "14_19_29.ulg": (3.0, 0.12, 0.1, 0.1),
}


@pytest.mark.reallogs
@pytest.mark.parametrize("name", list(FIGURES))
def test_heading_and_height_against_px4(name):
    yaw_max, alt_max, roll_max, pitch_max = FIGURES[name]
    e = _estimate(name)
    s = e.summary
    onboard = s if s["reference"] == "onboard" else s["other_references"]["onboard"]
    att, alt = onboard["attitude_rmse_deg"], onboard["altitude_rmse_m"]
    assert att["yaw"] <= yaw_max, (name, att)
    assert att["roll"] <= roll_max and att["pitch"] <= pitch_max, (name, att)
    assert alt <= alt_max, (name, alt)
