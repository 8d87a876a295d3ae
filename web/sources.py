"""Where the view's data come from: the live ground station's ring buffers, or a replayed log.

Both give the same two reads, on the flight schema's topics and columns
(``flightdata.schema``; time ``t`` in seconds):

* ``columns(topic, t0, t1)``: column arrays of the rows with t0 <= t <= t1 (None: no topic);
* ``row(topic, t)``: the newest row at or before ``t`` as {column: value} (None: none yet).

:class:`LiveSource` reads one vehicle's buffers of a
:class:`~groundstation.station.GroundStation` (what of it:
:class:`web.live_station.LiveStation`); the buffers have no locks, so it must be used from the
station's thread (its ``on_tick``). :class:`FlightSource` reads a replayed ``Flight``
(``replay.formats.reader.open_log``; what of it: :class:`flightdata.flight.FlightLike`):
sorted arrays, sliced by binary search, no copies.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from flightdata.flight import FlightLike
from web.live_station import LiveBuffer, LiveStation

Columns = Mapping[str, np.ndarray]


class DataSource(Protocol):
    def columns(self, topic: str, t0: float, t1: float) -> Columns | None: ...
    def row(self, topic: str, t: float) -> dict[str, Any] | None: ...
    def has(self, topic: str, column: str) -> bool: ...


class LiveSource:
    """One vehicle of a live ground station (call from the station's thread)."""

    def __init__(self, station: LiveStation, sysid: int) -> None:
        self.station = station
        self.sysid = sysid

    def _buffer(self, topic: str) -> LiveBuffer | None:
        return self.station.buffer(self.sysid, topic)

    def columns(self, topic: str, t0: float, t1: float) -> Columns | None:
        buf = self._buffer(topic)
        if buf is None or buf.total == 0:
            return None
        return buf.window(t1 - t0, now=t1)

    def row(self, topic: str, t: float) -> dict[str, Any] | None:
        buf = self._buffer(topic)
        return None if buf is None else buf.latest()  # live: the newest is "now"

    def has(self, topic: str, column: str) -> bool:
        return True  # every schema topic can appear on a live link

    def samples(self, topic: str) -> int:
        """How many samples of ``topic`` have arrived (0: none yet)."""
        buf = self._buffer(topic)
        return 0 if buf is None else int(buf.total)


class FlightSource:
    """A replayed flight (sorted ``t`` per topic)."""

    def __init__(self, flight: FlightLike) -> None:
        self.flight = flight
        self.topics = {name: cols for name, cols in flight.topics.items()
                       if "t" in cols and len(cols["t"])}
        starts = [cols["t"][0] for cols in self.topics.values()]
        ends = [cols["t"][-1] for cols in self.topics.values()]
        span = getattr(flight, "span", None)
        t_start, t_end = span() if callable(span) else (math.nan, math.nan)
        if math.isfinite(t_start) and math.isfinite(t_end) and t_end >= t_start:
            # Flight.span() leaves out stray far time stamps (a message logged minutes after
            # the flight), which would otherwise stretch the timeline
            self.t_start, self.t_end = float(t_start), float(t_end)
        elif starts:
            self.t_start, self.t_end = float(min(starts)), float(max(ends))
        else:
            self.t_start = self.t_end = 0.0
        if not (math.isfinite(self.t_start) and math.isfinite(self.t_end)):
            self.t_start = self.t_end = 0.0

    @property
    def duration_s(self) -> float:
        return max(self.t_end - self.t_start, 0.0)

    def columns(self, topic: str, t0: float, t1: float) -> Columns | None:
        cols = self.topics.get(topic)
        if cols is None:
            return None
        t = cols["t"]
        i0, i1 = np.searchsorted(t, t0, "left"), np.searchsorted(t, t1, "right")
        return {name: values[i0:i1] for name, values in cols.items()}

    def row(self, topic: str, t: float) -> dict[str, Any] | None:
        cols = self.topics.get(topic)
        if cols is None:
            return None
        i = int(np.searchsorted(cols["t"], t, "right")) - 1
        if i < 0:
            return None
        return {name: _scalar(values[i]) for name, values in cols.items()}

    def has(self, topic: str, column: str) -> bool:
        cols = self.topics.get(topic)
        return cols is not None and column in cols


def _scalar(value: Any) -> Any:
    return float(value) if isinstance(value, np.floating | np.integer) else value
