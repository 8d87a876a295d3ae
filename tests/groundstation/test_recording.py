"""The MCAP recorder and its reader: round trips, schemas, crash safety, rotation, bad input."""

from __future__ import annotations

import errno
import gc
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import common as mavlink
from scipy.spatial.transform import Rotation

import groundstation.link.protocol  # noqa: F401  (MAVLink 2 / common)
from flightdata.recording import json_encoding
from flightdata.recording import writer as recorder_module
from flightdata.recording.json_encoding import mavlink_json_schema
from flightdata.recording.reader import (
    RecordingCutWarning,
    RecordingReader,
    aliv_metadata,
    read_recording,
    redecode_raw,
    scan_recording,
)
from flightdata.recording.writer import (
    FRAME_TRANSFORM_SCHEMA,
    POSE_IN_FRAME_SCHEMA,
    Recorder,
    RecorderConfig,
    RecordingError,
    recording_files,
)
from tests.helpers import ROOT, SimulatedMonotonic


# --- helpers ----------------------------------------------------------------------------------
def _messages(n: int, seed: int = 0) -> list:
    """A mix of the messages the ground station sees most, from two components."""
    rng = random.Random(seed)
    out = []
    for i in range(n):
        t = i * 0.004
        kind = i % 5
        if kind == 0:
            msg = mavlink.MAVLink_attitude_message(int(t * 1e3), rng.uniform(-1, 1),
                                                   rng.uniform(-1, 1), rng.uniform(-3, 3),
                                                   0.01, -0.02, 0.03)
        elif kind == 1:
            msg = mavlink.MAVLink_highres_imu_message(
                int(t * 1e6), 0.1, -0.2, -9.81, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1013.25,
                0.01, 0.5, 21.5, 0x1FFF, 0)
        elif kind == 2:
            msg = mavlink.MAVLink_servo_output_raw_message(
                int(t * 1e6), 0, *[1000 + (i * 7 + k) % 1000 for k in range(16)])
        elif kind == 3:
            msg = mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0x81, 0x60000, 4, 3)
        else:
            msg = mavlink.MAVLink_param_value_message(b"MC_ROLL_P", 6.5, 9, 900, i % 900)
        out.append(msg)
    return out


def _packed_stream(n: int, seed: int = 0, garbage: bool = True) -> tuple[bytes, int]:
    """Frames of ``_messages`` packed by sysid 1 / compid 1 or 191, with garbage between."""
    rng = random.Random(seed)
    senders = [mavlink.MAVLink(None, srcSystem=1, srcComponent=1),
               mavlink.MAVLink(None, srcSystem=1, srcComponent=191)]
    parts = []
    for i, msg in enumerate(_messages(n, seed)):
        parts.append(bytes(msg.pack(senders[i % 7 == 0])))
        if garbage and i % 13 == 0:  # no 0xFD / 0xFE: garbage that cannot swallow a frame
            parts.append(bytes(rng.choice(range(0, 0xFD)) for _ in range(rng.randint(1, 12))))
    return b"".join(parts), n


def _live_ground_station(rec: Recorder, stream: bytes, seed: int = 0, t0: int = 10**18) -> list:
    """What the live ground station does: read pieces, record raw, decode, record decoded."""
    rng = random.Random(seed)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    decoded = []
    pos = 0
    k = 0
    while pos < len(stream):
        size = rng.randint(1, 300)  # serial-like reads: frames split anywhere
        piece = stream[pos:pos + size]
        pos += size
        t = t0 + k * 1_000_000
        k += 1
        rec.raw(t, piece)
        for msg in parser.parse_buffer(piece) or []:
            if msg.get_type() == "BAD_DATA":
                rec.event(t, "bad_frame", reason=msg.reason, data=bytes(msg.data))
                continue
            rec.message(t, msg.get_type(), msg.to_dict(), msg.get_srcSystem(),
                        msg.get_srcComponent())
            decoded.append(msg)
    return decoded


def _fields(msg) -> dict:
    d = msg.to_dict()
    d.pop("mavpackettype")
    return d


def _foxglove_parseable(schema: dict, where: str = "root") -> None:
    """The rules of Foxglove's parseJsonSchema (packages/mcap-support), which throws otherwise."""
    assert schema.get("type") == "object", where
    assert isinstance(schema.get("properties"), dict), where
    scalar = {"boolean", "number", "integer", "string"}
    for name, sub in schema["properties"].items():
        kind = sub.get("type")
        if kind == "string":
            assert sub.get("contentEncoding") in (None, "base64"), f"{where}.{name}"
        elif kind == "object":
            _foxglove_parseable(sub, f"{where}.{name}")
        elif kind == "array":
            items = sub["items"]
            assert items.get("type") in scalar | {"object"}, f"{where}.{name}"
            if items["type"] == "object":
                _foxglove_parseable(items, f"{where}.{name}[]")
        else:
            assert kind in scalar, f"{where}.{name}: type {kind!r}"


def _strict_loads(data: bytes):
    def no_constant(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(data, parse_constant=no_constant)


# --- round trip -------------------------------------------------------------------------------
@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_of_every_record_kind(tmp_path: Path, compression: str) -> None:
    meta = {"connection": "udpin:0.0.0.0:14550", "airframe": "aliv3.toml", "operator": 7}
    custom = {"a": 1, "b": [1.5, 2.5], "c": {"d": "x"}, "e": None, "f": b"\x01\x02"}
    with Recorder(tmp_path, compression=compression, metadata=meta) as rec:
        rec.raw(1_000, b"\xfd\x09\x00garbage", link="udp")
        rec.raw(1_001, bytearray(b"\xfe\x01"), link="serial")
        rec.message(2_000, "ATTITUDE", {"mavpackettype": "ATTITUDE", "time_boot_ms": 5,
                                        "roll": 0.25, "pitch": -0.5, "yaw": 3.0,
                                        "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": 1e-9},
                    1, 1)
        rec.message(2_001, "MY_CUSTOM", custom, 2, 200)
        rec.event(3_000, "link_lost", link="udp", silence_s=3.5)
        rec.event(3_001, "new_vehicle", sysid=2)
        rec.pose(4_000_000_123, 1, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0))
        assert rec.path.name.startswith("aliv-") and rec.path.suffix == ".mcap"
    assert rec.closed and rec.paths == [rec.path]
    rec.close()  # idempotent

    got = list(read_recording(rec.path))
    assert [(t, ts) for t, ts, _ in got] == [
        ("/mavlink/raw", 1_000), ("/mavlink/raw", 1_001), ("/mavlink/ATTITUDE", 2_000),
        ("/mavlink/MY_CUSTOM", 2_001), ("/events", 3_000), ("/events", 3_001),
        ("/tf", 4_000_000_123), ("/pose", 4_000_000_123)]
    assert got[0][2] == b"\xfd\x09\x00garbage" and got[1][2] == b"\xfe\x01"
    assert got[2][2] == {"time_boot_ms": 5, "roll": 0.25, "pitch": -0.5, "yaw": 3.0,
                         "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": 1e-9,
                         "_sysid": 1, "_compid": 1}
    assert got[3][2] == {"a": 1, "b": [1.5, 2.5], "c": {"d": "x"}, "e": None, "f": [1, 2],
                         "_sysid": 2, "_compid": 200}
    assert got[4][2] == {"kind": "link_lost", "link": "udp", "silence_s": 3.5}
    assert got[5][2] == {"kind": "new_vehicle", "sysid": 2}
    assert got[6][2]["timestamp"] == {"sec": 4, "nsec": 123}
    assert got[6][2]["child_frame_id"] == "base_link_1"
    assert got[7][2]["frame_id"] == "world"

    info = scan_recording(rec.path)
    assert info.complete and info.bytes_unread == 0 and info.error is None
    assert info.messages == 8
    links = [r.link for r in RecordingReader(rec.path).records(topics=["/mavlink/raw"])]
    assert links == ["udp", "serial"]
    md = aliv_metadata(rec.path)
    assert md["connection"] == "udpin:0.0.0.0:14550" and md["operator"] == "7"
    assert md["file_index"] == "0" and md["previous_file"] == "" and md["aliv_version"]

    # A complete file is a normal MCAP file: the seeking reader (summary, indexes) reads it.
    with open(rec.path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 8
        encodings = {c.topic: (c.message_encoding, c.schema_id) for c in
                     summary.channels.values()}
        assert encodings["/mavlink/raw"] == ("mavlink", 0)
        schemas = {s.name: s for s in summary.schemas.values()}
        assert {"mavlink.ATTITUDE", "mavlink.MY_CUSTOM", "aliv.Event", "foxglove.FrameTransform",
                "foxglove.PoseInFrame"} <= set(schemas)
        assert all(s.encoding == "jsonschema" for s in schemas.values())
        assert sum(1 for _ in reader.iter_messages()) == 8


# --- schemas ----------------------------------------------------------------------------------
def test_mavlink_schemas_are_valid_and_typed() -> None:
    validator_cls = jsonschema.Draft202012Validator
    for cls in mavlink.mavlink_map.values():
        schema = mavlink_json_schema(cls.msgname)
        validator_cls.check_schema(schema)
        _foxglove_parseable(schema)
    servo = mavlink_json_schema("SERVO_OUTPUT_RAW")["properties"]
    assert servo["servo9_raw"]["type"] == "integer" and servo["servo9_raw"]["maximum"] == 65535
    assert "unit us" in servo["servo1_raw"]["description"]
    att = mavlink_json_schema("ATTITUDE")["properties"]
    assert att["rollspeed"]["type"] == "number" and "rad/s" in att["rollspeed"]["description"]
    hil = mavlink_json_schema("HIL_ACTUATOR_CONTROLS")["properties"]
    assert hil["controls"] == {"type": "array", "items": {"type": "number"}, "maxItems": 16,
                               "description": hil["controls"]["description"]}
    assert hil["flags"]["maximum"] == 2**64 - 1
    param = mavlink_json_schema("PARAM_VALUE")["properties"]
    assert param["param_id"]["type"] == "string" and param["param_id"]["maxLength"] == 16
    assert "enum MAV_PARAM_TYPE" in param["param_type"]["description"]
    hb = mavlink_json_schema("HEARTBEAT")["properties"]
    assert "bitmask MAV_MODE_FLAG" in hb["base_mode"]["description"]
    inferred = mavlink_json_schema("NOT_A_MESSAGE", {"x": 1.0, "n": 3, "s": "a", "l": [1],
                                                     "z": None, "o": {"p": True}})
    validator_cls.check_schema(inferred)
    _foxglove_parseable(inferred)
    assert set(inferred["properties"]) == {"x", "n", "s", "l", "o", "_sysid", "_compid"}


def test_recorded_messages_validate_against_their_recorded_schemas(tmp_path: Path) -> None:
    stream, _ = _packed_stream(400)
    with Recorder(tmp_path) as rec:
        _live_ground_station(rec, stream)
        rec.event(1, "vehicle_rebooted", sysid=1)
    with open(rec.path, "rb") as f:
        validators = {}
        count = 0
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding != "json":
                continue
            if channel.id not in validators:
                schema_doc = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(schema_doc)
                validators[channel.id] = jsonschema.Draft202012Validator(schema_doc)
            validators[channel.id].validate(_strict_loads(message.data))
            count += 1
    assert count > 400 and len(validators) == 6


def test_foxglove_pose_payloads_match_the_schemas_and_frames(tmp_path: Path) -> None:
    for schema in (FRAME_TRANSFORM_SCHEMA, POSE_IN_FRAME_SCHEMA):
        jsonschema.Draft202012Validator.check_schema(schema)
        _foxglove_parseable(schema)
    rng = np.random.default_rng(3)
    poses = []
    with Recorder(tmp_path) as rec:
        for i in range(50):
            q = rng.normal(size=4) * 3.0  # not normalised: the recorder normalises
            p = rng.normal(size=3) * 10.0
            rec.pose(1_700_000_000_000_000_000 + i, 1 + i % 2, p, q)
            poses.append((p, q / np.linalg.norm(q)))
        rec.pose(5, 1, (math.nan, 0, 0), (1, 0, 0, 0))
        rec.pose(5, 1, (0, 0, 0), (0, 0, 0, 0))
        rec.pose(5, 1, ("a", 0, 0), (1, 0, 0, 0))
        rec.pose(5, 1, None, (1, 0, 0, 0))
        assert rec.skipped_poses == 4
    tf_v = jsonschema.Draft202012Validator(FRAME_TRANSFORM_SCHEMA)
    pose_v = jsonschema.Draft202012Validator(POSE_IN_FRAME_SCHEMA)
    tfs = [p for t, _, p in read_recording(rec.path) if t == "/tf"]
    pins = [p for t, _, p in read_recording(rec.path) if t == "/pose"]
    assert len(tfs) == len(pins) == 50
    flip = np.diag([1.0, -1.0, -1.0])  # NED -> world and FRD -> FLU: 180 deg about x
    for i, ((p, q), tf, pin) in enumerate(zip(poses, tfs, pins, strict=True)):
        tf_v.validate(tf)
        pose_v.validate(pin)
        assert tf["parent_frame_id"] == "world" and tf["child_frame_id"] == f"base_link_{1 + i % 2}"
        assert tf["timestamp"] == {"sec": 1_700_000_000, "nsec": i}
        t = tf["translation"]
        np.testing.assert_allclose([t["x"], t["y"], t["z"]], flip @ p, rtol=1e-12)
        r = tf["rotation"]
        assert pin["pose"] == {"position": t, "orientation": r}
        r_world_flu = Rotation.from_quat([r["x"], r["y"], r["z"], r["w"]]).as_matrix()
        r_ned_frd = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
        np.testing.assert_allclose(r_world_flu, flip @ r_ned_frd @ flip, atol=1e-12)
        # z up: a level vehicle's body z (FLU up) is world z
    level = Rotation.from_quat([0, 0, 0, 1])
    assert np.allclose(level.apply([0, 0, 1]), [0, 0, 1])


# --- crash safety -----------------------------------------------------------------------------
_CHILD = textwrap.dedent("""
    import os, sys
    sys.path.insert(0, {root!r})
    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import common as mavlink
    from flightdata.recording import writer
    from tests.helpers import SimulatedMonotonic
    clock = writer.time = SimulatedMonotonic()  # chunks age on this clock, not the wall
    rec = writer.Recorder(sys.argv[1], max_chunk_age_s={age}, chunk_bytes={chunk})
    print(rec.path, flush=True)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = clock.ns
    for i in range({count}):
        clock.ns = t0 + i * {interval_ns}
        msg = mavlink.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
        rec.raw(clock.ns, bytes(msg.pack(mav)))
        rec.message(clock.ns, "ATTITUDE", msg.to_dict(), 1, 1)
    print("written", clock.ns, flush=True)
    sys.stdin.read()  # SIGKILLed here, between two writes, the open chunk in memory
""")


def test_sigkill_loses_at_most_one_chunk_age(tmp_path: Path) -> None:
    """A process killed between two writes loses only its open chunk, which is younger than
    max_chunk_age_s. The recorder's clock is simulated in the child (2 ms a message, 2.2 s
    in all), so the outcome does not depend on how busy the machine is."""
    # chunks so big that only their age can end them in this test
    age, interval_s, count = 1.0, 0.002, 1100
    code = _CHILD.format(root=str(ROOT), age=age, chunk=64 * 2**20, count=count,
                         interval_ns=round(interval_s * 1e9))
    child = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        path = Path(child.stdout.readline().strip())
        written = child.stdout.readline().split()
        assert written[:1] == ["written"], written
        last_written_ns = int(written[1])
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    reader = RecordingReader(path, warn=False)
    records = list(reader)
    info = reader.info
    assert not info.complete and info.messages == len(records) > count
    assert info.bytes_unread < 100  # killed between writes: only the chunk in memory is lost
    # by the recorder's own clock: the open chunk was lost, and it was younger than its age
    lost_s = (last_written_ns - records[-1].log_time_ns) / 1e9
    assert 0 < lost_s < age, lost_s
    # nothing missing before the cut: sequence numbers and the vehicle's counter run on
    assert [r.sequence for r in records] == list(range(len(records)))
    boot = [r.payload["time_boot_ms"] for r in records if r.topic == "/mavlink/ATTITUDE"]
    assert boot == list(range(len(boot)))
    with pytest.warns(RecordingCutWarning):
        assert [m.time_boot_ms for m in redecode_raw(path)][:len(boot)] == boot


def test_a_file_cut_at_70_percent_reads_up_to_its_last_complete_chunk(tmp_path: Path) -> None:
    stream, _ = _packed_stream(3000, garbage=False)
    with Recorder(tmp_path / "rec", chunk_bytes=16 * 1024) as rec:
        _live_ground_station(rec, stream)
    full = list(read_recording(rec.path))
    cut = tmp_path / "cut.mcap"
    shutil.copy(rec.path, cut)
    size = cut.stat().st_size
    os.truncate(cut, int(size * 0.7))

    # mcap's own seeking reader needs the footer: it cannot read this file at all
    with open(cut, "rb") as f, pytest.raises(Exception):  # noqa: B017 - any error will do
        list(make_reader(f).iter_messages())
    with pytest.warns(RecordingCutWarning, match="bytes of an incomplete record"):
        got = list(read_recording(cut))
    assert 0.5 * len(full) < len(got) < 0.75 * len(full)
    assert got == full[:len(got)]
    info = scan_recording(cut)
    assert not info.complete and info.error and info.messages == len(got)
    assert info.size_bytes == int(size * 0.7)
    assert 0 < info.bytes_unread <= 16 * 1024  # part of one chunk (compressed) or index
    assert info.messages_end <= info.records_end == info.size_bytes - info.bytes_unread
    assert aliv_metadata(cut)["file_index"] == "0"


def test_chunks_close_by_age_so_the_open_file_is_readable(tmp_path: Path,
                                                          monkeypatch) -> None:
    clock = SimulatedMonotonic()  # the recorder ages its chunks on this clock
    monkeypatch.setattr(recorder_module, "time", clock)
    with Recorder(tmp_path, max_chunk_age_s=0.05) as rec:
        for i in range(20):
            rec.raw(i, b"x" * 10)
        rec.poll()
        assert scan_recording(rec.path).messages == 0  # one young chunk, still in memory
        clock.advance(0.06)
        rec.raw(20, b"y")  # older than 0.05 s: the chunk ends with this message
        assert scan_recording(rec.path).messages == 21
        rec.raw(21, b"z")
        clock.advance(0.06)
        rec.poll()  # an idle link: poll() ends the old chunk
        assert scan_recording(rec.path).messages == 22
        rec.raw(22, b"w")
        rec.flush()
        info = scan_recording(rec.path)
        assert info.messages == 23 and not info.complete
    assert scan_recording(rec.path).complete


# --- rotation ---------------------------------------------------------------------------------
def test_rotation_by_size_loses_no_message(tmp_path: Path) -> None:
    stream, _ = _packed_stream(6000)
    with Recorder(tmp_path, rotate_bytes=40_000, chunk_bytes=8 * 1024,
                  metadata={"connection": "tcp:127.0.0.1:5760"}) as rec:
        decoded = _live_ground_station(rec, stream)
        for i in range(30):
            rec.pose(10**18 + i, 1, (i, 0, 0), (1, 0, 0, 0))  # /tf + /pose across rotations
    assert len(rec.paths) >= 4
    assert recording_files(tmp_path) == rec.paths  # names are unique and sort in start order
    records = []
    for index, path in enumerate(rec.paths):
        reader = RecordingReader(path)
        records.extend(reader)
        assert reader.info.complete
        md = aliv_metadata(path)
        assert md["file_index"] == str(index) and md["connection"] == "tcp:127.0.0.1:5760"
        assert md["previous_file"] == (rec.paths[index - 1].name if index else "")
        assert path.stat().st_size < 40_000 + 3 * 8 * 1024
    assert [r.sequence for r in records] == list(range(rec.message_count))
    assert sum(r.topic == "/tf" for r in records) == 30
    assert sum(r.topic == "/pose" for r in records) == 30
    raw = b"".join(r.payload for r in records if r.topic == "/mavlink/raw")
    assert raw == stream
    redecoded = list(redecode_raw(rec.paths))
    assert [_fields(m) for m in redecoded] == [_fields(m) for m in decoded]
    json_msgs = [r.payload for r in records if r.topic.startswith("/mavlink/")
                 and r.topic != "/mavlink/raw"]
    assert len(json_msgs) == len(decoded) == 6000


def test_file_names_are_unique_within_one_second(tmp_path: Path) -> None:
    recs = [Recorder(tmp_path, prefix="gs") for _ in range(3)]
    for r in recs:
        r.close()
    names = [r.path.name for r in recs]
    assert len(set(names)) == 3
    assert recording_files(tmp_path, "gs") == sorted(r.path for r in recs)


# --- re-decoding ---------------------------------------------------------------------------
def test_raw_channel_redecodes_to_the_decoded_channel(tmp_path: Path) -> None:
    stream, n = _packed_stream(2000, seed=5)
    # one corrupted frame: both the live parser and the re-decode see it as bad data
    corrupt = bytearray(stream)
    corrupt[1000] ^= 0xFF
    with Recorder(tmp_path) as rec:
        decoded = _live_ground_station(rec, bytes(corrupt), seed=5)
    assert n - 3 <= len(decoded) < n
    records = list(RecordingReader(rec.path))
    live = [(r.topic.removeprefix("/mavlink/"), r.payload) for r in records
            if r.topic.startswith("/mavlink/") and r.topic != "/mavlink/raw"]
    redecoded = list(redecode_raw(rec.path))
    assert len(redecoded) == len(live) == len(decoded)
    for msg, (msg_type, payload) in zip(redecoded, live, strict=True):
        assert msg.get_type() == msg_type
        assert {**_fields(msg), "_sysid": msg.get_srcSystem(),
                "_compid": msg.get_srcComponent()} == payload
    assert {m.get_srcComponent() for m in redecoded} == {1, 191}
    assert any(r.topic == "/events" and r.payload["kind"] == "bad_frame" for r in records)
    bad = [m for m in redecode_raw(rec.path, include_bad=True) if m.get_type() == "BAD_DATA"]
    assert bad
    assert abs(redecoded[0]._timestamp - 1e9) < 1.0


# --- bad input --------------------------------------------------------------------------------
_ODD = {
    "nan": math.nan, "inf": math.inf, "ninf": -math.inf, "bytes": b"\x00\xff",
    "bytearray": bytearray(b"ab"), "big": 2**70, "neg": -(2**65), "np32": np.float32(1.5),
    "nparr": np.array([1.0, math.nan]), "npint": np.int64(3), "keys": {1: "a", (1, 2): "b"},
    "surrogate": "a\udc80b", "set": {4}, "obj": object(), "nested": [math.nan, [math.inf, b"x"]],
    "text": "Grüße",
}
_ODD_EXPECTED = {
    "nan": None, "inf": None, "ninf": None, "bytes": [0, 255], "bytearray": [97, 98],
    "big": 2**70, "neg": -(2**65), "np32": 1.5, "nparr": [1.0, None], "npint": 3,
    "keys": {"1": "a", "(1, 2)": "b"}, "surrogate": "a\udc80b", "set": [4],
    "nested": [None, [None, [120]]], "text": "Grüße", "_sysid": 1, "_compid": 1,
}


@pytest.mark.parametrize("backend", ["fast", "stdlib"])
def test_odd_values_never_raise_and_give_valid_json(tmp_path: Path, backend: str,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    if backend == "stdlib":
        monkeypatch.setattr(json_encoding, "fast_dumps", json_encoding.stdlib_dumps)
    with Recorder(tmp_path) as rec:
        rec.message(1, "ODD", _ODD, 1, 1)
        rec.message(2, "ATTITUDE", {"roll": math.nan, "pitch": math.inf}, 1, 1)
        rec.message(3, "NOT_A_DICT", None, 1, 1)
        rec.message(4, "ATTITUDE", {"time_boot_ms": 2**80}, 2**9, -1)
        rec.event(5, "bad_frame", data=b"\xfd\x00", reason=math.nan)
        rec.raw(6, "text")
        rec.raw(7, memoryview(b"mv"))
        rec.raw(8, [1, 2, 3])
        rec.raw(-5, b"negative time")
        rec.raw(2**70, b"huge time")
        rec.raw("soon", b"not a time")
    with open(rec.path, "rb") as f:
        payloads = [(c.topic, m.log_time, m.data) for _, c, m in
                    make_reader(f).iter_messages(log_time_order=False)]
    parsed = [_strict_loads(d) for t, _, d in payloads if t != "/mavlink/raw"]
    odd = parsed[0]
    assert odd.pop("obj").startswith("<object")
    assert odd == _ODD_EXPECTED
    assert parsed[1] == {"roll": None, "pitch": None, "_sysid": 1, "_compid": 1}
    assert parsed[2] == {"_value": None, "_sysid": 1, "_compid": 1}
    assert parsed[3] == {"time_boot_ms": 2**80, "_sysid": 512, "_compid": -1}
    assert parsed[4] == {"kind": "bad_frame", "data": [253, 0], "reason": None}
    raws = [(ts, d) for t, ts, d in payloads if t == "/mavlink/raw"]
    assert [d for _, d in raws] == [b"text", b"mv", b"\x01\x02\x03", b"negative time",
                                    b"huge time", b"not a time"]
    assert raws[3][0] == 0 and raws[4][0] == 2**64 - 1 and raws[5][0] > 10**18


def test_disk_full_raises_one_recording_error_and_keeps_the_file_readable(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    limit = 60_000
    written = {"n": 0}
    real_write = os.write

    def filling_disk(fd: int, data) -> int:
        room = limit - written["n"]
        if room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = real_write(fd, bytes(data[:room]))  # a short write, as a filling disk does
        written["n"] += n
        return n

    monkeypatch.setattr(recorder_module, "_write_fd", filling_disk)
    stream, _ = _packed_stream(20000, garbage=False)
    rec = Recorder(tmp_path, chunk_bytes=4096)
    errors = []
    sent = 0
    for i in range(0, len(stream), 60):
        try:
            rec.raw(i, stream[i:i + 60])
            sent += 1
        except RecordingError as exc:
            errors.append(exc)
    rec.flush()
    rec.poll()
    rec.close()
    rec.close()
    assert len(errors) == 1
    err = errors[0]
    assert err.path == rec.path and str(rec.path) in str(err) and "No space left" in str(err)
    assert isinstance(rec.error, OSError) and rec.dropped > 0
    assert rec.path.stat().st_size == limit
    with pytest.warns(RecordingCutWarning):
        got = [p for t, _, p in read_recording(rec.path)]
    assert len(got) > 100
    assert b"".join(got) == stream[:len(got) * 60]


def _raw_records(paths: list[Path]) -> list[tuple]:
    return [(r.topic, r.log_time_ns, r.sequence, r.payload) for path in paths
            for r in RecordingReader(path)]


def test_raw_chunks_records_what_raw_of_each_records(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """A poll's backlog in one call (Recorder.raw_chunks): the same records, sequence numbers
    and files (rotated mid-batch) as raw() of each chunk; on a full disk the same one error
    and the same count of dropped chunks."""
    stream, _ = _packed_stream(6000, garbage=False)
    chunks = [stream[i:i + 97] for i in range(0, len(stream), 97)]
    times = [10**15 + 4_000_000 * i for i in range(len(chunks))]
    rng = random.Random(3)
    cuts = [0]
    while cuts[-1] < len(chunks):
        cuts.append(min(len(chunks), cuts[-1] + rng.choice([1, 2, 16, 255, 256])))

    def record(folder: Path, batched: bool, limit: int | None = None) -> Recorder:
        written = {"n": 0}

        def filling_disk(fd: int, data) -> int:
            room = limit - written["n"]
            if room <= 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            n = os.write(fd, bytes(data[:room]))
            written["n"] += n
            return n

        if limit is not None:
            monkeypatch.setattr(recorder_module, "_write_fd", filling_disk)
        rec = Recorder(folder, rotate_bytes=30_000, chunk_bytes=4096)
        errors = []
        for lo, hi in zip(cuts, cuts[1:], strict=False):
            try:
                if batched:
                    rec.raw_chunks(times[lo:hi], chunks[lo:hi], link="udp")
                else:
                    for t, chunk in zip(times[lo:hi], chunks[lo:hi], strict=True):
                        try:
                            rec.raw(t, chunk, link="udp")
                        except RecordingError as exc:
                            errors.append(exc)
            except RecordingError as exc:
                errors.append(exc)
        rec.flush()
        rec.close()
        monkeypatch.undo()
        rec.errors = errors  # type: ignore[attr-defined]
        return rec

    each = record(tmp_path / "each", batched=False)
    batched = record(tmp_path / "batched", batched=True)
    assert len(each.paths) >= 3 and len(batched.paths) == len(each.paths)
    assert _raw_records(batched.paths) == _raw_records(each.paths)
    assert b"".join(r[3] for r in _raw_records(batched.paths)) == stream
    full = [record(tmp_path / name, batched=name == "full_batched", limit=20_000)
            for name in ("full_each", "full_batched")]
    assert [len(r.errors) for r in full] == [1, 1]
    assert full[0].dropped == full[1].dropped > 0
    assert full[0].message_count == full[1].message_count


_RLIMIT_CHILD = textwrap.dedent("""
    import resource, signal, sys
    sys.path.insert(0, {root!r})
    from flightdata.recording.writer import Recorder, RecordingError
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # get EFBIG instead of being killed
    resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))
    rec = Recorder(sys.argv[1], chunk_bytes=8192)
    try:
        for i in range(1_000_000):
            rec.raw(i, i.to_bytes(4, "little") * 16)
    except RecordingError as exc:
        print("error", exc.path, exc, flush=True)
    rec.raw(0, b"dropped")
    rec.close()
    print("dropped", rec.dropped)
""")


def test_a_real_write_error_from_the_os(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-c", _RLIMIT_CHILD.format(root=str(ROOT)),
                          str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("error ") and "File too large" in lines[0]
    path = Path(lines[0].split()[1])
    assert lines[1] == "dropped 1"
    assert path.stat().st_size <= 100_000
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingCutWarning)
        got = [p for _, _, p in read_recording(path)]
    assert len(got) > 500
    assert got == [i.to_bytes(4, "little") * 16 for i in range(len(got))]


def test_config_is_checked() -> None:
    with pytest.raises(ValueError, match="compression"):
        RecorderConfig(compression="gzip")
    with pytest.raises(ValueError):
        RecorderConfig(prefix="a/b")
    with pytest.raises(ValueError):
        RecorderConfig(max_chunk_age_s=-1)
    with pytest.raises(RecordingError, match="creating the folder failed"):
        Recorder("/proc/aliv-not-here")


def test_a_recorder_nobody_closed_still_gets_its_footer(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    rec.raw(1, b"abc")
    path = rec.path
    del rec
    gc.collect()
    info = scan_recording(path)
    assert info.complete and info.messages == 1
