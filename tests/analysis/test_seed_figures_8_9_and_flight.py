"""Figs 8-9 and the flight test of 4.2 as scenarios (issue 13).

* est-attitude (fig 8): the EKF, rerun open loop over a flown trajectory's sensors, beats the
  unfiltered measurement on every angle, with the plant's accelerometer and with the seed's
  (17) (gravity only), where it is accurate to a fraction of a degree.
* est-altitude (fig 9): the KF's velocity is delayed, not noisy.
* trim-fault: a servo trim error drifts the vehicle left; a small positive roll holds it.
* yaw-90, yaw-360: fast turns, servos 3 and 4 mirror each other.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from aliv.main import main
from analysis.estimators.altitude_kf import Q_ALT_PRINTED, AltitudeKfConfig
from analysis.model.airframe import ALIV3
from analysis.simulation.estimator_figures import lag_s, run_estimators_open_loop
from analysis.simulation.scenarios import ScenarioResult, run_scenario

_cache: dict[str, ScenarioResult] = {}


def result(name: str) -> ScenarioResult:
    if name not in _cache:
        _cache[name] = run_scenario(name)
    return _cache[name]


def test_lag_finds_a_known_delay():
    t = np.arange(0, 20, 0.004)
    truth = np.sin(0.7 * t) + 0.5 * np.sin(1.9 * t)
    assert lag_s(t, np.interp(t - 0.25, t, truth), truth) == pytest.approx(0.25, abs=0.005)
    assert lag_s(t, truth, truth) == pytest.approx(0.0, abs=1e-9)


def test_est_attitude_beats_the_measurement_on_every_angle():
    e = result("est-attitude").extra
    for angle in ("roll", "pitch", "yaw"):
        assert e[f"{angle}_rmse_deg"] < e[f"{angle}_measurement_rmse_deg"], angle
        assert e[f"{angle}_noise_deg"] < e[f"{angle}_measurement_noise_deg"], angle
        # the seed's accelerometer (17): "with great accuracy", a fraction of a degree
        assert e[f"seed17_{angle}_rmse_deg"] < 0.7, angle
        assert e[f"seed17_{angle}_rmse_deg"] < e[f"seed17_{angle}_measurement_rmse_deg"]
    assert e["roll_noise_deg"] < 0.3 and e["pitch_noise_deg"] < 0.3


def test_est_altitude_velocity_is_delayed_not_noisy():
    e = result("est-altitude").extra
    assert e["w_lag_s"] > 0.1
    assert e["w_noise_m_s"] < 0.15  # per step (35a) leaves 0.41 here
    assert e["w_rmse_lag_removed_m_s"] < e["w_rmse_m_s"]  # the error is mostly the lag
    assert e["z_rmse_m"] < e["z_measurement_rmse_m"]


def test_35a_read_per_step_is_the_noisy_reading():
    res = result("est-altitude")
    per_step = run_estimators_open_loop(
        res.log, res.airframe, res.config.sensors, res.config.attitude_ekf,
        AltitudeKfConfig(q=Q_ALT_PRINTED)).figures()
    assert per_step["w_noise_m_s"] > 3 * res.extra["w_noise_m_s"]


def test_trim_fault_drifts_left_and_a_small_positive_roll_holds_it():
    e = result("trim-fault").extra
    assert e["drifts_left"] and e["drift_velocity_level_m_s"] < -0.2
    assert 0.1 < e["hold_roll_deg"] < 5.0  # "a small positive tilt"
    assert abs(e["hold_drift_velocity_m_s"]) < 0.02
    # the other sign of error drifts right and needs a negative roll
    right = run_scenario("trim-fault", trim_error_us=30.0).extra
    assert right["drift_velocity_level_m_s"] > 0.2 and right["hold_roll_deg"] < -0.1


def test_trim_fault_drift_settles_at_a_speed_and_the_holding_roll_stops_it():
    """Issue 25: the drag turns the drift into a speed. It settles at F / (m k), which the
    last window's v + a / k estimates; the holding roll leaves no terminal drift. Without
    drag it accelerates for ever (0.16 m/s^2), and never settles."""
    e = result("trim-fault").extra
    assert e["drift_settled"]
    assert abs(e["drift_acceleration_level_m_s2"]) < 0.01
    assert e["drift_terminal_velocity_m_s"] == pytest.approx(e["drift_velocity_level_m_s"],
                                                              rel=0.03)
    assert e["drift_time_constant_s"] == pytest.approx(1.0 / ALIV3.linear_drag_xy_per_s)
    assert abs(e["hold_drift_terminal_velocity_m_s"]) < 1e-3
    # the roll that holds it balances the level drift's side force m k v_terminal by
    # m g sin(roll): the reference's roll, as the loop (no integral action) flies both runs
    # the same steady roll error under the trim error's roll moment
    side = ALIV3.linear_drag_xy_per_s * abs(e["drift_terminal_velocity_m_s"])
    assert e["hold_roll_reference_deg"] == pytest.approx(
        np.degrees(np.arcsin(side / ALIV3.gravity_m_s2)), rel=0.05)
    drag_free = run_scenario("trim-fault",
                             airframe=replace(ALIV3, linear_drag_xy_per_s=0.0)).extra
    assert not drag_free["drift_settled"]
    assert drag_free["drift_terminal_velocity_m_s"] is None
    assert drag_free["drift_acceleration_level_m_s2"] == pytest.approx(-0.16, abs=0.01)


@pytest.mark.parametrize("name", ["yaw-90", "yaw-360"])
def test_yaw_manoeuvres_are_fast_and_servos_3_4_mirror(name):
    e = result(name).extra
    assert e["stable"]
    assert e["peak_yaw_rate_deg_s"] > 60
    assert e["servo3_servo4_correlation"] < -0.99
    assert e["servo3_servo4_amplitude_ratio"] == pytest.approx(1.0, abs=0.05)
    assert e["servo3_yaw_error_correlation"] == pytest.approx(
        -e["servo4_yaw_error_correlation"], abs=0.02)
    if name == "yaw-360":
        assert e["yaw_turned_deg"] == pytest.approx(360.0, abs=2.0)
    else:
        assert e["peak_yaw_excursion_deg"] > 60 and abs(e["yaw_turned_deg"]) < 2.0


def test_cli_json_has_the_figures(capsys, tmp_path):
    png = tmp_path / "est.png"
    assert main(["scenario", "est-altitude", "--json", "--plot", str(png)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {"w_lag_s", "w_noise_m_s", "w_rmse_m_s", "w_measurement_rmse_m_s"} <= set(data)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["scenario", "trim-fault", "--trim-error-us", "-20", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["trim_error_us"] == -20.0
