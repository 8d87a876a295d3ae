"""Closed-loop simulation speed: ``sim_realtime_factor``.

The estimators-in-loop wiring (the heaviest: plant RK4 at 500 Hz, sensors, seed EKF and
altitude KF, LQR at 250 Hz), timed over a long hover with steps, after a warm-up run that
compiles the kernels.
"""

from __future__ import annotations

import time

from analysis.control.linear_model import seed_model
from analysis.control.lqr import SIMULATION_WEIGHTS, design_controller
from analysis.model.airframe import ALIV3
from analysis.simulation.closed_loop import SimulationConfig, run_closed_loop
from analysis.simulation.scenarios import SCENARIOS


def run(quick: bool) -> dict[str, float]:
    scenario = SCENARIOS["estimators-in-loop"]
    gains = design_controller(seed_model(ALIV3), SIMULATION_WEIGHTS)
    config = SimulationConfig(plant_rate_hz=500.0, control_rate_hz=250.0)

    def fly(duration_s: float) -> float:
        start = time.perf_counter()
        run_closed_loop(ALIV3, gains, scenario.reference, duration_s, feedback="estimators",
                        seed=1, config=config)
        return time.perf_counter() - start

    fly(1.0)  # compile
    duration_s = 120.0 if quick else 600.0
    best = min(fly(duration_s) for _ in range(2 if quick else 3))
    return {"sim_realtime_factor": round(duration_s / best, 1),
            "sim_plant_rate_hz": config.plant_rate_hz,
            "sim_control_rate_hz": config.control_rate_hz}
