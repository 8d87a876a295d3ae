"""MAVLink bytes into the flight schema, per vehicle: the decoding both the live ground station
and the log readers use.

:class:`MavlinkDecoder` parses chunks of bytes, keeps one :class:`VehicleState` per system id
(its :class:`~flightdata.telemetry.VehicleTelemetry` ring buffers and one
:class:`~flightdata.timesync.ClockSync` per component), maps boot times to the ground clock,
detects reboots, and counts link health (:class:`~flightdata.health.LinkHealth`) and
events. It sends nothing, records nothing and runs no estimator: those are the live station's
(:class:`groundstation.station.GroundStation`, which extends this class), so a tlog or MCAP
replayed through a bare decoder gives the same topics, units and time base as the live view of
the same bytes.

Use::

    decoder = MavlinkDecoder(DecoderConfig())
    decoder.message_hooks.append(lambda msg, t_ground: ...)   # after each decoded message
    decoder.ingest(chunk, t_ns)                               # ground time of reception, ns
    decoder.ingest_chunks(chunks, times_ns)                   # a backlog: the same, cheaper
    decoder.vehicles[1].telemetry.buffers["attitude"].last(10)

What the vehicle says to its pilot is kept in ``vehicle_messages``: STATUSTEXT, and PX4's
events (EVENT) as text once ``event_definitions`` are set (:mod:`flightdata.mavlink.px4_events`;
events that come before them wait, up to :data:`EVENTS_BEFORE_DEFINITIONS`, as
QGroundControl's do). PX4 v1.14 sends most of its events a second time as a STATUSTEXT ending
in a tab, for ground stations without events; with the definitions those copies are left out.

The dialect is ``common`` until a HEARTBEAT from ArduPilot is heard, then ``ardupilotmega``
(:func:`flightdata.mavlink.dialect.follow_heartbeat`): the frames of ArduPilot's own messages
decode from the next chunk on (those in the chunk of that first heartbeat stay unknown).

:meth:`MavlinkDecoder.ingest_chunks` takes many chunks at once (the live loop's backlog): the
same result as ``ingest`` of each in turn, with one compiled frame split over them and, from
:data:`COLUMN_BATCH` chunks on, the most frequent messages' rows in numpy columns
(:mod:`flightdata.columns`) while their vehicle, clock and health are still taken one frame at
a time, in order with the others. A subclass says which messages may be columned
(:meth:`~MavlinkDecoder._column_types`) and does its own work on them from their fields
(:meth:`~MavlinkDecoder._column_work`).

Subclasses add behaviour at named points: :meth:`_raw` (each chunk as received),
:meth:`_decoded` (each decoded message), :meth:`_new_vehicle`, :meth:`_rebooted`,
:meth:`_regained`, :meth:`_event` and :meth:`_vehicle_said`.
"""

from __future__ import annotations

import math
import sys
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

from flightdata.columns import (
    COLUMN_DECODERS,
    Columned,
    all_writers_columned,
    column_plan,
    ids_in,
)
from flightdata.flight import plain_text
from flightdata.health import ComponentHealth, HealthConfig, LinkHealth
from flightdata.mavlink.dialect import (
    MavlinkMessage,
    follow_heartbeat,
    mavlink,
    parser_dialect,
    use_dialect,
)
from flightdata.mavlink.framing import (
    COMPID,
    INCOMPAT,
    KIND,
    LENGTH,
    MESSAGE,
    MSG_ID,
    SEQ,
    START,
    SYSID,
    FrameBatch,
    FrameReader,
)
from flightdata.mavlink.px4_events import LEVELS, EventDefinitions, EventSequence, VehicleEvent
from flightdata.telemetry import (
    CLOCK_MS,
    CLOCK_US,
    CLOCK_US_OR_UNIX,
    DECODERS,
    UNIX_EPOCH_US_FLOOR,
    TelemetryConfig,
    VehicleTelemetry,
)
from flightdata.timesync import ClockSync, TimeSyncConfig

NAN = math.nan

#: HEARTBEAT types that are not vehicles: ground stations, peripherals, companions.
NOT_VEHICLE_TYPES = frozenset({
    mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_TYPE_ADSB,
    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_TYPE_CAMERA,
    mavlink.MAV_TYPE_ANTENNA_TRACKER, mavlink.MAV_TYPE_SERVO, mavlink.MAV_TYPE_FLARM,
    mavlink.MAV_TYPE_BATTERY, mavlink.MAV_TYPE_PARACHUTE, mavlink.MAV_TYPE_LOG,
    mavlink.MAV_TYPE_OSD, mavlink.MAV_TYPE_IMU, mavlink.MAV_TYPE_GPS,
    mavlink.MAV_TYPE_WINCH, mavlink.MAV_TYPE_GENERIC, mavlink.MAV_TYPE_ODID,
})


class SystemKind(StrEnum):
    """What a system id is, from what it says of itself."""

    UNKNOWN = "unknown"  # no HEARTBEAT yet (listed as a vehicle until it says otherwise)
    VEHICLE = "vehicle"  # a HEARTBEAT of an airframe type from an autopilot
    GCS = "gcs"  # QGroundControl, MAVProxy, aliv itself: MAV_TYPE_GCS
    RADIO = "radio"  # a telemetry radio (RADIO_STATUS from MAV_COMP_ID_TELEMETRY_RADIO)
    COMPANION = "companion"  # an onboard computer with a system id of its own
    PERIPHERAL = "peripheral"  # a gimbal, camera, ADS-B receiver... on its own system id


def is_vehicle_heartbeat(msg: MavlinkMessage) -> bool:
    """A HEARTBEAT from an autopilot of an airframe (not a GCS, a camera, a radio)."""
    return msg.type not in NOT_VEHICLE_TYPES and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID


def heartbeat_kind(msg: MavlinkMessage) -> SystemKind:
    if is_vehicle_heartbeat(msg):
        return SystemKind.VEHICLE
    if msg.type == mavlink.MAV_TYPE_GCS:
        return SystemKind.GCS
    if msg.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER:
        return SystemKind.COMPANION
    return SystemKind.PERIPHERAL


@dataclass(frozen=True)
class DecoderConfig:
    """What decoding needs: ring buffers, time sync, health and the event history."""

    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    timesync: TimeSyncConfig = field(default_factory=TimeSyncConfig)
    health: HealthConfig = field(default_factory=HealthConfig)
    event_history: int = 1000
    #: Treat each ingested chunk as a datagram (whole frames): a partial frame left at the end
    #: of a chunk is dropped and counted, not joined to the next chunk.
    datagrams: bool = True
    #: At most this many system ids are decoded before they send a HEARTBEAT; frames from
    #: further ones are only counted (``unheard_systems``), so that a flood of invented
    #: system ids cannot fill memory with per-vehicle buffers. A HEARTBEAT always counts.
    max_unheard_systems: int = 16


CLASSIFYING = frozenset({"HEARTBEAT", "RADIO_STATUS"})
#: what the vehicle says to its pilot (:attr:`MavlinkDecoder.vehicle_messages`)
VEHICLE_WORDS = frozenset({"STATUSTEXT", "EVENT"})
#: EVENTs kept until the definitions come (QGroundControl keeps 50)
EVENTS_BEFORE_DEFINITIONS = 50
#: Chunks from which a batch is decoded in columns: below, numpy's fixed cost per id and
#: topic (some tens of us) is more than the columns save (a few us a message).
COLUMN_BATCH = 16
#: The columned messages whose decoders check their rows' limits (``append_block`` does).
CHECKED_COLUMNS = frozenset(c.name for c in COLUMN_DECODERS.values() if c.checked)
_NAMES: dict[str, dict[int, str]] = {}


#: What is done with a columned message beyond its row: (vehicle, health, its fields, ground
#: time s, boot time s, reception time ns), as ``_decoded`` is called.
ColumnWork = Callable[[Any, ComponentHealth, Any, float, float, int], None]


def _message_names(module: ModuleType) -> dict[int, str]:
    """Id -> message name in dialect ``module``."""
    names = _NAMES.get(module.__name__)
    if names is None or len(names) != len(module.mavlink_map):
        names = _NAMES[module.__name__] = {i: cls.msgname
                                          for i, cls in module.mavlink_map.items()}
    return names


@dataclass(frozen=True)
class VehicleMessage:
    """What the vehicle told its pilot: a STATUSTEXT, or one of PX4's events as text."""

    t: float  # ground time, s since the epoch
    sysid: int
    compid: int
    severity: str  # EMERGENCY .. DEBUG
    text: str
    source: str  # "statustext" or "event"
    event: VehicleEvent | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"t": self.t, "sysid": self.sysid, "compid": self.compid,
                "severity": self.severity, "text": self.text, "source": self.source}


@dataclass(frozen=True)
class Event:
    t: float  # ground time, s since the epoch
    kind: str  # new_vehicle, vehicle_rebooted, link_lost, link_regained, link_closed, ...
    sysid: int | None = None
    compid: int | None = None
    details: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"t": self.t, "kind": self.kind, "sysid": self.sysid, "compid": self.compid,
                **self.details}


class VehicleState:
    """What decoding keeps about one system id."""

    def __init__(self, sysid: int, t: float, telemetry: TelemetryConfig,
                 timesync: TimeSyncConfig) -> None:
        self.sysid = sysid
        self.first_t = t
        self.telemetry = VehicleTelemetry(sysid, telemetry)
        self.clocks: dict[int, ClockSync] = {}
        self._timesync = timesync
        self.reboots = 0
        self.kind = SystemKind.UNKNOWN

    @property
    def listed(self) -> bool:
        """Shown and summarised as a vehicle: one, or nothing known to the contrary."""
        return self.kind in (SystemKind.VEHICLE, SystemKind.UNKNOWN)

    def classify(self, msg: MavlinkMessage, compid: int) -> None:
        """Learn what the system is from a HEARTBEAT or RADIO_STATUS. A vehicle stays one:
        its camera or companion computer may share its system id."""
        if self.kind is SystemKind.VEHICLE:
            return
        if msg._type == "HEARTBEAT":
            self.kind = heartbeat_kind(msg)
        elif compid == mavlink.MAV_COMP_ID_TELEMETRY_RADIO and self.kind is SystemKind.UNKNOWN:
            self.kind = SystemKind.RADIO

    def clock(self, compid: int) -> ClockSync:
        c = self.clocks.get(compid)
        if c is None:
            c = self.clocks[compid] = ClockSync(self._timesync)
        return c


class ColumnedBatch(NamedTuple):
    """A batch being decoded in columns: its columns, its frames' rows (FrameReader's), their
    ground and boot times (NaN until a frame is decoded), and the event frames not taken."""

    columns: Columned
    rows: np.ndarray
    t_ground: np.ndarray
    t_boot: np.ndarray
    events: list[int]


class MavlinkDecoder:
    """Bytes in, per-vehicle flight-schema topics out (see the module docstring)."""

    def __init__(self, config: DecoderConfig, parser: mavlink.MAVLink | None = None) -> None:
        self.decoder_config = config
        if parser is None:
            parser = mavlink.MAVLink(None)
            parser.robust_parsing = True
        self._parser = parser
        #: the chunks' frames, as ``parser.parse_buffer`` would give them (compiled split)
        self.frames = FrameReader(parser, config.datagrams)
        self.vehicles: dict[int, Any] = {}  # sysid -> VehicleState (or a subclass)
        #: (sysid, compid) -> (vehicle, its health, its clock): the hot path's one look-up
        self._sources: dict[tuple[int, int], tuple[Any, ComponentHealth, ClockSync]] = {}
        self.health = LinkHealth(config.health)
        self.events: deque[Event] = deque(maxlen=config.event_history)
        self.event_count = 0
        self._unheard = 0  # VehicleStates of kind UNKNOWN
        self.message_hooks: list[Callable[[MavlinkMessage, float], None]] = []
        #: PX4's event definitions (None: events wait in ``_early_events``)
        self.event_definitions: EventDefinitions | None = None
        self.vehicle_messages: deque[VehicleMessage] = deque(maxlen=config.event_history)
        self.vehicle_message_count = 0
        self._early_events: deque[tuple[MavlinkMessage, float]] = deque(
            maxlen=EVENTS_BEFORE_DEFINITIONS)
        #: per (sysid, compid): the events' sequence, so that one sent again is shown once
        self.event_sequences: dict[tuple[int, int], EventSequence] = {}
        #: while a columned batch is decoded: it, and its event frames (those of
        #: :meth:`_column_events`, in arrival order) not taken yet (:meth:`_take_events`)
        self.columned_now: ColumnedBatch | None = None

    @property
    def dialect(self) -> str:
        """The MAVLink dialect the bytes are decoded with: ``common``, or ``ardupilotmega``
        once a HEARTBEAT from ArduPilot has been heard (:mod:`flightdata.mavlink.dialect`)."""
        return parser_dialect(self._parser)

    def use_dialect(self, name: str) -> None:
        """Decode with dialect ``name`` from the next chunk on (a log reader that knows its
        vehicle's autopilot before the first frame)."""
        use_dialect(self._parser, name)

    # --- the hot path ------------------------------------------------------------------
    def ingest(self, data: bytes, t_ns: int) -> int:
        """Decode one chunk as received at ground time ``t_ns``; returns the messages it held."""
        counters = self.health.counters
        counters.bytes += len(data)
        counters.chunks += 1
        self._raw(data, t_ns)
        frames = self.frames
        truncated = frames.truncated
        msgs = frames.split(data)
        if frames.truncated != truncated:
            counters.truncated_frames += 1
        t = t_ns * 1e-9
        for msg in msgs:
            self._message(msg, t, t_ns)
        return len(msgs)

    def ingest_chunks(self, chunks: Sequence[bytes], t_ns: Sequence[int]) -> int:
        """Chunk i received at ground time ``t_ns[i]``, for each in turn: what :meth:`ingest`
        of each gives (the same topics, events, health and recording, in the same order, but
        that every chunk's raw bytes are recorded first, as read: :meth:`_raw_chunks`),
        with the frames of all split in one compiled pass (the live loop's read of a backlog,
        :meth:`groundstation.station.GroundStation.poll`) and, from :data:`COLUMN_BATCH`
        chunks on, the messages :meth:`_column_types` allows decoded in columns
        (:mod:`flightdata.columns`). Returns the messages they held."""
        if len(chunks) != len(t_ns):
            raise ValueError(f"{len(chunks)} chunks, {len(t_ns)} times")
        self._raw_chunks(chunks, t_ns)  # as read, before what they hold
        if len(chunks) >= COLUMN_BATCH and self._parser.signing.secret_key is None:
            allowed = self._column_types()
            if allowed:
                batch = self.frames.frame_rows(chunks)
                if batch is not None:  # None: an ArduPilot HEARTBEAT may switch the dialect
                    return self._ingest_columned(chunks, t_ns, batch, allowed)
        counters = self.health.counters
        message = self._message
        count = 0
        for data, t_n, (msgs, cut) in zip(chunks, t_ns, self.frames.split_chunks(chunks),
                                          strict=True):
            counters.bytes += len(data)
            counters.chunks += 1
            if cut:
                counters.truncated_frames += 1
            t = t_n * 1e-9
            for msg in msgs:
                message(msg, t, t_n)
            count += len(msgs)
        return count

    def _column_types(self) -> frozenset[str]:
        """The messages of :data:`~flightdata.columns.COLUMN_DECODERS` that may be decoded in
        columns now: their rows are the decoder's and nothing else is done with them (no
        message hook, no subclass's ``_decoded``; a subclass that knows what its own does
        with which says so here). RAW_IMU's rows are not checked, as ``append_block`` does."""
        if self.message_hooks or type(self)._decoded is not MavlinkDecoder._decoded:
            return frozenset()
        return CHECKED_COLUMNS

    def _column_work(self) -> dict[str, ColumnWork]:
        """Per columned message, what is done with each beyond its row (a subclass's
        ``_decoded`` work, given the message's fields as :meth:`Columned.values` gives
        them), in turn with the other frames; none by default."""
        return {}

    def _column_events(self) -> frozenset[str]:
        """The columned messages a subclass takes as blocks of events, in arrival order
        (:meth:`_take_events`), not one call each; none by default."""
        return frozenset()

    def _take_events(self) -> None:
        """The event frames of ``columned_now`` since the last call (``columned_now.events``:
        frame indices, emptied here), at the end of the batch or earlier when the subclass
        must see them now (before a reboot's restart); a subclass's."""
        if self.columned_now is not None:
            self.columned_now.events.clear()

    def _ingest_columned(self, chunks: Sequence[bytes], t_ns: Sequence[int],
                         batch: FrameBatch, allowed: frozenset[str]) -> int:
        """:meth:`ingest_chunks` with the frames of ``allowed`` messages in columns: each
        one's vehicle, clock and health in turn, as ``_message`` gives them, the others
        through ``_message``, then the columned rows into the ring buffers, a block per vehicle and
        topic (every writer of a topic in the batch is columned, or none is)."""
        rows = batch.rows
        module = sys.modules[type(self._parser).__module__]
        plan = column_plan(module)
        names = _message_names(module)
        ids, message = rows[:, MSG_ID], rows[:, KIND] == MESSAGE
        wanted = [i for i, (d, _) in plan.items() if d.name in allowed]
        columned = message & (rows[:, INCOMPAT] == 0) & ids_in(ids, wanted)
        columned = all_writers_columned(names, ids, message, columned, plan)
        cols = Columned(batch.data, rows[:, START], ids, np.flatnonzero(columned), plan)
        n = len(rows)
        others = iter(self.frames.messages(batch.data, rows[~columned]))
        work: list[Any] = [None] * n  # per frame: (its work, its fields) when it has work
        for name, step in self._column_work().items():
            for msg_id, where in cols.by_id.items():
                if plan[msg_id][0].name == name:
                    for i, values in zip(where.tolist(), cols.values(msg_id), strict=True):
                        work[i] = (step, values)
        event_names = self._column_events()
        is_event = np.zeros(n, dtype=np.bool_)
        for msg_id, where in cols.by_id.items():
            if plan[msg_id][0].name in event_names:
                is_event[where] = True
        tg_out = np.full(n, NAN)
        tb_out = np.full(n, NAN)
        kept = np.zeros(n, dtype=np.bool_)
        # the attitudes' times before the batch: the work of a subclass may move them on
        attitude_before = {sysid: v.telemetry.last_attitude_msg_t
                           for sysid, v in self.vehicles.items()}
        self.columned_now = ColumnedBatch(cols, rows, tg_out, tb_out, [])
        try:
            self._each_frame(chunks, t_ns, batch, cols, others, work, is_event.tolist(),
                             tg_out, tb_out, kept)
            self._take_events()
        finally:
            self.columned_now = None
        for sysid, topic, block, _, _ in cols.blocks(self.vehicles, rows[:, SYSID], kept,
                                                     tg_out, tb_out, attitude_before):
            self.vehicles[sysid].telemetry.append_block(topic.name, block)
        return n

    def _each_frame(self, chunks: Sequence[bytes], t_ns: Sequence[int], batch: FrameBatch,
                    cols: Columned, others: Iterator[MavlinkMessage], work: list[Any],
                    is_event: list[bool], tg_out: np.ndarray, tb_out: np.ndarray,
                    kept: np.ndarray) -> None:
        """The frames of a columned batch in turn, chunk by chunk as ``ingest`` takes them:
        a columned one's vehicle, clock, health and ``work`` (its ground and boot times into
        ``tg_out``, ``tb_out``, ``kept`` when decoded; an event frame into ``columned_now``'s
        events), the others through ``_message``."""
        counters = self.health.counters
        message, source_of, times_of, counted = (
            self._message, self._source, self._times, self._counted)
        rows = batch.rows
        sysids, compids = rows[:, SYSID].tolist(), rows[:, COMPID].tolist()
        seqs, lengths = rows[:, SEQ].tolist(), rows[:, LENGTH].tolist()
        mtypes, topics, clocks, boots = cols.names, cols.topics, cols.clocks, cols.boots
        cut, row_ends = batch.cut.tolist(), batch.row_ends.tolist()
        assert self.columned_now is not None
        event = self.columned_now.events.append
        i = 0
        for c, (data, t_n) in enumerate(zip(chunks, t_ns, strict=True)):
            counters.bytes += len(data)
            counters.chunks += 1
            if cut[c]:
                counters.truncated_frames += 1
            t = t_n * 1e-9
            while i < row_ends[c]:
                mtype = mtypes[i]
                if mtype is None:  # one by one
                    message(next(others), t, t_n)
                    i += 1
                    continue
                # _message's steps for a message whose only state is its clock
                source = source_of(sysids[i], compids[i], mtype, t)
                if source is not None:
                    tg, tb = t, NAN
                    clock = clocks[i]
                    if clock is not None:
                        tg, tb = times_of(source, clock, boots[i], t)
                    tg_out[i], tb_out[i], kept[i] = tg, tb, True
                    telemetry = source[0].telemetry
                    if topics[i] not in telemetry.buffers:  # where its first row would be
                        telemetry.buffer(topics[i])
                    counted(source[1], seqs[i], mtype, lengths[i], t)
                    step = work[i]
                    if step is not None:  # where _message calls _decoded
                        step[0](source[0], source[1], step[1], tg, tb, t_n)
                    if is_event[i]:
                        event(i)
                i += 1

    def _message(self, msg: MavlinkMessage, t: float, t_ns: int) -> None:
        header = msg._header
        if header.msgId < 0:
            self._not_decoded(msg, msg._type, t)
            return
        mtype = msg._type
        source = self._source(header.srcSystem, header.srcComponent, mtype, t)
        if source is None:
            return
        vehicle, health, _ = source
        if mtype in CLASSIFYING and vehicle.kind is not SystemKind.VEHICLE:
            was_unheard = vehicle.kind is SystemKind.UNKNOWN
            vehicle.classify(msg, header.srcComponent)
            if mtype == "HEARTBEAT":
                follow_heartbeat(self._parser, msg)  # ArduPilot: ardupilotmega from now on
            if was_unheard and vehicle.kind is not SystemKind.UNKNOWN:
                self._unheard -= 1
        entry = DECODERS.get(mtype)
        tg, tb = t, NAN
        if entry is not None:
            decoder, clock = entry
            if clock is not None:
                tg, tb = self._times(source, clock, msg.time_boot_ms * 1e-3 if clock is CLOCK_MS
                                     else msg.time_usec * 1e-6, t)
            decoder(vehicle.telemetry, msg, tg, tb)
        self._counted(health, header.seq, mtype, len(msg._msgbuf), t)
        if mtype in VEHICLE_WORDS:
            self._words(msg, mtype, t)
        self._decoded(vehicle, health, msg, tg, tb, t_ns)
        for hook in self.message_hooks:
            hook(msg, tg)

    # --- the steps of a message (the tlog reader's columns take them too) -----------------
    def _source(self, sysid: int, compid: int, mtype: str, t: float
                ) -> tuple[Any, ComponentHealth, ClockSync] | None:
        """(vehicle, health, clock) of the component a frame of type ``mtype`` came from at
        ground time ``t`` (s); None when it is only counted (too many systems unheard)."""
        source = self._sources.get((sysid, compid))  # one look-up per message
        if source is None:
            source = self._new_source(sysid, compid, mtype, t)
            if source is None:
                return None
        elif source[1].link_lost:
            self._regained(source[0], source[1], t)
        return source

    def _new_source(self, sysid: int, compid: int, mtype: str, t: float
                    ) -> tuple[Any, ComponentHealth, ClockSync] | None:
        """The first frame of a component: its vehicle (new, unless too many systems have
        not sent a HEARTBEAT: then None, the frame is only counted), health and clock."""
        vehicle = self.vehicles.get(sysid)
        if vehicle is None:
            if mtype != "HEARTBEAT" and self._unheard >= self.decoder_config.max_unheard_systems:
                self.health.counters.unheard_system(sysid)
                return None
            vehicle = self._new_vehicle(sysid, compid, mtype, t)
            self._unheard += 1
        health = self.health.component(sysid, compid, t)
        source = self._sources[(sysid, compid)] = (vehicle, health, vehicle.clock(compid))
        return source

    def _times(self, source: tuple[Any, ComponentHealth, ClockSync], clock: str, tb: float,
               t: float) -> tuple[float, float]:
        """(ground time, boot time) of a message received at ``t`` and stamped ``tb`` (s) by
        a clock of kind ``clock``; the boot time NaN when the stamp is none (0 or UTC)."""
        if tb == 0.0:  # an unset stamp: no boot time
            return t, NAN
        vehicle, health, sync = source
        if clock is CLOCK_MS or clock is CLOCK_US:
            tg, rebooted = sync.observe(tb, t)
            if rebooted:
                self._rebooted(vehicle, health, tb, t)
            return tg, tb
        if clock is CLOCK_US_OR_UNIX:
            if tb * 1e6 > UNIX_EPOCH_US_FLOOR:  # a UTC time, not the boot clock
                return t, NAN
            return (sync.to_ground(tb) if sync.synced else t), tb
        tb = sync.unwrap_us32(tb)  # CLOCK_US32
        return (sync.to_ground(tb) if sync.synced else t), tb

    def _counted(self, health: ComponentHealth, seq: int, mtype: str, nbytes: int,
                 t: float) -> None:
        """A decoded frame into its component's health: sequence, counts, bytes, time."""
        health.sequence(seq, t)
        health.counts[mtype] += 1
        health.bytes += nbytes
        health.last_t = t
        self.health.counters.frames += 1

    # --- what the vehicle says -----------------------------------------------------------
    def _words(self, msg: MavlinkMessage, mtype: str, t: float) -> None:
        header = msg._header
        if mtype == "EVENT":
            key = (header.srcSystem, header.srcComponent)
            sequence = self.event_sequences.get(key)
            if sequence is None:
                sequence = self.event_sequences[key] = EventSequence()
            if not sequence.take(msg.sequence):
                return  # one already had, sent again
            if self.event_definitions is None:
                self._early_events.append((msg, t))
            else:
                self._vehicle_event(msg, t)
            return
        text = msg.text.decode("utf-8", "replace") if isinstance(msg.text, bytes) \
            else str(msg.text)
        if text.endswith("\t") and self.event_definitions is not None:
            return  # PX4's copy of an event, for ground stations without events
        # MAV_SEVERITY is the events' log level for a person: the same eight names
        severity = LEVELS[msg.severity] if 0 <= msg.severity < 8 else \
            str(msg.severity)
        self._said(VehicleMessage(t, header.srcSystem, header.srcComponent, severity,
                                  plain_text(text), "statustext"))

    def _vehicle_event(self, msg: MavlinkMessage, t: float) -> VehicleEvent | None:
        assert self.event_definitions is not None
        header = msg._header
        event = self.event_definitions.event(msg, header.srcSystem, header.srcComponent)
        if event.for_people:
            self._said(VehicleMessage(t, event.sysid, event.compid, event.severity, event.text,
                                      "event", event))
        return event

    def set_event_definitions(self, definitions: EventDefinitions) -> None:
        """PX4's event definitions; the events that came before them are read now."""
        self.event_definitions = definitions
        early, self._early_events = list(self._early_events), deque(
            maxlen=EVENTS_BEFORE_DEFINITIONS)
        for msg, t in early:
            self._vehicle_event(msg, t)

    def _said(self, message: VehicleMessage) -> None:
        self.vehicle_messages.append(message)
        self.vehicle_message_count += 1
        self._vehicle_said(message)

    def _not_decoded(self, msg: MavlinkMessage, mtype: str, t: float) -> None:
        counters = self.health.counters
        if mtype == "BAD_DATA":
            counters.bad_data(msg.reason, len(msg.data))
            return
        # UNKNOWN_<id>: a well-formed frame of an id the dialect lacks; its CRC cannot be
        # checked, so it only counts against a component already heard in good frames.
        buf = msg.data
        if len(buf) >= 10 and buf[0] == mavlink.PROTOCOL_MARKER_V2:
            seq, sysid, compid = buf[4], buf[5], buf[6]
            msg_id = buf[7] | (buf[8] << 8) | (buf[9] << 16)
        elif len(buf) >= 6:
            seq, sysid, compid, msg_id = buf[2], buf[3], buf[4], buf[5]
        else:
            counters.other_errors += 1
            return
        counters.unknown_id(msg_id)
        health = self.health.components.get((sysid, compid))
        if health is not None:
            health.sequence(seq, t)
            health.counts[mtype] += 1
            health.bytes += len(buf)
            health.last_t = t

    def vehicle_ids(self) -> list[int]:
        """The system ids that are vehicles (not ground stations, radios, companions).

        Those that sent a vehicle's HEARTBEAT; only while none has, the systems not heard
        in any HEARTBEAT yet (a recording without heartbeats still shows its vehicle), so
        that frames from invented system ids beside a real vehicle are never listed."""
        heard = sorted(s for s, v in self.vehicles.items() if v.kind is SystemKind.VEHICLE)
        return heard or sorted(s for s, v in self.vehicles.items() if v.listed)

    def is_listed(self, vehicle: VehicleState) -> bool:
        """Whether :meth:`vehicle_ids` lists this system."""
        return vehicle.kind is SystemKind.VEHICLE or (
            vehicle.listed and not any(v.kind is SystemKind.VEHICLE
                                       for v in self.vehicles.values()))

    # --- points where a subclass adds behaviour ------------------------------------------
    def _raw_chunks(self, chunks: Sequence[bytes], t_ns: Sequence[int]) -> None:
        """The chunks of one :meth:`ingest_chunks`, each at its time, before they are decoded
        (a subclass that records them may take them at once)."""
        for data, t_n in zip(chunks, t_ns, strict=True):
            self._raw(data, t_n)

    def _raw(self, data: bytes, t_ns: int) -> None:
        """Each chunk, before it is parsed (the live station records it here)."""

    def _decoded(self, vehicle: Any, health: ComponentHealth, msg: MavlinkMessage, tg: float,
                 tb: float, t_ns: int) -> None:
        """Each decoded message, after its topics and health are updated."""

    def _make_vehicle(self, sysid: int, t: float) -> VehicleState:
        c = self.decoder_config
        return VehicleState(sysid, t, c.telemetry, c.timesync)

    def _new_vehicle(self, sysid: int, compid: int, mtype: str, t: float) -> Any:
        vehicle = self.vehicles[sysid] = self._make_vehicle(sysid, t)
        self._event("new_vehicle", t, sysid, compid, first_message=mtype,
                    vehicles=len(self.vehicles))
        return vehicle

    def _rebooted(self, vehicle: Any, health: ComponentHealth, boot_s: float,
                  t: float) -> None:
        vehicle.reboots += 1
        health.reboots += 1
        health.restart_sequence()
        self._event("vehicle_rebooted", t, vehicle.sysid, health.compid,
                    boot_s=round(boot_s, 6), reboots=vehicle.reboots)

    def _regained(self, vehicle: Any, health: ComponentHealth, t: float) -> None:
        self.health.regained(health)
        self._event("link_regained", t, vehicle.sysid, health.compid,
                    silent_s=round(t - health.last_t, 3))

    def _event(self, kind: str, t: float, sysid: int | None = None,
               compid: int | None = None, **details: Any) -> None:
        self.events.append(Event(t, kind, sysid, compid, details))
        self.event_count += 1

    def _vehicle_said(self, message: VehicleMessage) -> None:
        """Each message for the pilot, as it is kept (the live station shows and records
        it here)."""
