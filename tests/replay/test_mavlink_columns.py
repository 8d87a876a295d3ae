"""Messages decoded in columns (flightdata.columns, ReplayDecoder.ingest_frames)
against the live decoder one message at a time: the same rows bit for bit, the same decoder
state (vehicles, clocks, health, counters, events) and the same Flight."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flightdata import schema
from flightdata.columns import (
    COLUMN_DECODERS,
    WRITERS,
    blank_invalid,
    payload_dtype,
    payloads,
    topic_rows,
)
from flightdata.mavlink.dialect import dialect_module, mavlink
from flightdata.mavlink.framing import FrameReader
from flightdata.telemetry import DECODERS, TelemetryConfig, VehicleTelemetry
from replay.formats import mavlink_replay
from replay.formats.mavlink_replay import StationReplay
from replay.formats.options import ReadOptions
from replay.formats.tlog import read_tlog, split_records
from replay.formats.tlog_frames import LENGTH, STAMP, START
from tests.helpers import flight_files

TLOGS = flight_files("tlog/*.tlog")
CLASSES = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}
BIG = TelemetryConfig(capacity_by_topic={tp.name: 100_000 for tp in schema.TOPICS})


def _frame(cls: Any, payload: bytes, seq: int, sysid: int, v2: bool) -> bytes:
    """A MAVLink frame of ``payload`` with its CRC right."""
    if v2:
        body = bytes([len(payload), 0, 0, seq, sysid, 1]) + cls.id.to_bytes(3, "little")
    else:
        body = bytes([len(payload), seq, sysid, 1, cls.id])
    body += payload
    crc = mavlink.x25crc(body + bytes((cls.crc_extra,))).crc
    return (b"\xfd" if v2 else b"\xfe") + body + crc.to_bytes(2, "little")


def _specials(dtype: np.dtype) -> list[Any]:
    if dtype.kind == "f":
        return [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e30, 1e16]
    info = np.iinfo(dtype)
    return sorted({0, info.max, info.min, min(info.max, 0xFFFF), min(info.max, 255),
                   max(info.min, -1), min(info.max, 2 * 10**15)})


def _random_payloads(cls: Any, n: int, rng: np.random.Generator) -> list[bytes]:
    """Random payloads of ``cls``, fields often set to the values decoders test for (unset
    markers, NaN, limits, UNIX stamps), some cut short (read as zero-padded)."""
    dtype = payload_dtype(cls)
    assert dtype is not None
    records = np.frombuffer(rng.integers(0, 256, n * dtype.itemsize, dtype=np.uint8).tobytes(),
                            dtype=dtype).copy()
    for name in dtype.names:
        column = records[name]
        base = column.dtype.base
        for i in np.flatnonzero(rng.random(n) < 0.3).tolist():
            column[i] = rng.choice(np.array(_specials(base), dtype=base))
    out = []
    for record in records:
        payload = record.tobytes()
        if rng.random() < 0.3:
            payload = payload[:int(rng.integers(1, len(payload) + 1))]
        out.append(payload)
    return out


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    both_nan = np.isnan(a) & np.isnan(b)
    return bool(np.all(both_nan | (a.view(np.uint64) == b.view(np.uint64))))


@pytest.mark.parametrize("name", sorted(COLUMN_DECODERS))
def test_each_column_decoder_gives_its_decoders_rows_bit_for_bit(name: str):
    """Random payloads (MAVLink 1 and 2, cut short, odd values) through the live decoder one
    message at a time and through the columns: the same rows, the same invalid counts."""
    rng = np.random.default_rng(sum(map(ord, name)))
    cls = CLASSES[name]
    column = COLUMN_DECODERS[name]
    n = 600
    frames = [_frame(cls, p, i % 256, 7, v2=cls.id > 255 or bool(rng.random() < 0.5))
              for i, p in enumerate(_random_payloads(cls, n, rng))]
    data = b"".join(frames)
    starts = np.cumsum([0] + [len(f) for f in frames[:-1]])
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    msgs = FrameReader(parser, datagrams=False).split(data)
    assert [m.get_type() for m in msgs] == [name] * n
    t = 1.7e9 + np.cumsum(rng.random(n))
    tb = np.where(rng.random(n) < 0.1, math.nan, rng.random(n) * 1e3)
    one_by_one = VehicleTelemetry(7, BIG)
    decoder = DECODERS[name][0]
    for msg, ti, tbi in zip(msgs, t.tolist(), tb.tolist(), strict=True):
        decoder(one_by_one, msg, ti, tbi)
    want = one_by_one.buffers[column.topic].all()
    in_columns = VehicleTelemetry(7, BIG)
    block = topic_rows(in_columns, column, payloads(data, starts, payload_dtype(cls)), t, tb)
    topic = schema.TOPICS_BY_NAME[column.topic]
    count, _ = blank_invalid(topic, block, np.full(n, column.checked))
    for j, col in enumerate(topic.column_names):
        assert _same_bits(block[:, j], want[col]), (name, col)
    assert count == one_by_one.invalid_values.get(column.topic, 0)


def test_every_topic_a_decoder_writes_lists_it_as_a_writer():
    """A topic is decoded in columns only while every message that may write it is: each
    decoder's topics must name it (the schema's sources)."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    for name, (decoder, _) in DECODERS.items():
        cls = CLASSES[name]
        frame = _frame(cls, bytes(payload_dtype(cls).itemsize if payload_dtype(cls)
                                  else cls.unpacker.size), 0, 1, v2=True)
        telemetry = VehicleTelemetry(1, BIG)
        decoder(telemetry, FrameReader(parser).split(frame)[0], 1.0, 1.0)
        for topic, buf in telemetry.buffers.items():
            if buf.total:
                assert name in WRITERS[topic], (name, topic)


# --- a replay fed frame by frame and in columns -------------------------------------------
def _px4_like(steps: int, seed: int, *, quaternions: bool = False, unheard: int = 0,
              signed: bool = False, ardupilot_at: int | None = None,
              no_attitude: range = range(0)) -> bytes:
    """A tlog of the messages decoded in columns and those that are not, with odd values, a
    reboot, a frame longer than its message; optionally ATTITUDE_QUATERNION (attitude
    then one by one), systems that never send a HEARTBEAT, signed frames, an ArduPilot
    HEARTBEAT then ArduPilot's own messages (the dialect switches); no ATTITUDE in steps
    ``no_attitude`` (ATTITUDE_QUATERNION fills ``attitude`` after a second)."""
    rng = np.random.default_rng(seed)
    apm = dialect_module("ardupilotmega")
    mav = mavlink.MAVLink(None, 1, 1)
    mav.signing.secret_key, mav.signing.timestamp = bytes(range(32)), 1
    others: dict[int, mavlink.MAVLink] = {}
    out = bytearray()
    boot = 5_000

    def f() -> float:
        x = rng.random()
        return math.nan if x < 0.02 else 1e6 * rng.normal() if x < 0.05 else rng.normal()

    def put(msg: Any, t_us: int, sysid: int = 1, sign: bool = False) -> None:
        link = mav if sysid == 1 else others.setdefault(sysid, mavlink.MAVLink(None, sysid, 1))
        link.signing.sign_outgoing = sign
        out.extend(t_us.to_bytes(8, "big") + bytes(msg.pack(link)))
        link.seq = (link.seq + 1) % 256

    def ints(n: int) -> list[int]:
        return rng.integers(-30000, 30000, n).tolist()

    for i in range(steps):
        t_us = 1_700_000_000_000_000 + 20_000 * i + int(rng.integers(0, 5000))
        boot = 100 if i == steps // 2 else boot + 20  # a reboot half way
        autopilot = 3 if ardupilot_at is not None and i >= ardupilot_at else 12
        if i % 50 == 0:
            put(mavlink.MAVLink_heartbeat_message(2, autopilot, 129, 4 << 16, 4, 3), t_us)
        if i not in no_attitude:
            put(mavlink.MAVLink_attitude_message(boot, f(), f(), f(), f(), f(), f()), t_us,
                sign=signed and i % 10 == 3)
        if quaternions and i % 3 == 0:
            put(mavlink.MAVLink_attitude_quaternion_message(boot, *[f() for _ in range(7)]),
                t_us)
        put(mavlink.MAVLink_highres_imu_message(boot * 1000, *[f() for _ in range(13)],
                                                int(rng.integers(0, 65536)), 0), t_us)
        if i % 4 == 0:
            put(mavlink.MAVLink_scaled_pressure_message(boot, 1000 + f(), f(), ints(1)[0]),
                t_us)
            put(mavlink.MAVLink_scaled_imu_message(boot, *ints(10)), t_us)
            put(mavlink.MAVLink_raw_imu_message(boot * 1000, *ints(9), 0, ints(1)[0]), t_us)
        if i % 5 == 0:
            stamp = t_us if i % 15 == 0 else 0 if i % 25 == 0 else boot * 1000
            put(mavlink.MAVLink_gps_raw_int_message(
                stamp, 3, 473977420, 85455940, 488000, 100, 100,
                0xFFFF if i % 30 == 0 else 150, 0xFFFF if i % 35 == 0 else 9000,
                255 if i % 20 == 0 else 9, 0, 1500, 2500, 0 if i % 10 else 300, 0, 0), t_us)
            put(mavlink.MAVLink_sys_status_message(
                1, 2, 3, 500, 0xFFFF if i % 15 == 0 else 12000, -1 if i % 10 == 0 else 250,
                -1 if i % 20 == 0 else 80, 10, 0, 0, 0, 0, 0), t_us)
            put(mavlink.MAVLink_servo_output_raw_message(
                (boot * 1000) & 0xFFFFFFFF, i % 2, *rng.integers(900, 2100, 16).tolist()), t_us)
            put(mavlink.MAVLink_local_position_ned_message(boot, *[f() for _ in range(6)]),
                t_us)
            put(mavlink.MAVLink_hil_sensor_message(boot * 1000, *[f() for _ in range(13)],
                                                   7, 0), t_us)
        if i % 97 == 0:
            put(mavlink.MAVLink_statustext_message(4, f"step {i}".encode()), t_us)
        if ardupilot_at is not None and i % 9 == 0:
            put(apm.MAVLink_meminfo_message(100, 2000), t_us)
        if unheard and i % 7 == 0:
            sysid = 100 + (i // 7) % unheard
            put(mavlink.MAVLink_sys_status_message(1, 2, 3, 4, 5, 6, 7, 8, 9, 0, 0, 0, 0), t_us,
                sysid)
            put(mavlink.MAVLink_attitude_message(boot, 0.1, 0.2, 0.3, 0, 0, 0), t_us, sysid)
        if i == 300:  # a frame longer than its message (a newer definition), CRC right
            payload = bytes(mavlink.MAVLink_attitude_message(boot, 1, 2, 3, 4, 5, 6)
                            .pack(mav)[10:-2]) + b"\x01\x02\x03\x04"
            out.extend(t_us.to_bytes(8, "big") + _frame(CLASSES["ATTITUDE"], payload, 0, 1,
                                                        v2=True))
    return bytes(out)


SYNTHETIC = {
    "plain": dict(steps=1500, seed=1),
    "quaternions": dict(steps=1200, seed=2, quaternions=True),
    "quaternions_alone": dict(steps=1200, seed=6, quaternions=True,
                              no_attitude=range(200, 700)),
    "unheard": dict(steps=1200, seed=3, unheard=25),
    "signed": dict(steps=1200, seed=4, signed=True),
    "ardupilot": dict(steps=1200, seed=5, ardupilot_at=500),
}


def _state(replay: StationReplay) -> dict[str, Any]:
    """What a replay's decoder knows after the frames, and the rows it drained."""
    d = replay.decoder
    replay.drain()
    out: dict[str, Any] = {
        "counters": d.health.counters.as_dict(), "events": [e.as_dict() for e in d.events],
        "words": [m.as_dict() for m in d.vehicle_messages], "dialect": d.dialect,
        "signing": dict(vars(d._parser.signing)),
        "health": {k: dict(vars(h)) for k, h in d.health.components.items()},
        "systems": {k: vars(v) for k, v in replay.systems.items()}, "params": replay.params,
        "parts": {k: {c: np.concatenate([p[c] for p in v]) for c in v[0]}
                  for k, v in replay._parts.items()}}
    for sysid, v in d.vehicles.items():
        tel = v.telemetry
        out[f"vehicle {sysid}"] = dict(
            kind=v.kind, reboots=v.reboots, clocks={c: dict(vars(k)) for c, k in v.clocks.items()},
            invalid=list(tel.invalid_values.items()), q=tel.quaternion, pos=tel.position_ned,
            attitude_t=tel.last_attitude_msg_t, mode=tel.mode, buffers=list(tel.buffers))
    return out


def _assert_same(a: Any, b: Any, where: str = "") -> None:
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        if a.dtype == object:
            assert list(a) == list(b), where
        else:
            assert _same_bits(a.astype(np.float64), b.astype(np.float64)), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), (where, list(a), b)
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list | tuple):
        assert isinstance(b, list | tuple) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert a == b, (where, a, b)


def _both_ways(buf: bytes) -> None:
    """Every record's frame through ``ingest`` one by one, and all through
    ``ingest_frames``: the same decoder state and rows."""
    records = split_records(buf)
    rows = records.rows
    one_by_one = StationReplay(ReadOptions(), datagrams=True)
    for start, length, stamp in rows[:, [START, LENGTH, STAMP]].tolist():
        one_by_one.ingest(buf[start:start + length], stamp * 1000)
    batched = StationReplay(ReadOptions(), datagrams=True)
    batched.ingest_frames(buf, rows, rows[:, STAMP] * 1000)
    _assert_same(_state(one_by_one), _state(batched))


@pytest.mark.parametrize("case", sorted(SYNTHETIC))
def test_frames_in_columns_leave_the_decoder_as_one_by_one(case: str):
    _both_ways(_px4_like(**SYNTHETIC[case]))


@pytest.mark.parametrize("path", TLOGS)
def test_a_shared_tlogs_frames_in_columns_leave_the_decoder_as_one_by_one(path: Path):
    """All frames (ArduPilot's own too: the dialect follows the first HEARTBEAT)."""
    _both_ways(path.read_bytes())


@pytest.mark.parametrize("path", [*TLOGS, *(pytest.param(c, id=c) for c in sorted(SYNTHETIC))])
def test_read_tlog_gives_the_same_flight_without_columns(path: Path | str, tmp_path,
                                                         monkeypatch):
    if isinstance(path, str):
        data = _px4_like(**SYNTHETIC[path])
        path = tmp_path / "synthetic.tlog"
        path.write_bytes(data)
    fast = dataclasses.asdict(read_tlog(path))
    monkeypatch.setattr(mavlink_replay.ReplayDecoder, "columns", False)
    _assert_same(dataclasses.asdict(read_tlog(path)), fast)
