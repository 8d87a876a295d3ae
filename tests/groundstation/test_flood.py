"""Hostile frames (issue 14): a flood of invented system ids, and a seeded fuzz campaign
(bench/hostile.py's fuzzer) interleaved with a real vehicle's stream. The station keeps decoding the
vehicle, lists only it, keeps its tallies bounded, and its recording stays readable."""

from __future__ import annotations

from bench.hostile import fuzz_campaign, readable_by_info
from flightdata.health import MAX_UNKNOWN_IDS
from flightdata.mavlink.dialect import mavlink
from tests.helpers import FakeClock, encoder, frame, heartbeat, offline_station

FUZZ_DATAGRAMS = 50_000  # the figure


def attitude(i: int) -> mavlink.MAVLink_attitude_message:
    return mavlink.MAVLink_attitude_message(1000 + 20 * i, 0.01 * (i % 7), 0.02, 0.3, 0, 0, 0)


def test_invented_system_ids_are_neither_listed_nor_kept_beyond_a_budget():
    clock = FakeClock()
    station, _ = offline_station(clock)
    vehicle = encoder(1, 1)
    station.ingest(frame(vehicle, heartbeat()), clock())
    for sysid in range(2, 250):  # a flood: one ATTITUDE from each of 248 invented systems
        station.ingest(frame(encoder(sysid, 1), attitude(sysid)), clock())
        clock.advance(0.001)
    station.ingest(frame(vehicle, attitude(1)), clock())
    assert station.vehicle_ids() == [1]
    assert list(station.status()["vehicles"]) == [1]
    assert list(station.summary()["vehicles"]) == ["1"]
    budget = station.decoder_config.max_unheard_systems
    assert len(station.vehicles) == 1 + budget  # the rest only counted
    counters = station.health.counters
    assert len(counters.unheard_systems) <= MAX_UNKNOWN_IDS
    assert sum(counters.unheard_systems.values()) + counters.unheard_systems_other == \
        248 - budget
    # only the vehicle that said so in a HEARTBEAT is asked for streams and parameters
    assert [s for s, v in station.vehicles.items() if v.autopilot_compid is not None] == [1]


def test_without_any_heartbeat_the_systems_heard_are_still_listed():
    """A recording that lacks heartbeats still shows its vehicle."""
    clock = FakeClock()
    station, _ = offline_station(clock)
    station.ingest(frame(encoder(3, 1), attitude(0)), clock())
    assert station.vehicle_ids() == [3]


def test_a_seeded_fuzz_campaign_leaves_the_vehicle_decoded_and_recorded(tmp_path):
    """50,000 fuzzed datagrams, as the issue asks (``python -m bench`` measures their rate:
    ``fuzz_datagrams_per_s_survived``), one valid frame of the vehicle per 25 of them."""
    result = fuzz_campaign(tmp_path, FUZZ_DATAGRAMS)
    assert result.problems() == []
    assert result.valid_frames == FUZZ_DATAGRAMS // 25
    assert result.bad_frames > FUZZ_DATAGRAMS // 3  # the fuzzer really was hostile
    assert readable_by_info(result.recording)
