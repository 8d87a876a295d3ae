"""MAVLink telemetry logs (``.tlog``: QGroundControl, MAVProxy) into a Flight.

A tlog is a run of records, each an 8-byte big-endian time stamp (microseconds since 1970,
when the ground station received it) and one MAVLink 1 or 2 frame. :func:`split_records`
walks them: a frame's length comes from its header, so no parser runs over the time stamps;
bytes that make no record (a time stamp outside 2000-2100 or no frame marker after it) are
skipped to the next plausible record (found by a regular expression, at C speed) and counted;
a final record cut short is reported.

Decoding is the live ground station's (:mod:`replay.formats.mavlink_replay`): each frame of a
message
the flight schema or the flight's facts need (the decoders' messages, HEARTBEAT, STATUSTEXT,
PARAM_VALUE, AUTOPILOT_VERSION) goes through ``GroundStation.ingest`` at its record's time.
The other frames are not decoded (that is what makes this faster than pymavlink's own tlog
reader): they are counted, their CRC checked (fastcrc) so that a frame broken on the radio
link is counted as bad, not as a message, and their sequence numbers give the link loss.

The dialect is the vehicle's (:func:`tlog_dialect`): ``ardupilotmega`` when a HEARTBEAT in
the file says ArduPilot, ``common`` (with PX4's extra messages) otherwise.
"""

from __future__ import annotations

import functools
import re
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightdata.decoder import VEHICLE_WORDS
from flightdata.flight import Flight
from flightdata.mavlink.dialect import DIALECT, dialect_for, dialect_module, mavlink
from flightdata.telemetry import DECODERS
from replay.formats.detect import LogError
from replay.formats.mavlink_replay import HOOKED, StationReplay
from replay.formats.options import ReadOptions

try:  # what pymavlink's own CRC uses when present (C speed)
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover - fastcrc comes with pymavlink
    _mcrf4xx = None

T_MIN_US = 946_684_800 * 10**6  # 2000-01-01
T_MAX_US = 4_102_444_800 * 10**6  # 2100-01-01
MARKER_V1, MARKER_V2 = 0xFE, 0xFD
_MARKERS = frozenset((MARKER_V1, MARKER_V2))
SIGNATURE_LEN = 13
# A record start: a time stamp whose top bytes put it in 2000-2100, then a frame marker.
_RECORD_START = re.compile(rb"\x00[\x03-\x0e][\x00-\xff]{6}[\xfd\xfe]", re.DOTALL)
_STAMP = struct.Struct(">Q")

HEARTBEAT_ID = 0
_AUTOPILOT_BYTE = 5  # HEARTBEAT's payload on the wire: custom_mode (4 bytes), type, autopilot


@dataclass(frozen=True)
class DialectTables:
    """What the reader looks up per message id, for one dialect."""

    name: str
    ingested: frozenset[int]  # the ids decoded through the ground station
    crc_extra: dict[int, bytes]  # every id the dialect knows
    names: dict[int, str]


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
_CRC_EXTRA = dialect_tables().crc_extra


@dataclass
class TlogRecords:
    """The records of one tlog: stamps (us since 1970) and frames, and what was not one."""

    size_bytes: int
    stamps_us: list[int] = field(default_factory=list)
    frames: list[bytes] = field(default_factory=list)
    garbage: list[tuple[int, int]] = field(default_factory=list)  # (offset, bytes)
    truncated_bytes: int = 0  # a last record cut short

    @property
    def garbage_bytes(self) -> int:
        return sum(n for _, n in self.garbage)


def split_records(buf: bytes) -> TlogRecords:
    """Walk the records of a whole tlog held in ``buf``."""
    n = len(buf)
    out = TlogRecords(n)
    stamps, frames = out.stamps_us, out.frames
    unpack = _STAMP.unpack_from
    pos = 0
    while pos + 10 <= n:
        ts = unpack(buf, pos)[0]
        marker = buf[pos + 8]
        if marker in _MARKERS and T_MIN_US <= ts <= T_MAX_US:
            if marker == MARKER_V1:
                end = pos + 16 + buf[pos + 9]  # stamp, 6 header bytes, payload, 2 CRC
            elif pos + 11 <= n:
                end = pos + 20 + buf[pos + 9] + (SIGNATURE_LEN if buf[pos + 10] & 1 else 0)
            else:
                end = n + 1
            if end > n:
                out.truncated_bytes = n - pos
                return out
            stamps.append(ts)
            frames.append(buf[pos + 8:end])
            pos = end
            continue
        found = _RECORD_START.search(buf, pos + 1)
        nxt = found.start() if found else n
        out.garbage.append((pos, nxt - pos))
        pos = nxt
    if pos < n:
        out.truncated_bytes = n - pos
    return out


def frame_header(frame: bytes) -> tuple[int, int, int, int] | None:
    """(seq, sysid, compid, msg id) of a MAVLink 1 or 2 frame; None when too short."""
    if frame[0] == MARKER_V1:
        return frame[2], frame[3], frame[4], frame[5]
    if len(frame) < 12:
        return None
    return frame[4], frame[5], frame[6], frame[7] | (frame[8] << 8) | (frame[9] << 16)


def tlog_dialect(records: TlogRecords) -> str:
    """The dialect to read the tlog with: ``ardupilotmega`` when a HEARTBEAT (with a good CRC)
    says ``MAV_AUTOPILOT_ARDUPILOTMEGA``, else ``common``
    (:func:`flightdata.mavlink.dialect.dialect_for`)."""
    for frame in records.frames:
        header = frame_header(frame)
        if header is None or header[3] != HEARTBEAT_ID or not crc_ok(frame, HEARTBEAT_ID):
            continue
        start = 6 if frame[0] == MARKER_V1 else 10
        payload = frame[start:start + frame[1]]  # MAVLink 2 may cut trailing zero bytes
        autopilot = payload[_AUTOPILOT_BYTE] if len(payload) > _AUTOPILOT_BYTE else 0
        if dialect_for(autopilot) != DIALECT:
            return dialect_for(autopilot)
    return DIALECT


def crc_ok(frame: bytes, msg_id: int, crc_extra: dict[int, bytes] | None = None) -> bool:
    """The frame's CRC (with its message's CRC extra, of ``crc_extra``: common's by default)
    is right."""
    extra = (_CRC_EXTRA if crc_extra is None else crc_extra)[msg_id]
    sig = SIGNATURE_LEN if frame[0] == MARKER_V2 and frame[2] & 1 else 0
    end = len(frame) - 2 - sig
    if _mcrf4xx is not None:
        crc = _mcrf4xx(extra, _mcrf4xx(frame[1:end], 0xFFFF))
    else:  # pragma: no cover
        x = mavlink.x25crc(frame[1:end])
        x.accumulate(extra)
        crc = x.crc
    return crc == frame[end] | (frame[end + 1] << 8)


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
    if not records.frames:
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
        raise LogError(f"{path}: not a usable tlog: {len(records.frames)} records, none with "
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
                  record_times=np.asarray(records.stamps_us, dtype=np.float64) * 1e-6)


def _feed(records: TlogRecords, replay: StationReplay, tables: DialectTables) -> FrameStats:
    """Each frame to the station (decoded messages) or to the counters (the others)."""
    stats = FrameStats()
    ingest = replay.ingest
    counters = replay.decoder.health.counters
    ingested, known = tables.ingested, tables.crc_extra
    by_sysid, versions = stats.by_sysid, stats.versions
    last_seq: dict[tuple[int, int], int] = {}
    for ts, frame in zip(records.stamps_us, records.frames, strict=True):
        if frame[0] == MARKER_V1:
            seq, sysid, compid, msg_id = frame[2], frame[3], frame[4], frame[5]
            version = 1
        else:
            if len(frame) < 12:
                counters.length_errors += 1
                continue
            seq, sysid, compid = frame[4], frame[5], frame[6]
            msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
            version = 2
        if msg_id in ingested:
            before = counters.bad_frames
            ingest(frame, ts * 1000)
            if counters.bad_frames != before:
                stats.bad_crc[msg_id] += 1
                stats.bad_crc_bytes += len(frame)
                continue
        elif msg_id in known:
            if not crc_ok(frame, msg_id, known):
                stats.bad_crc[msg_id] += 1
                stats.bad_crc_bytes += len(frame)
                continue
        else:
            stats.unknown[msg_id] += 1
        by_sysid[sysid] += 1
        versions[version] += 1
        key = (sysid, compid)
        last = last_seq.get(key)
        if last is not None:
            gap = (seq - last - 1) & 0xFF
            if 0 < gap < 128:  # a larger gap is a reorder or a restart, not loss
                stats.lost[key] += gap
        last_seq[key] = seq
        stats.received[key] += 1
    return stats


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
