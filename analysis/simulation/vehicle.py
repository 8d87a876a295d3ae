"""A whole simulated vehicle for SITL: the physical side wired to the flight controller.

One wiring of the blocks: :class:`~analysis.model.simulated_airframe.SimulatedAirframe` (plant,
sensors, ground) feeds :class:`~analysis.control.flight_controller.FlightController` (estimators,
LQR, modes), whose PWM drives the plant. The horizontal position and velocity the seed
assumes known come from the truth here, as from a perfect GPS. HIL splits the same two
blocks across the link: the plant on the PC, the controller on the board.

The offline closed loop (:mod:`analysis.simulation.closed_loop`) is a third wiring of the
same numba functions, compiled whole. Below the flight controller's own logic (its modes,
its resting initialisation, u and v from the GPS-like velocity turned by the estimated
heading) the two fly the same trajectory, sample for sample:
``tests/analysis/test_closed_loop_matches_blocks.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from analysis.control.flight_controller import (
    FlightController,
    FlightControllerConfig,
    HorizontalState,
)
from analysis.control.flight_params import sensor_noise_params
from analysis.model.airframe import ALIV3, Airframe
from analysis.model.sensors import SensorConfig
from analysis.model.simulated_airframe import SensorReadings, SimulatedAirframe
from analysis.model.state import X_POS, Y_POS


@dataclass
class SimulatedVehicle:
    airframe: Airframe = ALIV3
    sensors: SensorConfig = field(default_factory=SensorConfig)
    seed: int = 0
    controller_config: FlightControllerConfig = field(default_factory=FlightControllerConfig)
    params: dict[str, float] | None = None

    def __post_init__(self) -> None:
        self.body = SimulatedAirframe(self.airframe, self.sensors, self.seed)
        self.controller = FlightController(self.airframe, self.controller_config, self.params)
        for name, value in sensor_noise_params(self.sensors).items():  # this vehicle's sensors
            if self.params is None or name not in self.params:
                self.controller.params[name] = value
        self.period_s = self.body.imu_period_s

    @property
    def time_s(self) -> float:
        return self.body.time_s

    @property
    def readings(self) -> SensorReadings:
        return self.body.readings

    def horizontal_truth(self) -> HorizontalState:
        v = self.body.ned_velocity
        return HorizontalState(self.body.state[X_POS], self.body.state[Y_POS], v[0], v[1])

    def step(self) -> SensorReadings:
        """One IMU period: the controller acts on the latest readings, the plant moves."""
        pwm = self.controller.update(self.body.readings, self.horizontal_truth(),
                                     self.body.truth)
        return self.body.advance(pwm)

    def run(self, duration_s: float) -> None:
        for _ in range(round(duration_s / self.period_s)):
            self.step()

    @property
    def truth(self) -> np.ndarray:
        return self.body.truth
