"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) as PX4 answers it, for a vehicle with a few read-only
files (PX4's component metadata: the event definitions, :mod:`.events`).

PX4's ``MavlinkFTP::_process_request`` (``src/modules/mavlink/mavlink_ftp.cpp``) answers
every request it takes with an ACK or a NAK of the same sequence number plus one, the
request's opcode in ``req_opcode``, and for a NAK the error code in ``data[0]`` (with errno in
``data[1]`` for kErrFailErrno). A request sent again (same sequence number) gets the last
reply again. The files are given as a mapping of absolute paths to their bytes; what is not
there is answered as PX4 answers for a missing file, and clients stop waiting (MAVProxy asks
for ``@PARAM/param.pck`` at connect, then fetches the parameters the usual way):

- kCmdNone, kCmdResetSessions: ACK (the reset closes the session).
- kCmdListDirectory: the entries from the request's offset, ``D`` for a folder and
  ``F name<TAB>size`` for a file, NUL-separated, as many as fit; past the last one NAK kErrEOF;
  a folder that is not there NAK kErrFileNotFound.
- kCmdOpenFileRO: one session (0) at a time, as PX4 (kErrNoSessionsAvailable for a second);
  the ACK's data is the file's size (uint32). A missing file: kErrFileNotFound.
- kCmdReadFile: one packet from the offset; kCmdBurstReadFile: up to 168 packets from the
  offset, the sequence counting up, the last with ``burst_complete``, and at the end of the
  file a NAK kErrEOF after the data; past the end NAK kErrEOF.
- kCmdTerminateSession: ACK, the session closed. A session request without an open session
  (or for another one): NAK kErrInvalidSession.
- kCmdCalcFileCRC32: PX4's CRC of the file (uint32).
- what would write (create, open for writing, remove, rename, truncate, make or remove a
  directory): NAK kErrFailErrno, EROFS (a read-only file system).
- an unknown opcode: NAK kErrUnknownCommand; a size over the payload: kErrInvalidDataSize.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import NamedTuple

from flightdata.mavlink.dialect import mavlink
from groundstation.link.ftp_protocol import (
    CMD_BURST_READ_FILE,
    CMD_CALC_FILE_CRC32,
    CMD_CREATE_DIRECTORY,
    CMD_CREATE_FILE,
    CMD_LIST_DIRECTORY,
    CMD_LIST_DIRECTORY_WITH_TIME,
    CMD_NONE,
    CMD_OPEN_FILE_RO,
    CMD_OPEN_FILE_WO,
    CMD_READ_FILE,
    CMD_REMOVE_DIRECTORY,
    CMD_REMOVE_FILE,
    CMD_RENAME,
    CMD_RESET_SESSIONS,
    CMD_TERMINATE_SESSION,
    CMD_TRUNCATE_FILE,
    CMD_WRITE_FILE,
    EROFS,
    ERR_EOF,
    ERR_FAIL_ERRNO,
    ERR_FILE_NOT_FOUND,
    ERR_INVALID_DATA_SIZE,
    ERR_INVALID_SESSION,
    ERR_NO_SESSIONS_AVAILABLE,
    ERR_UNKNOWN_COMMAND,
    HEADER,
    MAX_DATA,
    RSP_ACK,
    RSP_NAK,
    pack,
    px4_crc32,
)

_WRITES = {CMD_CREATE_FILE, CMD_OPEN_FILE_WO, CMD_REMOVE_FILE, CMD_CREATE_DIRECTORY,
           CMD_REMOVE_DIRECTORY, CMD_TRUNCATE_FILE, CMD_RENAME}
_SESSIONS = {CMD_READ_FILE, CMD_BURST_READ_FILE, CMD_WRITE_FILE, CMD_TERMINATE_SESSION}
#: the names PX4 takes for its root
_ROOTS = ("", ".", "@ROMFS", "@MAV_LOG")
#: a burst's packets at most (PX4's, measured on SITL)
BURST_PACKETS = 168


class _Reply(NamedTuple):
    opcode: int  # RSP_ACK or RSP_NAK
    offset: int
    data: bytes = b""
    burst_complete: bool = False


class _Nak(Exception):
    def __init__(self, error: int, errno: int = 0) -> None:
        super().__init__(error)
        self.error, self.errno = error, errno


class FtpServer:
    """Answers FILE_TRANSFER_PROTOCOL on one link; ``send`` goes to that link. ``files``:
    absolute path to contents, read-only."""

    def __init__(self, mav: mavlink.MAVLink, send: Callable[[mavlink.MAVLink_message], None],
                 system_id: int = 1, component_id: int = 1,
                 files: Mapping[str, bytes] | None = None) -> None:
        self.mav = mav
        self.send = send
        self.system_id = system_id
        self.component_id = component_id
        self.files = dict(files or {})
        self.requests = 0
        self.naks = 0
        self._open: str | None = None  # the path of session 0
        self._last: tuple[int, int, int, list[int]] | None = None  # (sys, comp, seq, payload)

    def handle(self, msg: mavlink.MAVLink_message) -> None:
        if msg.target_system not in (0, self.system_id) or \
                msg.target_component not in (0, self.component_id):
            return
        raw = bytes(msg.payload)
        if len(raw) < HEADER.size:
            return  # not even a header: nothing to answer to
        seq, session, opcode, size, _req, _burst, _pad, offset = HEADER.unpack_from(raw)
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        self.requests += 1
        last = self._last
        if last is not None and last[:2] == source and (seq + 1) & 0xFFFF == last[2]:
            self._send(source, last[3])  # the reply got lost: the same again
            return
        try:
            if size > MAX_DATA:
                raise _Nak(ERR_INVALID_DATA_SIZE)
            replies = self._answer(opcode, session, offset, raw[HEADER.size:HEADER.size + size])
        except _Nak as nak:
            self.naks += 1
            body = bytes([nak.error, nak.errno]) if nak.error == ERR_FAIL_ERRNO else \
                bytes([nak.error])
            replies = [_Reply(RSP_NAK, offset, body)]
        payloads = [pack(seq + 1 + i, r.opcode, r.data, session, r.offset, req_opcode=opcode,
                         burst_complete=r.burst_complete) for i, r in enumerate(replies)]
        self._last = (source[0], source[1], (seq + len(payloads)) & 0xFFFF, payloads[-1])
        for payload in payloads:
            self._send(source, payload)

    def _answer(self, opcode: int, session: int, offset: int, data: bytes) -> list[_Reply]:
        """The replies to one request; raises :class:`_Nak` for a refusal."""
        if opcode in (CMD_NONE, CMD_RESET_SESSIONS):
            if opcode == CMD_RESET_SESSIONS:
                self._open = None
            return [_Reply(RSP_ACK, offset)]
        path = data.split(b"\0", 1)[0].decode("utf-8", errors="replace")
        if opcode in (CMD_LIST_DIRECTORY, CMD_LIST_DIRECTORY_WITH_TIME):
            return [_Reply(RSP_ACK, offset, self._list(path, offset))]
        if opcode == CMD_OPEN_FILE_RO:
            contents = self._file(path)
            if self._open is not None:
                raise _Nak(ERR_NO_SESSIONS_AVAILABLE)
            self._open = _normal(path)
            return [_Reply(RSP_ACK, 0, len(contents).to_bytes(4, "little"))]
        if opcode == CMD_CALC_FILE_CRC32:
            return [_Reply(RSP_ACK, 0, px4_crc32(self._file(path)).to_bytes(4, "little"))]
        if opcode in _SESSIONS:
            if self._open is None or session != 0:
                raise _Nak(ERR_INVALID_SESSION)
            if opcode == CMD_TERMINATE_SESSION:
                self._open = None
                return [_Reply(RSP_ACK, offset)]
            if opcode == CMD_WRITE_FILE:
                raise _Nak(ERR_FAIL_ERRNO, EROFS)
            return _read(self.files[self._open], offset, opcode == CMD_BURST_READ_FILE)
        if opcode in _WRITES:
            raise _Nak(ERR_FAIL_ERRNO, EROFS)
        raise _Nak(ERR_UNKNOWN_COMMAND)

    def _file(self, path: str) -> bytes:
        contents = self.files.get(_normal(path))
        if contents is None:
            raise _Nak(ERR_FILE_NOT_FOUND)  # open()'s ENOENT
        return contents

    def _list(self, path: str, offset: int) -> bytes:
        """The folder's entries from ``offset``, as many as fit in a payload."""
        folder = _normal(path)
        entries: dict[str, int | None] = {}  # name -> size (None: a folder)
        prefix = "/" if folder == "/" else folder + "/"
        for name, contents in self.files.items():
            if name.startswith(prefix):
                head, _, rest = name[len(prefix):].partition("/")
                entries[head] = None if rest else len(contents)
        if not entries and folder != "/":
            raise _Nak(ERR_FILE_NOT_FOUND)
        listed = [b"D" + n.encode() if size is None else f"F{n}\t{size}".encode()
                  for n, size in sorted(entries.items())][offset:]
        out = b""
        for entry in listed:
            if len(out) + len(entry) + 1 > MAX_DATA:
                break
            out += entry + b"\0"
        if not out:
            raise _Nak(ERR_EOF)  # PX4's _workList past the last entry
        return out

    def _send(self, target: tuple[int, int], payload: list[int]) -> None:
        self.send(self.mav.file_transfer_protocol_encode(0, target[0], target[1], payload))


def _read(contents: bytes, offset: int, burst: bool) -> list[_Reply]:
    """ReadFile: one packet from ``offset``; BurstReadFile: up to :data:`BURST_PACKETS`, the
    last marked complete while the file goes on, else followed by PX4's NAK end-of-file."""
    if offset >= len(contents):
        raise _Nak(ERR_EOF)
    out: list[_Reply] = []
    at = offset
    while at < len(contents) and (burst or not out) and len(out) < BURST_PACKETS:
        chunk = contents[at:at + MAX_DATA]
        out.append(_Reply(RSP_ACK, at, chunk))
        at += len(chunk)
    if burst and at < len(contents):
        out[-1] = out[-1]._replace(burst_complete=True)
    elif burst:
        out.append(_Reply(RSP_NAK, at, bytes([ERR_EOF]), burst_complete=True))
    return out


def _normal(path: str) -> str:
    """An absolute path without a trailing slash; PX4's names for its root are ``/``."""
    path = path.strip()
    if path.rstrip("/") in _ROOTS:
        return "/"
    return "/" + path.strip("/")
