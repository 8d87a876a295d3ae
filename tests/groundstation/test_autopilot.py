"""``aliv sim``: the simulated vehicle behind a PX4-like MAVLink endpoint, with real peers.

MAVSDK (the C++ library through mavsdk 4's bindings) connects, arms, takes off, flies an
offboard attitude and reads attitude, position and a parameter; pymavlink drives the rest.
Most tests step the endpoint by hand (:class:`Harness`): a message sent by the test is
delivered before the next step, so results are exact and do not depend on the machine's
speed. The MAVSDK test runs the vehicle paced in a thread (``realtime``) and waits on the
vehicle's simulated time, never on the wall clock. Every endpoint, socket and thread a test
opens is closed by it.
"""

from __future__ import annotations

import json
import math
import os
import struct
import threading
from dataclasses import replace

import numpy as np
import pytest

from aliv.main import main
from analysis.control.flight_params import PARAMS, SENSOR_NOISE_MEANING
from analysis.model.airframe import ACTUATOR_NAMES, ALIV3
from analysis.model.state import PHI, PSI, THETA, X_POS, Y_POS, Z_POS
from flightdata.mavlink.dialect import mavlink
from groundstation.autopilot.endpoint import EndpointConfig, SimSettings, build_simulation
from groundstation.autopilot.modes import PX4_AUTO, PX4_AUTO_LOITER, PX4_OFFBOARD
from groundstation.autopilot.streams import STREAMS
from groundstation.link.protocol import free_udp_port, open_connection
from tests.helpers import MavlinkInbox, closing_factory, wait_for

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
DEG = math.pi / 180.0
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


#: Waits for something on the link: generous, they only end a test that would hang.
LINK_TIMEOUT_S = 30.0


class Harness(MavlinkInbox):
    """A simulated vehicle stepped by the test, and a pymavlink ground station on its link."""

    def __init__(self, seed: int = 0, streams: dict[str, float] | None = None,
                 signing_key: bytes | None = None, require_signing: bool = False,
                 airframe=ALIV3) -> None:
        port = free_udp_port()
        self.gcs = open_connection(f"udpin:127.0.0.1:{port}", 255, 190)
        rates = dict.fromkeys(STREAMS, 0.0)  # quiet: a test turns on what it measures
        rates.update(streams or {})
        self.ep = build_simulation(SimSettings(
            connect=f"udpout:127.0.0.1:{port}", seed=seed, airframe=airframe,
            endpoint=EndpointConfig(rates_hz=tuple(rates.items()), signing_key=signing_key,
                                    require_signing=require_signing)))
        self.inbox: list = []
        self.ep.step()  # sends the first HEARTBEAT, from which the GCS learns the address
        self.expect("HEARTBEAT")

    @property
    def controller(self):
        return self.ep.source.controller

    @property
    def time_s(self) -> float:
        return self.ep.source.time_s

    def run_until(self, t_s: float, every=None) -> None:
        while self.time_s < t_s - 1e-9:
            self.ep.step()
            if every is not None:
                every()

    def run_until_mode(self, mode: str, limit_s: float = 30.0) -> None:
        end = self.time_s + limit_s
        while self.controller.mode != mode:
            assert self.time_s < end, f"no {mode} within {limit_s} s ({self.controller.events})"
            self.ep.step()

    def deliver(self, count: int = 1) -> None:
        """Wait until the endpoint has taken ``count`` more messages off the link."""
        ep = self.ep
        before = sum(ep.messages_received.values()) + ep.rejected_unsigned
        wait_for("the message to reach the endpoint",
                 lambda: sum(ep.messages_received.values()) + ep.rejected_unsigned
                 >= before + count,
                 LINK_TIMEOUT_S, step=lambda: ep.service_link(wait_s=0.05))

    @property
    def inbox_conn(self):
        return self.gcs

    def command(self, command: int, *params: float, expect_ack: bool = True):
        p = list(params) + [math.nan] * (7 - len(params))  # unused parameters: NaN, as MAVSDK
        self.gcs.mav.command_long_send(1, 1, command, 0, *p)
        self.deliver()
        if expect_ack:
            return self.expect("COMMAND_ACK", lambda m: m.command == command)
        return None

    def arm_and_take_off(self) -> None:
        self.run_until(0.4)  # the estimator initialises on the first 50 IMU samples (0.2 s)
        assert self.command(400, 1).result == mavlink.MAV_RESULT_ACCEPTED
        assert self.command(22).result == mavlink.MAV_RESULT_ACCEPTED
        self.run_until_mode("hold")

    def send_position_target(self, x: float, y: float, z: float) -> None:
        mask = (0b111 << 3) | (0b111 << 6) | (1 << 10) | (1 << 11)  # position only
        self.gcs.mav.set_position_target_local_ned_send(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, x, y, z, 0, 0, 0, 0, 0, 0, 0, 0)
        self.deliver()

    def close(self) -> None:
        self.ep.close()
        self.gcs.close()


@pytest.fixture
def harness():
    yield from closing_factory(Harness)


# --- MAVSDK --------------------------------------------------------------------------------
class _TruthRecorder:
    """The simulator's truth at every simulated millisecond it stepped through."""

    def __init__(self, source) -> None:
        self.source = source
        self.by_ms: dict[int, np.ndarray] = {}
        step = source.step

        def recording_step() -> bool:
            ok = step()
            self.by_ms[round(source.time_s * 1000)] = source.truth
            return ok

        source.step = recording_step

    def at(self, time_ms: int) -> np.ndarray:
        """Truth at the step nearest ``time_ms`` (steps are 4 ms apart)."""
        for d in range(0, 5):
            for t in (time_ms - d, time_ms + d):
                if t in self.by_ms:
                    return self.by_ms[t]
        raise KeyError(time_ms)


def _wait(what, predicate, timeout_s: float = 60.0):
    wait_for(what, predicate, timeout_s, poll_s=0.05)


@pytest.mark.realtime
def test_mavsdk_flies_the_simulated_vehicle():
    """MAVSDK finds the autopilot, arms it, takes off, reads parameters and telemetry.

    Tolerances, measured in-process on 40 seeds (1 s of samples 3 s into the hold after the
    take-off): the altitude estimate (barometer only, 2 Pa noise through the KF) is within
    0.33 m of the truth sample by sample and its 1 s mean within 0.17 m, so 0.3 m on means;
    the true altitude is then 2.46-2.72 m (the take-off ends when the estimate is within
    0.15 m of 2.5 m). The attitude estimate is within 0.13 deg of the truth in hover and
    0.92 deg during a 5 deg offboard roll (20 seeds), so 2 deg; the roll itself is then
    4.1-5.9 deg, so 5 +- 1.5 deg.
    """
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Attitude, Offboard
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    port = free_udp_port()
    ep = build_simulation(SimSettings(connect=f"udpout:127.0.0.1:{port}", seed=3))
    truth = _TruthRecorder(ep.source)
    stop = threading.Event()
    # speed 2: the climb takes half the wall time; MAVSDK does not notice
    sim = threading.Thread(target=ep.run, kwargs={"speed": 2.0, "stop": stop}, daemon=True)
    sim.start()
    latest: dict = {}
    downs: list[tuple[float, float]] = []  # (MAVSDK's down_m, simulated time it arrived)
    try:
        with Mavsdk(Configuration.create_with_component_type(
                ComponentType.GROUND_STATION)) as mavsdk:
            mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = mavsdk.first_autopilot(60.0)
            assert system is not None, "MAVSDK did not find the autopilot"
            telemetry, action = Telemetry(system), Action(system)
            param, offboard = Param(system), Offboard(system)
            telemetry.subscribe_attitude_euler(lambda a, _: latest.__setitem__("att", a))
            telemetry.subscribe_position_velocity_ned(
                lambda p, _: downs.append((p.position.down_m, ep.source.time_s)))
            telemetry.subscribe_position(lambda p, _: latest.__setitem__("pos", p))
            telemetry.subscribe_home(lambda p, _: latest.__setitem__("home", p))
            telemetry.subscribe_in_air(lambda x, _: latest.__setitem__("in_air", x))
            telemetry.subscribe_armed(lambda x, _: latest.__setitem__("armed", x))
            telemetry.subscribe_flight_mode(lambda x, _: latest.__setitem__("mode", x))

            c = ep.source.controller
            assert param.get_param_float("LQR_ATT_Q_PHI") == pytest.approx(
                c.params["LQR_ATT_Q_PHI"], rel=1e-6)
            assert param.get_param_int("SYS_HITL") == 0  # PX4's byte-wise INT32 encoding

            _wait("the estimator", lambda: c.estimator.ready)
            action.arm()
            _wait("armed", lambda: latest.get("armed") is True)
            action.takeoff()
            # Hold on the ground too, as PX4: the take-off is over when the vehicle holds
            _wait("hold after take-off",
                  lambda: c.mode == "hold" and latest.get("mode") == FlightMode.HOLD)
            _wait("in air", lambda: latest.get("in_air") is True)
            held_at = ep.source.time_s
            _wait("3 s simulated into the hold (as measured)",
                  lambda: ep.source.time_s >= held_at + 3.0)
            downs.clear()
            _wait("1 s simulated of LOCAL_POSITION_NED (30 Hz)",
                  lambda: len(downs) > 1 and downs[-1][1] - downs[0][1] >= 1.0)
            samples = list(downs)  # MAVSDK's thread goes on appending

            mavsdk_down = np.mean([d for d, _ in samples])
            true_down = np.mean([truth.at(round(t * 1000))[Z_POS] for _, t in samples])
            assert len(samples) > 15  # on the vehicle's clock: 30 in that second
            assert -true_down == pytest.approx(2.5, abs=0.3)
            assert mavsdk_down == pytest.approx(true_down, abs=0.3)
            pos, home = latest["pos"], latest["home"]
            assert pos.relative_altitude_m == pytest.approx(  # above home, as PX4 reports it
                pos.absolute_altitude_m - home.absolute_altitude_m, abs=0.01)
            assert pos.relative_altitude_m == pytest.approx(-true_down, abs=0.5)  # + home's
            assert pos.latitude_deg == pytest.approx(38.7369, abs=1e-5)

            # a parameter that redesigns the attitude LQR in flight
            k_before = c.controller.gains.attitude.K.copy()
            param.set_param_float("LQR_ATT_Q_PHI", 2 * c.params["LQR_ATT_Q_PHI"])
            assert c.params["LQR_ATT_Q_PHI"] == pytest.approx(8000.0)
            assert not np.allclose(c.controller.gains.attitude.K, k_before)

            # offboard attitude: a 5 degree roll, which MAVSDK must see as the truth has it
            offboard.set_attitude(Attitude(5.0, 0.0, 0.0, 0.5))
            offboard.start()
            _wait("offboard", lambda: latest.get("mode") == FlightMode.OFFBOARD)
            rolled_at = ep.source.time_s
            _wait("4 s simulated in offboard", lambda: ep.source.time_s >= rolled_at + 4.0)
            att = latest["att"]
            true = truth.at(round(att.timestamp_us / 1000))
            assert att.roll_deg == pytest.approx(5.0, abs=1.5)
            assert att.roll_deg == pytest.approx(true[PHI] / DEG, abs=2.0)
            assert att.pitch_deg == pytest.approx(true[THETA] / DEG, abs=2.0)
            yaw_error = (att.yaw_deg - true[PSI] / DEG + 180.0) % 360.0 - 180.0
            assert abs(yaw_error) < 2.0
            offboard.stop()
            _wait("hold after offboard", lambda: latest.get("mode") == FlightMode.HOLD)
            for plugin in (telemetry, action, param, offboard):
                plugin.destroy()
            system.destroy()
    finally:
        stop.set()
        sim.join(timeout=30.0)
        ep.close()
    assert not sim.is_alive()
    summary = ep.summary()
    assert summary["commands"]["MAV_CMD_REQUEST_MESSAGE"] >= 1  # AUTOPILOT_VERSION, home
    assert summary["param_sets"]["accepted"] == 1
    assert summary["setpoints"]["accepted"] > 10


# --- parameters ----------------------------------------------------------------------------
def test_param_list_read_and_set_round_trip(harness):
    h = harness()
    h.gcs.mav.param_request_list_send(1, 1)
    h.deliver()
    values = [h.expect("PARAM_VALUE") for _ in PARAMS]
    assert sorted(v.param_index for v in values) == list(range(len(PARAMS)))
    assert {v.param_count for v in values} == {len(PARAMS)}
    for v in values:
        spec = PARAMS[v.param_index]
        assert v.param_id == spec.name
        if spec.integer:
            assert v.param_type == mavlink.MAV_PARAM_TYPE_INT32
            assert struct.unpack("<i", struct.pack("<f", v.param_value))[0] == spec.default
        else:
            assert v.param_type == mavlink.MAV_PARAM_TYPE_REAL32
            # the sensors' EKF2_* noise is this vehicle's (its barometer's metres depend on the
            # site's altitude); the others are the defaults
            expected = h.controller.params[spec.name] if spec.name in SENSOR_NOISE_MEANING \
                else spec.default
            assert v.param_value == pytest.approx(expected, rel=1e-6)

    h.gcs.mav.param_request_read_send(1, 1, b"LQR_ATT_Q_PHI", -1)
    h.deliver()
    assert h.expect("PARAM_VALUE").param_id == "LQR_ATT_Q_PHI"
    h.gcs.mav.param_request_read_send(1, 1, b"", 5)
    h.deliver()
    assert h.expect("PARAM_VALUE").param_id == PARAMS[5].name

    k_before = h.controller.controller.gains.attitude.K.copy()
    h.gcs.mav.param_set_send(1, 1, b"LQR_ATT_Q_PHI", 8000.0, mavlink.MAV_PARAM_TYPE_REAL32)
    h.deliver()
    reply = h.expect("PARAM_VALUE", lambda m: m.param_id == "LQR_ATT_Q_PHI")
    assert reply.param_value == 8000.0
    assert h.controller.params["LQR_ATT_Q_PHI"] == 8000.0
    assert not np.allclose(h.controller.controller.gains.attitude.K, k_before)


def test_bad_param_set_is_refused_with_the_unchanged_value(harness):
    h = harness()
    cases = [(b"LQR_ATT_Q_PHI", -1.0), (b"MIS_TAKEOFF_ALT", 1000.0),
             (b"MIS_TAKEOFF_ALT", math.nan)]
    for name, value in cases:
        text = name.decode()
        before = h.controller.params[text]
        h.gcs.mav.param_set_send(1, 1, name, value, mavlink.MAV_PARAM_TYPE_REAL32)
        h.deliver()
        reply = h.expect("PARAM_VALUE", lambda m, n=text: m.param_id == n)
        assert reply.param_value == pytest.approx(before)
        assert h.controller.params[text] == before
        assert any("outside" in text for text in h.texts())
    one = struct.unpack("<f", struct.pack("<i", 1))[0]
    h.gcs.mav.param_set_send(1, 1, b"SYS_HITL", one, mavlink.MAV_PARAM_TYPE_INT32)
    h.deliver()
    assert any("read-only" in text for text in h.texts())
    assert h.controller.params["SYS_HITL"] == 0
    h.gcs.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    h.deliver()
    assert any("no parameter" in text for text in h.texts())
    assert h.ep.params.sets_refused == 5 and h.ep.params.sets_accepted == 0


# --- streams -------------------------------------------------------------------------------
def _measured_rate_hz(h: Harness, duration_s: float) -> float:
    """ATTITUDE messages per simulated second, from their time stamps."""
    stamps: list[int] = []
    end = h.time_s + duration_s
    while h.time_s < end - 1e-9:
        h.run_until(min(end, h.time_s + 0.2))  # read often: the socket buffer is finite
        stamps += [m.time_boot_ms for m in h.all_of("ATTITUDE")]
    return len(stamps) / duration_s


def test_set_message_interval_changes_a_rate(harness):
    h = harness(streams={"ATTITUDE": 50.0})
    h.run_until(0.2)
    h.all_of("ATTITUDE")
    assert _measured_rate_hz(h, 2.0) == pytest.approx(50.0, abs=1.0)

    ack = h.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 8000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert _measured_rate_hz(h, 2.0) == pytest.approx(125.0, abs=1.0)
    h.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE)
    assert h.expect("MESSAGE_INTERVAL").interval_us == 8000

    h.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert _measured_rate_hz(h, 1.0) == 0.0
    h.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0)
    assert _measured_rate_hz(h, 1.0) == pytest.approx(50.0, abs=1.0)  # back to the default
    ack = h.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HIL_SENSOR,
                    1000)
    assert ack.result == mavlink.MAV_RESULT_DENIED  # not a stream this vehicle has


def test_request_message_and_servo_outputs_in_the_airframe_output_order(harness):
    mapping = tuple(reversed(ACTUATOR_NAMES))  # servo1 drives s_theta4, ..., servo8 m1
    h = harness(airframe=replace(ALIV3, output_mapping=mapping))
    h.arm_and_take_off()
    h.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)
    raw = h.expect("SERVO_OUTPUT_RAW")
    pwm = h.controller.pwm_us  # seed order m1..m4, s_phi2, s_phi4, s_theta2, s_theta4
    servos = [getattr(raw, f"servo{i}_raw") for i in range(1, 9)]
    assert servos == [round(v) for v in pwm[::-1]]
    assert servos[7] > 1100  # m1, spinning

    h.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    version = h.expect("AUTOPILOT_VERSION")
    for bit in ("MAVLINK2", "PARAM_FLOAT", "COMMAND_INT", "SET_ATTITUDE_TARGET",
                "SET_POSITION_TARGET_LOCAL_NED", "MISSION_INT"):
        assert version.capabilities & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{bit}")
    assert version.uid != 0
    h.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    gpos = h.expect("GLOBAL_POSITION_INT")
    home_z = h.ep.telemetry.home_ned[2]  # the estimate where it armed, as PX4's home
    assert gpos.relative_alt / 1000 == pytest.approx(home_z - h.controller.estimate[Z_POS],
                                                     abs=0.002)
    assert gpos.lat == pytest.approx(38.7369e7, abs=100)  # Lisbon, within a metre
    assert h.command(12345).result == mavlink.MAV_RESULT_UNSUPPORTED


# --- flying with pymavlink -----------------------------------------------------------------
def test_offboard_position_setpoint_moves_the_vehicle_and_loss_holds(harness):
    h = harness()
    h.arm_and_take_off()
    offboard = (CUSTOM, PX4_OFFBOARD, 0)
    ack = h.command(mavlink.MAV_CMD_DO_SET_MODE, *offboard)
    assert ack.result == mavlink.MAV_RESULT_DENIED  # no setpoint yet, as PX4
    assert "setpoint" in h.expect("STATUSTEXT", lambda m: "Offboard" in m.text).text

    target = (1.0, -0.5, -3.0)
    h.send_position_target(*target)
    assert h.command(mavlink.MAV_CMD_DO_SET_MODE, *offboard).result == \
        mavlink.MAV_RESULT_ACCEPTED
    assert h.controller.mode == "offboard"
    end = h.time_s + 10.0
    while h.time_s < end:  # a setpoint stream at 10 Hz simulated
        h.send_position_target(*target)
        h.run_until(h.time_s + 0.1)
    assert h.ep.source.truth[[X_POS, Y_POS, Z_POS]] == pytest.approx(target, abs=0.15)

    h.run_until(h.time_s + 0.6)  # the stream stops: PX4's offboard-loss failsafe holds
    assert h.controller.mode == "hold"
    assert "lost" in h.expect("STATUSTEXT", lambda m: "Offboard" in m.text).text
    ack = h.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, PX4_AUTO, PX4_AUTO_LOITER)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED  # already holding: nothing to do


def test_land_disarms_and_reports_on_ground(harness):
    h = harness(streams={"EXTENDED_SYS_STATE": 2.0})
    h.arm_and_take_off()
    h.all_of("EXTENDED_SYS_STATE")
    h.run_until(h.time_s + 1.0)
    assert h.all_of("EXTENDED_SYS_STATE")[-1].landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    ack = h.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)  # in flight, not forced
    assert ack.result == mavlink.MAV_RESULT_DENIED and h.controller.armed
    assert h.command(mavlink.MAV_CMD_NAV_LAND).result == mavlink.MAV_RESULT_ACCEPTED
    end = h.time_s + 20.0
    while h.controller.armed:
        assert h.time_s < end, h.controller.events
        h.run_until(h.time_s + 0.5)
        h.all_of("EXTENDED_SYS_STATE")
    assert h.ep.source.truth[Z_POS] == pytest.approx(0.0, abs=0.01)
    h.run_until(h.time_s + 1.0)
    assert h.all_of("EXTENDED_SYS_STATE")[-1].landed_state == \
        mavlink.MAV_LANDED_STATE_ON_GROUND
    h.all_of("HEARTBEAT")
    h.ep.send_heartbeat()
    beat = h.expect("HEARTBEAT")
    assert not beat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert beat.system_status == mavlink.MAV_STATE_STANDBY
    assert any("landed, disarmed" in m.text for m in h.all_of("STATUSTEXT"))


def test_arm_before_the_estimator_is_ready_is_temporarily_rejected(harness):
    h = harness()
    ack = h.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert "estimator" in h.expect("STATUSTEXT").text
    assert not h.controller.armed


# --- a hostile link ------------------------------------------------------------------------
def _frame(mav: mavlink.MAVLink, msg) -> bytearray:
    return bytearray(msg.pack(mav))


def test_garbage_on_the_link_is_ignored(harness):
    h = harness()
    rng = np.random.default_rng(7)
    raw = h.gcs.port
    address = next(iter(h.gcs.clients))
    good = _frame(h.gcs.mav, h.gcs.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    bad_crc = good.copy()
    bad_crc[-1] ^= 0xFF
    unknown_id = good.copy()
    unknown_id[7:10] = b"\xff\xff\x00"  # a message id no dialect has
    junk = [bytes(rng.integers(0, 256, n, dtype=np.uint8)) for n in (1, 17, 280, 2000)]
    for payload in [*junk, bytes(bad_crc), bytes(unknown_id), bytes(good[:9]),
                    b"\xfd" * 300, b"\xfe\x09" + b"\x00" * 20]:
        raw.sendto(payload, address)
    # a well-formed command whose parameters are nonsense
    h.gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                math.nan, math.inf, 0, 0, 0, 0, 0)
    h.gcs.mav.param_request_read_send(1, 1, b"\xff\xfe", -1)
    for _ in range(20):
        h.ep.step()
        h.ep.service_link(wait_s=0.01)
    assert h.ep.bad_data > 0
    assert not h.controller.armed  # the bad-CRC copy of the arm command was not obeyed
    h.run_until(0.4)
    assert h.command(400, 1).result == mavlink.MAV_RESULT_ACCEPTED  # the link still works
    assert h.controller.armed


# --- signing -------------------------------------------------------------------------------
def test_require_signing_rejects_unsigned_commands_and_accepts_signed_ones(harness):
    h = harness(signing_key=KEY, require_signing=True)
    h.run_until(0.4)
    assert h.command(400, 1, expect_ack=False) is None
    h.run_until(h.time_s + 0.2)
    assert not h.controller.armed
    assert h.ep.rejected_unsigned == 1
    assert "Rejected 1 unsigned" in h.expect("STATUSTEXT").text

    h.gcs.setup_signing(OTHER_KEY, sign_outgoing=True)  # signed, with the wrong key
    h.command(400, 1, expect_ack=False)
    h.gcs.mav.param_request_list_send(1, 1)
    h.deliver()
    h.run_until(h.time_s + 0.2)
    assert not h.controller.armed and h.ep.rejected_unsigned == 3
    assert h.ep.summary()["rejected_by_type"] == {"COMMAND_LONG": 2, "PARAM_REQUEST_LIST": 1}
    assert not h.all_of("PARAM_VALUE")

    h.gcs.setup_signing(KEY, sign_outgoing=True)
    ack = h.command(400, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and h.controller.armed
    assert ack._signed  # what the vehicle sends is signed too
    assert h.ep.rejected_unsigned == 3


def test_a_signing_key_alone_signs_but_accepts_unsigned(harness):
    h = harness(signing_key=KEY)
    h.run_until(0.4)
    assert h.command(400, 1).result == mavlink.MAV_RESULT_ACCEPTED
    assert h.gcs.mav.signing.sig_count > 0  # signed frames arrived (unchecked: no key here)
    assert h.ep.rejected_unsigned == 0


# --- determinism ---------------------------------------------------------------------------
def _scripted_flight(h: Harness) -> np.ndarray:
    """Arm, take off, change a gain, fly an offboard setpoint: the truth at every step."""
    trajectory: list[np.ndarray] = []

    def record() -> None:
        trajectory.append(h.ep.source.truth)

    h.run_until(0.4, record)
    h.command(400, 1)
    h.command(22)
    h.run_until(5.0, record)
    h.gcs.mav.param_set_send(1, 1, b"LQR_ATT_Q_PSI", 2000.0, mavlink.MAV_PARAM_TYPE_REAL32)
    h.deliver()
    h.run_until(8.0, record)
    h.send_position_target(0.5, 0.0, -2.5)
    h.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, PX4_OFFBOARD, 0)
    while h.time_s < 11.0:
        h.send_position_target(0.5, 0.0, -2.5)
        h.run_until(h.time_s + 0.2, record)
    return np.array(trajectory)


def test_same_seed_and_commands_give_the_same_trajectory(harness):
    first = _scripted_flight(harness(seed=11))
    second = _scripted_flight(harness(seed=11))
    other = _scripted_flight(harness(seed=12))
    assert first.shape == second.shape and first.shape[0] > 2500
    assert np.array_equal(first, second)
    assert not np.array_equal(first, other)  # the seed does matter
    assert first[-1, X_POS] > 0.3  # and the script did fly


# --- scenarios and the command line --------------------------------------------------------
def test_scenario_flies_by_itself_then_holds():
    port = free_udp_port()
    ep = build_simulation(SimSettings(connect=f"udpout:127.0.0.1:{port}", seed=5,
                                      scenario="att-step-roll"))
    rolls: list[float] = []
    step = ep.source.step

    def recording_step() -> bool:
        ok = step()
        if ep.source.controller.mode == "manoeuvre":
            rolls.append(ep.source.truth[PHI] / DEG)
        return ok

    ep.source.step = recording_step
    try:
        ep.run(speed=math.inf, duration_s=30.0)
    finally:
        ep.close()
    assert ep.pilot.state == "done" and ep.pilot.flown == 1
    assert ep.source.controller.mode == "hold" and ep.source.controller.armed
    assert max(rolls) == pytest.approx(5.0, abs=1.0)  # the seed's 5 degree roll step
    assert ep.summary()["messages_sent"]["HEARTBEAT"] >= 1


def test_cli_runs_for_a_duration_and_prints_a_summary(capsys):
    port = free_udp_port()
    assert main(["sim", "--connect", f"udpout:127.0.0.1:{port}", "--speed", "inf",
                 "--duration", "1", "--rate", "attitude=100", "--quiet", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["sim_time_s"] == pytest.approx(1.0)
    assert data["steps"] == 250
    assert data["armed"] is False and data["mode"] == "ready"
    assert data["messages_sent"]["ATTITUDE"] == pytest.approx(100, abs=1)
    assert data["messages_sent"]["HIGHRES_IMU"] == pytest.approx(50, abs=1)
    assert data["rejected_unsigned"] == 0
    for key in ("commands", "step_cost_ms", "cpu_percent", "events"):
        assert key in data


@pytest.mark.parametrize(("argv", "fragment"), [
    (["--connect", "/dev/no-such-autopilot"], "no such serial device"),
    (["--rate", "NOPE=3"], "not streamed"),
    (["--rate", "ATTITUDE=1000"], "outside"),
    (["--require-signing"], "needs --signing-key"),
    (["--scenario", "loop-the-loop"], "unknown"),
    (["--speed", "0"], "positive"),
])
def test_cli_errors_are_one_line(capsys, argv, fragment):
    assert main(["sim", "--duration", "0.1", *argv]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1


def test_cli_signing_key_file_errors(capsys, tmp_path):
    empty = tmp_path / "key"
    empty.write_text("")
    assert main(["sim", "--signing-key", os.fspath(empty), "--duration", "0.1"]) == 2
    assert "empty" in capsys.readouterr().err
