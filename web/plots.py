"""The time plots: viser's uPlot charts over a moving window.

uPlot draws aligned series (one x array for all), and viser sends each update as a whole tuple
of arrays (there is no append). So every update resamples each series onto one grid of
``points`` times ending at the cursor, holding the last sample (before the first sample or
after a gap longer than the series' ``max_gap_s``: NaN, not drawn). The grid is anchored to
multiples of its spacing, so as the window moves the points keep their times and the curves do
not shimmer; and its size is fixed, so an update costs the same whatever the telemetry rates.

The y ranges are chosen here, not by uPlot: viser sends Float64Arrays, so a missing value can
only be NaN, and uPlot's auto-range takes the first non-null value as its starting minimum: a
series that starts with NaN (a setpoint not sent yet, a vehicle that just appeared) makes the
whole axis NaN and the plot blank. :func:`stable_range` also keeps the axis still while the
data stay inside it (uPlot would rescale with every update); a change of range rebuilds the
chart in the browser, so it changes only when the data leave it or shrink well inside it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import viser
import viser.uplot as uplot

from web.sources import Columns, DataSource

DEG = 180.0 / math.pi


@dataclass(frozen=True)
class Series:
    label: str
    topic: str
    column: str
    color: str
    scale: float = 1.0  # plotted = scale * value (degrees, altitude up = -z)
    max_gap_s: float = 0.5
    axis: str = "y"  # the uPlot scale it is drawn on
    #: uPlot's dash pattern (px on, px off, ...); () a solid line
    dash: tuple[float, ...] = ()


@dataclass(frozen=True)
class Plot:
    title: str
    series: tuple[Series, ...]
    #: uPlot scale name -> axis label; the first is on the left, a second on the right.
    axes: tuple[tuple[str, str], ...] = (("y", ""),)


MOTOR_COLORS = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e")
#: The four motors' traces often lie on top of each other in hover: each has its own colour
#: and its own dash, so that one hidden under another still shows through its gaps.
MOTOR_DASHES: tuple[tuple[float, ...], ...] = ((), (8.0, 4.0), (2.0, 3.0), (10.0, 3.0, 2.0, 3.0))
DASHED = (6.0, 4.0)
SERVO_COLORS = ("#9467bd", "#8c564b", "#e377c2", "#17becf")
VEHICLE, GROUND, SETPOINT = "#1f77b4", "#ff7f0e", "#2ca02c"


def _attitude(name: str) -> Plot:
    return Plot(f"{name.capitalize()} (deg)", (
        Series("vehicle", "attitude", name, VEHICLE, DEG),
        Series("ground EKF", "ground_estimate_full", name, GROUND, DEG),
        Series("setpoint", "attitude_setpoint", name, SETPOINT, DEG, max_gap_s=1.0, dash=DASHED),
    ))


#: What the view plots, top to bottom.
PLOTS: tuple[Plot, ...] = (
    Plot("Motors (us)", tuple(Series(m, "actuator_outputs", m, c, dash=d)
                              for m, c, d in zip(("m1", "m2", "m3", "m4"), MOTOR_COLORS,
                                                 MOTOR_DASHES, strict=True))),
    Plot("Servos (us)", tuple(Series(s, "actuator_outputs", s, c)
                              for s, c in zip(("s_phi2", "s_phi4", "s_theta2", "s_theta4"),
                                              SERVO_COLORS, strict=True))),
    _attitude("roll"), _attitude("pitch"), _attitude("yaw"),
    Plot("Altitude (m)", (
        Series("vehicle", "local_position", "z", VEHICLE, -1.0),
        Series("ground KF", "ground_estimate_full", "z", GROUND, -1.0),
        Series("setpoint", "position_setpoint", "z", SETPOINT, -1.0, max_gap_s=1.0, dash=DASHED),
    )),
    Plot("Link", (
        Series("msg/s", "link", "msgs_per_s", VEHICLE, max_gap_s=2.5),
        Series("loss %", "link", "recent_loss_pct", "#d62728", max_gap_s=2.5, axis="pct"),
    ), axes=(("y", "msg/s"), ("pct", "loss %"))),
)


@dataclass(frozen=True)
class PlotConfig:
    window_s: float = 20.0
    points: int = 400
    height_px: int = 150
    plots: tuple[Plot, ...] = field(default=PLOTS)


def time_grid(t_end: float, window_s: float, points: int) -> np.ndarray:
    """``points`` times spaced window/(points-1), the last one the multiple of the spacing at
    or before ``t_end``."""
    dt = window_s / (points - 1)
    last = math.floor(t_end / dt) * dt
    return last - dt * np.arange(points - 1, -1, -1, dtype=float)


def hold(t: np.ndarray, values: np.ndarray, grid: np.ndarray, max_gap_s: float) -> np.ndarray:
    """The last sample at or before each grid time (NaN before the first, or after a gap)."""
    out = np.full(grid.shape, np.nan)
    if len(t) == 0:
        return out
    idx = np.searchsorted(t, grid, "right") - 1
    ok = idx >= 0
    idx_ok = idx[ok]
    fresh = grid[ok] - t[idx_ok] <= max_gap_s
    sel = np.flatnonzero(ok)[fresh]
    out[sel] = values[idx_ok[fresh]]
    return out


def nice_step(span: float) -> float:
    """1, 2 or 5 times a power of ten, about a quarter of ``span``."""
    raw = max(span, 1e-9) / 4.0
    power = 10.0 ** math.floor(math.log10(raw))
    return next(m * power for m in (1.0, 2.0, 5.0, 10.0) if m * power >= raw)


def stable_range(current: tuple[float, float] | None, lo: float, hi: float,
                 min_span: float = 1e-6) -> tuple[float, float]:
    """The y range to show data spanning [lo, hi]: ``current`` while the data fit in it and
    fill at least a third of it; otherwise a new one, padded and rounded to a nice step."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return current if current is not None else (0.0, 1.0)
    if current is not None:
        c_lo, c_hi = current
        if c_lo <= lo and hi <= c_hi and (hi - lo) >= (c_hi - c_lo) / 3.0:
            return current
    span = max(hi - lo, min_span, 1e-3 * max(abs(lo), abs(hi)))
    step = nice_step(span * 1.3)
    new_lo = math.floor((lo - 0.15 * span) / step) * step
    new_hi = math.ceil((hi + 0.15 * span) / step) * step
    return (new_lo, new_hi)


def series_data(source: DataSource, plot: Plot, grid: np.ndarray,
                cache: dict[str, Columns | None] | None = None) -> list[np.ndarray]:
    """Each series of ``plot`` resampled on ``grid`` (topics fetched once via ``cache``)."""
    cache = {} if cache is None else cache
    t0 = grid[0] - max(s.max_gap_s for s in plot.series)
    out = []
    for s in plot.series:
        key = s.topic
        if key not in cache:
            cache[key] = source.columns(s.topic, t0, grid[-1])
        cols = cache[key]
        if cols is None or s.column not in cols:
            out.append(np.full(grid.shape, np.nan))
            continue
        values = hold(cols["t"], np.asarray(cols[s.column], dtype=float), grid, s.max_gap_s)
        out.append(values * s.scale if s.scale != 1.0 else values)
    return out


def uplot_series(plot: Plot, x_label: str) -> tuple[uplot.Series, ...]:
    """uPlot's series options of ``plot``: x first, then one per series."""
    series: list[uplot.Series] = [{"label": x_label}]
    for s in plot.series:
        entry: uplot.Series = {"label": s.label, "stroke": s.color, "width": 1.5,
                               "scale": s.axis, "spanGaps": False}
        if s.dash:
            entry["dash"] = list(s.dash)
        series.append(entry)
    return tuple(series)


def uplot_axes(plot: Plot) -> tuple[uplot.Axis, ...]:
    """The x axis, then ``plot.axes``: the first on the left, a second on the right."""
    axes: list[uplot.Axis] = [{}]
    for i, (scale, label) in enumerate(plot.axes):
        axis: uplot.Axis = {"scale": scale, "label": label, "size": 50}
        if i:
            axis.update({"side": 1, "grid": {"show": False}})
        axes.append(axis)
    return tuple(axes)


class PlotPanel:
    """The uPlot charts of :data:`PLOTS`, as GUI elements of the current container."""

    def __init__(self, server: viser.ViserServer, config: PlotConfig | None = None,
                 source: DataSource | None = None) -> None:
        self.config = config or PlotConfig()
        cfg = self.config
        # a replayed log may lack topics: its plots leave those series out
        self.plots: tuple[Plot, ...] = tuple(
            Plot(p.title, kept, p.axes) for p in cfg.plots
            if (kept := tuple(s for s in p.series
                              if source is None or source.has(s.topic, s.column))))
        self.server = server
        self.x = time_grid(0.0, cfg.window_s, cfg.points)  # -window .. 0
        self.handles: dict[str, viser.GuiUplotHandle] = {}
        self.ranges: dict[str, dict[str, tuple[float, float]]] = {}
        for plot in self.plots:
            self.handles[plot.title] = self._chart(plot)
        # the field picker's plots (web.field_picker), under the fixed ones
        self.added: list[str] = []
        self.added_folder = server.gui.add_folder("added plots", visible=False)

    def _chart(self, plot: Plot) -> viser.GuiUplotHandle:
        """An empty chart of ``plot`` in the current container (the next update fills it)."""
        cfg = self.config
        empty = np.full(cfg.points, np.nan)
        self.ranges[plot.title] = {scale: (0.0, 1.0) for scale, _ in plot.axes}
        return self.server.gui.add_uplot(
            data=(self.x, *([empty] * len(plot.series))),
            series=uplot_series(plot, "s before now"),
            scales=self._scales(plot), axes=uplot_axes(plot), title=plot.title,
            height=cfg.height_px, cursor={"show": True}, padding=(12, 12, 0, 0),
            legend={"show": True, "live": False})

    def add_plot(self, plot: Plot) -> bool:
        """Add ``plot`` under the fixed ones (the next update draws it); False when a plot
        of that title is there already."""
        if plot.title in self.handles:
            return False
        with self.added_folder:
            self.handles[plot.title] = self._chart(plot)
        self.plots = (*self.plots, plot)
        self.added.append(plot.title)
        self.added_folder.visible = True
        return True

    def remove_plot(self, title: str) -> bool:
        """Remove an added plot (the fixed ones stay); False when there is none so titled."""
        if title not in self.added:
            return False
        self.handles.pop(title).remove()
        self.ranges.pop(title, None)
        self.plots = tuple(p for p in self.plots if p.title != title)
        self.added.remove(title)
        self.added_folder.visible = bool(self.added)
        return True

    def _scales(self, plot: Plot) -> dict[str, uplot.Scale]:
        # x is seconds before the cursor: the same array every update, so uPlot's x scale
        # (and a user's zoom on it) never has to follow the data
        scales: dict[str, uplot.Scale] = {"x": {"time": False,
                                                "range": (-self.config.window_s, 0.0)}}
        for scale, (lo, hi) in self.ranges[plot.title].items():
            scales[scale] = {"auto": False, "range": (lo, hi)}
        return scales

    def update(self, source: DataSource, t_end: float,
               which: Sequence[int] | None = None) -> None:
        """Redraw the plots (those at the indices ``which``, default all) over the window
        ending at ``t_end``."""
        cfg = self.config
        grid = time_grid(t_end, cfg.window_s, cfg.points)
        x = self.x
        cache: dict[str, Columns | None] = {}
        chosen = self.plots if which is None else [self.plots[i] for i in which]
        for plot in chosen:
            ys = series_data(source, plot, grid, cache)
            handle = self.handles[plot.title]
            ranges = self.ranges[plot.title]
            changed = False
            for scale in ranges:
                values = [y for y, s in zip(ys, plot.series, strict=True) if s.axis == scale]
                block = np.concatenate(values)
                finite = block[np.isfinite(block)]
                lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (
                    math.nan, math.nan)
                new = stable_range(ranges[scale], lo, hi)
                changed |= new != ranges[scale]
                ranges[scale] = new
            if changed:
                handle.scales = self._scales(plot)
            handle.data = (x, *ys)
