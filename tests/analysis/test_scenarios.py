"""The seed's scenarios on the nonlinear plant show what figs 4-7 and 10 show."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.simulation.scenarios import SCENARIOS, ScenarioResult, run_scenario

_cache: dict[tuple[str, int], ScenarioResult] = {}


def result(name: str, seed: int = 0) -> ScenarioResult:
    if (name, seed) not in _cache:
        _cache[name, seed] = run_scenario(name, seed=seed)
    return _cache[name, seed]


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_each_stepped_signal_settles_within_5_percent(name):
    res = result(name)
    assert res.extra["stable"]
    # a signal stepped more than once (out and back) is judged on its last step
    last = {step.signal: step for step in res.scenario.steps}
    for step in last.values():
        m = res.metrics[step.signal]
        assert m.step == pytest.approx(step.size)
        assert m.steady_state_error < 0.05 * abs(step.size), step.signal
        assert m.rise_time_s is not None and m.rise_time_s > 0


def test_x_step_keeps_the_core_level():
    res = result("x-step")
    assert res.extra["max_abs_pitch_deg"] < 1.0
    assert res.extra["max_abs_roll_deg"] < 1.0
    assert res.metrics["x_m"].settling_time_s is not None


def test_pitch_hold_drift_is_about_20_cm_and_stops():
    extra = result("pitch-hold").extra
    assert 0.05 < extra["x_drift_peak_m"] < 0.5  # the seed reports about 20 cm
    # it stops: no growth past the final value, no motion at the end
    assert extra["x_drift_peak_m"] <= 1.05 * extra["x_drift_final_m"]
    assert extra["x_drift_rate_end_m_s"] < 0.005
    # and without the position loop it would grow far more (seed 3.1.2)
    assert extra["x_drift_without_position_loop_m"] > 10 * extra["x_drift_peak_m"]


def test_yaw_nearly_as_fast_as_roll():
    roll = result("att-step-roll").metrics["roll_deg"].rise_time_s
    yaw = result("att-step-yaw").metrics["yaw_deg"].rise_time_s
    assert yaw < 3 * roll


def test_estimators_in_loop_stable_for_30_s():
    res = result("estimators-in-loop")
    assert res.scenario.duration_s >= 30
    assert res.extra["stable"]
    truth = res.log.truth
    assert np.all(np.isfinite(truth))
    # the estimates that fed the controller track the truth
    assert res.extra["estimate_rmse_roll_deg"] < 2.0
    assert res.extra["estimate_rmse_pitch_deg"] < 2.0
    assert res.extra["estimate_rmse_z_m"] < 0.5


def test_scenarios_are_deterministic_for_a_seed():
    a = run_scenario("estimators-in-loop", seed=3)
    b = run_scenario("estimators-in-loop", seed=3)
    c = run_scenario("estimators-in-loop", seed=4)
    np.testing.assert_array_equal(a.log.truth, b.log.truth)
    assert not np.array_equal(a.log.truth, c.log.truth)
