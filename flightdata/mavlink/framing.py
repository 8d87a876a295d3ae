"""MAVLink frames found in a chunk of bytes at compiled speed, with pymavlink's verdicts.

pymavlink's ``MAVLink.parse_buffer`` is the reference for what a byte stream holds, and it
is pure Python: about 11 us a message on this machine, most of it in walking the buffer a
frame at a time, the CRC and building the message object. :func:`split_frames` walks a whole
datagram or read chunk in one numba call: it finds each frame by its marker and length,
checks the CRC with the dialect's ``crc_extra`` and returns one row per item, as pymavlink
(robust parsing) would return one message per item:

- a frame whose CRC checks (:data:`MESSAGE`), to be decoded;
- a frame of an id the dialect lacks (:data:`UNKNOWN`: pymavlink's ``UNKNOWN_<id>``, whose
  CRC cannot be checked);
- a run of bytes that starts no frame (:data:`BAD_PREFIX`), a frame whose CRC fails
  (:data:`BAD_CRC`), a MAVLink 2 frame with incompatibility flags other than "signed"
  (:data:`BAD_FLAGS`): pymavlink's ``BAD_DATA``, with its reason.

What is left at the end, a frame not yet whole, is the caller's (a datagram's is dropped, a
stream's waits for the next read). pymavlink skips a bad frame whole (it does not search for
the next marker inside it) and a run of non-marker bytes as one item; so does the kernel, so
that both split any byte string at the same places (``tests/flightdata/test_framing.py``
checks it on the shared tlogs, aliv's recordings and fuzzed datagrams).

:class:`FrameReader` turns the rows into pymavlink's own message objects (the dialect's
classes, ``MAVLink_bad_data``, ``MAVLink_unknown``) without pymavlink's per-frame parse: the
payload is unpacked with the class's ``struct`` and the object filled in one step, with the
same fields, header, ``_msgbuf`` and ``_crc`` as ``parse_buffer`` gives. Signed frames are
checked with the parser's own signing state (``check_signature``) when a key is set, with
pymavlink's counters and rules, so ``require_signing`` works the same.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Sequence
from types import ModuleType
from typing import Any

import numpy as np
from numba import njit

from flightdata.mavlink.dialect import ARDUPILOT_DIALECT, mavlink, parser_dialect

# --- the kinds of item (column KIND) ----------------------------------------------------
MESSAGE = 0
UNKNOWN = 1
BAD_PREFIX = 2
BAD_CRC = 3
BAD_FLAGS = 4

# --- the columns of a row ---------------------------------------------------------------
START, LENGTH, KIND, MSG_ID, SYSID, COMPID, SEQ, INCOMPAT, COMPAT, CRC = range(10)
N_COLUMNS = 10

MARKER_V1 = 0xFE
MARKER_V2 = 0xFD
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
AUTOPILOT_ARDUPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA  # a HEARTBEAT's, for the kernels
#: rows of a FrameReader's table at first (a datagram holds a few frames; a read of a serial
#: port or a file's buffer, more: the table grows)
ROWS = 1024
#: crc_extra tables cover ids below this (every dialect's ids are: ardupilotmega's top is 52001)
ID_TABLE_SIZE = 1 << 16


@njit(cache=True, nogil=True)
def x25_crc(buf: np.ndarray, start: int, end: int, extra: int) -> int:
    """CRC-16/MCRF4XX of ``buf[start:end]`` then the byte ``extra`` (MAVLink's checksum)."""
    crc = 0xFFFF
    for i in range(start, end + 1):
        b = buf[i] if i < end else extra
        tmp = (b ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@njit(cache=True, nogil=True)
def split_frames(buf: np.ndarray, crc_extra: np.ndarray, out: np.ndarray) -> tuple[int, int]:
    """Split ``buf`` (bytes) into rows of ``out`` (int64, N_COLUMNS wide); ``crc_extra[id]``
    is the id's CRC extra, or -1 when the dialect lacks it. Returns (rows written, bytes
    consumed): the bytes after the consumed ones are the start of a frame not yet whole, or,
    when ``out`` is full, the rest to split next."""
    n = len(buf)
    i = 0
    k = 0
    rows = out.shape[0]
    while i < n and k < rows:
        b = buf[i]
        if b != MARKER_V1 and b != MARKER_V2:  # a run of bytes that starts no frame
            j = i + 1
            while j < n and buf[j] != MARKER_V1 and buf[j] != MARKER_V2:
                j += 1
            out[k, START] = i
            out[k, LENGTH] = j - i
            out[k, KIND] = BAD_PREFIX
            k += 1
            i = j
            continue
        if n - i < 3:
            break
        payload = buf[i + 1]
        if b == MARKER_V2:
            incompat = buf[i + 2]
            signature = SIGNATURE_LEN if incompat & IFLAG_SIGNED else 0
            total = payload + 12 + signature
        else:
            incompat = 0
            signature = 0
            total = payload + 8
        if n - i < total:
            break
        row = out[k]
        row[START] = i
        row[LENGTH] = total
        row[INCOMPAT] = incompat
        if b == MARKER_V2:
            row[COMPAT] = buf[i + 3]
            row[SEQ] = buf[i + 4]
            row[SYSID] = buf[i + 5]
            row[COMPID] = buf[i + 6]
            msg_id = buf[i + 7] | (np.int64(buf[i + 8]) << 8) | (np.int64(buf[i + 9]) << 16)
        else:
            row[COMPAT] = 0
            row[SEQ] = buf[i + 2]
            row[SYSID] = buf[i + 3]
            row[COMPID] = buf[i + 4]
            msg_id = np.int64(buf[i + 5])
        row[MSG_ID] = msg_id
        crc_at = i + total - 2 - signature
        row[CRC] = buf[crc_at] | (np.int64(buf[crc_at + 1]) << 8)
        if incompat & ~IFLAG_SIGNED:
            row[KIND] = BAD_FLAGS
        else:
            extra = crc_extra[msg_id] if msg_id < crc_extra.size else -1
            if extra < 0:
                row[KIND] = UNKNOWN
            elif x25_crc(buf, i + 1, crc_at, extra) == row[CRC]:
                row[KIND] = MESSAGE
            else:
                row[KIND] = BAD_CRC
        k += 1
        i += total
    return k, i


@njit(cache=True, nogil=True)
def split_chunks(buf: np.ndarray, ends: np.ndarray, crc_extra: np.ndarray, out: np.ndarray,
                 datagrams: bool, first: int, k: int, lo: int, row_ends: np.ndarray,
                 starts: np.ndarray, cut: np.ndarray) -> tuple[int, int, int]:
    """:func:`split_frames` of chunks laid end to end in ``buf`` (chunk c ends at
    ``ends[c]``), from chunk ``first``, row ``k`` and byte ``lo`` on, each chunk split as a
    call of its own would split it: a datagram's cut frame is dropped (``cut[c]``), a
    stream's rest starts the next chunk's split. ``row_ends[c]``: the rows up to chunk c's
    end; ``starts[c]``: the byte its split began at. Returns (the chunk reached, rows,
    byte): short of the end when ``out`` may not hold the next chunk's rows (at most one
    per byte), for the caller to grow it and go on."""
    c = first
    while c < ends.size:
        hi = ends[c]
        if out.shape[0] - k < hi - lo:
            break
        starts[c] = lo
        n, used = split_frames(buf[lo:hi], crc_extra, out[k:])
        for r in range(k, k + n):
            out[r, START] += lo
        k += n
        row_ends[c] = k
        cut[c] = datagrams and lo + used < hi
        lo = hi if datagrams else lo + used
        c += 1
    return c, k, lo


# --- the dialect's tables -------------------------------------------------------------
_TABLES: dict[str, np.ndarray] = {}


def crc_extra_table(module: ModuleType) -> np.ndarray:
    """int16[ID_TABLE_SIZE]: each id's CRC extra in dialect ``module``, -1 where unknown.
    Built once per dialect; PX4's extra messages are in the map by then."""
    table = _TABLES.get(module.__name__)
    if table is None or int((table >= 0).sum()) != len(module.mavlink_map):
        table = np.full(ID_TABLE_SIZE, -1, dtype=np.int16)
        for msg_id, cls in module.mavlink_map.items():
            table[msg_id] = cls.crc_extra
        _TABLES[module.__name__] = table
    return table


def _field_expressions(cls: type) -> list[str]:
    """Python expressions over ``t`` (the payload unpacked in wire order) giving each field
    of ``cls`` in its field order, exactly as pymavlink's ``decode`` passes them to the
    class: arrays as lists, strings without their trailing NULs."""
    orders, lengths = cls.orders, cls.lengths
    sample = cls.unpacker.unpack(bytes(cls.unpacker.size))
    arrays = sum(lengths) != len(lengths)
    out = []
    for i in range(len(orders)):
        order = orders[i]
        if not arrays:  # pymavlink's own shortcut: no array, the i-th field is t[order]
            tip, length = order, 1
        else:
            length = lengths[order]
            tip = sum(lengths[:order])
        if isinstance(sample[tip], bytes):
            out.append(f"t[{tip}].rstrip(b'\\x00')")
        elif length == 1:
            out.append(f"t[{tip}]")
        else:
            out.append(f"list(t[{tip}:{tip + length}])")
    return out


#: a char field as the generated classes' ``__init__`` keeps it: the bytes beside the text
_TEXT = ("'_{name}_raw': (s{i} := {value}), "
         "{name!r}: s{i}.split(b'\\x00', 1)[0].decode('ascii', errors='replace'), ")


def _constructor(cls: type) -> Callable[..., mavlink.MAVLink_message]:
    """``make(frame, start, end, header, crc)``: the message of class ``cls`` whose payload
    is ``frame[start:end]``, with every attribute pymavlink's ``decode`` and the class's
    ``__init__`` set. The function is generated (as pymavlink's own classes are) so that the
    object's attributes are one constant-key dict display: about three times faster than
    calling the class. It is checked against the class itself on two payloads; a class whose
    ``__init__`` does something else is called (the same objects, at pymavlink's cost)."""
    values = _field_expressions(cls)
    fields = "".join(
        _TEXT.format(name=name, value=value, i=i) if value.endswith(".rstrip(b'\\x00')")
        else f"{name!r}: {value}, "
        for i, (name, value) in enumerate(zip(cls.fieldnames, values, strict=True)))
    unpack = ("    if end - start >= SIZE:\n"  # a longer payload: extensions this dialect lacks
              "        t = unpack_from(frame, start)\n"
              "    else:\n"  # MAVLink 2 drops trailing zeros; a MAVLink 1 frame, extensions
              "        t = unpack_from(frame[start:end] + ZEROS)\n")
    decoded = ("'_header': header, '_payload': frame[6:end], '_msgbuf': frame, '_crc': crc, "
               "'_signed': False, '_link_id': None")
    source = (
        "def make(frame, start, end, header, crc):\n" + unpack +
        "    m = new(cls)\n"
        f"    m.__dict__ = {{{decoded}, '_fieldnames': FIELDNAMES, '_type': TYPE, "
        "'_instances': None, '_instance_field': INSTANCE_FIELD, "
        f"'_instance_offset': INSTANCE_OFFSET, {fields}}}\n"
        "    return m\n"
        "def called(frame, start, end, header, crc):\n" + unpack +
        f"    m = cls({', '.join(values)})\n"
        f"    m.__dict__.update({{{decoded}}})\n"
        "    return m\n")
    size = cls.unpacker.size
    scope = {"SIZE": size, "ZEROS": bytes(size), "unpack_from": cls.unpacker.unpack_from,
             "new": object.__new__, "cls": cls, "FIELDNAMES": cls.fieldnames,
             "TYPE": cls.msgname, "INSTANCE_FIELD": cls.instance_field,
             "INSTANCE_OFFSET": cls.instance_offset}
    exec(compile(source, f"<aliv decode {cls.msgname}>", "exec"), scope)  # noqa: S102
    make, called = scope["make"], scope["called"]
    for payload in (bytes(size), bytes((i * 37 + 11) % 256 for i in range(size))):
        frame = bytes(10) + payload + bytes(2)
        if vars(make(frame, 10, 10 + size, None, 0)) != vars(called(frame, 10, 10 + size,
                                                                    None, 0)):
            return called
    return make


class FrameBatch:
    """Chunks laid end to end (after a stream's rest) and their frames' rows: chunk c's are
    ``rows[row_ends[c - 1]:row_ends[c]]`` (:meth:`rows_of`), ``cut[c]`` when it ended in a
    frame cut short (a datagram's, dropped)."""

    def __init__(self, rest: bytes, chunks: Sequence[bytes]) -> None:
        n = len(chunks)
        self.data = rest + b"".join(chunks)
        self.buf = np.frombuffer(self.data, dtype=np.uint8)
        sizes = np.fromiter((len(c) for c in chunks), np.int64, n)
        self.ends = np.cumsum(sizes) + len(rest)
        self.row_ends = np.zeros(n, dtype=np.int64)
        self.starts = np.zeros(n, dtype=np.int64)  # where each chunk's split begins
        self.cut = np.zeros(n, dtype=np.bool_)
        self.rows = np.zeros((0, N_COLUMNS), dtype=np.int64)  # a view of the reader's table
        self.lo = 0  # the bytes after this are a stream's rest

    def rows_of(self, c: int) -> np.ndarray:
        return self.rows[(int(self.row_ends[c - 1]) if c else 0):int(self.row_ends[c])]


@njit(cache=True, nogil=True)
def _ardupilot_heartbeat(buf: np.ndarray, rows: np.ndarray, n: int) -> bool:
    """Whether a HEARTBEAT (id 0) among the ``n`` message rows says ArduPilot (its autopilot
    byte, the payload's sixth; a MAVLink 2 payload cut before it has it zero)."""
    for r in range(n):
        if rows[r, KIND] != MESSAGE or rows[r, MSG_ID] != 0:
            continue
        start = rows[r, START]
        v2 = buf[start] == MARKER_V2
        if buf[start + 1] > 5 and buf[start + (10 if v2 else 6) + 5] == AUTOPILOT_ARDUPILOT:
            return True
    return False


class FrameReader:
    """Chunks of bytes into the messages ``parser.parse_buffer`` would give (see the module
    docstring). ``parser`` is the link's pymavlink parser: its dialect (its class, which
    :func:`flightdata.mavlink.dialect.use_dialect` switches) and its signing state are used;
    its own buffer is not.

    ``datagrams``: each chunk holds whole frames; a frame cut short at its end is dropped and
    counted in :attr:`truncated` (as :func:`~flightdata.mavlink.dialect.drop_partial_frame`
    does for pymavlink). Otherwise the bytes wait for the next chunk."""

    def __init__(self, parser: mavlink.MAVLink, datagrams: bool = True) -> None:
        self.parser = parser
        self.datagrams = datagrams
        self.truncated = 0
        self._rest = b""
        self._rows = np.empty((ROWS, N_COLUMNS), dtype=np.int64)  # grows for a big read
        self._module: Any = None
        self._dialect_class: type | None = None
        self._table = np.zeros(0, dtype=np.int16)
        self._constructors: dict[int, Callable[..., mavlink.MAVLink_message]] = {}

    @property
    def pending_bytes(self) -> int:
        """Bytes of a frame not yet whole (a stream's; a datagram's are dropped)."""
        return len(self._rest)

    def _dialect(self) -> None:
        module = sys.modules[type(self.parser).__module__]
        if module is not self._module:
            self._module = module
            self._dialect_class = module.MAVLink
            self._table = crc_extra_table(module)
            self._constructors = {}

    def split(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """The messages of one chunk, BAD_DATA and UNKNOWN_<id> included, in order."""
        if data.__class__ is not bytes:  # the kernel is compiled for bytes
            data = bytes(data)
        if self._rest:
            data = self._rest + data
            self._rest = b""
        n = len(data)
        if n == 0:
            return []
        if type(self.parser) is not self._dialect_class:
            self._dialect()
        rows = self._rows
        count, used = split_frames(data, self._table, rows)
        while count == len(rows) and used < n:  # the table is full: a bigger one, the rest
            grown = np.empty((2 * len(rows), N_COLUMNS), dtype=np.int64)
            grown[:count] = rows[:count]
            rows = self._rows = grown
            more, step = split_frames(data[used:], self._table, rows[count:])
            rows[count:count + more, START] += used
            count, used = count + more, used + step
        if used < n:
            if self.datagrams:
                self.truncated += 1
            else:
                self._rest = data[used:]
        return self._messages(data, rows[:count])

    def split_chunks(self, chunks: Sequence[bytes]) -> Iterator[tuple[list[Any], bool]]:
        """Per chunk, in order: (its messages, whether it ended in a frame cut short), as
        :meth:`split` of each in turn gives them, with one compiled pass over them all.

        Lazy: a chunk's messages are built when it is reached, and when the dialect has
        switched since the pass (an ArduPilot HEARTBEAT decoded in an earlier chunk), the
        rest are split again with the new one, as :meth:`split` would from the next chunk."""
        if not chunks:
            return
        batch = FrameBatch(self._rest, chunks)
        self._rest = b""
        n = len(chunks)
        first = 0
        while first < n:
            dialect = self._pass(batch, first)
            for c in range(first, n):
                if type(self.parser) is not dialect:  # switched: the rest again
                    first = c
                    break
                if batch.cut[c]:
                    self.truncated += 1
                yield self._messages(batch.data, batch.rows_of(c)), bool(batch.cut[c])
            else:
                first = n
        if not self.datagrams:
            self._rest = batch.data[batch.lo:]

    def frame_rows(self, chunks: Sequence[bytes]) -> FrameBatch | None:
        """The rows of chunks as :meth:`split_chunks` splits them (:class:`FrameBatch`; the
        messages are the caller's: :meth:`messages`); None, the reader untouched, when a
        HEARTBEAT from ArduPilot among them could switch the dialect before the next."""
        batch = FrameBatch(self._rest, chunks)
        self._pass(batch, 0)
        if parser_dialect(self.parser) != ARDUPILOT_DIALECT and _ardupilot_heartbeat(
                batch.data, batch.rows, len(batch.rows)):
            return None
        self.truncated += int(batch.cut.sum())
        self._rest = batch.data[batch.lo:] if not self.datagrams else b""
        return batch

    def messages(self, data: bytes, rows: np.ndarray) -> list[Any]:
        """pymavlink's message objects of frame rows ``rows`` of ``data`` (a batch's)."""
        return self._messages(data, rows)

    def _pass(self, batch: FrameBatch, first: int) -> type:
        """The kernel over ``batch`` from chunk ``first`` on, the table grown as needed, in
        the parser's dialect (returned: its class)."""
        if type(self.parser) is not self._dialect_class:
            self._dialect()
        n = len(batch.ends)
        lo = int(batch.starts[first]) if first else 0
        reached, k = first, int(batch.row_ends[first - 1]) if first else 0
        while reached < n:
            reached, k, lo = split_chunks(batch.buf, batch.ends, self._table, self._rows,
                                          self.datagrams, reached, k, lo, batch.row_ends,
                                          batch.starts, batch.cut)
            if reached < n:  # the table could be too small for the next chunk: grow it
                need = k + int(batch.ends[reached]) - lo
                grown = np.empty((max(2 * len(self._rows), need), N_COLUMNS), dtype=np.int64)
                grown[:k] = self._rows[:k]
                self._rows = grown
        batch.rows, batch.lo = self._rows[:k], lo
        assert self._dialect_class is not None
        return self._dialect_class

    def _messages(self, data: bytes, rows: np.ndarray) -> list[Any]:
        """pymavlink's message objects of ``rows`` of ``data``."""
        msgs = []
        append = msgs.append
        constructors = self._constructors
        header_of = mavlink.MAVLink_header
        signing = self.parser.signing.secret_key is not None
        for start, length, kind, msg_id, sysid, compid, seq, incompat, compat, crc in \
                rows.tolist():
            frame = data[start:start + length]
            if kind == MESSAGE:
                if incompat or signing:  # signed (any other flag is BAD_FLAGS)
                    append(self._signed(frame, msg_id, incompat, compat, seq, sysid, compid,
                                        crc))
                    continue
                make = constructors.get(msg_id)
                if make is None:
                    make = self._constructor(msg_id)
                append(make(frame, 10 if frame[0] == MARKER_V2 else 6, length - 2,
                            header_of(msg_id, incompat, compat, frame[1], seq, sysid, compid),
                            crc))
            elif kind == UNKNOWN:
                append(mavlink.MAVLink_unknown(msg_id, frame))
            else:
                append(mavlink.MAVLink_bad_data(
                    frame, _reason(kind, self._module, msg_id, crc, frame, incompat)))
        return msgs

    def _constructor(self, msg_id: int) -> Callable[..., mavlink.MAVLink_message]:
        make = self._constructors[msg_id] = _constructor(self._module.mavlink_map[msg_id])
        return make

    def _signed(self, frame: bytes, msg_id: int, incompat: int, compat: int, seq: int,
                sysid: int, compid: int, crc: int) -> mavlink.MAVLink_message:
        """A frame with a signature, or any frame while a signing key is set: pymavlink's
        rules (``decode``'s signing block), with its counters."""
        signature = SIGNATURE_LEN if incompat & IFLAG_SIGNED else 0
        signing = self.parser.signing
        sig_ok = False
        if signature:
            signing.sig_count += 1
        if signing.secret_key is not None:
            accept = False
            if signature:
                sig_ok = self.parser.check_signature(frame, sysid, compid)
                accept = sig_ok
                if sig_ok:
                    signing.goodsig_count += 1
                else:
                    signing.badsig_count += 1
            if not accept and signing.allow_unsigned_callback is not None:
                accept = signing.allow_unsigned_callback(self.parser, msg_id)
                if accept:
                    signing.unsigned_count += 1
                else:
                    signing.reject_count += 1
            if not accept:
                return mavlink.MAVLink_bad_data(frame, "Invalid signature")
        make = self._constructors.get(msg_id) or self._constructor(msg_id)
        header = mavlink.MAVLink_header(msg_id, incompat, compat, frame[1], seq, sysid, compid)
        msg = make(frame, 10 if frame[0] == MARKER_V2 else 6, len(frame) - 2 - signature,
                   header, crc)
        msg._signed = sig_ok
        if sig_ok:
            msg._link_id = frame[-13]
        return msg


def _reason(kind: int, module: Any, msg_id: int, crc: int, frame: bytes,
            incompat: int) -> str:
    """pymavlink's reason for a BAD_DATA item, word for word (the health counters sort them
    by it)."""
    if kind == BAD_PREFIX:
        return "Bad prefix"
    if kind == BAD_FLAGS:  # pymavlink has reset its expected length to a v2 header's by then
        return f"invalid incompat_flags 0x{incompat:x} 0x{frame[0]:x} 12"
    signature = SIGNATURE_LEN if incompat & IFLAG_SIGNED else 0
    body = bytes(frame[1:len(frame) - 2 - signature])
    extra = module.mavlink_map[msg_id].crc_extra if msg_id in module.mavlink_map else 0
    expected = mavlink.x25crc(body + bytes((extra,))).crc
    return f"invalid MAVLink CRC in msgID {msg_id} 0x{crc:04x} should be 0x{expected:04x}"
