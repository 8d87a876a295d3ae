"""The flight controller's modes as PX4 reports them over MAVLink.

:class:`~analysis.control.flight_controller.FlightController` names its modes after what PX4 does;
here is the PX4 custom mode (HEARTBEAT ``custom_mode``) of each, the HEARTBEAT flags and
the landed state (EXTENDED_SYS_STATE), which MAVSDK reads for ``armed``, ``flight_mode`` and
``in_air``.
"""

from __future__ import annotations

from groundstation.link.protocol import mavlink, px4_custom_mode

# PX4 main modes and AUTO sub modes (px4_custom_mode.h)
PX4_ALTCTL = 2
PX4_POSCTL = 3
PX4_AUTO = 4
PX4_OFFBOARD = 6
PX4_AUTO_READY = 1
PX4_AUTO_TAKEOFF = 2
PX4_AUTO_LOITER = 3
PX4_AUTO_MISSION = 4
PX4_AUTO_LAND = 6

#: FlightController mode -> PX4 (main mode, sub mode).
PX4_MODE_OF: dict[str, tuple[int, int]] = {
    "ready": (PX4_AUTO, PX4_AUTO_READY),
    "takeoff": (PX4_AUTO, PX4_AUTO_TAKEOFF),
    "hold": (PX4_AUTO, PX4_AUTO_LOITER),
    "land": (PX4_AUTO, PX4_AUTO_LAND),
    "offboard": (PX4_OFFBOARD, 0),
    "manoeuvre": (PX4_AUTO, PX4_AUTO_MISSION),  # a scheduled flight, as a mission is
}


def custom_mode_of(mode: str) -> int:
    return px4_custom_mode(*PX4_MODE_OF[mode])


def base_mode_of(mode: str, armed: bool) -> int:
    """HEARTBEAT base_mode: custom modes in use, armed, and the kind of control (as PX4)."""
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if mode in ("offboard", "takeoff", "hold", "land", "manoeuvre"):
        flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    if mode != "offboard":
        flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def system_status_of(armed: bool) -> int:
    return mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY


def landed_state_of(mode: str, armed: bool) -> int:
    """What PX4's land detector would say, judged from the mode (MAVSDK's ``in_air``)."""
    if not armed or mode == "ready":
        return mavlink.MAV_LANDED_STATE_ON_GROUND
    if mode == "takeoff":
        return mavlink.MAV_LANDED_STATE_TAKEOFF
    if mode == "land":
        return mavlink.MAV_LANDED_STATE_LANDING
    return mavlink.MAV_LANDED_STATE_IN_AIR
