"""The MAVLink dialect of a log or link: ``ardupilotmega`` for ArduPilot (its HEARTBEAT's
autopilot), ``common`` with PX4's extra messages for PX4 and the rest (issue 26).

The reference for flight.tlog (a real ArduCopter) is pymavlink's own ``ardupilotmega`` parser
run over every record: every frame it decodes is decoded, or at least known and CRC-checked,
by aliv's reader, its inventory and the live decoder.
"""

from __future__ import annotations

import os
from collections import Counter

import pytest

from flightdata.decoder import DecoderConfig, MavlinkDecoder
from flightdata.mavlink.dialect import (
    ARDUPILOT_DIALECT,
    DIALECT,
    dialect_module,
    drop_partial_frame,
    mavlink,
    parser_dialect,
)
from flightdata.schema import TOPICS
from flightdata.telemetry import TelemetryConfig
from groundstation.station import GroundStation, StationConfig
from replay.formats.inventory import inventory
from replay.formats.reader import open_log
from replay.formats.tlog import split_records
from replay.summary import format_text, summarize
from tests.helpers import flight_path

T0_US = 1_700_000_000_000_000
LIVE_FRAMES = 10_000


def _reference(frames: list[bytes]) -> Counter[str]:
    """pymavlink's ardupilotmega over each record's frame: message type -> frames."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega

    parser = ardupilotmega.MAVLink(None)
    parser.robust_parsing = True
    found: Counter[str] = Counter()
    for frame in frames:
        for msg in parser.parse_buffer(frame) or ():
            found[msg.get_type()] += 1
        if parser.buf_len():
            drop_partial_frame(parser)
    return found


@pytest.mark.reallogs
def test_flight_tlog_leaves_nothing_undecoded_that_ardupilotmega_decodes():
    path = flight_path("tlog/flight.tlog")
    records = split_records(path.read_bytes())
    reference = _reference(records.frames)
    decodable = {k: n for k, n in reference.items()
                 if k != "BAD_DATA" and not k.startswith("UNKNOWN_")}
    assert {"AHRS", "AHRS2", "MEMINFO", "EKF_STATUS_REPORT"} <= set(decodable)
    assert sum(decodable.values()) > 70_000
    # the reader: no frame left as of an unknown id, the dialect named
    flight = open_log(path)
    assert flight.vehicle["mavlink_dialect"] == ARDUPILOT_DIALECT
    assert not [w for w in flight.warnings if "dialect does not know" in w], flight.warnings
    # aliv info's inventory: every message type ardupilotmega decodes, with its count
    listed = {e.name: e.samples for e in inventory(path, "tlog").entries}
    assert not [name for name in listed if name.startswith("UNKNOWN_")]
    assert {k: listed.get(k) for k in decodable} == decodable
    # the live decoder, fed the same bytes as they arrived (the first 10,000 frames: the
    # vehicle's first heartbeats and every ArduPilot message type): it switches on the heartbeat
    first = records.frames[:LIVE_FRAMES]
    caps = {tp.name: 16 for tp in TOPICS}
    station = GroundStation(StationConfig(
        link=None, ground_estimate=None, record_messages=False,
        telemetry=TelemetryConfig(capacity_by_topic=caps)), clock=lambda: 0)
    for ts, frame in zip(records.stamps_us, first, strict=False):
        station.ingest(frame, ts * 1000)
    assert station.dialect == ARDUPILOT_DIALECT
    assert station.health.counters.unknown_ids == {}
    heard: Counter[str] = Counter()
    for health in station.health.components.values():
        heard.update(health.counts)
    live = {k: n for k, n in _reference(first).items()
            if k != "BAD_DATA" and not k.startswith("UNKNOWN_")}
    assert {"AHRS", "MEMINFO"} <= set(live) and {k: heard.get(k) for k in live} == live
    assert station.summary()["mavlink_dialect"] == ARDUPILOT_DIALECT


def _tlog(tmp_path, autopilot: int) -> tuple[os.PathLike, int]:
    """A small MAVLink 2 tlog: a vehicle's HEARTBEAT saying ``autopilot``, attitudes, one of
    PX4's EVENTs, and ArduPilot's AHRS (id 163, packed with ardupilotmega)."""
    apm = dialect_module(ARDUPILOT_DIALECT)
    mav = mavlink.MAVLink(None, 1, 1)
    out = bytearray()
    for i in range(50):
        msgs = [mavlink.MAVLink_attitude_message(1000 + 20 * i, 0.1, -0.2, 0.3, 0, 0, 0),
                apm.MAVLink_ahrs_message(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0)]
        if i % 10 == 0:
            msgs.insert(0, mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, autopilot, 129, 0, 4, 3))
        if i == 5:
            msgs.append(mavlink.MAVLink_event_message(0, 0, 1234, 1000, 7, 0x66, [0] * 40))
        for m in msgs:
            out += (T0_US + 20_000 * i).to_bytes(8, "big") + bytes(m.pack(mav))
            mav.seq = (mav.seq + 1) % 256
    path = tmp_path / f"autopilot{autopilot}.tlog"
    path.write_bytes(bytes(out))
    return path, 50


def test_a_px4_tlog_stays_common_and_an_ardupilot_one_reads_ardupilotmega(tmp_path):
    px4_path, n = _tlog(tmp_path, mavlink.MAV_AUTOPILOT_PX4)
    px4 = open_log(px4_path)
    assert px4.vehicle["mavlink_dialect"] == DIALECT and px4.samples("attitude") == n
    # ArduPilot's own message is no PX4 message: not decoded, said so; PX4's EVENT is known
    assert [w for w in px4.warnings if "dialect does not know" in w] == [
        f"{n} frames of message ids the common dialect does not know (ids 163): not decoded"]
    names = {e.name for e in inventory(px4_path, "tlog").entries}
    assert {"EVENT", "UNKNOWN_163"} <= names and "AHRS" not in names
    assert "MAVLink 2 (common dialect)" in format_text(summarize(px4, complete=False))

    apm_path, _ = _tlog(tmp_path, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    apm = open_log(apm_path)
    assert apm.vehicle["mavlink_dialect"] == ARDUPILOT_DIALECT
    assert apm.samples("attitude") == n and apm.vehicle["autopilot"] == "ARDUPILOTMEGA"
    assert not [w for w in apm.warnings if "dialect does not know" in w]
    names = {e.name for e in inventory(apm_path, "tlog").entries}
    assert {"EVENT", "AHRS"} <= names and not any(m.startswith("UNKNOWN") for m in names)


def test_the_decoder_switches_on_an_ardupilot_heartbeat_and_its_link_still_sends():
    apm = dialect_module(ARDUPILOT_DIALECT)
    sender = mavlink.MAVLink(None, 1, 1)
    ahrs = bytes(apm.MAVLink_ahrs_message(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0).pack(sender))
    parser = mavlink.MAVLink(None, 255, 190)  # a link's mav: it parses and it sends
    parser.robust_parsing = True
    decoder = MavlinkDecoder(DecoderConfig(), parser)
    decoder.ingest(ahrs, 1)
    assert decoder.dialect == DIALECT and decoder.health.counters.unknown_ids == {163: 1}
    px4 = bytes(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 129, 0, 4, 3).pack(sender))
    decoder.ingest(px4, 2)
    assert decoder.dialect == DIALECT  # PX4: common
    ardupilot = bytes(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 129, 0, 4, 3
    ).pack(mavlink.MAVLink(None, 2, 1)))
    decoder.ingest(ardupilot, 3)
    decoder.ingest(ahrs, 4)
    assert decoder.dialect == ARDUPILOT_DIALECT == parser_dialect(parser)
    assert decoder.health.components[(1, 1)].counts["AHRS"] == 1
    assert decoder.health.counters.unknown_ids == {163: 1}  # only the one before
    # the same object still packs and sends common messages, its sequence kept
    seq = parser.seq
    frame = mavlink.MAVLink_ping_message(5, 6, 0, 0).pack(parser)
    assert mavlink.MAVLink(None).decode(bytearray(frame)).get_type() == "PING"
    assert parser.seq == seq  # pack() does not advance it; send() does, as before
