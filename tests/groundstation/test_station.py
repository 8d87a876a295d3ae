"""The live ground station against scripted fake vehicles on real UDP sockets (and, where
time matters, bytes fed through the same ingest path with an injectable clock).

The ``aliv monitor`` tests run the monitor against the wall clock (``realtime``); they wait
for what the monitor does (its heartbeat back, the messages in its recording), never for a
fixed time.
"""

from __future__ import annotations

import _thread
import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from aliv.main import main
from flightdata import schema
from flightdata.mavlink.dialect import mavlink, px4_custom_mode
from flightdata.mavlink.param_values import encode_value
from flightdata.recording.reader import redecode_raw, scan_recording
from flightdata.telemetry import RingBuffer, TelemetryConfig
from groundstation.ground_estimate import GroundEstimateConfig
from groundstation.link.connection import RATE_PROFILES, LinkConfig
from groundstation.link.protocol import free_udp_port, open_connection
from groundstation.station import GroundStation, StationConfig
from tests.helpers import (
    ROOT,
    FakeClock,
    FakeRecorder,
    encoder,
    frame,
    heartbeat,
    offline_station,
    wait_for,
)

pytestmark = pytest.mark.usefixtures("no_threads_left")
G = 9.81


@pytest.fixture
def live():
    """A station on udpin and a fake vehicle (pymavlink udpout) sending to it."""
    port = free_udp_port()
    rec = FakeRecorder()
    made = []

    def make(link_rates: dict[str, float] | None = None, **config):
        station = GroundStation(StationConfig(
            link=LinkConfig(f"udpin:127.0.0.1:{port}", rates_hz=link_rates or {}), **config),
            recorder=rec)
        vehicle = open_connection(f"udpout:127.0.0.1:{port}", 1, 1)
        made.append((station, vehicle))
        return station, vehicle, rec, port

    yield make
    for station, vehicle in made:
        station.close()
        vehicle.close()


def pump(station: GroundStation, until, what: str = "the station to take the messages",
         timeout: float = 30.0) -> None:
    """Poll the station until ``until()`` (a generous timeout: only a hang ends it)."""
    wait_for(what, until, timeout, step=lambda: station.poll(0.01))


# --- decoding, units, mapping -----------------------------------------------------------
def test_decoding_units_and_output_mapping(live):
    mapping = ("m2", "m1", "m3", "m4", "s_theta4", "s_phi4", "s_theta2", "s_phi2")
    station, v, rec, _ = live(telemetry=TelemetryConfig(output_mapping=mapping),
                              record_messages=True)
    m = v.mav
    sent_at = time.time()
    m.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                     mavlink.MAV_MODE_FLAG_SAFETY_ARMED, px4_custom_mode(4, 2), 4)
    m.attitude_send(12_000, 0.1, -0.2, 3.0, 0.01, 0.02, -0.03)
    m.highres_imu_send(12_004_000, 0.5, -0.25, -9.75, 0.1, 0.2, 0.3, 0.21, -0.02, 0.43,
                       1013.25, 0.0, 0.0, 31.5, 0x1FFF, 0)
    m.scaled_imu_send(12_008, 1000, -500, -1000, 100, 200, -300, 210, -20, 430, 2150)
    m.scaled_pressure_send(12_010, 1013.25, 0.5, 2150, 0)
    m.servo_output_raw_send(12_012_000, 0, *range(1101, 1117))
    m.local_position_ned_send(12_014, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3)
    m.gps_raw_int_send(1_766_000_000_000_000, 3, 387_369_000, -91_395_000, 100_500, 80, 120,
                       500, 9_000, 12, 0, 700, 1_100, 250)
    m.attitude_target_send(12_016, 0, [math.cos(0.05), math.sin(0.05), 0.0, 0.0],
                           0.1, 0.2, 0.3, 0.6)
    m.sys_status_send(0, 0, 0, 255, 12_600, 1_250, 77, 10, 0, 0, 0, 0, 0)
    m.attitude_quaternion_send(12_018, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    pump(station, lambda: station.buffer(1, "attitude_quaternion") is not None)
    taken_at = time.time()

    assert station.latest(1, "status")["mode"] == "AUTO.TAKEOFF"
    assert station.latest(1, "status")["armed"] == 1.0
    att = station.latest(1, "attitude")
    assert att["roll"] == pytest.approx(0.1) and att["yaw"] == pytest.approx(3.0)
    assert att["t_boot_s"] == pytest.approx(12.0) and att["from_quaternion"] == 0.0
    # boot time mapped onto the ground clock: between sending and the station taking it
    assert sent_at - 1e-3 <= att["t"] <= taken_at + 1e-3
    # ATTITUDE is there: ATTITUDE_QUATERNION does not add attitude rows
    assert station.buffer(1, "attitude").total == 1
    imu = station.buffer(1, "imu").all()
    assert imu["msg_id"].tolist() == [105, 26]
    assert imu["accel_z"][0] == pytest.approx(-9.75) and imu["pressure_pa"][0] == 101325.0
    assert imu["accel_x"][1] == pytest.approx(9.80665) and imu["gyro_z"][1] == pytest.approx(-0.3)
    assert imu["mag_z"][1] == pytest.approx(0.43) and imu["temperature_c"][1] == 21.5
    baro = station.latest(1, "baro")
    assert baro["pressure_pa"] == pytest.approx(101325.0) and baro["temperature_c"] == 21.5
    out = station.latest(1, "actuator_outputs")
    assert out["servo1"] == 1101 and out["servo16"] == 1116
    assert out["m2"] == 1101 and out["m1"] == 1102 and out["s_theta4"] == 1105
    assert out["s_phi2"] == 1108
    pos = station.latest(1, "local_position")
    assert (pos["x"], pos["z"], pos["vz"]) == pytest.approx((1.0, -3.0, -0.3))
    gps = station.latest(1, "gps")  # 5 m/s on a course of 90 deg: east
    assert (gps["lat_deg"], gps["lon_deg"], gps["alt_m"]) == pytest.approx(
        (38.7369, -9.1395, 100.5))
    assert (gps["vn"], gps["ve"]) == pytest.approx((0.0, 5.0), abs=1e-9)
    assert math.isnan(gps["vd"]) and gps["vel_valid"] == 0.0  # no NED velocity to aid with
    assert (gps["eph_m"], gps["epv_m"], gps["speed_accuracy_m_s"]) == pytest.approx(
        (0.7, 1.1, 0.25))
    assert gps["fix_type"] == 3 and gps["satellites"] == 12
    assert gps["time_utc_s"] == pytest.approx(1_766_000_000.0)
    sp = station.latest(1, "attitude_setpoint")
    assert sp["roll"] == pytest.approx(0.1, abs=1e-6) and sp["thrust"] == pytest.approx(0.6)
    ss = station.latest(1, "sys_status")
    assert ss["battery_voltage_v"] == pytest.approx(12.6)
    assert ss["battery_current_a"] == pytest.approx(12.5)
    assert ss["load_pct"] == pytest.approx(25.5)
    # the station asked for no telemetry rates (the vehicle keeps its own), fetched the
    # parameters as the GCS (255/190), and recorded everything
    assert "streams_requested" not in [e for e, _ in rec.events]
    sent = sent_by_station(v, until="PARAM_REQUEST_LIST")
    assert (sent[-1].get_srcSystem(), sent[-1].get_srcComponent()) == (255, 190)
    assert not [m for m in sent if m.get_type() in ("COMMAND_LONG", "REQUEST_DATA_STREAM")]
    assert {t for t, *_ in rec.messages} >= {"HEARTBEAT", "ATTITUDE", "HIGHRES_IMU"}


def sent_by_station(vehicle, until: str) -> list:
    """What the station sent the fake vehicle, up to and with the first ``until``."""
    sent: list = []

    def arrived() -> bool:
        m = vehicle.recv_match(blocking=True, timeout=0.1)
        if m is not None:
            sent.append(m)
        return bool(sent) and sent[-1].get_type() == until

    wait_for(f"{until} from the station", arrived, 30.0, step=lambda: None)
    return sent


def test_the_station_asks_for_rates_only_when_told(live):
    station, v, rec, _ = live(link_rates=RATE_PROFILES["radio"])
    v.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 4)
    pump(station, lambda: "streams_requested" in [e for e, _ in rec.events])
    asked = {}

    def all_asked() -> bool:
        station.poll(0.01)
        m = v.recv_match(type="COMMAND_LONG", blocking=True, timeout=0.1)
        if m is not None and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            asked[round(m.param1)] = 1e6 / m.param2
        return len(asked) == len(RATE_PROFILES["radio"])

    wait_for("the radio profile's requests", all_asked, 30.0, step=lambda: None)
    assert asked[mavlink.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(10.0)
    assert mavlink.MAVLINK_MSG_ID_HIGHRES_IMU not in asked  # no raw IMU over a radio


def test_parameters_are_fetched_missing_ones_by_index_and_reported(live):
    station, v, rec, _ = live()
    m = v.mav
    m.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 4)
    sent_by_station_polling(station, v, "PARAM_REQUEST_LIST")
    # the vehicle answers the list but two of its five values are lost on the way
    params = [("MC_ROLL_P", 6.5, 9), ("SYS_AUTOSTART", 4001, 6), ("A", 1.0, 9),
              ("B", 2.0, 9), ("C", 3.0, 9)]
    for i, (name, value, kind) in enumerate(params):
        if i in (1, 3):
            continue
        raw = encode_value(value, kind, bytewise=True)
        m.param_value_send(name.encode(), raw, kind, len(params), i)
    asked = sent_by_station_polling(station, v, "PARAM_REQUEST_READ", count=2)
    assert sorted(a.param_index for a in asked) == [1, 3]
    for i in (1, 3):
        name, value, kind = params[i]
        m.param_value_send(name.encode(), encode_value(value, kind, True), kind, len(params), i)
    pump(station, lambda: "parameters_fetched" in [e for e, _ in rec.events])
    got = station.status()["vehicles"][1]["parameters"]
    assert got == {"received": 5, "count": 5, "complete": True, "gave_up": False}
    table = station.vehicles[1].params.table
    assert table.by_name["SYS_AUTOSTART"].value == 4001  # PX4's byte-wise integer, decoded


def sent_by_station_polling(station, vehicle, kind: str, count: int = 1) -> list:
    got: list = []

    def arrived() -> bool:
        station.poll(0.01)
        m = vehicle.recv_match(type=kind, blocking=True, timeout=0.05)
        if m is not None:
            got.append(m)
        return len(got) >= count

    wait_for(f"{count} {kind} from the station", arrived, 30.0, step=lambda: None)
    return got


def test_ground_stations_and_radios_are_not_vehicles():
    clock = FakeClock()
    station, _ = offline_station(clock)
    for sysid, compid, msg in (
            (255, 190, mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS,
                                                         mavlink.MAV_AUTOPILOT_INVALID,
                                                         0, 0, 0, 3)),
            (51, 68, mavlink.MAVLink_radio_status_message(200, 190, 100, 40, 35, 0, 0)),
            (1, 1, mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR,
                                                     mavlink.MAV_AUTOPILOT_PX4, 128, 0, 4, 3)),
            (1, 100, mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_CAMERA,
                                                       mavlink.MAV_AUTOPILOT_INVALID,
                                                       0, 0, 0, 3))):
        station.ingest(frame(encoder(sysid, compid), msg), clock())
    assert station.vehicle_ids() == [1]
    assert list(station.status()["vehicles"]) == [1]
    summary = station.summary()
    assert list(summary["vehicles"]) == ["1"]
    assert summary["other_systems"]["255"]["kind"] == "gcs"
    assert summary["other_systems"]["51"]["kind"] == "radio"


def test_the_status_gives_battery_gps_and_altitude_and_headless_prints_what_is_said():
    """What a pilot looks at (SYS_STATUS, GPS_RAW_INT, LOCAL_POSITION_NED) in the station's
    status, the monitor's status line and the browser's panel; and headless, each STATUSTEXT
    on stderr as it comes, with its time."""
    import io

    from aliv.commands.monitor import LineView, same_place, status_lines
    from web.pilot import altitude_text, pilot_figures

    clock = FakeClock()
    station, _ = offline_station(clock, ground_estimate=None)
    mav = encoder()
    station.ingest(frame(mav, heartbeat(armed=True)), clock())
    v = station.status()["vehicles"][1]
    assert (v["battery"], v["gps"], v["altitude"]) == (None, None, None)
    assert pilot_figures(v) == ("battery -", "GPS -", "alt -")
    assert altitude_text({"m": -0.04, "source": "local_position"}) == "alt 0.0 m"  # not -0.0
    for msg in (
            mavlink.MAVLink_sys_status_message(0, 0, 0, 250, 15_830, 1_240, 87, 0, 0, 0, 0, 0,
                                               0),
            mavlink.MAVLink_gps_raw_int_message(
                0, 3, 473_977_420, 85_455_940, 488_000, 80, 120, 150, 9000, 12,
                h_acc=900, v_acc=1400),
            mavlink.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -2.5, 0.0, 0.0, 0.0)):
        station.ingest(frame(mav, msg), clock())
    v = station.status()["vehicles"][1]
    assert v["battery"] == {"voltage_v": pytest.approx(15.83), "current_a": pytest.approx(12.4),
                            "remaining_pct": 87.0}
    assert v["gps"] == {"fix_type": 3.0, "satellites": 12.0, "eph_m": pytest.approx(0.9)}
    assert v["altitude"] == {"m": 2.5, "source": "local_position"}
    figures = "battery 15.8 V 87%, GPS 3D fix 12 sat eph 0.9 m, alt 2.5 m"
    assert f"sys 1 ARMED POSCTL | {figures} | " in status_lines(station.status())[0]
    json.dumps(station.status())  # still JSON (no NaN)

    status, stderr = io.StringIO(), io.StringIO()
    view = LineView(status, stamped=stderr)
    station.ingest(frame(mav, mavlink.MAVLink_statustext_message(
        mavlink.MAV_SEVERITY_WARNING, b"Low battery")), clock())
    view.update(station)
    said = time.strftime("%H:%M:%S", time.localtime(clock() * 1e-9))
    assert stderr.getvalue() == f"[{said}] WARNING Low battery\n"
    assert "sys 1 WARNING: Low battery\n" in status.getvalue()  # kept where it was
    view.update(station)
    assert stderr.getvalue().count("Low battery") == 1  # once
    # --json: the status is on stderr too: there the stamped line alone
    both = io.StringIO()
    view = LineView(both, stamped=both)
    view.update(station)
    station.ingest(frame(mav, mavlink.MAVLink_statustext_message(
        mavlink.MAV_SEVERITY_CRITICAL, b"Failsafe activated")), clock())
    view.update(station)
    assert both.getvalue().count("Failsafe activated") == 1
    assert f"[{said}] CRITICAL Failsafe activated\n" in both.getvalue()
    with open(os.devnull, "w") as a, open(os.devnull, "w") as b:
        assert same_place(a, b) and not same_place(a, io.StringIO())
    station.close()


def test_attitude_from_quaternion_when_no_attitude_message():
    clock = FakeClock()
    station, _ = offline_station(clock)
    mav = encoder()
    q = (math.cos(0.15), 0.0, math.sin(0.15), 0.0)  # pitch 0.3 rad
    station.ingest(frame(mav, mavlink.MAVLink_attitude_quaternion_message(
        5000, *q, 0.0, 0.0, 0.0, [0, 0, 0, 0])), clock())
    att = station.latest(1, "attitude")
    assert att["pitch"] == pytest.approx(0.3, abs=1e-6) and att["from_quaternion"] == 1.0


def test_schema_is_consistent():
    for tp in schema.TOPICS:
        assert tp.column_names[:3] == ("t", "t_boot_s", "sysid")
    names = schema.TOPICS_BY_NAME
    for required in ("attitude", "attitude_quaternion", "imu", "baro", "actuator_outputs",
                     "actuator_output_status", "local_position", "attitude_setpoint",
                     "position_setpoint", "status", "sys_status", "hil_actuator_controls",
                     "truth", "ground_estimate_seed", "ground_estimate_full", "link"):
        assert required in names
    assert "imu: inertial sensors" in schema.describe()


# --- ring buffers -----------------------------------------------------------------------
def test_ring_buffer_bounds_latest_and_window():
    buf = RingBuffer(schema.topic("baro"), capacity=100)
    assert buf.latest() is None and len(buf.window(1.0)["t"]) == 0
    for i in range(250):
        buf.append((1000.0 + 0.01 * i, 0.01 * i, 1, 1e5 + i, 0.0, 20.0))
    assert len(buf) == 100 and buf.total == 250
    everything = buf.all()
    assert everything["pressure_pa"][0] == 1e5 + 150 and everything["pressure_pa"][-1] == 1e5 + 249
    assert np.all(np.diff(everything["t"]) > 0)
    w = buf.window(0.5)
    assert len(w["t"]) == 51 and w["t"][-1] == pytest.approx(1002.49)
    assert buf.latest()["pressure_pa"] == 1e5 + 249
    assert buf.last(3)["pressure_pa"].tolist() == [1e5 + 247, 1e5 + 248, 1e5 + 249]
    status = RingBuffer(schema.topic("status"), capacity=4)
    for i in range(6):
        status.append((float(i), math.nan, 1, 1, 0, 0, f"MODE{i}", 0, 12, 2, 1))
    assert status.all()["mode"].tolist() == ["MODE2", "MODE3", "MODE4", "MODE5"]


def test_a_block_of_rows_is_what_its_rows_one_by_one_are():
    """The ground estimate's batches go in as blocks: the same buffer, wrap-around, a block
    longer than the buffer and the blanking of absurd values included."""
    from flightdata.telemetry import VehicleTelemetry

    rows = np.array([(1000.0 + 0.004 * i, 0.004 * i, 1, 0.01 * i, -0.02, 3.0, 0.1, -2.0)
                     for i in range(300)])
    rows[17, 3] = math.nan
    rows[40, 5] = 1e9  # beyond the limit of a yaw angle
    one_by_one, blocks = VehicleTelemetry(1), VehicleTelemetry(1)
    topic = "ground_estimate_full"
    for row in rows:
        one_by_one.append(topic, tuple(row))
    for start, stop in ((0, 7), (7, 90), (90, 91), (91, 300)):
        blocks.append_block(topic, rows[start:stop])
    small = RingBuffer(schema.topic(topic), capacity=64)
    small.append_block(rows[:50])
    small.append_block(rows[50:])  # longer than the buffer: its newest rows
    for name, column in blocks.buffers[topic].all().items():
        np.testing.assert_array_equal(column, one_by_one.buffers[topic].all()[name])
    assert blocks.invalid_values == one_by_one.invalid_values == {topic: 2}
    assert small.total == 300 and small.all()["t"].tolist() == rows[-64:, 0].tolist()
    with pytest.raises(ValueError, match="text columns"):
        RingBuffer(schema.topic("status"), capacity=4).append_block(np.zeros((1, 11)))


# --- rates, loss, silence ---------------------------------------------------------------
def test_rates_from_a_timed_stream_and_loss_from_sequence_numbers(live):
    clock = FakeClock()
    station, _ = offline_station(clock)
    mav = encoder()
    for i in range(500):  # 2 s: IMU at 250 Hz, ATTITUDE at 50 Hz
        data = frame(mav, mavlink.MAVLink_highres_imu_message(
            round((10 + i * 0.004) * 1e6), 0, 0, -G, 0, 0, 0, 0.2, 0, 0.4, 1013.0, 0, 0, 20,
            0x1FFF, 0))
        if i % 5 == 0:
            data += frame(mav, mavlink.MAVLink_attitude_message(10_000 + i * 4, 0, 0, 0, 0, 0, 0))
        station.ingest(data, clock())
        clock.advance(0.004)
    rates = station.summary()["vehicles"]["1"]["rates_hz"]
    assert rates["HIGHRES_IMU"] == pytest.approx(250, rel=0.01)
    assert rates["ATTITUDE"] == pytest.approx(50, rel=0.01)
    assert station.summary()["vehicles"]["1"]["loss_pct"] == 0.0

    # the same over a real socket, every 10th sequence number never sent
    station, v, _, _ = live()
    sent = 0
    for seq in range(600):
        if seq % 10 == 9:
            v.mav.seq = (v.mav.seq + 1) % 256  # dropped on the "radio"
            continue
        v.mav.attitude_send(seq, 0, 0, 0, 0, 0, 0)
        sent += 1
        if sent % 50 == 0:  # read as we go: a socket buffer holds only so many datagrams
            station.poll(0.0)
    pump(station, lambda: sum(h.received for h in station.health.components.values()) >= sent)
    summary = station.summary()["vehicles"]["1"]
    assert summary["messages"]["ATTITUDE"] == sent
    assert summary["loss_pct"] == pytest.approx(10.0, abs=0.2)  # 59 of 599 (last gap unseen)
    assert summary["bytes_per_s"] > 0


def test_link_lost_after_silence_and_regained():
    clock = FakeClock()
    station, rec = offline_station(clock)
    mav = encoder()
    station.ingest(frame(mav, heartbeat()), clock())
    clock.advance(2.9)
    station.periodic(clock() * 1e-9)
    assert not station.status()["vehicles"][1]["link_lost"]
    clock.advance(0.2)  # 3.1 s of silence
    station.periodic(clock() * 1e-9)
    assert station.status()["vehicles"][1]["link_lost"]
    clock.advance(5.0)
    station.ingest(frame(mav, heartbeat()), clock())
    assert not station.status()["vehicles"][1]["link_lost"]
    kinds = [k for k, _ in rec.events]
    assert kinds.count("link_lost") == 1 and kinds.count("link_regained") == 1
    assert station.summary()["vehicles"]["1"]["link_lost_events"] == 1
    assert [e.kind for e in station.events_since(1)] == ["link_lost", "link_regained"]
    # the outage's sequence gap is not counted as loss
    assert station.summary()["vehicles"]["1"]["loss_pct"] == 0.0


# --- time sync and reboots --------------------------------------------------------------
def test_boot_time_offset_rejects_jitter_and_survives_a_reboot():
    clock = FakeClock()
    station, rec = offline_station(clock)
    mav = encoder()
    rng = np.random.default_rng(1)
    t_boot0 = clock() * 1e-9 - 100.0  # the ground time at the vehicle's boot
    errors = []
    for i in range(400):
        boot = 100.0 + 0.02 * i
        latency = 0.001 + rng.exponential(0.01)  # link jitter, always positive
        clock.ns = int((t_boot0 + boot + latency) * 1e9)
        station.ingest(frame(mav, mavlink.MAVLink_attitude_message(
            round(boot * 1000), 0, 0, 0, 0, 0, 0)), clock())
        errors.append(station.latest(1, "attitude")["t"] - (t_boot0 + boot))
    errors = np.array(errors[50:])
    assert np.all(np.abs(errors) < 0.004)  # vs raw reception: up to ~50 ms late
    assert station.vehicles[1].reboots == 0

    # reboot: the boot clock restarts near zero, 3 s later on the ground
    t_boot1 = clock() * 1e-9 + 3.0
    for i in range(50):
        boot = 0.5 + 0.02 * i
        clock.ns = int((t_boot1 + boot + 0.002) * 1e9)
        station.ingest(frame(mav, mavlink.MAVLink_attitude_message(
            round(boot * 1000), 0, 0, 0, 0, 0, 0)), clock())
    assert station.vehicles[1].reboots == 1
    assert [k for k, _ in rec.events].count("vehicle_rebooted") == 1
    last = station.latest(1, "attitude")
    assert last["t"] == pytest.approx(t_boot1 + last["t_boot_s"], abs=0.004)
    assert station.summary()["vehicles"]["1"]["reboots"] == 1


@pytest.mark.parametrize("back_to_s, reboot", [
    (299.9, False),  # PX4's ATTITUDE now and then, over a radio: a tenth of a second back
    (295.0, False),  # a stamp five seconds old (a message that lagged): not near zero
    (140.0, False),  # far back, but not to a boot time near zero
    (4.0, True),  # a boot clock that started again
])
def test_a_reboot_is_a_boot_clock_back_near_zero(back_to_s, reboot):
    clock = FakeClock()
    station, _ = offline_station(clock)
    mav = encoder()
    t_boot0 = clock() * 1e-9 - 300.0
    for boot in (299.0, 299.5, 300.0, back_to_s, 300.1):
        clock.ns = int((t_boot0 + max(boot, 300.0) + 0.01) * 1e9)
        station.ingest(frame(mav, mavlink.MAVLink_attitude_message(
            round(boot * 1000), 0, 0, 0, 0, 0, 0)), clock())
        if boot == back_to_s:
            break
    assert station.vehicles[1].reboots == int(reboot)


def test_servo_output_raw_32_bit_time_unwraps():
    clock = FakeClock()
    station, _ = offline_station(clock)
    mav = encoder()
    boot = 4400.0  # beyond 2**32 us (4295 s)
    station.ingest(frame(mav, mavlink.MAVLink_attitude_message(
        int(boot * 1000), 0, 0, 0, 0, 0, 0)), clock())
    station.ingest(frame(mav, mavlink.MAVLink_servo_output_raw_message(
        int(boot * 1e6) & 0xFFFFFFFF, 0, *([1500] * 16))), clock())
    assert station.latest(1, "actuator_outputs")["t_boot_s"] == pytest.approx(boot, abs=1e-3)
    assert station.vehicles[1].reboots == 0


# --- more than one vehicle; bad input -----------------------------------------------------
def test_second_vehicle_is_kept_apart():
    clock = FakeClock()
    station, rec = offline_station(clock)
    one, two = encoder(1), encoder(2)
    station.ingest(frame(one, heartbeat()) + frame(one, mavlink.MAVLink_attitude_message(
        1000, 0.1, 0, 0, 0, 0, 0)), clock())
    station.ingest(frame(two, heartbeat(armed=True)) + frame(two, mavlink.MAVLink_attitude_message(
        1000, -0.2, 0, 0, 0, 0, 0)), clock())
    assert sorted(station.vehicles) == [1, 2]
    assert [d["sysid"] for k, d in rec.events if k == "new_vehicle"] == [1, 2]
    assert station.latest(1, "attitude")["roll"] == pytest.approx(0.1)
    assert station.latest(2, "attitude")["roll"] == pytest.approx(-0.2)
    assert station.status()["vehicles"][2]["armed"] and not station.status()["vehicles"][1]["armed"]
    assert set(station.summary()["vehicles"]) == {"1", "2"}


def test_garbage_crc_unknown_id_short_frames_counted_and_recorded(live):
    station, v, rec, port = live()
    mav = encoder()
    good = frame(mav, mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0, 0, 0))
    bad_crc = bytearray(frame(mav, mavlink.MAVLink_attitude_message(1004, 0, 0, 0, 0, 0, 0)))
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(frame(mav, mavlink.MAVLink_attitude_message(1008, 0, 0, 0, 0, 0, 0)))
    unknown[7:10] = (9999).to_bytes(3, "little")  # an id the dialect does not have
    short = frame(mav, mavlink.MAVLink_attitude_message(1012, 0, 0, 0, 0, 0, 0))[:12]
    wrong_len = bytearray(frame(mav, mavlink.MAVLink_attitude_message(1016, 1, 1, 1, 1, 1, 1)))
    wrong_len[1] -= 3
    nan_imu = frame(mav, mavlink.MAVLink_highres_imu_message(
        1_020_000, math.nan, 0, -G, 0, 0, 0, 0, 0, 0, 1013, 0, 0, 20, 0x1FFF, 0))
    absurd = frame(mav, mavlink.MAVLink_attitude_message(1024, 10.0, 0.1, 0.2, 0, 0, 0))
    last = frame(mav, mavlink.MAVLink_attitude_message(1028, 0.4, 0.5, 0.6, 0, 0, 0))
    datagrams = [good, b"\x00\x13garbage\xff" * 3, bytes(bad_crc), bytes(unknown), short,
                 bytes(wrong_len), nan_imu, absurd, last]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for d in datagrams:
            s.sendto(d, ("127.0.0.1", port))
    pump(station, lambda: len(rec.raws) >= len(datagrams))
    c = station.health.counters
    # the garbage datagram (30 bytes), and the 3 bytes the short length left over
    assert c.garbage_runs == 2 and c.garbage_bytes == 33
    assert c.crc_errors == 2  # the flipped CRC and the wrong length (its CRC cannot match)
    assert c.unknown_ids == {9999: 1}
    assert c.truncated_frames == 1
    assert station.summary()["bad_frames"] == 5
    assert rec.raws == datagrams  # every byte recorded as received
    assert station.latest(1, "attitude")["roll"] == pytest.approx(0.4)  # still decoding
    # NaN and absurd values: the rows are kept, those values stored as NaN and counted
    atts = station.buffer(1, "attitude").all()
    assert atts["roll"].size == 3 and math.isnan(atts["roll"][1])
    assert atts["pitch"][1] == pytest.approx(0.1)
    assert math.isnan(station.latest(1, "imu")["accel_x"])
    assert station.vehicles[1].telemetry.invalid_values == {"attitude": 1, "imu": 1}
    assert station.vehicles[1].estimate.skipped == 1  # not fed to the ground EKF
    # the unknown frame advanced the sequence: no loss is counted for it
    assert station.summary()["vehicles"]["1"]["messages"]["UNKNOWN_9999"] == 1


# --- the ground estimate ---------------------------------------------------------------
def _rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    return np.array([[cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
                     [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
                     [-st, ct * sf, ct * cf]])


def test_ground_ekf_tracks_the_vehicle_attitude():
    clock = FakeClock()
    station, _ = offline_station(clock, ground_estimate=GroundEstimateConfig(init_samples=50))
    mav = encoder()
    rng = np.random.default_rng(0)
    field_ned = 0.5 * np.array([math.cos(math.radians(60)), 0.0, math.sin(math.radians(60))])
    dt = 0.004
    truth = []
    station.ingest(frame(mav, heartbeat()), clock())
    for i in range(5000):  # 20 s at 250 Hz; still for the first second, then rocking
        t = i * dt
        s = max(0.0, t - 1.0)
        w1, w2 = 2 * math.pi * 0.25, 2 * math.pi * 0.18
        phi, theta, psi = 0.2 * math.sin(w1 * s), 0.15 * math.sin(w2 * s), 0.05 * s
        dphi, dtheta, dpsi = (0.2 * w1 * math.cos(w1 * s) if t > 1 else 0.0,
                              0.15 * w2 * math.cos(w2 * s) if t > 1 else 0.0,
                              0.05 if t > 1 else 0.0)
        gyro = np.array([dphi - math.sin(theta) * dpsi,
                         math.cos(phi) * dtheta + math.sin(phi) * math.cos(theta) * dpsi,
                         -math.sin(phi) * dtheta + math.cos(phi) * math.cos(theta) * dpsi])
        S = _rotation(phi, theta, psi)
        accel = S.T @ np.array([0.0, 0.0, -G]) + 0.05 * rng.standard_normal(3)
        mag = S.T @ field_ned + 0.002 * rng.standard_normal(3)
        gyro = gyro + 0.002 * rng.standard_normal(3)
        fields = 0x3F | (0x1C0 if i % 5 == 0 else 0) | (0x200 if i % 10 == 0 else 0)
        data = frame(mav, mavlink.MAVLink_highres_imu_message(
            int((50 + t) * 1e6), *accel, *gyro, *mag, 1013.25 + 0.01 * rng.standard_normal(),
            0, 0, 25, fields, 0))
        if i % 5 == 0:
            data += frame(mav, mavlink.MAVLink_attitude_message(
                int((50 + t) * 1000), phi, theta, psi, 0, 0, 0))
        station.ingest(data, clock())
        truth.append((phi, theta, psi))
        clock.advance(dt)
    truth = np.array(truth)
    for kind, tol in (("full", 0.02), ("seed", 0.05)):
        est = station.buffer(1, f"ground_estimate_{kind}").all()
        n = len(est["t"])
        assert n > 4000
        err = np.abs(np.column_stack([est["roll"], est["pitch"]]) - truth[-n:, :2])
        assert err[-2500:].max() < tol, (kind, err[-2500:].max(axis=0))
    status = station.status()["vehicles"][1]
    assert status["ground_attitude"]["full"]["roll"] == pytest.approx(
        status["attitude"]["roll"], abs=0.03)
    z = station.buffer(1, "ground_estimate_full").all()["z"]
    assert np.all(np.abs(z[-1000:]) < 1.5)  # the barometer holds still


# --- signing -----------------------------------------------------------------------------
@pytest.mark.parametrize("same_key", [True, False])
def test_signing_what_the_station_sends(same_key):
    port = free_udp_port()
    key = b"k" * 32
    receiver = open_connection(f"udpin:127.0.0.1:{port}", 1, 1)
    receiver.setup_signing(key if same_key else b"x" * 32, sign_outgoing=False)
    station = GroundStation(StationConfig(link=LinkConfig(f"udpout:127.0.0.1:{port}",
                                                          signing_key=key)))
    try:
        got = []

        def received() -> bool:
            station.poll(0.01)  # sends the GCS heartbeat
            m = receiver.recv_match(blocking=True, timeout=0.1)
            if m is not None:
                got.append(m)
            return bool(got)

        wait_for("the station's heartbeat", received, 30.0, step=lambda: None)
        if same_key:
            assert got[0].get_type() == "HEARTBEAT" and got[0].get_signed()
            assert receiver.mav.signing.goodsig_count >= 1
        else:
            assert got[0].get_type() == "BAD_DATA" and "signature" in got[0].reason
            assert receiver.mav.signing.badsig_count >= 1
    finally:
        station.close()
        receiver.close()


# --- the command -------------------------------------------------------------------------
def test_monitor_unopenable_connection_is_one_line_exit_2(capsys):
    assert main(["monitor", "udpin:999.0.0.1:14550", "--no-record"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("aliv monitor: error: udpin:999.0.0.1")
    assert main(["monitor", "/dev/no-such-port,57600", "--no-record"]) == 2
    assert main(["monitor", "udpin:127.0.0.1:1", "--rate", "NOPE=3", "--no-record"]) == 2


@pytest.mark.realtime
def test_monitor_that_hears_no_vehicle_in_its_duration_says_so_and_exits_1(capsys):
    port = free_udp_port()
    assert main(["monitor", f"127.0.0.1:{port}", "--headless", "--no-record", "--duration",
                 "0.3", "--json"]) == 1
    out, err = capsys.readouterr()
    assert json.loads(out)["vehicles"] == {}
    assert err.splitlines()[-1].startswith(f"aliv monitor: no vehicle heard on "
                                           f"udpin:127.0.0.1:{port} in 0.")


class FakeVehicle:
    """A vehicle on udpout for ``aliv monitor`` to find: heartbeats until the monitor's own
    heartbeat comes back (it is then reading the link), then ``count`` ATTITUDE messages
    (at most a hundred or so datagrams at once: a socket buffer holds only so many)."""

    def __init__(self, port: int) -> None:
        self.conn = open_connection(f"udpout:127.0.0.1:{port}", 1, 1)
        self.sent = 0

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0,
                                     px4_custom_mode(3), 3)

    def wait_for_the_monitor(self, timeout_s: float = 60.0) -> None:
        def answered() -> bool:
            self.heartbeat()
            return self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2) is not None

        wait_for("the monitor's heartbeat (it reads the link)", answered, timeout_s,
                 step=lambda: None)

    def send(self, count: int, garbage: bool = False) -> None:
        """``garbage``: each message followed by a datagram of two bytes of it."""
        for _ in range(count):
            self.conn.mav.attitude_send(self.sent * 4, 0.1, 0.2, 0.3, 0, 0, 0)
            if garbage:
                self.conn.write(b"\xde\xad")  # recorded too
            self.sent += 1

    def close(self) -> None:
        self.conn.close()


def _recorded(folder, topic: str = "/mavlink/ATTITUDE") -> int:
    """How many ``topic`` messages the recording in ``folder`` holds on disk so far."""
    files = sorted(folder.glob("*.mcap"))
    return scan_recording(files[0]).topics.get(topic, 0) if files else 0


@pytest.mark.realtime
def test_monitor_records_and_prints_a_json_summary(tmp_path, capsys):
    port = free_udp_port()
    folder = tmp_path / "rec"
    done = threading.Event()
    failure: list[BaseException] = []

    def vehicle() -> None:
        """Sends once the monitor listens, then Ctrl-C (in the main thread, where the
        monitor runs) once the recording holds all of it."""
        v = FakeVehicle(port)
        try:
            v.wait_for_the_monitor()
            v.send(60, garbage=True)
            wait_for("the 60 ATTITUDE messages in the recording",
                     lambda: _recorded(folder) >= 60, 60.0, poll_s=0.05)
        except BaseException as exc:  # noqa: BLE001 - handed to the test's thread
            failure.append(exc)
        finally:
            v.close()
            done.set()
            _thread.interrupt_main()  # as Ctrl-C: the monitor stops, closes, summarises

    sender = threading.Thread(target=vehicle)
    sender.start()
    try:
        # the duration only ends a test whose vehicle never got through (its waits: 120 s)
        assert main(["monitor", f"udpin:127.0.0.1:{port}", "--duration", "300", "--json",
                     "--record", str(folder), "--headless", "--record-messages"]) == 0
    finally:
        done.wait(300)
        sender.join()
    assert not failure, failure
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"duration_s", "vehicles", "bad_frames", "recording"}
    v = out["vehicles"]["1"]
    assert set(v) >= {"messages", "rates_hz", "loss_pct", "bytes_per_s", "link_lost_events",
                      "reboots"}
    assert v["messages"]["ATTITUDE"] == 60 and out["bad_frames"] >= 60
    assert len(out["recording"]) == 1
    msgs = list(redecode_raw(out["recording"], include_bad=True))
    kinds = {m.get_type() for m in msgs}
    assert {"ATTITUDE", "BAD_DATA"} <= kinds


@pytest.mark.realtime
def test_monitor_ctrl_c_closes_the_recording(tmp_path):
    """Ctrl-C once the monitor is up and has recorded what it was sent: its browser view
    started (not --headless), which on a fresh machine takes a while. The writer process
    decodes the raw bytes into /mavlink/ATTITUDE itself."""
    port = free_udp_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "aliv.main", "monitor", f"udpin:127.0.0.1:{port}",
         "--record", str(tmp_path), "--json", "--no-browser", "--port", "0",
         "--record-writer", "process"], cwd=ROOT,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    vehicle = FakeVehicle(port)
    try:
        vehicle.wait_for_the_monitor()
        vehicle.send(50)
        wait_for("the 50 ATTITUDE messages in the recording",
                 lambda: _recorded(tmp_path) >= 50, 60.0, poll_s=0.05)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        vehicle.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    summary = json.loads(out)
    assert summary["vehicles"]["1"]["messages"]["ATTITUDE"] == 50

    path = summary["recording"][0]
    assert scan_recording(path).complete  # finished properly: summary and footer
    recorded = [m for m in redecode_raw(path) if m.get_type() == "ATTITUDE"]
    assert len(recorded) == 50


def test_forwarding_passes_frames_unchanged_signatures_and_all(live):
    """``--out``: every datagram from the vehicle goes to each peer as it came (a signed
    frame keeps its signature), and what a peer sends reaches the vehicle."""
    out_port = free_udp_port()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", out_port))
    peer.settimeout(0.05)
    station, v, rec, _ = live(outs=(f"udpout:127.0.0.1:{out_port}",))
    try:
        signed = encoder()
        signed.signing.secret_key = b"s" * 32
        signed.signing.sign_outgoing = True
        signed.signing.link_id = 1
        datagrams = [
            frame(encoder(), mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 4, 3)),
            bytes(mavlink.MAVLink_attitude_message(1000, 0.1, 0, 0, 0, 0, 0).pack(signed)),
        ]
        for d in datagrams:
            v.write(d)
        got: list[bytes] = []

        def forwarded() -> bool:
            station.poll(0.01)
            with contextlib.suppress(TimeoutError):
                got.append(peer.recv(65536))
            return len(got) >= len(datagrams)

        wait_for("the forwarded datagrams", forwarded, 30.0, step=lambda: None)
        assert got[:2] == datagrams
        assert got[1][2] & mavlink.MAVLINK_IFLAG_SIGNED  # still signed
        # and back: the peer's command reaches the vehicle
        gcs = encoder(245, 190)
        peer.sendto(frame(gcs, mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)),
            station.outs[0].conn.port.getsockname())

        def arrived():
            station.poll(0.01)
            return v.recv_match(type="COMMAND_LONG", blocking=True, timeout=0.05)

        cmd = wait_for("the peer's command at the vehicle", arrived, 30.0, step=lambda: None)
        assert cmd.get_srcSystem() == 245 and cmd.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        assert station.summary()["forwarded_chunks"]["from_outs"] >= 1
    finally:
        peer.close()


@pytest.mark.parametrize("angles", [(0.1, 0.0, math.inf), (math.nan, 0.0, 0.0),
                                    (0.0, -math.inf, 0.0)])
def test_a_non_finite_attitude_neither_stops_the_station_nor_poisons_its_recording(
        tmp_path, capsys, angles):
    """Issue 14: one valid ATTITUDE frame with yaw = +inf ended ``aliv monitor`` with "math
    domain error", and the recording could not be opened (``aliv info`` replays its raw
    frames through the same decoder)."""
    from flightdata.recording.writer import Recorder

    clock = FakeClock()
    rec = Recorder(tmp_path)
    station = GroundStation(StationConfig(), recorder=rec, clock=clock)
    mav = encoder()
    station.ingest(frame(mav, mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0, 0, 0)),
                   clock())
    clock.ns += 20_000_000
    station.ingest(frame(mav, mavlink.MAVLink_attitude_message(1020, *angles, 0, 0, 0)), clock())
    clock.ns += 20_000_000
    station.ingest(frame(mav, mavlink.MAVLink_attitude_message(1040, 0.1, 0.2, 0.4, 0, 0, 0)),
                   clock())
    rows = station.buffer(1, "attitude").all()
    assert rows["yaw"][2] == pytest.approx(0.4) and len(rows["yaw"]) == 3
    bad = [k for k, v in zip(("roll", "pitch", "yaw"), angles, strict=True)
           if not math.isfinite(v)]
    assert all(math.isnan(rows[k][1]) for k in bad)
    assert station.status()["vehicles"][1]["invalid_values"]["attitude"] >= 1
    station.close()
    capsys.readouterr()
    assert main(["info", str(rec.paths[0]), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)
