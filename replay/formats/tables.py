"""Every topic of a log as a table, the names as the log has them: what ``aliv export`` writes
and :mod:`aliv.logs` gives a notebook.

Not the flight schema (:mod:`replay.formats.reader` maps the logs into that): the log's own
topics, raw, one numpy structured array each, its time column first.

* **ULog**: pyulog's ``data_list`` (read as :func:`replay.formats.ulog.load_ulog` reads it,
  damage and all), one table per topic and multi-instance, named as pyulog's ``ulog2csv`` names
  its files: ``<topic>_<multi_id>`` (``sensor_combined_0``); the columns as ulog2csv writes
  them: ``timestamp`` (µs, as in the log) first, then the fields in the log's order, arrays as
  ``name[i]``, nested types as ``outer.inner``, the padding left out, a ``char`` array as one
  text column, every value of pyulog's type (``bool`` is pyulog's int8).
* **tlog**: one table per MAVLink message type (``ATTITUDE``), in the dialect the reader uses
  (:func:`replay.formats.tlog.tlog_dialect`: ``ardupilotmega`` for ArduPilot), every frame
  with a good CRC from every sender: ``time_s`` (the record's time, s since 1970), ``sysid``,
  ``compid``, then the message's fields in their definition's order (extensions too) as
  pymavlink decodes them, arrays as ``name[i]``, ``char`` arrays as text. The payloads are
  unpacked all at once with numpy (zero-padded and cut to the definition's size as pymavlink
  does); frames of ids the dialect lacks, and frames failing the CRC, are counted in ``notes``.
* **MCAP**: one table per channel topic (``/flight/imu``), ``log_time`` (ns) first; a JSON
  message's keys as columns (nested objects as ``outer.inner``, lists of numbers as
  ``name[i]``, other lists as their JSON text; numbers with a missing value or null as float
  with NaN); a channel of another encoding as ``log_time`` and its bytes in hex (``data``).

Use::

    tables = read_tables(path)
    tables.names                    # ["actuator_outputs_0", ..., "sensor_combined_0", ...]
    tables.table("sensor_combined_0")["gyro_rad[0]"]
"""

from __future__ import annotations

import json
import math
import re
from collections import defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from replay.formats.detect import LogError, check_file, sniff

TIME_COLUMNS = {"ulog": "timestamp", "tlog": "time_s", "mcap": "log_time"}
MAX_LISTED = 8  # names listed in an error


@dataclass
class LogTables:
    """The raw tables of one log: ``names`` in order, each built on first use."""

    path: Path
    format: str  # "ulog", "tlog", "mcap"
    names: list[str]
    #: what was left out or repaired (damaged bytes, frames of unknown ids, bad CRCs)
    notes: list[str] = field(default_factory=list)
    #: a ULog topic -> its tables (every multi-instance); empty for the other formats
    instances: dict[str, list[str]] = field(default_factory=dict)
    _build: Callable[[str], np.ndarray] | None = None
    _built: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def time_column(self) -> str:
        """The first column of every table: ``timestamp`` (ULog, µs), ``time_s`` (tlog, s since
        1970) or ``log_time`` (MCAP, ns)."""
        return TIME_COLUMNS[self.format]

    def table(self, name: str) -> np.ndarray:
        """The table ``name`` as a numpy structured array (KeyError naming the known ones)."""
        found = self._built.get(name)
        if found is None:
            if name not in self.names or self._build is None:
                raise KeyError(unknown_names([name], self))
            found = self._built[name] = self._build(name)
        return found

    def select(self, wanted: Iterable[str]) -> list[str]:
        """The tables ``wanted`` names, in the log's order: a table's exact name, or a ULog
        topic's (all its instances). ValueError naming what the log does not have."""
        chosen: set[str] = set()
        unknown = []
        for name in wanted:
            if name in self.names:
                chosen.add(name)
            elif name in self.instances:
                chosen.update(self.instances[name])
            else:
                unknown.append(name)
        if unknown:
            raise ValueError(unknown_names(unknown, self))
        return [n for n in self.names if n in chosen]


def unknown_names(unknown: list[str], tables: LogTables) -> str:
    """One line: the names the log lacks, and a few it has."""
    listed = ", ".join(tables.names[:MAX_LISTED])
    more = f" and {len(tables.names) - MAX_LISTED} more" if len(tables.names) > MAX_LISTED else ""
    kind = {"ulog": "ULog topic", "tlog": "MAVLink message type", "mcap": "MCAP channel"}
    return (f"{tables.path}: no {kind[tables.format]} {', '.join(map(repr, unknown))} in the "
            f"log (it has {listed or 'none'}{more})")


def read_tables(path: Path | str) -> LogTables:
    """The raw tables of the log at ``path`` (LogError, one line, when it cannot be read)."""
    path = check_file(path)
    kind = sniff(path)
    try:
        if kind == "ulog":
            return _ulog(path)
        if kind == "mcap":
            return _mcap(path)
        return _tlog(path)
    except LogError:
        raise
    except MemoryError:
        raise LogError(f"{path}: too large to read into memory") from None
    except Exception as exc:  # a reader's bug must still be one line for the user
        text = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
        raise LogError(f"{path}: could not be read as {kind} ({type(exc).__name__}: "
                       f"{text})") from exc


def structured(columns: dict[str, np.ndarray]) -> np.ndarray:
    """Columns of one length as a structured array, in their order."""
    n = len(next(iter(columns.values()))) if columns else 0
    out = np.empty(n, dtype=[(name, values.dtype) for name, values in columns.items()])
    for name, values in columns.items():
        out[name] = values
    return out


# --- ULog ----------------------------------------------------------------------------------
class UlogField(Protocol):
    field_name: str
    type_str: str


class UlogData(Protocol):
    """What is read of one pyulog ``ULog.Data``: a topic's instance."""

    name: str
    multi_id: int
    data: dict[str, np.ndarray]
    field_data: list[UlogField]


_ARRAY_ITEM = re.compile(r"(.*)\[(\d+)\]")


def _ulog(path: Path) -> LogTables:
    from replay.formats.ulog import load_ulog

    ulog, warnings = load_ulog(path)
    data = {f"{d.name.replace('/', '_')}_{d.multi_id}": d
            for d in sorted(ulog.data_list, key=lambda d: (d.name, d.multi_id))}
    instances: dict[str, list[str]] = defaultdict(list)
    for name, d in data.items():
        instances[d.name].append(name)
    return LogTables(path, "ulog", list(data), notes=warnings, instances=dict(instances),
                     _build=lambda name: ulog_table(data[name]))


def ulog_table(d: UlogData) -> np.ndarray:
    """One pyulog ``Data`` as ulog2csv writes it (see the module doc)."""
    columns: dict[str, np.ndarray] = {"timestamp": d.data["timestamp"]}
    texts: dict[str, list[str]] = {}  # a char array -> its element columns
    for f in d.field_data:
        name = f.field_name
        if name.startswith("_padding") or name == "timestamp":
            continue
        item = _ARRAY_ITEM.fullmatch(name)
        if item and f.type_str == "char":
            base = item.group(1)
            if base not in texts:
                texts[base] = []
                columns[base] = np.empty(0)  # its place in the order
            texts[base].append(name)
        else:
            columns[name] = d.data[name]
    for base, names in texts.items():
        columns[base] = _chars(np.stack([d.data[n] for n in names], axis=1))
    return structured(columns)


def _chars(codes: np.ndarray) -> np.ndarray:
    """Rows of char codes as text, each up to its first NUL (ulog2csv's reading)."""
    codes = codes.astype(np.uint8)
    codes[np.cumsum(codes == 0, axis=1) > 0] = 0
    raw = np.ascontiguousarray(codes).view(f"S{codes.shape[1]}").ravel()
    return np.char.decode(raw, "latin-1") if raw.size else np.zeros(0, "U1")


# --- tlog ----------------------------------------------------------------------------------
_NUMPY_TYPES = {"uint8_t": "u1", "int8_t": "i1", "uint16_t": "<u2", "int16_t": "<i2",
                "uint32_t": "<u4", "int32_t": "<i4", "uint64_t": "<u8", "int64_t": "<i8",
                "float": "<f4", "double": "<f8"}


def _tlog(path: Path) -> LogTables:
    from flightdata.mavlink.dialect import dialect_module
    from replay.formats.tlog import dialect_tables, read_records, tlog_dialect
    from replay.formats.tlog_frames import MSG_ID

    records = read_records(path)
    dialect = tlog_dialect(records)
    tables = dialect_tables(dialect)
    module = dialect_module(dialect)
    ids = records.column(MSG_ID)
    known = records.known(dialect)
    _, crc_ok = records.verdicts(dialect)
    good = known & crc_ok
    unknown_ids, unknown_n = np.unique(ids[~known], return_counts=True)
    bad_ids, bad_n = np.unique(ids[known & ~crc_ok], return_counts=True)
    names = {tables.names[i]: i for i in sorted(np.unique(ids[good]).tolist(),
                                                 key=lambda i: tables.names[i])}
    notes = [f"read with the {dialect} dialect"]
    if bad_ids.size:
        listed = ", ".join(f"{i} x{n}" for i, n in zip(bad_ids.tolist(), bad_n.tolist(),
                                                      strict=True))
        notes.append(f"{int(bad_n.sum())} frames failing the CRC check left out (ids "
                     f"{listed})")
    if unknown_ids.size:
        notes.append(f"{int(unknown_n.sum())} frames of message ids the {dialect} dialect "
                     f"does not know left out (ids {', '.join(map(str, unknown_ids.tolist()))})")

    def build(name: str) -> np.ndarray:
        msg_id = names[name]
        mine = np.flatnonzero(good & (ids == msg_id)).tolist()
        stamped = [(records.stamps_us[i], records.frames[i]) for i in mine]
        return mavlink_table(module.mavlink_map[msg_id], stamped)

    return LogTables(path, "tlog", list(names), notes=notes, _build=build)


def mavlink_table(cls: type, stamped: list[tuple[int, bytes]]) -> np.ndarray:
    """The frames of one message type (``(stamp in µs, frame)``, CRC checked; ``cls``, its
    pymavlink class) as a table: time_s, sysid, compid, then the fields in their definition's
    order."""
    spec: Any = cls
    types = dict(zip(spec.fieldnames, spec.fieldtypes, strict=True))
    lengths = dict(zip(spec.ordered_fieldnames, spec.array_lengths, strict=True))
    wire = []
    for name in spec.ordered_fieldnames:  # the payload's layout: by type size, largest first
        ctype, n = types[name].split("_mavlink_version")[0], lengths[name]
        if ctype == "char":
            wire.append((name, f"S{max(n, 1)}"))
        else:
            wire.append((name, _NUMPY_TYPES[ctype], (n,)) if n else (name, _NUMPY_TYPES[ctype]))
    dtype = np.dtype(wire)
    size = dtype.itemsize
    payloads, sysids, compids = [], [], []
    for _, frame in stamped:
        start = 6 if frame[0] == 0xFE else 10
        payload = frame[start:start + frame[1]][:size]
        payloads.append(payload + bytes(size - len(payload)))
        sysids.append(frame[3] if frame[0] == 0xFE else frame[5])
        compids.append(frame[4] if frame[0] == 0xFE else frame[6])
    values = np.frombuffer(b"".join(payloads), dtype=dtype, count=len(payloads))
    columns: dict[str, np.ndarray] = {
        "time_s": np.asarray([s for s, _ in stamped], dtype=np.float64) * 1e-6,
        "sysid": np.asarray(sysids, dtype=np.uint8),
        "compid": np.asarray(compids, dtype=np.uint8)}
    for name in spec.fieldnames:
        column = values[name]
        if column.dtype.kind == "S":
            columns[name] = np.char.decode(column, "utf-8", "replace") if len(column) else \
                np.zeros(0, "U1")
        elif column.ndim == 2:
            for i in range(column.shape[1]):
                columns[f"{name}[{i}]"] = column[:, i]
        else:
            columns[name] = column
    return structured(columns)


# --- MCAP ----------------------------------------------------------------------------------
def _mcap(path: Path) -> LogTables:
    from flightdata.recording.reader import RecordingReader

    reader = RecordingReader(path, warn=False)
    rows: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    try:
        for record in reader.records():
            rows[record.topic].append((record.log_time_ns, record.payload))
    except Exception as exc:  # mcap's own errors on a damaged file
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise LogError(f"{path}: not a readable MCAP file ({text})") from None
    info = reader.info
    notes = [] if info.complete else [info.describe().replace(f"{path}: ", "", 1)]
    if info.bad_payloads:
        notes.append(f"{info.bad_payloads} JSON messages that do not parse: kept as bytes")
    names = sorted(rows)
    return LogTables(path, "mcap", names, notes=notes,
                     _build=lambda name: channel_table(rows[name]))


def channel_table(messages: list[tuple[int, Any]]) -> np.ndarray:
    """One channel's messages, ``(log_time in ns, payload)``: a JSON object's keys as columns,
    else the bytes in hex (see the module doc)."""
    times = np.asarray([t for t, _ in messages], dtype=np.uint64)
    if not any(isinstance(p, dict) for _, p in messages):
        return structured({"log_time": times, "data": np.asarray(
            [bytes(p).hex() if isinstance(p, bytes | bytearray) else str(p)
             for _, p in messages], dtype=str)})
    flat = [_flatten(p) if isinstance(p, dict) else {"_bytes": bytes(p).hex()}
            for _, p in messages]
    keys: dict[str, None] = {}
    for row in flat:
        keys.update(dict.fromkeys(row))
    columns: dict[str, np.ndarray] = {"log_time": times}
    for key in keys:
        if key == "log_time":
            columns["log_time_payload"] = _column([row.get(key) for row in flat])
        else:
            columns[key] = _column([row.get(key) for row in flat])
    return structured(columns)


def _flatten(payload: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in payload.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        elif isinstance(value, list) and all(_is_number(v) or v is None for v in value):
            out.update({f"{name}[{i}]": v for i, v in enumerate(value)})
        elif isinstance(value, list):
            out[name] = json.dumps(value)
        else:
            out[name] = value
    return out


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _column(values: list[Any]) -> np.ndarray:
    """A JSON key's values as one column: bool, int64 (all present), float64 (NaN where
    missing or null), else text (JSON's for what is not a string, "" where missing)."""
    present = [v for v in values if v is not None]
    if present and len(present) == len(values) and all(isinstance(v, bool) for v in present):
        return np.asarray(values, dtype=bool)
    if present and all(_is_number(v) for v in present):
        if len(present) == len(values) and all(isinstance(v, int) for v in present) and \
                all(-2**63 <= v < 2**63 for v in present):
            return np.asarray(values, dtype=np.int64)
        return np.asarray([math.nan if v is None else float(v) for v in values],
                          dtype=np.float64)
    if not present:
        return np.full(len(values), math.nan)
    return np.asarray(["" if v is None else v if isinstance(v, str) else json.dumps(v)
                       for v in values], dtype=str)
