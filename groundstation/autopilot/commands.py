"""MAVLink commands (COMMAND_LONG and COMMAND_INT) mapped onto the flight controller, as PX4.

:meth:`CommandHandler.handle` turns one command into a :class:`CommandOutcome`: the
COMMAND_ACK result, an optional STATUSTEXT saying why it was refused, and the messages a
request asks for (sent after the ACK, as the command protocol wants). Unknown commands are
MAV_RESULT_UNSUPPORTED; what the vehicle cannot do now (arm before the estimator is ready)
is TEMPORARILY_REJECTED; what it will not do in this state is DENIED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.control.flight_controller import FlightController
from analysis.model.state import X_POS, Z_POS
from groundstation.autopilot.modes import (
    PX4_ALTCTL,
    PX4_AUTO,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_AUTO_TAKEOFF,
    PX4_MODE_OF,
    PX4_OFFBOARD,
    PX4_POSCTL,
)
from groundstation.autopilot.offboard import OffboardSetpoints
from groundstation.autopilot.sources import VehicleSource
from groundstation.autopilot.streams import STREAM_OF_ID, STREAMS, StreamSchedule, TelemetryBuilder
from groundstation.link.protocol import mavlink, px4_mode_name

FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: arm/disarm whatever the checks say

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED

#: What the controller refuses for a reason that passes by itself (wait and retry).
_TRANSIENT = ("estimator not ready",)


@dataclass(frozen=True)
class Command:
    """COMMAND_LONG and COMMAND_INT in one form (COMMAND_INT's x, y, z are params 5-7)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]

    @classmethod
    def from_message(cls, msg: mavlink.MAVLink_message) -> Command:
        if msg.get_type() == "COMMAND_INT":
            return cls(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                     float(msg.x), float(msg.y), msg.z))
        return cls(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                 msg.param5, msg.param6, msg.param7))

    @property
    def name(self) -> str:
        entry = mavlink.enums["MAV_CMD"].get(self.command)
        return entry.name if entry is not None else f"MAV_CMD_{self.command}"


@dataclass(frozen=True)
class CommandOutcome:
    result: int
    text: str = ""  # a STATUSTEXT to send with the ACK (why it was refused, mostly)
    follow_up: tuple[mavlink.MAVLink_message, ...] = ()


class CommandHandler:
    def __init__(self, source: VehicleSource, telemetry: TelemetryBuilder,
                 schedule: StreamSchedule, offboard: OffboardSetpoints) -> None:
        self.source = source
        self.telemetry = telemetry
        self.schedule = schedule
        self.offboard = offboard
        self._handlers = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._land,
            mavlink.MAV_CMD_DO_SET_MODE: self._set_mode,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_capabilities,
            mavlink.MAV_CMD_GET_HOME_POSITION: self._get_home_position,
        }

    def handle(self, command: Command) -> CommandOutcome:
        handler = self._handlers.get(command.command)
        if handler is None:
            return CommandOutcome(UNSUPPORTED)
        return handler(command.params)

    @property
    def _controller(self) -> FlightController:
        return self.source.controller

    # --- flight ------------------------------------------------------------------------
    def _arm_disarm(self, p: tuple[float, ...]) -> CommandOutcome:
        c = self._controller
        if p[0] >= 0.5:
            was_armed = c.armed
            ok, why = c.arm()
            if not ok:
                return _refused("Arming denied: " + why, why)
            if not was_armed:  # PX4 sets home where it arms
                self.telemetry.home_ned = np.array(c.estimate[X_POS:Z_POS + 1])
                return CommandOutcome(ACCEPTED, follow_up=(self.telemetry.build("HOME_POSITION"),))
            return CommandOutcome(ACCEPTED)
        ok, why = c.disarm(force=p[1] == FORCE_MAGIC)
        return CommandOutcome(ACCEPTED) if ok else _refused("Disarming denied: " + why, why)

    def _takeoff(self, p: tuple[float, ...]) -> CommandOutcome:
        altitude_amsl = p[6]
        relative = None
        if math.isfinite(altitude_amsl):  # PX4 and MAVSDK: param7 is AMSL; NaN: MIS_TAKEOFF_ALT
            home_amsl = self.telemetry.site.alt_m - float(self.telemetry.home_ned[2])
            relative = altitude_amsl - home_amsl
        try:
            ok, why = self._controller.takeoff(relative)
        except ValueError as exc:  # an altitude outside MIS_TAKEOFF_ALT's range
            return CommandOutcome(DENIED, f"Takeoff denied: {exc}")
        return CommandOutcome(ACCEPTED) if ok else _refused("Takeoff denied: " + why, why)

    def _land(self, _p: tuple[float, ...]) -> CommandOutcome:
        ok, why = self._controller.land()
        return CommandOutcome(ACCEPTED) if ok else _refused("Land denied: " + why, why)

    def _set_mode(self, p: tuple[float, ...]) -> CommandOutcome:
        if not _int(p[0], 0) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return CommandOutcome(DENIED, "Mode change denied: only PX4 custom modes")
        main, sub = _int(p[1], 0) & 0xFF, _int(p[2], 0) & 0xFF
        c = self._controller
        if main == PX4_OFFBOARD:
            sub = 0
        wanted = (main, sub)
        if wanted == PX4_MODE_OF[c.mode]:
            return CommandOutcome(ACCEPTED)
        name = px4_mode_name((main << 16) | (sub << 24))
        if main == PX4_OFFBOARD:
            if not self.offboard.recent(self.source.time_s):
                return CommandOutcome(DENIED, "Offboard denied: no recent setpoint")
            ok, why = c.start_offboard()
        elif wanted == (PX4_AUTO, PX4_AUTO_LOITER) or main in (PX4_POSCTL, PX4_ALTCTL):
            ok, why = c.hold()  # position and altitude control are what hold does here
        elif wanted == (PX4_AUTO, PX4_AUTO_LAND):
            ok, why = c.land()
        elif wanted == (PX4_AUTO, PX4_AUTO_TAKEOFF):
            ok, why = c.takeoff(None)
        elif wanted == (PX4_AUTO, PX4_AUTO_MISSION):
            return CommandOutcome(DENIED, "Mission denied: no mission (aliv sim --scenario)")
        else:
            return CommandOutcome(DENIED, f"Mode {name} not supported")
        return CommandOutcome(ACCEPTED) if ok else _refused(f"{name} denied: {why}", why)

    # --- messages ----------------------------------------------------------------------
    def _set_message_interval(self, p: tuple[float, ...]) -> CommandOutcome:
        name = STREAM_OF_ID.get(_int(p[0]))
        interval_us = p[1]
        if name is None or not math.isfinite(interval_us):
            return CommandOutcome(DENIED)
        now = self.source.time_s
        if interval_us == 0:
            self.schedule.reset(name, now)
        elif interval_us < 0:
            self.schedule.set_rate(name, 0.0, now)
        else:  # faster than the stream can go: as fast as it can, as PX4 does
            self.schedule.set_rate(name, min(1e6 / interval_us, STREAMS[name].max_hz), now)
        return CommandOutcome(ACCEPTED)

    def _get_message_interval(self, p: tuple[float, ...]) -> CommandOutcome:
        msg_id = _int(p[0])
        name = STREAM_OF_ID.get(msg_id)
        if name is None:
            return CommandOutcome(DENIED)
        reply = self.telemetry.mav.message_interval_encode(msg_id,
                                                           self.schedule.interval_us(name))
        return CommandOutcome(ACCEPTED, follow_up=(reply,))

    def _request_message(self, p: tuple[float, ...]) -> CommandOutcome:
        msg_id = _int(p[0])
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            reply = self.telemetry.autopilot_version()
        elif msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            reply = self.telemetry.heartbeat()
        elif msg_id in STREAM_OF_ID:
            reply = self.telemetry.build(STREAM_OF_ID[msg_id])
        else:
            return CommandOutcome(DENIED)
        return CommandOutcome(ACCEPTED, follow_up=(reply,))

    def _request_capabilities(self, p: tuple[float, ...]) -> CommandOutcome:
        if p[0] != 1:
            return CommandOutcome(ACCEPTED)
        return CommandOutcome(ACCEPTED, follow_up=(self.telemetry.autopilot_version(),))

    def _get_home_position(self, _p: tuple[float, ...]) -> CommandOutcome:
        return CommandOutcome(ACCEPTED, follow_up=(self.telemetry.build("HOME_POSITION"),))


def _int(value: float, default: int = -1) -> int:
    """An integer parameter; senders put NaN in the parameters they do not use."""
    return int(value) if math.isfinite(value) else default


def _refused(text: str, why: str) -> CommandOutcome:
    result = TEMPORARILY_REJECTED if why in _TRANSIENT else DENIED
    return CommandOutcome(result, text)
