"""MAVLink FTP (FILE_TRANSFER_PROTOCOL, 110): the payload both ends read and write.

The payload is 251 bytes: a packed 12-byte header (``seq_number`` u16, ``session``, ``opcode``,
``size``, ``req_opcode``, ``burst_complete``, padding, ``offset`` u32) and up to 239 bytes of
data (PX4's ``MavlinkFTP::PayloadHeader``, ``src/modules/mavlink/mavlink_ftp.h``). A reply
carries the request's sequence number plus one and its opcode in ``req_opcode``; a NAK's
``data[0]`` is the error (``data[1]`` errno for ERR_FAIL_ERRNO). The simulated vehicle's server
(:mod:`groundstation.autopilot.ftp`) and the ground station's client
(:mod:`groundstation.link.ftp_client`) both use these.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

# opcodes (MAVLink FTP)
CMD_NONE = 0
CMD_TERMINATE_SESSION = 1
CMD_RESET_SESSIONS = 2
CMD_LIST_DIRECTORY = 3
CMD_OPEN_FILE_RO = 4
CMD_READ_FILE = 5
CMD_CREATE_FILE = 6
CMD_WRITE_FILE = 7
CMD_REMOVE_FILE = 8
CMD_CREATE_DIRECTORY = 9
CMD_REMOVE_DIRECTORY = 10
CMD_OPEN_FILE_WO = 11
CMD_TRUNCATE_FILE = 12
CMD_RENAME = 13
CMD_CALC_FILE_CRC32 = 14
CMD_BURST_READ_FILE = 15
CMD_LIST_DIRECTORY_WITH_TIME = 16
RSP_ACK = 128
RSP_NAK = 129

# error codes (data[0] of a NAK)
ERR_NONE = 0
ERR_FAIL = 1
ERR_FAIL_ERRNO = 2
ERR_INVALID_DATA_SIZE = 3
ERR_INVALID_SESSION = 4
ERR_NO_SESSIONS_AVAILABLE = 5
ERR_EOF = 6
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_EXISTS = 8
ERR_FILE_PROTECTED = 9
ERR_FILE_NOT_FOUND = 10

EROFS = 30

HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst, pad, offset
PAYLOAD_LEN = 251
MAX_DATA = PAYLOAD_LEN - HEADER.size


ERROR_NAMES = {ERR_NONE: "none", ERR_FAIL: "failed", ERR_FAIL_ERRNO: "failed (errno)",
               ERR_INVALID_DATA_SIZE: "invalid data size", ERR_INVALID_SESSION: "invalid session",
               ERR_NO_SESSIONS_AVAILABLE: "no sessions available", ERR_EOF: "end of file",
               ERR_UNKNOWN_COMMAND: "unknown command", ERR_FILE_EXISTS: "file exists",
               ERR_FILE_PROTECTED: "file protected", ERR_FILE_NOT_FOUND: "file not found"}


@dataclass(frozen=True)
class FtpPayload:
    """One FILE_TRANSFER_PROTOCOL payload, decoded."""

    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: bool
    offset: int
    data: bytes

    @classmethod
    def unpack(cls, raw: bytes) -> FtpPayload | None:
        """None for a payload shorter than its header."""
        if len(raw) < HEADER.size:
            return None
        seq, session, opcode, size, req, burst, _pad, offset = HEADER.unpack_from(raw)
        size = min(size, len(raw) - HEADER.size, MAX_DATA)
        return cls(seq, session, opcode, size, req, bool(burst), offset,
                   bytes(raw[HEADER.size:HEADER.size + size]))

    @property
    def error(self) -> int | None:
        """A NAK's error code (None for an ACK)."""
        if self.opcode != RSP_NAK:
            return None
        return self.data[0] if self.data else ERR_FAIL


def pack(seq: int, opcode: int, data: bytes = b"", session: int = 0, offset: int = 0,
         size: int | None = None, req_opcode: int = 0, burst_complete: bool = False) -> list[int]:
    """A payload as FILE_TRANSFER_PROTOCOL's ``payload`` field takes it (251 values)."""
    if len(data) > MAX_DATA:
        raise ValueError(f"FTP data of {len(data)} bytes: at most {MAX_DATA}")
    raw = HEADER.pack(seq & 0xFFFF, session, opcode, len(data) if size is None else size,
                      req_opcode, int(burst_complete), 0, offset) + data
    return list(raw) + [0] * (PAYLOAD_LEN - len(raw))


def px4_crc32(data: bytes, crc: int = 0) -> int:
    """CalcFileCRC32 as PX4 computes it (``crc32part``: the reflected 0xEDB88320 table, from 0,
    no final XOR), continuing from ``crc``."""
    return (~zlib.crc32(data, ~crc & 0xFFFFFFFF)) & 0xFFFFFFFF
