"""What the vehicle under test says, as the test needs it: which system it is, its clock, its
arming, mode and landing, its acknowledgements and its messages.

:class:`VehicleWatch` is a hook on the ground station (``GroundStation.message_hooks``): the
station decodes everything into its buffers (which the figures read afterwards) and the watch
keeps the latest of what the sequence decides on. The vehicle's clock is its boot time, read
from the time stamps of its messages: every wait of the test is in that time, so a PX4 SITL in
lockstep can run faster or slower than the wall clock and the test flies the same.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from flightdata.decoder import is_vehicle_heartbeat
from flightdata.flight import plain_text
from flightdata.mavlink.dialect import MavlinkMessage, mavlink, px4_mode_name
from flightdata.mavlink.param_values import decode_value, param_name

#: messages whose time_boot_ms is the vehicle's clock
CLOCK_MESSAGES = frozenset({"ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                            "ATTITUDE_TARGET", "ATTITUDE_QUATERNION",
                            "POSITION_TARGET_LOCAL_NED", "SCALED_PRESSURE"})
PREARM_CHECK = mavlink.MAV_SYS_STATUS_PREARM_CHECK
SEVERITY = {mavlink.MAV_SEVERITY_EMERGENCY: "EMERGENCY", mavlink.MAV_SEVERITY_ALERT: "ALERT",
            mavlink.MAV_SEVERITY_CRITICAL: "CRITICAL", mavlink.MAV_SEVERITY_ERROR: "ERROR",
            mavlink.MAV_SEVERITY_WARNING: "WARNING", mavlink.MAV_SEVERITY_NOTICE: "NOTICE",
            mavlink.MAV_SEVERITY_INFO: "INFO", mavlink.MAV_SEVERITY_DEBUG: "DEBUG"}
LANDED_STATES = {mavlink.MAV_LANDED_STATE_UNDEFINED: "undefined",
                 mavlink.MAV_LANDED_STATE_ON_GROUND: "on ground",
                 mavlink.MAV_LANDED_STATE_IN_AIR: "in air",
                 mavlink.MAV_LANDED_STATE_TAKEOFF: "taking off",
                 mavlink.MAV_LANDED_STATE_LANDING: "landing"}


@dataclass(frozen=True)
class VehicleMessage:
    """A STATUSTEXT, at the vehicle's time."""

    t_boot_s: float
    severity: str
    text: str

    def as_dict(self) -> dict[str, Any]:
        return {"t_boot_s": round(self.t_boot_s, 3), "severity": self.severity,
                "text": self.text}


@dataclass
class Ack:
    result: int
    wall_s: float


@dataclass
class VehicleWatch:
    """The latest of what the vehicle said (see the module doc)."""

    #: the system to test (None: the first autopilot heard)
    sysid: int | None = None
    wall_clock: Callable[[], float] = time.monotonic
    compid: int | None = None
    autopilot: int | None = None
    armed: bool = False
    custom_mode: int | None = None
    system_status: int | None = None
    landed_state: int | None = None
    prearm_ok: bool | None = None
    #: the vehicle's boot clock, s (NaN until a stamped message)
    clock_s: float = math.nan
    last_heard_wall_s: float = -math.inf
    position_ned: tuple[float, float, float] | None = None
    velocity_ned: tuple[float, float, float] | None = None
    attitude: tuple[float, float, float] | None = None
    thrust_setpoint: float | None = None
    home_alt_m: float | None = None
    messages: list[VehicleMessage] = field(default_factory=list)
    acks: dict[int, Ack] = field(default_factory=dict)
    #: parameters the vehicle sent (PARAM_VALUE), decoded
    parameters: dict[str, float] = field(default_factory=dict)
    #: called with each new vehicle message (for a progress line)
    on_message: Callable[[VehicleMessage], None] | None = None

    @property
    def mode(self) -> str:
        return px4_mode_name(self.custom_mode) if self.custom_mode is not None else "unknown"

    @property
    def landed(self) -> str:
        return LANDED_STATES.get(self.landed_state, "unknown") if self.landed_state is not None \
            else "unknown"

    @property
    def heard(self) -> bool:
        return self.compid is not None

    def silent_for_s(self) -> float:
        return self.wall_clock() - self.last_heard_wall_s

    # --- the hook ------------------------------------------------------------------------
    def __call__(self, msg: MavlinkMessage, _ground_t: float) -> None:
        header = msg._header
        mtype = msg._type
        if self.compid is None:
            if mtype != "HEARTBEAT" or not is_vehicle_heartbeat(msg) or \
                    header.srcComponent != mavlink.MAV_COMP_ID_AUTOPILOT1 or \
                    (self.sysid is not None and header.srcSystem != self.sysid):
                return
            self.sysid, self.compid, self.autopilot = (header.srcSystem, header.srcComponent,
                                                       msg.autopilot)
        if header.srcSystem != self.sysid or header.srcComponent != self.compid:
            return
        self.last_heard_wall_s = self.wall_clock()
        if mtype in CLOCK_MESSAGES and msg.time_boot_ms:
            self.clock_s = msg.time_boot_ms * 1e-3
        handler = _HANDLERS.get(mtype)
        if handler is not None:
            handler(self, msg)

    def _heartbeat(self, msg: MavlinkMessage) -> None:
        self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.custom_mode = msg.custom_mode
        self.system_status = msg.system_status

    def _sys_status(self, msg: MavlinkMessage) -> None:
        self.prearm_ok = bool(msg.onboard_control_sensors_health & PREARM_CHECK)

    def _extended_sys_state(self, msg: MavlinkMessage) -> None:
        self.landed_state = msg.landed_state

    def _local_position(self, msg: MavlinkMessage) -> None:
        self.position_ned = (msg.x, msg.y, msg.z)
        self.velocity_ned = (msg.vx, msg.vy, msg.vz)

    def _attitude(self, msg: MavlinkMessage) -> None:
        self.attitude = (msg.roll, msg.pitch, msg.yaw)

    def _attitude_target(self, msg: MavlinkMessage) -> None:
        self.thrust_setpoint = msg.thrust

    def _home(self, msg: MavlinkMessage) -> None:
        self.home_alt_m = msg.altitude * 1e-3

    def _statustext(self, msg: MavlinkMessage) -> None:
        text = plain_text(msg.text if isinstance(msg.text, str) else str(msg.text))
        message = VehicleMessage(self.clock_s, SEVERITY.get(msg.severity, str(msg.severity)),
                                 text)
        self.messages.append(message)
        if self.on_message is not None:
            self.on_message(message)

    def _command_ack(self, msg: MavlinkMessage) -> None:
        self.acks[msg.command] = Ack(msg.result, self.wall_clock())

    def _param_value(self, msg: MavlinkMessage) -> None:
        bytewise = self.autopilot == mavlink.MAV_AUTOPILOT_PX4
        self.parameters[param_name(msg.param_id)] = decode_value(msg.param_value,
                                                                 msg.param_type, bytewise)

    def last_warning(self, since_s: float = -math.inf) -> str | None:
        """The newest warning or worse the vehicle sent after ``since_s`` (its clock)."""
        for m in reversed(self.messages):
            if m.t_boot_s < since_s:
                break
            if m.severity in ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING"):
                return m.text
        return None


_HANDLERS: dict[str, Callable[[VehicleWatch, MavlinkMessage], None]] = {
    "HEARTBEAT": VehicleWatch._heartbeat,
    "SYS_STATUS": VehicleWatch._sys_status,
    "EXTENDED_SYS_STATE": VehicleWatch._extended_sys_state,
    "LOCAL_POSITION_NED": VehicleWatch._local_position,
    "ATTITUDE": VehicleWatch._attitude,
    "ATTITUDE_TARGET": VehicleWatch._attitude_target,
    "HOME_POSITION": VehicleWatch._home,
    "STATUSTEXT": VehicleWatch._statustext,
    "COMMAND_ACK": VehicleWatch._command_ack,
    "PARAM_VALUE": VehicleWatch._param_value,
}
