"""MCAP files into a Flight: ours (converted or recorded) and foreign ones with JSON.

Read in one pass from the start with :class:`flightdata.recording.reader.RecordingReader`,
so a cut-off file (a recorder killed, a copy cut short) gives everything up to its last
complete chunk, and a warning says what was not read. Then, in this order:

1. a converted file (:mod:`flightdata.recording.flight_layout`: ``/flight/<topic>`` rows): its
topics as written,
   the facts from its metadata;
2. a live recording (``/mavlink/raw``): the raw bytes re-decoded through the live ground
   station (:mod:`replay.formats.mavlink_replay`), one parser per link, in order of arrival;
3. a foreign file with JSON channels whose topic (its last path segment) is a flight-schema
   topic (fields named as the columns; ``t`` from the payload or the log time) or a MAVLink
   message type (fields as pymavlink's: packed into frames and decoded like a tlog's);
4. otherwise LogError naming the file, saying it has no flight topics and what it has.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from flightdata.flight import Flight, plain_text
from flightdata.mavlink.dialect import mavlink
from flightdata.mavlink.px4_events import EventDefinitions, EventDefinitionsError
from flightdata.recording.flight_layout import (
    FLIGHT_TOPIC_PREFIX,
    JSON_METADATA,
    LOG_MESSAGES_TOPIC,
)
from flightdata.recording.reader import Record, RecordingReader
from flightdata.recording.writer import (
    EVENT_DEFINITIONS_TOPIC,
    EVENTS_TOPIC,
    METADATA_NAME,
    RAW_TOPIC,
)
from flightdata.schema import TOPICS_BY_NAME
from flightdata.topics import Table, sort_by_time, table
from replay.formats.detect import LogError
from replay.formats.mavlink_replay import FlightParts, StationReplay
from replay.formats.options import ReadOptions

_CLASSES = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}
MAX_LISTED = 8


class _Collected:
    """The file's messages, by what they are."""

    def __init__(self) -> None:
        self.rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
        self.raw: dict[str, list[tuple[int, bytes]]] = defaultdict(list)  # link -> records
        self.messages: list[tuple[float, str, str]] = []
        self.events: list[tuple[int, dict[str, Any]]] = []
        self.json: dict[str, list[tuple[int, dict[str, Any]]]] = defaultdict(list)

    def add(self, rec: Record) -> None:
        topic, payload = rec.topic, rec.payload
        if topic.startswith(FLIGHT_TOPIC_PREFIX) and isinstance(payload, dict):
            self.rows[topic[len(FLIGHT_TOPIC_PREFIX):]].append(payload)
        elif topic == RAW_TOPIC and isinstance(payload, bytes | bytearray):
            self.raw[rec.link].append((rec.log_time_ns, bytes(payload)))
        elif topic == LOG_MESSAGES_TOPIC and isinstance(payload, dict):
            self.messages.append((float(payload.get("t", rec.log_time_ns * 1e-9)),
                                  str(payload.get("level", "")),
                                  plain_text(str(payload.get("text", "")))))
        elif topic == EVENTS_TOPIC and isinstance(payload, dict):
            self.events.append((rec.log_time_ns, payload))
        elif isinstance(payload, dict):
            self.json[topic].append((rec.log_time_ns, payload))


def read_mcap(path: Path, options: ReadOptions | None = None) -> Flight:
    options = options or ReadOptions()
    reader = RecordingReader(path, warn=False)
    found = _Collected()
    try:
        for rec in reader.records():
            found.add(rec)
    except Exception as exc:  # mcap raises its own errors, struct.error, ... on damage
        raise LogError(f"{path}: not a readable MCAP file ({_first_line(exc)})") from None
    info = reader.info
    warnings = [] if info.complete else [info.describe().replace(f"{path}: ", "", 1)]
    if info.bad_payloads:
        warnings.append(f"{info.bad_payloads} JSON messages that do not parse: skipped")
    meta = info.metadata.get(METADATA_NAME, {})
    if found.rows:
        return _converted(path, found, meta, warnings)
    if found.raw:
        return _recorded(path, found, meta, warnings, options)
    flight = _foreign(path, found, warnings, options)
    if flight is not None:
        return flight
    if info.messages == 0 and not info.complete:
        raise LogError(f"{path}: an MCAP file cut off before its first complete chunk: "
                       "no message could be read")
    raise LogError(f"{path}: no flight topics in this MCAP file; it has "
                   f"{_listing(path, info.topics)}")


def _first_line(exc: BaseException) -> str:
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__


def _listing(path: Path, topics: dict[str, int]) -> str:
    if not topics:
        return "no messages"
    encodings = _encodings(path)
    items = []
    for name, count in sorted(topics.items())[:MAX_LISTED]:
        enc = encodings.get(name)
        items.append(f"{name} ({count} messages{f', {enc}' if enc else ''})")
    more = f" and {len(topics) - MAX_LISTED} more" if len(topics) > MAX_LISTED else ""
    return ", ".join(items) + more


def _encodings(path: Path) -> dict[str, str]:
    """topic -> "encoding cdr, schema std_msgs/msg/String" from the summary (if any)."""
    from mcap.reader import make_reader

    out: dict[str, str] = {}
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:
        return out
    if summary is None:
        return out
    for ch in summary.channels.values():
        schema = summary.schemas.get(ch.schema_id)
        text = f"encoding {ch.message_encoding or '-'}"
        if schema is not None and schema.name:
            text += f", schema {schema.name}"
        out[ch.topic] = text
    return out


# --- 1. converted ------------------------------------------------------------------------------
def _rows_table(name: str, rows: list[dict[str, Any]]) -> Table:
    tp = TOPICS_BY_NAME[name]
    columns: dict[str, Any] = {}
    for col in tp.all_columns:
        values = [row.get(col.name) for row in rows]
        if col.is_text:
            arr = np.empty(len(values), dtype=object)
            arr[:] = ["" if v is None else str(v) for v in values]
            columns[col.name] = arr
        else:  # JSON null (NaN when written) -> NaN
            columns[col.name] = np.array(values, dtype=np.float64)
    return table(name, columns, len(rows))


def _metadata_json(meta: dict[str, str], key: str, default: Any) -> Any:
    try:
        return json.loads(meta[key])
    except (KeyError, ValueError):
        return default


def _converted(path: Path, found: _Collected, meta: dict[str, str],
               warnings: list[str]) -> Flight:
    topics: dict[str, Table] = {}
    for name, rows in found.rows.items():
        if name not in TOPICS_BY_NAME:
            warnings.append(f"/flight/{name}: not a flight-schema topic, skipped")
            continue
        topics[name], _ = sort_by_time(_rows_table(name, rows))
    facts = {key: _metadata_json(meta, key, None) for key in JSON_METADATA}
    vehicle = {str(k): str(v) for k, v in (facts["vehicle"] or {}).items()}
    if meta.get("converted_from"):
        vehicle.setdefault("converted_from", meta["converted_from"])
    raw_times = [t for recs in found.raw.values() for t, _ in recs]
    return Flight(
        format="mcap", path=path, topics=topics, vehicle=vehicle,
        parameters={str(k): float(v) for k, v in (facts["parameters"] or {}).items()},
        messages=sorted(found.messages, key=lambda m: m[0]),
        warnings=[str(w) for w in (facts["warnings"] or [])] + warnings,
        time_base=meta.get("time_base", "unix"),
        parameter_changes=[(float(t), str(n), float(v))
                           for t, n, v in (facts["parameter_changes"] or [])],
        sources={str(k): str(v) for k, v in (facts["sources"] or {}).items()},
        record_times=np.array(raw_times, dtype=np.float64) * 1e-9 if raw_times else None)


# --- 2. recorded -------------------------------------------------------------------------------
def _event_definitions(found: _Collected, warnings: list[str]) -> EventDefinitions | None:
    """PX4's event definitions the live station kept in the recording, if any."""
    for _t_ns, payload in found.json.get(EVENT_DEFINITIONS_TOPIC, ())[-1:]:
        try:
            return EventDefinitions(payload.get("definitions") or {},
                                    str(payload.get("source", "the recording")))
        except EventDefinitionsError as exc:
            warnings.append(f"PX4's events stay numbers: {exc}")
    return None


def _recorded(path: Path, found: _Collected, meta: dict[str, str], warnings: list[str],
              options: ReadOptions) -> Flight:
    best: tuple[int, str, FlightParts] | None = None
    definitions = _event_definitions(found, warnings)
    for link, records in found.raw.items():
        # as the live link parsed it: a UDP datagram holds whole frames (a partial one is
        # dropped), a serial or TCP read may end inside a frame that the next one completes
        replay = StationReplay(options, datagrams=link.startswith("udp"),
                               event_definitions=definitions)
        for t_ns, data in records:
            replay.ingest(data, t_ns)
        parts = replay.flight_parts()
        rows = sum(len(tab["t"]) for tab in parts.topics.values())
        counters = replay.decoder.health.counters
        if counters.bad_frames:
            parts.warnings.insert(0, f"{counters.bad_frames} bad frames on the raw channel "
                                     f"(link {link or '-'}): skipped")
        if best is None or rows > best[0]:
            best = (rows, link, parts)
    assert best is not None
    _, link, parts = best
    if len(found.raw) > 1:
        warnings.append(f"the recording has {len(found.raw)} links; the topics come from "
                        f"{link or 'the unnamed one'} (the most data)")
    if not parts.topics:
        raise LogError(f"{path}: a recording whose raw MAVLink bytes decode to no flight "
                       "topic")
    vehicle = parts.vehicle
    for key in ("connection", "airframe", "aliv_version", "started_utc"):
        if meta.get(key):
            vehicle.setdefault(f"recording_{key}", meta[key])
    messages = parts.messages + _events(found)
    times = [t for recs in found.raw.values() for t, _ in recs]
    return Flight(format="mcap", path=path, topics=parts.topics, vehicle=vehicle,
                  parameters=parts.parameters, messages=sorted(messages, key=lambda m: m[0]),
                  warnings=warnings + parts.warnings, time_base="unix",
                  parameter_changes=parts.parameter_changes, sources=parts.sources,
                  record_times=np.array(times, dtype=np.float64) * 1e-9)


def _events(found: _Collected) -> list[tuple[float, str, str]]:
    out = []
    for t_ns, payload in found.events:
        details = ", ".join(f"{k}={v}" for k, v in payload.items() if k != "kind")
        out.append((t_ns * 1e-9, "EVENT", f"{payload.get('kind', '?')}"
                    + (f" ({details})" if details else "")))
    return out


# --- 3. foreign --------------------------------------------------------------------------------
def _foreign(path: Path, found: _Collected, warnings: list[str],
             options: ReadOptions) -> Flight | None:
    topics: dict[str, Table] = {}
    sources: dict[str, str] = {}
    mavlink_msgs: list[tuple[int, str, dict[str, Any]]] = []
    for topic, items in found.json.items():
        name = topic.rstrip("/").rsplit("/", 1)[-1]
        if name in TOPICS_BY_NAME:
            tab = _schema_rows(name, items)
            topics[name], _ = sort_by_time(tab)
            sources[name] = topic
        elif name.upper() in _CLASSES:
            mavlink_msgs += [(t, name.upper(), p) for t, p in items]
    parts = None
    if mavlink_msgs:
        parts, skipped = _replay_json(mavlink_msgs, options)
        if skipped:
            warnings.append(f"{skipped} JSON MAVLink messages whose fields do not fit "
                            "pymavlink's definition: skipped")
        for name, tab in parts.topics.items():
            if name not in topics:
                topics[name] = tab
                sources[name] = parts.sources.get(name, "")
    if not topics:
        return None
    ignored = sorted(t for t in found.json
                     if t.rstrip("/").rsplit("/", 1)[-1] not in TOPICS_BY_NAME
                     and t.rstrip("/").rsplit("/", 1)[-1].upper() not in _CLASSES)
    if ignored:
        warnings.append(f"JSON topics that are no flight topic, skipped: {', '.join(ignored)}")
    return Flight(format="mcap", path=path, topics=topics,
                  vehicle=parts.vehicle if parts else {},
                  parameters=parts.parameters if parts else {},
                  messages=sorted((parts.messages if parts else []) + found.messages
                                  + _events(found), key=lambda m: m[0]),
                  warnings=warnings + (parts.warnings if parts else []), time_base="unix",
                  parameter_changes=parts.parameter_changes if parts else [],
                  sources=sources)


def _schema_rows(name: str, items: list[tuple[int, dict[str, Any]]]) -> Table:
    rows = []
    for t_ns, payload in items:
        row = dict(payload)
        if not isinstance(row.get("t"), int | float):
            row["t"] = t_ns * 1e-9
        rows.append(row)
    return _rows_table(name, rows)


def _coerce(ctype: str, value: Any) -> Any:
    if ctype.startswith("char"):
        return "" if value is None else str(value)
    if ctype in ("float", "double"):
        return float("nan") if value is None else float(value)
    return 0 if value is None else int(value)


def _replay_json(msgs: list[tuple[int, str, dict[str, Any]]], options: ReadOptions
                 ) -> tuple[FlightParts, int]:
    """JSON MAVLink messages, packed into frames, through the ground station in time order."""
    replay = StationReplay(options, datagrams=True)
    packers: dict[tuple[int, int], Any] = {}
    skipped = 0
    by_sysid: Counter[int] = Counter()
    msgs.sort(key=lambda m: m[0])
    for t_ns, name, payload in msgs:
        cls = _CLASSES[name]
        sysid = int(payload.get("_sysid", 1))
        compid = int(payload.get("_compid", 1))
        try:
            lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
            values = []
            for fname, ctype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
                v = payload.get(fname)
                if lengths.get(fname) and not ctype.startswith("char"):
                    v = [_coerce(ctype, x) for x in (v or [None] * lengths[fname])]
                else:
                    v = _coerce(ctype, v)
                values.append(v)
            mav = packers.get((sysid, compid))
            if mav is None:
                mav = packers[(sysid, compid)] = mavlink.MAVLink(None, sysid, compid)
            frame = bytes(cls(*values).pack(mav))
            mav.seq = (mav.seq + 1) % 256  # pack() does not advance it (send() does)
        except Exception:  # a field of the wrong type or range
            skipped += 1
            continue
        by_sysid[sysid] += 1
        replay.ingest(frame, t_ns)
    return replay.flight_parts(by_sysid), skipped
