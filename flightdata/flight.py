"""The container every log reader returns: one flight in the schema's topics.

``Flight.topics`` maps a topic of :mod:`flightdata.schema` to its columns (every column of
the schema topic, ``columns`` then ``log_columns``, as float64 arrays, ``object`` arrays for
text), all of one length, sorted by ``t``. A topic the log does not carry is absent (never an
empty table); a column the log does not fill is NaN.

Time base (``Flight.time_base``):

* ``"boot"``: ``t`` is seconds since the vehicle's boot (a PX4 ULog's stamps), and
  ``t_boot_s`` is the same;
* ``"unix"``: ``t`` is seconds since the Unix epoch: the ground clock of a tlog or of our MCAP
  recordings (boot stamps mapped to it as the live ground station does), or a ULog whose
  stamps are already Unix time (``t_boot_s`` is then NaN).

A converted MCAP (``aliv convert``) keeps the time base of the log it was made from.

The span of a flight (:meth:`Flight.span`) is robust to a stray far time stamp: the samples
of all topics are split where they are more than ``CLUSTER_GAP_S`` apart, and a cluster
holding less than ``STRAY_FRACTION`` of them is left out (a real log may hold one message
far from the rest: docs/lab-notes.md).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, TypeAlias

import numpy as np

#: A JSON value as aliv writes it (``--json`` output, a flight's summaries, the catalogue's
#: rows): what :func:`json.dumps` takes, tuples as arrays.
JsonValue: TypeAlias = (dict[str, "JsonValue"] | list["JsonValue"] | tuple["JsonValue", ...]
                        | str | int | float | bool | None)

#: ANSI escape sequences: CSI (``ESC [ ... m``: PX4's console colours, which its logged
#: messages and STATUSTEXT carry), OSC (``ESC ] ... BEL``) and the two-byte ones.
_ANSI = re.compile(r"\x1b(?:\[[0-?]*[ -/]*[@-~]|\][^\x07\x1b]*(?:\x07|\x1b\\)|[@-Z\\-_])")


def plain_text(text: str) -> str:
    r"""What the vehicle said, as text to print or keep: its ANSI escape sequences (PX4's
    ``\x1b[32mReady for takeoff!\x1b[0m``) taken out, NULs and the edges' blanks stripped."""
    if "\x1b" in text:
        text = _ANSI.sub("", text)
    return text.replace("\0", "").strip()


#: Samples further apart than this split the time line into clusters (span()).
CLUSTER_GAP_S = 10.0
#: A cluster with fewer than this fraction of all samples is a stray (span()).
STRAY_FRACTION = 0.01


def clusters(times: Iterable[np.ndarray]) -> list[tuple[float, float, int]]:
    """(start, end, samples) of the runs of samples with no gap over ``CLUSTER_GAP_S``,
    strays (runs with less than ``STRAY_FRACTION`` of the samples) left out."""
    arrays = [np.asarray(a, dtype=np.float64).ravel() for a in times]
    t = np.concatenate(arrays) if arrays else np.empty(0)
    t = np.sort(t[np.isfinite(t)])
    n = t.shape[0]
    if n == 0:
        return []
    cuts = np.flatnonzero(np.diff(t) > CLUSTER_GAP_S) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [n]])
    keep = (ends - starts) >= STRAY_FRACTION * n
    if not keep.any():  # all scattered: nothing is a stray
        keep[:] = True
    return [(float(t[a]), float(t[b - 1]), int(b - a))
            for a, b, k in zip(starts, ends, keep, strict=True) if k]


def robust_span(times: Iterable[np.ndarray]) -> tuple[float, float]:
    """(start, end) of the samples ``times`` without stray clusters; NaNs if none."""
    runs = clusters(times)
    if not runs:
        return math.nan, math.nan
    return runs[0][0], runs[-1][1]


def rate_hz(t: np.ndarray) -> float:
    """Samples per second while the topic is logged: over its clusters (gaps over
    ``CLUSTER_GAP_S`` and strays left out); NaN for fewer than 2 samples in a cluster."""
    runs = clusters([t])
    duration = sum(end - start for start, end, _ in runs)
    intervals = sum(count - 1 for _, _, count in runs)
    return intervals / duration if duration > 0 else math.nan


@dataclass
class Flight:
    """One flight read from a log (see the module doc for the topics and the time base).

    ``vehicle``: what the log tells of the vehicle (autopilot, vehicle_type, firmware,
    hardware, sysid, ...), as text. ``parameters``: the values at the start of the log;
    ``parameter_changes``: (t, name, new value) logged later. ``messages``: (t, level, text)
    of the vehicle's log messages / STATUSTEXT (levels EMERGENCY ... DEBUG) and recorded
    events. ``warnings``: one line each for what was skipped, repaired or is odd.
    ``sources``: topic -> what it was read from (e.g. "sensor_combined").
    ``record_times``: see the field.
    """

    format: str
    path: Path
    topics: dict[str, dict[str, np.ndarray]]
    vehicle: dict[str, str] = field(default_factory=dict)
    parameters: dict[str, float] = field(default_factory=dict)
    messages: list[tuple[float, str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    time_base: str = "boot"
    parameter_changes: list[tuple[float, str, float]] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)
    #: Time stamps of records no topic holds (a tlog's frames of other systems, a radio,
    #: undecoded messages), so that span() covers the whole log; None: the topics do.
    record_times: np.ndarray | None = None

    def has(self, topic: str, *columns: str) -> bool:
        """The topic has rows and each of ``columns`` holds at least one value (not all NaN;
        for text: not all empty)."""
        table = self.topics.get(topic)
        if not table or len(table.get("t", ())) == 0:
            return False
        for name in columns:
            values = table.get(name)
            if values is None:
                return False
            if values.dtype == object:
                if not any(values):
                    return False
            elif not np.isfinite(values).any():
                return False
        return True

    def column(self, topic: str, name: str) -> np.ndarray:
        """One column (KeyError naming what there is)."""
        table = self.topics.get(topic)
        if table is None:
            raise KeyError(f"{self.path.name}: no topic {topic!r}; it has "
                           f"{', '.join(sorted(self.topics)) or 'none'}")
        try:
            return table[name]
        except KeyError:
            raise KeyError(f"{self.path.name}: topic {topic!r} has no column {name!r}") from None

    def samples(self, topic: str) -> int:
        table = self.topics.get(topic)
        return 0 if table is None else len(table["t"])

    def topic_span(self, topic: str) -> tuple[float, float]:
        """(start, end) of one topic, robust as :meth:`span`."""
        table = self.topics.get(topic)
        return robust_span([table["t"]]) if table else (math.nan, math.nan)

    def rate_hz(self, topic: str) -> float:
        table = self.topics.get(topic)
        return rate_hz(table["t"]) if table else math.nan

    def span(self) -> tuple[float, float]:
        """(start, end) of the log in its time base, without stray far time stamps."""
        times = [table["t"] for table in self.topics.values()]
        if self.record_times is not None:
            times.append(self.record_times)
        return robust_span(times)

    def data_span(self) -> tuple[float, float]:
        """(start, end) of the topics' rows only (the vehicle's data)."""
        return robust_span(table["t"] for table in self.topics.values())

    @property
    def duration_s(self) -> float:
        start, end = self.span()
        return end - start if end >= start else 0.0


class FlightLike(Protocol):
    """What is read of a flight by those who take any flight, not only a :class:`Flight`: the
    reruns (``replay.rerun``), the identification (``replay.identify``) and the browser's
    replay (``web``). :class:`Flight`, ``replay.synthetic.SimpleFlight`` and replay's
    ``VehicleClockFlight`` (a flight on the vehicle's clock) have it.

    ``web`` reads ``vehicle``, ``messages``, ``warnings``, ``format`` and :meth:`span` where a
    flight has them (a bare table of topics still plays)."""

    format: str
    topics: dict[str, dict[str, np.ndarray]]
    vehicle: dict[str, str]
    parameters: dict[str, float]
    messages: list[tuple[float, str, str]]
    warnings: list[str]

    def has(self, topic: str, *columns: str) -> bool: ...
    def span(self) -> tuple[float, float]: ...
