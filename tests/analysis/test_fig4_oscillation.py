"""Fig 4's oscillation: where the LQR of (24), with only real poles on (22)-(23), rings.

The closed-loop modes with the actuators' lags and a loop delay as states
(:mod:`analysis.control.modes`, ``aliv model modes``), the ringing a step response shows
(:func:`analysis.simulation.step_metrics.ringing`), and the att-step scenarios with the seed's
EKF in the loop (``aliv scenario --feedback estimators``).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aliv.main import main
from analysis.control.linear_model import linearize_hover, seed_model
from analysis.control.lqr import DESIGN_WEIGHTS, LoopGain, design_controller
from analysis.control.modes import attitude_modes, closed_loop_matrix, least_damped
from analysis.model.airframe import ALIV3
from analysis.simulation.scenarios import run_scenario
from analysis.simulation.step_metrics import step_metrics


@pytest.fixture(scope="module")
def design_loop() -> LoopGain:
    return design_controller(seed_model(ALIV3), DESIGN_WEIGHTS).attitude


def test_the_design_loop_has_only_real_poles_and_the_plant_with_its_lags_rings(design_loop):
    ideal = attitude_modes(seed_model(ALIV3), design_loop, ALIV3, lag_scale=0.0)
    assert least_damped(ideal) is None  # (24) on (22)-(23): damping 1 throughout
    assert sorted(m.eigenvalue.real for m in ideal) == pytest.approx(
        sorted(design_loop.poles.real), rel=1e-9)
    plant = attitude_modes(linearize_hover(ALIV3), design_loop, ALIV3)  # 0.03 s, 0.06 s
    pitch, roll = least_damped(plant, axis="pitch"), least_damped(plant, axis="roll")
    assert pitch.frequency_hz == pytest.approx(5.5, abs=0.1) and pitch.damping == pytest.approx(
        0.40, abs=0.02)
    assert roll.frequency_hz == pytest.approx(4.0, abs=0.1) and roll.damping == pytest.approx(
        0.52, abs=0.02)


def test_a_loop_delay_takes_the_pitch_mode_to_the_edge(design_loop):
    plant = linearize_hover(ALIV3)
    damping = [least_damped(attitude_modes(plant, design_loop, ALIV3, 1.0, d), axis="pitch"
                            ).damping for d in (0.0, 0.01, 0.02, 0.03)]
    assert damping == sorted(damping, reverse=True)
    assert 0.0 < damping[2] < 0.06 and damping[3] < 0.0  # 20 ms: the edge; 30 ms: unstable


def test_the_lag_and_the_pade_delay_are_what_their_transfer_functions_say():
    """One integrator x' = a fed u = -k x through a lag tau: s^2 tau + s + k = 0; with the
    delay's Pade (1 - sT/2)/(1 + sT/2) too: tau T/2 s^3 + (tau + T/2) s^2 + (1 - kT/2) s + k."""
    from analysis.control.linear_model import LinearModel

    k, tau, delay = 4.0, 0.05, 0.02
    model = LinearModel(A=np.zeros((1, 1)), B=np.ones((1, 1)), trim_pwm_us=np.zeros(1))
    loop = LoopGain("toy", (0,), np.array([[k]]), np.array([-k + 0j]))
    lagged = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(model, loop, [tau])))
    assert lagged == pytest.approx(np.sort_complex(np.roots([tau, 1.0, k])))
    both = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(model, loop, [tau], delay)))
    assert both == pytest.approx(np.sort_complex(np.roots(
        [tau * delay / 2, tau + delay / 2, 1.0 - k * delay / 2, k])))


@pytest.mark.parametrize("zeta,hz", [(0.1, 2.0), (0.3, 4.0), (0.5, 5.5), (-0.05, 1.0)])
def test_the_ringing_of_a_second_order_step_gives_back_its_damping_and_frequency(zeta, hz):
    wd = 2 * math.pi * hz
    wn = wd / math.sqrt(1 - zeta ** 2)
    t = np.arange(0.0, 6.0, 0.004)
    s = np.clip(t - 1.0, 0.0, None)
    y = 1 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta / math.sqrt(1 - zeta ** 2)
                                       * np.sin(wd * s))
    m = step_metrics(t, 5.0 * y, 1.0, 0.0, 5.0)
    assert m.damping_ratio == pytest.approx(zeta, abs=0.005)
    assert m.ringing_hz == pytest.approx(hz, rel=0.02)


def test_a_well_damped_step_does_not_ring():
    t = np.arange(0.0, 6.0, 0.004)
    y = 1 - np.exp(-3.0 * np.clip(t - 1.0, 0.0, None))
    m = step_metrics(t, y, 1.0, 0.0, 1.0)
    assert m.damping_ratio is None and m.ringing_hz is None


def test_fig_4_with_the_seeds_ekf_in_the_loop_overshoots_and_rings_where_the_truth_does_not():
    fed = run_scenario("att-step-roll", feedback="estimators").metrics["roll_deg"]
    truth = run_scenario("att-step-roll").metrics["roll_deg"]
    assert truth.overshoot_pct < 1.0 and truth.damping_ratio is None
    assert fed.overshoot_pct > 30.0 and fed.settling_time_s is None  # unsettled after 5 s
    assert fed.damping_ratio is not None and fed.damping_ratio < 0.1
    assert 0.3 < fed.ringing_hz < 2.0  # the estimator's lag, not the actuators' 4-6 Hz


def test_aliv_model_modes_and_aliv_scenario_feedback_report_it(capsys):
    assert main(["model", "modes", "--lag-scale", "1", "--delay-ms", "0,20", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["delay_ms"] for r in rows] == [0.0, 20.0] and all(r["stable"] for r in rows)
    assert rows[0]["least_damped"]["pitch"]["frequency_hz"] == pytest.approx(5.5, abs=0.1)
    assert main(["scenario", "att-step-pitch", "--feedback", "estimators", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["feedback"] == "estimators"
    assert data["signals"]["pitch_deg"]["overshoot_pct"] > 30.0
    for bad in ("--delay-ms=ten", "--delay-ms=-5", "--lag-scale=nan"):
        with pytest.raises(SystemExit) as exit_:
            main(["model", "modes", bad])
        assert exit_.value.code == 2
