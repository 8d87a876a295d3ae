"""Everything a log holds, not only what the flight schema maps: what ``aliv info`` lists.

A :class:`~flightdata.flight.Flight` keeps the topics the flight is made of. ``aliv info`` also
shows what pyulog's ``ulog_info`` shows (every ULog topic with its multi-instances), every
MAVLink message type of a tlog and every channel of an MCAP file, with sample counts and rates,
and for a ULog its default parameters and its PX4 events. :func:`inventory` reads the file
again for that (a ULog through pyulog: 0.05-0.3 s for the logs in ../shared/flights).

A ULog that does not walk cleanly to its end (:func:`replay.formats.ulog_scan.walks_to_end`)
is read with its damaged byte ranges cut out (:func:`~replay.formats.ulog_scan.without_damage`),
since pyulog can go round in circles on damage; for the damaged logs in ../shared/flights that
lists the same topics as pyulog on the original, with a few more records recovered.
"""

from __future__ import annotations

import contextlib
import io
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightdata.flight import rate_hz, robust_span
from replay.formats.ulog_scan import scan, walks_to_end, without_damage


@dataclass(frozen=True)
class Entry:
    """One topic / message type / channel of the log.

    ``instance``: a ULog topic's multi_id, an MCAP channel's id, 0 for a MAVLink type (whose
    senders are in ``extra["sources"]``). ``extra``: what the format adds (a ULog topic's
    message size, an MCAP channel's schema and encoding).
    """

    name: str
    instance: int
    samples: int
    rate_hz: float
    start: float
    end: float
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Inventory:
    """What :func:`inventory` found. ``kind`` names what an entry is (for the text)."""

    kind: str
    entries: list[Entry] = field(default_factory=list)
    #: ULog default parameters: "system" and "current_setup" (the airframe's) -> name -> value;
    #: empty when the log has none (older PX4 writes no defaults).
    defaults: dict[str, dict[str, float]] = field(default_factory=dict)
    #: (t in the log's time base, level, text) of PX4 events, decoded where the log carries
    #: its event definitions.
    events: list[tuple[float, str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _entry(name: str, instance: int, t: np.ndarray, **extra: Any) -> Entry:
    t0, t1 = robust_span([t]) if len(t) else (math.nan, math.nan)
    return Entry(name, instance, int(len(t)), rate_hz(t) if len(t) > 1 else math.nan,
                 t0, t1, dict(extra))


def inventory(path: Path, kind: str) -> Inventory:
    """Every topic / message type / channel of the log at ``path`` of format ``kind``
    ("ulog", "tlog", "mcap"), times in seconds of the log's own time base."""
    if kind == "ulog":
        return _ulog(path)
    if kind == "tlog":
        return _tlog(path)
    if kind == "mcap":
        return _mcap(path)
    raise ValueError(f"{path}: no inventory for format {kind!r}")


def _source(path: Path) -> tuple[Any, bool]:
    """What pyulog reads: the file, or (damaged) a copy with the damage cut out."""
    buf = path.read_bytes()
    if walks_to_end(buf):
        return str(path), False
    return io.BytesIO(without_damage(buf, scan(buf))), True


def _load_ulog(path: Path, names: list[str] | None = None) -> tuple[Any, list[str]]:
    from pyulog import ULog

    source, repaired = _source(path)
    notes = ["topics counted with the damaged byte ranges cut out"] if repaired else []
    with contextlib.redirect_stdout(io.StringIO()):  # pyulog prints its warnings
        return ULog(source, message_name_filter_list=names, disable_str_exceptions=True), notes


def _ulog(path: Path) -> Inventory:
    from pyulog import ULog

    ulog, notes = _load_ulog(path)
    out = Inventory(kind="ULog topic", notes=notes)
    for d in sorted(ulog.data_list, key=lambda d: (d.name, d.multi_id)):
        size = sum(ULog.get_field_size(f.type_str) for f in d.field_data)
        t = d.data["timestamp"].astype(np.float64) * 1e-6
        out.entries.append(_entry(d.name, int(d.multi_id), t, message_bytes=size))
    for bit, name in ((0, "system"), (1, "current_setup")):
        values = {str(k): float(v) for k, v in ulog.get_default_parameters(bit).items()
                  if isinstance(v, int | float)}
        if values:
            out.defaults[name] = values
    out.events = _events(ulog)
    return out


def _events(ulog: Any) -> list[tuple[float, str, str]]:
    """PX4 events through pyulog; definitions only from the log itself (pyulog would
    otherwise download PX4's, and aliv info reads files, never the network)."""
    if not any(d.name == "event" for d in ulog.data_list):
        return []
    from pyulog.px4_events import PX4Events

    events = PX4Events()
    events.set_default_json_definitions_cb(lambda _has_parser: None)
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            found = events.get_logged_events(ulog)
        except Exception:  # pyulog's parser on a damaged definitions blob
            found = []
    return [(int(t) * 1e-6, level, str(text)) for t, level, text in found]


def _tlog(path: Path) -> Inventory:
    from replay.formats.tlog import dialect_tables, split_records, tlog_dialect
    from replay.formats.tlog_frames import COMPID, MSG_ID, STAMP, SYSID

    records = split_records(path.read_bytes())
    dialect = tlog_dialect(records)  # the reader's: ardupilotmega for ArduPilot
    tables = dialect_tables(dialect)
    ids = records.column(MSG_ID)
    _, crc_ok = records.verdicts(dialect)
    bad = records.known(dialect) & ~crc_ok  # an unknown id's CRC cannot be checked: kept
    rows = records.rows[~bad]
    out = Inventory(kind="MAVLink message")

    def name(msg_id: int) -> str:
        return tables.names.get(msg_id, f"UNKNOWN_{msg_id}")

    bad_ids, bad_n = np.unique(ids[bad], return_counts=True)
    bad_count = dict(zip(bad_ids.tolist(), bad_n.tolist(), strict=True))
    order = np.argsort(rows[:, MSG_ID], kind="stable")  # each id's frames, in file order
    rows = rows[order]
    kept_ids = np.unique(rows[:, MSG_ID])
    starts = np.searchsorted(rows[:, MSG_ID], kept_ids, side="left").tolist()
    ends = np.searchsorted(rows[:, MSG_ID], kept_ids, side="right").tolist()
    bounds = dict(zip(kept_ids.tolist(), zip(starts, ends, strict=True), strict=True))
    for msg_id in sorted(set(bounds) | set(bad_count), key=name):
        lo, hi = bounds.get(msg_id, (0, 0))
        mine = rows[lo:hi]
        t = mine[:, STAMP].astype(np.float64) * 1e-6
        keys = mine[:, SYSID] * 256 + mine[:, COMPID]
        found, first, counts = np.unique(keys, return_index=True, return_counts=True)
        by_first = np.argsort(first, kind="stable")  # as counting one by one inserts them
        sources = {f"{k >> 8}/{k & 0xFF}": n for k, n in
                   zip(found[by_first].tolist(), counts[by_first].tolist(), strict=True)}
        extra: dict[str, Any] = {"msg_id": msg_id, "sources": sources}
        if bad_count.get(msg_id):
            extra["bad_crc"] = bad_count[msg_id]
        out.entries.append(_entry(name(msg_id), 0, t, **extra))
    return out


def _mcap(path: Path) -> Inventory:
    from mcap.reader import make_reader

    out = Inventory(kind="MCAP channel")
    times: dict[int, list[int]] = defaultdict(list)
    channels: dict[int, Any] = {}
    schemas: dict[int, Any] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                channels[channel.id] = channel
                if schema is not None:
                    schemas[channel.id] = schema
                times[channel.id].append(message.log_time)
        except Exception as exc:  # a cut-off file: count what came before the cut
            out.notes.append(f"read up to a damaged or missing part ({type(exc).__name__})")
    for cid in sorted(channels, key=lambda c: (channels[c].topic, c)):
        ch = channels[cid]
        schema = schemas.get(cid)
        t = np.asarray(times[cid], dtype=np.float64) * 1e-9
        out.entries.append(_entry(ch.topic, cid, t, schema=schema.name if schema else "",
                                  schema_encoding=schema.encoding if schema else "",
                                  message_encoding=ch.message_encoding))
    return out


def ulog_datasets(path: Path, names: list[str]) -> dict[tuple[str, int], dict[str, np.ndarray]]:
    """Only the ULog topics ``names``, every instance: (name, multi_id) -> field -> values,
    with "t" in seconds (the log's time base). For what the flight schema does not map (the
    vibration view's vehicle_imu_status, esc_status, vehicle_land_detected, ...)."""
    ulog, _ = _load_ulog(path, list(names))
    out: dict[tuple[str, int], dict[str, np.ndarray]] = {}
    for d in ulog.data_list:
        fields = dict(d.data)
        fields["t"] = fields["timestamp"].astype(np.float64) * 1e-6
        out[(d.name, int(d.multi_id))] = fields
    return out
