"""The vehicle's modes as PX4 reports them over MAVLink.

Two layers, as in PX4. :class:`~analysis.control.flight_controller.FlightController` has the
flight modes it can fly (``ready``, ``takeoff``, ``hold``, ``land``, ``offboard``,
``manoeuvre``); the navigation state (PX4's ``vehicle_status.nav_state``) is what the operator
chose and what HEARTBEAT reports: :class:`~groundstation.autopilot.navigator.Navigator` keeps
it and flies the automatic ones (mission, RTL, a reposition in Hold) with the controller's
modes. Here are the PX4 custom modes (HEARTBEAT ``custom_mode``) of each navigation state,
the HEARTBEAT flags and the landed state (EXTENDED_SYS_STATE), which MAVSDK reads for
``armed``, ``flight_mode`` and ``in_air``.

Mode numbers: PX4's ``src/modules/commander/px4_custom_mode.h``.
"""

from __future__ import annotations

from flightdata.mavlink.dialect import mavlink, px4_custom_mode

# PX4 main modes and AUTO sub modes (px4_custom_mode.h)
PX4_MANUAL = 1
PX4_ALTCTL = 2
PX4_POSCTL = 3
PX4_AUTO = 4
PX4_ACRO = 5
PX4_OFFBOARD = 6
PX4_STABILIZED = 7
PX4_AUTO_READY = 1
PX4_AUTO_TAKEOFF = 2
PX4_AUTO_LOITER = 3
PX4_AUTO_MISSION = 4
PX4_AUTO_RTL = 5
PX4_AUTO_LAND = 6

#: FlightController mode -> PX4 (main mode, sub mode), when no navigation state says more.
PX4_MODE_OF: dict[str, tuple[int, int]] = {
    "ready": (PX4_AUTO, PX4_AUTO_LOITER),  # on the ground, PX4 reports the mode selected: Hold
    "takeoff": (PX4_AUTO, PX4_AUTO_TAKEOFF),
    "hold": (PX4_AUTO, PX4_AUTO_LOITER),
    "land": (PX4_AUTO, PX4_AUTO_LAND),
    "offboard": (PX4_OFFBOARD, 0),
    "manoeuvre": (PX4_AUTO, PX4_AUTO_MISSION),  # a scheduled flight, as a mission is
}

#: Navigation states (PX4's NAVIGATION_STATE_*) -> PX4 (main mode, sub mode).
NAV_STATES: dict[str, tuple[int, int]] = {
    "loiter": (PX4_AUTO, PX4_AUTO_LOITER),  # "Hold" in QGroundControl and MAVSDK
    "posctl": (PX4_POSCTL, 0),
    "altctl": (PX4_ALTCTL, 0),
    "takeoff": (PX4_AUTO, PX4_AUTO_TAKEOFF),
    "land": (PX4_AUTO, PX4_AUTO_LAND),
    "rtl": (PX4_AUTO, PX4_AUTO_RTL),
    "mission": (PX4_AUTO, PX4_AUTO_MISSION),
    "offboard": (PX4_OFFBOARD, 0),
}
NAV_STATE_OF: dict[tuple[int, int], str] = {v: k for k, v in NAV_STATES.items()}


def nav_state_of_custom(main: int, sub: int) -> str | None:
    """The navigation state a DO_SET_MODE (main, sub) asks for, None if not one we fly.

    POSCTL's and OFFBOARD's sub modes do not matter (PX4's POSCTL_SLOW is a kind of
    POSCTL); a manual or stabilised mode needs sticks, which the simulated vehicle has not.
    """
    if main in (PX4_POSCTL, PX4_ALTCTL, PX4_OFFBOARD):
        sub = 0
    return NAV_STATE_OF.get((main, sub))


def nav_state_of_base(base_mode: int) -> str | None:
    """DO_SET_MODE without custom modes, as PX4's commander maps ``base_mode`` alone: AUTO
    is Mission, manual input with guided is Position (``Commander::handle_command``,
    VEHICLE_CMD_DO_SET_MODE); stabilised and manual need sticks: None."""
    if base_mode & mavlink.MAV_MODE_FLAG_AUTO_ENABLED:
        return "mission"
    if base_mode & mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED and \
            base_mode & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED:
        return "posctl"
    return None


def custom_mode_of(mode: str) -> int:
    """HEARTBEAT custom_mode of a controller mode (without a navigator)."""
    return px4_custom_mode(*PX4_MODE_OF[mode])


def custom_mode_of_nav(nav_state: str) -> int:
    return px4_custom_mode(*NAV_STATES[nav_state])


def base_mode_of(mode: str, armed: bool, nav_state: str | None = None) -> int:
    """HEARTBEAT base_mode: custom modes in use, armed, and the kind of control.

    As PX4's ``get_mavlink_navigation_mode()`` (``mavlink_main.cpp``): the AUTO modes and
    OFFBOARD set AUTO, STABILIZE and GUIDED; POSCTL sets MANUAL_INPUT, STABILIZE and GUIDED;
    ALTCTL sets MANUAL_INPUT and STABILIZE.
    """
    main = PX4_MODE_OF[mode][0] if nav_state is None else NAV_STATES[nav_state][0]
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if main in (PX4_AUTO, PX4_OFFBOARD):
        flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    elif main == PX4_POSCTL:
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    elif main == PX4_ALTCTL:
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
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
