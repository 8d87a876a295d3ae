"""The flight summary at the top of the report: Flight Review's info table
(``plotted_tables.py``, ``get_info_table_html``) from the flight schema.

* **start** in UTC: the first time the GNSS receiver gave (Flight Review's "Logging Start"),
  else the vehicle's boot time the log states, else the log's own clock where it is Unix time;
* **duration** of the log, time **armed**, and the time in each mode;
* **distance** (the sum of the steps between consecutive valid local positions, as Flight
  Review adds them), the **maximum altitude difference** (the range of the local z), the
  **average and maximum speeds** (3-D, horizontal, up and down, from the valid local
  velocities);
* the **maximum tilt** (the angle between the body's z and the vertical, arccos(cos roll cos
  pitch)) and **rotation speed** (the norm of the body rates);
* **battery**: the voltage at the start, its minimum and at the end, the average (while armed)
  and maximum current, the energy drawn (the integral of voltage times current);
* the vehicle: autopilot, firmware, hardware, vehicle type, airframe (``SYS_AUTOSTART``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from flightdata.flight import JsonValue
from replay.flight_report.plots import Context, round_or_none


def _utc(t: float | None) -> str | None:
    if t is None or not math.isfinite(t) or t <= 0:
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


def start_utc(ctx: Context) -> tuple[str | None, str | None]:
    """(the start in UTC, where it came from) (module doc)."""
    f = ctx.flight
    if f.has("gps", "time_utc_s"):
        utc = ctx.column("gps", "time_utc_s")
        ok = np.flatnonzero(np.isfinite(utc) & (utc > 1e9))
        if ok.size:
            i = int(ok[0])
            # back to the log's start from the first fix's own time
            at = float(utc[i] - ctx.times("gps")[i])
            return _utc(at), "the GNSS receiver's UTC time"
    if f.vehicle.get("boot_time_utc"):
        return f.vehicle["boot_time_utc"], "the boot time the log states"
    if getattr(f, "time_base", "") == "unix":
        return _utc(ctx.origin), "the log's own clock"
    return None, None


def _valid(ctx: Context, *flags: str) -> np.ndarray:
    n = len(ctx.times("local_position"))
    ok = np.ones(n, dtype=bool)
    for name in flags:
        if ctx.has("local_position", name):
            ok &= ctx.column("local_position", name) > 0
    return ok


def motion(ctx: Context) -> dict[str, JsonValue]:
    """Distance, altitude difference and speeds from the local position (module doc)."""
    if not ctx.has("local_position", "x"):
        return {}
    x, y, z = (ctx.column("local_position", k) for k in ("x", "y", "z"))
    ok = _valid(ctx, "xy_valid", "z_valid") & np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
    steps = ok[1:] & ok[:-1]
    d = np.sqrt(np.diff(x) ** 2 + np.diff(y) ** 2 + np.diff(z) ** 2)
    out: dict[str, JsonValue] = {
        "distance_m": round_or_none(float(np.sum(d[steps])) if steps.any() else None),
        "max_altitude_difference_m": round_or_none(
            float(np.ptp(z[ok])) if ok.any() else None)}
    if ctx.has("local_position", "vx"):
        vx, vy, vz = (ctx.column("local_position", k) for k in ("vx", "vy", "vz"))
        good = (_valid(ctx, "v_xy_valid", "v_z_valid") & np.isfinite(vx) & np.isfinite(vy)
                & np.isfinite(vz))
        if good.any():
            h = np.hypot(vx[good], vy[good])
            s = np.sqrt(h ** 2 + vz[good] ** 2)
            out.update(average_speed_m_s=round_or_none(float(np.mean(s))),
                       max_speed_m_s=round_or_none(float(np.max(s))),
                       max_horizontal_speed_m_s=round_or_none(float(np.max(h))),
                       max_speed_up_m_s=round_or_none(float(np.max(-vz[good]))),
                       max_speed_down_m_s=round_or_none(float(np.max(vz[good]))))
    return out


def attitude(ctx: Context) -> dict[str, JsonValue]:
    out: dict[str, JsonValue] = {}
    if ctx.has("attitude", "roll", "pitch"):
        tilt = np.degrees(np.arccos(np.clip(np.cos(ctx.column("attitude", "roll"))
                                            * np.cos(ctx.column("attitude", "pitch")), -1, 1)))
        out["max_tilt_deg"] = round_or_none(float(np.nanmax(tilt)))
    topic = "angular_velocity" if ctx.has("angular_velocity", "roll_rate") else "attitude"
    if ctx.has(topic, "roll_rate"):
        norm = np.sqrt(sum(ctx.column(topic, f"{a}_rate") ** 2
                           for a in ("roll", "pitch", "yaw")))
        out["max_rotation_speed_deg_s"] = round_or_none(float(np.degrees(np.nanmax(norm))))
    return out


def battery(ctx: Context) -> dict[str, JsonValue]:
    if not ctx.has("sys_status", "battery_voltage_v"):
        return {}
    t = ctx.times("sys_status")
    v = ctx.column("sys_status", "battery_voltage_v")
    i = ctx.column("sys_status", "battery_current_a")
    ok = np.isfinite(v) & (v > 0)  # a vehicle without a battery monitor sends 0 V
    if not ok.any():
        return {}
    out: dict[str, JsonValue] = {
        "voltage_start_v": round_or_none(float(v[ok][0])),
        "voltage_min_v": round_or_none(float(np.min(v[ok]))),
        "voltage_end_v": round_or_none(float(v[ok][-1]))}
    good = ok & np.isfinite(i)
    if good.any() and np.nanmax(i) > 0.1:  # Flight Review leaves out a current sensor's 0
        armed = ctx.armed(t) & good
        out["current_average_a"] = round_or_none(float(np.mean(i[armed if armed.any()
                                                                  else good])))
        out["current_max_a"] = round_or_none(float(np.max(i[good])))
        power = v[good] * i[good]
        tt = t[good]
        out["energy_wh"] = round_or_none(float(np.sum(0.5 * (power[1:] + power[:-1])
                                                      * np.diff(tt))) / 3600.0)
    if ctx.has("sys_status", "battery_remaining_pct"):
        r = ctx.column("sys_status", "battery_remaining_pct")
        r = r[np.isfinite(r)]
        out["remaining_start_pct"] = round_or_none(float(r[0]))
        out["remaining_end_pct"] = round_or_none(float(r[-1]))
    return out


def modes(ctx: Context) -> dict[str, JsonValue]:
    """Seconds armed, and seconds in each mode while armed (all the log when never armed)."""
    if not ctx.modes:
        return {}
    armed = sum(m.end - m.start for m in ctx.modes if m.armed)
    per: dict[str, float] = {}
    for m in ctx.modes:
        if m.armed or not armed:
            per[m.mode] = per.get(m.mode, 0.0) + (m.end - m.start)
    return {"armed_s": round_or_none(armed),
            "modes_s": {k: round_or_none(v) for k, v in per.items()}}


def flight_summary(ctx: Context) -> dict[str, JsonValue]:
    """The summary as JSON (module doc): every figure is null where the log lacks its data."""
    f = ctx.flight
    when, source = start_utc(ctx)
    v = f.vehicle
    path = getattr(f, "path", None)
    out: dict[str, JsonValue] = {
        "log": path.name if path is not None else None, "format": f.format,
        "start_utc": when, "start_source": source,
        "duration_s": round_or_none(ctx.end - ctx.origin),
        "autopilot": v.get("autopilot"), "firmware": v.get("firmware"),
        "hardware": v.get("hardware"), "vehicle_type": v.get("vehicle_type"),
        "airframe": v.get("airframe"), "sysid": v.get("sysid")}
    for part in (modes(ctx), motion(ctx), attitude(ctx), battery(ctx)):
        out.update(part)
    return out


#: the summary's rows as the page shows them: key, label, unit
ROWS = (
    ("start_utc", "start (UTC)", ""), ("duration_s", "log duration", "s"),
    ("armed_s", "armed", "s"), ("autopilot", "autopilot", ""), ("firmware", "firmware", ""),
    ("hardware", "hardware", ""), ("vehicle_type", "vehicle type", ""),
    ("airframe", "airframe (SYS_AUTOSTART)", ""), ("distance_m", "distance", "m"),
    ("max_altitude_difference_m", "max altitude difference", "m"),
    ("average_speed_m_s", "average speed", "m/s"), ("max_speed_m_s", "max speed", "m/s"),
    ("max_horizontal_speed_m_s", "max horizontal speed", "m/s"),
    ("max_speed_up_m_s", "max speed up", "m/s"), ("max_speed_down_m_s", "max speed down", "m/s"),
    ("max_tilt_deg", "max tilt", "deg"),
    ("max_rotation_speed_deg_s", "max rotation speed", "deg/s"),
    ("voltage_start_v", "battery at the start", "V"), ("voltage_min_v", "battery minimum", "V"),
    ("voltage_end_v", "battery at the end", "V"),
    ("current_average_a", "average current (armed)", "A"),
    ("current_max_a", "max current", "A"), ("energy_wh", "energy drawn", "Wh"),
    ("remaining_start_pct", "remaining at the start", "%"),
    ("remaining_end_pct", "remaining at the end", "%"),
)
