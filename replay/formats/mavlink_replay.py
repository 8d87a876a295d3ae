"""MAVLink bytes into a flight, through the live ground station's own decoding.

:class:`StationReplay` feeds bytes to a :class:`flightdata.decoder.MavlinkDecoder` (the
part of the live ground station that decodes: no link, no recorder, no ground estimate) with
:meth:`~flightdata.decoder.MavlinkDecoder.ingest`, the live hot path: the same decoders,
units, output mapping, boot-time to ground-time mapping and reboot handling, so a replayed
log and the live view of the same bytes agree. The station keeps its topics in
ring buffers; the replay drains them (the rows added since the last drain) before they can
wrap, so a log of any length fits. A message hook collects what the topics do not hold:
HEARTBEAT facts per system, STATUSTEXT, PARAM_VALUE, AUTOPILOT_VERSION.

:meth:`StationReplay.flight_parts` then picks the vehicle (the system with a vehicle
heartbeat and the most frames; other systems are reported, not merged), builds the schema
tables (log-only columns NaN), derives the ``mag`` topic from the imu rows with a fresh SI
reading, applies the output-naming rule (:mod:`replay.formats.output_names`) and words the warnings.
"""

from __future__ import annotations

import math
import sys
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flightdata import schema
from flightdata.columns import (
    Columned,
    Plan,
    all_writers_columned,
    blank_invalid,
    column_plan,
)
from flightdata.decoder import (
    DecoderConfig,
    MavlinkDecoder,
    VehicleState,
    is_vehicle_heartbeat,
)
from flightdata.mavlink.dialect import ARDUPILOT_DIALECT, mavlink, parser_dialect
from flightdata.mavlink.framing import IFLAG_SIGNED, MESSAGE, crc_extra_table
from flightdata.mavlink.param_values import decode_value
from flightdata.mavlink.px4_events import EventDefinitions
from flightdata.telemetry import TelemetryConfig, VehicleTelemetry
from flightdata.topics import Table, concat, sort_by_time, table
from replay.formats.options import ReadOptions
from replay.formats.output_names import apply_names, decide, enum_name, mavlink_can_be_aliv3
from replay.formats.tlog_frames import (
    COMPID,
    LENGTH,
    MSG_ID,
    SEQ,
    START,
    SYSID,
    VERSION,
    verdicts,
)

#: Ring-buffer rows per topic; drained at half of it.
CAPACITY = 8192
#: Frames split and decoded per batch by :meth:`StationReplay.ingest_frames`: each message
#: adds at most one row to a topic, so a batch cannot wrap a ring buffer between drains.
BATCH = CAPACITY // 2
#: Bytes of frames split per call (``FrameReader`` allocates its table by the chunk's size)
SPLIT_BYTES = 3000
HEARTBEAT_ID = 0
#: Messages the hook keeps beyond the topics (the vehicle's words, STATUSTEXT and PX4's
#: events, are the decoder's ``vehicle_messages``).
HOOKED = frozenset({"HEARTBEAT", "PARAM_VALUE", "AUTOPILOT_VERSION"})
#: a log's messages are all kept (the live station keeps the last thousand)
MESSAGE_HISTORY = 10 ** 6
#: Backward steps of ``t`` smaller than this are the time sync's own (its offset estimate
#: falls as a lower latency is seen): sorted silently.
BACKWARD_QUIET_S = 1.0
_MAG_FRESH = 0x1C0  # HIGHRES_IMU / HIL_SENSOR fields_updated: xmag, ymag, zmag


@dataclass
class SystemFacts:
    """What one system's HEARTBEAT and AUTOPILOT_VERSION said."""

    autopilot: int | None = None
    vehicle_type: int | None = None
    compid: int | None = None
    firmware: str | None = None
    heartbeats: int = 0


@dataclass
class FlightParts:
    """Everything of a Flight but the format and path."""

    topics: dict[str, Table]
    vehicle: dict[str, str]
    parameters: dict[str, float]
    parameter_changes: list[tuple[float, str, float]]
    messages: list[tuple[float, str, str]]
    warnings: list[str]
    sources: dict[str, str] = field(default_factory=dict)


class StationReplay:
    """A ground station fed from a log; drains its ring buffers as they fill."""

    def __init__(self, options: ReadOptions, datagrams: bool,
                 event_definitions: EventDefinitions | None = None) -> None:
        self.options = options
        caps = {tp.name: CAPACITY for tp in schema.TOPICS}
        config = DecoderConfig(
            datagrams=datagrams, event_history=MESSAGE_HISTORY,
            telemetry=TelemetryConfig(output_mapping=options.output_mapping,
                                      capacity_by_topic=caps, default_capacity=CAPACITY))
        self.decoder = ReplayDecoder(config)
        if event_definitions is not None:  # PX4's events read as the live station read them
            self.decoder.set_event_definitions(event_definitions)
        self.decoder.message_hooks.append(self._hook)
        self.decoder.column_safe_hooks.append(self._hook)  # it keeps no columned message
        self._parts: dict[tuple[int, str], list[dict[str, np.ndarray]]] = defaultdict(list)
        self._seen: dict[tuple[int, str], int] = {}
        self._drained_at = 0
        self.systems: dict[int, SystemFacts] = defaultdict(SystemFacts)
        self.params: list[tuple[float, int, str, float, int]] = []  # t, sysid, name, raw, type

    # --- feeding ---------------------------------------------------------------------------
    def ingest(self, data: bytes, t_ns: int) -> None:
        decoder = self.decoder
        decoder.ingest(data, t_ns)
        if decoder.health.counters.frames - self._drained_at >= CAPACITY // 2:
            self.drain()

    def ingest_frames(self, data: bytes, rows: np.ndarray, t_ns: np.ndarray) -> None:
        """Whole frames of ``data`` (``rows``: :mod:`replay.formats.tlog_frames`'s columns of
        each), frame i received at ``t_ns[i]``: what :meth:`ingest` of each in turn gives,
        at a fraction of its cost (:meth:`ReplayDecoder.ingest_frames`)."""
        for lo in range(0, rows.shape[0], BATCH):
            self.decoder.ingest_frames(data, rows[lo:lo + BATCH], t_ns[lo:lo + BATCH])
            self.drain()

    def drain(self) -> None:
        """Move the rows added since the last drain out of the ring buffers."""
        self._drained_at = self.decoder.health.counters.frames
        pending = self.decoder.pending
        for sysid, vehicle in self.decoder.vehicles.items():
            for name, buf in vehicle.telemetry.buffers.items():
                key = (sysid, name)
                new = buf.total - self._seen.get(key, 0)
                if new > 0:
                    if new > buf.capacity:  # cannot happen when drained in time
                        raise RuntimeError(f"replay buffer of {name} overflowed")
                    self._parts[key].append(buf.last(new))
                    self._seen[key] = buf.total
                blocks = pending.pop(key, None)  # rows decoded in columns (never both)
                if blocks:
                    self._parts[key].extend(blocks)

    def _hook(self, msg: Any, tg: float) -> None:
        mtype = msg._type
        if mtype not in HOOKED:
            return
        sysid = msg._header.srcSystem
        if mtype == "HEARTBEAT":
            facts = self.systems[sysid]
            facts.heartbeats += 1
            if is_vehicle_heartbeat(msg):
                facts.autopilot, facts.vehicle_type = msg.autopilot, msg.type
                facts.compid = msg._header.srcComponent
            elif facts.vehicle_type is None:
                facts.vehicle_type = msg.type
        elif mtype == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else \
                msg.param_id.decode("ascii", "replace")
            self.params.append((tg, sysid, name.rstrip("\0"), msg.param_value, msg.param_type))
        elif mtype == "AUTOPILOT_VERSION":
            v = msg.flight_sw_version
            custom = bytes(msg.flight_custom_version).rstrip(b"\0").decode("ascii", "replace")
            text = f"v{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}"
            self.systems[sysid].firmware = text + (f" (git {custom})" if custom else "")

    # --- the flight ------------------------------------------------------------------------
    def main_sysid(self, frames_by_sysid: Counter[int] | None = None) -> int | None:
        """The vehicle: a system with a vehicle heartbeat and the most frames (or rows)."""
        if frames_by_sysid is None:
            frames_by_sysid = Counter()
            for (sysid, _), parts in self._parts.items():
                frames_by_sysid[sysid] += sum(len(p["t"]) for p in parts)
        vehicles = [s for s, f in self.systems.items() if f.autopilot is not None]
        pool = vehicles or list(frames_by_sysid) or list(self.decoder.vehicles)
        if not pool:
            return None
        return max(pool, key=lambda s: frames_by_sysid.get(s, 0))

    def flight_parts(self, frames_by_sysid: Counter[int] | None = None) -> FlightParts:
        self.drain()
        sysid = self.main_sysid(frames_by_sysid)
        warnings: list[str] = []
        topics: dict[str, Table] = {}
        if sysid is not None:
            backward: dict[str, float] = {}
            for (s, name), parts in self._parts.items():
                if s != sysid:
                    continue
                joined = concat(parts)
                if joined is None:
                    continue
                tab = table(name, joined)
                jump = _largest_backward_step(tab["t"])
                tab, _ = sort_by_time(tab)
                if jump > BACKWARD_QUIET_S:
                    backward[name] = jump
                topics[name] = tab
            if backward:
                listed = ", ".join(f"{k} {v:.1f} s" for k, v in backward.items())
                warnings.append(f"time went backwards (the largest step per topic: {listed}):"
                                " rows put in time order")
        derived = mag_from_imu(topics.get("imu"))
        if derived is not None:
            topics["mag"] = derived
        facts = self.systems.get(sysid, SystemFacts()) if sysid is not None else SystemFacts()
        vehicle = self._vehicle(sysid, facts)
        if "actuator_outputs" in topics:
            warnings += self._name_outputs(topics["actuator_outputs"], facts, vehicle)
        warnings += self._station_warnings(sysid)
        parameters, changes = self._parameters(sysid, facts)
        messages = [(m.t, m.severity, m.text) for m in self.decoder.vehicle_messages
                    if m.sysid == sysid]
        for event in self.decoder.events:
            if event.kind == "vehicle_rebooted" and event.sysid == sysid:
                messages.append((event.t, "EVENT", f"vehicle rebooted (boot time "
                                 f"{event.details.get('boot_s')} s)"))
        messages.sort(key=lambda m: m[0])
        heard: Counter[str] = Counter()
        for (s, _), health in self.decoder.health.components.items():
            if s == sysid:
                heard.update(health.counts)
        sources = {}
        for name in topics:
            names = [m for m in schema.TOPICS_BY_NAME[name].sources if heard.get(m)]
            sources[name] = "MAVLink " + ", ".join(names) if names else (
                "imu rows with a fresh SI magnetometer reading" if name == "mag" else "")
        return FlightParts(topics, vehicle, parameters, changes, messages, warnings, sources)

    def _vehicle(self, sysid: int | None, facts: SystemFacts) -> dict[str, str]:
        out: dict[str, str] = {}
        if sysid is None:
            return out
        out["sysid"] = str(sysid)
        if facts.autopilot is not None:
            out["autopilot"] = enum_name("MAV_AUTOPILOT", facts.autopilot)
            out["vehicle_type"] = enum_name("MAV_TYPE", facts.vehicle_type)
            out["compid"] = str(facts.compid)
        if facts.firmware:
            out["firmware"] = facts.firmware
        return out

    def _name_outputs(self, outputs: Table, facts: SystemFacts,
                      vehicle: dict[str, str]) -> list[str]:
        could_be, why = mavlink_can_be_aliv3(facts.autopilot, facts.vehicle_type)
        named = decide(self.options.name_outputs, could_be)
        if not named:  # the live decoder named them: blank
            apply_names(outputs, self.options.output_mapping, False)
            vehicle["output_names"] = f"raw channels servo1..16 only ({why})"
            return []
        vehicle["output_names"] = "m1..s_theta4 from channels " + ", ".join(
            f"{name}=servo{i + 1}" for i, name in enumerate(self.options.output_mapping))
        if not could_be:
            return [f"actuator_outputs named by the ALIV3's output mapping as asked, although "
                    f"{why}"]
        return []

    def _station_warnings(self, sysid: int | None) -> list[str]:
        out = []
        decoder = self.decoder
        vehicle = decoder.vehicles.get(sysid) if sysid is not None else None
        if vehicle is not None:
            invalid = vehicle.telemetry.invalid_values
            if invalid:
                listed = ", ".join(f"{k} {v}" for k, v in invalid.items())
                out.append(f"values out of range or NaN stored as NaN: {listed}")
            if vehicle.reboots:
                times = "once" if vehicle.reboots == 1 else f"{vehicle.reboots} times"
                out.append(f"the vehicle rebooted {times} during the log (its boot clock "
                           "restarted)")
        others = sorted(s for s in decoder.vehicles if s != sysid)
        if others:
            named = ", ".join(
                f"{s} ({enum_name('MAV_TYPE', self.systems[s].vehicle_type)})"
                if s in self.systems and self.systems[s].vehicle_type is not None else str(s)
                for s in others)
            out.append(f"other systems heard, not in the topics: {named}")
        return out

    def _parameters(self, sysid: int | None, facts: SystemFacts
                    ) -> tuple[dict[str, float], list[tuple[float, str, float]]]:
        bytewise = facts.autopilot == mavlink.MAV_AUTOPILOT_PX4
        params: dict[str, float] = {}  # the first value heard
        current: dict[str, float] = {}
        changes: list[tuple[float, str, float]] = []
        for t, s, name, raw, ptype in self.params:
            if s != sysid:
                continue
            value = decode_value(raw, ptype, bytewise)
            if name not in params:
                params[name] = current[name] = value
            elif not _same(current[name], value):
                current[name] = value
                changes.append((t, name, value))
        return params, changes


class ReplayTelemetry(VehicleTelemetry):
    """A replayed vehicle's telemetry: notes at which frame of the replay (the decoder's
    ``position``) each topic's first invalid value came, so that the counts of values
    blanked in columns join ``invalid_values`` in the order counting one by one gives."""

    def __init__(self, sysid: int, config: TelemetryConfig, decoder: ReplayDecoder) -> None:
        super().__init__(sysid, config)
        self._decoder = decoder
        self.first_invalid: dict[str, int] = {}

    def _blank(self, checked: Any, row: tuple) -> tuple:
        self.first_invalid.setdefault(checked.topic, self._decoder.position)
        return super()._blank(checked, row)


class ReplayDecoder(MavlinkDecoder):
    """The decoder of a replay: the live one, and a way to feed it many frames at once
    (:meth:`ingest_frames`) with the messages of :data:`~flightdata.columns.
    COLUMN_DECODERS` decoded in columns."""

    #: decode in columns (False: every message one by one through ``_message``)
    columns = True

    def __init__(self, config: DecoderConfig, parser: mavlink.MAVLink | None = None) -> None:
        super().__init__(config, parser)
        #: message hooks that do nothing with the columned messages (they are not called
        #: for those); another hook in ``message_hooks`` turns the columns off
        self.column_safe_hooks: list[Callable[[Any, float], None]] = []
        #: (sysid, topic) -> rows decoded in columns, for the replay to drain
        self.pending: dict[tuple[int, str], list[dict[str, np.ndarray]]] = defaultdict(list)
        #: frames taken by ingest_frames so far
        self.position = 0

    def _make_vehicle(self, sysid: int, t: float) -> VehicleState:
        vehicle = super()._make_vehicle(sysid, t)
        vehicle.telemetry = ReplayTelemetry(sysid, self.decoder_config.telemetry, self)
        return vehicle

    def ingest_frames(self, data: bytes, rows: np.ndarray, t_ns: np.ndarray) -> None:
        """Whole frames of ``data`` (``rows``: :mod:`replay.formats.tlog_frames`'s columns of
        each: START, LENGTH, MSG_ID, SYSID, COMPID, SEQ, VERSION), frame i received at
        ``t_ns[i]``: what :meth:`ingest` of each in turn does (``_raw`` aside: a replay's bytes
        are recorded already), the same topics, events, health and counters.

        The frames' verdicts come from one compiled pass; the messages of the columned ids
        (:mod:`flightdata.columns`) get their clocks, vehicles and health one by
        one here, as ``_message`` gives them, and their rows in columns afterwards (in
        :attr:`pending`); the other frames are split into pymavlink's messages a few KiB at a
        time and go through ``_message``. A HEARTBEAT may switch the dialect
        (:func:`~flightdata.mavlink.dialect.follow_heartbeat`): the frames after it are then
        taken again, with the new one."""
        done = 0
        while done < rows.shape[0]:
            done += self._ingest_frames(data, rows[done:], t_ns[done:])

    def _column_plan(self, module: Any) -> Plan:
        """The dialect's ids decoded in columns, with their decoders and payload dtypes."""
        return column_plan(module)

    def _in_columns(self, data: bytes, rows: np.ndarray, kind: np.ndarray,
                    module: Any) -> np.ndarray:
        """Which frames are decoded in columns: messages (CRC checked) of a columned id,
        unsigned (a signed one counts in the parser's signing), of topics whose every writer
        among these frames is one of them (a topic's rows come one way or the other)."""
        n = rows.shape[0]
        none = np.zeros(n, dtype=np.bool_)
        if (not self.columns or self._parser.signing.secret_key is not None
                or any(h not in self.column_safe_hooks for h in self.message_hooks)
                or type(self)._decoded is not MavlinkDecoder._decoded):
            return none
        plan = self._column_plan(module)
        ids = rows[:, MSG_ID]
        message = kind == MESSAGE
        buf = np.frombuffer(data, dtype=np.uint8)
        signed = (rows[:, VERSION] == 2) & ((buf[rows[:, START] + 2] & IFLAG_SIGNED) != 0)
        columned = message & ~signed & np.isin(ids, np.fromiter(plan, np.int64, len(plan)))
        names = {msg_id: cls.msgname for msg_id, cls in module.mavlink_map.items()}
        return all_writers_columned(names, ids, message, columned, plan)

    def _ingest_frames(self, data: bytes, rows: np.ndarray, t_ns: np.ndarray) -> int:
        """:meth:`ingest_frames` up to a switch of dialect; returns the frames taken."""
        parser = self._parser
        module = sys.modules[type(parser).__module__]
        kind, _ = verdicts(data, rows, crc_extra_table(module))
        columned = self._in_columns(data, rows, kind, module)
        batch = Columned(data, rows[:, START], rows[:, MSG_ID], np.flatnonzero(columned),
                         self._column_plan(module))
        # follow_heartbeat switches a parser to ardupilotmega, once: until then a HEARTBEAT
        # ends a split, so that no frame after it is split with the old dialect
        others = self._messages(data, rows[~columned],
                                parser_dialect(parser) != ARDUPILOT_DIALECT)
        base = self.position
        taken, tg, tb = self._decode(rows, t_ns, batch, others)
        counters = self.health.counters
        counters.bytes += int(rows[:taken, LENGTH].sum())
        counters.chunks += taken
        self.position = base + taken
        kept = np.array([t is not None for t in tg[:taken]] + [False] * (rows.shape[0] - taken),
                        dtype=np.bool_)
        tg_array = np.array([math.nan if t is None else t for t in tg], dtype=np.float64)
        self._column_rows(rows, batch, kept, tg_array, np.array(tb), base)
        return taken

    def _decode(self, rows: np.ndarray, t_ns: np.ndarray, batch: Columned,
                others: Iterator[Any]) -> tuple[int, list[float | None], list[float]]:
        """Each frame in turn: a columned one's vehicle, health and clock as
        ``MavlinkDecoder._message`` gives them (its row comes in columns, afterwards), the
        others through ``_message``. Returns (frames taken: fewer when the dialect switched,
        then each columned frame's ground time, None when not decoded, and boot time)."""
        n = rows.shape[0]
        tg_out: list[float | None] = [None] * n
        tb_out: list[float] = [math.nan] * n
        message = self._message
        dialect = type(self._parser)
        nan = math.nan
        base = self.position
        sysids, compids = rows[:, SYSID].tolist(), rows[:, COMPID].tolist()
        seqs, lengths = rows[:, SEQ].tolist(), rows[:, LENGTH].tolist()
        times, boots = t_ns.tolist(), batch.boots
        topics, clocks = batch.topics, batch.clocks
        for i, mtype in enumerate(batch.names):
            t_n = times[i]
            t = t_n * 1e-9
            if mtype is None:  # one by one
                self.position = base + i
                msg = next(others)
                message(msg, t, t_n)
                if msg._type == "HEARTBEAT" and type(self._parser) is not dialect:
                    return i + 1, tg_out, tb_out  # the rest again, with the new dialect
                continue
            # _message's steps for a message with no state but its clock (not classifying,
            # not the vehicle's words, not hooked), its decoder aside
            source = self._source(sysids[i], compids[i], mtype, t)
            if source is None:
                continue
            tg, tb = t, nan
            clock = clocks[i]
            if clock is not None:
                tg, tb = self._times(source, clock, boots[i], t)
            tg_out[i], tb_out[i] = tg, tb
            telemetry = source[0].telemetry
            if topics[i] not in telemetry.buffers:  # created where its first row would be
                telemetry.buffer(topics[i])
            self._counted(source[1], seqs[i], mtype, lengths[i], t)
        return n, tg_out, tb_out

    def _messages(self, data: bytes, rows: np.ndarray, heartbeat_ends: bool
                  ) -> Iterator[Any]:
        """pymavlink's messages of whole frames, one each, split a few KiB at a time (the
        frame reader sizes its table by its chunk), and up to each HEARTBEAT when
        ``heartbeat_ends`` (the dialect may switch after it)."""
        view = memoryview(data)
        spans = rows[:, [START, LENGTH, MSG_ID]].tolist()
        group: list[memoryview] = []
        size = 0
        for k, (start, length, msg_id) in enumerate(spans):
            group.append(view[start:start + length])
            size += length
            if (size > SPLIT_BYTES or k == len(spans) - 1
                    or (heartbeat_ends and msg_id == HEARTBEAT_ID)):
                msgs = self.frames.split(b"".join(group))
                if len(msgs) != len(group):
                    raise ValueError("ingest_frames takes whole frames, one each")
                yield from msgs
                group, size = [], 0

    def _column_rows(self, rows: np.ndarray, batch: Columned, kept: np.ndarray,
                     tg: np.ndarray, tb: np.ndarray, base: int) -> None:
        """The rows of the columned frames that were decoded, per vehicle and topic in the
        frames' order, into :attr:`pending`; and what their decoders leave behind in the
        vehicle's telemetry (the last attitude's time and pose, the last position)."""
        touched = set()
        for sysid, topic, block, at, checked in batch.blocks(
                self.vehicles, rows[:, SYSID], kept, tg, tb):
            telemetry = self.vehicles[sysid].telemetry
            name = topic.name
            count, first = blank_invalid(topic, block, checked)
            if count:
                telemetry.invalid_values[name] += count
                telemetry.first_invalid.setdefault(name, base + int(at[first]))
                touched.add(sysid)
            self.pending[(sysid, name)].append(
                {column: block[:, j] for j, column in enumerate(topic.column_names)})
        for sysid in touched:  # the order of first invalid values, as one by one
            telemetry = self.vehicles[sysid].telemetry
            first = telemetry.first_invalid
            telemetry.invalid_values = Counter(dict(sorted(
                telemetry.invalid_values.items(), key=lambda kv: first.get(kv[0], -1))))


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _largest_backward_step(t: np.ndarray) -> float:
    if t.shape[0] < 2:
        return 0.0
    with np.errstate(invalid="ignore"):
        d = np.diff(t)
    neg = d[d < 0]
    return float(-neg.min()) if neg.size else 0.0


def mag_from_imu(imu: Table | None) -> Table | None:
    """The ``mag`` topic from imu rows with a fresh SI reading: HIGHRES_IMU / HIL_SENSOR
    where fields_updated has the three mag bits, SCALED_IMU always (RAW_IMU counts: never)."""
    if imu is None:
        return None
    src = imu["msg_id"]
    updated = np.nan_to_num(imu["fields_updated"]).astype(np.int64)
    fresh = (((src == schema.IMU_SOURCE_HIGHRES) | (src == schema.IMU_SOURCE_HIL_SENSOR))
             & ((updated & _MAG_FRESH) == _MAG_FRESH)) | (src == schema.IMU_SOURCE_SCALED)
    fresh &= imu["raw_counts"] != 1
    fresh &= np.isfinite(imu["mag_x"]) & np.isfinite(imu["mag_y"]) & np.isfinite(imu["mag_z"])
    if not fresh.any():
        return None
    return table("mag", {"t": imu["t"][fresh], "t_boot_s": imu["t_boot_s"][fresh],
                         "sysid": imu["sysid"][fresh], "mag_x": imu["mag_x"][fresh],
                         "mag_y": imu["mag_y"][fresh], "mag_z": imu["mag_z"][fresh],
                         "mag_id": imu["imu_id"][fresh]})
