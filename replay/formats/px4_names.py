"""PX4's own codes in a ULog, as the flight schema names them.

``vehicle_status.nav_state`` (PX4's NAVIGATION_STATE) -> the mode name and HEARTBEAT
``custom_mode`` PX4 reports over MAVLink for it (its mavlink module's ``get_px4_custom_mode``),
so a ULog's ``status.mode`` reads as a tlog's ("POSCTL", "AUTO.MISSION", "OFFBOARD"...).
States PX4 has renumbered across versions (6-9, 11, 16) get ``NAV_STATE<n>``.
"""

from __future__ import annotations

from flightdata.mavlink.dialect import px4_custom_mode

#: nav_state -> (name, PX4 main mode, sub mode)
NAV_STATES: dict[int, tuple[str, int, int]] = {
    0: ("MANUAL", 1, 0),
    1: ("ALTCTL", 2, 0),
    2: ("POSCTL", 3, 0),
    3: ("AUTO.MISSION", 4, 4),
    4: ("AUTO.LOITER", 4, 3),
    5: ("AUTO.RTL", 4, 5),
    10: ("ACRO", 5, 0),
    12: ("AUTO.LAND", 4, 6),  # DESCEND: PX4 reports it as AUTO.LAND
    13: ("MANUAL", 1, 0),  # TERMINATION
    14: ("OFFBOARD", 6, 0),
    15: ("STABILIZED", 7, 0),
    17: ("AUTO.TAKEOFF", 4, 2),
    18: ("AUTO.LAND", 4, 6),
    19: ("AUTO.FOLLOW_TARGET", 4, 8),
    20: ("AUTO.PRECLAND", 4, 9),
    21: ("POSCTL.ORBIT", 3, 3),
    22: ("AUTO.VTOL_TAKEOFF", 4, 10),
}

ARMING_STATE_ARMED = 2  # vehicle_status.arming_state
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4


def nav_state_mode(nav_state: int) -> tuple[str, int]:
    """(mode name, HEARTBEAT custom_mode) of a PX4 nav_state."""
    entry = NAV_STATES.get(int(nav_state))
    if entry is None:
        return f"NAV_STATE{int(nav_state)}", 0
    name, main, sub = entry
    return name, px4_custom_mode(main, sub)


def version_text(ver_sw_release: int | None) -> str | None:
    """PX4's ``ver_sw_release`` (0xMMmmpptt) as "v1.14.0", "v1.15.0-beta", ... (None: 0)."""
    if not ver_sw_release:
        return None
    v = int(ver_sw_release)
    major, minor, patch, kind = (v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF
    suffix = ("" if kind == 255 else "-rc" if kind >= 192 else "-beta" if kind >= 128
              else "-alpha" if kind >= 64 else "-dev")
    return f"v{major}.{minor}.{patch}{suffix}"
