"""Crash-safe MCAP recording of everything the ground station receives.

One :class:`Recorder` per ground-station session. It writes, as things arrive:

- ``/mavlink/raw``: the MAVLink bytes exactly as received (message encoding ``mavlink``, no
  schema), one channel per link (channel metadata ``link``). Feeding one channel's messages to a
  MAVLink parser in order re-decodes the session losslessly, bad bytes included
  (:func:`flightdata.recording.reader.redecode_raw`).
- ``/mavlink/<MSG_TYPE>``: each decoded message as JSON, its fields plus ``_sysid`` and
  ``_compid``, with a jsonschema made from pymavlink's definition of the message (C types as
  JSON types and ranges, arrays, units, enums); a type pymavlink does not know gets a schema
  inferred from its first message.
- ``/events``: link events as JSON (``{"kind": "link_lost", ...details}``).
- ``/tf`` (``foxglove.FrameTransform``) and ``/pose`` (``foxglove.PoseInFrame``), so that
  Foxglove shows the vehicle in its 3D panel.

The JSON and the ``/mavlink/<MSG_TYPE>`` schemas follow
:mod:`flightdata.recording.json_encoding` (its module doc has the rules).

Frames for Foxglove. MAVLink positions are NED (x north, y east, z down) and attitudes rotate
the body frame FRD (x forward, y right, z down) into NED. Foxglove's 3D panel wants z up, so
both are turned 180 degrees about their x axis: the parent frame ``world`` is **x north,
y west, z up** and the child frame ``base_link_<sysid>`` is **x forward, y left, z up** (ROS's
body convention). Then a position (n, e, d) is (n, -e, -d) and a quaternion (w, x, y, z) is
(w, x, -y, -z). North stays the x axis, so plots of x agree with NED plots.

Crash safety: the chunk writer (:mod:`flightdata.recording.mcap_chunks`, the mcap library's
records with a fast message path) keeps the open chunk in memory and writes a chunk only when
it is full or at the end, so a killed process loses the open chunk. Every write call here ends
the open chunk once it is older than ``max_chunk_age_s`` (``ChunkWriter.flush()``), and the
writer writes each chunk with its message indexes in one call straight to the file descriptor
(no user-space buffer), so a SIGKILL loses at most
``max_chunk_age_s`` plus one message interval. ``os.fsync`` (at most every
``fsync_interval_s``, about 0.3 ms a call here) covers a power cut or an OS crash as well. When
the link goes quiet, call :meth:`Recorder.poll` from the idle loop so that the last chunk does
not wait for the next message.

A cut-off file (no summary, no footer) reads back up to its last complete chunk with
:mod:`flightdata.recording.reader`. The recorder is not thread-safe: call it from one
thread. :class:`flightdata.recording.process.RecorderProcess` runs it in a writer process
(the same files), so that the receive path only hands over bytes.
"""

from __future__ import annotations

import contextlib
import errno
import math
import operator
import os
import time
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata as _importlib_metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from mcap.writer import LIBRARY_IDENTIFIER

from analysis.model.frames import ned_to_flu_scalar, quaternion_ned_to_flu_scalar
from flightdata.recording.json_encoding import (
    JSON_SCHEMA_DIALECT,
    mavlink_json_schema,
    safe_str,
    to_json,
)
from flightdata.recording.mcap_chunks import ChunkWriter

if TYPE_CHECKING:  # the dialect's import registers PX4's messages: not needed to write
    from flightdata.mavlink.dialect import MavlinkMessage

RAW_TOPIC = "/mavlink/raw"
RAW_ENCODING = "mavlink"
MESSAGE_TOPIC_PREFIX = "/mavlink/"
EVENTS_TOPIC = "/events"
#: PX4's event definitions the live station read the vehicle's events with (libevents' JSON),
#: so that a replay reads them the same way
EVENT_DEFINITIONS_TOPIC = "/px4/event_definitions"
EVENT_DEFINITIONS_SCHEMA = {"type": "object", "description": "PX4's event definitions "
                            "(libevents' JSON, all_events.json) the station read the events "
                            "with", "properties": {"source": {"type": "string"},
                                                   "definitions": {"type": "object"}}}
TF_TOPIC = "/tf"
POSE_TOPIC = "/pose"
WORLD_FRAME = "world"
BODY_FRAME_PREFIX = "base_link_"
METADATA_NAME = "aliv"
PROFILE = ""  # no MCAP profile: the channels use the well-known "json" encoding and our own one

_U64_MAX = 2**64 - 1
_COMPRESSION = {"zstd": "zstd", "lz4": "lz4", "none": ""}  # config name -> MCAP's name


def _software_version() -> str:
    try:
        return _importlib_metadata.version("aliv")
    except _importlib_metadata.PackageNotFoundError:  # pragma: no cover - not installed
        return "unknown"


SOFTWARE_VERSION = _software_version()


class RecordingError(Exception):
    """Recording stopped: the file could not be created or written (disk full, I/O error).

    Raised once, by the call that met the error; later calls are dropped silently (counted in
    :attr:`Recorder.dropped`). What was written before stays readable up to its last complete
    chunk.
    """

    def __init__(self, path: Path | None, message: str):
        super().__init__(message)
        self.path = path


# --- configuration ------------------------------------------------------------------------
@dataclass(frozen=True)
class RecorderConfig:
    """How a :class:`Recorder` writes its files (see :class:`Recorder` for each field)."""

    rotate_bytes: int = 256 * 2**20
    max_chunk_age_s: float = 1.0
    chunk_bytes: int = 256 * 1024
    prefix: str = "aliv"
    compression: str = "zstd"
    fsync_interval_s: float | None = 1.0
    metadata: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.compression not in _COMPRESSION:
            raise ValueError(f"compression {self.compression!r}: expected one of "
                             f"{', '.join(_COMPRESSION)}")
        if not self.rotate_bytes > 0 or not self.chunk_bytes > 0:
            raise ValueError("rotate_bytes and chunk_bytes must be positive")
        if not self.max_chunk_age_s >= 0:
            raise ValueError("max_chunk_age_s must be >= 0")
        if self.fsync_interval_s is not None and not self.fsync_interval_s >= 0:
            raise ValueError("fsync_interval_s must be >= 0 or None")
        if not self.prefix or any(c in self.prefix for c in "/\\\0"):
            raise ValueError(f"prefix {self.prefix!r}: must be a non-empty file name part")


# --- the fixed channels' schemas ----------------------------------------------------------
_TIME_SCHEMA = {
    "type": "object", "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0},
                   "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
}


def _vector3_schema(description: str) -> dict[str, Any]:
    return {"title": "foxglove.Vector3", "description": description, "type": "object",
            "properties": {a: {"type": "number", "description": f"{a} coordinate length"}
                           for a in "xyz"},
            "required": ["x", "y", "z"]}


def _quaternion_schema(description: str) -> dict[str, Any]:
    return {"title": "foxglove.Quaternion", "description": description, "type": "object",
            "properties": {a: {"type": "number", "description": f"{a} value"} for a in "xyzw"},
            "required": ["x", "y", "z", "w"]}


# Foxglove's published JSON schemas (foxglove/schemas, schemas/jsonschema/*.json), without the
# optional message_id / lineage fields of PoseInFrame.
FRAME_TRANSFORM_SCHEMA: dict[str, Any] = {
    "title": "foxglove.FrameTransform",
    "description": "A transform between two reference frames in 3D space",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME_SCHEMA, "description": "Timestamp of transform"},
        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
        "translation": _vector3_schema("Translation component of the transform"),
        "rotation": _quaternion_schema("Rotation component of the transform"),
    },
    "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
}
POSE_IN_FRAME_SCHEMA: dict[str, Any] = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME_SCHEMA, "description": "Timestamp of pose"},
        "frame_id": {"type": "string",
                     "description": "Frame of reference for pose position and orientation"},
        "pose": {
            "title": "foxglove.Pose", "description": "Pose in 3D space", "type": "object",
            "properties": {
                "position": _vector3_schema("Point denoting position in 3D space"),
                "orientation": _quaternion_schema("Quaternion denoting orientation in 3D space"),
            },
            "required": ["position", "orientation"],
        },
    },
    "required": ["timestamp", "frame_id", "pose"],
}
EVENT_SCHEMA: dict[str, Any] = {
    "$schema": JSON_SCHEMA_DIALECT,
    "title": "aliv.Event",
    "description": "A link event seen by the ground station; its details are further fields",
    "type": "object",
    "properties": {"kind": {"type": "string", "description": (
        "link_lost, link_regained, vehicle_rebooted, new_vehicle, bad_frame, ...")}},
    "required": ["kind"],
}
RAW_CHANNEL_METADATA = {
    "format": "MAVLink v1/v2 bytes exactly as received, in order: feed them to a MAVLink "
              "parser (common dialect) to decode",
    "dialect": "common",
}


# --- the file -------------------------------------------------------------------------------
_write_fd = os.write  # module level, so that a test can make the disk "fill up"


class _FileSink:
    """The stream the chunk writer writes to: straight to the file descriptor.

    No user-space buffer, so a chunk the writer has handed over is in the OS as soon as it is
    written (a SIGKILL cannot lose it); short writes are completed; the position is counted
    here, so ``tell()`` is free.
    """

    def __init__(self, fd: int):
        self.fd = fd
        self.position = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        total = len(view)
        while view:
            written = _write_fd(self.fd, view)
            if written <= 0:  # pragma: no cover - a regular file does not do this
                raise OSError(errno.EIO, "write returned 0")
            self.position += written
            view = view[written:]
        return total

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        """Nothing is buffered here (fsync is the Recorder's decision)."""


def _utc_stamp() -> str:
    return time.strftime("%Y-%m-%dT%H-%M-%SZ", time.gmtime())


def _create_exclusive(folder: Path, prefix: str) -> tuple[Path, int]:
    """A new file ``<prefix>-<UTC start>.mcap``; ``_001``, ``_002``... if the name is taken.

    O_EXCL makes the name ours even against another recorder in the same folder; the suffixes
    sort after the plain name, so the names sort in start order.
    """
    stamp = _utc_stamp()
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    for index in range(100000):
        name = f"{prefix}-{stamp}.mcap" if index == 0 else f"{prefix}-{stamp}_{index:03d}.mcap"
        path = folder / name
        try:
            return path, os.open(path, flags, 0o644)
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free file name", str(folder))


def _clean_time(value: Any) -> int:
    """A log time the MCAP file can hold (uint64 ns), whatever the caller passed."""
    try:
        t = int(value)
    except (TypeError, ValueError, OverflowError):
        return time.time_ns()
    return min(max(t, 0), _U64_MAX)


def _as_bytes(data: Any) -> bytes | bytearray | memoryview:
    if isinstance(data, (bytes, bytearray, memoryview)):
        return data
    if isinstance(data, str):
        return data.encode("utf-8", "surrogateescape")
    try:
        return bytes(data)
    except Exception:
        return safe_str(data).encode("utf-8", "replace")


def _oserror_text(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    return str(exc) or type(exc).__name__


class Recorder:
    """Records everything received from MAVLink links into MCAP files in ``folder``.

    Files are named by their UTC start, ``<prefix>-2026-12-14T16-30-05Z.mcap`` (``_001``... when
    taken), and rotated once a file reaches ``rotate_bytes`` (it ends at most one chunk plus its
    summary beyond that); rotation happens between two messages, so none is lost, and the new
    file repeats the schemas and channels it uses and the metadata. Each file starts with an
    MCAP metadata record ``aliv``: the caller's ``metadata`` plus ``aliv_version``,
    ``file_index``, ``started_utc`` and ``previous_file``.

    Chunks end when they reach ``chunk_bytes`` (compression works per chunk) or, at the next
    call, when older than ``max_chunk_age_s``; fsync at most every ``fsync_interval_s``
    (None: never, 0: every chunk). See the module doc for the topics and the rules.
    """

    def __init__(self, folder: Path | str, *, rotate_bytes: int = 256 * 2**20,
                 max_chunk_age_s: float = 1.0, chunk_bytes: int = 256 * 1024,
                 prefix: str = "aliv", compression: str = "zstd",
                 metadata: Mapping[str, Any] | None = None,
                 fsync_interval_s: float | None = 1.0):
        meta = dict(metadata or {})
        config = RecorderConfig(rotate_bytes=rotate_bytes, max_chunk_age_s=max_chunk_age_s,
                                chunk_bytes=chunk_bytes, prefix=prefix,
                                compression=compression, fsync_interval_s=fsync_interval_s,
                                metadata=meta)
        self._setup(Path(folder), config)

    @classmethod
    def from_config(cls, folder: Path | str, config: RecorderConfig) -> Recorder:
        self = cls.__new__(cls)
        self._setup(Path(folder), config)
        return self

    def _setup(self, folder: Path, config: RecorderConfig) -> None:
        self.folder = folder
        self.config = config
        self.paths: list[Path] = []
        self.message_count = 0  # messages written, all files
        self.dropped = 0  # calls after close() or after a RecordingError
        self.skipped_poses = 0  # poses with non-finite values or a zero quaternion
        self.error: BaseException | None = None
        self._closed = False
        self._dead = True  # until a file is open
        self._seq = 0
        #: by message type, for all files: msg -> {field: value}
        self._field_getters: dict[str, Callable[[Any], dict[str, Any]]] = {}
        self._max_age_ns = int(config.max_chunk_age_s * 1e9)
        self._fsync_ns = (None if config.fsync_interval_s is None
                          else int(config.fsync_interval_s * 1e9))
        self._compression = _COMPRESSION[config.compression]
        self.path: Path = folder
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            self._fail(exc, "creating the folder")
        self._open_file(previous=None)

    # --- public API -------------------------------------------------------------------------
    def raw(self, log_time_ns: int, data: bytes, link: str = "") -> None:
        """The bytes exactly as received on ``link`` (one read or datagram)."""
        if self._dead:
            self.dropped += 1
            return
        channel_id = self._raw_channels.get(link)
        if channel_id is None:
            channel_id = self._register_raw(link)
        if data.__class__ is not bytes:
            data = _as_bytes(data)
        self._put(channel_id, log_time_ns, data)

    def raw_chunks(self, log_times_ns: Sequence[int], chunks: Sequence[bytes], link: str = ""
                   ) -> None:
        """Chunks as received on ``link``, in order, chunk i at ``log_times_ns[i]``: what
        :meth:`raw` of each records, in one call. The station hands over a poll's backlog so
        (up to 256 chunks); a call chain per chunk was a third of the recording's cost. The
        open chunk's age is checked once, after them."""
        if len(log_times_ns) != len(chunks):
            raise ValueError(f"{len(chunks)} chunks, {len(log_times_ns)} times")
        times = [t if t.__class__ is int and 0 <= t <= _U64_MAX else _clean_time(t)
                 for t in log_times_ns]
        datas = [d if d.__class__ is bytes else _as_bytes(d) for d in chunks]
        n = len(datas)
        done = 0  # chunks handed to the writer (the one whose write failed included)
        try:
            while done < n:
                if self._dead:  # as raw() counts each chunk it cannot record
                    self.dropped += n - done
                    return
                # looked up again after each chunk written: it may rotate the file
                channel_id = self._raw_channels.get(link) or self._register_raw(link)
                added = self._writer.add_messages(channel_id, times, datas, self._seq, done)
                self._seq = (self._seq + added) & 0xFFFFFFFF
                done += added
                if not self._writer.full:
                    self.message_count += added
                    continue
                self.message_count += added - 1  # the last one's write may fail, as raw()'s
                try:
                    self._writer.flush()
                except OSError as exc:
                    self._fail(exc, "writing")
                self.message_count += 1
                self._chunk_written(self._sink.position, force_sync=False)
        except RecordingError:  # the chunks after the one that failed, as raw() counts them
            self.dropped += n - done
            raise
        if not self._dead:
            self._check_age()

    def message(self, log_time_ns: int, msg_type: str, fields: Mapping[str, Any], sysid: int,
                compid: int) -> None:
        """A decoded message: its fields (``msg.to_dict()`` will do) as JSON."""
        if self._dead:
            self.dropped += 1
            return
        channel_id = self._message_channels.get(msg_type)
        if channel_id is None:
            channel_id = self._register_message(msg_type, fields)
        try:
            payload = {**fields, "_sysid": sysid, "_compid": compid}
        except TypeError:  # not a mapping
            payload = {"_value": fields, "_sysid": sysid, "_compid": compid}
        payload.pop("mavpackettype", None)  # pymavlink's to_dict() adds it; it is the topic
        self._put(channel_id, log_time_ns, to_json(payload))

    def mavlink_message(self, log_time_ns: int, msg: MavlinkMessage) -> None:
        """A decoded pymavlink message: the same record as :meth:`message` with its fields
        (``msg._fieldnames``) and its header's ids (the station's call per message)."""
        if self._dead:
            self.dropped += 1
            return
        msg_type = msg._type
        fields_of = self._field_getters.get(msg_type)
        if fields_of is None:
            fields_of = self._field_getters[msg_type] = _fields_getter(tuple(msg._fieldnames))
        fields = fields_of(msg)
        channel_id = self._message_channels.get(msg_type)
        if channel_id is None:
            channel_id = self._register_message(msg_type, fields)
        header = msg._header
        fields["_sysid"] = header.srcSystem
        fields["_compid"] = header.srcComponent
        self._put(channel_id, log_time_ns, to_json(fields))

    def event(self, log_time_ns: int, kind: str, **details: object) -> None:
        """A link event (``link_lost``, ``vehicle_rebooted``, ``bad_frame``...) with details."""
        if self._dead:
            self.dropped += 1
            return
        if self._events_channel == 0:
            self._events_channel = self._register_json(EVENTS_TOPIC, "aliv.Event", EVENT_SCHEMA)
        self._put(self._events_channel, log_time_ns, to_json({"kind": kind, **details}))

    def json_message(self, log_time_ns: int, topic: str, schema_name: str,
                     schema: Mapping[str, Any], payload: object) -> None:
        """``payload`` as JSON on a channel of its own: ``topic``, with the jsonschema
        ``schema`` named ``schema_name`` (registered in each file on first use)."""
        if self._dead:
            self.dropped += 1
            return
        channel_id = self._json_channels.get(topic)
        if channel_id is None:
            channel_id = self._json_channels[topic] = self._register_json(
                topic, schema_name, schema)
        self._put(channel_id, log_time_ns, to_json(payload))

    def pose(self, log_time_ns: int, sysid: int, position_ned_m: object,
             quaternion_wxyz_body_to_ned: object) -> None:
        """Vehicle ``sysid``'s pose, as ``/tf`` and ``/pose`` in the ``world`` frame.

        A pose with a non-finite value or a zero quaternion is skipped (counted in
        :attr:`skipped_poses`): Foxglove could not draw it. The quaternion is normalised.
        """
        if self._dead:
            self.dropped += 1
            return
        try:
            n, e, d = map(float, position_ned_m)
            w, x, y, z = map(float, quaternion_wxyz_body_to_ned)
        except (TypeError, ValueError, OverflowError):
            self.skipped_poses += 1
            return
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if not (math.isfinite(n + e + d) and math.isfinite(norm) and norm > 1e-12):
            self.skipped_poses += 1
            return
        if not (log_time_ns.__class__ is int and 0 <= log_time_ns <= _U64_MAX):
            log_time_ns = _clean_time(log_time_ns)
        px, py, pz = ned_to_flu_scalar(n, e, d)  # world: x north, y west, z up
        qw, qx, qy, qz = quaternion_ned_to_flu_scalar(w / norm, x / norm, y / norm, z / norm)
        sec, nsec = divmod(log_time_ns, 1_000_000_000)
        stamp = {"sec": sec, "nsec": nsec}
        position = {"x": px, "y": py, "z": pz}
        rotation = {"x": qx, "y": qy, "z": qz, "w": qw}
        transform = to_json({
            "timestamp": stamp, "parent_frame_id": WORLD_FRAME,
            "child_frame_id": f"{BODY_FRAME_PREFIX}{sysid}",
            "translation": position, "rotation": rotation})
        pose = to_json({"timestamp": stamp, "frame_id": WORLD_FRAME,
                        "pose": {"position": position, "orientation": rotation}})
        # Looked up before each write: the first may rotate the file (new channel ids).
        self._put(self._tf_channel or self._pose_channels()[0], log_time_ns, transform)
        self._put(self._pose_channel or self._pose_channels()[1], log_time_ns, pose)

    def _pose_channels(self) -> tuple[int, int]:
        if self._tf_channel == 0:
            self._tf_channel = self._register_json(TF_TOPIC, "foxglove.FrameTransform",
                                                   FRAME_TRANSFORM_SCHEMA)
            self._pose_channel = self._register_json(POSE_TOPIC, "foxglove.PoseInFrame",
                                                     POSE_IN_FRAME_SCHEMA)
        return self._tf_channel, self._pose_channel

    def flush(self, sync: bool = False) -> None:
        """End the open chunk now (it reaches the file); ``sync``: fsync too."""
        if self._dead:
            return
        self._end_chunk(force_sync=sync)

    def poll(self) -> None:
        """End the open chunk if it is older than ``max_chunk_age_s``: call when idle."""
        if self._dead or self._chunk_t0 == 0:
            return
        if time.monotonic_ns() - self._chunk_t0 >= self._max_age_ns:
            self._end_chunk(force_sync=False)

    def close(self) -> None:
        """Finish the file (last chunk, summary, footer). Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self.error is not None or not hasattr(self, "_writer"):
            return
        self._finish_file()

    def _finish_file(self) -> None:
        """Write the summary and footer, sync, and close the current file."""
        self._dead = True
        try:
            self._writer.finish()
            os.fsync(self._sink.fd)
        except OSError as exc:
            self._fail(exc, "finishing")
        self._close_fd()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    # --- internals --------------------------------------------------------------------------
    def _put(self, channel_id: int, log_time_ns: int, data: bytes | bytearray | memoryview
             ) -> None:
        """Add one message; end the chunk when old; rotate when the file is big."""
        if not (log_time_ns.__class__ is int and 0 <= log_time_ns <= _U64_MAX):
            log_time_ns = _clean_time(log_time_ns)
        seq = self._seq
        self._seq = (seq + 1) & 0xFFFFFFFF
        try:
            self._add_message(channel_id, log_time_ns, data, log_time_ns, seq)
        except OSError as exc:  # the writer wrote a full chunk and the write failed
            self._fail(exc, "writing")
        self.message_count += 1
        position = self._sink.position
        if position != self._position:  # the writer has just written a full chunk
            self._chunk_written(position, force_sync=False)
            return
        self._check_age()

    def _check_age(self) -> None:
        """End the open chunk once it is ``max_chunk_age_s`` old (its age counts from its
        first message)."""
        now = time.monotonic_ns()
        if self._chunk_t0 == 0:
            self._chunk_t0 = now
        elif now - self._chunk_t0 >= self._max_age_ns:
            self._end_chunk(force_sync=False)

    def _end_chunk(self, force_sync: bool) -> None:
        try:
            self._writer.flush()
        except OSError as exc:
            self._fail(exc, "writing")
        self._chunk_written(self._sink.position, force_sync)

    def _chunk_written(self, position: int, force_sync: bool) -> None:
        self._position = position
        self._chunk_t0 = 0
        if self._fsync_ns is not None or force_sync:
            now = time.monotonic_ns()
            if force_sync or now - self._last_fsync >= self._fsync_ns:
                try:
                    os.fsync(self._sink.fd)
                except OSError as exc:
                    self._fail(exc, "fsync")
                self._last_fsync = now
        if position >= self.config.rotate_bytes:
            self._rotate()

    def _rotate(self) -> None:
        previous = self.path
        self._finish_file()
        self._open_file(previous=previous)

    def _open_file(self, previous: Path | None) -> None:
        config = self.config
        try:
            path, fd = _create_exclusive(self.folder, config.prefix)
        except OSError as exc:
            self._fail(exc, "creating a file")
        self.path = path
        self.paths.append(path)
        self._sink = _FileSink(fd)
        self._writer = ChunkWriter(self._sink, chunk_bytes=config.chunk_bytes,
                                   compression=self._compression)
        self._add_message = self._writer.add_message
        # A recorder dropped or left open at interpreter exit still gets its footer.
        self._finalizer = weakref.finalize(self, _finish_quietly, self._writer, fd)
        self._raw_channels: dict[str, int] = {}
        self._message_channels: dict[str, int] = {}
        self._json_channels: dict[str, int] = {}
        self._events_channel = 0
        self._tf_channel = 0
        self._pose_channel = 0
        meta = {safe_str(k): safe_str(v) for k, v in config.metadata.items()}
        meta.setdefault("aliv_version", SOFTWARE_VERSION)
        meta["file_index"] = str(len(self.paths) - 1)
        meta["started_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        meta["previous_file"] = previous.name if previous is not None else ""
        try:
            self._writer.start(profile=PROFILE,
                               library=f"aliv-recorder {SOFTWARE_VERSION}; {LIBRARY_IDENTIFIER}")
            self._writer.add_metadata(METADATA_NAME, meta)
        except OSError as exc:
            self._fail(exc, "writing")
        self._position = self._sink.position
        self._chunk_t0 = 0
        self._last_fsync = time.monotonic_ns()
        self._dead = self._closed

    def _register_raw(self, link: str) -> int:
        try:
            channel_id = self._writer.register_channel(
                RAW_TOPIC, message_encoding=RAW_ENCODING, schema_id=0,
                metadata={**RAW_CHANNEL_METADATA, "link": safe_str(link)})
        except OSError as exc:  # registering can end a full chunk, which is a write
            self._fail(exc, "writing")
        self._raw_channels[link] = channel_id
        return channel_id

    def _register_message(self, msg_type: Any, fields: Any) -> int:
        name = safe_str(msg_type)
        example = fields if isinstance(fields, Mapping) else None
        try:
            schema = mavlink_json_schema(name, example)
        except Exception:  # odd field values must not stop the recording
            schema = {"title": f"mavlink.{name}", "type": "object", "properties": {}}
        channel_id = self._register_json(MESSAGE_TOPIC_PREFIX + name, f"mavlink.{name}", schema)
        self._message_channels[msg_type] = channel_id
        return channel_id

    def _register_json(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> int:
        # Schema and channel records go into the open chunk (a chunk closed by size while
        # registering is noticed by the position check in _put).
        try:
            schema_id = self._writer.register_schema(schema_name, encoding="jsonschema",
                                                     data=to_json(schema))
            return self._writer.register_channel(topic, message_encoding="json",
                                                 schema_id=schema_id)
        except OSError as exc:
            self._fail(exc, "writing")

    def _close_fd(self) -> None:
        """Close the file once (a second close could hit a descriptor reused meanwhile)."""
        sink = getattr(self, "_sink", None)
        if sink is None or sink.fd < 0:
            return
        self._finalizer.detach()
        fd, sink.fd = sink.fd, -1
        with contextlib.suppress(OSError):
            os.close(fd)

    def _fail(self, exc: BaseException, what: str) -> NoReturn:
        """Stop recording and raise the one RecordingError."""
        self.error = exc
        self._dead = True
        self._close_fd()
        path = self.path
        raise RecordingError(
            path, f"recording to {path} stopped: {what} failed ({_oserror_text(exc)}); what was "
                  "written before stays readable up to its last complete chunk") from exc


def _fields_getter(names: tuple[str, ...]) -> Callable[[Any], dict[str, Any]]:
    """msg -> {field: value} for a message type's ``names``: one C-level ``attrgetter`` (a
    dict comprehension of getattr costs twice as much, on every message recorded)."""
    if not names:
        return lambda msg: {}
    if len(names) == 1:
        name = names[0]
        return lambda msg: {name: getattr(msg, name)}
    get = operator.attrgetter(*names)
    return lambda msg: dict(zip(names, get(msg), strict=True))


def _finish_quietly(writer: ChunkWriter, fd: int) -> None:
    """Finish a file nobody closed (at exit or garbage collection); errors: nothing to do."""
    with contextlib.suppress(Exception):
        writer.finish()
    with contextlib.suppress(OSError):
        os.close(fd)


def recording_files(folder: Path | str, prefix: str = "aliv") -> list[Path]:
    """The recordings in ``folder``, oldest first (the names sort in start order)."""
    return sorted(Path(folder).glob(f"{prefix}-*.mcap"))
