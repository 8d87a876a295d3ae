"""The control sections: attitude and rate tracking (setpoint against estimate, as Flight
Review's "Roll Angle" and "Roll Angular Rate" plots, ``configured_plots.py``) and the step
response of each rate loop (its PID analysis page; :mod:`replay.flight_report.step_response`).

Where the rates come from: the rate setpoint is topic ``rates_setpoint`` (PX4's
vehicle_rates_setpoint, at the controller's rate), else the rates of ``attitude_setpoint``
(MAVLink's ATTITUDE_TARGET: tlogs and aliv's recordings); the measured rate is
``angular_velocity`` (PX4's vehicle_angular_velocity, what the rate controller flies on),
else the rates of ``attitude`` (older ULogs' vehicle_attitude, MAVLink's ATTITUDE). The
simulator's truth is drawn beside them in grey where the log has it (SITL).
"""

from __future__ import annotations

import numpy as np

from flightdata.flight import JsonValue
from replay.columns import held_from
from replay.flight_report.plots import (
    COLORS3,
    GRAY,
    Context,
    Section,
    add_line,
    finish,
    time_figure,
)
from replay.flight_report.step_response import AXES, StepResponse, step_response


def rate_sources(ctx: Context) -> tuple[str | None, str | None]:
    """(the rate setpoint's topic, the measured rate's topic), None where the log has none."""
    sp = next((t for t in ("rates_setpoint", "attitude_setpoint")
               if ctx.has(t, "roll_rate")), None)
    meas = next((t for t in ("angular_velocity", "attitude") if ctx.has(t, "roll_rate")), None)
    return sp, meas


def attitude_section(ctx: Context) -> Section:
    sec = Section("attitude", "Attitude tracking",
                  "Each angle as the vehicle estimated it against the attitude controller's "
                  "setpoint (a step line: the setpoint holds between updates), and the "
                  "simulator's truth in grey where the log has it.")
    if not ctx.has("attitude", "roll"):
        sec.notes.append("the log has no attitude")
        return sec
    t = ctx.times("attitude")
    for axis in AXES:
        p = time_figure(ctx, f"{axis.capitalize()} angle", "[deg]")
        if ctx.has("attitude_setpoint", axis):
            add_line(p, ctx.times("attitude_setpoint"),
                     np.degrees(ctx.column("attitude_setpoint", axis)), f"{axis} setpoint",
                     COLORS3[1], step=True)
        add_line(p, t, np.degrees(ctx.column("attitude", axis)), f"{axis} estimated",
                 COLORS3[0])
        if ctx.has("truth", axis):
            add_line(p, ctx.times("truth"), np.degrees(ctx.column("truth", axis)),
                     f"{axis} truth", GRAY, width=1.0)
        sec.plots.append(finish(p))
    if not ctx.has("attitude_setpoint", "roll"):
        sec.notes.append("the log has no attitude setpoint")
    return sec


def rates_section(ctx: Context) -> Section:
    sp, meas = rate_sources(ctx)
    sec = Section("rates", "Rate tracking",
                  "Each body rate the rate controller flew on against its setpoint, and the "
                  "simulator's truth in grey where the log has it.")
    sec.facts = {"setpoint_topic": sp, "measured_topic": meas}
    if meas is None:
        sec.notes.append("the log has no body rates")
        return sec
    for axis in AXES:
        p = time_figure(ctx, f"{axis.capitalize()} rate", "[deg/s]")
        if sp is not None:
            add_line(p, ctx.times(sp), np.degrees(ctx.column(sp, f"{axis}_rate")),
                     f"{axis} rate setpoint", COLORS3[1], step=True)
        add_line(p, ctx.times(meas), np.degrees(ctx.column(meas, f"{axis}_rate")),
                 f"{axis} rate ({meas})", COLORS3[0])
        if ctx.has("truth", f"{axis}_rate"):
            add_line(p, ctx.times("truth"), np.degrees(ctx.column("truth", f"{axis}_rate")),
                     f"{axis} rate truth", GRAY, width=1.0)
        sec.plots.append(finish(p))
    if sp is None:
        sec.notes.append("the log has no rate setpoint")
    return sec


def step_responses(ctx: Context) -> dict[str, StepResponse] | str:
    """Each axis's step response, or why there is none (module doc)."""
    sp, meas = rate_sources(ctx)
    if sp is None or meas is None:
        return ("the log has no rate setpoint" if sp is None else "the log has no body rates"
                ) + ": no step response"
    t = ctx.times(meas)
    t_sp = ctx.times(sp)
    keep = ctx.armed(t)
    return {axis: step_response(axis, t, held_from(t_sp, ctx.column(sp, f"{axis}_rate"), t),
                                ctx.column(meas, f"{axis}_rate"), keep) for axis in AXES}


def step_section(ctx: Context) -> tuple[Section, dict[str, JsonValue]]:
    """The step response section and the figures of ``--json``'s ``step_response``."""
    from bokeh.models import Range1d, Span
    from bokeh.plotting import figure

    sec = Section("step_response", "Rate loop step response",
                  "How each rate loop would answer a step of its setpoint, estimated from the "
                  "whole flight as Flight Review's PID analysis does (PID-Analyzer's Wiener "
                  "deconvolution of the measured rate by the rate setpoint over 1 s windows, "
                  "the most common response of the windows whose setpoint moves beyond "
                  "20 deg/s). Rise time is 10 % to 90 % of the settled response, delay the "
                  "time to 50 %, overshoot the peak beyond the settled value.")
    found = step_responses(ctx)
    if isinstance(found, str):
        sec.notes.append(found)
        return sec, {axis: None for axis in AXES}
    figures: dict[str, JsonValue] = {}
    for i, (axis, resp) in enumerate(found.items()):
        fig = resp.figures()
        figures[axis] = fig
        p = figure(title=f"Step response: {axis} rate", height=260, width=420,
                   x_range=Range1d(0, 500), y_range=Range1d(-0.2, 2.0),
                   tools="pan,wheel_zoom,box_zoom,reset,save", active_scroll="wheel_zoom",
                   x_axis_label="time since the step [ms]", y_axis_label="response",
                   name=f"step_{axis}", output_backend="canvas")
        p.toolbar.logo = None
        p.add_layout(Span(location=1.0, dimension="width", line_color="black",
                          line_alpha=0.5, line_width=1.5))
        if resp.t is not None and resp.response is not None:
            label = (f"{axis}: rise {_ms(fig['rise_time_s'])}, overshoot "
                     f"{_pct(fig['overshoot_pct'])}, {resp.windows} windows")
            p.line(resp.t * 1e3, resp.response, line_color=COLORS3[i], line_width=3,
                   legend_label=label)
            p.legend.location = "bottom_right"
            p.legend.label_text_font_size = "8pt"
        if resp.note:
            sec.notes.append(f"{axis}: {resp.note}")
        sec.plots.append(p)
    sec.facts = {"step_response": figures}
    sec.side_by_side = True
    return sec, figures


def _ms(seconds: JsonValue) -> str:
    return f"{seconds * 1e3:.0f} ms" if isinstance(seconds, float) else "-"


def _pct(value: JsonValue) -> str:
    return f"{value:.0f} %" if isinstance(value, float) else "-"
