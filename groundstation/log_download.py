"""Logs off the vehicle: the MAVLink log protocol, and MAVLink FTP where the vehicle serves it.

The log protocol as PX4 v1.14 serves it (``src/modules/mavlink/mavlink_log_handler.cpp``,
measured on its SITL):

- LOG_REQUEST_LIST answers with one LOG_ENTRY per ``.ulg`` under its log folder: ``id`` from 0
  in directory order (not by time), ``time_utc`` the file's last write, ``size`` its size at
  the moment of the list (the log being written keeps growing past it);
- LOG_REQUEST_DATA(id, ofs, count) streams LOG_DATA of 90 bytes from ``ofs`` up to ``count``
  bytes, as fast as the link takes them (on UDP, 2622 a 10 ms cycle: more than a receive buffer
  holds, so the client asks for a window at a time), ending with one of ``count`` 0 past the
  listed size; a new request replaces the one in progress; a lost LOG_DATA is not sent again
  unless asked;
- LOG_REQUEST_END ends the session (PX4 deletes its list).

The client asks for a window, waits for its last byte (or a pause), asks again for the holes
by their 90-byte bins, and writes the window's bytes in order, so the file on disk is always
a whole prefix of the log: a download cut off goes on from its ``.part`` file's size. With
``rate_limit`` (bytes per second) the windows are paced to it and made small, so that a radio
keeps room for everything else it carries.

MAVLink FTP (:mod:`groundstation.link.ftp_client`) reads the same files from the log folder
(``/fs/microsd/log`` on a Pixhawk, ``/log`` in SITL) at about 0.9 MB/s on SITL's UDP link,
where the log protocol, windowed, reaches about 2 MB/s; :func:`ftp_log_files` lists them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, BinaryIO

from flightdata.mavlink.dialect import MavlinkMessage, mavlink
from groundstation.link.ftp_client import (
    LOG_ROOTS,
    DirectoryEntry,
    FtpClient,
    FtpError,
    MessageLink,
)

LOG_DATA_BYTES = 90
#: a window: what a 4 MiB receive buffer holds of PX4's LOG_DATA on UDP, many times over
WINDOW_BYTES = 450_000
#: wall seconds of silence that end a window's wait (its last LOG_DATA lost), and how many
#: times a window's holes are asked for before the download gives up
PAUSE_S = 0.25
HOLE_TRIES = 8
LIST_WAIT_S = 2.0
LIST_TRIES = 3


class LogDownloadError(Exception):
    """A log that could not be listed or read: one line for the user."""


@dataclass(frozen=True)
class LogEntry:
    id: int
    time_utc: int
    size: int
    #: the file on the vehicle, where its FTP listing matched it
    ftp_path: str | None = None

    @property
    def time(self) -> str:
        """``time_utc`` as ISO 8601 UTC (its last write), or "-" when the vehicle has none."""
        if self.time_utc <= 0:
            return "-"
        return datetime.fromtimestamp(self.time_utc, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")

    @property
    def file_name(self) -> str:
        """The name a download takes: stable for a log that is no longer written."""
        stamp = self.time.replace(":", "-") if self.time_utc > 0 else f"id{self.id}"
        return f"px4-log-{stamp}-{self.size}.ulg"

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.id, "time_utc": self.time_utc, "time": self.time,
                "size": self.size, "ftp_path": self.ftp_path, "file_name": self.file_name}


class LogClient:
    """The log protocol on a link (``send(msg)``, ``receive(timeout) -> messages``) to one
    vehicle's component; messages that are not the protocol's go to ``on_other``."""

    def __init__(self, link: MessageLink, target_system: int, target_component: int,
                 on_other: Callable[[MavlinkMessage], None] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.link = link
        self.target = (target_system, target_component)
        self.on_other = on_other or (lambda _msg: None)
        self.clock = clock

    def _receive(self, timeout: float, kind: str) -> list[MavlinkMessage]:
        out = []
        for msg in self.link.receive(timeout):
            if msg.get_type() == kind and msg.get_srcSystem() == self.target[0]:
                out.append(msg)
            else:
                self.on_other(msg)
        return out

    def list(self) -> list[LogEntry]:
        """Every log, oldest first (by ``time_utc``)."""
        entries: dict[int, LogEntry] = {}
        count: int | None = None
        for _ in range(LIST_TRIES):
            missing = sorted(set(range(count)) - set(entries)) if count is not None else []
            first, last = (missing[0], missing[-1]) if missing else (0, 0xFFFF)
            self.link.send(mavlink.MAVLink_log_request_list_message(*self.target, first, last))
            deadline = self.clock() + LIST_WAIT_S
            while self.clock() < deadline:
                for e in self._receive(0.05, "LOG_ENTRY"):
                    count = e.num_logs
                    if e.num_logs:
                        entries[e.id] = LogEntry(e.id, e.time_utc, e.size)
                    deadline = self.clock() + 0.5  # the rest follows at once
                if count is not None and len(entries) >= count:
                    return sorted(entries.values(), key=lambda x: (x.time_utc, x.id))
        if count is None:
            raise LogDownloadError("the vehicle did not answer LOG_REQUEST_LIST")
        raise LogDownloadError(f"the vehicle listed {len(entries)} of its {count} logs")

    def download(self, entry: LogEntry, sink: BinaryIO, start: int = 0,
                 progress: Callable[[int], None] | None = None,
                 rate_limit: float | None = None) -> int:
        """Bytes ``start`` to ``entry.size`` of the log into ``sink``, in order; returns the
        bytes written."""
        window = WINDOW_BYTES if rate_limit is None else max(
            LOG_DATA_BYTES, int(rate_limit * 0.5) // LOG_DATA_BYTES * LOG_DATA_BYTES)
        cursor, written = start, 0
        began = self.clock()
        while cursor < entry.size:
            end = min(cursor + window, entry.size)
            data = self._window(entry, cursor, end)
            sink.write(data)
            written += len(data)
            cursor = end
            if progress is not None:
                progress(len(data))
            if rate_limit is not None:  # paced: never ahead of the rate on average
                ahead = written / rate_limit - (self.clock() - began)
                if ahead > 0:
                    self._idle(ahead)
        return written

    def _idle(self, seconds: float) -> None:
        until = self.clock() + seconds
        while (left := until - self.clock()) > 0:
            for msg in self.link.receive(min(left, 0.05)):
                self.on_other(msg)

    def _window(self, entry: LogEntry, start: int, end: int) -> bytes:
        """The bytes [start, end) of the log, holes asked for again until whole."""
        got: dict[int, bytes] = {}
        wanted = [(start, end)]
        for _ in range(HOLE_TRIES):
            for first, stop in wanted:
                self._fetch(entry.id, first, stop, got)
            wanted = _holes(got, start, end)
            if not wanted:
                return b"".join(got[o] for o in sorted(got))[:end - start]
        raise LogDownloadError(f"log {entry.id}: bytes {wanted[0][0]}.. did not come after "
                               f"{HOLE_TRIES} requests (the link loses too much: try "
                               "--rate-limit)")

    def _fetch(self, log_id: int, first: int, stop: int, got: dict[int, bytes]) -> None:
        self.link.send(mavlink.MAVLink_log_request_data_message(
            *self.target, log_id, first, stop - first))
        quiet_until = self.clock() + PAUSE_S * 4  # the first byte takes a round trip
        while self.clock() < quiet_until:
            for d in self._receive(0.02, "LOG_DATA"):
                if d.id != log_id:
                    continue
                quiet_until = self.clock() + PAUSE_S
                if d.count and first <= d.ofs < stop:
                    got[d.ofs] = bytes(d.data[:d.count])
                if d.count == 0 or d.ofs + d.count >= stop:
                    return

    def end(self) -> None:
        self.link.send(mavlink.MAVLink_log_request_end_message(*self.target))


def _holes(got: dict[int, bytes], start: int, end: int) -> list[tuple[int, int]]:
    """The runs of [start, end) no piece in ``got`` covers (pieces are 90-byte bins from
    ``start``)."""
    holes: list[tuple[int, int]] = []
    offset = start
    while offset < end:
        piece = got.get(offset)
        if piece:
            offset += len(piece)
            continue
        hole_start = offset
        while offset < end and offset not in got:
            offset += LOG_DATA_BYTES
        holes.append((hole_start, min(offset, end)))
    return holes


def ftp_log_files(ftp: FtpClient) -> list[tuple[str, DirectoryEntry]]:
    """The logs under the vehicle's log folder, as (path, entry); empty when it serves none."""
    for root in LOG_ROOTS:
        try:
            folders = ftp.list_directory(root)
        except FtpError:
            continue
        files = []
        for folder in folders:
            if not folder.is_dir:
                if folder.name.endswith(".ulg"):
                    files.append((f"{root}/{folder.name}", folder))
                continue
            try:
                for entry in ftp.list_directory(f"{root}/{folder.name}"):
                    if not entry.is_dir and entry.name.endswith(".ulg"):
                        files.append((f"{root}/{folder.name}/{entry.name}", entry))
            except FtpError:
                continue
        return files
    return []


def match_ftp(entries: list[LogEntry], files: list[tuple[str, DirectoryEntry]]
              ) -> list[LogEntry]:
    """The entries with the FTP path of the file of the same size (a log's size is its
    name's best witness: LOG_ENTRY has no name), when exactly one file has it."""
    out = []
    for entry in entries:
        same = [path for path, f in files if f.size == entry.size]
        out.append(LogEntry(entry.id, entry.time_utc, entry.size,
                            same[0] if len(same) == 1 else None))
    return out


def part_path(folder: Path, entry: LogEntry) -> Path:
    return folder / (entry.file_name + ".part")


def resume_offset(folder: Path, entry: LogEntry) -> int:
    """Where a download of ``entry`` into ``folder`` goes on from: its ``.part`` file's
    size (0 when there is none, or one larger than the log)."""
    part = part_path(folder, entry)
    size = part.stat().st_size if part.is_file() else 0
    return size if size <= entry.size else 0


def is_ulog(path: Path) -> bool:
    """ULog's magic at the start of the file (``ULog`` 0x01 0x12 0x35)."""
    with path.open("rb") as f:
        return f.read(7) == b"ULog\x01\x12\x35"

