"""The HIL plant's pieces: the lockstep decision, the plant block, aliv's board half, the
transport's peers; and the plant on a serial line (a pseudo-terminal) against a board that
behaves as a HITL Pixhawk does (``streams/HIL_ACTUATOR_CONTROLS.hpp`` in PX4: its own boot
clock, MAV_MODE_FLAG_HIL_ENABLED in ``mode``, a motor bitmap in ``flags``)."""

from __future__ import annotations

import os
import pty
import socket
import threading
import time
import tty

import numpy as np
import pytest

from analysis.control.flight_controller import FlightController
from analysis.model.airframe import ALIV3
from flightdata.mavlink.dialect import mavlink
from groundstation.hil.board import HilBoard
from groundstation.hil.bridge import HilBridge, HilConfig
from groundstation.hil.lockstep import LockstepOption, decide_lockstep
from groundstation.hil.messages import ARMED_FLAG, LOCKSTEP_FLAG
from groundstation.hil.plant import HilPlant, PlantConfig
from groundstation.hil.vision import VisionConfig
from groundstation.link.protocol import free_udp_port
from groundstation.link.transport import Transport
from tests.helpers import wait_for

SITL_MODE = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # what SimulatorMavlink puts in mode
HITL_MODE = SITL_MODE | mavlink.MAV_MODE_FLAG_HIL_ENABLED
MOTORS_ON_OUTPUTS_1_TO_4 = 0b1111  # newer PX4's HITL flags: a motor bitmap


# --- the lockstep decision -----------------------------------------------------------------
def test_px4_sitl_with_lockstep_is_run_in_lockstep():
    for mode in (SITL_MODE, SITL_MODE | ARMED_FLAG):
        d = decide_lockstep(LOCKSTEP_FLAG, mode)
        assert d.lockstep and d.px4_sitl and "PX4 SITL" in d.reason


def test_a_hitl_board_runs_in_real_time_though_bit_0_is_set():
    d = decide_lockstep(MOTORS_ON_OUTPUTS_1_TO_4, HITL_MODE | ARMED_FLAG)
    assert not d.lockstep and not d.px4_sitl
    assert "MAV_MODE_FLAG_HIL_ENABLED" in d.reason


def test_flags_zero_is_real_time_and_the_option_overrides():
    assert not decide_lockstep(0, SITL_MODE).lockstep  # PX4 SITL built without lockstep
    assert not decide_lockstep(0, HITL_MODE).lockstep  # PX4 v1.13's HITL stream
    forced = decide_lockstep(0, HITL_MODE, LockstepOption.ON)
    assert forced.lockstep and forced.reason == "--lockstep on" and not forced.px4_sitl
    off = decide_lockstep(LOCKSTEP_FLAG, SITL_MODE, LockstepOption.OFF)
    assert not off.lockstep and off.reason == "--lockstep off"


# --- the plant block -----------------------------------------------------------------------
def test_the_plant_never_sends_a_clock_at_zero_and_honours_the_state_rate():
    plant = HilPlant(ALIV3, PlantConfig(seed=1), state_rate_hz=200.0)
    times, states = [], 0
    for _ in range(250):  # one simulated second
        plant.step(None)
        for msg in plant.messages():
            if msg.get_type() == "HIL_SENSOR":
                times.append(msg.time_usec)
            elif msg.get_type() == "HIL_STATE_QUATERNION":
                states += 1
    assert times[0] == 4000 and np.all(np.diff(times) == 4000)
    assert abs(states - 200) <= 1 and states == plant.report.state_messages  # 200 Hz
    plant.set_state_rate(0.0)
    plant.step(None)
    assert [m.get_type() for m in plant.messages()] == ["HIL_SENSOR"]


def test_a_resting_vehicle_is_the_same_whatever_the_number_of_freewheel_steps():
    """Why lockstep runs repeat although the freewheel lasts a wall-clock time: with the
    board's disarmed controls (all 0) the vehicle rests exactly as with none."""
    a, b = HilPlant(ALIV3, PlantConfig(seed=3)), HilPlant(ALIV3, PlantConfig(seed=3))
    disarmed = mavlink.MAVLink_hil_actuator_controls_message(0, [0.0] * 16, SITL_MODE,
                                                             LOCKSTEP_FLAG)
    for i in range(100):
        a.step(None)
        b.step(None if i < 37 else disarmed)
    np.testing.assert_array_equal(a.body.state, b.body.state)
    assert a.sensor_message().xacc == b.sensor_message().xacc


# --- aliv's board half ---------------------------------------------------------------------
def sensor(plant: HilPlant) -> mavlink.MAVLink_hil_sensor_message:
    return plant.sensor_message()


def test_the_board_half_answers_like_px4_sitl():
    board = HilBoard(FlightController(ALIV3))
    plant = HilPlant(ALIV3, PlantConfig())
    sent: list = []
    plant.step(None)
    first = sensor(plant)
    assert board.handle(first, sent.append)
    answer = sent[-1]
    assert answer.time_usec == first.time_usec and answer.flags == LOCKSTEP_FLAG
    assert not answer.mode & ARMED_FLAG and list(answer.controls) == [0.0] * 16
    # a sample sent again (its answer was lost) gets the same answer, without a new step
    assert not board.handle(first, sent.append)
    assert sent[-1] is answer and board.steps == 1
    plant.step(answer)
    assert board.handle(sensor(plant), sent.append) and board.steps == 2


# --- the transport's peers -----------------------------------------------------------------
def test_udpin_has_a_peer_once_it_heard_one_and_can_forget_it():
    port = free_udp_port()
    link = Transport(f"udpin:127.0.0.1:{port}", 1, 25)
    try:
        assert link.listens and not link.has_peer
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
            peer.sendto(b"\xfd", ("127.0.0.1", port))
            wait_for("the datagram", lambda: link.has_peer, 30.0,
                     step=lambda: link.receive(0.05))
        link.forget_peer()
        assert not link.has_peer
    finally:
        link.close()


def test_tcpin_counts_its_clients_and_sees_a_hang_up():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    link = Transport(f"tcpin:127.0.0.1:{port}", 1, 25)
    try:
        for generation in (1, 2):
            client = socket.create_connection(("127.0.0.1", port))
            wait_for("the client", lambda: link.has_peer, 30.0,
                     step=lambda: link.receive(0.05))
            assert link.peer_generation == generation
            client.close()
            wait_for("the hang-up", lambda: not link.has_peer, 30.0,
                     step=lambda: link.receive(0.05))
    finally:
        link.close()


# --- a HITL board on a serial line ---------------------------------------------------------
class HitlBoard(threading.Thread):
    """The board end of a pseudo-terminal, answering every HIL_SENSOR as a HITL Pixhawk
    does: controls stamped with its own boot clock (it ignores the sample's time), ``mode``
    with MAV_MODE_FLAG_HIL_ENABLED, ``flags`` the motor bitmap, and its own HEARTBEAT at
    1 Hz. ``reboot_after_samples``: after answering that many samples its clock starts again
    from 0, as after a reboot (counted in samples, not in wall time: a machine slow to start
    the bridge still sees the reboot inside the run)."""

    def __init__(self, master_fd: int, reboot_after_samples: int | None = None) -> None:
        super().__init__(daemon=True)
        self.fd = master_fd
        self.mav = mavlink.MAVLink(self, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.reboot_after_samples = reboot_after_samples
        self.received: dict[str, int] = {}
        self.sample_times: list[int] = []
        self.stopping = threading.Event()
        self.boot = time.monotonic() - 30.0  # booted half a minute ago

    def write(self, data: bytes) -> None:  # pymavlink's file interface
        os.write(self.fd, data)

    def run(self) -> None:
        next_heartbeat = 0.0
        while not self.stopping.is_set():
            now = time.monotonic()
            if now >= next_heartbeat:
                self.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                        HITL_MODE, 0, mavlink.MAV_STATE_STANDBY)
                next_heartbeat = now + 1.0
            try:
                data = os.read(self.fd, 4096)
            except BlockingIOError:
                time.sleep(0.001)
                continue
            except OSError:
                return
            self._take(data)
        self._drain()

    def _drain(self) -> None:
        """Read what the bridge wrote before it returned: it is all in the pty's buffer, and a
        loaded machine may not have let this thread read it yet."""
        while True:
            try:
                data = os.read(self.fd, 4096)
            except OSError:  # BlockingIOError included: nothing left
                return
            if not data:
                return
            self._take(data)

    def _take(self, data: bytes) -> None:
        for msg in self.mav.parse_buffer(data) or []:
            kind = msg.get_type()
            self.received[kind] = self.received.get(kind, 0) + 1
            if kind == "HIL_SENSOR":
                self.sample_times.append(msg.time_usec)
                if self.stopping.is_set():
                    continue  # draining: the bridge has gone
                if len(self.sample_times) == self.reboot_after_samples:
                    self.boot = time.monotonic()
                clock_us = round((time.monotonic() - self.boot) * 1e6)
                self.mav.send(mavlink.MAVLink_hil_actuator_controls_message(
                    clock_us, [0.0] * 16, HITL_MODE, MOTORS_ON_OUTPUTS_1_TO_4))


@pytest.fixture
def serial_line():
    master, slave = pty.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    try:
        yield master, os.ttyname(slave)
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.realtime
def test_a_hitl_board_on_a_serial_line_runs_in_real_time(serial_line):
    master, device = serial_line
    board = HitlBoard(master)
    bridge = HilBridge(f"{device},921600", HilConfig(seed=2, duration_s=1.5))
    board.start()
    try:
        report = bridge.run()
    finally:
        board.stopping.set()
        board.join(5)
    assert report.stopped_because == "duration" and not report.lockstep
    assert "MAV_MODE_FLAG_HIL_ENABLED" in report.lockstep_reason
    assert report.steps == 375
    # the plant announced itself (USB auto-start waits for a HEARTBEAT) and did not send
    # the truth, which PX4's HITL receiver would publish as the vehicle's own attitude
    assert board.received.get("HEARTBEAT", 0) >= 1
    assert board.received.get("HIL_GPS", 0) >= 10
    assert "HIL_STATE_QUATERNION" not in board.received and report.state_messages == 0


@pytest.mark.realtime
def test_a_hitl_board_that_reboots_starts_a_new_run(serial_line):
    master, device = serial_line
    board = HitlBoard(master, reboot_after_samples=100)  # 0.4 s into the first run
    bridge = HilBridge(f"{device},921600", HilConfig(seed=2, duration_s=1.5, runs=2))
    board.start()
    try:
        bridge.run()
    finally:
        board.stopping.set()
        board.join(5)
    first, second = bridge.runs
    assert first.stopped_because == "board restarted"
    assert second.stopped_because == "duration" and second.sim_time_s == pytest.approx(1.5)
    # the vehicle started again, its clock did not: a board may have set its clock from the
    # old run's samples, and PX4 would take a clock that goes back
    assert np.all(np.diff(board.sample_times) > 0)
    assert board.sample_times[-1] > 1.5e6 + first.sim_time_s * 1e6 - 1


@pytest.mark.realtime
def test_forward_passes_the_boards_other_traffic_to_a_ground_station_and_back(serial_line):
    """HITL over USB leaves no port for QGroundControl: ``--forward`` makes aliv the gateway,
    as Gazebo is in HITL."""
    master, device = serial_line
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.2)
    board = HitlBoard(master)
    # no duration: the bridge runs until the test has seen what it waits for, however long a
    # loaded machine takes (bridge.stop() below)
    bridge = HilBridge(f"{device},921600", HilConfig(seed=2),
                       forward=f"udpout:127.0.0.1:{gcs.getsockname()[1]}")
    runner = threading.Thread(target=bridge.run, daemon=True)
    board.start()
    runner.start()
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    seen: set[tuple[str, int]] = set()
    try:
        plant_address: list = []

        def heard(kind: str) -> bool:
            try:
                data, address = gcs.recvfrom(65536)
            except TimeoutError:
                return False
            plant_address[:] = [address]
            for msg in parser.parse_buffer(data) or []:
                seen.add((msg.get_type(), msg.get_srcComponent()))
            return (kind, 1) in seen

        wait_for("the board's HEARTBEAT at the ground station", lambda: heard("HEARTBEAT"), 30.0)
        # everything the board says, as it said it: its HIL traffic too
        wait_for("the board's controls at the ground station",
                 lambda: heard("HIL_ACTUATOR_CONTROLS"), 30.0)
        request = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        gcs.sendto(request.param_request_list_encode(1, 1).pack(request), plant_address[0])
        wait_for("the ground station's request at the board",
                 lambda: board.received.get("PARAM_REQUEST_LIST"), 30.0)
    finally:
        bridge.stop()
        runner.join(10)
        board.stopping.set()
        board.join(5)
        gcs.close()
    assert not runner.is_alive()


# --- external vision and a disturbed compass ------------------------------------------------
def test_vision_goes_at_its_rate_as_px4_reads_odometry():
    """ODOMETRY as SimulatorMavlink.cpp reads it: local NED pose and velocity, the variances on
    the covariances' diagonals, estimator type VISION; 30 Hz on the simulated clock."""
    plant = HilPlant(ALIV3, PlantConfig(seed=1, vision=VisionConfig(rate_hz=30.0)))
    odometry = []
    for _ in range(250):  # one simulated second
        plant.step(None)
        messages = plant.messages()
        assert messages[-1].get_type() == "HIL_SENSOR"
        odometry += [m for m in messages if m.get_type() == "ODOMETRY"]
    assert len(odometry) == plant.report.vision_messages and len(odometry) in (30, 31)
    msg = odometry[0]
    assert msg.frame_id == mavlink.MAV_FRAME_LOCAL_NED
    assert msg.child_frame_id == mavlink.MAV_FRAME_LOCAL_NED
    assert msg.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_VISION
    cfg = VisionConfig()
    assert msg.pose_covariance[0] == pytest.approx(cfg.position_noise_m ** 2)
    assert msg.pose_covariance[20] == pytest.approx(cfg.attitude_noise_rad ** 2)
    assert msg.velocity_covariance[11] == pytest.approx(cfg.velocity_noise_m_s ** 2)
    # at rest on the ground: the pose is the truth within the noise
    assert abs(msg.z) < 5 * cfg.position_noise_m and abs(msg.q[0] - 1.0) < 1e-3


def test_vision_and_a_compass_offset_leave_the_other_sensors_of_a_seed_alone():
    plain = HilPlant(ALIV3, PlantConfig(seed=4))
    aided = HilPlant(ALIV3, PlantConfig(seed=4, vision=VisionConfig(rate_hz=50.0),
                                        mag_offset_gauss=(0.15, -0.1, 0.0)))
    for _ in range(50):
        plain.step(None)
        aided.step(None)
        a, b = plain.sensor_message(), aided.sensor_message()
        assert (a.xacc, a.ygyro, a.abs_pressure) == (b.xacc, b.ygyro, b.abs_pressure)
        assert b.xmag - a.xmag == pytest.approx(0.15, abs=1e-6)
        assert b.ymag - a.ymag == pytest.approx(-0.1, abs=1e-6)


def test_a_bad_vision_rate_is_refused():
    with pytest.raises(ValueError, match="vision rate"):
        VisionConfig(rate_hz=-1.0)
