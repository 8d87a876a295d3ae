"""What the ground station shows of itself: :meth:`GroundStation.status` (the live state of
every vehicle and of the link, for the text status and the browser) and
:meth:`GroundStation.summary` (the end of a run, ``aliv monitor --json``), read from its
buffers, health and counters (it changes nothing)."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from flightdata.decoder import VehicleState
from flightdata.health import LinkHealth
from flightdata.schema import GROUND_ESTIMATE_PREFIX
from groundstation.vehicle_events import EventService


class ReportedStation(Protocol):
    """What the report reads of :class:`groundstation.station.GroundStation` (the station
    imports this module, so it is named by what it offers)."""

    clock: Callable[[], int]
    started_t: float
    vehicles: Mapping[int, Any]  # the station's Vehicle (a VehicleState and more)
    health: LinkHealth
    ground_estimators: tuple[str, ...]
    recorder_error: str | None
    forwarded: Counter[str]
    event_count: int
    vehicle_message_count: int
    event_service: EventService
    event_definitions_source: str | None
    event_definitions_problem: str | None

    @property
    def recording(self) -> list[str]: ...
    @property
    def dialect(self) -> str: ...
    def vehicle_ids(self) -> list[int]: ...
    def is_listed(self, vehicle: VehicleState) -> bool: ...
    def latest(self, sysid: int, topic: str) -> dict[str, Any] | None: ...


def station_status(station: ReportedStation) -> dict[str, Any]:
    """Live state of every vehicle and of the link, JSON-ready."""
    now = station.clock() * 1e-9
    vehicles = {}
    for sysid in station.vehicle_ids():
        vehicle = station.vehicles[sysid]
        comps = [h for (s, _), h in station.health.components.items() if s == sysid]
        tel = vehicle.telemetry
        rates: dict[str, float] = {}
        for h in comps:
            for k, v in h.rates_hz.items():
                rates[k] = rates.get(k, 0.0) + v
        received = sum(h.received for h in comps)
        lost = sum(h.lost for h in comps)
        hb = [h.last_heartbeat_t for h in comps if not math.isnan(h.last_heartbeat_t)]
        vehicles[sysid] = {
            "armed": tel.armed, "mode": tel.mode, "autopilot": tel.autopilot,
            "vehicle_type": tel.vehicle_type, "system_status": tel.system_status,
            "components": sorted(h.compid for h in comps),
            "rates_hz": rates,
            "msgs_per_s": sum(h.msgs_per_s for h in comps),
            "bytes_per_s": sum(h.bytes_per_s for h in comps),
            "loss_pct": 100.0 * lost / (received + lost) if received + lost else 0.0,
            "recent_loss_pct": max((h.recent_loss_pct for h in comps), default=0.0),
            "since_heartbeat_s": now - max(hb) if hb else None,
            "link_lost": any(h.link_lost for h in comps),
            "reboots": vehicle.reboots,
            "stream_acks": dict(vehicle.stream_acks),
            "parameters": vehicle.params.status() if vehicle.params else None,
            "invalid_values": dict(tel.invalid_values),
            "attitude": _angles(station.latest(sysid, "attitude")),
            "ground_attitude": {
                kind: _angles(station.latest(sysid, f"{GROUND_ESTIMATE_PREFIX}{kind}"))
                for kind in station.ground_estimators},
            **_pilot_figures(station, sysid),
        }
    return {"t": now, "vehicles": vehicles, "link": station.health.counters.as_dict(),
            "recording": station.recording, "recorder_error": station.recorder_error}

def _pilot_figures(station: ReportedStation, sysid: int) -> dict[str, Any]:
    """What a pilot looks at beside the mode: the battery (SYS_STATUS), the GNSS fix
    (GPS_RAW_INT) and the altitude: the vehicle's own (LOCAL_POSITION_NED, up from its
    origin), else the ground's altitude KF (up from where the station started it). Each
    None until its message came."""
    power, fix = station.latest(sysid, "sys_status"), station.latest(sysid, "gps")
    battery = None if power is None else {
        "voltage_v": _number(power["battery_voltage_v"]),
        "current_a": _number(power["battery_current_a"]),
        "remaining_pct": _number(power["battery_remaining_pct"])}
    gps = None if fix is None else {
        "fix_type": _number(fix["fix_type"]), "satellites": _number(fix["satellites"]),
        "eph_m": _number(fix["eph_m"])}
    altitude = None
    sources = [("local_position", "local_position"),
               *((f"{GROUND_ESTIMATE_PREFIX}{kind}", f"ground {kind}")
                 for kind in station.ground_estimators)]
    for topic, name in sources:
        row = station.latest(sysid, topic)
        z = None if row is None else _number(row["z"])
        if z is not None:
            altitude = {"m": -z, "source": name}
            break
    return {"battery": battery, "gps": gps, "altitude": altitude}

def station_summary(station: ReportedStation) -> dict[str, Any]:
    """The end-of-run summary (``aliv monitor --json``)."""
    vehicles, others = {}, {}
    for sysid, comps in station.health.by_vehicle().items():
        vehicle = station.vehicles.get(sysid)
        if vehicle is None:
            continue
        if not station.is_listed(vehicle):
            others[str(sysid)] = {"kind": str(vehicle.kind),
                                  "components": [h.compid for h in comps],
                                  "messages": sum(sum(h.counts.values()) for h in comps)}
            continue
        messages: dict[str, int] = {}
        rates: dict[str, float] = {}
        for h in comps:
            for k, n in h.counts.items():
                messages[k] = messages.get(k, 0) + n
            for k, r in h.average_rates_hz().items():
                rates[k] = rates.get(k, 0.0) + r
        received = sum(h.received for h in comps)
        lost = sum(h.lost for h in comps)
        span = max(max(h.last_t for h in comps) - vehicle.first_t, 1e-9)
        vehicles[str(sysid)] = {
            "messages": dict(sorted(messages.items())),
            "rates_hz": {k: round(v, 3) for k, v in sorted(rates.items())},
            "loss_pct": round(100.0 * lost / (received + lost), 3) if received + lost
            else 0.0,
            "bytes_per_s": round(sum(h.bytes for h in comps) / span, 1),
            "link_lost_events": sum(h.lost_events for h in comps),
            "reboots": vehicle.reboots,
            "out_of_order": sum(h.out_of_order for h in comps),
            "invalid_values": dict(vehicle.telemetry.invalid_values),
            "components": [h.compid for h in comps],
            "parameters": vehicle.params.status() if vehicle.params else None,
        }
    counters = station.health.counters
    return {
        "duration_s": round(station.clock() * 1e-9 - station.started_t, 3),
        "vehicles": vehicles,
        "other_systems": others,
        "bad_frames": counters.bad_frames,
        "link_errors": counters.as_dict(),
        "mavlink_dialect": station.dialect,
        "events": station.event_count,
        "forwarded_chunks": dict(station.forwarded),
        "vehicle_messages": station.vehicle_message_count,
        "px4_events": {**station.event_service.status(),
                       "definitions": station.event_definitions_source,
                       "definitions_problem": station.event_definitions_problem},
        "recording": station.recording,
        "recorder_error": station.recorder_error,
    }


def _number(value: Any) -> float | None:
    """A finite number of a row, else None (JSON has no NaN)."""
    return float(value) if isinstance(value, int | float) and math.isfinite(value) else None


def _angles(row: dict[str, Any] | None) -> dict[str, float] | None:
    if row is None:
        return None
    return {k: (None if math.isnan(row[k]) else row[k]) for k in ("roll", "pitch", "yaw")}
