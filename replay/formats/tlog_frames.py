"""A tlog's records at compiled speed: one numba call over the whole file, then one over its
frames for the verdicts.

A tlog record is an 8-byte big-endian time stamp (us since 1970) and one MAVLink 1 or 2 frame
whose length its header gives. :func:`split_tlog` walks the records and returns one row per
record (the stamp, where the frame is, its header), the runs of bytes that make no record
and the length of a last record cut short, with the rules the Python walk had (kept word for
word in ``tests/replay/test_tlog_frames.py``):

- a record starts with a stamp within 2000-2100 (:data:`T_MIN_US`, :data:`T_MAX_US`) and a
  frame marker (0xFE: MAVLink 1, 0xFD: MAVLink 2);
- anything else is garbage up to the next *plausible* record start: a zero byte, a byte in
  3..14 (the second byte of a stamp in 2000-2100), six bytes, a marker; the next record is
  searched from the byte after the garbage's first, so that a real record is never skipped;
- a record whose frame runs past the end (or a MAVLink 2 record with no flags byte) ends the
  walk: its bytes are the cut-off tail.

:func:`check_frames` then gives each frame the verdict :class:`~flightdata.mavlink.framing.
FrameReader` (and pymavlink) would give it alone, with one dialect's CRC extras
(:func:`flightdata.mavlink.framing.crc_extra_table`): a message (known id, CRC right),
an unknown id, a bad CRC, bad incompatibility flags; and apart from the kind, whether the CRC
is right (a known id), which is what the undecoded frames are counted by.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flightdata.mavlink.framing import (
    BAD_CRC,
    BAD_FLAGS,
    IFLAG_SIGNED,
    MARKER_V1,
    MARKER_V2,
    MESSAGE,
    SIGNATURE_LEN,
    UNKNOWN,
    x25_crc,
)

T_MIN_US = 946_684_800 * 10**6  # 2000-01-01
T_MAX_US = 4_102_444_800 * 10**6  # 2100-01-01
#: the second byte of any stamp in 2000-2100 is in this range (the first is zero)
STAMP_BYTE1_MIN, STAMP_BYTE1_MAX = 0x03, 0x0E
STAMP_LEN = 8
#: the shortest record: a stamp and a MAVLink 1 frame with no payload
MIN_RECORD = STAMP_LEN + 8

# --- the columns of a record's row ------------------------------------------------------
STAMP, START, LENGTH, MSG_ID, SYSID, COMPID, SEQ, VERSION = range(8)
N_COLUMNS = 8


@njit(cache=True, nogil=True)
def _next_start(buf: np.ndarray, pos: int) -> int:
    """The first plausible record start at or after ``pos`` (``buf.size`` when none): what
    the regular expression ``\\x00[\\x03-\\x0e].{6}[\\xfd\\xfe]`` finds."""
    n = buf.size
    for j in range(pos, n - STAMP_LEN):
        if buf[j] == 0 and STAMP_BYTE1_MIN <= buf[j + 1] <= STAMP_BYTE1_MAX:
            m = buf[j + STAMP_LEN]
            if m in (MARKER_V1, MARKER_V2):
                return j
    return n


@njit(cache=True, nogil=True)
def split_tlog(buf: np.ndarray, pos: int, rows: np.ndarray, garbage: np.ndarray
               ) -> tuple[int, int, int, int]:
    """Walk the records of a whole tlog ``buf`` (uint8) from byte ``pos`` (a record's start
    or garbage's) into ``rows`` (int64, N_COLUMNS wide, room for ``(buf.size - pos) //
    MIN_RECORD + 1`` rows) and the garbage runs into ``garbage`` (int64, 2 wide: offset,
    bytes). Returns (records, garbage runs, where the walk stopped, bytes of a last record
    cut short); the walk stops early, with -1 for the last, when ``garbage`` is full (runs
    may follow each other: a plausible start need not be a record, so their number has no
    useful bound; the caller goes on from where it stopped)."""
    n = buf.size
    k = 0
    g = 0
    while pos + STAMP_LEN + 2 <= n:
        marker = buf[pos + STAMP_LEN]
        plausible = marker in (MARKER_V1, MARKER_V2) and buf[pos] == 0
        ts = np.int64(0)
        if plausible:  # the top byte is zero: the stamp fits an int64
            for i in range(1, STAMP_LEN):
                ts = (ts << 8) | np.int64(buf[pos + i])
            plausible = T_MIN_US <= ts <= T_MAX_US
        if plausible:
            at = pos + STAMP_LEN
            if marker == MARKER_V1:
                end = at + 8 + buf[at + 1]  # 6 header bytes, payload, 2 CRC
            elif pos + 11 <= n:
                signature = SIGNATURE_LEN if buf[at + 2] & IFLAG_SIGNED else 0
                end = at + 12 + buf[at + 1] + signature
            else:
                end = n + 1
            if end > n:
                return k, g, pos, n - pos
            row = rows[k]
            row[STAMP] = ts
            row[START] = at
            row[LENGTH] = end - at
            if marker == MARKER_V1:
                row[SEQ] = buf[at + 2]
                row[SYSID] = buf[at + 3]
                row[COMPID] = buf[at + 4]
                row[MSG_ID] = buf[at + 5]
                row[VERSION] = 1
            else:
                row[SEQ] = buf[at + 4]
                row[SYSID] = buf[at + 5]
                row[COMPID] = buf[at + 6]
                row[MSG_ID] = (buf[at + 7] | (np.int64(buf[at + 8]) << 8)
                               | (np.int64(buf[at + 9]) << 16))
                row[VERSION] = 2
            k += 1
            pos = end
            continue
        if g == garbage.shape[0]:
            return k, g, pos, -1
        nxt = _next_start(buf, pos + 1)
        garbage[g, 0] = pos
        garbage[g, 1] = nxt - pos
        g += 1
        pos = nxt
    return k, g, pos, n - pos


@njit(cache=True, nogil=True)
def check_frames(buf: np.ndarray, rows: np.ndarray, crc_extra: np.ndarray, kind: np.ndarray,
                 crc_ok: np.ndarray) -> None:
    """Each record's frame (``rows`` from :func:`split_tlog`) checked with the CRC extras
    ``crc_extra`` (int16, -1: an id the dialect lacks): ``kind`` (int8) the frame's verdict
    as :func:`flightdata.mavlink.framing.split_frames` gives it, ``crc_ok`` (bool) a known id
    whose CRC is right, whatever its flags."""
    for r in range(rows.shape[0]):
        start = rows[r, START]
        length = rows[r, LENGTH]
        msg_id = rows[r, MSG_ID]
        incompat = buf[start + 2] if rows[r, VERSION] == 2 else 0
        signature = SIGNATURE_LEN if incompat & IFLAG_SIGNED else 0
        crc_at = start + length - 2 - signature
        extra = crc_extra[msg_id] if msg_id < crc_extra.size else -1
        ok = False
        if extra >= 0:
            crc = buf[crc_at] | (np.int64(buf[crc_at + 1]) << 8)
            ok = x25_crc(buf, start + 1, crc_at, extra) == crc
        crc_ok[r] = ok
        if incompat & ~IFLAG_SIGNED:
            kind[r] = BAD_FLAGS
        elif extra < 0:
            kind[r] = UNKNOWN
        elif ok:
            kind[r] = MESSAGE
        else:
            kind[r] = BAD_CRC


def index_tlog(data: bytes) -> tuple[np.ndarray, np.ndarray, int]:
    """(rows: one per record, garbage: (offset, bytes) per run, bytes cut off at the end)
    of a whole tlog, in one compiled call."""
    buf = np.frombuffer(data, dtype=np.uint8)
    rows = np.empty((buf.size // MIN_RECORD + 1, N_COLUMNS), dtype=np.int64)
    runs = []
    room = 64  # a clean log has a few runs; a damaged one gets more room each time
    k = pos = 0
    while True:
        garbage = np.empty((room, 2), dtype=np.int64)
        found, g, pos, truncated = split_tlog(buf, pos, rows[k:], garbage)
        k += found
        runs.append(garbage[:g])
        if truncated >= 0:
            break
        room *= 4
    return rows[:k].copy(), np.concatenate(runs), int(truncated)


def verdicts(data: bytes, rows: np.ndarray, crc_extra: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """(kind, crc_ok) of each record's frame (see :func:`check_frames`)."""
    kind = np.empty(rows.shape[0], dtype=np.int8)
    crc_ok = np.empty(rows.shape[0], dtype=np.bool_)
    check_frames(np.frombuffer(data, dtype=np.uint8), rows, crc_extra, kind, crc_ok)
    return kind, crc_ok
