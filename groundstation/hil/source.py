"""The board half of HIL behind ``aliv sim --hil CONNECTION``: a :class:`VehicleSource` whose
sensor readings arrive as HIL_SENSOR on their own link, and whose PWM goes back as
HIL_ACTUATOR_CONTROLS (:class:`~groundstation.hil.board.HilBoard`).

It is paced by the simulator: one step per new HIL_SENSOR sample, so in lockstep the pair
runs as fast as both can and the same seed gives the same flight. Like PX4 SITL, it announces
itself with a HEARTBEAT when its link starts (``SimulatorMavlink::send()``: "to initiate the
SITL simulator to start sending sensor data"); on UDP that may reach nobody, so it repeats it
once a second until the first sample arrives, and never after, so that a simulator can read
a later HEARTBEAT as a new board.
"""

from __future__ import annotations

import time

import numpy as np

from analysis.control.flight_controller import FlightController
from analysis.model.airframe import ALIV3, GRAVITY_M_S2, Airframe
from analysis.model.simulated_airframe import IMU_UPDATED, SensorReadings
from flightdata.mavlink.dialect import mavlink
from groundstation.hil.board import HilBoard
from groundstation.hil.messages import Home
from groundstation.link.protocol import open_connection

BOARD_SYSID = 1
BOARD_COMPID = 1


def resting_readings(gravity_m_s2: float = GRAVITY_M_S2) -> SensorReadings:
    """A reading at rest, level, for the time before the simulator's first sample."""
    return SensorReadings(0.0, np.array([0.0, 0.0, -gravity_m_s2]), np.zeros(3),
                          np.array([0.27, 0.0, 0.34]), 101325.0, 15.0, IMU_UPDATED)


class HilSource:
    """The flight controller fed by the HIL link (the endpoint's :class:`VehicleSource`)."""

    def __init__(self, connection: str, controller: FlightController,
                 airframe: Airframe = ALIV3, home: Home | None = None,
                 wait_s: float = 0.005, signing_key: bytes | None = None) -> None:
        self.link = open_connection(connection, BOARD_SYSID, BOARD_COMPID, signing_key)
        self.board = HilBoard(controller, airframe, home)
        self._airframe = airframe
        self.wait_s = wait_s
        self.period_s = 1.0 / 250.0
        self._next_heartbeat_s = 0.0

    @property
    def controller(self) -> FlightController:
        return self.board.controller

    @property
    def airframe(self) -> Airframe:
        return self._airframe

    @property
    def time_s(self) -> float:
        return self.readings.time_s

    @property
    def readings(self) -> SensorReadings:
        return self.board.readings or resting_readings(self._airframe.gravity_m_s2)

    @property
    def truth(self) -> np.ndarray | None:
        return None  # the simulator knows it (HIL_STATE_QUATERNION); the board does not

    @property
    def externally_paced(self) -> bool:
        return True

    def step(self) -> bool:
        """Handle what the simulator sent; True once a new sensor sample was acted on."""
        now = time.monotonic()
        if self.board.readings is None and now >= self._next_heartbeat_s:
            self._announce()
            self._next_heartbeat_s = now + 1.0
        deadline = now + self.wait_s
        while True:
            remaining = deadline - time.monotonic()
            msg = self.link.recv_match(blocking=remaining > 0, timeout=max(remaining, 0.0))
            if msg is None:
                return False
            if self.board.handle(msg, self.link.mav.send):
                return True

    def _announce(self) -> None:
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.controller.armed else 0
        self.link.mav.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed, 0, mavlink.MAV_STATE_STANDBY)

    def close(self) -> None:
        self.link.close()
