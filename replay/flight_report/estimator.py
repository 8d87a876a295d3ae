"""The vehicle's own estimator: what PX4's EKF2 fused and how its measurements fared
(Flight Review's "Estimator Watchdog" plot, ``configured_plots.py``, and the test ratios of
estimator_status and of PX4's aid sources).

* **flags**: each aiding source of topic ``estimator_sources`` (PX4's estimator_status_flags,
  or the older control_mode_flags) as a step line on its own level: high while fused;
* **test ratios**: the innovation test ratios of ``estimator_checks`` (estimator_status:
  heading, velocity, position, height...) and of each ``aid_<name>`` topic (PX4 1.14's
  estimator_aid_src_*, the largest over its axes), with the rejection line at 1: a ratio
  over 1 is a measurement the EKF's gate turned away.

The JSON gives, per source, the fraction of the armed time it was fused, and per test ratio
its maximum and the fraction of the armed samples over 1.
"""

from __future__ import annotations

import numpy as np

from flightdata.flight import JsonValue
from flightdata.schema import (
    AID_SOURCES,
    AID_TOPIC_PREFIX,
    ESTIMATOR_SOURCES,
    ESTIMATOR_TEST_RATIOS,
    aid_columns,
)
from replay.flight_report.plots import (
    COLORS8,
    Context,
    Section,
    add_line,
    finish,
    round_or_none,
    time_figure,
)


def _ratios(ctx: Context) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """name -> (times, test ratio) of every test ratio the log has (module doc)."""
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, _ in ESTIMATOR_TEST_RATIOS:
        column = f"{name}_test_ratio"
        if ctx.has("estimator_checks", column):
            values = ctx.column("estimator_checks", column)
            if np.nanmax(np.abs(values)) > 0:  # an unused check logs zeros
                out[name] = (ctx.times("estimator_checks"), values)
    for name, dim, _, _ in AID_SOURCES:
        topic = f"{AID_TOPIC_PREFIX}{name}"
        if ctx.has(topic, f"test_ratio{aid_columns(dim)[0]}"):
            stack = np.column_stack([ctx.column(topic, f"test_ratio{a}")
                                     for a in aid_columns(dim)])
            out[f"aid {name}"] = (ctx.times(topic), np.nanmax(np.where(np.isfinite(stack),
                                                                       stack, -np.inf), axis=1))
    return out


def estimator_section(ctx: Context) -> Section:
    from bokeh.models import Span

    sec = Section("estimator_flags", "Estimator flags and test ratios",
                  "What PX4's EKF2 fused (each source high while fused), and the innovation "
                  "test ratios of its measurements: over 1 (the line) the EKF rejected the "
                  "measurement.")
    if ctx.has("estimator_sources", "in_air"):
        p = time_figure(ctx, "Estimator aiding sources (fused: high)", "source", height=260)
        t = ctx.times("estimator_sources")
        armed = ctx.armed(t)
        fused: dict[str, JsonValue] = {}
        level = 0
        for name, _ in ESTIMATOR_SOURCES:
            if not ctx.has("estimator_sources", name):
                continue
            values = ctx.column("estimator_sources", name)
            if not np.nanmax(values) > 0:
                fused[name] = 0.0
                continue
            add_line(p, t, level + 0.8 * values, name, COLORS8[level % 8], step=True)
            fused[name] = round_or_none(float(np.nanmean(values[armed] if armed.any()
                                                         else values)), 3)
            level += 1
        sec.plots.append(finish(p))
        sec.facts["fused_fraction_armed"] = fused
    else:
        sec.notes.append("the log does not say what the estimator fused")
    ratios = _ratios(ctx)
    if ratios:
        p = time_figure(ctx, "Innovation test ratios", "test ratio", height=260)
        facts: dict[str, JsonValue] = {}
        for i, (name, (t, values)) in enumerate(ratios.items()):
            add_line(p, t, values, name, COLORS8[i % 8])
            armed = ctx.armed(t) & np.isfinite(values)
            v = values[armed] if armed.any() else values[np.isfinite(values)]
            facts[name] = {"max": round_or_none(float(np.max(v))) if v.size else None,
                           "over_1_fraction": round_or_none(float(np.mean(v > 1.0)), 3)
                           if v.size else None}
        p.add_layout(Span(location=1.0, dimension="width", line_color="black",
                          line_dash="dashed", line_width=1.5))
        sec.plots.append(finish(p))
        sec.facts["test_ratios"] = facts
    else:
        sec.notes.append("the log has no innovation test ratios")
    return sec
