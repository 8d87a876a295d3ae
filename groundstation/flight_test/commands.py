"""PX4's commands, as a ground station sends them: COMMAND_LONG, answered by COMMAND_ACK.

A command is sent again when no acknowledgement came (a lost datagram) up to
:data:`RETRIES` times, a second of wall time apart; MAV_RESULT_IN_PROGRESS is waited out.
What the modes are: PX4's custom modes (``px4_custom_mode.h``), set with MAV_CMD_DO_SET_MODE
(``param1`` MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ``param2`` the main mode, ``param3`` the
sub mode), as QGroundControl and MAVSDK set them.
"""

from __future__ import annotations

import math
from typing import Protocol

from flightdata.mavlink.dialect import mavlink

RETRIES = 3
ACK_WAIT_S = 1.0
IN_PROGRESS_WAIT_S = 10.0
NAN = math.nan

PX4_OFFBOARD = (6, 0)
PX4_HOLD = (4, 3)  # AUTO.LOITER
RESULTS = {v: k[len("MAV_RESULT_"):].lower().replace("_", " ")
           for k, v in vars(mavlink).items()
           if k.startswith("MAV_RESULT_") and k != "MAV_RESULT_ENUM_END"}


class Session(Protocol):
    """What commands need of the running test (``runner.FlightTestSession``)."""

    sysid: int
    compid: int

    def send(self, msg: mavlink.MAVLink_message) -> None: ...
    def acks_since(self, command: int, wall_s: float) -> int | None: ...
    def wall(self) -> float: ...
    def pump(self) -> None: ...


class CommandFailed(Exception):
    """A command the vehicle refused or never answered; the text says which and why."""

    def __init__(self, name: str, result: int | None) -> None:
        self.name, self.result = name, result
        why = "no answer" if result is None else RESULTS.get(result, f"result {result}")
        super().__init__(f"{name}: {why}")


def command(session: Session, name: str, command_id: int, *params: float) -> int:
    """Send a COMMAND_LONG and wait for its COMMAND_ACK; returns MAV_RESULT_ACCEPTED, or
    raises :class:`CommandFailed` with the refusal (or the silence)."""
    values = [float(p) for p in params] + [0.0] * (7 - len(params))
    for confirmation in range(RETRIES):
        sent = session.wall()
        session.send(mavlink.MAVLink_command_long_message(
            session.sysid, session.compid, command_id, confirmation, *values))
        deadline = sent + ACK_WAIT_S
        while session.wall() < deadline:
            session.pump()
            result = session.acks_since(command_id, sent)
            if result is None:
                continue
            if result == mavlink.MAV_RESULT_IN_PROGRESS:
                deadline = max(deadline, session.wall() + IN_PROGRESS_WAIT_S)
                continue
            if result != mavlink.MAV_RESULT_ACCEPTED:
                raise CommandFailed(name, result)
            return result
    raise CommandFailed(name, None)


def arm(session: Session) -> None:
    command(session, "arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)


def disarm(session: Session) -> None:
    command(session, "disarm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)


def takeoff(session: Session, altitude_amsl_m: float = NAN) -> None:
    """MAV_CMD_NAV_TAKEOFF: PX4 climbs to ``altitude_amsl_m`` (NaN: MIS_TAKEOFF_ALT above
    home), then holds (AUTO.LOITER)."""
    command(session, "takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN,
            altitude_amsl_m)


def land(session: Session) -> None:
    command(session, "land", mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)


def set_mode(session: Session, name: str, main_mode: int, sub_mode: int = 0) -> None:
    command(session, f"mode {name}", mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main_mode, sub_mode)


def tell_to_land(session: Session) -> None:
    """The last word of a test that could not go on: MAV_CMD_NAV_LAND, sent a few times
    without waiting (the link may be gone)."""
    for _ in range(RETRIES):
        session.send(mavlink.MAVLink_command_long_message(
            session.sysid, session.compid, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, NAN, NAN,
            NAN, NAN))
