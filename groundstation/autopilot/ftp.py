"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) as PX4 answers it, for a vehicle with no files.

PX4's ``MavlinkFTP::_process_request`` (``src/modules/mavlink/mavlink_ftp.cpp``) answers
every request it takes with an ACK or a NAK of the same sequence number plus one, the
request's opcode in ``req_opcode``, and for a NAK the error code in ``data[0]`` (with errno in
``data[1]`` for kErrFailErrno). A request sent again (same sequence number) gets the last
reply again. The simulated vehicle has no file system, so it answers as PX4 does for what is
not there, and clients stop waiting (MAVProxy asks for ``@PARAM/param.pck`` at connect, then
fetches the parameters the usual way):

- kCmdNone, kCmdResetSessions: ACK.
- kCmdListDirectory: the root is empty, NAK kErrEOF (PX4's ``_workList`` past the last entry);
  any other directory is not there, NAK kErrFileNotFound.
- kCmdOpenFileRO, kCmdCalcFileCRC32: NAK kErrFileNotFound (``open()``'s ENOENT).
- kCmdReadFile, kCmdBurstReadFile, kCmdWriteFile, kCmdTerminateSession: no session is open,
  NAK kErrInvalidSession.
- what would write (create, open for writing, remove, rename, truncate, make or remove a
  directory): NAK kErrFailErrno, EROFS (a read-only file system).
- an unknown opcode: NAK kErrUnknownCommand; a size over the payload: kErrInvalidDataSize.
"""

from __future__ import annotations

from collections.abc import Callable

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
    ERR_NONE,
    ERR_UNKNOWN_COMMAND,
    HEADER,
    MAX_DATA,
    PAYLOAD_LEN,
    RSP_ACK,
    RSP_NAK,
)
from groundstation.link.protocol import mavlink

_WRITES = {CMD_CREATE_FILE, CMD_OPEN_FILE_WO, CMD_REMOVE_FILE, CMD_CREATE_DIRECTORY,
           CMD_REMOVE_DIRECTORY, CMD_TRUNCATE_FILE, CMD_RENAME}
_SESSIONS = {CMD_READ_FILE, CMD_BURST_READ_FILE, CMD_WRITE_FILE, CMD_TERMINATE_SESSION}
_ROOTS = ("", "/", ".", "@ROMFS", "@MAV_LOG")


class FtpServer:
    """Answers FILE_TRANSFER_PROTOCOL on one link; ``send`` goes to that link."""

    def __init__(self, mav: mavlink.MAVLink, send: Callable[[mavlink.MAVLink_message], None],
                 system_id: int = 1, component_id: int = 1) -> None:
        self.mav = mav
        self.send = send
        self.system_id = system_id
        self.component_id = component_id
        self.requests = 0
        self.naks = 0
        self._last: tuple[int, int, int, bytes] | None = None  # (sys, comp, seq, payload)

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
        if size > MAX_DATA:
            error, errno = ERR_INVALID_DATA_SIZE, 0
        else:
            path = raw[HEADER.size:HEADER.size + size].split(b"\0", 1)[0].decode(
                "utf-8", errors="replace")
            error, errno = self._answer(opcode, path)
        reply_seq = (seq + 1) & 0xFFFF
        if error == ERR_NONE:
            reply = HEADER.pack(reply_seq, session, RSP_ACK, 0, opcode, 0, 0, offset)
        else:
            self.naks += 1
            data = bytes([error, errno]) if error == ERR_FAIL_ERRNO else bytes([error])
            reply = HEADER.pack(reply_seq, session, RSP_NAK, len(data), opcode, 0, 0,
                                offset) + data
        self._last = (source[0], source[1], reply_seq, reply)
        self._send(source, reply)

    @staticmethod
    def _answer(opcode: int, path: str) -> tuple[int, int]:
        if opcode in (CMD_NONE, CMD_RESET_SESSIONS):
            return ERR_NONE, 0
        if opcode in (CMD_LIST_DIRECTORY, CMD_LIST_DIRECTORY_WITH_TIME):
            return (ERR_EOF if path.rstrip("/") in _ROOTS else ERR_FILE_NOT_FOUND), 0
        if opcode in (CMD_OPEN_FILE_RO, CMD_CALC_FILE_CRC32):
            return ERR_FILE_NOT_FOUND, 0
        if opcode in _SESSIONS:
            return ERR_INVALID_SESSION, 0
        if opcode in _WRITES:
            return ERR_FAIL_ERRNO, EROFS
        return ERR_UNKNOWN_COMMAND, 0

    def _send(self, target: tuple[int, int], payload: bytes) -> None:
        data = list(payload) + [0] * (PAYLOAD_LEN - len(payload))
        self.send(self.mav.file_transfer_protocol_encode(0, target[0], target[1], data))
