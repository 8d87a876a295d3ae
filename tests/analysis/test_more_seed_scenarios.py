"""Fig 11b (forward and back by tilting the core), the y step (as fig 6) and fig 12 (the
motors and servos beside the yaw) as scenarios."""

from __future__ import annotations

import pytest

from analysis.simulation.scenarios import SCENARIOS, run_scenario


def test_the_y_step_moves_sideways_with_the_core_level_as_the_x_step_does():
    y = run_scenario("y-step")
    assert y.metrics["y_m"].steady_state_error < 0.01
    assert y.extra["max_abs_roll_deg"] < 1.0 and y.extra["max_abs_pitch_deg"] < 1.0


def test_fig_11b_flies_forward_and_back_by_tilting_the_core():
    run = run_scenario("fore-aft")
    assert not SCENARIOS["fore-aft"].position_loop  # as flown: attitude and altitude only
    assert run.extra["peak_forward_m"] > 1.0 and run.extra["peak_speed_m_s"] > 0.5
    # back again: level at the end, it coasts on the speed it has left until the drag has
    # taken it (x_at_rest_m); without drag the symmetric pitches brought it back by the end
    assert abs(run.extra["x_at_rest_m"]) < 0.1 * run.extra["peak_forward_m"]
    assert abs(run.extra["x_speed_at_end_m_s"]) < 0.1 * run.extra["peak_speed_m_s"]


def test_fig_12_reports_the_motors_and_the_servos_beside_the_yaw():
    run = run_scenario("yaw-motors-servos")
    assert SCENARIOS["yaw-motors-servos"].shaping == "px4"
    assert run.extra["peak_yaw_rate_deg_s"] == pytest.approx(200.0, rel=0.1)
    assert run.extra["servo3_servo4_correlation"] == pytest.approx(-1.0, abs=0.01)
    for key in ("motor_yaw_pair_yaw_rate_correlation", "servo3_yaw_rate_correlation",
                "peak_servo_rate_deg_s"):
        assert key in run.extra
