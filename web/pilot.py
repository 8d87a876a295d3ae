"""What a pilot looks at, as text: battery, GNSS fix and altitude.

One wording for the live panel (:class:`web.view.LiveView`) and ``aliv monitor``'s status
line, from the live station's status of a vehicle (``battery``, ``gps``, ``altitude``: the
station's ``status()``, numbers or None). Plain Python: the headless monitor imports it
without the browser view's packages.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: MAVLink's GPS_FIX_TYPE (GPS_RAW_INT.fix_type), as the schema's ``gps.fix_type`` keeps it.
FIX_NAMES = {0: "no GPS", 1: "no fix", 2: "2D fix", 3: "3D fix", 4: "DGPS", 5: "RTK float",
             6: "RTK fixed", 7: "static", 8: "PPP"}


def _num(figures: Mapping[str, Any] | None, key: str) -> float | None:
    value = None if figures is None else figures.get(key)
    return float(value) if isinstance(value, int | float) else None


def battery_text(battery: Mapping[str, Any] | None) -> str:
    """``battery 15.8 V 87%`` (``battery -`` before SYS_STATUS, or when it says nothing)."""
    volts, pct = _num(battery, "voltage_v"), _num(battery, "remaining_pct")
    parts = ([f"{volts:.1f} V"] if volts is not None else []) + (
        [f"{pct:.0f}%"] if pct is not None else [])
    return "battery " + (" ".join(parts) or "-")


def gps_text(gps: Mapping[str, Any] | None) -> str:
    """``GPS 3D fix 12 sat eph 0.9 m`` (``GPS -`` before GPS_RAW_INT)."""
    fix = _num(gps, "fix_type")
    if fix is None:
        return "GPS -"
    sats, eph = _num(gps, "satellites"), _num(gps, "eph_m")
    parts = [FIX_NAMES.get(int(fix), f"fix {int(fix)}")]
    if sats is not None:
        parts.append(f"{sats:.0f} sat")
    if eph is not None:
        parts.append(f"eph {eph:.1f} m")
    return "GPS " + " ".join(parts)


def altitude_text(altitude: Mapping[str, Any] | None) -> str:
    """``alt 2.3 m`` (the vehicle's own estimate, up from its origin), ``alt 2.3 m (ground
    full)`` from the ground's altitude KF, ``alt -`` before either."""
    metres = _num(altitude, "m")
    if metres is None:
        return "alt -"
    source = str((altitude or {}).get("source", ""))
    metres = round(metres, 1) + 0.0  # on the ground: "0.0", not "-0.0"
    return f"alt {metres:.1f} m" + ("" if source == "local_position" else f" ({source})")


def pilot_figures(vehicle: Mapping[str, Any]) -> tuple[str, str, str]:
    """Battery, GPS and altitude of one vehicle of the station's status."""
    return (battery_text(vehicle.get("battery")), gps_text(vehicle.get("gps")),
            altitude_text(vehicle.get("altitude")))
