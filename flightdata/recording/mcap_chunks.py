"""A chunked MCAP writer for the recorder's hot path, on the mcap library's own records.

Why not ``mcap.writer.Writer``: its ``add_message`` builds a ``Message`` dataclass, writes it
field by field through a ``BytesIO`` and updates the statistics per message, and at the end of
each chunk writes the message index one 8-byte integer at a time; on the ground station's
receive path that was most of the recording's cost. Here a message is one ``struct`` pack
appended to the open chunk's ``bytearray`` plus two integers on its channel's index list; the
per-channel counts, the time range and the index records are computed once per chunk.

Everything else (header, schemas, channels, metadata, chunk, chunk index, statistics, summary
offsets, footer) is serialised by the mcap library's record classes, laid out as its Writer
lays them out: the same readers read both. One difference, for crash safety: a chunk and its
message indexes go to the sink in one ``write`` call, so a killed process leaves either the
whole chunk or none of it.

Not thread-safe; one writer per file.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping
from typing import Protocol

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

try:
    import zstandard
except ImportError:  # pragma: no cover - a dependency of mcap's zstd support
    zstandard = None  # type: ignore[assignment]
try:
    import lz4.frame as lz4_frame
except ImportError:  # pragma: no cover - optional
    lz4_frame = None  # type: ignore[assignment]

# opcode, record length, channel id, sequence, log time, publish time (the MCAP spec's Message)
_MESSAGE_HEAD = struct.Struct("<BQHIQQ").pack
_MESSAGE_FIXED = 2 + 4 + 8 + 8
# opcode, record length, channel id, byte length of the (time, offset) pairs
_INDEX_HEAD = struct.Struct("<BQHI").pack
_FOOTER_HEAD = struct.Struct("<BQQQ").pack

#: The compression names MCAP uses in Chunk records ("" is none).
COMPRESSIONS = ("zstd", "lz4", "")
#: zstd's level for the chunks (see ChunkWriter)
ZSTD_LEVEL = 1


class Sink(Protocol):
    """Where the bytes go (the recorder's unbuffered file descriptor)."""

    def write(self, data: bytes | bytearray | memoryview) -> int: ...


class ChunkWriter:
    """Writes one MCAP file to ``sink``: records as ``mcap.writer.Writer`` does, messages fast.

    ``chunk_bytes``: a chunk ends once its uncompressed records exceed this, or at
    :meth:`flush`. ``compression``: one of :data:`COMPRESSIONS`; ``zstd_level``: zstd's
    (the library Writer's is 3, zstd's default). The call signatures are the
    library Writer's, for the calls the recorder makes.
    """

    def __init__(self, sink: Sink, chunk_bytes: int, compression: str = "zstd",
                 zstd_level: int = ZSTD_LEVEL) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression {compression!r}: expected one of {COMPRESSIONS}")
        if compression == "zstd" and zstandard is None:  # pragma: no cover - environment
            raise ValueError("zstd compression needs the zstandard package")
        if compression == "lz4" and lz4_frame is None:  # pragma: no cover - environment
            raise ValueError("lz4 compression needs the lz4 package")
        # zstd's level 1, one compressor for the file: half the time of the module's
        # compress() (level 3, a compressor each call) for chunks about 5 % larger, on the
        # receive path, which writes a chunk a second or more
        self._zstd = (zstandard.ZstdCompressor(level=zstd_level) if compression == "zstd"
                      else None)
        self._sink = sink
        self._position = 0  # bytes handed to the sink
        self._chunk_bytes = chunk_bytes
        self._compression = compression
        self._records = bytearray()  # the open chunk's uncompressed records
        self._index: dict[int, list[int]] = {}  # channel -> [t0, offset0, t1, offset1, ...]
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._channel_counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._finished = False

    # --- the hot path -------------------------------------------------------------------
    def add_message(self, channel_id: int, log_time: int, data: bytes | bytearray | memoryview,
                    publish_time: int, sequence: int = 0) -> None:
        """One message into the open chunk (the chunk is written once it is full)."""
        records = self._records
        entries = self._index.get(channel_id)
        if entries is None:
            entries = self._index[channel_id] = []
        entries += (log_time, len(records))
        records += _MESSAGE_HEAD(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id,
                                 sequence, log_time, publish_time)
        records += data
        if len(records) > self._chunk_bytes:
            self._end_chunk()

    def add_messages(self, channel_id: int, log_times: list[int],
                     datas: list[bytes | bytearray | memoryview], first_sequence: int,
                     start: int = 0) -> int:
        """Messages ``start``.. of one channel into the open chunk, message k with sequence
        ``first_sequence + k - start``, up to the one that fills the chunk: that chunk is
        left to :meth:`flush` (see :attr:`full`). Returns how many were added."""
        records = self._records
        entries = self._index.get(channel_id)
        if entries is None:
            entries = self._index[channel_id] = []
        head, opcode, limit = _MESSAGE_HEAD, Opcode.MESSAGE, self._chunk_bytes
        sequence = first_sequence
        for k in range(start, len(datas)):
            data, log_time = datas[k], log_times[k]
            entries += (log_time, len(records))
            records += head(opcode, _MESSAGE_FIXED + len(data), channel_id,
                            sequence & 0xFFFFFFFF, log_time, log_time)
            records += data
            sequence += 1
            if len(records) > limit:
                break
        return sequence - first_sequence

    @property
    def full(self) -> bool:
        """The open chunk holds more than ``chunk_bytes``: :meth:`flush` it."""
        return len(self._records) > self._chunk_bytes

    # --- records outside the hot path ---------------------------------------------------
    def start(self, profile: str = "", library: str = "") -> None:
        builder = RecordBuilder()
        Header(profile, library).write(builder)
        self._write(MCAP0_MAGIC + builder.end())

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        schema = Schema(id=schema_id, data=data, encoding=encoding, name=name)
        self._schemas[schema_id] = schema
        self._into_chunk(schema)
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] | None = None) -> int:
        channel_id = len(self._channels) + 1
        channel = Channel(id=channel_id, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels[channel_id] = channel
        self._into_chunk(channel)
        return channel_id

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record, straight to the file (outside any chunk), indexed."""
        builder = RecordBuilder()
        Metadata(name=name, metadata=dict(data)).write(builder)
        record = builder.end()
        self._metadata_indexes.append(MetadataIndex(offset=self._position,
                                                    length=len(record), name=name))
        self._write(record)

    def flush(self) -> None:
        """End the open chunk now (nothing is written when it holds no message)."""
        self._end_chunk()

    def finish(self) -> None:
        """The last chunk, the data end, the summary and the footer. Idempotent."""
        if self._finished:
            return
        self._finished = True
        self._end_chunk()
        builder = RecordBuilder()
        DataEnd(0).write(builder)
        self._write(builder.end())
        summary_start = self._position
        summary = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records: list) -> None:
            start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=summary.count - start))

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [self._statistics()])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(data)
        crc = zlib.crc32(_FOOTER_HEAD(Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                      summary_offset_start), crc)
        footer = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
               summary_crc=crc).write(footer)
        self._write(data + footer.end() + MCAP0_MAGIC)

    # --- internals ----------------------------------------------------------------------
    def _into_chunk(self, record: Schema | Channel) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self._records += builder.end()
        if len(self._records) > self._chunk_bytes:
            self._end_chunk()

    def _end_chunk(self) -> None:
        index = self._index
        if not index:  # no message: schemas and channels wait for the next chunk
            return
        raw = bytes(self._records)
        self._records = bytearray()
        self._index = {}
        start_time = min(min(entries[0::2]) for entries in index.values())
        end_time = max(max(entries[0::2]) for entries in index.values())
        if self._zstd is not None:
            compressed = self._zstd.compress(raw)
        elif self._compression == "lz4":
            compressed = lz4_frame.compress(raw)
        else:
            compressed = raw
        builder = RecordBuilder()
        Chunk(compression=self._compression, data=compressed, message_start_time=start_time,
              message_end_time=end_time, uncompressed_crc=zlib.crc32(raw),
              uncompressed_size=len(raw)).write(builder)
        chunk_record = builder.end()
        chunk_start = self._position
        index_start = chunk_start + len(chunk_record)
        parts = [chunk_record]
        offsets: dict[int, int] = {}
        index_length = 0
        counts = self._channel_counts
        messages = 0
        for channel_id, entries in index.items():
            offsets[channel_id] = index_start + index_length
            pairs = len(entries) // 2
            body = struct.pack(f"<{len(entries)}Q", *entries)
            parts.append(_INDEX_HEAD(Opcode.MESSAGE_INDEX, 2 + 4 + len(body), channel_id,
                                     len(body)))
            parts.append(body)
            index_length += 1 + 8 + 2 + 4 + len(body)
            counts[channel_id] = counts.get(channel_id, 0) + pairs
            messages += pairs
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start_time, message_end_time=end_time,
            chunk_start_offset=chunk_start, chunk_length=len(chunk_record),
            message_index_offsets=offsets, message_index_length=index_length,
            compression=self._compression, compressed_size=len(compressed),
            uncompressed_size=len(raw)))
        if self._message_count == 0:
            self._start_time, self._end_time = start_time, end_time
        else:
            self._start_time = min(self._start_time, start_time)
            self._end_time = max(self._end_time, end_time)
        self._message_count += messages
        self._write(b"".join(parts))  # one write: the chunk arrives whole or not at all

    def _statistics(self) -> Statistics:
        return Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts=dict(self._channel_counts),
            chunk_count=len(self._chunk_indexes), message_count=self._message_count,
            message_end_time=self._end_time, message_start_time=self._start_time,
            metadata_count=len(self._metadata_indexes), schema_count=len(self._schemas))

    def _write(self, data: bytes | bytearray) -> None:
        self._sink.write(data)
        self._position += len(data)
