"""What every section of the flight report draws with: the shared time axis, mode shading,
the parameter changes, thinned lines, and the :class:`Section` a builder returns.

Every time plot of the report shares one x range (:attr:`Context.x_range`, a Bokeh
``Range1d`` named ``time_x``), so a zoom or a pan on one moves them all, as Flight Review's
plots do (``configured_plots.py`` gives each ``DataPlot`` the same ``x_range``). Time is
seconds from the start of the log (:attr:`Context.origin`, in the flight's own time base).
Each time plot is shaded by flight mode (Flight Review's ``plot_flight_modes_background``:
a ``BoxAnnotation`` per stretch of one mode, its colour the mode's) and marks the parameter
changes made in flight (a dashed line each, as Flight Review's ``changed_params`` labels).

Lines are thinned for the page only (at most ``MAX_POINTS`` a line): each bucket of samples
keeps its minimum and its maximum, so a spike stays visible; the arrays go into the page as
float32 (Bokeh sends numpy arrays as binary), which halves the file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from flightdata.flight import FlightLike, JsonValue

if TYPE_CHECKING:  # bokeh is imported where the figures are made
    from bokeh.models import Model, Range1d
    from bokeh.plotting import figure as Figure

MAX_POINTS = 6000
#: most parameter changes marked on each plot (more: the table has them all)
MAX_MARKED_CHANGES = 20
TIME_RANGE_NAME = "time_x"
TOOLS = "xpan,xwheel_zoom,box_zoom,reset,save"
#: Flight Review's three-line and eight-line palettes (config.py colors3, colors8)
COLORS3 = ("#e0212d", "#208900", "#0000e4")
COLORS8 = ("#0000e4", "#e0212d", "#208900", "#ff7f0e", "#9467bd", "#17becf", "#555555",
           "#bcbd22")
GRAY = "#888888"
#: a colour per PX4 mode (Flight Review's flight_modes_table, where it has the mode)
MODE_COLORS = {
    "MANUAL": "#cc0000", "ALTCTL": "#eecc00", "POSCTL": "#00cc33", "AUTO.MISSION": "#6600cc",
    "AUTO.LOITER": "#6600cc", "AUTO.RTL": "#6600cc", "AUTO.LAND": "#6600cc",
    "AUTO.TAKEOFF": "#6600cc", "AUTO.PRECLAND": "#6600cc", "AUTO.FOLLOW_TARGET": "#6600cc",
    "ACRO": "#66cc00", "OFFBOARD": "#00cccc", "STABILIZED": "#0033cc",
    "POSCTL.ORBIT": "#00cc33",
}
OTHER_MODE_COLORS = ("#cc6600", "#cc0099", "#669999", "#996633")


@dataclass(frozen=True)
class ModeRun:
    """A stretch of one flight mode: ``start``..``end`` (s from the origin), armed or not."""

    start: float
    end: float
    mode: str
    armed: bool


@dataclass
class Section:
    """One section of the report: its title, a paragraph saying what it shows (HTML), the
    Bokeh models in order (figures, laid out one under the other), HTML tables, the figures
    for ``--json`` and notes (what is missing and why)."""

    id: str
    title: str
    intro: str
    plots: list[Model] = field(default_factory=list)
    html: str = ""
    facts: dict[str, JsonValue] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: the plots side by side (small ones: the step responses), not one under the other
    side_by_side: bool = False

    def as_json(self) -> dict[str, JsonValue]:
        return {"id": self.id, "title": self.title, "plots": len(self.plots),
                "facts": self.facts, "notes": list(self.notes)}


@dataclass
class Context:
    """What the sections share: the flight, the time origin, the one time range, the mode
    stretches and the parameter changes."""

    flight: FlightLike
    origin: float
    end: float
    x_range: Range1d
    modes: list[ModeRun]
    changes: list[tuple[float, str, float]]

    def times(self, topic: str) -> np.ndarray:
        """A topic's times, s from the origin."""
        return np.asarray(self.flight.topics[topic]["t"], dtype=np.float64) - self.origin

    def column(self, topic: str, name: str) -> np.ndarray:
        return np.asarray(self.flight.topics[topic][name], dtype=np.float64)

    def has(self, topic: str, *columns: str) -> bool:
        return self.flight.has(topic, *columns)

    def armed(self, t: np.ndarray) -> np.ndarray:
        """Whether the vehicle was armed at each of the times ``t`` (s from the origin); all
        True when the log says nothing of arming."""
        runs = [m for m in self.modes if m.armed]
        if not self.modes:
            return np.ones(t.shape, dtype=bool)
        out = np.zeros(t.shape, dtype=bool)
        for m in runs:
            out |= (t >= m.start) & (t <= m.end)
        return out


def make_context(flight: FlightLike) -> Context:
    from bokeh.models import Range1d

    start, end = flight.span()
    if not (math.isfinite(start) and math.isfinite(end)):
        start, end = 0.0, 1.0
    pad = 0.02 * max(end - start, 1.0)
    x_range = Range1d(-pad, end - start + pad, name=TIME_RANGE_NAME,
                      bounds=(-pad, end - start + pad))
    logged = getattr(flight, "parameter_changes", [])  # a flight made in memory has none
    changes = [(t - start, name, value) for t, name, value in logged
               if math.isfinite(t) and start <= t <= end]
    return Context(flight, start, end, x_range, mode_runs(flight, start, end), changes)


def mode_runs(flight: FlightLike, origin: float, end: float) -> list[ModeRun]:
    """The stretches of one mode and arming state (status topic), s from ``origin``."""
    if not flight.has("status", "armed"):
        return []
    st = flight.topics["status"]
    t = np.asarray(st["t"], dtype=np.float64) - origin
    modes = [str(m) if m else "?" for m in st["mode"]]
    armed = np.asarray(st["armed"], dtype=np.float64) > 0
    out: list[ModeRun] = []
    begin = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or modes[i] != modes[begin] or armed[i] != armed[begin]:
            stop = t[i] if i < len(t) else end - origin
            out.append(ModeRun(float(t[begin]), float(stop), modes[begin], bool(armed[begin])))
            begin = i
    return out


def mode_color(mode: str, seen: dict[str, str]) -> str:
    if mode in MODE_COLORS:
        return MODE_COLORS[mode]
    if mode not in seen:
        seen[mode] = OTHER_MODE_COLORS[len(seen) % len(OTHER_MODE_COLORS)]
    return seen[mode]


def thin(x: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS
         ) -> tuple[np.ndarray, np.ndarray]:
    """At most ``max_points`` points: each bucket's minimum and maximum, in time order
    (module doc); a bucket of NaNs keeps one, a gap."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = x.size
    if n <= max_points:
        return x.astype(np.float32), y.astype(np.float32)
    size = -(-n // (max_points // 2))  # samples a bucket
    buckets = -(-n // size)
    padded = np.full(buckets * size, np.nan)
    padded[:n] = y
    rows = padded.reshape(buckets, size)
    finite = np.isfinite(rows)
    lo = np.argmin(np.where(finite, rows, np.inf), axis=1)
    hi = np.argmax(np.where(finite, rows, -np.inf), axis=1)
    base = np.arange(buckets) * size
    first, second = np.minimum(lo, hi) + base, np.maximum(lo, hi) + base
    idx = np.column_stack([first, second]).ravel()
    idx = idx[np.concatenate([[True], np.diff(idx) != 0])]  # a flat bucket: one point
    idx = idx[idx < n]
    return x[idx].astype(np.float32), y[idx].astype(np.float32)


def time_figure(ctx: Context, title: str, y_label: str, height: int = 220,
                y_axis_type: str = "linear") -> Figure:
    """A plot on the shared time axis, shaded by mode, the parameter changes marked."""
    from bokeh.models import BoxAnnotation, Span
    from bokeh.plotting import figure

    p = figure(title=title, x_range=ctx.x_range, height=height, sizing_mode="stretch_width",
               tools=TOOLS, active_scroll="xwheel_zoom", active_drag="xpan",
               x_axis_label="time since the log's start [s]", y_axis_label=y_label,
               y_axis_type=y_axis_type, output_backend="canvas")
    seen: dict[str, str] = {}
    for run in ctx.modes:
        p.add_layout(BoxAnnotation(left=run.start, right=run.end,
                                   fill_color=mode_color(run.mode, seen),
                                   fill_alpha=0.12 if run.armed else 0.04, line_alpha=0.0,
                                   level="underlay"))
    for t, _name, _value in ctx.changes[:MAX_MARKED_CHANGES]:
        p.add_layout(Span(location=t, dimension="height", line_color=GRAY,
                          line_dash="dashed", line_width=1))
    p.toolbar.logo = None
    return p


def add_line(p: Figure, x: np.ndarray, y: np.ndarray, label: str, color: str,
             width: float = 1.5, step: bool = False, dash: str = "solid") -> None:
    """A thinned line (or a step line: a setpoint held between updates) with its legend."""
    xs, ys = thin(x, y)
    if step:
        p.step(xs, ys, mode="after", line_color=color, line_width=width, legend_label=label,
               line_dash=dash)
    else:
        p.line(xs, ys, line_color=color, line_width=width, legend_label=label,
               line_dash=dash)


def finish(p: Figure) -> Figure:
    """The legend in the corner, hiding a line on a click (as Flight Review's)."""
    if p.legend:
        p.legend.location = "top_left"
        p.legend.click_policy = "hide"
        p.legend.label_text_font_size = "8pt"
        p.legend.background_fill_alpha = 0.7
    return p


def round_or_none(x: float | None, digits: int = 4) -> float | None:
    """A number for the JSON: ``digits`` significant digits, None for NaN or missing."""
    if x is None or not math.isfinite(x):
        return None
    return float(f"{x:.{digits}g}")
