"""A Flight into an MCAP file of our layout (:mod:`flightdata.recording.flight_layout`), with
the recorder.

:class:`FlightRecorder` is :class:`flightdata.recording.writer.Recorder` (the same file layout,
schemas, ``aliv`` metadata, chunking, zstd, crash safety, Foxglove poses) with two more
kinds of message, written through its :meth:`~Recorder.json_message`: flight-schema rows and
log messages. The file is never rotated here (``rotate_bytes`` is huge): a converted flight
is one file.

:func:`write_flight` writes everything in time order (rows, poses, raw frames and the
Foxglove channels of :mod:`flightdata.recording.foxglove` merged), which keeps each
chunk's time range short for Foxglove. The Foxglove channels of a flight: its ``gps`` topic
(``/location/gps``) and a simulator's truth (``/location/truth``) on the map, its messages in
the log panel (``/log``), the vehicle model from ``actuator_outputs`` (``/vehicle/model``, at
most :data:`MODEL_RATE_HZ`; one untilted model at the first pose without outputs) and its
parameters (``/parameters``: each value at the start and each logged change;
``/parameters/set``: the set at the start).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.model.frames import euler_to_quaternion
from flightdata.flight import Flight
from flightdata.mavlink.dialect import mavlink
from flightdata.recording import foxglove
from flightdata.recording.flight_layout import (
    FLIGHT_TOPIC_PREFIX,
    LOG_MESSAGE_SCHEMA,
    LOG_MESSAGE_SCHEMA_NAME,
    LOG_MESSAGES_TOPIC,
    TLOG_LINK,
    flight_topic_schema,
)
from flightdata.recording.writer import Recorder

NEVER_ROTATE = 2**62
#: The MAVLink ids of the location messages (GPS_RAW_INT, GLOBAL_POSITION_INT, HOME_POSITION).
_LOCATION_IDS = frozenset({24, 33, 242})


def _message_id(frame: bytes) -> int:
    """The message id of one whole MAVLink 1 or 2 frame (-1: not a frame)."""
    if len(frame) >= 10 and frame[0] == 0xFD:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == 0xFE:
        return frame[5]
    return -1

POSE_RATE_HZ = 30.0  # as the live ground station records poses
MODEL_RATE_HZ = 10.0  # as the live ground station draws the vehicle model
TRUTH_FIX_RATE_HZ = 5.0  # the truth comes at 25 Hz; a map track needs far less


class FlightRecorder(Recorder):
    """The recorder, plus ``/flight/<topic>`` rows and ``/log/messages``, writing one file
    into ``folder`` (no rotation, no fsync per second: a conversion is redone, not
    recovered)."""

    def __init__(self, folder: Path | str, metadata: Mapping[str, str] | None = None) -> None:
        super().__init__(folder, rotate_bytes=NEVER_ROTATE, max_chunk_age_s=3600.0,
                         prefix="convert", metadata=metadata, fsync_interval_s=None)
        self._flight_schemas: dict[str, dict[str, Any]] = {}
        self.foxglove = foxglove.LiveFoxglove(self)
        self._mav = mavlink.MAVLink(None)  # decodes a tlog's location frames

    def location_frame(self, log_time_ns: int, frame: bytes) -> None:
        """A tlog frame into the map's channels when it is GPS_RAW_INT, GLOBAL_POSITION_INT
        or HOME_POSITION, decoded as the live station decodes them; anything else, or a
        frame that does not decode, is left to the other channels."""
        if _message_id(frame) not in _LOCATION_IDS:
            return
        try:
            msg = self._mav.decode(bytearray(frame))
        except Exception:  # a bad CRC, a cut frame: the raw channel still has it
            return
        self.foxglove.message(log_time_ns, msg.get_type(), msg, msg.get_srcSystem(),
                              msg.get_srcComponent())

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
    foxglove: int = 0  # messages on the Foxglove channels (map, log, model, parameters)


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


def _rows_every(tab: dict[str, np.ndarray], min_period_s: float) -> Iterator[int]:
    """Indices of the rows at most one per ``min_period_s`` (finite times only; a row a
    microsecond early counts as on time, so that 50 Hz rows give 10 Hz, not 8)."""
    last = -math.inf
    for i, t in enumerate(tab["t"].tolist()):
        if math.isfinite(t) and t - last >= min_period_s - 1e-6:
            last = t
            yield i


def _sysid(value: float, default: int = 1) -> int:
    return int(value) if math.isfinite(value) and 0 <= value <= 255 else default


def _gps_fixes(flight: Flight) -> Iterator[Item]:
    """The receiver's fixes (``gps``: every row with a fix)."""
    gps = flight.topics.get("gps")
    if gps is not None:
        for i in range(gps["t"].shape[0]):
            fix_type = float(gps["fix_type"][i])
            if math.isfinite(fix_type) and fix_type < 2:
                continue  # no fix: PX4 logs zeros or the last position
            t_ns = _ns(float(gps["t"][i]))
            fix = foxglove.location_fix(
                t_ns, f"{foxglove.BODY_FRAME_PREFIX}{_sysid(float(gps['sysid'][i]))}",
                float(gps["lat_deg"][i]), float(gps["lon_deg"][i]), float(gps["alt_m"][i]),
                float(gps["eph_m"][i]), float(gps["epv_m"][i]), approximated=True)
            if fix is not None:
                yield t_ns, -4, "fox", (foxglove.GPS_LOCATION_TOPIC, fix)


def _truth_fixes(flight: Flight) -> Iterator[Item]:
    """The simulator's truth (an aliv SITL or HIL recording), at most TRUTH_FIX_RATE_HZ."""
    truth = flight.topics.get("truth")
    if truth is not None and "lat_deg" in truth:
        for i in _rows_every(truth, 1.0 / TRUTH_FIX_RATE_HZ):
            t_ns = _ns(float(truth["t"][i]))
            fix = foxglove.location_fix(
                t_ns, f"{foxglove.BODY_FRAME_PREFIX}{_sysid(float(truth['sysid'][i]))}",
                float(truth["lat_deg"][i]), float(truth["lon_deg"][i]),
                float(truth["alt_m"][i]))
            if fix is not None:
                yield t_ns, -4, "fox", (foxglove.TRUTH_LOCATION_TOPIC, fix)


def _vehicle_models(flight: Flight, first_pose_ns: int | None) -> Iterator[Item]:
    """The model at the ALIV3's outputs; without them (another vehicle, no outputs logged)
    one untilted model at the first pose."""
    outputs = flight.topics.get("actuator_outputs", {})
    names = [n for n in (*foxglove.MOTORS, "s_phi2", "s_phi4", "s_theta2", "s_theta4")
             if n in outputs]
    # Only the rows that carry the ALIV3's outputs (the named columns): a second output port
    # (PX4's second actuator_outputs instance) would draw the vehicle stopped between two.
    mapped = np.zeros(outputs["t"].shape[0] if outputs else 0, dtype=bool)
    for n in names:
        mapped |= np.isfinite(outputs[n])
    if not mapped.any():
        if first_pose_ns is not None:
            yield first_pose_ns, -4, "fox", (foxglove.VEHICLE_MODEL_TOPIC,
                                             foxglove.vehicle_scene(first_pose_ns, 1, None))
        return
    carrying = {k: v[mapped] for k, v in outputs.items()}
    for i in _rows_every(carrying, 1.0 / MODEL_RATE_HZ):
        t_ns = _ns(float(carrying["t"][i]))
        row = {n: float(carrying[n][i]) for n in names}
        scene = foxglove.vehicle_scene(t_ns, _sysid(float(carrying["sysid"][i])), row)
        yield t_ns, -4, "fox", (foxglove.VEHICLE_MODEL_TOPIC, scene)


def _parameters(flight: Flight) -> Iterator[Item]:
    """The values at the start (each, then the set) and the logged changes, in time order."""
    try:
        sysid = int(flight.vehicle.get("sysid", 0))
    except (TypeError, ValueError):
        sysid = 0
    sysid = sysid if 0 <= sysid <= 255 else 0
    start_ns = _ns(flight.span()[0]) if flight.topics else 0
    if flight.parameters:
        for name, value in sorted(flight.parameters.items()):
            yield start_ns, -4, "fox", (foxglove.PARAMETERS_TOPIC, foxglove.parameter(
                start_ns, name, value, sysid=sysid, source="log start"))
        yield start_ns, -4, "fox", (foxglove.PARAMETER_SET_TOPIC,
                                    foxglove.parameter_set(start_ns, flight.parameters, sysid))
    for t, name, value in sorted(flight.parameter_changes, key=lambda c: c[0]):
        t_ns = max(_ns(t), start_ns)
        yield t_ns, -4, "fox", (foxglove.PARAMETERS_TOPIC, foxglove.parameter(
            t_ns, name, value, sysid=sysid, source="log change"))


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
    first_pose = next(_poses(flight), None)
    sources = [_rows(flight, i, name) for i, name in enumerate(flight.topics)]
    sources += [_poses(flight), _raw(raw_frames), _messages(flight), _gps_fixes(flight),
                _truth_fixes(flight),
                _vehicle_models(flight, first_pose[0] if first_pose else None),
                _parameters(flight)]
    rows = poses = raw = messages = 0
    fox = rec.foxglove
    for t_ns, _, kind, payload in heapq.merge(*sources, key=lambda item: item[:2]):
        if kind == "fox":
            fox.write(t_ns, *payload)
        elif kind == "raw":
            rec.raw(t_ns, payload, link=raw_link)
            if raw_link == TLOG_LINK:  # one frame per record (a recording's are chunks)
                rec.location_frame(t_ns, payload)
            raw += 1
        elif kind == "pose":
            sysid, p, q = payload
            rec.pose(t_ns, sysid, p, q)
            poses += 1
        elif kind == "message":
            rec.log_message(t_ns, *payload)
            _t, level, text = payload
            fox.write(t_ns, foxglove.LOG_TOPIC, foxglove.log_entry(
                t_ns, foxglove.level_of_name(level), text, "vehicle log"))
            messages += 1
        else:
            rec.row(t_ns, kind, payload)
            rows += 1
    return WriteCounts(rows, poses, raw, messages, fox.total)


def recorder_for(folder: Path, metadata: dict[str, str]) -> FlightRecorder:
    """A recorder writing one file into ``folder`` (see :class:`FlightRecorder`)."""
    return FlightRecorder(folder, metadata)
