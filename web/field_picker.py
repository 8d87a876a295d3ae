"""The field picker: a plot of any numeric field of any topic, added beside the fixed plots.

The fixed plots (:data:`web.plots.PLOTS`) are what a pilot looks at; a log holds far more
(every column of every schema topic: the EKF's test ratios, the battery, the GNSS accuracy).
The picker lists them, a topic then its fields, and asks for a plot of one: in the replay the
plot joins the timeline (the same seconds and the same cursor as the others,
:meth:`web.timeline.TimelinePlots.add_plot`), live the rolling window
(:meth:`web.plots.PlotPanel.add_plot`). An added plot can be removed again.

What is listed: every column but the time ``t`` (the x axis) that holds numbers and has at
least one finite value (a log reader fills the columns a log lacks with NaN: an empty plot
helps nobody); ``"text"`` columns (the mode name) are left out. Live, the topics are those
the station's ring buffers hold rows of, refreshed as new ones arrive.

The picker's callbacks come from viser's threads; the view's loop (the replay's, or live the
station's thread, the only one that may read the ring buffers) owns the plots. So a click only
queues a :class:`FieldRequest`, which the loop takes (:meth:`FieldPicker.take`) and carries
out, as the replay's zoom is.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import viser

from flightdata.schema import TOPICS_BY_NAME
from web.live_station import LiveStation
from web.plots import Plot, Series

#: Added plots take these colours in turn (none of the fixed plots' blue-orange-green).
COLORS = ("#e8590c", "#5f3dc4", "#0b7285", "#c2255c", "#2b8a3e", "#364fc7")
NO_TOPIC = "(no topic yet)"
NO_PLOT = "(none)"
Fields = Mapping[str, Sequence[str]]


@dataclass(frozen=True)
class FieldRequest:
    """What the user asked for: ``add`` a plot of ``topic``.``column``, or ``remove`` the
    added plot titled ``title``."""

    action: str
    topic: str = ""
    column: str = ""
    title: str = ""


def flight_fields(topics: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, tuple[str, ...]]:
    """Every topic of a flight with its plottable columns, in the table's order."""
    out: dict[str, tuple[str, ...]] = {}
    for name in sorted(topics):
        cols = topics[name]
        kept = tuple(c for c, values in cols.items() if c != "t" and _plottable(values))
        if kept:
            out[name] = kept
    return out


def _plottable(values: np.ndarray) -> bool:
    values = np.asarray(values)
    if values.dtype.kind not in "fiub" or values.ndim != 1:
        return False
    return bool(np.isfinite(values.astype(float)).any())


def live_fields(station: LiveStation, sysid: int) -> dict[str, tuple[str, ...]]:
    """The topics the station holds rows of for ``sysid``, each with its numeric columns
    (its newest row's: a ring buffer keeps a schema topic's live columns). Call from the
    station's thread."""
    out: dict[str, tuple[str, ...]] = {}
    for name in sorted(TOPICS_BY_NAME):
        buf = station.buffer(sysid, name)
        row = buf.latest() if buf is not None and buf.total else None
        if row:
            kept = tuple(c for c, v in row.items() if c != "t" and not isinstance(v, str))
            if kept:
                out[name] = kept
    return out


def unit_of(topic: str, column: str) -> str:
    """The column's unit as the schema gives it ("" when it is a count or not known)."""
    known = TOPICS_BY_NAME.get(topic)
    if known is None:
        return ""
    try:
        return known.column(column).unit
    except KeyError:
        return ""


def plot_title(topic: str, column: str) -> str:
    unit = unit_of(topic, column)
    return f"{topic}.{column}" + (f" ({unit})" if unit else "")


def sample_gap_s(t: np.ndarray) -> float:
    """How long a value is held before the plot shows a gap: three sample intervals of the
    topic (its median), at least half a second (a 1 Hz battery would otherwise be dots)."""
    t = np.asarray(t, dtype=float)
    steps = np.diff(t[np.isfinite(t)])
    steps = steps[steps > 0]
    median = float(np.median(steps)) if len(steps) else 0.0
    return max(0.5, 3.0 * median) if math.isfinite(median) else 0.5


def field_plot(topic: str, column: str, max_gap_s: float, index: int = 0) -> Plot:
    """The plot of one field: its own y axis, labelled with its unit."""
    color = COLORS[index % len(COLORS)]
    return Plot(plot_title(topic, column),
                (Series(column, topic, column, color, max_gap_s=max_gap_s),),
                axes=(("y", unit_of(topic, column)),))


class FieldPicker:
    """The picker's GUI in the current container: topic, field, "Add plot"; the added plots
    and "Remove plot". ``on_request`` is called (from viser's thread) after each request is
    queued, to wake the loop that carries it out."""

    def __init__(self, server: viser.ViserServer, fields: Fields,
                 on_request: Callable[[], None] | None = None) -> None:
        self._lock = threading.Lock()
        self._requests: list[FieldRequest] = []
        self._on_request = on_request
        self.fields: dict[str, tuple[str, ...]] = {}
        gui = server.gui
        with gui.add_folder("plot a field", expand_by_default=True):
            self.topic = gui.add_dropdown("topic", (NO_TOPIC,),
                                          hint="any topic of the flight")
            self.field = gui.add_dropdown("field", (NO_TOPIC,),
                                          hint="its numeric columns (text ones are not)")
            self.add_button = gui.add_button("Add plot", icon=viser.Icon.PLUS)
            self.added = gui.add_dropdown("added plot", (NO_PLOT,), visible=False)
            self.remove_button = gui.add_button("Remove plot", icon=viser.Icon.TRASH,
                                                visible=False)
        self.set_fields(fields)

        @self.topic.on_update
        def _(_: viser.GuiEvent) -> None:
            self._show_fields()

        @self.add_button.on_click
        def _(_: viser.GuiEvent) -> None:
            topic, column = str(self.topic.value), str(self.field.value)
            if column in self.fields.get(topic, ()):
                self._queue(FieldRequest("add", topic, column))

        @self.remove_button.on_click
        def _(_: viser.GuiEvent) -> None:
            if self.added.value != NO_PLOT:
                self._queue(FieldRequest("remove", title=str(self.added.value)))

    def set_fields(self, fields: Fields) -> None:
        """What may be picked (live: as topics arrive); the current choice is kept while it
        is still there."""
        fields = {t: tuple(c) for t, c in fields.items() if c}
        if fields == self.fields:
            return
        self.fields = fields
        self.topic.options = tuple(fields) or (NO_TOPIC,)
        self._show_fields()

    def _show_fields(self) -> None:
        self.field.options = self.fields.get(str(self.topic.value), ()) or (NO_TOPIC,)

    def request_add(self, topic: str, column: str) -> None:
        """As choosing ``topic`` and ``column`` and clicking "Add plot" does."""
        self._queue(FieldRequest("add", topic, column))

    def request_remove(self, title: str) -> None:
        self._queue(FieldRequest("remove", title=title))

    def _queue(self, request: FieldRequest) -> None:
        with self._lock:
            self._requests.append(request)
        if self._on_request is not None:
            self._on_request()

    def take(self) -> list[FieldRequest]:
        """The requests queued since the last call, oldest first."""
        with self._lock:
            taken, self._requests = self._requests, []
        return taken

    def show_added(self, titles: Sequence[str]) -> None:
        """The added plots, for "Remove plot" (the newest chosen)."""
        self.added.options = tuple(titles) or (NO_PLOT,)
        if titles:
            self.added.value = titles[-1]
        self.added.visible = self.remove_button.visible = bool(titles)


class FieldPlots(Protocol):
    """Where added plots go: :class:`web.timeline.TimelinePlots` or
    :class:`web.plots.PlotPanel`."""

    added: list[str]

    def add_plot(self, plot: Plot) -> bool: ...
    def remove_plot(self, title: str) -> bool: ...


def carry_out(requests: Sequence[FieldRequest], plots: FieldPlots,
              gap_s: Callable[[str], float]) -> bool:
    """Add and remove the plots asked for (``gap_s(topic)``: how long a sample of that topic
    is held); whether any plot came or went. Call from the loop that owns ``plots``."""
    changed = False
    for request in requests:
        if request.action == "add":
            plot = field_plot(request.topic, request.column, gap_s(request.topic),
                              index=len(plots.added))
            changed |= plots.add_plot(plot)
        elif request.action == "remove":
            changed |= plots.remove_plot(request.title)
    return changed
