"""MAVLink commands (COMMAND_LONG and COMMAND_INT) mapped onto the vehicle, as PX4.

:meth:`CommandHandler.handle` turns one command into a :class:`CommandOutcome`: the
COMMAND_ACK result, an optional STATUSTEXT saying why it was refused, and the messages a
request asks for (sent after the ACK, as the command protocol wants). Unknown commands are
MAV_RESULT_UNSUPPORTED; what the vehicle cannot do now (arm before the estimator is ready,
Mission without a mission) is TEMPORARILY_REJECTED; what it will not do in this state is
DENIED. ``operator`` marks what takes the vehicle from the scenario pilot.

The flight commands follow PX4's commander (``Commander::handle_command``):
MAV_CMD_DO_SET_MODE (custom modes, or ``base_mode`` alone), MAV_CMD_NAV_TAKEOFF,
MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_DO_REPOSITION (param2 must ask for
the mode change, MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, or it is UNSUPPORTED; it switches to
Hold, which flies to the point), MAV_CMD_DO_CHANGE_ALTITUDE, MAV_CMD_MISSION_START,
MAV_CMD_DO_SET_MISSION_CURRENT and MAV_CMD_DO_PAUSE_CONTINUE. In COMMAND_INT a latitude or
longitude of INT32_MAX is "not given", as in PX4's ``MavlinkReceiver::handle_message_command_int``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from analysis.control.flight_controller import FlightController
from flightdata.mavlink.dialect import mavlink, px4_custom_mode, px4_mode_name
from groundstation.autopilot.mission import MissionStore
from groundstation.autopilot.modes import (
    NAV_STATES,
    PX4_AUTO,
    PX4_AUTO_LAND,
    PX4_AUTO_TAKEOFF,
    nav_state_of_base,
    nav_state_of_custom,
)
from groundstation.autopilot.navigator import Navigator, Refusal
from groundstation.autopilot.offboard import OffboardSetpoints
from groundstation.autopilot.sources import VehicleSource
from groundstation.autopilot.streams import STREAM_OF_ID, STREAMS, StreamSchedule, TelemetryBuilder

FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: arm/disarm whatever the checks say
INT32_MAX = 2**31 - 1  # COMMAND_INT x, y: not given

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED

#: What the controller refuses for a reason that passes by itself (wait and retry).
_TRANSIENT = ("estimator not ready",)

_GLOBAL_AMSL = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
_GLOBAL_RELATIVE = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass(frozen=True)
class Command:
    """COMMAND_LONG and COMMAND_INT in one form (COMMAND_INT's x, y, z are params 5-7, x and
    y as the integers they are; ``frame`` is COMMAND_INT's, None for COMMAND_LONG)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None = None

    @classmethod
    def from_message(cls, msg: mavlink.MAVLink_message) -> Command:
        if msg.get_type() == "COMMAND_INT":
            return cls(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                     float(msg.x), float(msg.y), msg.z), int(msg.frame))
        return cls(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                 msg.param5, msg.param6, msg.param7))

    @property
    def name(self) -> str:
        entry = mavlink.enums["MAV_CMD"].get(self.command)
        return entry.name if entry is not None else f"MAV_CMD_{self.command}"

    def position(self) -> tuple[int, int] | None:
        """(lat, lon) in degE7 from params 5 and 6, None if not given."""
        x, y = self.params[4], self.params[5]
        if self.frame is not None:  # COMMAND_INT: integers, INT32_MAX for none
            if int(x) == INT32_MAX or int(y) == INT32_MAX:
                return None
            return int(x), int(y)
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        return round(x * 1e7), round(y * 1e7)


@dataclass(frozen=True)
class CommandOutcome:
    result: int
    text: str = ""  # a STATUSTEXT to send with the ACK (why it was refused, mostly)
    follow_up: tuple[mavlink.MAVLink_message, ...] = ()
    operator: bool = False  # the operator took the vehicle (the scenario pilot stops)


class CommandHandler:
    def __init__(self, source: VehicleSource, telemetry: TelemetryBuilder,
                 schedule: StreamSchedule, offboard: OffboardSetpoints,
                 navigator: Navigator | None = None) -> None:
        self.source = source
        self.telemetry = telemetry
        self.schedule = schedule  # the ground-station link's, unless handle() is given one
        self.offboard = offboard
        self.navigator = navigator or Navigator(source, telemetry, MissionStore())
        self._handlers = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._land,
            mavlink.MAV_CMD_DO_SET_MODE: self._set_mode,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._return_to_launch,
            mavlink.MAV_CMD_DO_REPOSITION: self._reposition,
            mavlink.MAV_CMD_DO_CHANGE_ALTITUDE: self._change_altitude,
            mavlink.MAV_CMD_MISSION_START: self._mission_start,
            mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_mission_current,
            mavlink.MAV_CMD_DO_PAUSE_CONTINUE: self._pause_continue,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_capabilities,
            mavlink.MAV_CMD_GET_HOME_POSITION: self._get_home_position,
        }
        self._command: Command | None = None
        self._schedule = schedule

    def handle(self, command: Command, schedule: StreamSchedule | None = None,
               link: int = 0) -> CommandOutcome:
        """``schedule``, ``link``: the streams of the link the command came on."""
        handler = self._handlers.get(command.command)
        if handler is None:
            return CommandOutcome(UNSUPPORTED)
        self._command = command
        self._schedule = schedule or self.schedule
        self._link = link
        return handler(command.params)

    @property
    def _controller(self) -> FlightController:
        return self.source.controller

    # --- flight ------------------------------------------------------------------------
    def _arm_disarm(self, p: tuple[float, ...]) -> CommandOutcome:
        c = self._controller
        nav = self.navigator
        if p[0] >= 0.5:
            was_armed = c.armed
            if not was_armed and nav.idle == "mission" and nav.store.count(0) == 0:
                return CommandOutcome(DENIED, "Arming denied: no mission for Mission mode",
                                      operator=True)
            ok, why = c.arm()
            if not ok:
                return _refused("Arming denied: " + why, why)
            if not was_armed:  # PX4 sets home where it arms
                self.telemetry.set_home()
                nav.on_armed()
                return CommandOutcome(ACCEPTED, follow_up=(self.telemetry.build("HOME_POSITION"),),
                                      operator=True)
            return CommandOutcome(ACCEPTED)
        ok, why = c.disarm(force=p[1] == FORCE_MAGIC)
        if not ok:
            return _refused("Disarming denied: " + why, why)
        nav.cancel()
        return CommandOutcome(ACCEPTED, operator=True)

    def _takeoff(self, p: tuple[float, ...]) -> CommandOutcome:
        altitude_amsl = p[6]
        relative = None
        if math.isfinite(altitude_amsl):  # PX4 and MAVSDK: param7 is AMSL; NaN: MIS_TAKEOFF_ALT
            relative = altitude_amsl - self.telemetry.home_amsl_m()
        try:
            ok, why = self._controller.takeoff(relative)
        except ValueError as exc:  # an altitude outside MIS_TAKEOFF_ALT's range
            return CommandOutcome(DENIED, f"Takeoff denied: {exc}")
        if not ok:
            return _refused("Takeoff denied: " + why, why)
        self.navigator.cancel()
        self.navigator.hold_flavour = "loiter"  # after the climb PX4 holds (COM_TAKEOFF_ACT)
        return CommandOutcome(ACCEPTED, operator=True)

    def _land(self, _p: tuple[float, ...]) -> CommandOutcome:
        ok, why = self._controller.land()
        if not ok:
            return _refused("Land denied: " + why, why)
        self.navigator.cancel()
        return CommandOutcome(ACCEPTED, operator=True)

    def _set_mode(self, p: tuple[float, ...]) -> CommandOutcome:
        base = _int(p[0], 0)
        if base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            main, sub = _int(p[1], 0) & 0xFF, _int(p[2], 0) & 0xFF
            wanted = nav_state_of_custom(main, sub)
            name = px4_mode_name(px4_custom_mode(main, sub))
        else:  # base mode alone, as PX4 maps it
            wanted = nav_state_of_base(base)
            name = f"base mode {base}"
        if wanted is None:
            return CommandOutcome(DENIED, f"Mode {name} not supported")
        name = px4_mode_name(px4_custom_mode(*NAV_STATES[wanted]))
        c = self._controller
        if wanted == self.navigator.nav_state():
            return CommandOutcome(ACCEPTED, operator=True)
        if wanted == "offboard":
            if not self.offboard.recent(self.source.time_s):
                return CommandOutcome(DENIED, "Offboard denied: no recent setpoint")
            ok, why = c.start_offboard()
            if ok:
                self.navigator.cancel()
        elif NAV_STATES[wanted] == (PX4_AUTO, PX4_AUTO_LAND):
            ok, why = c.land()
            if ok:
                self.navigator.cancel()
        elif NAV_STATES[wanted] == (PX4_AUTO, PX4_AUTO_TAKEOFF):
            ok, why = c.takeoff(None)
            if ok:
                self.navigator.cancel()
                self.navigator.hold_flavour = "loiter"
        else:
            return self._navigator_outcome(self.navigator.select(wanted), name)
        if not ok:
            return _refused(f"{name} denied: {why}", why)
        return CommandOutcome(ACCEPTED, operator=True)

    def _navigator_outcome(self, refusal: Refusal | None, what: str) -> CommandOutcome:
        if refusal is None:
            return CommandOutcome(ACCEPTED, operator=True)
        result = TEMPORARILY_REJECTED if refusal.transient else DENIED
        return CommandOutcome(result, f"{what} denied: {refusal.text}")

    def _return_to_launch(self, _p: tuple[float, ...]) -> CommandOutcome:
        return self._navigator_outcome(self.navigator.return_to_launch(), "Return")

    def _reposition(self, p: tuple[float, ...]) -> CommandOutcome:
        flags = _int(p[1], 0)
        if not flags & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE or \
                flags & ~mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            return CommandOutcome(UNSUPPORTED)  # PX4: only with the mode change
        command = self._command
        site = self.telemetry.site
        where = command.position()
        north_east = None
        if where is not None:
            north, east, _ = site.to_ned(where[0], where[1], 0)
            north_east = (north, east)
        down = None
        if math.isfinite(p[6]):
            down = self.navigator.down_of_altitude(p[6], command.frame in _GLOBAL_RELATIVE)
        yaw = p[3] if math.isfinite(p[3]) else None  # radians, as PX4's navigator takes it
        return self._navigator_outcome(self.navigator.reposition(north_east, down, yaw),
                                       "Reposition")

    def _change_altitude(self, p: tuple[float, ...]) -> CommandOutcome:
        if not math.isfinite(p[0]):
            return CommandOutcome(DENIED, "Change altitude denied: no altitude")
        relative = _int(p[1], mavlink.MAV_FRAME_GLOBAL) in _GLOBAL_RELATIVE
        down = self.navigator.down_of_altitude(p[0], relative)
        return self._navigator_outcome(self.navigator.reposition(None, down, None),
                                       "Change altitude")

    def _mission_start(self, p: tuple[float, ...]) -> CommandOutcome:
        first = _int(p[0], -1)
        return self._navigator_outcome(
            self.navigator.start_mission(first if first >= 0 else None), "Mission")

    def _set_mission_current(self, p: tuple[float, ...]) -> CommandOutcome:
        seq = _int(p[0], -1)
        if not self.navigator.store.set_current(seq):
            return CommandOutcome(DENIED, f"Mission item {seq} not in the mission")
        return CommandOutcome(ACCEPTED)

    def _pause_continue(self, p: tuple[float, ...]) -> CommandOutcome:
        if _int(p[0], -1) == 0:
            return self._navigator_outcome(self.navigator.select("loiter"), "Pause")
        return self._navigator_outcome(self.navigator.start_mission(), "Continue")

    # --- messages ----------------------------------------------------------------------
    def _set_message_interval(self, p: tuple[float, ...]) -> CommandOutcome:
        name = STREAM_OF_ID.get(_int(p[0]))
        interval_us = p[1]
        if name is None or not math.isfinite(interval_us):
            return CommandOutcome(DENIED)
        now = self.source.time_s
        schedule = self._schedule
        if interval_us == 0:
            schedule.reset(name, now)
        elif interval_us < 0:
            schedule.set_rate(name, 0.0, now)
        else:  # faster than the stream can go: as fast as it can, as PX4 does
            schedule.set_rate(name, min(1e6 / interval_us, STREAMS[name].max_hz), now)
        return CommandOutcome(ACCEPTED)

    def _get_message_interval(self, p: tuple[float, ...]) -> CommandOutcome:
        msg_id = _int(p[0])
        name = STREAM_OF_ID.get(msg_id)
        if name is None:
            return CommandOutcome(DENIED)
        reply = self.telemetry.mav.message_interval_encode(msg_id,
                                                           self._schedule.interval_us(name))
        return CommandOutcome(ACCEPTED, follow_up=(reply,))

    def _request_message(self, p: tuple[float, ...]) -> CommandOutcome:
        msg_id = _int(p[0])
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            reply = self.telemetry.autopilot_version()
        elif msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            reply = self.telemetry.heartbeat()
        elif msg_id in STREAM_OF_ID:
            reply = self.telemetry.build(STREAM_OF_ID[msg_id], self._link)
        else:
            return CommandOutcome(DENIED)
        if reply is None:  # the truth, where nobody knows it (HIL)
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
