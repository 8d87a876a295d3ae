"""The board half of HIL: the flight controller fed by HIL_SENSOR, answering with controls.

What PX4 SITL does on its simulator link (``SimulatorMavlink.cpp``), done by aliv's own
:class:`~analysis.control.flight_controller.FlightController`, so that the HIL bridge can be tested
end to end without hardware: every new HIL_SENSOR sample is one controller step, answered by
HIL_ACTUATOR_CONTROLS stamped with the sample's time and the lockstep flag, its controls all 0
while disarmed (``actuator_controls_from_outputs()`` copies them only when armed); HIL_GPS gives
the horizontal position and velocity the seed assumes known. A sample sent again (its answer
was lost) gets the same answer again, so a lost datagram costs time, not the trajectory.
"""

from __future__ import annotations

from analysis.control.flight_controller import FlightController, HorizontalState
from analysis.model.airframe import ALIV3, Airframe
from analysis.model.simulated_airframe import SensorReadings
from flightdata.mavlink.dialect import mavlink
from groundstation.hil.messages import (
    ARMED_FLAG,
    LOCKSTEP_FLAG,
    Home,
    horizontal_from_hil_gps,
    pwm_to_controls,
    readings_from_hil_sensor,
)


class HilBoard:
    """Turns HIL_SENSOR / HIL_GPS into controller steps and HIL_ACTUATOR_CONTROLS."""

    def __init__(self, controller: FlightController, airframe: Airframe = ALIV3,
                 home: Home | None = None, lockstep: bool = True) -> None:
        self.controller = controller
        self.airframe = airframe
        self.home = home or Home()
        self.lockstep = lockstep
        self.horizontal = HorizontalState()
        self.readings: SensorReadings | None = None
        self.last_sensor_usec = -1
        self.last_answer: mavlink.MAVLink_hil_actuator_controls_message | None = None
        self.steps = 0

    def handle(self, msg, send) -> bool:
        """Consume one received message; ``send(message)`` transmits. True when it stepped."""
        kind = msg.get_type()
        if kind == "HIL_GPS":
            self.horizontal = horizontal_from_hil_gps(msg, self.home)
        elif kind == "HIL_SENSOR":
            if msg.time_usec <= self.last_sensor_usec:
                if msg.time_usec == self.last_sensor_usec and self.last_answer is not None:
                    send(self.last_answer)  # the simulator did not get it: again, unchanged
                return False
            self.last_sensor_usec = msg.time_usec
            self.readings = readings_from_hil_sensor(msg)
            pwm = self.controller.update(self.readings, self.horizontal)
            self.steps += 1
            self.last_answer = self.controls_message(pwm, msg.time_usec)
            send(self.last_answer)
            return True
        return False

    def controls_message(self, pwm,
                         time_usec: int) -> mavlink.MAVLink_hil_actuator_controls_message:
        mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        controls = [0.0] * 16
        if self.controller.armed:
            mode |= ARMED_FLAG
            controls = pwm_to_controls(pwm, self.airframe)
        flags = LOCKSTEP_FLAG if self.lockstep else 0
        return mavlink.MAVLink_hil_actuator_controls_message(time_usec, controls, mode, flags)
