"""A Flight into an MCAP file of our layout (:mod:`groundstation.recording.flight_layout`), with
the recorder.

:class:`FlightRecorder` is :class:`groundstation.recording.writer.Recorder` (the same file layout,
schemas, ``aliv`` metadata, chunking, zstd, crash safety, Foxglove poses) with two more
kinds of message, written through its :meth:`~Recorder.json_message`: flight-schema rows and
log messages. The file is never rotated here (``rotate_bytes`` is huge): a converted flight
is one file.

:func:`write_flight` writes everything in time order (rows, poses, raw frames merged), which
keeps each chunk's time range short for Foxglove.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.model.frames import euler_to_quaternion
from groundstation.recording.flight_layout import (
    FLIGHT_TOPIC_PREFIX,
    LOG_MESSAGE_SCHEMA,
    LOG_MESSAGE_SCHEMA_NAME,
    LOG_MESSAGES_TOPIC,
    TLOG_LINK,
    flight_topic_schema,
)
from groundstation.recording.writer import Recorder
from replay.flight import Flight

NEVER_ROTATE = 2**62
POSE_RATE_HZ = 30.0  # as the live ground station records poses


class FlightRecorder(Recorder):
    """The recorder, plus ``/flight/<topic>`` rows and ``/log/messages``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._flight_schemas: dict[str, dict[str, Any]] = {}

    def row(self, log_time_ns: int, topic: str, payload: dict[str, Any]) -> None:
        schema = self._flight_schemas.get(topic)
        if schema is None:
            schema = self._flight_schemas[topic] = flight_topic_schema(topic)
        self.json_message(log_time_ns, FLIGHT_TOPIC_PREFIX + topic, f"aliv.flight.{topic}",
                          schema, payload)

    def log_message(self, log_time_ns: int, t: float, level: str, text: str) -> None:
        self.json_message(log_time_ns, LOG_MESSAGES_TOPIC, LOG_MESSAGE_SCHEMA_NAME,
                          LOG_MESSAGE_SCHEMA, {"t": t, "level": level, "text": text})


@dataclass(frozen=True)
class WriteCounts:
    rows: int
    poses: int
    raw_frames: int
    messages: int


def _ns(t: float) -> int:
    return int(round(t * 1e9)) if math.isfinite(t) and t > 0 else 0


# Each item: (log_time_ns, tie-break, kind, payload); merged in time order.
Item = tuple[int, int, str, Any]


def _rows(flight: Flight, index: int, name: str) -> Iterator[Item]:
    tab = flight.topics[name]
    names = list(tab)
    columns = [tab[n].tolist() for n in names]  # Python floats: orjson writes NaN as null
    for values in zip(*columns, strict=True):
        row = dict(zip(names, values, strict=True))
        yield _ns(row["t"]), index, name, row


def _poses(flight: Flight) -> Iterator[Item]:
    """Poses at the attitude's times (at most POSE_RATE_HZ), position held from
    local_position (the origin without one)."""
    if "attitude_quaternion" in flight.topics:
        att = flight.topics["attitude_quaternion"]
        q = np.column_stack([att["q_w"], att["q_x"], att["q_y"], att["q_z"]])
    elif "attitude" in flight.topics:
        att = flight.topics["attitude"]
        q = euler_to_quaternion(att["roll"], att["pitch"], att["yaw"])
    else:
        return
    t = att["t"]
    pos = flight.topics.get("local_position")
    last = -math.inf
    for i in range(t.shape[0]):
        if t[i] - last < 1.0 / POSE_RATE_HZ or not np.isfinite(q[i]).all():
            continue
        last = t[i]
        p = (0.0, 0.0, 0.0)
        if pos is not None:
            k = int(np.searchsorted(pos["t"], t[i], side="right")) - 1
            if k >= 0:
                p = (float(pos["x"][k]), float(pos["y"][k]), float(pos["z"][k]))
                if not all(math.isfinite(v) for v in p):
                    p = (0.0, 0.0, 0.0)
        sysid = int(att["sysid"][i]) if math.isfinite(att["sysid"][i]) else 1
        yield _ns(float(t[i])), -1, "pose", (sysid, p, tuple(q[i].tolist()))


def _raw(frames: Iterable[tuple[int, bytes]]) -> Iterator[Item]:
    for t_ns, data in frames:
        yield t_ns, -2, "raw", data


def _messages(flight: Flight) -> Iterator[Item]:
    for t, level, text in flight.messages:
        yield _ns(t), -3, "message", (t, level, text)


def write_flight(rec: FlightRecorder, flight: Flight,
                 raw_frames: Iterable[tuple[int, bytes]] = (), raw_link: str = TLOG_LINK
                 ) -> WriteCounts:
    """Everything of ``flight`` (and the raw frames, (log time ns, bytes), in time order)."""
    sources = [_rows(flight, i, name) for i, name in enumerate(flight.topics)]
    sources += [_poses(flight), _raw(raw_frames), _messages(flight)]
    rows = poses = raw = messages = 0
    for t_ns, _, kind, payload in heapq.merge(*sources, key=lambda item: item[:2]):
        if kind == "raw":
            rec.raw(t_ns, payload, link=raw_link)
            raw += 1
        elif kind == "pose":
            sysid, p, q = payload
            rec.pose(t_ns, sysid, p, q)
            poses += 1
        elif kind == "message":
            rec.log_message(t_ns, *payload)
            messages += 1
        else:
            rec.row(t_ns, kind, payload)
            rows += 1
    return WriteCounts(rows, poses, raw, messages)


def recorder_for(folder: Path, metadata: dict[str, str]) -> FlightRecorder:
    """A recorder writing one file into ``folder`` (no rotation, no fsync per second: a
    conversion is redone, not recovered)."""
    return FlightRecorder(folder, rotate_bytes=NEVER_ROTATE, max_chunk_age_s=3600.0,
                          prefix="convert", metadata=metadata, fsync_interval_s=None)
