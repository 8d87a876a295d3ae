"""MAVLink telemetry logs (``.tlog``: QGroundControl, MAVProxy) into a Flight.

A tlog is a run of records, each an 8-byte big-endian time stamp (microseconds since 1970,
when the ground station received it) and one MAVLink 1 or 2 frame. :func:`split_records`
walks them in one compiled call (:mod:`replay.formats.tlog_frames`): a frame's length comes
from its header, so no parser runs over the time stamps; bytes that make no record (a time
stamp outside 2000-2100 or no frame marker after it) are skipped to the next plausible record
and counted; a final record cut short is reported. A second compiled pass checks every
frame's CRC with the dialect's CRC extras.

Decoding is the live ground station's (:mod:`replay.formats.mavlink_replay`): the frames of
the messages the flight schema or the flight's facts need (the decoders' messages,
HEARTBEAT, STATUSTEXT, PARAM_VALUE, AUTOPILOT_VERSION) go to the station's decoder at their
records' times (:meth:`~replay.formats.mavlink_replay.StationReplay.ingest_frames`: what its
``ingest`` of each frame would give). The other frames are not decoded (that is what makes
this faster than pymavlink's own tlog reader): numpy over the records' columns counts them,
their CRC verdicts tell a frame broken on the radio link from a message, and their sequence
numbers give the link loss.

The dialect is the vehicle's (:func:`tlog_dialect`): ``ardupilotmega`` when a HEARTBEAT in
the file says ArduPilot, ``common`` (with PX4's extra messages) otherwise.
"""

from __future__ import annotations

import functools
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightdata.decoder import VEHICLE_WORDS
from flightdata.flight import Flight
from flightdata.mavlink.dialect import DIALECT, dialect_for, dialect_module
from flightdata.mavlink.framing import MESSAGE, crc_extra_table
from flightdata.telemetry import DECODERS
from replay.formats.detect import LogError
from replay.formats.mavlink_replay import HOOKED, StationReplay
from replay.formats.options import ReadOptions
from replay.formats.tlog_frames import (
    COMPID,
    LENGTH,
    MSG_ID,
    SEQ,
    STAMP,
    START,
    SYSID,
    VERSION,
    index_tlog,
    verdicts,
)

HEARTBEAT_ID = 0
_AUTOPILOT_BYTE = 5  # HEARTBEAT's payload on the wire: custom_mode (4 bytes), type, autopilot


@dataclass(frozen=True)
class DialectTables:
    """What the reader looks up per message id, for one dialect."""

    name: str
    ingested: frozenset[int]  # the ids decoded through the ground station
    crc_extra: dict[int, bytes]  # every id the dialect knows
    names: dict[int, str]

    @functools.cached_property
    def ingested_ids(self) -> np.ndarray:
        return np.array(sorted(self.ingested), dtype=np.int64)


@functools.cache
def dialect_tables(name: str = DIALECT) -> DialectTables:
    module = dialect_module(name)
    ids = {cls.msgname: msg_id for msg_id, cls in module.mavlink_map.items()}
    return DialectTables(
        name, frozenset(ids[n] for n in (*DECODERS, *HOOKED, *VEHICLE_WORDS) if n in ids),
        {msg_id: bytes((cls.crc_extra,)) for msg_id, cls in module.mavlink_map.items()},
        {msg_id: cls.msgname for msg_id, cls in module.mavlink_map.items()})


#: Message ids decoded through the ground station (the common dialect's).
INGESTED = dialect_tables().ingested


class TlogRecords:
    """The records of one tlog (:func:`split_records`): per record its stamp (us since 1970),
    where its frame is and the frame's header, as the columns of
    :mod:`replay.formats.tlog_frames`; and what was not one."""

    def __init__(self, data: bytes, rows: np.ndarray, garbage: np.ndarray,
                 truncated_bytes: int) -> None:
        self.data = data
        self.rows = rows  # int64, one row per record (tlog_frames.STAMP ... VERSION)
        self.garbage: list[tuple[int, int]] = [(int(a), int(n)) for a, n in garbage.tolist()]
        self.truncated_bytes = truncated_bytes  # a last record cut short
        self._verdicts: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def size_bytes(self) -> int:
        return len(self.data)

    def __len__(self) -> int:
        return self.rows.shape[0]

    def column(self, index: int) -> np.ndarray:
        """One column of the records (``tlog_frames.STAMP``, ``MSG_ID``, ...)."""
        return self.rows[:, index]

    @functools.cached_property
    def stamps_us(self) -> list[int]:
        return self.rows[:, STAMP].tolist()

    @functools.cached_property
    def frames(self) -> list[bytes]:
        data = self.data
        return [data[a:a + n] for a, n in self.rows[:, [START, LENGTH]].tolist()]

    @property
    def garbage_bytes(self) -> int:
        return sum(n for _, n in self.garbage)

    def known(self, dialect: str) -> np.ndarray:
        """Which frames are of an id ``dialect`` knows."""
        table = crc_extra_table(dialect_module(dialect))
        ids = self.rows[:, MSG_ID]
        return (ids < table.size) & (table[np.minimum(ids, table.size - 1)] >= 0)

    def verdicts(self, dialect: str) -> tuple[np.ndarray, np.ndarray]:
        """(kind, crc_ok) of each frame with ``dialect``'s CRC extras
        (:func:`replay.formats.tlog_frames.check_frames`)."""
        found = self._verdicts.get(dialect)
        if found is None:
            table = crc_extra_table(dialect_module(dialect))
            found = self._verdicts[dialect] = verdicts(self.data, self.rows, table)
        return found


def split_records(buf: bytes) -> TlogRecords:
    """Walk the records of a whole tlog held in ``buf`` (one compiled call)."""
    rows, garbage, truncated = index_tlog(buf)
    return TlogRecords(buf, rows, garbage, truncated)


def tlog_dialect(records: TlogRecords) -> str:
    """The dialect to read the tlog with: ``ardupilotmega`` when a HEARTBEAT (with a good CRC)
    says ``MAV_AUTOPILOT_ARDUPILOTMEGA``, else ``common``
    (:func:`flightdata.mavlink.dialect.dialect_for`)."""
    rows = records.rows[records.column(MSG_ID) == HEARTBEAT_ID]
    if rows.shape[0] == 0:
        return DIALECT
    # HEARTBEAT's CRC extra is the same in every dialect: common's table checks them
    _, ok = verdicts(records.data, rows, crc_extra_table(dialect_module(DIALECT)))
    rows = rows[ok]
    buf = np.frombuffer(records.data, dtype=np.uint8)
    payload_at = rows[:, START] + np.where(rows[:, VERSION] == 1, 6, 10)
    # MAVLink 2 may cut trailing zero bytes: a payload too short for it says 0 (generic)
    has_byte = buf[rows[:, START] + 1] > _AUTOPILOT_BYTE
    autopilot = np.where(has_byte, buf[np.where(has_byte, payload_at + _AUTOPILOT_BYTE, 0)], 0)
    for value in autopilot[np.sort(np.unique(autopilot, return_index=True)[1])].tolist():
        if dialect_for(value) != DIALECT:
            return dialect_for(value)
    return DIALECT


@dataclass
class FrameStats:
    """What the frames were, beyond what the station decoded."""

    by_sysid: Counter[int] = field(default_factory=Counter)
    versions: Counter[int] = field(default_factory=Counter)  # 1, 2
    bad_crc: Counter[int] = field(default_factory=Counter)  # msg id -> frames
    bad_crc_bytes: int = 0
    unknown: Counter[int] = field(default_factory=Counter)  # ids the dialect lacks
    lost: Counter[tuple[int, int]] = field(default_factory=Counter)  # by sequence gaps
    received: Counter[tuple[int, int]] = field(default_factory=Counter)


def read_records(path: Path) -> TlogRecords:
    """The tlog's records (LogError when the file cannot be read or holds none)."""
    try:
        buf = path.read_bytes()
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    records = split_records(buf)
    if not len(records):
        raise LogError(f"{path}: not a ULog, MCAP or MAVLink tlog file (no ULog or MCAP magic"
                       f", and none of its {len(buf)} bytes make a tlog record)")
    return records


def read_tlog(path: Path, options: ReadOptions | None = None) -> Flight:
    """The flight in a tlog (LogError when no MAVLink frame can be read from it)."""
    options = options or ReadOptions()
    records = read_records(path)
    replay = StationReplay(options, datagrams=True)
    tables = dialect_tables(tlog_dialect(records))
    replay.decoder.use_dialect(tables.name)
    stats = _feed(records, replay, tables)
    good = sum(stats.by_sysid.values())
    if good == 0:
        raise LogError(f"{path}: not a usable tlog: {len(records)} records, none with "
                       "a valid MAVLink frame")
    parts = replay.flight_parts(stats.by_sysid)
    warnings = (_record_warnings(records) + _frame_warnings(stats, replay, tables)
                + parts.warnings)
    vehicle = parts.vehicle
    vehicle["mavlink"] = " and ".join(str(v) for v in sorted(stats.versions))
    vehicle["mavlink_dialect"] = tables.name
    if not parts.topics:
        raise LogError(f"{path}: no flight topics in the tlog ({good} MAVLink frames, none "
                       "of a message the flight schema decodes)")
    return Flight(format="tlog", path=path, topics=parts.topics, vehicle=vehicle,
                  parameters=parts.parameters, messages=parts.messages, warnings=warnings,
                  time_base="unix", parameter_changes=parts.parameter_changes,
                  sources=parts.sources,
                  record_times=records.column(STAMP).astype(np.float64) * 1e-6)


def _feed(records: TlogRecords, replay: StationReplay, tables: DialectTables) -> FrameStats:
    """The frames of the ingested ids to the station, all frames to the counters.

    The counters are numpy over the records' columns. A frame of an ingested id is bad when
    the station finds it bad (its verdict: a bad CRC or bad flags); any other frame of a
    known id when its CRC fails (flags aside); a frame of an id the dialect lacks cannot be
    checked and counts as received, as do the good ones. Link loss: per (sysid, compid), the
    sequence gaps between its good frames, a gap of 128 or more being a reorder or a restart.
    """
    kind, crc_ok = records.verdicts(tables.name)
    ids = records.column(MSG_ID)
    ingested = np.isin(ids, tables.ingested_ids)
    known = records.known(tables.name)
    rows = records.rows[ingested]
    replay.ingest_frames(records.data, rows, rows[:, STAMP] * 1000)

    bad = np.where(ingested, kind != MESSAGE, known & ~crc_ok)
    good = ~bad
    stats = FrameStats()
    stats.bad_crc = _tally(ids[bad])
    stats.bad_crc_bytes = int(records.column(LENGTH)[bad].sum())
    stats.unknown = _tally(ids[~known])
    sysids = records.column(SYSID)[good]
    stats.by_sysid = _tally(sysids)
    stats.versions = _tally(records.column(VERSION)[good])
    keys = (sysids << 8) | records.column(COMPID)[good]
    seqs = records.column(SEQ)[good]
    order = np.argsort(keys, kind="stable")  # each component's frames, in their order
    keys, seqs = keys[order], seqs[order]
    gaps = (seqs[1:] - seqs[:-1] - 1) & 0xFF
    lossy = (keys[1:] == keys[:-1]) & (gaps > 0) & (gaps < 128)
    lost = _tally(keys[1:][lossy], gaps[lossy])
    stats.lost = Counter({(k >> 8, k & 0xFF): n for k, n in lost.items()})
    stats.received = Counter({(k >> 8, k & 0xFF): n for k, n in _tally(keys).items()})
    return stats


def _tally(values: np.ndarray, weights: np.ndarray | None = None) -> Counter[int]:
    """A Counter of ``values`` (summing ``weights``, else counting), its keys in the order
    of their first occurrence, as counting one by one would insert them (``most_common``
    breaks ties by that order)."""
    keys, first, inverse = np.unique(values, return_index=True, return_inverse=True)
    sums = np.bincount(inverse, weights=weights, minlength=keys.size)
    order = np.argsort(first, kind="stable")
    return Counter(dict(zip(keys[order].tolist(), sums[order].astype(np.int64).tolist(),
                            strict=True)))


def _record_warnings(records: TlogRecords) -> list[str]:
    out = []
    if records.garbage:
        out.append(f"{records.garbage_bytes} bytes that make no tlog record skipped "
                   f"({len(records.garbage)} runs, the first at byte {records.garbage[0][0]})")
    if records.truncated_bytes:
        out.append(f"the last record is cut off: {records.truncated_bytes} bytes at the end "
                   "are not a complete frame (the file was cut short)")
    return out


def _frame_warnings(stats: FrameStats, replay: StationReplay,
                    tables: DialectTables) -> list[str]:
    out = []
    if stats.bad_crc:
        ids = ", ".join(f"{i} ({tables.names.get(i, '?')}) x{n}"
                        for i, n in stats.bad_crc.most_common(5))
        out.append(f"{sum(stats.bad_crc.values())} frames failed the CRC check "
                   f"({stats.bad_crc_bytes} bytes; message ids {ids}): broken or of another "
                   "dialect, skipped")
    if stats.unknown:
        ids = ", ".join(str(i) for i, _ in sorted(stats.unknown.items()))
        out.append(f"{sum(stats.unknown.values())} frames of message ids the {tables.name} "
                   f"dialect does not know (ids {ids}): not decoded")
    sysid = replay.main_sysid(stats.by_sysid)
    lost = sum(n for (s, _), n in stats.lost.items() if s == sysid)
    got = sum(n for (s, _), n in stats.received.items() if s == sysid)
    if lost:
        out.append(f"link loss {100.0 * lost / (lost + got):.2f} % ({lost} frames missing "
                   "by their sequence numbers)")
    return out
