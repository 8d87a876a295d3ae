"""The live ground station has every member of what the view reads of it
(:mod:`web.live_station`), checked on a real :class:`~groundstation.station.GroundStation` fed
a vehicle's messages offline (no link: bytes through ``ingest``, a fixed clock), as the station
tests build one. A protocol is structural and not checked at run time: this is the check."""

from __future__ import annotations

import inspect
from collections.abc import Iterator

import pytest

from flightdata.mavlink.dialect import mavlink, px4_custom_mode
from groundstation.station import GroundStation, StationConfig
from web.live_station import LiveBuffer, LiveStation, LiveVehicle, VehicleWords

T0_NS = int(1.8e9 * 1e9)


def members(protocol: type) -> dict[str, bool]:
    """A protocol's members, each with whether it is a method (else a property or attribute)."""
    out = {name: False for name in getattr(protocol, "__annotations__", {})}
    for name, value in vars(protocol).items():
        if not name.startswith("_"):
            out[name] = inspect.isfunction(value)
    return out


def has_members(obj: object, protocol: type) -> list[str]:
    """The members of ``protocol`` that ``obj`` lacks (or has, but not callable for a method)."""
    found = members(protocol)
    assert found, f"{protocol.__name__} has no members"
    return [name for name, method in found.items()
            if not hasattr(obj, name) or (method and not callable(getattr(obj, name)))]


@pytest.fixture
def station() -> Iterator[GroundStation]:
    """A station offline (injected clock, no link, no recorder) that has heard one PX4
    vehicle: its heartbeat, an attitude and a STATUSTEXT."""
    station = GroundStation(StationConfig(ground_estimate=None), clock=lambda: T0_NS)
    mav = mavlink.MAVLink(None, 1, 1)
    frames = []
    for msg in (mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4_custom_mode(3),
                    mavlink.MAV_STATE_STANDBY, 3),
                mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0),
                mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO,
                                                   b"Ready for takeoff")):
        frames.append(bytes(msg.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    station.ingest(b"".join(frames), station.clock())
    yield station
    station.close()


def test_the_ground_station_has_what_the_view_reads(station: GroundStation):
    assert has_members(station, LiveStation) == []
    assert station.vehicle_ids() == [1]


def test_its_vehicles_buffers_and_messages_have_what_the_view_reads(station: GroundStation):
    assert has_members(station.vehicles[1], LiveVehicle) == []
    buffer = station.buffer(1, "attitude")
    assert buffer is not None and buffer.total == 1
    assert has_members(buffer, LiveBuffer) == []
    assert station.vehicle_message_count == 1
    assert has_members(station.vehicle_messages[-1], VehicleWords) == []


def test_the_check_sees_a_missing_member():
    class Partial:
        total = 0

        def latest(self) -> None:
            return None

    assert members(LiveBuffer) == {"total": False, "window": True, "latest": True}
    assert has_members(Partial(), LiveBuffer) == ["window"]
