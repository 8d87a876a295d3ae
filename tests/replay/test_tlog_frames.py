"""The compiled tlog walk (replay.formats.tlog_frames) against the Python walk it replaced and
against pymavlink's own parse of each frame; the reader's frame counters against counting
one frame at a time."""

from __future__ import annotations

import re
import struct
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flightdata.mavlink.dialect import dialect_module, mavlink
from flightdata.mavlink.framing import BAD_CRC, BAD_FLAGS, MESSAGE, UNKNOWN
from replay.formats.mavlink_replay import StationReplay
from replay.formats.options import ReadOptions
from replay.formats.tlog import _feed, dialect_tables, split_records, tlog_dialect
from replay.formats.tlog_frames import COMPID, MSG_ID, SEQ, SYSID, VERSION
from tests.helpers import flight_files

TLOGS = flight_files("tlog/*.tlog")

# --- the walk as it was, in Python (the reference for the compiled one) ------------------
_T_MIN_US, _T_MAX_US = 946_684_800 * 10**6, 4_102_444_800 * 10**6
_RECORD_START = re.compile(rb"\x00[\x03-\x0e][\x00-\xff]{6}[\xfd\xfe]", re.DOTALL)


def _walk(buf: bytes) -> tuple[list[int], list[bytes], list[tuple[int, int]], int]:
    """(stamps, frames, garbage runs, bytes cut off) as the Python split_records had them."""
    n = len(buf)
    stamps, frames, garbage = [], [], []
    pos = 0
    while pos + 10 <= n:
        ts = struct.unpack_from(">Q", buf, pos)[0]
        marker = buf[pos + 8]
        if marker in (0xFE, 0xFD) and _T_MIN_US <= ts <= _T_MAX_US:
            if marker == 0xFE:
                end = pos + 16 + buf[pos + 9]
            elif pos + 11 <= n:
                end = pos + 20 + buf[pos + 9] + (13 if buf[pos + 10] & 1 else 0)
            else:
                end = n + 1
            if end > n:
                return stamps, frames, garbage, n - pos
            stamps.append(ts)
            frames.append(buf[pos + 8:end])
            pos = end
            continue
        found = _RECORD_START.search(buf, pos + 1)
        nxt = found.start() if found else n
        garbage.append((pos, nxt - pos))
        pos = nxt
    return stamps, frames, garbage, n - pos if pos < n else 0


def _assert_walks_alike(buf: bytes) -> None:
    records = split_records(buf)
    stamps, frames, garbage, truncated = _walk(buf)
    assert records.stamps_us == stamps
    assert records.frames == frames
    assert records.garbage == garbage
    assert records.truncated_bytes == truncated


def _damaged(buf: bytes, seed: int) -> list[bytes]:
    """Byte flips, junk between records (some of it looking like a record start), cuts."""
    rng = np.random.default_rng(seed)
    flipped = np.frombuffer(buf, np.uint8).copy()
    at = rng.integers(0, flipped.size, flipped.size // 500)
    flipped[at] = rng.integers(0, 256, at.size)
    junk = bytearray(buf)
    for pos in sorted(rng.integers(0, len(buf), 60).tolist(), reverse=True):
        piece = rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
        junk[pos:pos] = piece + (b"\x00\x05" + bytes(6) + b"\xfe" if pos % 2 else b"")
    return [flipped.tobytes(), bytes(junk), buf[:len(buf) // 3], buf[:len(buf) // 3 - 7]]


T0 = (1_700_000_000 * 10**6).to_bytes(8, "big")
EDGES = [
    b"", b"\x00" * 9, T0 + b"\xfd", T0 + b"\xfd\x05", T0 + b"\xfe\x00" + bytes(6),
    (946_684_800 * 10**6).to_bytes(8, "big") + b"\xfe\x00" + bytes(6),  # 2000-01-01: a record
    (946_684_800 * 10**6 - 1).to_bytes(8, "big") + b"\xfe\x00" + bytes(6),
    (4_102_444_800 * 10**6).to_bytes(8, "big") + b"\xfe\x00" + bytes(6),  # 2100: still one
    (4_102_444_800 * 10**6 + 1).to_bytes(8, "big") + b"\xfe\x00" + bytes(6),
    b"\x00\x03\x00\x03\x00\x03\x00\x03\xfe\xfe" * 300,  # plausible starts that are none
    (b"\x00\x05" + bytes(6) + b"\xfe") * 200 + T0 + b"\xfd\x00\x01" + bytes(20),
    T0 + b"\xfd\x02\x01" + bytes(30) + b"junk" + T0 + b"\xfe\x01" + bytes(7),
]


@pytest.mark.parametrize("buf", EDGES, ids=range(len(EDGES)))
def test_the_walk_splits_edge_cases_as_the_python_walk(buf):
    _assert_walks_alike(buf)


def test_random_bytes_split_as_the_python_walk():
    rng = np.random.default_rng(3)
    for size in (10, 100, 1000, 20_000):
        for _ in range(20):
            raw = rng.integers(0, 256, size, dtype=np.uint8)
            raw[rng.integers(0, size, size // 10)] = 0  # more plausible starts
            _assert_walks_alike(raw.tobytes())


@pytest.mark.parametrize("path", TLOGS)
def test_the_shared_tlogs_and_damaged_copies_split_as_the_python_walk(path: Path):
    buf = path.read_bytes()
    _assert_walks_alike(buf)
    for damaged in _damaged(buf, len(buf)):
        _assert_walks_alike(damaged)
    head = buf[:1500]
    for cut in range(len(head) + 1):  # every cut of the first records
        _assert_walks_alike(head[:cut])


# --- the verdicts against pymavlink ------------------------------------------------------
def _pymavlink_kind(parser: mavlink.MAVLink, frame: bytes) -> tuple[int, object]:
    msgs = parser.parse_buffer(frame)
    assert msgs is not None and len(msgs) == 1 and not parser.buf[parser.buf_index:]
    msg = msgs[0]
    if msg.get_type() == "BAD_DATA":
        if "CRC" in msg.reason:
            return BAD_CRC, msg
        assert "incompat_flags" in msg.reason, msg.reason
        return BAD_FLAGS, msg
    if msg.get_type().startswith("UNKNOWN_"):
        return UNKNOWN, msg
    return MESSAGE, msg


def _crc_right(module: Any, frame: bytes, msg_id: int) -> bool:
    cls = module.mavlink_map.get(msg_id)
    if cls is None:
        return False
    signature = 13 if frame[0] == 0xFD and frame[2] & 1 else 0
    end = len(frame) - 2 - signature
    crc = mavlink.x25crc(frame[1:end] + bytes((cls.crc_extra,))).crc
    return crc == frame[end] | (frame[end + 1] << 8)


@pytest.mark.parametrize("path", TLOGS)
def test_each_frames_verdict_is_pymavlinks(path: Path):
    """Every record's frame, parsed alone by pymavlink (robust parsing, the tlog's dialect):
    the same id and header, and the same verdict (a message, a bad CRC, bad flags, an id the
    dialect lacks); on the shared tlogs and a copy with flipped bytes."""
    for buf in (path.read_bytes(), _damaged(path.read_bytes(), 1)[0]):
        records = split_records(buf)
        dialect = tlog_dialect(records)
        module = dialect_module(dialect)
        kind, crc_ok = records.verdicts(dialect)
        parser = module.MAVLink(None)
        parser.robust_parsing = True
        seen: Counter[int] = Counter()
        for i, frame in enumerate(records.frames):
            want, msg = _pymavlink_kind(parser, frame)
            assert kind[i] == want, (i, frame.hex(), msg)
            seen[want] += 1
            row = records.rows[i]
            assert row[VERSION] == (2 if frame[0] == 0xFD else 1)
            if want in (MESSAGE, UNKNOWN):
                header = msg.get_header() if want == MESSAGE else None
                if header is not None:
                    assert (row[MSG_ID], row[SYSID], row[COMPID], row[SEQ]) == (
                        header.msgId, header.srcSystem, header.srcComponent, header.seq)
            assert crc_ok[i] == _crc_right(module, frame, int(row[MSG_ID]))
        assert seen[MESSAGE] > 0.9 * len(records)


# --- the counters against counting frame by frame ---------------------------------------
def _counted_one_by_one(records, tables) -> dict[str, object]:
    """The reader's frame statistics as the per-frame loop kept them (pymavlink's verdict
    for a frame the station decodes, the CRC alone for the others)."""
    module = dialect_module(tables.name)
    parser = module.MAVLink(None)
    parser.robust_parsing = True
    out: dict[str, Counter] = {k: Counter() for k in
                               ("by_sysid", "versions", "bad_crc", "unknown", "lost",
                                "received")}
    bad_bytes = 0
    last: dict[tuple[int, int], int] = {}
    for frame in records.frames:
        v2 = frame[0] == 0xFD
        seq, sysid, compid = (frame[4], frame[5], frame[6]) if v2 else frame[2:5]
        msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16) if v2 else frame[5]
        if msg_id in tables.ingested:
            bad = _pymavlink_kind(parser, frame)[0] != MESSAGE
        elif msg_id in tables.crc_extra:
            bad = not _crc_right(module, frame, msg_id)
        else:
            out["unknown"][msg_id] += 1
            bad = False
        if bad:
            out["bad_crc"][msg_id] += 1
            bad_bytes += len(frame)
            continue
        out["by_sysid"][sysid] += 1
        out["versions"][2 if v2 else 1] += 1
        key = (sysid, compid)
        if key in last and 0 < (seq - last[key] - 1) & 0xFF < 128:
            out["lost"][key] += (seq - last[key] - 1) & 0xFF
        last[key] = seq
        out["received"][key] += 1
    return {**{k: list(v.items()) for k, v in out.items()}, "bad_crc_bytes": bad_bytes}


@pytest.mark.parametrize("path", TLOGS)
def test_the_frame_counters_are_those_of_counting_one_by_one(path: Path):
    """Counts per id, system and version, bad CRCs and link loss, in the order counting one
    frame at a time gives them (the warnings list the most common bad ids by it)."""
    for buf in (path.read_bytes(), *_damaged(path.read_bytes(), 2)[:2]):
        records = split_records(buf)
        tables = dialect_tables(tlog_dialect(records))
        replay = StationReplay(ReadOptions(), datagrams=True)
        replay.decoder.use_dialect(tables.name)
        stats = _feed(records, replay, tables)
        got = {k: list(getattr(stats, k).items()) for k in
               ("by_sysid", "versions", "bad_crc", "unknown", "lost", "received")}
        got["bad_crc_bytes"] = stats.bad_crc_bytes
        want = _counted_one_by_one(records, tables)
        for key in ("lost", "received"):  # summed per system: their order says nothing
            got[key], want[key] = dict(got[key]), dict(want[key])
        assert got == want
