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
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flightdata import schema
from flightdata.decoder import DecoderConfig, MavlinkDecoder, is_vehicle_heartbeat
from flightdata.mavlink.dialect import mavlink
from flightdata.mavlink.param_values import decode_value
from flightdata.mavlink.px4_events import EventDefinitions
from flightdata.telemetry import TelemetryConfig
from flightdata.topics import Table, concat, sort_by_time, table
from replay.formats.options import ReadOptions
from replay.formats.output_names import apply_names, decide, enum_name, mavlink_can_be_aliv3

#: Ring-buffer rows per topic; drained at half of it.
CAPACITY = 8192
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
        self.decoder = MavlinkDecoder(config)
        if event_definitions is not None:  # PX4's events read as the live station read them
            self.decoder.set_event_definitions(event_definitions)
        self.decoder.message_hooks.append(self._hook)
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

    def drain(self) -> None:
        """Move the rows added since the last drain out of the ring buffers."""
        self._drained_at = self.decoder.health.counters.frames
        for sysid, vehicle in self.decoder.vehicles.items():
            for name, buf in vehicle.telemetry.buffers.items():
                key = (sysid, name)
                new = buf.total - self._seen.get(key, 0)
                if new > 0:
                    if new > buf.capacity:  # cannot happen when drained in time
                        raise RuntimeError(f"replay buffer of {name} overflowed")
                    self._parts[key].append(buf.last(new))
                    self._seen[key] = buf.total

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
