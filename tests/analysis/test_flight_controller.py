"""The live blocks: the simulated airframe on its ground, the streaming estimators, and the
flight controller's modes and parameters (SITL wiring, no link)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from analysis.control.flight_controller import FlightController, FlightControllerConfig
from analysis.model.airframe import ALIV3
from analysis.model.simulated_airframe import (
    IMU_UPDATED,
    MAG_UPDATED,
    PRESSURE_UPDATED,
    SimulatedAirframe,
)
from analysis.model.state import PHI, PSI, THETA, X_POS, Y_POS, Z_POS
from analysis.simulation.scenarios import SCENARIOS
from analysis.simulation.vehicle import SimulatedVehicle


def flying_vehicle(seed: int = 1, estimator: str = "full") -> SimulatedVehicle:
    v = SimulatedVehicle(seed=seed, controller_config=FlightControllerConfig(estimator=estimator))
    v.run(0.5)
    assert v.controller.arm()[0]
    assert v.controller.takeoff()[0]
    v.run(9.0)
    return v


def test_on_the_ground_the_accelerometer_reads_gravity_and_rates_are_right():
    body = SimulatedAirframe(seed=0)
    stopped = np.zeros(8)
    stopped[4:] = 1500
    readings = [body.advance(stopped) for _ in range(250)]
    accel = np.mean([r.accel_m_s2 for r in readings], axis=0)
    np.testing.assert_allclose(accel, [0, 0, -9.81], atol=0.03)
    assert body.on_ground and body.state[Z_POS] == 0.0
    assert all(r.updated & IMU_UPDATED == IMU_UPDATED for r in readings)
    assert sum(bool(r.updated & MAG_UPDATED) for r in readings) == pytest.approx(100, abs=1)
    assert sum(bool(r.updated & PRESSURE_UPDATED) for r in readings) == pytest.approx(50, abs=1)


def test_arming_waits_for_the_estimator():
    v = SimulatedVehicle(seed=2)
    ok, why = v.controller.arm()
    assert not ok and "estimator" in why
    v.run(0.5)
    assert v.controller.arm()[0]


@pytest.mark.parametrize("estimator", ["full", "seed"])
def test_takeoff_reaches_altitude_and_holds_level(estimator):
    v = flying_vehicle(estimator=estimator)
    assert v.controller.mode == "hold"
    assert -v.truth[Z_POS] == pytest.approx(2.5, abs=0.3)
    assert abs(math.degrees(v.truth[PHI])) < 2 and abs(math.degrees(v.truth[THETA])) < 2
    assert math.hypot(v.truth[X_POS], v.truth[Y_POS]) < 0.2
    est_err = np.degrees(v.controller.estimate[PHI:PSI + 1] - v.truth[PHI:PSI + 1])
    assert np.all(np.abs(est_err[:2]) < 2.0)


def test_land_disarms_on_the_ground():
    v = flying_vehicle()
    assert v.controller.land()[0]
    v.run(15.0)
    assert not v.controller.armed and v.controller.mode == "ready"
    assert v.body.on_ground
    assert any("landed" in e for e in v.controller.events)


def test_offboard_position_target_moves_the_vehicle():
    v = flying_vehicle()
    v.controller.set_position_target(2.0, -1.0, -3.0, 0.3)
    assert v.controller.start_offboard()[0]
    v.run(10.0)
    np.testing.assert_allclose(v.truth[[X_POS, Y_POS, Z_POS]], [2.0, -1.0, -3.0], atol=0.15)
    assert v.truth[PSI] == pytest.approx(0.3, abs=0.05)


def test_manoeuvre_flies_a_seed_scenario_about_the_hold_point():
    v = flying_vehicle()
    scenario = SCENARIOS["att-step-roll"]
    base = scenario.reference(np.zeros(1))[0]
    assert v.controller.start_manoeuvre(
        lambda t: scenario.reference(np.array([t]))[0] - base, scenario.duration_s,
        scenario.name)[0]
    v.run(scenario.duration_s - 0.5)
    assert math.degrees(v.truth[PHI]) == pytest.approx(5.0, abs=1.0)
    v.run(1.0)
    assert v.controller.mode == "hold"


def test_parameter_change_redesigns_the_gains_in_flight():
    v = flying_vehicle()
    before = v.controller.controller.gains.attitude.K.copy()
    v.controller.set_param("LQR_ATT_Q_PHI", 20000.0)
    after = v.controller.controller.gains.attitude.K
    assert not np.allclose(before, after)
    v.run(2.0)
    assert abs(math.degrees(v.truth[PHI])) < 2  # still flying steadily
    with pytest.raises(ValueError, match="LQR_ATT_Q_PHI"):
        v.controller.set_param("LQR_ATT_Q_PHI", -1.0)
    with pytest.raises(ValueError, match="unknown"):
        v.controller.set_param("NO_SUCH_PARAM", 1.0)


def test_servo_trim_shifts_the_servo_outputs():
    v = flying_vehicle()
    v.controller.set_param("TRIM_PHI2", 40.0)
    v.run(0.2)
    assert v.controller.controller.gains.trim_pwm_us[4] == pytest.approx(1540.0)


def test_same_seed_same_flight():
    a, b = flying_vehicle(seed=5), flying_vehicle(seed=5)
    np.testing.assert_array_equal(a.body.state, b.body.state)


def test_the_filters_use_the_airframes_gravity():
    """An airframe with another gravity gets filters with that gravity model, not 9.81."""
    fc = FlightController(replace(ALIV3, gravity_m_s2=11.0))
    assert fc.estimator.config.seed.g == 11.0 and fc.estimator.config.full.g == 11.0
