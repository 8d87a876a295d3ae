"""The seed's simulation scenarios (figs 4-10) and flight tests (4.2) on the nonlinear plant.

Each scenario is a reference schedule, a feedback wiring and a weight set; running it gives
the trajectories and the step figures of each signal. All scenarios start in hover 10 m above
the origin, with actuator dynamics and sensor noise, deterministic for a seed.

* ``est-attitude`` and ``est-altitude`` (figs 8, 9) fly on the truth and rerun the seed's
  estimators open loop over the sensors read on the way (:mod:`.estimator_figures`).
* ``trim-fault``, ``yaw-90`` and ``yaw-360`` are the flight test of 4.2: flown, as the real
  ALIV3 was, on the attitude and altitude loops only (no position loop; the prototype's
  horizontal control was not flown). ``trim-fault`` adds a servo trim error the controller
  does not know of (``trim_error_us``, on s_phi2 by default).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from analysis.control.linear_model import linearize_hover, seed_model
from analysis.control.lqr import WEIGHT_SETS, design_controller
from analysis.model.airframe import ALIV3, Airframe
from analysis.model.frames import body_to_ned
from analysis.model.state import PHI, PSI, THETA, U_VEL, X_POS, Z_POS
from analysis.simulation import flight_tests
from analysis.simulation.closed_loop import FEEDBACK_MODES, SimulationConfig, run_closed_loop
from analysis.simulation.estimator_figures import run_estimators_open_loop
from analysis.simulation.flight_tests import TRIM_ERROR_US, trim_offset
from analysis.simulation.scenario_types import (
    DEG,
    SHAPINGS,
    SIGNALS,
    START_ALTITUDE_M,
    Figures,
    Scenario,
    ScenarioResult,
    Step,
)
from analysis.simulation.step_metrics import StepMetrics, step_metrics

#: the names other rooms take from here (the CLI, the flight test, the figures, the tests)
__all__ = ["DEG", "SCENARIOS", "SIGNALS", "START_ALTITUDE_M", "TRIM_ERROR_US", "Scenario",
           "ScenarioResult", "Step", "run_scenario", "trim_offset"]

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("att-step-roll", "5 degree roll step, position and altitude held", "fig 4",
                 6.0, (Step("roll_deg", 1.0, 5.0),)),
        Scenario("att-step-pitch", "5 degree pitch step, position and altitude held", "fig 4",
                 6.0, (Step("pitch_deg", 1.0, 5.0),)),
        Scenario("att-step-yaw", "5 degree yaw step, position and altitude held", "fig 4",
                 6.0, (Step("yaw_deg", 1.0, 5.0),)),
        Scenario("alt-step", "1 m climb (NED z steps by -1 m)", "fig 5",
                 8.0, (Step("z_m", 1.0, -1.0),)),
        Scenario("x-step", "1 m step in x with the core held level", "fig 6",
                 10.0, (Step("x_m", 1.0, 1.0),)),
        Scenario("y-step", "1 m step in y with the core held level (analogous to fig 6)",
                 "fig 6", 10.0, (Step("y_m", 1.0, 1.0),)),
        Scenario("pitch-hold", "5 degree pitch step while holding x", "fig 7",
                 10.0, (Step("pitch_deg", 1.0, 5.0),)),
        Scenario("estimators-in-loop",
                 "roll, pitch and yaw steps with the controllers fed by the seed's EKF and KF, "
                 "weights (36)", "fig 10", 30.0,
                 (Step("roll_deg", 2.0, 5.0), Step("pitch_deg", 10.0, 5.0),
                  Step("yaw_deg", 18.0, 5.0)),
                 feedback="estimators", weights="simulation"),
        Scenario("est-attitude",
                 "roll, pitch and yaw out and back, then a 1 m x step, flown on the truth; "
                 "the seed's EKF rerun open loop over the sensors", "fig 8", 24.0,
                 (Step("roll_deg", 1.0, 10.0), Step("roll_deg", 4.0, -10.0),
                  Step("pitch_deg", 6.0, 10.0), Step("pitch_deg", 9.0, -10.0),
                  Step("yaw_deg", 11.0, 30.0), Step("yaw_deg", 15.0, -30.0),
                  Step("x_m", 18.0, 1.0))),
        Scenario("est-altitude",
                 "2 m climb, 2 m descent, 1 m climb, flown on the truth; the seed's altitude "
                 "KF rerun open loop over the barometer", "fig 9", 22.0,
                 (Step("z_m", 2.0, -2.0), Step("z_m", 10.0, 2.0), Step("z_m", 16.0, -1.0))),
        # 30 s: the drag's time constant is 6.7 s (PX4's default k), so the drift speed
        # has settled to within 1 % over the last window
        Scenario("trim-fault",
                 "a servo trim error (--trim-error-us) makes it drift left, at a speed the "
                 "drag settles; the roll that holds position, measured", "sec 4.2", 30.0, (),
                 position_loop=False),
        Scenario("yaw-90", "a 90 degree yaw command quickly reversed", "fig 11c", 8.0,
                 (Step("yaw_deg", 1.0, 90.0), Step("yaw_deg", 2.5, -90.0)),
                 position_loop=False),
        Scenario("fore-aft", "forward and back by tilting the core: pitch -5 deg, +5 deg "
                 "twice as long, -5 deg, level (attitude and altitude loops, as flown)",
                 "fig 11b", 10.0,
                 (Step("pitch_deg", 1.0, -5.0), Step("pitch_deg", 2.5, 10.0),
                  Step("pitch_deg", 5.5, -10.0), Step("pitch_deg", 7.0, 5.0)),
                 position_loop=False),
        Scenario("yaw-motors-servos", "yaw-90 shaped as PX4 does, for the motors and servos "
                 "beside the yaw (fig 12)", "fig 12", 8.0,
                 (Step("yaw_deg", 1.0, 90.0), Step("yaw_deg", 2.5, -90.0)),
                 position_loop=False, shaping="px4"),
        Scenario("yaw-360", "a full turn in three quick 120 degree commands", "fig 11c", 9.0,
                 (Step("yaw_deg", 1.0, 120.0), Step("yaw_deg", 2.5, 120.0),
                  Step("yaw_deg", 4.0, 120.0)),
                 position_loop=False),
    )
}

def run_scenario(name: str, seed: int = 0, airframe: Airframe = ALIV3,
                 gains_from: str = "seed", config: SimulationConfig | None = None,
                 trim_error_us: float = TRIM_ERROR_US,
                 feedback: str | None = None, shaping: str | None = None) -> ScenarioResult:
    """Run a named scenario; ``gains_from`` is "seed" ((22)-(23)) or "model" (our
    linearisation); ``trim_error_us`` is trim-fault's servo trim error (ignored elsewhere);
    ``feedback`` ("truth" or "estimators", :data:`FEEDBACK_MODES`) replaces the scenario's own:
    the controller fed the plant's states, or the seed's EKF and altitude KF as on the
    vehicle (fig 4 as the seed flew it); ``shaping`` ("none" or "px4", :data:`SHAPINGS`) the
    commands' (:func:`analysis.simulation.scenario_types.px4_shaped`)."""
    scenario = SCENARIOS[name]
    if feedback is not None:
        if feedback not in FEEDBACK_MODES:
            raise ValueError(f"feedback {feedback!r}: one of {', '.join(FEEDBACK_MODES)}")
        scenario = replace(scenario, feedback=feedback)
    if shaping is not None:
        if shaping not in SHAPINGS:
            raise ValueError(f"shaping {shaping!r}: one of {', '.join(SHAPINGS)}")
        scenario = replace(scenario, shaping=shaping)
    model = seed_model(airframe) if gains_from == "seed" else linearize_hover(airframe)
    gains = design_controller(model, WEIGHT_SETS[scenario.weights])
    config = config or SimulationConfig()
    offset = trim_offset(trim_error_us) if name == "trim-fault" else None
    log = run_closed_loop(
        airframe=airframe,
        gains=gains,
        reference=scenario.reference,
        duration_s=scenario.duration_s,
        start_altitude_m=START_ALTITUDE_M,
        feedback=scenario.feedback,
        seed=seed,
        config=config,
        position_loop=scenario.position_loop,
        pwm_offset_us=offset,
    )
    steps = {s.signal: s for s in scenario.steps}
    # judged against the command, before any shaping (the shaping's lag is the vehicle's)
    commanded = replace(scenario, shaping="none").reference(log.time_s)
    metrics: dict[str, StepMetrics] = {}
    for signal, (index, scale) in SIGNALS.items():
        y = log.truth[:, index] * scale
        step = steps.get(signal)
        if step is None:
            metrics[signal] = step_metrics(log.time_s, y)
            continue
        r = commanded[:, index] * scale
        metrics[signal] = step_metrics(log.time_s, y, step.time_s,
                                       r_before=float(r[log.time_s < step.time_s][-1]),
                                       r_after=float(r[-1]))
    result = ScenarioResult(scenario, seed, log, metrics, airframe, gains, config)
    result.extra.update(_scenario_extras(result))
    if name.startswith("est-"):
        result.open_loop = run_estimators_open_loop(
            log, airframe, config.sensors, config.attitude_ekf, config.altitude_kf,
            seed_accelerometer=False, seed=seed)
        figures = result.open_loop.figures()
        keep = ("roll", "pitch", "yaw") if name == "est-attitude" else ("z", "w")
        result.extra.update({k: v for k, v in figures.items() if k.split("_")[0] in keep})
        if name == "est-attitude":  # the same, with the seed's accelerometer (17)
            seed17 = run_estimators_open_loop(
                log, airframe, config.sensors, config.attitude_ekf, config.altitude_kf,
                seed_accelerometer=True, seed=seed).figures()
            result.extra.update({f"seed17_{k}": v for k, v in seed17.items()
                                 if k.split("_")[0] in keep})
    if name == "trim-fault":
        result.extra.update(flight_tests.trim_fault_figures(result, trim_error_us))
    if name in ("yaw-90", "yaw-360", "yaw-motors-servos"):
        result.extra.update(flight_tests.yaw_figures(result))
    return result


def _scenario_extras(result: ScenarioResult) -> Figures:
    """Figures particular to a scenario (what its seed figure is meant to show)."""
    log = result.log
    extra: Figures = {
        "stable": bool(np.all(np.isfinite(log.truth))
                       and np.max(np.abs(log.truth[:, [PHI, THETA]])) < 60 * DEG),
    }
    if result.scenario.name in ("x-step", "y-step"):
        extra["max_abs_pitch_deg"] = float(np.max(np.abs(log.truth[:, THETA])) / DEG)
        extra["max_abs_roll_deg"] = float(np.max(np.abs(log.truth[:, PHI])) / DEG)
    if result.scenario.name == "fore-aft":
        x = log.truth[:, X_POS]
        extra["peak_forward_m"] = float(np.max(x))
        extra["x_at_end_m"] = float(x[-1])
        extra["peak_speed_m_s"] = float(np.max(np.abs(np.gradient(x, log.time_s))))
        # level at the end, it coasts on what speed is left until the drag has taken it:
        # x' = -k x' leaves it x'/k further on (without drag it coasts for ever)
        k = result.airframe.linear_drag_xy_per_s
        end = log.truth[-1]
        speed = float((body_to_ned(end[PHI], end[THETA], end[PSI]) @ end[U_VEL:U_VEL + 3])[0])
        extra["x_speed_at_end_m_s"] = speed
        extra["x_at_rest_m"] = float(x[-1] + speed / k) if k > 0 else None
    if result.scenario.name == "pitch-hold":
        extra.update(_pitch_hold_drift(result))
    if result.scenario.feedback != "truth":
        err = (log.estimate[:, [PHI, THETA, PSI]] - log.truth[:, [PHI, THETA, PSI]])
        err = (err + np.pi) % (2 * np.pi) - np.pi
        rmse = np.sqrt(np.mean(err**2, axis=0)) / DEG
        extra["estimate_rmse_roll_deg"] = float(rmse[0])
        extra["estimate_rmse_pitch_deg"] = float(rmse[1])
        extra["estimate_rmse_yaw_deg"] = float(rmse[2])
        extra["estimate_rmse_z_m"] = float(np.sqrt(np.mean(
            (log.estimate[:, Z_POS] - log.truth[:, Z_POS]) ** 2)))
    return extra


def _pitch_hold_drift(result: ScenarioResult) -> dict[str, float]:
    """Fig 7: how far x drifts while the core pitches, and that the drift stops.

    Without integral action the position loop needs a small steady error to hold the servo
    tilt that cancels the tilted thrust, so x settles at an offset (the seed's ~20 cm)
    rather than returning to zero; "stops" means its rate falls to zero. The same manoeuvre
    without the position loop shows the drift the loop prevents.
    """
    log = result.log
    t, x = log.time_s, log.truth[:, X_POS]
    pitch = result.metrics["pitch_deg"]
    step_time = result.scenario.steps[0].time_s
    settled_at = step_time + (pitch.settling_time_s if pitch.settling_time_s is not None
                              else result.scenario.duration_s)
    last_second = t >= t[-1] - 1.0
    rate_end = abs(np.polyfit(t[last_second], x[last_second], 1)[0])
    peak = float(np.max(np.abs(x)))
    # when the drift reached 95% of its peak
    stopped_at = float(t[np.argmax(np.abs(x) >= 0.95 * peak)])
    open_loop = run_closed_loop(
        airframe=result.airframe, gains=result.gains, reference=result.scenario.reference,
        duration_s=result.scenario.duration_s, start_altitude_m=START_ALTITUDE_M,
        feedback=result.scenario.feedback, seed=result.seed, config=result.config,
        position_loop=False,
    )
    return {
        "x_drift_peak_m": peak,
        "x_drift_final_m": float(abs(x[-1])),
        "x_drift_rate_end_m_s": float(rate_end),
        "pitch_settled_at_s": float(settled_at),
        "x_drift_95pct_at_s": stopped_at,
        "x_drift_without_position_loop_m": float(abs(open_loop.truth[-1, X_POS])),
    }
