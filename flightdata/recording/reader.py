"""Reading recordings back, whole or cut off (a recorder killed, a disk full, a copy cut short).

A complete file ends with a summary and a footer; a cut-off one has neither, and mcap's
``make_reader`` / ``SeekingReader`` read nothing from it (they start from the footer). So every
file is read here in one pass from the start with ``NonSeekingReader.iter_messages(
log_time_order=False)``, which yields the messages in the order they were written (the order
of arrival, which the raw channel needs) and, on a cut-off file, every message up to the last
complete chunk before it raises (``EndOfFile``, ``struct.error``, a decompression error...).
That error is caught and reported in :class:`RecordingInfo` (and a
:class:`RecordingCutWarning`): where the last complete chunk ends and, from a second,
records-only pass (NonSeekingReader shows only messages), how many bytes at the end make no
complete record. A recorder killed between two writes leaves 0 such bytes: what it lost is the
chunk it still held in memory.

:func:`redecode_raw` feeds the ``/mavlink/raw`` channel back through pymavlink's parser, so a
recording can be decoded again (by a newer dialect, say) exactly as the ground station saw it.
"""

from __future__ import annotations

import json
import os
import struct
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.records import Chunk, Metadata
from mcap.stream_reader import StreamReader

from flightdata.recording.writer import METADATA_NAME, RAW_TOPIC

try:
    from zstandard import ZstdError
except ImportError:  # pragma: no cover - zstandard comes with mcap's zstd support
    ZstdError = ValueError  # type: ignore[assignment,misc]

# What the mcap readers raise where a file is cut or damaged.
_CUT_ERRORS = (McapError, struct.error, ZstdError, ValueError, EOFError, RuntimeError)


class RecordingCutWarning(UserWarning):
    """The file has no footer (cut off or damaged): it was read up to its last complete chunk."""


@dataclass
class RecordingInfo:
    """What reading a file found. Filled in as the file is read; final once it is read."""

    path: Path
    size_bytes: int = 0
    complete: bool = False  # the footer was reached
    messages_end: int = 0  # end of the last chunk whose messages were read
    records_end: int = 0  # end of the last complete record of any kind (cut-off files)
    messages: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    error: str | None = None  # what stopped the reading of a cut-off or damaged file
    bad_payloads: int = 0  # JSON messages that did not parse (yielded as bytes)

    @property
    def bytes_unread(self) -> int:
        """Bytes at the end that do not make a complete record: the cut went through them.

        0 for a complete file, and for a recorder killed between two writes (what it lost was
        the chunk still in memory, never written).
        """
        return 0 if self.complete else max(self.size_bytes - self.records_end, 0)

    def describe(self) -> str:
        if self.complete:
            return f"{self.path}: complete, {self.messages} messages"
        return (f"{self.path}: no footer, cut off or not finished ({self.error}); read "
                f"{self.messages} messages, up to the last complete chunk ending at byte "
                f"{self.messages_end} of {self.size_bytes}; {self.bytes_unread} bytes of an "
                "incomplete record at the end not read")


@dataclass(frozen=True, slots=True)
class Record:
    """One message of a recording. ``payload``: bytes for ``/mavlink/raw``, else a dict."""

    topic: str
    log_time_ns: int
    payload: Any
    sequence: int
    channel_metadata: dict[str, str]

    @property
    def link(self) -> str:
        return self.channel_metadata.get("link", "")


class _CountingStream:
    """The file as mcap's stream reader sees it, counting the bytes it has consumed."""

    def __init__(self, raw: IO[bytes]):
        self._raw = raw
        self.count = 0

    def read(self, size: int = -1) -> bytes:
        data = self._raw.read(size)
        self.count += len(data)
        return data


class RecordingReader:
    """One pass over one file; :attr:`info` tells what was found (final after the pass)."""

    def __init__(self, path: Path | str, *, warn: bool = True):
        self.path = Path(path)
        self.warn = warn
        self.info = RecordingInfo(self.path)

    def __iter__(self) -> Iterator[Record]:
        return self.records()

    def records(self, topics: Iterable[str] | None = None) -> Iterator[Record]:
        info = RecordingInfo(self.path)
        self.info = info
        info.metadata = read_metadata(self.path)
        wanted = set(topics) if topics is not None else None
        with open(self.path, "rb") as f:
            info.size_bytes = os.fstat(f.fileno()).st_size
            stream = _CountingStream(f)
            messages = NonSeekingReader(stream).iter_messages(log_time_order=False)
            loads = json.loads
            while True:
                try:
                    _schema, channel, message = next(messages)
                except StopIteration:
                    info.complete = True
                    info.messages_end = info.records_end = stream.count
                    break
                except _CUT_ERRORS as exc:
                    info.error = f"{type(exc).__name__}: {exc}" if str(exc) else \
                        type(exc).__name__
                    break
                # A chunk's messages come out once the whole chunk is read: here the stream
                # stands at the end of this message's chunk.
                info.messages_end = stream.count
                topic = channel.topic
                info.messages += 1
                info.topics[topic] = info.topics.get(topic, 0) + 1
                if wanted is not None and topic not in wanted:
                    continue
                payload: Any = message.data
                if channel.message_encoding == "json":
                    try:
                        payload = loads(payload)
                    except ValueError:
                        info.bad_payloads += 1
                yield Record(topic, message.log_time, payload, message.sequence,
                             channel.metadata)
        if not info.complete:
            info.records_end = max(_last_complete_record_end(self.path), info.messages_end)
        if not info.complete and self.warn:
            warnings.warn(RecordingCutWarning(info.describe()), stacklevel=2)


def _last_complete_record_end(path: Path) -> int:
    """Where the last complete record of a cut-off file ends (a second pass, records only:
    NonSeekingReader shows only messages, so it cannot tell where the cut really is)."""
    with open(path, "rb") as f:
        stream = _CountingStream(f)
        end = 0
        try:
            for _record in StreamReader(stream, emit_chunks=True).records:
                end = stream.count
        except _CUT_ERRORS:
            pass
    return end


def read_recording(path: Path | str) -> Iterator[tuple[str, int, Any]]:
    """``(topic, log_time_ns, payload)`` for each message, in the order written.

    ``payload``: the raw bytes for ``/mavlink/raw``, the parsed dict for JSON topics. A cut-off
    file yields everything up to its last complete chunk, then warns
    (:class:`RecordingCutWarning`) with the number of bytes not read; use
    :class:`RecordingReader` for that as data.
    """
    for record in RecordingReader(path).records():
        yield record.topic, record.log_time_ns, record.payload


def scan_recording(path: Path | str) -> RecordingInfo:
    """Read the whole file; what was found (no warning: the info says it)."""
    reader = RecordingReader(path, warn=False)
    for _ in reader.records():
        pass
    return reader.info


def read_metadata(path: Path | str) -> dict[str, dict[str, str]]:
    """The metadata records by name (``aliv``: software, connection, airframe...).

    The recorder writes them right after the header, so this stops at the first chunk and
    works on cut-off files too.
    """
    found: dict[str, dict[str, str]] = {}
    try:
        with open(path, "rb") as f:
            for record in StreamReader(f, emit_chunks=True).records:
                if isinstance(record, Metadata):
                    found[record.name] = dict(record.metadata)
                elif isinstance(record, Chunk):
                    break
    except _CUT_ERRORS:
        pass
    return found


def aliv_metadata(path: Path | str) -> dict[str, str]:
    """The recorder's ``aliv`` metadata record of ``path`` (empty if none)."""
    return read_metadata(path).get(METADATA_NAME, {})


def redecode_raw(paths: Path | str | Iterable[Path | str], *, include_bad: bool = False
                 ) -> Iterator[Any]:
    """The pymavlink messages decoded again from ``/mavlink/raw``, in order of arrival.

    One parser per link, kept across the files given (rotated parts of one session, oldest
    first), so a frame split between two reads or two files decodes. Parsing is robust, as on
    the live link: bad bytes become ``BAD_DATA`` messages, left out unless ``include_bad``.
    Each message's ``_timestamp`` is its arrival time (seconds), as pymavlink's logs have it.
    """
    os.environ.setdefault("MAVLINK20", "1")  # as groundstation.link.protocol: before pymavlink
    from pymavlink.dialects.v20 import common

    from flightdata.mavlink.dialect import follow_heartbeat
    from flightdata.mavlink.framing import FrameReader

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    readers: dict[str, Any] = {}
    for path in paths:
        for record in RecordingReader(path).records(topics=(RAW_TOPIC,)):
            reader = readers.get(record.link)
            if reader is None:  # the station's splitter, frames kept across reads
                parser = common.MAVLink(None)
                parser.robust_parsing = True
                reader = readers[record.link] = FrameReader(parser, datagrams=False)
            decoded = reader.split(record.payload)
            if not decoded:
                continue
            stamp = record.log_time_ns / 1e9
            for msg in decoded:
                if not include_bad and msg.get_type() == "BAD_DATA":
                    continue
                follow_heartbeat(reader.parser, msg)  # ArduPilot: ardupilotmega, as the station
                msg._timestamp = stamp
                yield msg
