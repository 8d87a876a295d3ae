"""The offline closed loop flies an airframe whose gravity is not 9.81 consistently.

Gravity is an airframe parameter (``Airframe.gravity_m_s2``): the plant pulls with it, the
hover trim and the hover state follow it, and the offline loop's attitude EKF is told it.
Here an airframe under g = 11 m/s^2 (hover at 1299 us instead of 1227 us) must hover
without drift, with noise-free sensors, fed by the truth or by the estimators; the same
airframe flown with ALIV3's trim falls away, which shows the check would see a gravity
that was not the airframe's. With noise it flies the seed's estimators-in-loop scenario as
ALIV3 does (both end some 0.3 m low, which is the scenario's, without integral action, and
not gravity's). That the offline EKF uses the airframe's gravity, not a constant, is checked
sample for sample in ``test_closed_loop_matches_blocks.py``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from analysis.control.linear_model import seed_model
from analysis.control.lqr import SIMULATION_WEIGHTS, ControllerGains, design_controller
from analysis.model.airframe import ALIV3, Airframe
from analysis.model.plant import hover_state
from analysis.model.sensors import SensorConfig
from analysis.model.state import N_RIGID, PHI, PSI, X_POS, Z_POS
from analysis.simulation.closed_loop import ClosedLoopLog, SimulationConfig, run_closed_loop
from analysis.simulation.scenarios import run_scenario

HEAVY = replace(ALIV3, gravity_m_s2=11.0)
NOISE_FREE = SensorConfig(accel_noise_m_s2=0.0, gyro_noise_rad_s=0.0, mag_noise_gauss=0.0,
                          baro_noise_pa=0.0)
ALTITUDE_M = 10.0


def hover_reference(t: np.ndarray) -> np.ndarray:
    ref = np.zeros((t.size, 12))
    ref[:, Z_POS] = -ALTITUDE_M
    return ref


def gains_for(airframe: Airframe) -> ControllerGains:
    return design_controller(seed_model(airframe), SIMULATION_WEIGHTS)


def hover(airframe: Airframe, gains: ControllerGains, feedback: str) -> ClosedLoopLog:
    return run_closed_loop(airframe, gains, hover_reference, 5.0, ALTITUDE_M, feedback,
                           config=SimulationConfig(sensors=NOISE_FREE))


def test_hover_trim_follows_the_airframes_gravity():
    trim = gains_for(HEAVY).trim_pwm_us
    # T = K_T PWM^2 = m g / 4 per rotor
    expected = math.sqrt(HEAVY.mass_kg * 11.0 / 4 / HEAVY.thrust_per_pwm2_n_per_us2)
    np.testing.assert_allclose(trim[:4], expected, rtol=1e-12)
    assert trim[0] > ALIV3.hover_pwm_us + 70.0
    np.testing.assert_allclose(hover_state(HEAVY, ALTITUDE_M)[12:16], expected, rtol=1e-12)


@pytest.mark.parametrize("feedback", ["truth", "estimators"])
def test_hovers_without_drift_under_another_gravity(feedback):
    gains = gains_for(HEAVY)
    log = hover(HEAVY, gains, feedback)
    start = hover_state(HEAVY, ALTITUDE_M)
    # noise-free and at trim: nothing moves but round-off (the barometer's inversion of
    # (20) puts ~1e-9 m into the altitude KF's z)
    np.testing.assert_allclose(log.truth, np.broadcast_to(start, log.truth.shape), rtol=0,
                               atol=1e-6)
    np.testing.assert_allclose(log.pwm_us, np.broadcast_to(gains.trim_pwm_us,
                                                           log.pwm_us.shape), rtol=0, atol=1e-6)
    np.testing.assert_allclose(log.estimate, log.truth[:, :N_RIGID], rtol=0, atol=1e-6)


def test_with_the_trim_of_another_gravity_it_falls():
    log = hover(HEAVY, gains_for(ALIV3), "truth")
    assert log.truth[-1, Z_POS] + ALTITUDE_M > 1.0  # NED down: more than 1 m lower


def test_flies_the_estimators_in_loop_scenario_under_another_gravity():
    res = run_scenario("estimators-in-loop", airframe=HEAVY)
    assert res.gains.trim_pwm_us[0] == pytest.approx(HEAVY.hover_pwm_us)
    assert res.extra["stable"]
    for step in res.scenario.steps:
        m = res.metrics[step.signal]
        assert m.steady_state_error < 0.05 * abs(step.size), step.signal
    assert res.extra["estimate_rmse_roll_deg"] < 2.0
    assert res.extra["estimate_rmse_pitch_deg"] < 2.0
    assert res.extra["estimate_rmse_z_m"] < 0.5
    # and it flies it as ALIV3 does (same noise, same gains but for the trim): the heavier
    # gravity, trimmed out, leaves the flight within 0.1 m and 1 deg of ALIV3's (measured
    # 2 cm and 0.5 deg; the attitude EKF's a_x = -g theta rows weigh the tilt by g)
    aliv3 = run_scenario("estimators-in-loop", airframe=ALIV3)
    gap = np.abs(res.log.truth[:, :N_RIGID] - aliv3.log.truth[:, :N_RIGID]).max(axis=0)
    assert np.all(gap[X_POS:Z_POS + 1] < 0.1)
    assert np.all(gap[PHI:PSI + 1] < math.radians(1.0))
