"""The recorder in a writer process: the receive path hands over bytes, a child writes MCAP.

Why: on the live path, turning every decoded message into JSON and an MCAP record costs as
much as decoding it, and a thread would not help (the GIL). :class:`RecorderProcess` has the
:class:`~flightdata.recording.writer.Recorder`'s calls; in the station's process each call
only appends to a batch. The station hands over each raw chunk of the vehicle's link once
(:meth:`RecorderProcess.derive_messages`): the child splits it with the station's own
:class:`~flightdata.mavlink.framing.FrameReader` and writes each message as JSON
(``/mavlink/<TYPE>``) after the chunk, so the receive path pays for one item per chunk. On a
signed link (the child has no key) the station hands over, for each message it accepted,
the frame's bytes (``msg._msgbuf``), which the child decodes again with pymavlink's own
``decode``. The child calls a real ``Recorder``, so the files hold what the in-process
recorder writes when asked for the decoded messages: raw, ``/mavlink/<TYPE>``, events,
``/tf``, ``/pose`` and every JSON channel (Foxglove's), in call order (a chunk's messages
follow its raw bytes).

Crash safety. A batch goes to the child when it holds ``batch_bytes`` or when its first item
is ``batch_age_s`` old (checked at each call and at :meth:`poll`); the child ends its chunks
by age as the ``Recorder`` does, also when idle. If the station's process is killed, the child
reads the end of the pipe and finishes the file (summary and footer), so what is lost is the
unsent batch; if both are killed, at most ``max_chunk_age_s`` plus one batch age plus one
interval. A full pipe makes the station wait for the child (the writer never falls behind
without bound, and nothing is dropped).

Failures are the ``Recorder``'s: a disk error in the child, or the child's death, is raised
once as :class:`~flightdata.recording.writer.RecordingError` by the next call (later calls
are counted in :attr:`RecorderProcess.dropped`). Not thread-safe: call it from one thread.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import multiprocessing
import pickle
import signal
import struct
import time
import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flightdata.recording.json_encoding import mavlink_json_schema
from flightdata.recording.writer import Recorder, RecorderConfig, RecordingError

if TYPE_CHECKING:  # the dialect's import registers PX4's messages: the frames are bytes here
    from flightdata.mavlink.dialect import MavlinkMessage

# A batch is a sequence of items: kind (1 byte), log time (u64 ns), payload length (u32), payload.
_ITEM = struct.Struct("<BQI")
# raw chunk on the default link, decoded frame, pickled call, raw chunk of the vehicle's link
# whose messages the child decodes (derive_messages)
_RAW, _FRAME, _CALL, _RAW_DECODED = 1, 2, 3, 4
_U64_MAX = 2**64 - 1


@dataclass(frozen=True)
class WriterProcessConfig:
    """How :class:`RecorderProcess` hands its calls to the writer process."""

    #: A batch is sent once it holds this many bytes...
    batch_bytes: int = 64 * 1024
    #: ... or once its first item is this old (the bound on what a SIGKILL can lose here).
    batch_age_s: float = 0.02
    #: The longest wait for the child to start, flush or finish before it counts as failed.
    reply_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        if not self.batch_bytes > 0:
            raise ValueError("batch_bytes must be positive")
        if not self.batch_age_s >= 0:
            raise ValueError("batch_age_s must be >= 0")
        if not self.reply_timeout_s > 0:
            raise ValueError("reply_timeout_s must be positive")


class RecorderProcess:
    """A :class:`~flightdata.recording.writer.Recorder` whose writing runs in a child.

    Same calls and attributes as the ``Recorder`` (``paths``, ``path``, ``message_count``,
    ``dropped``, ``skipped_poses``, ``error``, ``closed``); the counts are the child's, up to
    date after :meth:`flush` and :meth:`close`. Opening the first file happens before the
    constructor returns (a folder that cannot be recorded in raises ``RecordingError``).
    """

    def __init__(self, folder: Path | str, config: RecorderConfig | None = None,
                 process: WriterProcessConfig | None = None) -> None:
        self.folder = Path(folder)
        self.config = config or RecorderConfig()
        self.process_config = process or WriterProcessConfig()
        self.paths: list[Path] = []
        self.path: Path = self.folder
        self.message_count = 0
        self.dropped = 0
        self.skipped_poses = 0
        self.error: BaseException | None = None
        self._closed = False
        self._dead = True
        self._batch = bytearray()
        self._batch_t0 = 0
        self._batch_bytes = self.process_config.batch_bytes
        self._batch_age_ns = int(self.process_config.batch_age_s * 1e9)
        self._json_topics: set[str] = set()
        self._derived_link: str | None = None
        ctx = multiprocessing.get_context("spawn")  # no fork: the station may run threads
        self._conn, child_conn = ctx.Pipe(duplex=True)
        self._child = ctx.Process(target=_writer_main, args=(child_conn, self.folder,
                                                             self.config),
                                  name="aliv-recorder", daemon=False)
        self._child.start()
        child_conn.close()
        # Dropped unclosed, the pipe closes and the child finishes the file. Left open at
        # interpreter exit, it would keep the child waiting while multiprocessing waits for
        # the child: closed first (atexit runs this before multiprocessing's own hook,
        # registered earlier, when the child started).
        self._finalizer = weakref.finalize(self, self._conn.close)
        self._at_exit = functools.partial(_close_at_exit, weakref.ref(self))
        atexit.register(self._at_exit)
        reply = self._wait_for("ready")
        self._apply(reply)
        self._dead = False

    # --- the Recorder's calls -----------------------------------------------------------
    def raw(self, log_time_ns: int, data: bytes, link: str = "") -> None:
        if self._dead:
            self.dropped += 1
            return
        if data.__class__ is bytes and _clean(log_time_ns):
            if link == self._derived_link:
                self._add(_RAW_DECODED, log_time_ns, data)
                return
            if not link:
                self._add(_RAW, log_time_ns, data)
                return
        self._call("raw", log_time_ns, data, link)

    def derive_messages(self, link: str, datagrams: bool = True) -> None:
        """Have the child decode the raw chunks of ``link`` (the vehicle's) and write each
        message as JSON (``/mavlink/<MSG>``), as the station's ``mavlink_message`` calls
        would: the receive path then hands over each chunk once, and the decoding for the
        recording runs on the child's core (:class:`~flightdata.mavlink.framing.FrameReader`,
        the station's own splitter, with the same dialect switch on an ArduPilot
        HEARTBEAT). ``datagrams``: the chunks hold whole frames (a UDP link)."""
        self._derived_link = link
        self._call("derive", 0, link, datagrams)

    def mavlink_message(self, log_time_ns: int, msg: MavlinkMessage) -> None:
        """A decoded pymavlink message: its frame's bytes go to the child."""
        if self._dead:
            self.dropped += 1
            return
        if not _clean(log_time_ns):
            log_time_ns = min(max(int(log_time_ns), 0), _U64_MAX)
        self._add(_FRAME, log_time_ns, msg._msgbuf)

    def message(self, log_time_ns: int, msg_type: str, fields: Mapping[str, Any], sysid: int,
                compid: int) -> None:
        self._call("message", log_time_ns, msg_type, fields, sysid, compid)

    def event(self, log_time_ns: int, kind: str, **details: object) -> None:
        self._call("event", log_time_ns, kind,
                   {str(k): _picklable(v) for k, v in details.items()})

    def json_message(self, log_time_ns: int, topic: str, schema_name: str,
                     schema: Mapping[str, Any], payload: object) -> None:
        if topic not in self._json_topics:  # the schema crosses once per topic
            self._json_topics.add(topic)
            self._call("json_schema", 0, topic, schema_name, dict(schema))
        self._call("json_message", log_time_ns, topic, payload)

    def pose(self, log_time_ns: int, sysid: int, position_ned_m: object,
             quaternion_wxyz_body_to_ned: object) -> None:
        self._call("pose", log_time_ns, sysid, _plain_floats(position_ned_m),
                   _plain_floats(quaternion_wxyz_body_to_ned))

    def flush(self, sync: bool = False) -> None:
        """Everything so far to the child, whose open chunk ends now; waits for it."""
        if self._dead:
            return
        self._call("flush", 0, sync)
        self._send()
        self._apply(self._wait_for("flushed"))

    def poll(self) -> None:
        """Send an old batch, take the child's news (a failure is raised here)."""
        if self._dead:
            return
        if self._batch and time.monotonic_ns() - self._batch_t0 >= self._batch_age_ns:
            self._send()
        self._read_replies()
        if not self._dead and not self._child.is_alive():
            self._failed(f"the writer process ended (exit code {self._child.exitcode})")

    def close(self) -> None:
        """Send what is left, let the child finish the file, wait for it. Idempotent."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self._at_exit)
        try:
            if not self._dead:
                self._send()
            self._dead = True
            self._conn.send_bytes(b"")  # the end: finish the file
            self._apply(self._wait_for("closed"))
        except (OSError, EOFError):
            pass  # the child is gone; its failure, if any, was reported
        finally:
            self._stop_child()

    def __enter__(self) -> RecorderProcess:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def writer_pid(self) -> int | None:
        """The writer process's id (for monitoring tools and tests)."""
        return self._child.pid

    # --- internals ----------------------------------------------------------------------
    def _add(self, kind: int, log_time_ns: int, data: bytes | bytearray) -> None:
        batch = self._batch
        if not batch:
            self._batch_t0 = time.monotonic_ns()
        batch += _ITEM.pack(kind, log_time_ns, len(data))
        batch += data
        if len(batch) >= self._batch_bytes or \
                time.monotonic_ns() - self._batch_t0 >= self._batch_age_ns:
            self._send()

    def _call(self, name: str, log_time_ns: Any, *args: Any) -> None:
        if self._dead:
            self.dropped += 1
            return
        try:
            blob = pickle.dumps((name, log_time_ns, args), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # something pickle cannot carry: its text, as JSON would have it
            blob = pickle.dumps((name, log_time_ns, tuple(_picklable(a) for a in args)),
                                protocol=pickle.HIGHEST_PROTOCOL)
        self._add(_CALL, 0, blob)

    def _send(self) -> None:
        if not self._batch:
            return
        batch, self._batch = self._batch, bytearray()
        try:
            self._conn.send_bytes(batch)
        except OSError as exc:
            self._read_replies()  # the child may have said why it stopped
            self._failed(f"the writer process stopped reading ({exc})")
        if self._conn.poll():
            self._read_replies()

    def _read_replies(self) -> None:
        try:
            while self._conn.poll():
                self._apply(self._conn.recv())
        except (EOFError, OSError):
            if not self._dead:
                self._failed("the writer process ended")

    def _wait_for(self, kind: str) -> tuple:
        deadline = time.monotonic() + self.process_config.reply_timeout_s
        while True:
            remaining = deadline - time.monotonic()
            try:
                if remaining <= 0 or not self._conn.poll(remaining):
                    self._failed(f"the writer process did not answer ({kind}) within "
                                 f"{self.process_config.reply_timeout_s:g} s")
                    raise EOFError(kind)  # failed before: nothing more to wait for
                reply = self._conn.recv()
            except (EOFError, OSError):
                self._child.join(1.0)
                self._failed(f"the writer process ended (exit code {self._child.exitcode})")
                raise
            if reply[0] == kind:
                return reply
            self._apply(reply)

    def _apply(self, reply: tuple) -> None:
        """Take one of the child's replies: its state, or its one failure (raised here)."""
        kind = reply[0]
        if kind == "failed":
            _, text, path, state = reply
            self._state(state)
            self.path = Path(path) if path else self.path
            self._failed(text, already_formatted=True)
        self._state(reply[1])

    def _state(self, state: Mapping[str, Any]) -> None:
        self.paths = [Path(p) for p in state["paths"]]
        if self.paths:
            self.path = self.paths[-1]
        self.message_count = state["message_count"]
        self.skipped_poses = state["skipped_poses"]
        self.dropped = max(self.dropped, state["dropped"])

    def _failed(self, text: str, already_formatted: bool = False) -> None:
        if self.error is not None:  # raised once; later calls are dropped silently
            self._dead = True
            return
        message = text if already_formatted else (
            f"recording to {self.path} stopped: {text}; what was written before stays "
            "readable up to its last complete chunk")
        error = RecordingError(self.path, message)
        self.error = error
        self._dead = True
        raise error

    def _stop_child(self) -> None:
        self._child.join(self.process_config.reply_timeout_s)
        if self._child.is_alive():  # pragma: no cover - a child that hangs
            self._child.kill()
            self._child.join()
        self._finalizer()  # closes the pipe (once)


def _close_at_exit(ref: weakref.ref) -> None:
    recorder = ref()
    if recorder is not None:
        with contextlib.suppress(Exception):  # at exit: nobody to tell
            recorder.close()


def _clean(log_time_ns: Any) -> bool:
    return log_time_ns.__class__ is int and 0 <= log_time_ns <= _U64_MAX


def _plain_floats(values: Any) -> Any:
    try:
        return tuple(float(v) for v in values)
    except (TypeError, ValueError, OverflowError):
        return _picklable(values)


def _picklable(value: Any) -> Any:
    try:
        pickle.dumps(value)
        return value
    except Exception:
        return str(value)


# --- the child --------------------------------------------------------------------------------
def _state_of(recorder: Recorder) -> dict[str, Any]:
    return {"paths": [str(p) for p in recorder.paths], "message_count": recorder.message_count,
            "dropped": recorder.dropped, "skipped_poses": recorder.skipped_poses}


def _writer_main(conn: Any, folder: Path, config: RecorderConfig) -> None:
    """The writer process: batches in, a Recorder writes them; replies its state."""
    # Ctrl-C and a TERM to the process group are the station's to handle: it closes the
    # recording, and the end of the pipe finishes the file here.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    from flightdata.mavlink.dialect import mavlink

    try:
        recorder = Recorder.from_config(folder, config)
    except RecordingError as exc:
        conn.send(("failed", str(exc), str(exc.path or ""), {
            "paths": [], "message_count": 0, "dropped": 0, "skipped_poses": 0}))
        return
    mavlink_json_schema("HEARTBEAT")  # loads the dialect's schemas now, not on the hot path
    _Derived.warm_up()  # and the frame splitter's kernel (numba's cache)
    conn.send(("ready", _state_of(recorder)))
    decoder = mavlink.MAVLink(None)
    derived = _Derived()
    schemas: dict[str, tuple[str, Any]] = {}
    idle_s = max(min(config.max_chunk_age_s / 4, 0.05), 0.001)
    failed = False
    paths = len(recorder.paths)
    while True:
        try:
            if not conn.poll(idle_s):
                recorder.poll()  # a quiet link must not hold the last chunk back
                continue
            batch = conn.recv_bytes()
        except RecordingError as exc:
            failed = _report(conn, recorder, exc, failed)
            continue
        except (EOFError, OSError):  # the station's process is gone: finish the file
            break
        if not batch:
            break
        try:
            flushed = _write_batch(recorder, decoder, derived, schemas, memoryview(batch))
        except RecordingError as exc:
            failed = _report(conn, recorder, exc, failed)
            flushed = False
        if flushed:
            conn.send(("flushed", _state_of(recorder)))
        elif len(recorder.paths) != paths:
            paths = len(recorder.paths)
            conn.send(("state", _state_of(recorder)))
    try:
        recorder.close()
    except RecordingError as exc:
        failed = _report(conn, recorder, exc, failed)
    with contextlib.suppress(OSError):  # nobody may be listening any more
        conn.send(("closed", _state_of(recorder)))


def _report(conn: Any, recorder: Recorder, exc: RecordingError, failed: bool) -> bool:
    if not failed:
        with contextlib.suppress(OSError):
            conn.send(("failed", str(exc), str(exc.path or ""), _state_of(recorder)))
    return True


class _Derived:
    """The child's side of :meth:`RecorderProcess.derive_messages`: the link whose chunks
    are decoded, and its splitter."""

    def __init__(self) -> None:
        self.link = ""
        self.reader: Any = None

    def start(self, link: str, datagrams: bool) -> None:
        from flightdata.mavlink.dialect import mavlink
        from flightdata.mavlink.framing import FrameReader

        self.link = link
        self.reader = FrameReader(mavlink.MAVLink(None), datagrams)

    @staticmethod
    def warm_up() -> None:
        """The splitter's kernel loaded (or compiled) now, not at the first chunk."""
        from flightdata.mavlink.dialect import mavlink
        from flightdata.mavlink.framing import FrameReader

        FrameReader(mavlink.MAVLink(None)).split(b"\xfd")

    def write(self, recorder: Recorder, t_ns: int, data: bytes) -> None:
        """The chunk as received, then each message it holds, as the station records them."""
        from flightdata.mavlink.dialect import follow_heartbeat

        recorder.raw(t_ns, data, link=self.link)
        reader = self.reader
        for msg in reader.split(data):
            if msg._header.msgId >= 0:  # BAD_DATA and UNKNOWN_<id> are in the raw bytes only
                follow_heartbeat(reader.parser, msg)
                recorder.mavlink_message(t_ns, msg)


def _write_batch(recorder: Recorder, decoder: Any, derived: _Derived,
                 schemas: dict[str, tuple[str, Any]], view: memoryview) -> bool:
    """Replay one batch of calls on ``recorder``; True when it held a flush."""
    from flightdata.mavlink.dialect import follow_heartbeat

    unpack = _ITEM.unpack_from
    head = _ITEM.size
    offset, end = 0, len(view)
    flushed = False
    while offset < end:
        kind, t_ns, size = unpack(view, offset)
        start = offset + head
        offset = start + size
        if kind == _FRAME:
            frame = bytearray(view[start:offset])
            try:
                msg = decoder.decode(frame)
            except Exception:  # cannot happen for a frame the station decoded: keep its bytes
                recorder.event(t_ns, "recorder_undecodable_frame", size=size)
                continue
            follow_heartbeat(decoder, msg)  # the station's dialect: ardupilotmega for ArduPilot
            recorder.mavlink_message(t_ns, msg)
        elif kind == _RAW_DECODED:
            derived.write(recorder, t_ns, bytes(view[start:offset]))
        elif kind == _RAW:
            recorder.raw(t_ns, bytes(view[start:offset]))
        else:
            name, t, args = pickle.loads(view[start:offset])
            if name == "json_schema":
                topic, schema_name, schema = args
                schemas[topic] = (schema_name, schema)
            elif name == "json_message":
                topic, payload = args
                schema_name, schema = schemas[topic]
                recorder.json_message(t, topic, schema_name, schema, payload)
            elif name == "event":
                kind_name, details = args
                recorder.event(t, kind_name, **details)
            elif name == "derive":
                derived.start(*args)
            elif name == "flush":
                recorder.flush(sync=args[0])
                flushed = True
            else:  # raw on a named link, message, pose
                getattr(recorder, name)(t, *args)
    return flushed
