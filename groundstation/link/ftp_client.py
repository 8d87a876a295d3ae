"""A MAVLink FTP client, for what PX4 serves: a directory's listing, a file, its CRC.

How PX4 v1.14 serves (``src/modules/mavlink/mavlink_ftp.cpp``, measured on its SITL; the
format in :mod:`groundstation.link.ftp_protocol`):

- one session at a time (a second OpenFileRO is NAKed "no sessions available"; the client
  never sends ResetSessions, which would end a session QGroundControl has open), closed by PX4
  after about 10 s without a request;
- a reply carries the request's sequence number plus one, and PX4 repeats its last small
  reply to a request whose sequence number it has answered before: every request takes a new
  number, after the last one a reply carried;
- BurstReadFile streams 239-byte packets from an offset, 56 per 10 ms, ``burst_complete`` on
  the last of about 40 kB, a NAK end-of-file after the file's end; lost packets are not sent
  again, so the client asks again from the first byte it lacks;
- ListDirectory lists from an index: ``F``name``\\t``size, ``D``name, ``S`` (skipped), each
  ended by a NUL, until a NAK end-of-file;
- in SITL the root is the working folder's ``rootfs`` (logs in ``/log``), on a Pixhawk the
  SD card is ``/fs/microsd``.

:class:`FileRead` is the download as a state machine (it is fed replies and says what to send;
the live station drives one inside its own loop); :class:`FtpClient` drives it, and the other
operations, on a link it owns for the while (messages that are not FTP go to ``on_other``).
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import BinaryIO, Protocol

from flightdata.mavlink.dialect import MavlinkMessage, mavlink
from groundstation.link.ftp_protocol import (
    CMD_BURST_READ_FILE,
    CMD_CALC_FILE_CRC32,
    CMD_LIST_DIRECTORY,
    CMD_OPEN_FILE_RO,
    CMD_READ_FILE,
    CMD_TERMINATE_SESSION,
    ERR_EOF,
    ERROR_NAMES,
    MAX_DATA,
    RSP_ACK,
    RSP_NAK,
    FtpPayload,
    pack,
)

#: wall seconds without a reply before a request is sent again, and how many times
REPLY_WAIT_S = 0.5
RETRIES = 5
#: a burst's replies carry the request's sequence number plus 1, 2, ... (168 a burst)
BURST_SEQ_SPAN = 512
#: the log folders PX4 serves: a Pixhawk's SD card, then SITL's rootfs
LOG_ROOTS = ("/fs/microsd/log", "/log")


class FtpError(Exception):
    """An FTP operation that failed; ``code`` is the NAK's error (None: no answer)."""

    def __init__(self, what: str, code: int | None) -> None:
        self.code = code
        why = "no answer" if code is None else ERROR_NAMES.get(code, f"error {code}")
        super().__init__(f"{what}: {why}")


@dataclass(frozen=True)
class DirectoryEntry:
    name: str
    is_dir: bool
    size: int = 0


class MessageLink(Protocol):
    """What the client needs of a link (:class:`groundstation.link.transport.Transport`)."""

    def send(self, msg: MavlinkMessage) -> None: ...
    def receive(self, timeout: float) -> list: ...


@dataclass
class FileRead:
    """Reading one file: OpenFileRO, BurstReadFile from the first byte missing until it is
    all there, TerminateSession. Feed it the replies (:meth:`take`) and send what
    :meth:`start`, :meth:`take` and :meth:`tick` return; ``done``, ``error``, ``data``."""

    path: str
    #: the first sequence number to use
    seq: int = 0
    #: use ReadFile (one packet per request) instead of bursts: a slow link
    single_reads: bool = False
    #: the offset to read from (a download that goes on); ``data`` holds the bytes from it
    base: int = 0
    size: int | None = None
    data: bytearray = field(default_factory=bytearray)
    done: bool = False
    error: FtpError | None = None
    _pending: dict[int, bytes] = field(default_factory=dict)  # offset -> data past a hole
    _state: str = "idle"
    _asked_s: float = -math.inf
    _asked_seq: int = 0
    _tries: int = 0
    _last_request: list[int] | None = None

    # --- what to send --------------------------------------------------------------------
    def start(self, now: float) -> list[list[int]]:
        self._state = "opening"
        return [self._request(now, CMD_OPEN_FILE_RO, self.path.encode() + b"\0")]

    def _request(self, now: float, opcode: int, data: bytes = b"", offset: int = 0,
                 size: int | None = None) -> list[int]:
        self.seq = (self.seq + 1) & 0xFFFF
        self._asked_seq = self.seq
        self._asked_s, self._tries = now, 0
        self._last_request = pack(self.seq, opcode, data, offset=offset, size=size)
        return self._last_request

    def _next_read(self, now: float) -> list[int]:
        opcode = CMD_READ_FILE if self.single_reads else CMD_BURST_READ_FILE
        return self._request(now, opcode, offset=self.base + len(self.data), size=MAX_DATA)

    # --- what comes back -------------------------------------------------------------------
    def take(self, raw: bytes, now: float) -> list[list[int]]:
        """One FILE_TRANSFER_PROTOCOL payload from the vehicle."""
        reply = FtpPayload.unpack(raw)
        if reply is None or self.done or reply.opcode not in (RSP_ACK, RSP_NAK):
            return []
        if not 0 < (reply.seq - self._asked_seq) & 0xFFFF <= BURST_SEQ_SPAN:
            return []  # an answer to another client (QGroundControl beside us): not ours
        self.seq = max(self.seq, reply.seq) if abs(reply.seq - self.seq) < 1024 else reply.seq
        if self._state == "opening" and reply.req_opcode == CMD_OPEN_FILE_RO:
            if reply.error is not None:
                return self._fail(f"open {self.path}", reply.error)
            self.size = int.from_bytes(reply.data[:4], "little") if len(reply.data) >= 4 else 0
            self._state = "reading"
            return [self._next_read(now)] if self.size > self.base else self._finish(now)
        if self._state == "reading" and reply.req_opcode in (CMD_BURST_READ_FILE,
                                                             CMD_READ_FILE):
            self._asked_s = now
            if reply.error == ERR_EOF:
                return self._finish(now) if self._complete else [self._next_read(now)]
            if reply.error is not None:
                return self._fail(f"read {self.path}", reply.error)
            self._store(reply.offset - self.base, reply.data)
            if self._complete:
                return self._finish(now)
            if reply.req_opcode == CMD_READ_FILE or reply.burst_complete:
                return [self._next_read(now)]
            return []
        if self._state == "closing" and reply.req_opcode == CMD_TERMINATE_SESSION:
            self.done = True
        return []

    @property
    def _complete(self) -> bool:
        return self.base + len(self.data) >= (self.size or 0)

    def _store(self, offset: int, chunk: bytes) -> None:
        if offset == len(self.data):
            self.data += chunk
            while (more := self._pending.pop(len(self.data), None)) is not None:
                self.data += more
        elif offset > len(self.data):
            self._pending[offset] = chunk  # after a hole: kept until the hole is filled

    def _finish(self, now: float) -> list[list[int]]:
        if self.size is not None:  # a log being written may have grown since it opened
            del self.data[max(0, self.size - self.base):]
        self._state = "closing"
        return [self._request(now, CMD_TERMINATE_SESSION)]

    def _fail(self, what: str, code: int | None) -> list[list[int]]:
        self.error = FtpError(what, code)
        self.done = True
        return []

    def tick(self, now: float) -> list[list[int]]:
        """Requests to send again: an answer that did not come in time."""
        if self.done or self._last_request is None or now - self._asked_s < REPLY_WAIT_S:
            return []
        if self._state == "closing":  # the file is read; the session closes by itself
            self.done = True
            return []
        self._tries += 1
        if self._tries > RETRIES:
            return self._fail(f"{self._state} {self.path}", None)
        self._asked_s = now
        if self._state == "reading":  # a lost burst: from the first byte missing, anew
            tries = self._tries
            request = self._next_read(now)
            self._tries = tries
            return [request]
        return [self._last_request]


def _directory_entries(data: bytes) -> list[DirectoryEntry | None]:
    """One ListDirectory reply's entries; None for a skipped (``S``) one."""
    out: list[DirectoryEntry | None] = []
    for item in data.split(b"\0"):
        if not item:
            continue
        kind, text = item[:1], item[1:].decode("utf-8", errors="replace")
        if kind == b"F":
            name, _, size = text.partition("\t")
            out.append(DirectoryEntry(name, False, int(size) if size.isdigit() else 0))
        elif kind == b"D":
            out.append(DirectoryEntry(text, True))
        else:
            out.append(None)
    return out


class FtpClient:
    """The FTP operations on a link, one at a time, blocking (see the module doc)."""

    def __init__(self, link: MessageLink, mav: mavlink.MAVLink, target_system: int,
                 target_component: int,
                 on_other: Callable[[MavlinkMessage], None] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.link = link
        self.mav = mav
        self.target = (target_system, target_component)
        self.on_other = on_other or (lambda _msg: None)
        self.clock = clock
        self.seq = int(clock() * 1000) & 0x7FFF  # not a number a past session ended on

    def _send(self, payload: list[int]) -> None:
        self.link.send(self.mav.file_transfer_protocol_encode(0, *self.target, payload))

    def _replies(self, timeout: float) -> list[bytes]:
        out = []
        for msg in self.link.receive(timeout):
            if msg.get_type() == "FILE_TRANSFER_PROTOCOL" and \
                    msg.get_srcSystem() == self.target[0]:
                out.append(bytes(msg.payload))
            else:
                self.on_other(msg)
        return out

    def read(self, path: str, single_reads: bool = False) -> bytes:
        """The file at ``path`` (FtpError when it cannot be read)."""
        sink = io.BytesIO()
        self.read_into(path, sink, single_reads=single_reads)
        return sink.getvalue()

    def read_into(self, path: str, sink: BinaryIO, start: int = 0, single_reads: bool = False,
                  progress: Callable[[int, int | None], None] | None = None) -> int:
        """The file at ``path`` from byte ``start`` into ``sink``, written as each run of bytes
        becomes whole (so what a failed read leaves is a prefix of the file, to go on from);
        returns the bytes written. FtpError when it cannot be read."""
        reader = FileRead(path, self.seq, single_reads, base=start)
        written = 0
        for request in reader.start(self.clock()):
            self._send(request)
        try:
            while not reader.done:
                for raw in self._replies(0.05):
                    for request in reader.take(raw, self.clock()):
                        self._send(request)
                for request in reader.tick(self.clock()):
                    self._send(request)
                whole = len(reader.data) if reader.size is None else \
                    min(len(reader.data), max(0, reader.size - start))
                if whole > written:
                    sink.write(reader.data[written:whole])
                    written = whole
                if progress is not None:
                    progress(start + written, reader.size)
        finally:
            self.seq = reader.seq + 1
        if reader.error is not None:
            raise reader.error
        return written

    def _ask(self, opcode: int, data: bytes, offset: int = 0) -> FtpPayload:
        """One request and its reply (sent again when lost)."""
        for _ in range(RETRIES + 1):
            self.seq = (self.seq + 1) & 0xFFFF
            seq = self.seq
            self._send(pack(seq, opcode, data, offset=offset))
            deadline = self.clock() + REPLY_WAIT_S
            while self.clock() < deadline:
                for raw in self._replies(0.05):
                    reply = FtpPayload.unpack(raw)
                    if reply is not None and reply.seq == (seq + 1) & 0xFFFF and \
                            reply.req_opcode == opcode:
                        self.seq = reply.seq
                        return reply
        raise FtpError(f"opcode {opcode}", None)

    def list_directory(self, path: str) -> list[DirectoryEntry]:
        """Every entry of the directory at ``path``."""
        entries: list[DirectoryEntry] = []
        index = 0
        while True:
            reply = self._ask(CMD_LIST_DIRECTORY, path.encode() + b"\0", offset=index)
            if reply.error == ERR_EOF:
                return entries
            if reply.error is not None:
                raise FtpError(f"list {path}", reply.error)
            found = _directory_entries(reply.data)
            if not found:
                return entries
            index += len(found)
            entries.extend(e for e in found if e is not None)

    def crc32(self, path: str) -> int:
        """PX4's CRC-32 of the file (:func:`groundstation.link.ftp_protocol.px4_crc32`)."""
        reply = self._ask(CMD_CALC_FILE_CRC32, path.encode() + b"\0")
        if reply.error is not None:
            raise FtpError(f"crc {path}", reply.error)
        return int.from_bytes(reply.data[:4], "little")
