"""The live ground station: link + telemetry + time sync + health + ground estimate + recorder.

:class:`GroundStation` reads the link, records every chunk of raw bytes as received, decodes
it into the flight schema's ring buffers (one set per vehicle), maps boot times to the ground
clock, keeps link health, runs the ground estimate and records decoded messages, poses and
events. It is single-threaded: :meth:`GroundStation.poll` does one round (the chunks waiting,
up to ``max_chunks``, each stamped as read, decoded together by ``ingest_chunks``), :meth:`run`
loops.

Read API (for the text status, the coming browser view, tests):

* ``vehicles``: {sysid: :class:`Vehicle`}; ``buffer(sysid, topic)`` -> :class:`RingBuffer`;
  ``window(sysid, topic, seconds)`` / ``latest(sysid, topic)``: columns / the newest row.
* ``status()``: a JSON-ready dict of every vehicle (armed, mode, rates, loss, attitudes).
* ``events`` (a bounded deque of :class:`Event`), ``events_since(n)``; ``health``
  (:class:`LinkHealth`, per component and for the whole link); ``summary()``.
* Hooks: ``message_hooks`` (called with (msg, ground time s) after each decoded message);
  ``run(on_tick=...)`` calls back after each poll, in the station's thread, where a view can
  read the buffers without locking.

Nothing that arrives crashes it: bad frames, unknown ids, NaN values, reboots, silence, other
vehicles are counted and shown (see :mod:`flightdata.health`, :mod:`.telemetry`).
"""

from __future__ import annotations

import contextlib
import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from analysis.model.airframe import ACTUATOR_NAMES
from flightdata.decoder import (
    CHECKED_COLUMNS,
    DecoderConfig,
    Event,
    MavlinkDecoder,
    VehicleMessage,
    VehicleState,
    is_vehicle_heartbeat,
)
from flightdata.health import ComponentHealth, HealthConfig
from flightdata.mavlink.dialect import mavlink
from flightdata.mavlink.framing import MSG_ID, SYSID
from flightdata.mavlink.param_values import param_name
from flightdata.mavlink.px4_events import EventDefinitions
from flightdata.recording.foxglove import LIVE_MESSAGES, LiveFoxglove
from flightdata.recording.writer import EVENT_DEFINITIONS_SCHEMA, EVENT_DEFINITIONS_TOPIC
from flightdata.telemetry import RingBuffer, TelemetryConfig
from flightdata.timesync import TimeSyncConfig
from groundstation.ground_estimate import (
    ESTIMATE_EVENTS,
    GroundEstimate,
    GroundEstimateConfig,
    estimate_events,
)
from groundstation.link.connection import Link, LinkConfig
from groundstation.link.protocol import ground_time_ns
from groundstation.link.transport import Transport
from groundstation.parameters.fetch import ParamFetch, ParamFetchConfig
from groundstation.station_report import station_status, station_summary
from groundstation.vehicle_events import EventsConfig, EventService

__all__ = ["Event", "GroundStation", "StationConfig", "Vehicle", "VehicleMessage"]


#: The system id aliv's forwarding connections would sign as (they only pass bytes on).
GCS_FORWARD_SYSID = 255
STREAM_RETRY_S = 3.0
STREAM_RETRIES = 3


class RecorderLike(Protocol):
    """What the station needs of :class:`flightdata.recording.writer.Recorder`."""

    paths: list

    def raw(self, log_time_ns: int, data: bytes, link: str = "") -> None: ...
    def message(self, log_time_ns: int, msg_type: str, fields: dict, sysid: int,
                compid: int) -> None: ...
    # Optional, preferred when present: mavlink_message(log_time_ns, msg) takes the decoded
    # pymavlink message itself (Recorder builds its record in one pass, RecorderProcess
    # passes the frame's bytes to its writer process).
    def event(self, log_time_ns: int, kind: str, **details: object) -> None: ...
    def pose(self, log_time_ns: int, sysid: int, position_ned_m, quaternion_wxyz) -> None: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...


@dataclass(frozen=True)
class StationConfig:
    link: LinkConfig | None = None  # None: no link, bytes come through ingest() (benchmarks)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    timesync: TimeSyncConfig = field(default_factory=TimeSyncConfig)
    health: HealthConfig = field(default_factory=HealthConfig)
    ground_estimate: GroundEstimateConfig | None = field(default_factory=GroundEstimateConfig)
    #: Each decoded message as JSON (``/mavlink/<MSG>``, for Foxglove's plots) beside the raw
    #: bytes, which are always recorded. None (the default): where it costs the receive path
    #: nothing, that is when the recorder is a writer process, which decodes the raw chunks
    #: itself (``RecorderProcess.derive_messages``); an inline recorder keeps the raw bytes
    #: (``aliv convert`` decodes them later). True: always (inline, about 5 us a message on
    #: the receive path, as much as the rest of the station). False: never.
    record_messages: bool | None = None
    pose_rate_hz: float = 30.0
    tick_period_s: float = 1.0
    event_history: int = 1000
    #: Without a link: treat each ingested chunk as a datagram (whole frames).
    datagrams: bool = True
    #: Fetch each vehicle's parameters when it appears (and after a reboot).
    params: ParamFetchConfig = field(default_factory=ParamFetchConfig)
    #: Connections to forward to, as MAVProxy's ``--out``: every chunk from the vehicle goes
    #: to each, as received (signatures and all), and what they send goes to the vehicle.
    outs: tuple[str, ...] = ()
    #: PX4's events: their definitions (given, or read from the vehicle) and the missed ones
    events: EventsConfig = field(default_factory=EventsConfig)


class Vehicle(VehicleState):
    """Everything the live station keeps about one system id: the decoder's state, the
    ground estimate and the stream requests."""

    def __init__(self, sysid: int, t: float, config: StationConfig) -> None:
        super().__init__(sysid, t, config.telemetry, config.timesync)
        self.estimate = (GroundEstimate(sysid, config.ground_estimate)
                         if config.ground_estimate is not None else None)
        self.autopilot_compid: int | None = None  # the component asked for telemetry
        self.autopilot: int | None = None  # its MAV_AUTOPILOT
        self.stream_requests = 0
        self.last_stream_request_t = -math.inf
        self.last_pose_t = -math.inf
        self.stream_acks: Counter[str] = Counter()  # COMMAND_ACKs of SET_MESSAGE_INTERVAL
        self.params: ParamFetch | None = None


class GroundStation(MavlinkDecoder):
    """The live ground station (see the module docstring for the read API)."""

    def __init__(self, config: StationConfig, recorder: RecorderLike | None = None,
                 clock: Callable[[], int] = ground_time_ns, link: Link | None = None) -> None:
        self.config = config
        #: the estimators of the ground's own estimate (topics ``ground_estimate_<name>``)
        self.ground_estimators: tuple[str, ...] = (
            config.ground_estimate.kinds if config.ground_estimate is not None else ())
        self.clock = clock
        self.link = link if link is not None else (Link(config.link) if config.link else None)
        parser = None
        datagrams = config.datagrams
        self.link_name = ""
        if self.link is not None:
            parser = self.link.mav
            datagrams = self.link.is_datagram and self.link.config.whole_frames_per_datagram
            self.link_name = self.link.name
        super().__init__(DecoderConfig(config.telemetry, config.timesync, config.health,
                                       config.event_history, datagrams), parser)
        self.recorder = recorder
        # Foxglove's map, log panel, vehicle model and parameter channels, when the recorder
        # can write JSON channels of its own (flightdata.recording.foxglove).
        self.foxglove = (LiveFoxglove(recorder) if hasattr(recorder, "json_message")
                         else None)
        self.recorder_error: str | None = None
        self._record_messages = self._messages_recorded_here(recorder, datagrams)
        self.started_t = clock() * 1e-9
        self._next_tick = self.started_t + config.tick_period_s
        self._closed_reported = False
        self._running = False
        self._closed = False
        self._fields: dict[str, tuple[str, ...]] = {}
        self._pose_period = 1.0 / config.pose_rate_hz if config.pose_rate_hz > 0 else math.inf
        self.outs: list[Transport] = []
        try:
            for connection in config.outs:
                self.outs.append(Transport(connection, GCS_FORWARD_SYSID, 0, output=True))
        except BaseException:
            self.close()
            raise
        self.forwarded = Counter()  # chunks: "to_outs", "from_outs"
        self.event_service = EventService(config.events, self.event_sequences)
        self.event_definitions_source: str | None = None
        self.event_definitions_problem: str | None = None
        #: called with each message for the pilot (a text view prints them)
        self.vehicle_message_hooks: list[Callable[[VehicleMessage], None]] = []
        if config.events.definitions is not None:
            self.use_event_definitions(config.events.definitions)

    def _messages_recorded_here(self, recorder: RecorderLike | None, datagrams: bool) -> bool:
        """Whether this process records each decoded message (``record_messages``), after
        asking a writer process to decode them from the raw chunks instead. A signed link's
        messages are not left to it: the child has no key, and would record the frames the
        station rejected."""
        wanted = self.config.record_messages
        if recorder is None or wanted is False:
            return False
        derive = getattr(recorder, "derive_messages", None)
        signed = self.link is not None and self.link.config.signing_key is not None
        if derive is not None and not signed:
            derive(self.link_name, datagrams)
            return False
        return wanted is True or derive is not None

    # --- the loop ----------------------------------------------------------------------
    def poll(self, timeout: float = 0.05, max_chunks: int = 256) -> int:
        """Wait up to ``timeout`` s for data, take what is there, do the periodic work.
        Returns the number of chunks read."""
        chunks: list[bytes] = []
        times: list[int] = []
        link = self.link
        if link is not None and link.wait(timeout):
            while len(chunks) < max_chunks:
                data = link.read()
                if not data:
                    break
                for out in self.outs:
                    out.write(data)
                    self.forwarded["to_outs"] += 1
                chunks.append(data)
                times.append(self.clock())  # each stamped when read, as ingest would be
            # a backlog is decoded together (one frame split, hot ids in columns); a
            # vehicle's pace gives a chunk or two, as cheap as ingest
            self.ingest_chunks(chunks, times)
        for out in self.outs:
            self._from_out(out)
        self.periodic(self.clock() * 1e-9)
        return len(chunks)

    def _from_out(self, out: Transport) -> None:
        """What a forwarded peer sends goes to the vehicle as it is, and into the
        recording under the peer's name (it is not decoded: it is not the vehicle's)."""
        if self.link is None or not out.wait(0.0):
            return
        while data := out.read():
            self.link.write(data)
            self.forwarded["from_outs"] += 1
            rec = self.recorder
            if rec is not None:
                t_ns = self.clock()
                try:
                    rec.raw(t_ns, data, link=out.name)
                except Exception as exc:
                    self._recording_failed(exc, t_ns)

    def run(self, duration_s: float | None = None,
            on_tick: Callable[[GroundStation], None] | None = None) -> None:
        """Poll until ``duration_s`` has passed (None: until :meth:`stop`)."""
        self._running = True
        end = None if duration_s is None else self.clock() * 1e-9 + duration_s
        while self._running:
            timeout = 0.05
            if end is not None:
                remaining = end - self.clock() * 1e-9
                if remaining <= 0:
                    break
                timeout = min(timeout, remaining)
            self.poll(timeout)
            if on_tick is not None:
                on_tick(self)
        self._running = False

    def stop(self) -> None:
        """Make :meth:`run` return after its current poll (safe from a signal handler)."""
        self._running = False

    def close(self) -> None:
        """Close the recording (everything recorded so far is kept) and the link."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.recorder is not None:
                self.recorder.close()
        finally:
            if self.link is not None:
                self.link.close()
            for out in self.outs:
                out.close()
            # nothing comes in any more: the ground estimate's last samples into the
            # buffers, which outlive the close (last, so that no error here keeps the
            # recording or the link open)
            self._flush_estimates()

    def __enter__(self) -> GroundStation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the hot path (MavlinkDecoder.ingest decodes; these record and react) ----------
    def _raw(self, data: bytes, t_ns: int) -> None:
        rec = self.recorder
        if rec is not None:
            try:
                rec.raw(t_ns, data, link=self.link_name)
            except Exception as exc:  # a full disk must not stop the monitoring
                self._recording_failed(exc, t_ns)

    def _raw_chunks(self, chunks: Sequence[bytes], t_ns: Sequence[int]) -> None:
        rec = self.recorder
        many = getattr(rec, "raw_chunks", None)
        if many is None:  # a recorder of one chunk at a time
            super()._raw_chunks(chunks, t_ns)
            return
        try:
            many(t_ns, chunks, link=self.link_name)
        except Exception as exc:
            self._recording_failed(exc, t_ns[0])

    def _decoded(self, vehicle: Vehicle, health: ComponentHealth, msg: Any, tg: float,
                 tb: float, t_ns: int) -> None:
        mtype = msg._type
        extra = _EXTRA.get(mtype)
        if extra is not None:
            extra(self, vehicle, health, msg, tg, tb, t_ns)
        rec = self.recorder
        if rec is not None and self._record_messages:
            try:
                record = getattr(rec, "mavlink_message", None)
                if record is not None:  # the recorder takes the message itself (one pass)
                    record(t_ns, msg)
                else:
                    names = self._fields.get(mtype)
                    if names is None:
                        names = self._fields[mtype] = tuple(msg._fieldnames)
                    header = msg._header
                    rec.message(t_ns, mtype, {n: getattr(msg, n) for n in names},
                                header.srcSystem, header.srcComponent)
            except Exception as exc:
                self._recording_failed(exc, t_ns)
        if mtype in LIVE_MESSAGES and self.foxglove is not None and self.recorder is not None:
            try:
                header = msg._header
                self.foxglove.message(t_ns, mtype, msg, header.srcSystem, header.srcComponent)
            except Exception as exc:
                self._recording_failed(exc, t_ns)

    def _column_types(self) -> frozenset[str]:
        """The columned messages whose work here is none or done from their fields
        (:meth:`_column_work`) or their events (:meth:`_column_events`): not what Foxglove
        draws from the messages themselves (:data:`LIVE_MESSAGES`)."""
        if self.message_hooks or self._record_messages:
            return frozenset()
        types = set(CHECKED_COLUMNS)
        if self.recorder is not None and self.foxglove is not None:
            types -= LIVE_MESSAGES
        # work that _column_work does not do keeps a message one by one (an attitude's pose
        # is none without a recorder, the IMU's and pressure's without an estimate)
        idle = ({"ATTITUDE", "ATTITUDE_QUATERNION"} if self.recorder is None else set()) | (
            {"HIGHRES_IMU", "HIL_SENSOR", "SCALED_PRESSURE"}
            if self.config.ground_estimate is None else set())
        done = set(self._column_work()) | self._column_events()
        return frozenset(types - (set(_EXTRA) - done - idle))

    def _column_work(self) -> dict[str, Callable[..., None]]:
        """_EXTRA's work of the columned messages, from their fields, in turn with the other
        frames (the ground estimate's are events: :meth:`_column_events`)."""
        work: dict[str, Callable[..., None]] = {"LOCAL_POSITION_NED": self._position}
        if self.recorder is not None:  # the poses, of their moment
            work.update(ATTITUDE=self._attitude_columned,
                        ATTITUDE_QUATERNION=self._quaternion_columned)
            if self.foxglove is not None:
                work["SERVO_OUTPUT_RAW"] = self._outputs
        return work

    def _attitude_columned(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float,
                           tb: float, t_ns: int) -> None:
        """A columned ATTITUDE: the pose it leaves (its row comes with the columns), then
        the pose recorded when one is due."""
        vehicle.telemetry.attitude_pose(tg, msg.roll, msg.pitch, msg.yaw)
        self._attitude(vehicle, health, msg, tg, tb, t_ns)

    def _quaternion_columned(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float,
                             tb: float, t_ns: int) -> None:
        """A columned ATTITUDE_QUATERNION: as :meth:`_attitude_columned`."""
        vehicle.telemetry.quaternion_pose(tg, (msg.q1, msg.q2, msg.q3, msg.q4))
        self._attitude(vehicle, health, msg, tg, tb, t_ns)

    def _column_events(self) -> frozenset[str]:
        """The ground estimate's samples, pressures and velocities: a block of events per
        vehicle (:meth:`_take_events`), staged by one kernel call."""
        return ESTIMATE_EVENTS if self.config.ground_estimate is not None else frozenset()

    def _take_events(self) -> None:
        """The columned batch's estimate events so far into each vehicle's estimate, in
        arrival order (:meth:`.GroundEstimate.take_block`), their rows into its buffers."""
        batch = self.columned_now
        if batch is None or not batch.events:
            return
        frames = np.array(batch.events, dtype=np.intp)
        batch.events.clear()
        sysids = batch.rows[frames, SYSID]
        for sysid in np.unique(sysids).tolist():
            vehicle = self.vehicles[sysid]
            if vehicle.estimate is None:
                continue
            mine = frames[sysids == sysid]
            kinds, values = estimate_events(batch.columns, mine, batch.rows[mine, MSG_ID])
            for name, block in vehicle.estimate.take_block(
                    kinds, batch.t_ground[mine], batch.t_boot[mine], values):
                vehicle.telemetry.append_block(name, block)

    @staticmethod
    def _position(vehicle: Vehicle, health: ComponentHealth, msg, tg: float, tb: float,
                  t_ns: int) -> None:
        """A columned LOCAL_POSITION_NED: the next pose's position (its velocity is an
        event of the estimate's)."""
        vehicle.telemetry.position_ned = (msg.x, msg.y, msg.z)

    @staticmethod
    def _outputs(vehicle: Vehicle, health: ComponentHealth, msg, tg: float, tb: float,
                 t_ns: int) -> None:
        """A columned SERVO_OUTPUT_RAW: the PWMs the next vehicle model draws."""
        tel = vehicle.telemetry
        tel.outputs = tel.named_outputs((msg.servo1_raw, msg.servo2_raw, msg.servo3_raw,
                                         msg.servo4_raw, msg.servo5_raw, msg.servo6_raw,
                                         msg.servo7_raw, msg.servo8_raw), msg.port)

    # --- message-specific work beyond decoding -----------------------------------------
    def _heartbeat(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float,
                   tb: float, t_ns: int) -> None:
        health.last_heartbeat_t = tg
        if is_vehicle_heartbeat(msg) and vehicle.autopilot_compid is None:
            vehicle.autopilot_compid = health.compid
            vehicle.autopilot = msg.autopilot
            self._request_streams(vehicle, tg, "vehicle appeared")
            self._fetch_params(vehicle, tg)
            if self.link is not None:
                self.event_service.start_fetch(vehicle.sysid, health.compid, msg.autopilot, tg)
                self._send_events()

    def _param_value(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float,
                     tb: float, t_ns: int) -> None:
        fetch = vehicle.params
        if fetch is None or health.compid != fetch.compid:
            return
        fetch.take(msg, tg)
        fox = self.foxglove if self.recorder is not None else None
        if fox is not None:  # the value as the fetch decoded it (PX4 packs integers' bytes)
            entry = fetch.table.by_name.get(param_name(msg.param_id))
            try:
                if entry is not None:
                    fox.parameter(t_ns, vehicle.sysid, health.compid, entry.name, entry.value,
                                  entry.param_type, entry.index, entry.count)
                if fetch.table.complete and not fetch.reported:
                    fox.parameter_set(t_ns, vehicle.sysid, health.compid, fetch.table.values())
            except Exception as exc:
                self._recording_failed(exc, t_ns)
        if fetch.table.complete and not fetch.reported:
            fetch.reported = True
            self._event("parameters_fetched", tg, vehicle.sysid, fetch.compid,
                        count=fetch.table.count, seconds=round(tg - fetch.started_t, 3))

    def _fetch_params(self, vehicle: Vehicle, t: float) -> None:
        cfg = self.config.params
        if self.link is None or not cfg.enabled or vehicle.autopilot_compid is None:
            return
        vehicle.params = ParamFetch(vehicle.sysid, vehicle.autopilot_compid,
                                    vehicle.autopilot, cfg, t)
        vehicle.params.service(self.link.mav.send, t)

    def _imu(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float, tb: float,
             t_ns: int) -> None:
        if vehicle.estimate is not None:
            for name, block in vehicle.estimate.imu(msg, tg, tb):
                vehicle.telemetry.append_block(name, block)

    def _flush_estimates(self) -> None:
        """Step the ground estimate's staged samples now (it steps them at the end of each
        poll or once they span 0.1 s of vehicle time: a quiet link, a reboot or the close
        must not hold them back)."""
        for vehicle in self.vehicles.values():
            self._flush_estimate(vehicle)

    def _flush_estimate(self, vehicle: Vehicle) -> None:
        """One vehicle's staged samples stepped (after the events of a columned batch
        decoded so far: a reboot's restart comes after them), their rows into its buffers."""
        self._take_events()
        if vehicle.estimate is not None:
            for name, block in vehicle.estimate.flush():
                vehicle.telemetry.append_block(name, block)

    def _velocity(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float, tb: float,
                  t_ns: int) -> None:
        if vehicle.estimate is not None:
            vehicle.estimate.velocity(tb, (msg.vx, msg.vy, msg.vz))

    def _pressure(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float, tb: float,
                  t_ns: int) -> None:
        if vehicle.estimate is not None:
            vehicle.estimate.pressure(msg.press_abs * 100.0, tg)

    def _attitude(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float,
                  tb: float, t_ns: int) -> None:
        rec = self.recorder
        q = vehicle.telemetry.quaternion
        if rec is None or q is None or tg - vehicle.last_pose_t < self._pose_period:
            return
        vehicle.last_pose_t = tg
        try:
            rec.pose(t_ns, vehicle.sysid, vehicle.telemetry.position_ned, q)
            fox = self.foxglove
            if fox is not None and fox.model_due(vehicle.sysid, tg):
                outputs = vehicle.telemetry.outputs
                fox.vehicle_model(t_ns, vehicle.sysid, tg, None if outputs is None
                                  else dict(zip(ACTUATOR_NAMES, outputs, strict=True)))
        except Exception as exc:
            self._recording_failed(exc, t_ns)

    # --- PX4's events ------------------------------------------------------------------
    def _px4_event(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float,
                   tb: float, t_ns: int) -> None:
        self.event_service.event(vehicle.sysid, health.compid, msg.sequence, tg)
        self._send_events()

    def _event_sequence(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float,
                        tb: float, t_ns: int) -> None:
        self.event_service.current(vehicle.sysid, health.compid, msg, tg)
        self._send_events()

    def _event_error(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float,
                     tb: float, t_ns: int) -> None:
        self.event_service.unavailable(vehicle.sysid, health.compid, msg, tg)
        self._send_events()

    def _ftp(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float, tb: float,
             t_ns: int) -> None:
        self._fetched(self.event_service.ftp_reply(msg, tg), tg)
        self._send_events()

    def _send_events(self) -> None:
        if self.link is None:
            self.event_service.take_outbox()
            return
        for out in self.event_service.take_outbox():
            self.link.send(out)

    def _fetched(self, outcome: EventDefinitions | str | None, t: float) -> None:
        if isinstance(outcome, EventDefinitions):
            self.use_event_definitions(outcome)
            self._event("event_definitions", t, source=outcome.source)
        elif outcome is not None:
            self.event_definitions_problem = outcome
            self._event("event_definitions_unavailable", t, reason=outcome)

    def use_event_definitions(self, definitions: EventDefinitions) -> None:
        """Read PX4's events with ``definitions`` from now on (and the ones waiting), and
        keep them in the recording, for its replay."""
        self.event_definitions_source = definitions.source
        rec = self.recorder
        if rec is not None and hasattr(rec, "json_message"):
            try:
                rec.json_message(self.clock(), EVENT_DEFINITIONS_TOPIC, "aliv.EventDefinitions",
                                 EVENT_DEFINITIONS_SCHEMA, {"source": definitions.source,
                                                       "definitions": definitions.data})
            except Exception as exc:
                self._recording_failed(exc, self.clock())
        self.set_event_definitions(definitions)

    def _vehicle_said(self, message: VehicleMessage) -> None:
        if message.source == "event" and self.foxglove is not None and \
                self.recorder is not None:
            try:  # a STATUSTEXT is in /log already, from its message
                self.foxglove.vehicle_message(int(message.t * 1e9), message)
            except Exception as exc:
                self._recording_failed(exc, int(message.t * 1e9))
        for hook in self.vehicle_message_hooks:
            hook(message)

    def _command_ack(self, vehicle: Vehicle, health: ComponentHealth, msg, tg: float,
                     tb: float, t_ns: int) -> None:
        if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            accepted = msg.result == mavlink.MAV_RESULT_ACCEPTED
            vehicle.stream_acks["accepted" if accepted else "refused"] += 1

    # --- vehicles, reboots, link state -------------------------------------------------
    def _make_vehicle(self, sysid: int, t: float) -> Vehicle:
        return Vehicle(sysid, t, self.config)

    def _rebooted(self, vehicle: Vehicle, health: ComponentHealth, boot_s: float,
                  t: float) -> None:
        if vehicle.estimate is not None:
            self._flush_estimate(vehicle)  # the samples from before the reboot
            vehicle.estimate.reset()
        super()._rebooted(vehicle, health, boot_s, t)
        if vehicle.autopilot_compid == health.compid:
            vehicle.stream_requests = 0
            self._request_streams(vehicle, t, "vehicle rebooted")
            self._fetch_params(vehicle, t)  # a reboot may come with new parameters

    def _regained(self, vehicle: Vehicle, health: ComponentHealth, t: float) -> None:
        super()._regained(vehicle, health, t)
        if vehicle.autopilot_compid == health.compid:
            vehicle.stream_requests = 0
            self._request_streams(vehicle, t, "link regained")

    def _request_streams(self, vehicle: Vehicle, t: float, why: str) -> None:
        """Ask for the configured rates, if any were configured (by default none are: the
        vehicle keeps the rates it has, which its own ground station may rely on)."""
        if self.link is None or vehicle.autopilot_compid is None or \
                not self.link.config.rates_hz:
            return
        n = self.link.request_streams(vehicle.sysid, vehicle.autopilot_compid)
        vehicle.stream_requests += 1
        vehicle.last_stream_request_t = t
        self._event("streams_requested", t, vehicle.sysid, vehicle.autopilot_compid,
                    messages=n, reason=why)

    def periodic(self, now: float) -> None:
        """Heartbeat, link-lost checks, the ground estimate's pending samples and, once per
        tick, rates and ``link`` rows."""
        self._flush_estimates()
        if self.link is not None:
            self.link.service(now)
            if self.link.closed and not self._closed_reported:
                self._closed_reported = True
                self._event("link_closed", now, reason="the peer closed the connection")
        poll_recorder = getattr(self.recorder, "poll", None)
        if poll_recorder is not None:  # a quiet link must not hold the last chunk back
            try:
                poll_recorder()
            except Exception as exc:
                self._recording_failed(exc, int(now * 1e9))
        for h in self.health.check_silence(now):
            self._event("link_lost", now, h.sysid, h.compid,
                        silent_s=round(now - h.last_t, 3))
        self._service_params(now)
        self._fetched(self.event_service.service(now), now)
        self._send_events()
        if now < self._next_tick:
            return
        self._next_tick = now + self.config.tick_period_s
        self.health.tick(now)
        bad = self.health.counters.bad_frames
        for (sysid, compid), h in self.health.components.items():
            vehicle = self.vehicles.get(sysid)
            if vehicle is None:
                continue
            since_hb = now - h.last_heartbeat_t
            vehicle.telemetry.append("link", (
                now, math.nan, sysid, compid, h.msgs_per_s, h.bytes_per_s, h.loss_pct,
                h.recent_loss_pct, now - h.last_t, since_hb, float(h.link_lost), bad))
        self._retry_streams(now)

    def _service_params(self, now: float) -> None:
        if self.link is None:
            return
        for vehicle in self.vehicles.values():
            fetch = vehicle.params
            if fetch is None or fetch.done:
                continue
            h = self.health.components.get((vehicle.sysid, fetch.compid))
            if h is not None and h.link_lost:
                continue  # nobody to ask; the fetch goes on when the link is back
            fetch.service(self.link.mav.send, now)
            if fetch.gave_up and not fetch.reported:
                fetch.reported = True
                self._event("parameters_incomplete", now, vehicle.sysid, fetch.compid,
                            **fetch.status())

    def _retry_streams(self, now: float) -> None:
        """Ask again when none of the asked-for telemetry came (the request was lost)."""
        if self.link is None:
            return
        wanted = [n for n, hz in self.link.config.rates_hz.items() if hz > 0]
        for vehicle in self.vehicles.values():
            compid = vehicle.autopilot_compid
            if (compid is None or vehicle.stream_requests >= STREAM_RETRIES
                    or now - vehicle.last_stream_request_t < STREAM_RETRY_S):
                continue
            h = self.health.components.get((vehicle.sysid, compid))
            if h is not None and not h.link_lost and not any(h.counts.get(n) for n in wanted):
                self._request_streams(vehicle, now, "no telemetry yet")

    def _event(self, kind: str, t: float, sysid: int | None = None,
               compid: int | None = None, **details: Any) -> None:
        super()._event(kind, t, sysid, compid, **details)
        rec = self.recorder
        if rec is not None:
            try:
                rec.event(int(t * 1e9), kind, sysid=sysid, compid=compid, **details)
                if self.foxglove is not None:
                    self.foxglove.event(int(t * 1e9), kind,
                                        {"sysid": sysid, "compid": compid, **details})
            except Exception as exc:
                self._recording_failed(exc, int(t * 1e9))

    def _recording_failed(self, exc: Exception, t_ns: int) -> None:
        self.recorder_error = f"{exc.__class__.__name__}: {exc}".splitlines()[0]
        rec, self.recorder = self.recorder, None
        with contextlib.suppress(Exception):  # already failing: keep the first error
            rec.close()
        self._event("recording_failed", t_ns * 1e-9, error=self.recorder_error)

    # --- read API ----------------------------------------------------------------------
    def buffer(self, sysid: int, topic: str) -> RingBuffer | None:
        vehicle = self.vehicles.get(sysid)
        return None if vehicle is None else vehicle.telemetry.buffers.get(topic)

    def window(self, sysid: int, topic: str, seconds: float) -> dict[str, Any] | None:
        buf = self.buffer(sysid, topic)
        return None if buf is None else buf.window(seconds)

    def latest(self, sysid: int, topic: str) -> dict[str, Any] | None:
        buf = self.buffer(sysid, topic)
        return None if buf is None else buf.latest()

    def events_since(self, count: int) -> list[Event]:
        """Events numbered ``count`` and later (``event_count`` is the next number)."""
        missing = self.event_count - count
        if missing <= 0:
            return []
        return list(self.events)[-min(missing, len(self.events)):]

    @property
    def recording(self) -> list[str]:
        rec = self.recorder
        paths = getattr(rec, "paths", None) if rec is not None else None
        return [str(p) for p in paths] if paths else []

    def status(self) -> dict[str, Any]:
        """Live state of every vehicle and of the link, JSON-ready."""
        return station_status(self)

    def summary(self) -> dict[str, Any]:
        """The end-of-run summary (``aliv monitor --json``)."""
        return station_summary(self)


_EXTRA: dict[str, Callable[..., None]] = {
    "HEARTBEAT": GroundStation._heartbeat,
    "HIGHRES_IMU": GroundStation._imu,
    "HIL_SENSOR": GroundStation._imu,
    "SCALED_PRESSURE": GroundStation._pressure,
    "LOCAL_POSITION_NED": GroundStation._velocity,
    "ATTITUDE": GroundStation._attitude,
    "ATTITUDE_QUATERNION": GroundStation._attitude,
    "COMMAND_ACK": GroundStation._command_ack,
    "PARAM_VALUE": GroundStation._param_value,
    "EVENT": GroundStation._px4_event,
    "CURRENT_EVENT_SEQUENCE": GroundStation._event_sequence,
    "RESPONSE_EVENT_ERROR": GroundStation._event_error,
    "FILE_TRANSFER_PROTOCOL": GroundStation._ftp,
}
