"""The log readers (replay): every real log in ../shared/flights, our MCAP layout, bad input.

The logs live beside the clone (never in the repository); the tests that need them are marked
``reallogs`` and skip only when ../shared/flights is absent (tests/conftest.py). Figures
checked against what the logs' README says of them.
"""

from __future__ import annotations

import functools
import json
import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from aliv.main import main
from flightdata import schema
from flightdata.flight import Flight, robust_span
from flightdata.mavlink.dialect import mavlink, px4_custom_mode
from flightdata.recording.writer import Recorder
from flightdata.telemetry import TelemetryConfig
from flightdata.topics import table
from groundstation.station import GroundStation, StationConfig
from replay.formats.detect import LogError
from replay.formats.options import ReadOptions
from replay.formats.reader import open_log
from replay.formats.tlog import split_records
from tests.helpers import ROOT, flight_files, flight_path

NO_FLIGHT_TOPICS = {"talker.mcap", "TenMessages.mcap"}  # foreign MCAP without flight data


def _log(rel: str) -> Path:
    return flight_path(rel)


@functools.cache
def _open(rel: str, name_outputs: str = "auto") -> Flight:
    return open_log(_log(rel), ReadOptions(name_outputs=name_outputs))


def _warned(flight: Flight, *words: str) -> bool:
    return any(all(w in line for w in words) for line in flight.warnings)


def _check_tables(flight: Flight) -> None:
    """Every topic: all schema columns, one length, float64 (object for text), sorted t."""
    for name, tab in flight.topics.items():
        tp = schema.TOPICS_BY_NAME[name]
        assert tuple(tab) == tp.all_column_names, name
        n = len(tab["t"])
        assert n > 0, name
        for col in tp.all_columns:
            values = tab[col.name]
            assert values.shape == (n,), (name, col.name)
            assert values.dtype == (object if col.is_text else np.float64), (name, col.name)
        assert np.all(np.diff(tab["t"]) >= 0), f"{name}: t not sorted"


# --- every real file -----------------------------------------------------------------------
@pytest.mark.parametrize("path", flight_files("ulog/*.ulg", "tlog/*.tlog", "mcap/*.mcap"))
def test_every_file_opens_or_says_clearly_why_not(path: Path):
    if path.name in NO_FLIGHT_TOPICS:
        with pytest.raises(LogError, match="no flight topics") as err:
            open_log(path)
        assert path.name in str(err.value) and "\n" not in str(err.value)
        return
    flight = open_log(path)
    assert flight.format == {".ulg": "ulog", ".tlog": "tlog", ".mcap": "mcap"}[path.suffix]
    assert flight.topics and flight.duration_s > 0
    assert flight.time_base in ("boot", "unix")
    _check_tables(flight)
    assert all(isinstance(w, str) and "\n" not in w for w in flight.warnings)


@pytest.mark.reallogs
def test_quadrotor_local_ulog():
    f = _open("ulog/quadrotor_local.ulg")
    assert f.duration_s == pytest.approx(92.5, abs=0.5)
    assert f.rate_hz("imu") == pytest.approx(219, abs=3)
    assert f.rate_hz("attitude") == pytest.approx(20, abs=1)
    assert f.rate_hz("mag") == pytest.approx(2, abs=0.3)
    assert f.rate_hz("baro") == pytest.approx(5, abs=0.5)
    for topic in ("imu", "mag", "baro", "attitude", "local_position", "actuator_outputs",
                  "actuator_motors", "attitude_setpoint", "status", "gps"):
        assert f.has(topic), topic
    assert f.has("imu", "accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z")
    assert f.time_base == "boot" and f.format == "ulog"
    assert f.vehicle["autopilot"] == "PX4" and f.vehicle["hardware"] == "PX4_FMU_V6C"
    assert f.vehicle["vehicle_type"] == "QUADROTOR" and "v1.16" in f.vehicle["firmware"]
    assert len(f.parameters) > 1000 and "EKF2_MAG_DECL" in f.parameters
    # gravity on the accelerometer, the field in gauss, pressure in Pa
    assert np.nanmedian(np.linalg.norm(np.column_stack(
        [f.column("imu", f"accel_{a}") for a in "xyz"]), axis=1)) == pytest.approx(9.8, abs=0.3)
    assert 0.2 < np.nanmedian(np.abs(f.column("mag", "mag_z"))) < 0.7
    assert 8e4 < np.nanmedian(f.column("baro", "pressure_pa")) < 1.1e5
    # no GNSS fix: PX4 flags its horizontal velocity invalid (the rerun reads this)
    assert f.has("local_position", "v_xy_valid") and not np.any(
        f.column("local_position", "v_xy_valid") > 0)
    # the magnetometer, on its own stamps, also sits on the IMU rows (fresh = bits 6-8)
    fresh = (f.column("imu", "fields_updated").astype(int) & 0x1C0) == 0x1C0
    assert np.count_nonzero(fresh) == pytest.approx(f.samples("mag"), abs=2)
    assert np.all(np.isnan(f.column("imu", "mag_x")[~fresh]))
    # PWM outputs, 4 motors moving; not an ALIV3: only the raw channels
    out = f.topics["actuator_outputs"]
    port0 = out["port"] == 0
    assert 1000 <= np.nanmax(out["servo1"][port0]) <= 2000
    assert np.all(np.isnan(out["m1"])) and "raw channels" in f.vehicle["output_names"]
    assert f.vehicle["actuator_outputs_units"].startswith("0: us")
    modes = set(f.column("status", "mode"))
    assert modes and all(isinstance(m, str) and m for m in modes)


@pytest.mark.reallogs
def test_sample_log_small_duration_ignores_the_stray_mission_stamp():
    f = _open("ulog/sample_log_small.ulg")
    assert f.duration_s == pytest.approx(6.5, abs=0.2)
    assert _warned(f, "far after the data", "mission")
    out = f.topics["actuator_outputs"]
    moving = [i for i in range(1, 9) if np.nanstd(out[f"servo{i}"][out["port"] == 0]) > 1]
    assert len(moving) == 8  # all 8 channels move in this VTOL hop


def test_span_is_robust_to_a_stray_far_stamp():
    t = np.arange(0.0, 6.5, 0.005)
    flight = Flight("ulog", Path("x.ulg"), {
        "imu": table("imu", {"t": t}),
        "status": table("status", {"t": np.array([1.0, 1194.0])})})
    assert flight.duration_s == pytest.approx(6.5, abs=0.01)
    assert robust_span([np.array([5.0])]) == (5.0, 5.0)
    assert math.isnan(Flight("ulog", Path("x"), {}).span()[0])
    assert Flight("ulog", Path("x"), {}).duration_s == 0.0


@pytest.mark.reallogs
def test_flight_api():
    f = _open("ulog/sample.ulg")
    assert f.has("imu") and not f.has("baro") and not f.has("nothing")
    assert not f.has("imu", "pressure_pa")  # all NaN: no barometer in this log
    assert not f.has("imu", "no_such_column")
    assert f.column("imu", "t").shape == (f.samples("imu"),)
    with pytest.raises(KeyError, match="no topic"):
        f.column("truth", "roll")
    with pytest.raises(KeyError, match="no column"):
        f.column("imu", "roll")
    start, end = f.span()
    assert end - start == pytest.approx(f.duration_s)
    assert _warned(f, "4 logging dropouts")


@pytest.mark.reallogs
def test_ulog_quirks_are_reported():
    assert _warned(_open("ulog/sample_unordered.ulg"), "backward", "actuator_controls_0")
    assert _warned(_open("ulog/sample_appended_multiple.ulg"), "appended data")
    ev = _open("ulog/sample_px4_events.ulg")
    assert ev.time_base == "unix" and _warned(ev, "Unix time")
    assert ev.span()[0] > 1.7e9 and np.all(np.isnan(ev.column("imu", "t_boot_s")))
    assert ev.has("actuator_motors", "motor1") and not ev.has("actuator_motors", "motor5")
    mf = _open("ulog/motor_failure.ulg")
    assert sorted(set(mf.column("actuator_outputs", "port"))) == [0.0, 1.0, 2.0]
    assert _warned(mf, "instance 1", "raw ESC units")
    assert "1: esc_raw" in mf.vehicle["actuator_outputs_units"]
    assert mf.rate_hz("imu") == pytest.approx(8.6, abs=0.5)
    sitl = _open("ulog/14_19_29.ulg")
    assert sitl.rate_hz("imu") == pytest.approx(217, abs=3)
    assert sitl.has("truth", "roll", "vn", "alt_m") and _warned(sitl, "mbar")
    assert 8e4 < np.nanmedian(sitl.column("baro", "pressure_pa")) < 1.1e5


@pytest.mark.reallogs
def test_ulog_output_names_when_asked():
    f = _open("ulog/sample_log_small.ulg", "always")
    out = f.topics["actuator_outputs"]
    port0 = out["port"] == 0
    np.testing.assert_array_equal(out["m1"][port0], out["servo1"][port0])
    np.testing.assert_array_equal(out["s_theta4"][port0], out["servo8"][port0])
    assert np.all(np.isnan(out["m1"][~port0]))
    assert _warned(f, "named by the ALIV3's output mapping as asked")


@pytest.mark.reallogs
def test_ekf_selector_whipsaw_has_no_imu_but_opens(capsys):
    f = _open("ulog/ekf_selector_whipsaw.ulg")
    assert "imu" not in f.topics and f.has("local_position") and f.has("status")
    assert _warned(f, "no IMU")
    assert f.duration_s == pytest.approx(497, abs=2)
    assert main(["info", "--json", str(_log("ulog/ekf_selector_whipsaw.ulg"))]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["topics"]) == {"local_position", "status", "estimator_sources",
                                   "estimator_checks"}


@pytest.mark.reallogs
@pytest.mark.parametrize("name", ["corrupt_unregistered_msg_id.ulg",
                                  "corrupt_format_not_utf8.ulg",
                                  "corrupt_actuator_armed_wrong_size.ulg"])
def test_corrupt_ulogs_give_data_and_say_what_was_skipped(name):
    f = _open(f"ulog/{name}")
    assert f.has("imu", "gyro_x") and f.samples("imu") > 1000
    assert _warned(f, "corrupt")
    assert any("skipped" in w or "dropped" in w for w in f.warnings)


@pytest.mark.reallogs
def test_corrupt_ulog_details():
    zeros = _open("ulog/corrupt_actuator_armed_wrong_size.ulg")
    assert _warned(zeros, "zero bytes") and _warned(zeros, "actuator_armed 1")
    bits = _open("ulog/corrupt_unregistered_msg_id.ulg")
    assert _warned(bits, "32812") and _warned(bits, "sensor_combined")
    segments = _open("ulog/corrupt_format_not_utf8.ulg")
    assert _warned(segments, "3 separate time segments")
    assert segments.rate_hz("imu") == pytest.approx(200, abs=5)  # while logged


@pytest.mark.reallogs
def test_a_ulog_cut_short_gives_its_first_part_and_says_so(tmp_path):
    data = _log("ulog/quadrotor_local.ulg").read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[:len(data) // 2])
    f = open_log(cut)
    whole = _open("ulog/quadrotor_local.ulg")
    assert 0.3 < f.samples("imu") / whole.samples("imu") < 0.7
    assert _warned(f, "cut off")
    assert not any("cut off" in w for w in whole.warnings)
    tiny = tmp_path / "tiny.ulg"
    tiny.write_bytes(data[:3000])  # definitions only
    with pytest.raises(LogError, match="tiny.ulg"):
        open_log(tiny)


@pytest.mark.reallogs
def test_a_ulog_that_sends_pyulog_round_in_circles_ends(tmp_path):
    """pyulog 1.3 loops forever on this: a header of an unknown type at the end of the
    definitions whose size reaches past the end makes it seek back to the message before."""
    import struct
    data = _log("ulog/sample_log_small.ulg").read_bytes()
    pos, starts = 16, []
    for _ in range(40):
        starts.append(pos)
        pos += 3 + struct.unpack_from("<H", data, pos)[0]
    size = pos - starts[-1] + 11
    path = tmp_path / "loop.ulg"
    path.write_bytes(data[:pos] + struct.pack("<HB", size, 0) + b"\x01" * 10)
    raised: list[BaseException] = []

    def read() -> None:
        try:
            open_log(path)
        except BaseException as e:  # noqa: BLE001 - handed to the test's thread
            raised.append(e)

    reader = threading.Thread(target=read, daemon=True)  # a loop would hang, not fail
    reader.start()
    reader.join(120)
    assert not reader.is_alive(), "open_log never returned"
    assert len(raised) == 1 and isinstance(raised[0], LogError) and "loop.ulg" in str(raised[0])


@pytest.mark.reallogs
@pytest.mark.parametrize("rel", ["ulog/sample_log_small.ulg", "tlog/test.tlog",
                                 "ulog/motor_failure.ulg"])
def test_damaged_copies_open_or_fail_in_one_line(rel, tmp_path):
    data = _log(rel).read_bytes()
    rng = np.random.default_rng(3)
    for k in range(6):
        damaged = bytearray(data)
        if k % 3 == 0:
            damaged = damaged[:int(rng.integers(1, len(data)))]
        elif k % 3 == 1:
            for i in rng.integers(0, len(data), 100):
                damaged[int(i)] = int(rng.integers(0, 256))
        else:
            a = int(rng.integers(0, len(data)))
            damaged[a:a + 20000] = bytes(len(damaged[a:a + 20000]))
        path = tmp_path / f"damaged{k}{Path(rel).suffix}"
        path.write_bytes(bytes(damaged))
        try:
            flight = open_log(path)
        except LogError as exc:
            assert "\n" not in str(exc) and path.name in str(exc)
            assert "could not be read as" not in str(exc), exc  # a reader bug, not the file
        else:
            _check_tables(flight)


@pytest.mark.reallogs
def test_flight_tlog():
    f = _open("tlog/flight.tlog")
    assert f.format == "tlog" and f.time_base == "unix"
    assert f.duration_s / 60 == pytest.approx(23, abs=0.5)
    assert _warned(f, "1314 frames failed the CRC check")
    assert _warned(f, "last record is cut off")
    assert f.vehicle["autopilot"] == "ARDUPILOTMEGA" and f.vehicle["mavlink"] == "1"
    assert f.rate_hz("status") == pytest.approx(1, abs=0.1)  # HEARTBEAT
    for topic in ("imu", "baro", "attitude", "actuator_outputs", "local_position"):
        assert f.rate_hz(topic) == pytest.approx(2.7, abs=0.3), topic
    assert len(f.parameters) > 400 and any("PreArm" in text for _, _, text in f.messages)
    # ArduPilot, not an ALIV3: the named outputs stay NaN, the channels are there
    out = f.topics["actuator_outputs"]
    assert np.all(np.isnan(out["m1"])) and np.nanmax(out["servo1"]) > 1000
    assert np.all(f.column("imu", "raw_counts") == 1)  # RAW_IMU only: flagged, as live


@pytest.mark.reallogs
def test_test_tlog_is_cut_off_and_vtol_tlog_has_8_outputs():
    cut = _open("tlog/test.tlog")
    assert _warned(cut, "cut off") and cut.has("attitude")
    assert cut.duration_s == pytest.approx(6, abs=0.5)
    vtol = _open("tlog/vtol.tlog")
    assert vtol.duration_s == pytest.approx(208, abs=2)
    out = vtol.topics["actuator_outputs"]
    assert sum(np.nanstd(out[f"servo{i}"]) > 1 for i in range(1, 9)) == 8
    assert vtol.rate_hz("actuator_outputs") == pytest.approx(4, abs=0.5)
    assert vtol.vehicle["firmware"].startswith("v3.10.0")


@pytest.mark.reallogs
def test_tlog_agrees_with_the_live_ground_station():
    """The same bytes through GroundStation.ingest, as they arrived: the same topics."""
    path = _log("tlog/flight.tlog")
    flight = _open("tlog/flight.tlog", "always")  # named as the live station names them
    records = split_records(path.read_bytes())
    caps = {tp.name: 100_000 for tp in schema.TOPICS}
    station = GroundStation(StationConfig(
        link=None, ground_estimate=None, record_messages=False,
        telemetry=TelemetryConfig(capacity_by_topic=caps)), clock=lambda: 0)
    for ts, frame in zip(records.stamps_us, records.frames, strict=True):
        station.ingest(frame, ts * 1000)
    live = station.vehicles[1].telemetry.buffers
    assert set(flight.topics) == {name for name, buf in live.items() if buf.total}
    for name, tab in flight.topics.items():
        rows = live[name].all()
        order = np.argsort(rows["t"], kind="stable")
        for col in schema.TOPICS_BY_NAME[name].column_names:
            a, b = tab[col], rows[col][order]
            if a.dtype == object:
                assert list(a) == list(b), (name, col)
            else:
                np.testing.assert_array_equal(a, b, err_msg=f"{name}.{col}")


def test_a_mavlink2_tlog_with_signing_garbage_and_a_cut_end(tmp_path):
    mav = mavlink.MAVLink(None, 1, 1)
    mav.signing.secret_key = bytes(range(32))
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = 1
    t0_us = 1_700_000_000_000_000
    out = bytearray()
    for i in range(300):
        msgs = [mavlink.MAVLink_attitude_message(1000 + 10 * i, 0.1, -0.2, 0.3, 0, 0, 0)]
        if i % 50 == 0:
            msgs.append(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 129,
                px4_custom_mode(4, 3), 4, 3))
        if i == 10:
            mav.signing.sign_outgoing = False  # the rest unsigned
        for m in msgs:
            record = (t0_us + 10_000 * i).to_bytes(8, "big") + bytes(m.pack(mav))
            out += record
            mav.seq = (mav.seq + 1) % 256
        if i == 100:
            out += b"radio noise \xfe\x00 between records"
    out += record[:-5]  # a last record cut short
    path = tmp_path / "v2.bin"  # the extension says nothing
    path.write_bytes(bytes(out))
    f = open_log(path)
    assert f.format == "tlog" and f.vehicle["mavlink"] == "2"
    assert f.samples("attitude") == 300 and f.samples("status") == 6
    assert set(f.column("status", "mode")) == {"AUTO.LOITER"}
    assert f.rate_hz("attitude") == pytest.approx(100, abs=1)
    assert _warned(f, "bytes that make no tlog record") and _warned(f, "cut off")


# --- our MCAP layout ------------------------------------------------------------------------
def _same_flight(a: Flight, b: Flight) -> None:
    assert set(a.topics) == set(b.topics)
    for name, tab in a.topics.items():
        assert a.samples(name) == b.samples(name), name
        for col, values in tab.items():
            other = b.topics[name][col]
            if values.dtype == object:
                assert list(values) == list(other), (name, col)
            else:
                np.testing.assert_array_equal(values, other, err_msg=f"{name}.{col}")


@pytest.mark.reallogs
@pytest.mark.parametrize("rel", ["ulog/quadrotor_local.ulg", "tlog/test.tlog"])
def test_convert_round_trip(rel, tmp_path, capsys):
    src = _log(rel)
    out = tmp_path / "out.mcap"
    assert main(["convert", str(src), "-o", str(out)]) == 0
    back = open_log(out)
    original = _open(rel)
    _same_flight(original, back)
    assert back.format == "mcap" and back.time_base == original.time_base
    assert back.duration_s == pytest.approx(original.duration_s)
    assert back.parameters == original.parameters and back.vehicle["converted_from"] == src.name
    assert len(back.messages) == len(original.messages)
    capsys.readouterr()
    assert main(["info", "--json", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert {k: v["samples"] for k, v in info["topics"].items()} == {
        k: original.samples(k) for k in original.topics}
    from mcap.reader import make_reader
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    topics = {ch.topic for ch in summary.channels.values()}
    assert {"/tf", "/pose", "/flight/attitude"} <= topics
    assert ("/mavlink/raw" in topics) == (original.format == "tlog")


@pytest.mark.reallogs
def test_convert_refuses_the_input_and_unwritable_outputs(tmp_path, capsys):
    src = tmp_path / "copy.ulg"
    src.write_bytes(_log("ulog/sample_log_small.ulg").read_bytes())
    for out in (src, tmp_path / "no" / "such" / "dir.mcap", tmp_path):
        assert main(["convert", str(src), "-o", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err
    assert src.read_bytes() == _log("ulog/sample_log_small.ulg").read_bytes()
    if Path("/proc/self").is_dir():  # a place nobody, root included, can create files in
        assert main(["convert", str(src), "-o", "/proc/aliv-replay-test.mcap"]) == 2
        assert "cannot write" in capsys.readouterr().err
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert main(["convert", str(src), "-o", str(locked / "x.mcap")]) == 2
        assert "permission" in capsys.readouterr().err


def _recording(folder: Path) -> Path:
    """A small live recording: the station's raw bytes, as Recorder writes them."""
    mav = mavlink.MAVLink(None, 1, 1)
    rec = Recorder(folder, fsync_interval_s=None)
    t0 = 1_700_000_000_000_000_000
    for i in range(400):
        t_ns = t0 + i * 10_000_000
        msgs = [mavlink.MAVLink_highres_imu_message(
            1_000_000 + i * 10_000, 0.1, 0.0, -9.81, 0.01, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.0,
            0.0, 0.0, 20.0, 0x1FFF if i % 5 == 0 else 0x3F, 0)]
        if i % 2 == 0:
            msgs.append(mavlink.MAVLink_attitude_message(1000 + i * 10, 0.1, 0.2, 0.3,
                                                         0.0, 0.0, 0.0))
        if i % 100 == 0:
            msgs.append(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 129,
                px4_custom_mode(3), 4, 3))
        data = b""
        for m in msgs:
            data += bytes(m.pack(mav))
            mav.seq = (mav.seq + 1) % 256
        rec.raw(t_ns, data, link="udpin:0.0.0.0:14550")
    rec.close()
    return rec.path


def test_our_recording_is_redecoded_from_the_raw_channel(tmp_path):
    flight = open_log(_recording(tmp_path))
    assert flight.format == "mcap" and flight.time_base == "unix"
    assert flight.samples("imu") == 400 and flight.samples("attitude") == 200
    assert flight.samples("mag") == 80  # HIGHRES_IMU rows with the mag bits set
    assert flight.samples("status") == 4 and set(flight.column("status", "mode")) == {"POSCTL"}
    assert flight.column("attitude", "pitch")[0] == pytest.approx(0.2)
    assert flight.duration_s == pytest.approx(3.99, abs=0.02)


def test_a_cut_off_recording_gives_what_was_written(tmp_path):
    path = _recording(tmp_path / "whole")
    whole = open_log(path)
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[:int(len(data) * 0.7)])
    part = open_log(cut)
    assert 0 < part.samples("imu") <= whole.samples("imu")
    assert any("no footer" in w or "cut off" in w for w in part.warnings)


def test_foreign_json_mcap_with_flight_topics(tmp_path):
    from mcap.writer import Writer
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", encoding="jsonschema", data=b"{}")
        imu = w.register_channel("/drone/imu", message_encoding="json", schema_id=sid)
        att = w.register_channel("/drone/mavlink/ATTITUDE", message_encoding="json",
                                 schema_id=sid)
        other = w.register_channel("/drone/camera", message_encoding="json", schema_id=sid)
        for i in range(50):
            t = 1_700_000_000_000_000_000 + i * 20_000_000
            w.add_message(imu, log_time=t, publish_time=t, data=json.dumps(
                {"accel_z": -9.8, "gyro_x": 0.01 * i}).encode())
            w.add_message(att, log_time=t, publish_time=t, data=json.dumps(
                {"time_boot_ms": 1000 + 20 * i, "roll": 0.1, "pitch": -0.2, "yaw": 1.0,
                 "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": 0.0, "_sysid": 7}).encode())
            w.add_message(other, log_time=t, publish_time=t, data=b'{"frame": 1}')
        w.finish()
    f = open_log(path)
    assert f.samples("imu") == 50 and f.samples("attitude") == 50
    assert f.column("imu", "accel_z")[0] == -9.8
    assert f.column("attitude", "pitch")[3] == pytest.approx(-0.2)
    assert set(f.column("attitude", "sysid")) == {7.0}
    assert _warned(f, "/drone/camera")


# --- aliv info and bad input ------------------------------------------------------------------
@pytest.mark.reallogs
def test_info_json_keys(capsys):
    assert main(["info", "--json", str(_log("ulog/quadrotor_local.ulg"))]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {"format", "duration_s", "topics", "warnings", "vehicle", "parameters",
            "start", "end", "time_base"} <= set(data)
    assert data["format"] == "ulog" and data["duration_s"] == pytest.approx(92.5, abs=0.5)
    assert set(data["topics"]["imu"]) >= {"samples", "rate_hz"}
    assert data["topics"]["imu"]["rate_hz"] == pytest.approx(219, abs=3)
    assert main(["info", str(_log("tlog/flight.tlog"))]) == 0
    text = capsys.readouterr().out
    assert "MAVLink tlog" in text and "1314 frames failed the CRC check" in text


def test_bad_inputs_are_one_line_and_exit_2(tmp_path, capsys):
    empty = tmp_path / "empty.ulg"
    empty.write_bytes(b"")
    noise = tmp_path / "x.ulg"
    noise.write_bytes(np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8)
                      .tobytes())
    fake_ulog = tmp_path / "short.ulg"
    fake_ulog.write_bytes(b"ULog\x01\x12\x35\x01" + b"\x00" * 3)
    fake_mcap = tmp_path / "short.mcap"
    fake_mcap.write_bytes(b"\x89MCAP0\r\n" + b"\x01" * 20)
    cases = {tmp_path / "missing.tlog": "no such file", empty: "empty", noise: "not a ULog",
             tmp_path: "directory", fake_ulog: "ULog", fake_mcap: "MCAP"}
    for path, words in cases.items():
        assert main(["info", str(path)]) == 2, path
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err and str(path.name) in err, err
        assert "Traceback" not in err


def test_random_bytes_through_the_console_script(tmp_path):
    """As the pre-existing check does it: a subprocess, 4 KiB of urandom named x.ulg."""
    path = tmp_path / "x.ulg"
    path.write_bytes(os.urandom(4096))
    aliv = ROOT / ".venv" / "bin" / "aliv"
    cmd = [str(aliv)] if aliv.exists() else [sys.executable, "-m", "aliv.main"]
    done = subprocess.run([*cmd, "info", str(path)], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr


def test_schema_additions_leave_the_live_columns_alone():
    lp = schema.TOPICS_BY_NAME["local_position"]
    assert lp.column_names == ("t", "t_boot_s", "sysid", "x", "y", "z", "vx", "vy", "vz")
    assert "v_xy_valid" in lp.all_column_names
    for name in ("mag", "gps", "actuator_motors", "actuator_servos"):
        assert name in schema.TOPICS_BY_NAME
    assert "(logs)" in schema.describe()


@pytest.mark.reallogs
def test_an_old_sitl_truth_altitude_that_runs_against_its_own_velocity_is_turned_over():
    """PX4 1.7's simulator logged its ground-truth z with the wrong sign: on 14_19_29.ulg the
    truth's altitude falls by 2.48 m while its own vel_d (and the vehicle's estimate) says
    it climbs. The reader turns it over and says so; the newer SITL logs keep theirs."""
    old = open_log(flight_path("ulog/14_19_29.ulg"))
    truth, est = old.topics["truth"], old.topics["local_position"]
    top = int(np.nanargmax(truth["alt_m"]))
    assert truth["alt_m"][top] == pytest.approx(2.48, abs=0.02)  # up, as -z of the estimate
    assert np.nanmin(est["z"]) == pytest.approx(-2.49, abs=0.05)
    assert any("its sign is flipped" in w for w in old.warnings)
    newer = open_log(flight_path("ulog/6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg"))
    assert not any("its sign is flipped" in w for w in newer.warnings)
