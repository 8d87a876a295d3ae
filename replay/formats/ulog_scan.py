"""A second look at a ULog that pyulog found corrupt: what exactly was skipped.

pyulog skips what it cannot parse (bytes that make no message, data records of a size their
format does not have, ids nothing subscribed to) and only sets ``file_corruption``. This scan
walks the message headers (3 bytes: uint16 size, uint8 type) of the whole file and counts the
data records per message id, the byte ranges that make no message (it resynchronises at the
next position where two valid headers follow each other; zero-filled ranges, as a log file
pre-allocated but never written, are skipped at C speed) and an incomplete last message.
Comparing its counts with pyulog's tells how many records of each topic pyulog dropped.
It runs on the files pyulog flags and those :func:`walks_to_end` finds damaged or cut short
(pyulog stops silently at a cut), and takes about 10 ms per MB.
"""

from __future__ import annotations

import re
import struct
from collections import Counter
from dataclasses import dataclass, field

HEADER_SIZE = 16  # "ULog" magic, version, start time stamp
_TYPES = frozenset(b"FIMPQRSOLCBDA")
_DATA, _ADD = ord("D"), ord("A")
_NONZERO = re.compile(rb"[^\x00]")
_HEADER = struct.Struct("<HB")
_U16 = struct.Struct("<H")
_ADD_HEAD = struct.Struct("<BH")


@dataclass
class ScanResult:
    """What the header walk found."""

    size_bytes: int = 0
    #: msg_id -> (topic name, multi_id), from the subscriptions ("A" records)
    subscriptions: dict[int, tuple[str, int]] = field(default_factory=dict)
    data_records: Counter[int] = field(default_factory=Counter)  # msg_id -> records
    unknown_ids: Counter[int] = field(default_factory=Counter)  # data of ids never subscribed
    skipped: list[tuple[int, int]] = field(default_factory=list)  # (offset, bytes)
    truncated_bytes: int = 0  # an incomplete last message

    @property
    def skipped_bytes(self) -> int:
        return sum(n for _, n in self.skipped)

    def records_of(self) -> Counter[tuple[str, int]]:
        """(topic, multi_id) -> data records in the file."""
        out: Counter[tuple[str, int]] = Counter()
        for msg_id, n in self.data_records.items():
            key = self.subscriptions.get(msg_id)
            if key is not None:
                out[key] += n
        return out


def walks_to_end(buf: bytes) -> bool:
    """The message headers chain from the file header exactly to the last byte: no damage,
    no message cut off (the check run on every file: about 4 ms per MB)."""
    n = len(buf)
    pos = HEADER_SIZE
    types = _TYPES
    while pos + 3 <= n:
        size = buf[pos] | (buf[pos + 1] << 8)
        if size == 0 or buf[pos + 2] not in types:
            return False
        pos += 3 + size
    return pos == n


def _valid(buf: bytes, pos: int, n: int) -> bool:
    if pos + 3 > n:
        return False
    size, kind = _HEADER.unpack_from(buf, pos)
    return kind in _TYPES and size > 0 and pos + 3 + size <= n


def _resync(buf: bytes, pos: int, n: int) -> int:
    """The next position after ``pos`` where two valid headers follow (or ``n``)."""
    p = pos + 1
    while p + 3 <= n:
        if buf[p] == 0 and buf[p + 1] == 0:
            m = _NONZERO.search(buf, p)
            if m is None:
                return n
            p = max(pos + 1, m.start() - 1)  # a size's low byte may be the first non-zero
        if _valid(buf, p, n):
            nxt = p + 3 + _HEADER.unpack_from(buf, p)[0]
            if nxt == n or _valid(buf, nxt, n):
                return p
        p += 1
    return n


def scan(buf: bytes) -> ScanResult:
    """Walk the messages of a whole ULog file held in ``buf``."""
    n = len(buf)
    res = ScanResult(size_bytes=n)
    subs = res.subscriptions
    data = res.data_records
    pos = HEADER_SIZE
    while pos + 3 <= n:
        size, kind = _HEADER.unpack_from(buf, pos)
        end = pos + 3 + size
        if kind not in _TYPES or size == 0:
            nxt = _resync(buf, pos, n)
            res.skipped.append((pos, nxt - pos))
            pos = nxt
            continue
        if end > n:
            res.truncated_bytes = n - pos
            break
        if kind == _DATA and size >= 2:
            msg_id = _U16.unpack_from(buf, pos + 3)[0]
            if msg_id in subs:
                data[msg_id] += 1
            else:
                res.unknown_ids[msg_id] += 1
        elif kind == _ADD and size >= 3:
            multi, msg_id = _ADD_HEAD.unpack_from(buf, pos + 3)
            name = buf[pos + 6:end].decode("utf-8", "replace")
            subs[msg_id] = (name, multi)
        pos = end
    else:
        if pos < n:
            res.truncated_bytes = n - pos
    return res


def without_damage(buf: bytes, res: ScanResult) -> bytes:
    """The file with the byte ranges that make no message and an incomplete last message
    cut out: what pyulog can get through when the damage makes it loop. (Offsets of
    appended data, if the log has any, then point elsewhere: pyulog copes, reading less.)"""
    parts = []
    pos = 0
    for offset, size in res.skipped:
        parts.append(buf[pos:offset])
        pos = offset + size
    parts.append(buf[pos:len(buf) - res.truncated_bytes])
    return b"".join(parts)
