"""The seed's 200 deg/s yaw: the commands shaped as PX4's attitude controller shapes them."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aliv.main import main
from analysis.model.state import PHI, PSI, R_RATE
from analysis.simulation.scenario_types import (
    MC_YAW_P,
    MC_YAWRATE_MAX_DEG_S,
    MPC_TILTMAX_AIR_DEG,
    px4_shaped,
)
from analysis.simulation.scenarios import run_scenario


def test_px4_shaping_limits_the_yaw_rate_setpoint_and_feeds_it_forward():
    t = np.arange(0.0, 3.0, 0.002)
    ref = np.zeros((t.size, 12))
    ref[t >= 0.5, PSI] = math.radians(90.0)
    ref[t >= 0.5, PHI] = math.radians(60.0)
    out = px4_shaped(t, ref)
    rate = np.degrees(out[:, R_RATE])
    assert np.max(np.abs(rate)) == pytest.approx(MC_YAWRATE_MAX_DEG_S)  # 2.8 x 90 deg > 200
    k = np.searchsorted(t, 0.5) + 1
    assert rate[k] == pytest.approx(MC_YAWRATE_MAX_DEG_S)
    # the yaw the controller holds is the rate setpoint's integral, ending on the command
    assert np.allclose(np.diff(out[:, PSI]), out[1:, R_RATE] * np.diff(t))
    assert math.degrees(out[-1, PSI]) == pytest.approx(90.0, abs=0.5)
    # once within 200 / 2.8 = 71 deg of the target, the setpoint is P times the error
    error = np.degrees(ref[1:, PSI] - out[:-1, PSI])
    late = np.abs(error) < 0.9 * MC_YAWRATE_MAX_DEG_S / MC_YAW_P
    assert late.sum() > 500 and np.allclose(rate[1:][late], MC_YAW_P * error[late])
    assert math.degrees(np.max(out[:, PHI])) == pytest.approx(MPC_TILTMAX_AIR_DEG)


def test_yaw_90_shaped_as_px4_flies_the_seeds_200_deg_s_and_its_servos_could_follow():
    plain = run_scenario("yaw-90").extra
    shaped = run_scenario("yaw-90", shaping="px4").extra
    assert plain["peak_yaw_rate_deg_s"] < 120.0  # the LQR alone: about 100 deg/s
    assert shaped["peak_yaw_rate_deg_s"] == pytest.approx(200.0, rel=0.1)
    assert shaped["peak_yaw_excursion_deg"] > 85.0
    assert shaped["peak_servo_rate_deg_s"] > plain["peak_servo_rate_deg_s"]
    assert shaped["servos_follow_a_datasheet_servo"] == (
        shaped["peak_servo_rate_deg_s"] <= shaped["servo_datasheet_deg_s"])


def test_aliv_scenario_shaping_px4(capsys):
    assert main(["scenario", "yaw-90", "--shaping", "px4", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["peak_yaw_rate_deg_s"] == pytest.approx(200.0, rel=0.1)
    assert {"peak_servo_angle_deg", "peak_servo_rate_deg_s"} <= set(data)
    with pytest.raises(SystemExit) as exit_:
        main(["scenario", "yaw-90", "--shaping", "ardupilot"])
    assert exit_.value.code == 2
