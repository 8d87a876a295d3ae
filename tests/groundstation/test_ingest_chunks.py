"""``GroundStation.ingest_chunks`` (the live loop's batch of chunks) against ``ingest`` of each
chunk in turn: the same ring buffers, events, summary and recording, whatever the batch.

The stream: the bench's realistic mix, ArduPilot tlogs (the dialect switches at their first
HEARTBEAT, flight.tlog has bad CRCs), a reboot, a lost and regained link, garbage, a frame cut
at the end of a datagram and an unknown id; as datagrams and as a byte stream in odd reads.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.live import make_datagrams
from flightdata.mavlink.dialect import mavlink
from flightdata.recording.foxglove import VEHICLE_MODEL_TOPIC
from flightdata.recording.json_encoding import to_json
from groundstation.station import GroundStation, StationConfig
from replay.formats.tlog import split_records
from tests.helpers import FakeClock, encoder, frame, heartbeat

FLIGHTS = Path("/work/shared/flights/tlog")
T0_NS = int(1.8e9 * 1e9)


class LogRecorder:
    """Every call, with its arguments, in order."""

    paths = ["fake.mcap"]

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []

    def raw(self, log_time_ns: int, data: bytes, link: str = "") -> None:
        self.calls.append(("raw", log_time_ns, bytes(data), link))

    def message(self, log_time_ns: int, msg_type: str, fields: dict, sysid: int,
                compid: int) -> None:
        self.calls.append(("message", log_time_ns, msg_type, repr(fields), sysid, compid))

    def event(self, log_time_ns: int, kind: str, **details: object) -> None:
        self.calls.append(("event", log_time_ns, kind, repr(sorted(details.items()))))

    def pose(self, log_time_ns: int, sysid: int, position_ned_m, quaternion_wxyz) -> None:
        self.calls.append(("pose", log_time_ns, sysid, repr(position_ned_m),
                           repr(quaternion_wxyz)))

    def json_message(self, log_time_ns: int, topic: str, schema_name: str,
                     schema: dict, payload: object) -> None:
        """Foxglove's channels (the vehicle model, the map, the log panel, parameters)."""
        self.calls.append(("json", log_time_ns, topic, to_json(payload)))

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def _own_segments() -> list[list[bytes]]:
    """Segments of datagrams (the link is silent between them): the bench's mix with
    garbage, a cut frame and an unknown id in it; a reboot; the mix again; the mix, a
    reboot, and ATTITUDE_QUATERNION without ATTITUDE."""
    mix, _ = make_datagrams(3.0)
    mav = encoder()
    bad = bytearray(frame(mav, mavlink.MAVLink_attitude_message(5000, 0, 0, 0, 0, 0, 0)))
    bad[-1] ^= 0xFF  # its CRC
    unknown = bytearray(frame(mav, heartbeat()))
    unknown[7] = 0xF0  # an id the dialect lacks (its CRC cannot be checked)
    cut = frame(mav, mavlink.MAVLink_attitude_message(5004, 0, 0, 0, 0, 0, 0))
    odd = [b"\x01\x02garbage", bytes(bad), bytes(unknown), cut[:-5] , b"",
           mix[100] + cut[:9], b"\xfd\x09"]
    first = mix[:300] + odd + mix[300:]
    rng = np.random.default_rng(5)
    rebooted = []  # the boot clock back near zero; setpoints with arrays of odd floats
    for k in range(200):
        ms = 500 + 4 * k
        q = rng.normal(size=4)
        rebooted.append(frame(mav, mavlink.MAVLink_attitude_target_message(
            ms, 0, list(q / np.linalg.norm(q)), 0.1, 0.2, 0.3, 0.5)) + frame(
            mav, mavlink.MAVLink_actuator_output_status_message(
                ms * 1000, 3, list(rng.normal(size=32)))))
        rebooted.append(frame(mav, mavlink.MAVLink_attitude_message(ms, 0.1, 0, 0, 0, 0, 0))
                        + frame(mav, mavlink.MAVLink_highres_imu_message(
                            ms * 1000, 0, 0, -9.8, 0, 0, 0, 0.2, 0, 0.4, 1013, 0, 0, 25,
                            0x1FFF, 0)))
    # and one in the middle of a batch: the estimate's samples before it are stepped by the
    # filters from before the restart
    # ATTITUDE_QUATERNION alone for two seconds (it fills the attitude after one), then
    # ATTITUDE again
    alone = []
    for k in range(500):
        ms = 2000 + 4 * k
        q = rng.normal(size=4)
        datagram = frame(mav, mavlink.MAVLink_attitude_quaternion_message(
            ms, *(q / np.linalg.norm(q)), 0.1, 0.2, 0.3, [0.0] * 4))
        if k >= 400:
            datagram += frame(mav, mavlink.MAVLink_attitude_message(ms, 0.2, 0, 0, 0, 0, 0))
        alone.append(datagram)
    return [first, rebooted + mix[400:800], mix[500:600] + rebooted[:100] + alone]


def _segments() -> list[list[bytes]]:
    tlogs = []
    for name, records in (("test.tlog", None), ("flight.tlog", 3000)):
        path = FLIGHTS / name
        if path.exists():
            tlogs.append(split_records(path.read_bytes()).frames[:records])
    return _own_segments() + tlogs


def _run(segments: list[list[bytes]], batch: int | None, datagrams: bool,
         record: bool = True, **config: Any) -> tuple[GroundStation, LogRecorder]:
    clock = FakeClock()
    rec = LogRecorder()
    station = GroundStation(StationConfig(datagrams=datagrams, **config),
                            recorder=rec if record else None, clock=clock)
    for segment in segments:
        chunks = segment if datagrams else _reads(b"".join(segment))
        times = [clock() + k * 4_000_000 for k in range(len(chunks))]
        if batch is None:
            for chunk, t in zip(chunks, times, strict=True):
                station.ingest(chunk, t)
        else:
            for lo in range(0, len(chunks), batch):
                station.ingest_chunks(chunks[lo:lo + batch], times[lo:lo + batch])
                station._flush_estimates()  # the end of each poll
        clock.ns = times[-1] + 4_000_000
        station.periodic(clock() * 1e-9)
        clock.advance(5.0)  # silence: the link is lost, and regained by the next segment
        station.periodic(clock() * 1e-9)
    station._flush_estimates()
    return station, rec


def _reads(stream: bytes) -> list[bytes]:
    """A stream in reads of odd sizes (frames cut anywhere)."""
    sizes = [1, 7, 300, 4096, 13, 2000]
    out, at, k = [], 0, 0
    while at < len(stream):
        out.append(stream[at:at + sizes[k % len(sizes)]])
        at += sizes[k % len(sizes)]
        k += 1
    return out


def _state(station: GroundStation, rec: LogRecorder) -> dict[str, Any]:
    buffers = {}
    for sysid, vehicle in station.vehicles.items():
        for name, buf in vehicle.telemetry.buffers.items():
            buffers[(sysid, name)] = buf.all()
    return {"buffers": buffers, "events": [e.as_dict() for e in station.events],
            "summary": station.summary(), "counters": station.health.counters.as_dict(),
            "calls": rec.calls, "said": [m.as_dict() for m in station.vehicle_messages],
            "invalid": {s: dict(v.telemetry.invalid_values)
                        for s, v in station.vehicles.items()}}


def _assert_same(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a["buffers"].keys() == b["buffers"].keys()
    for key, columns in a["buffers"].items():
        theirs = b["buffers"][key]
        assert columns.keys() == theirs.keys(), key
        for name, values in columns.items():
            np.testing.assert_array_equal(values, theirs[name], err_msg=f"{key} {name}")
    for part in ("events", "summary", "counters", "said", "invalid"):
        assert a[part] == b[part], part
    # a batch's raw chunks are recorded first, as read (ingest_chunks' _raw_chunks): the raw
    # records and the others are each in the same order, whatever the batches
    for raw in (True, False):
        mine = [c for c in a["calls"] if (c[0] == "raw") == raw]
        theirs = [c for c in b["calls"] if (c[0] == "raw") == raw]
        assert len(mine) == len(theirs)
        for i, (x, y) in enumerate(zip(mine, theirs, strict=True)):
            assert x == y, f"{'raw' if raw else 'other'} record {i}"


@pytest.mark.parametrize("datagrams", [True, False])
def test_batches_of_chunks_give_what_each_chunk_gives(datagrams):
    segments = _segments()
    reference = _state(*_run(segments, None, datagrams))
    assert reference["counters"]["truncated_frames"] or not datagrams
    assert reference["summary"]["vehicles"]["1"]["reboots"] >= 2
    assert any(e["kind"] == "link_regained" for e in reference["events"])
    assert reference["summary"]["mavlink_dialect"] == "ardupilotmega"
    if datagrams:  # (a stream's reads, 4 ms apart, hold seconds of it: no gap of 1 s)
        last, _ = _run(_own_segments()[2:], None, datagrams)  # (the tlogs' push them out)
        attitude = last.buffer(1, "attitude").all()["from_quaternion"]
        assert 0 < np.nansum(attitude) < len(attitude)  # some rows stand in for ATTITUDE
    models = [json.loads(c[3])["entities"][0]["metadata"] for c in reference["calls"]
              if c[:3:2] == ("json", VEHICLE_MODEL_TOPIC)]
    assert len(models) > 10 and len({repr(m) for m in models}) > 1  # outputs that change
    for batch in (1, 7, 16, 256):
        _assert_same(_state(*_run(segments, batch, datagrams)), reference)


@pytest.mark.parametrize("config", [
    {"ground_estimate": None, "record_messages": True},  # every message one by one
    {"ground_estimate": None},  # IMU, pressure, outputs... in columns
    {"ground_estimate": None, "record": False},  # attitude and position too
    {"record": False},
])
@pytest.mark.parametrize("datagrams", [True, False])
def test_batches_in_columns_give_what_each_chunk_gives(config, datagrams):
    segments = _segments()
    reference = _state(*_run(segments, None, datagrams, **config))
    for batch in (16, 256):
        _assert_same(_state(*_run(segments, batch, datagrams, **config)), reference)


def test_columns_are_used_where_they_can_be():
    """The batches above do take the columned path (not only the one-by-one one)."""
    station, _ = _run(_segments()[:1], None, True, record=False, ground_estimate=None)
    assert {"HIGHRES_IMU", "ATTITUDE", "SERVO_OUTPUT_RAW"} <= station._column_types()
    calls = []
    original = GroundStation._ingest_columned

    def spy(self, *args: Any) -> int:
        calls.append(len(args[0]))
        return original(self, *args)

    GroundStation._ingest_columned = spy  # type: ignore[method-assign]
    try:
        _run(_segments()[:2], 256, True, record=False, ground_estimate=None)
    finally:
        GroundStation._ingest_columned = original  # type: ignore[method-assign]
    assert calls and max(calls) == 256
