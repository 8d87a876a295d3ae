"""The replay's plots as a timeline: the whole flight (or a zoomed range), a cursor line, events.

PlotJuggler and Flight Review open a log on the whole flight with a cursor; so does this. Each
plot is resampled once per range (``points`` times over it, holding the last sample, as
:mod:`web.plots` does for the live window) and keeps those arrays; moving the cursor only
inserts it: two rows at the cursor's time (the series held there) and a ``cursor`` series that
goes from the bottom (0) to the top (1) of its own fixed scale there, a vertical line. uPlot's
x scale is the range, fixed, so every plot shows the same seconds; a new range (the zoom
slider) rebuilds the charts once, a cursor move does not (only ``data`` changes).

viser 1.1.1 sends no events from a uPlot chart to the server (no click, no selection), so the
seek and the zoom are the replay's sliders (:mod:`web.replay_controls`); the charts' own hover
cursors are synchronized (uPlot's ``cursor.sync``) so that a value can be read off every plot
at the same instant, and their drag-to-zoom is off (it would zoom one chart alone, in that
browser only).

Under the plots, the events strip: one lane per kind of :mod:`web.events` (arming, mode,
message, warning, failsafe), a point per event, with the cursor; and the list of events, the
latest one at or before the cursor highlighted.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import viser
import viser.uplot as uplot

from web.events import KINDS, Event
from web.plots import (
    MOTOR_COLORS,
    MOTOR_DASHES,
    PLOTS,
    Plot,
    Series,
    hold,
    stable_range,
    uplot_axes,
    uplot_series,
)
from web.sources import FlightSource

CURSOR_COLOR = "#212529"
EVENTS_ELEMENT_ID = "aliv-events"
CURSOR_SCALE = "cursor"
LANE_SCALE = "lane"
#: uPlot's hover cursors of every timeline chart move together.
SYNC_KEY = "aliv-timeline"


@dataclass(frozen=True)
class TimelineConfig:
    points: int = 800
    #: Low enough that the motors, the attitude and the events fit a laptop's screen.
    height_px: int = 125
    events_height_px: int = 110
    plots: tuple[Plot, ...] = field(default=PLOTS)


def motor_plot(channels: Sequence[str]) -> Plot:
    """The motors plot of a vehicle whose motors are on raw output channels (not m1..m4)."""
    return Plot("Motors (us)", tuple(
        Series(f"m{i + 1} ({ch})", "actuator_outputs", ch, MOTOR_COLORS[i], dash=MOTOR_DASHES[i])
        for i, ch in enumerate(channels)))


def _has_data(source: FlightSource, s: Series) -> bool:
    cols = source.topics.get(s.topic)
    if cols is None or s.column not in cols:
        return False
    values = cols[s.column]
    return values.dtype != object and bool(np.isfinite(values).any())


def range_grid(lo_s: float, hi_s: float, points: int) -> np.ndarray:
    """``points`` evenly spaced seconds from ``lo_s`` to ``hi_s`` (both included)."""
    return np.linspace(lo_s, max(hi_s, lo_s + 1e-3), points)


def insert_cursor(x: np.ndarray, ys: Sequence[np.ndarray],
                  cursor_s: float | None) -> tuple[np.ndarray, ...]:
    """(x, *ys, cursor series) with the cursor's two rows inserted: the series held there,
    the cursor series 0 then 1 (a vertical line), NaN elsewhere. A cursor outside ``x``'s
    span draws no line (the rows are not inserted)."""
    nan = math.nan
    if cursor_s is None or not (len(x) and x[0] <= cursor_s <= x[-1]):
        return (x, *ys, np.full(len(x), nan))
    i = int(np.searchsorted(x, cursor_s, "right"))
    xs = np.insert(x, i, (cursor_s, cursor_s))
    out = [np.insert(y, i, (y[i - 1], y[i - 1]) if i > 0 else (nan, nan)) for y in ys]
    line = np.full(len(xs), nan)
    line[i], line[i + 1] = 0.0, 1.0
    return (xs, *out, line)


def _cursor_series() -> uplot.Series:
    return {"label": "cursor", "stroke": CURSOR_COLOR, "width": 2, "scale": CURSOR_SCALE,
            "spanGaps": False, "points": {"show": False}}


def _cursor_options() -> uplot.Cursor:
    return {"show": True, "sync": {"key": SYNC_KEY}, "drag": {"x": False, "y": False}}


def render_events(events: Sequence[Event], current: int | None) -> str:
    """The list of events; ``current`` (an index) is highlighted."""
    colors = dict(KINDS)
    rows = []
    for i, e in enumerate(events):
        style = ("background:#fff3bf;font-weight:bold;" if i == current else "")
        rows.append(f'<div data-t="{e.t_s:.3f}" style="{style}white-space:nowrap">'
                    f'<span style="color:{colors.get(e.kind, "#000")}">&#9679;</span> '
                    f"{e.t_s:7.1f} s {html.escape(e.text)}</div>")
    body = "".join(rows) or "<div>no events in the log</div>"
    return (f'<div id="{EVENTS_ELEMENT_ID}" style="font-family:monospace;font-size:0.75em;'
            f'max-height:140px;overflow:auto">{body}</div>')


class TimelinePlots:
    """The timeline charts in the current GUI container, over ``source``."""

    def __init__(self, server: viser.ViserServer, source: FlightSource,
                 events: Sequence[Event] = (), config: TimelineConfig | None = None,
                 motor_channels: Sequence[str] | None = None) -> None:
        self.config = cfg = config or TimelineConfig()
        self.source = source
        self.events = tuple(events)
        chosen = []
        for plot in cfg.plots:
            if motor_channels and plot.title.startswith("Motors"):
                plot = motor_plot(motor_channels)
            kept = tuple(s for s in plot.series if _has_data(source, s))
            if kept:
                chosen.append(Plot(plot.title, kept, plot.axes))
        self.plots: tuple[Plot, ...] = tuple(chosen)
        self.range_s = (0.0, source.duration_s)
        self.cursor_s: float | None = None
        self.x = range_grid(*self.range_s, cfg.points)
        self._ys: dict[str, list[np.ndarray]] = {}
        self.ranges: dict[str, dict[str, tuple[float, float]]] = {}
        self.handles: dict[str, viser.GuiUplotHandle] = {}
        self.server = server
        self._resample()
        for plot in self.plots:
            self.handles[plot.title] = self._chart(plot)
        # the field picker's plots (web.field_picker) go here, under the fixed ones; the
        # folder is hidden while it holds none
        self.added: list[str] = []
        self.added_folder = server.gui.add_folder("added plots", visible=False)
        self._event_x, self._event_ys = self._event_rows()
        lanes: list[uplot.Series] = [{"label": "s"}]
        for kind, color in KINDS:
            lanes.append({"label": kind, "stroke": color, "fill": color, "width": 1,
                          "scale": LANE_SCALE, "spanGaps": False,
                          "points": {"show": True, "size": 9, "stroke": color, "fill": color}})
        self.events_handle = server.gui.add_uplot(
            data=insert_cursor(self._event_x, self._event_ys, None),
            series=(*lanes, _cursor_series()), scales=self._event_scales(),
            axes=({}, {"scale": LANE_SCALE, "show": False}), title="Events",
            height=cfg.events_height_px, cursor=_cursor_options(), padding=(12, 12, 0, 0),
            legend={"show": True, "live": False})
        self._current_event: int | None = -1
        self.events_html = server.gui.add_html(render_events(self.events, None))

    # --- data ------------------------------------------------------------------------
    def _chart(self, plot: Plot) -> viser.GuiUplotHandle:
        """The uPlot chart of ``plot`` (resampled already) in the current container."""
        cfg = self.config
        return self.server.gui.add_uplot(
            data=insert_cursor(self.x, self._ys[plot.title], self.cursor_s),
            series=(*uplot_series(plot, "s"), _cursor_series()),
            scales=self._scales(plot), axes=uplot_axes(plot), title=plot.title,
            height=cfg.height_px, cursor=_cursor_options(), padding=(12, 12, 0, 0),
            legend={"show": True, "live": False})

    def _resample(self) -> None:
        """Each plot's series on the grid of the current range, and their y ranges."""
        for plot in self.plots:
            self._resample_plot(plot)

    def _resample_plot(self, plot: Plot) -> None:
        t = self.source.t_start + self.x
        ys = []
        for s in plot.series:
            cols = self.source.topics[s.topic]
            values = hold(cols["t"], np.asarray(cols[s.column], dtype=float), t, s.max_gap_s)
            ys.append(values * s.scale if s.scale != 1.0 else values)
        self._ys[plot.title] = ys
        ranges = {}
        for scale, _ in plot.axes:
            block = np.concatenate([y for y, s in zip(ys, plot.series, strict=True)
                                    if s.axis == scale] or [np.array([math.nan])])
            finite = block[np.isfinite(block)]
            lo, hi = ((float(finite.min()), float(finite.max())) if len(finite)
                      else (math.nan, math.nan))
            ranges[scale] = stable_range(None, lo, hi)
        self.ranges[plot.title] = ranges

    def _event_rows(self) -> tuple[np.ndarray, list[np.ndarray]]:
        """x: the timeline's ends, and each event's time then a row just after it where every
        lane is NaN (so that no line joins two events of a lane); one array per lane, its
        lane number at its events (the first kind on top)."""
        names = [kind for kind, _ in KINDS]
        rows: list[tuple[float, int | None]] = [(0.0, None), (self.source.duration_s, None)]
        for e in self.events:
            lane = names.index(e.kind) if e.kind in names else len(names) - 1
            rows += [(e.t_s, lane), (e.t_s + 1e-6, None)]
        rows.sort(key=lambda r: r[0])
        x = np.array([r[0] for r in rows])
        ys = [np.full(len(rows), math.nan) for _ in names]
        for i, (_, lane) in enumerate(rows):
            if lane is not None:
                ys[lane][i] = float(len(names) - lane)
        return x, ys

    def _scales(self, plot: Plot) -> dict[str, uplot.Scale]:
        scales: dict[str, uplot.Scale] = {
            "x": {"time": False, "auto": False, "range": self.range_s},
            CURSOR_SCALE: {"auto": False, "range": (0.0, 1.0)}}
        for scale, (lo, hi) in self.ranges[plot.title].items():
            scales[scale] = {"auto": False, "range": (lo, hi)}
        return scales

    def _event_scales(self) -> dict[str, uplot.Scale]:
        return {"x": {"time": False, "auto": False, "range": self.range_s},
                LANE_SCALE: {"auto": False, "range": (0.3, len(KINDS) + 0.7)},
                CURSOR_SCALE: {"auto": False, "range": (0.0, 1.0)}}

    # --- what the view calls ---------------------------------------------------------
    def set_range(self, lo_s: float, hi_s: float) -> None:
        """Show [lo_s, hi_s] (seconds from the start) in every plot, resampled there."""
        lo_s, hi_s = max(0.0, lo_s), min(self.source.duration_s, hi_s)
        if hi_s <= lo_s:
            lo_s, hi_s = 0.0, self.source.duration_s
        if (lo_s, hi_s) == self.range_s:
            return
        self.range_s = (lo_s, hi_s)
        self.x = range_grid(lo_s, hi_s, self.config.points)
        self._resample()
        for plot in self.plots:
            self.handles[plot.title].scales = self._scales(plot)
        self.events_handle.scales = self._event_scales()
        self._push()

    def add_plot(self, plot: Plot) -> bool:
        """Add ``plot`` under the fixed ones, on the same range and cursor; False when a plot
        of that title is there already or its series have no data."""
        if plot.title in self.handles or not all(_has_data(self.source, s) for s in plot.series):
            return False
        self.plots = (*self.plots, plot)
        self._resample_plot(plot)
        with self.added_folder:
            self.handles[plot.title] = self._chart(plot)
        self.added.append(plot.title)
        self.added_folder.visible = True
        return True

    def remove_plot(self, title: str) -> bool:
        """Remove an added plot (the fixed ones stay); False when there is none so titled."""
        if title not in self.added:
            return False
        self.handles.pop(title).remove()
        self.plots = tuple(p for p in self.plots if p.title != title)
        self._ys.pop(title, None)
        self.ranges.pop(title, None)
        self.added.remove(title)
        self.added_folder.visible = bool(self.added)
        return True

    def show_cursor(self, cursor_s: float) -> None:
        """Move the cursor line of every plot (and the highlighted event) to ``cursor_s``."""
        if cursor_s == self.cursor_s:
            return
        self.cursor_s = cursor_s
        self._push()

    def _push(self) -> None:
        for plot in self.plots:
            self.handles[plot.title].data = insert_cursor(self.x, self._ys[plot.title],
                                                          self.cursor_s)
        self.events_handle.data = insert_cursor(self._event_x, self._event_ys, self.cursor_s)
        times = [e.t_s for e in self.events]
        at = int(np.searchsorted(times, self.cursor_s, "right")) - 1 if times else -1
        current = at if at >= 0 else None
        if current != self._current_event:
            self._current_event = current
            self.events_html.content = render_events(self.events, current)
