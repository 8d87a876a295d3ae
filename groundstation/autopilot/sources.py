"""Where the MAVLink endpoint's vehicle comes from: the seam between SITL and HIL.

The endpoint (:mod:`groundstation.autopilot.endpoint`) speaks MAVLink for a
:class:`~analysis.control.flight_controller.FlightController`; it does not care what feeds that
controller its sensor readings or where its PWM goes. A :class:`VehicleSource` supplies both:

- :class:`SimulatedSource` (``aliv sim``): the nonlinear plant of ``analysis/`` steps in this
  process; its sensors feed the controller and the controller's PWM drives it.
- an HIL source (``aliv sim --hil CONNECTION``, later): the readings arrive as HIL_SENSOR
  (and the horizontal state as HIL_GPS, the truth as HIL_STATE_QUATERNION) on a second link;
  :meth:`VehicleSource.step` runs the controller on each one and sends its PWM back as
  HIL_ACTUATOR_CONTROLS (:class:`groundstation.hil.board.HilBoard` does exactly that per
  message). It is paced by the simulator's sensor stream, not by the wall clock.

The endpoint reads ``readings`` and the controller at any time (a REQUEST_MESSAGE may come
before the first step), so both must be valid from construction: an HIL source starts with
a reading at rest, as :class:`~analysis.model.simulated_airframe.SimulatedAirframe` does.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from analysis.control.flight_controller import FlightController
from analysis.model.airframe import Airframe
from analysis.model.simulated_airframe import SensorReadings
from analysis.simulation.vehicle import SimulatedVehicle


class VehicleSource(Protocol):
    """The vehicle behind the endpoint: a flight controller and what feeds and follows it."""

    @property
    def controller(self) -> FlightController:
        """The controller the endpoint commands (modes, parameters, setpoints, estimate)."""

    @property
    def airframe(self) -> Airframe:
        """For the output order of SERVO_OUTPUT_RAW and the hover PWM."""

    @property
    def period_s(self) -> float:
        """Control period: one :meth:`step` advances the simulated time by this much."""

    @property
    def time_s(self) -> float:
        """Simulated time since boot (PX4's boot clock in SITL and HIL lockstep)."""

    @property
    def readings(self) -> SensorReadings:
        """The latest sensor readings (HIGHRES_IMU, SCALED_PRESSURE)."""

    @property
    def truth(self) -> np.ndarray | None:
        """The 12 rigid-body states (seed order), or None when nobody knows them."""

    @property
    def externally_paced(self) -> bool:
        """True when :meth:`step` waits for its input (HIL lockstep): no wall-clock pacing."""

    def step(self) -> bool:
        """Advance one control period if the input for it is there; False if it is not yet
        (an HIL source waits a few milliseconds on its link before saying so)."""

    def close(self) -> None:
        """Release whatever the source holds (a second link, in HIL)."""


class SimulatedSource:
    """SITL: the plant, sensors and ground of ``analysis/`` drive the controller here."""

    def __init__(self, vehicle: SimulatedVehicle) -> None:
        self.vehicle = vehicle

    @property
    def controller(self) -> FlightController:
        return self.vehicle.controller

    @property
    def airframe(self) -> Airframe:
        return self.vehicle.airframe

    @property
    def period_s(self) -> float:
        return self.vehicle.period_s

    @property
    def time_s(self) -> float:
        return self.vehicle.time_s

    @property
    def readings(self) -> SensorReadings:
        return self.vehicle.readings

    @property
    def truth(self) -> np.ndarray | None:
        return self.vehicle.truth

    @property
    def externally_paced(self) -> bool:
        return False

    def step(self) -> bool:
        self.vehicle.step()
        return True

    def close(self) -> None:
        pass
