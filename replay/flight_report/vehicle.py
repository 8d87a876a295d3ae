"""The vehicle's sections: power and hover thrust, and the GNSS receiver (Flight Review's
"Power", "Thrust and Magnetic Field", "GPS Uncertainty" and "GPS Noise & Jamming" plots,
``configured_plots.py``).

Power: the battery's voltage and current (topic ``sys_status``: PX4's battery_status,
MAVLink's SYS_STATUS) and what is left, the collective thrust setpoint (``rates_setpoint``,
else ``attitude_setpoint``) beside PX4's hover thrust estimate (``hover_thrust``:
hover_thrust_estimate) and the ``MPC_THR_HOVER`` it started from. GNSS: the horizontal and
vertical accuracy, the satellites used and the fix type; the receiver's noise level and
jamming indicator where the log has them (ULogs: vehicle_gps_position).
"""

from __future__ import annotations

import numpy as np

from flightdata.flight import JsonValue
from replay.flight_report.plots import (
    COLORS8,
    Context,
    Section,
    add_line,
    finish,
    round_or_none,
    thin,
    time_figure,
)


def _stats(values: np.ndarray) -> dict[str, JsonValue]:
    v = values[np.isfinite(values)]
    if not v.size:
        return {}
    return {"min": round_or_none(float(v.min())), "median": round_or_none(float(np.median(v))),
            "max": round_or_none(float(v.max()))}


def power_section(ctx: Context) -> Section:
    from bokeh.models import LinearAxis, Range1d, Span

    sec = Section("power", "Power and hover thrust",
                  "The battery's voltage and current (on the right axis), and the collective "
                  "thrust setpoint beside PX4's hover thrust estimate.")
    if ctx.has("sys_status", "battery_voltage_v") and not np.nanmax(
            ctx.column("sys_status", "battery_voltage_v")) > 0:
        sec.notes.append("the battery voltage reads 0 (no battery monitor)")
    elif ctx.has("sys_status", "battery_voltage_v"):
        p = time_figure(ctx, "Battery", "voltage [V]")
        t = ctx.times("sys_status")
        add_line(p, t, ctx.column("sys_status", "battery_voltage_v"), "voltage [V]", COLORS8[0])
        current = ctx.column("sys_status", "battery_current_a")
        if np.isfinite(current).any():
            top = float(np.nanmax(current))
            p.extra_y_ranges = {"current": Range1d(0, max(top * 1.1, 1.0))}
            p.add_layout(LinearAxis(y_range_name="current", axis_label="current [A]"), "right")
            tc, ic = thin(t, current)
            p.line(tc, ic, line_color=COLORS8[1], legend_label="current [A]",
                   y_range_name="current")
        sec.plots.append(finish(p))
        sec.facts["voltage_v"] = _stats(ctx.column("sys_status", "battery_voltage_v"))
        sec.facts["current_a"] = _stats(current)
    else:
        sec.notes.append("the log has no battery readings")
    thrust_topic = next((t for t in ("rates_setpoint", "attitude_setpoint")
                         if ctx.has(t, "thrust")), None)
    if thrust_topic is not None or ctx.has("hover_thrust", "hover_thrust"):
        p = time_figure(ctx, "Thrust and hover thrust", "normalised thrust [0, 1]")
        if thrust_topic is not None:
            add_line(p, ctx.times(thrust_topic), ctx.column(thrust_topic, "thrust"),
                     f"thrust setpoint ({thrust_topic})", COLORS8[2])
            sec.facts["thrust"] = _stats(ctx.column(thrust_topic, "thrust")
                                         [ctx.armed(ctx.times(thrust_topic))])
        if ctx.has("hover_thrust", "hover_thrust"):
            hover = ctx.column("hover_thrust", "hover_thrust")
            add_line(p, ctx.times("hover_thrust"), hover, "hover thrust estimate", COLORS8[3],
                     width=2.0)
            sec.facts["hover_thrust"] = _stats(hover)
        start = ctx.flight.parameters.get("MPC_THR_HOVER")
        if start is not None:
            p.add_layout(Span(location=start, dimension="width", line_color=COLORS8[3],
                              line_dash="dotted", line_width=1.5))
            sec.facts["MPC_THR_HOVER"] = round_or_none(start)
        sec.plots.append(finish(p))
    if not ctx.has("hover_thrust", "hover_thrust"):
        sec.notes.append("the log has no hover thrust estimate (PX4 hover_thrust_estimate)")
    return sec


def gps_section(ctx: Context) -> Section:
    sec = Section("gps", "GNSS accuracy, satellites and jamming",
                  "The receiver's horizontal and vertical accuracy, the satellites it used and "
                  "its fix (3: 3-D, 4: DGPS, 5-6: RTK); its noise level and jamming indicator "
                  "where the log has them.")
    if not ctx.has("gps", "fix_type") and not ctx.has("gps", "eph_m"):
        sec.notes.append("the log has no GNSS receiver")
        return sec
    t = ctx.times("gps")
    p = time_figure(ctx, "GNSS uncertainty", "[m], count")
    for i, (column, label) in enumerate((("eph_m", "horizontal accuracy [m]"),
                                         ("epv_m", "vertical accuracy [m]"),
                                         ("satellites", "satellites used"),
                                         ("fix_type", "fix type"))):
        if ctx.has("gps", column):
            values = ctx.column("gps", column)
            add_line(p, t, values, label, COLORS8[2 * i % 8], step=column in (
                "satellites", "fix_type"))
            sec.facts[column] = _stats(values)
    sec.plots.append(finish(p))
    if ctx.has("gps", "jamming_indicator") or ctx.has("gps", "noise_per_ms"):
        q = time_figure(ctx, "GNSS noise and jamming", "")
        for i, (column, label) in enumerate((("noise_per_ms", "noise per ms"),
                                             ("jamming_indicator", "jamming indicator"))):
            if ctx.has("gps", column):
                values = ctx.column("gps", column)
                add_line(q, t, values, label, COLORS8[i])
                sec.facts[column] = _stats(values)
        sec.plots.append(finish(q))
    else:
        sec.notes.append("the log carries no noise or jamming figures of the receiver")
    return sec
