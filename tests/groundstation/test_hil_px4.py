"""``aliv hil`` against PX4's side of the simulator interface (:mod:`tests.groundstation.px4_peer`).

The peer does what PX4's ``SimulatorMavlink`` does (SITL) or what a HITL board's
HIL_ACTUATOR_CONTROLS stream does, with aliv's flight controller as its brain. The plant is a
real ``aliv hil`` process, held to the contract it is built to (issue 11):

- over TCP, the peer connecting as PX4 SITL does (retrying every 0.5 ms until accepted), a
  60 s lockstep flight: the clock starts above 0 and only increases, the plant freewheels
  until PX4's modules are up, HIL_STATE_QUATERNION comes at the 200 Hz PX4 asks, the truth
  shows the hover and the 5 degree roll step settling, and a second run is identical;
- over UDP with either side listening, shorter flights in lockstep;
- a HITL board (HIL mode flag, motor bitmap in ``flags``): real time, not lockstep;
- a board restart (a TCP hang-up, then a new PX4): two runs.

Everything here waits for behaviour with generous timeouts, which end a test that would hang
and are never measurements (``realtime``: real processes on a shared 2-core machine). The
start-up latency is printed, not judged.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from analysis.simulation.step_metrics import step_metrics
from flightdata.mavlink.dialect import mavlink
from groundstation.link.protocol import free_udp_port
from tests.groundstation.px4_peer import (
    MODE_FLAG_HIL,
    PeerConfig,
    PeerRecord,
    PX4Peer,
    motor_bitmap,
)
from tests.helpers import OutputLines

pytestmark = pytest.mark.realtime
ALIV = str(Path(sys.executable).with_name("aliv"))
SCENARIO = "att-step-roll"
READY_S = 120.0  # the plant's "waiting for the board" line (a cold numba cache compiles first)
PLANT_EXIT_S = 300.0  # a lockstep flight of 60 simulated seconds, on a busy machine
#: lockstep as fast as the pair can go (the plant paces lockstep to real time by default)
FAST = ("--speed", "inf")
SECOND_RUN_S = 15  # simulated seconds of the determinism run
IMU_PERIOD_US = 4000  # the contract: time_usec starts at 4000 and grows by 4000 per step
INIT_S = 0.5  # the peer's start-up (PX4's modules), simulated seconds: the plant freewheels


def free_tcp_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


@dataclass
class Flight:
    plant: dict  # the plant's --json
    peer: PeerRecord
    stderr: str


class Plant:
    """``aliv hil`` as a process, its stderr collected as it comes."""

    def __init__(self, connection: str, *args: str) -> None:
        self.proc = subprocess.Popen([ALIV, "hil", connection, "--json", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stderr = OutputLines(self.proc.stderr)

    def wait_ready(self) -> None:
        self.stderr.wait_for(r"^aliv hil: waiting for the board", timeout_s=READY_S)

    def finish(self, timeout_s: float = PLANT_EXIT_S) -> dict:
        """The JSON, once the plant has ended by itself with exit code 0."""
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.close()
            pytest.fail(f"aliv hil did not end within {timeout_s:g} s; stderr:\n"
                        f"{self.stderr.text(5)}", pytrace=False)
        err = self.stderr.text()
        out = self.proc.stdout.read()
        assert self.proc.returncode == 0, f"exit {self.proc.returncode}\n{err}\n{out}"
        assert "Traceback" not in err, err
        return json.loads(out)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def fly(connection: str, peer_config: PeerConfig, *plant_args: str) -> Flight:
    """One plant process and one peer. The peer starts first when PX4 would be up first
    (TCP: it retries until accepted; UDP bind: it waits for the first datagram); when the
    plant listens on UDP, the peer starts once the plant says it is waiting."""
    peer = PX4Peer(peer_config)
    plant: Plant | None = None
    try:
        if peer_config.transport != "udp-out":
            peer.start()
        plant = Plant(connection, *plant_args)
        if peer_config.transport == "udp-out":
            plant.wait_ready()
            peer.start()
        report = plant.finish()
        peer.stop()
        record = peer.join()
        return Flight(report, record, plant.stderr.text())
    finally:
        peer.stop()
        if plant is not None:
            plant.close()


def sitl(port: int, transport: str = "tcp", **kw) -> PeerConfig:
    return PeerConfig(port=port, transport=transport, init_s=INIT_S, scenario=SCENARIO, **kw)


def print_startup(name: str, flight: Flight) -> None:
    p = flight.peer
    print(f"{name}: first HIL_SENSOR {p.startup_s:.3f} s after connecting (time_usec "
          f"{p.first_sensor_usec}); plant: first sensor after "
          f"{flight.plant.get('first_sensor_after_s')} s, first controls after "
          f"{flight.plant.get('first_controls_after_s')} s")


# --- what every lockstep flight must show ----------------------------------------------------
def check_clock(flight: Flight, over_tcp: bool) -> None:
    peer, plant = flight.peer, flight.plant
    assert peer.first_sensor_usec is not None and peer.first_sensor_usec > 0
    if over_tcp:  # nothing is lost: the peer sees the plant's very first sample
        assert peer.first_sensor_usec == IMU_PERIOD_US
        assert set(peer.deltas) == {IMU_PERIOD_US}, peer.deltas
    assert peer.zero_clock == 0
    assert peer.backwards == [], f"the clock went back: {peer.backwards[:5]}"
    # the plant may offer a sample again after a second without an answer, never go back
    assert len(peer.repeats) == plant.get("resent_samples", 0)
    assert peer.other_ids == 0


def check_controls_waited_for_the_clock(flight: Flight) -> None:
    """No controls before the first sensor, none at clock 0, none during the peer's start-up:
    the plant freewheeled through it."""
    peer, plant = flight.peer, flight.plant
    assert peer.controls_before_first_sensor == 0
    assert peer.controls, "the peer never sent HIL_ACTUATOR_CONTROLS"
    first_time = peer.controls[0][0]
    assert first_time >= peer.first_sensor_usec + INIT_S * 1e6
    assert all(t > 0 and t == clock for t, clock, _, _ in peer.controls)
    assert all(mode in (1, 129) and flags == 1 for _, _, mode, flags in peer.controls)
    assert plant["freewheel_steps"] >= round(INIT_S * 1e6 / IMU_PERIOD_US)


def check_lockstep_report(flight: Flight, duration_s: float) -> None:
    plant = flight.plant
    assert plant["lockstep"] is True, plant
    assert isinstance(plant["lockstep_reason"], str) and plant["lockstep_reason"]
    assert plant["stopped_because"] == "duration"
    assert plant["sim_time_s"] == pytest.approx(duration_s)
    assert plant["steps"] == round(duration_s * 1e6 / IMU_PERIOD_US)
    assert plant["armed_s"] > 0


def check_ground_truth_rate(flight: Flight, duration_s: float) -> None:
    """PX4 asks for HIL_STATE_QUATERNION every 5000 us; the plant acknowledges and sends it
    at 200 per simulated second."""
    peer, plant = flight.peer, flight.plant
    assert (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED) in peer.acks, \
        peer.acks
    assert peer.state_rate_hz() == pytest.approx(200.0, rel=0.02)
    assert len(peer.states) >= 0.95 * 200 * duration_s
    assert plant["state_messages"] == pytest.approx(len(peer.states), abs=5)
    assert plant["state_rate_hz"] == pytest.approx(200.0)


def check_hover(flight: Flight, after_s: float) -> None:
    """Level at the take-off altitude above its start point, by the simulator's truth."""
    truth = flight.peer.truth()
    hover = truth.t_s > after_s
    assert hover.sum() > 0
    assert np.all(np.abs(truth.roll_deg[hover]) < 2.0)
    assert np.all(np.abs(truth.pitch_deg[hover]) < 2.0)
    assert np.all(np.abs(truth.altitude_m[hover] - 2.5) < 0.5)
    assert np.hypot(truth.north_m[hover], truth.east_m[hover]).max() < 1.0


# --- PX4 SITL over TCP ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def tcp_flights() -> tuple[Flight, Flight]:
    flights = []
    for duration in ("60", str(SECOND_RUN_S)):  # the second, shorter, for determinism
        port = free_tcp_port()
        flights.append(fly(f"tcpin:127.0.0.1:{port}", sitl(port), "--seed", "5",
                           "--duration", duration, *FAST))
    for n, flight in enumerate(flights, 1):
        print_startup(f"TCP run {n}", flight)
    return flights[0], flights[1]


def test_sitl_over_tcp_the_clock_starts_above_zero_and_only_increases(tcp_flights):
    flight = tcp_flights[0]
    check_clock(flight, over_tcp=True)
    check_controls_waited_for_the_clock(flight)
    check_lockstep_report(flight, 60.0)
    # the peer's one HEARTBEAT and its request were taken; the plant's heartbeats came too
    assert flight.peer.heartbeats_sent == 1
    assert flight.peer.heartbeats[(mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID)] > 0


def test_sitl_over_tcp_gets_the_ground_truth_it_asks_for(tcp_flights):
    check_ground_truth_rate(tcp_flights[0], 60.0)


def test_sitl_over_tcp_hovers_60_s_and_the_roll_step_settles(tcp_flights):
    flight = tcp_flights[0]
    peer = flight.peer
    truth = peer.truth()
    step_at = peer.first_step_s(SCENARIO)
    assert step_at is not None, peer.announcements
    window = (truth.t_s > step_at - 0.5) & (truth.t_s < step_at + 4.5)
    m = step_metrics(truth.t_s[window], truth.roll_deg[window], step_at, 0.0, 5.0)
    assert m.steady_state_error < 0.25  # 5% of the step
    assert m.settling_time_s is not None and m.settling_time_s < 3.0
    hover_from = step_at + 10.0
    assert truth.t_s[-1] - hover_from > 30.0  # at least 30 s of hover after the manoeuvre
    check_hover(flight, hover_from)
    assert flight.plant["max_altitude_m"] == pytest.approx(truth.altitude_m.max(), abs=0.1)


def test_sitl_lockstep_makes_two_runs_identical(tcp_flights):
    a, b = tcp_flights
    # the peer's view of the truth over the shorter run, from well after connecting (the
    # rate request lands while the plant freewheels in real time): the same, bit for bit
    sa, sb = np.array(a.peer.states), np.array(b.peer.states)
    span = (1e6, (SECOND_RUN_S - 1.0) * 1e6)

    def within(states: np.ndarray) -> np.ndarray:
        return states[(states[:, 0] >= span[0]) & (states[:, 0] <= span[1])]

    assert within(sb).shape[0] > 100
    np.testing.assert_array_equal(within(sa), within(sb))
    said_a = [(t, text) for t, text in a.peer.announcements if t <= span[1] * 1e-6]
    said_b = [(t, text) for t, text in b.peer.announcements if t <= span[1] * 1e-6]
    assert said_a == said_b and said_b


# --- PX4 SITL over UDP ----------------------------------------------------------------------
@pytest.mark.parametrize("plant_kind, peer_transport", [("udpout", "udp-bind"),
                                                         ("udpin", "udp-out")])
def test_sitl_over_udp_either_side_listening(plant_kind, peer_transport):
    port = free_udp_port()
    flight = fly(f"{plant_kind}:127.0.0.1:{port}", sitl(port, peer_transport),
                 "--seed", "5", "--duration", "20", *FAST)
    print_startup(f"UDP {plant_kind} / peer {peer_transport}", flight)
    check_clock(flight, over_tcp=False)
    check_controls_waited_for_the_clock(flight)
    check_lockstep_report(flight, 20.0)
    check_ground_truth_rate(flight, 20.0)
    took_off = flight.peer.armed_at_s
    assert took_off is not None
    assert flight.plant["max_altitude_m"] > 2.0
    if peer_transport == "udp-out":  # heard once the plant listened, then never again
        assert flight.peer.heartbeats_sent >= 1


def test_sitl_udp_out_repeats_its_heartbeat_until_the_plant_listens():
    """The peer speaks first to a plant that is not listening yet: what it sent before is
    lost, so it says it again until the first HIL_SENSOR, and the flight goes ahead."""
    port = free_udp_port()
    peer = PX4Peer(sitl(port, "udp-out"))
    plant: Plant | None = None
    try:
        peer.start()
        plant = Plant(f"udpin:127.0.0.1:{port}", "--seed", "5", "--duration", "3", *FAST)
        report = plant.finish()
        peer.stop()
        record = peer.join()
    finally:
        peer.stop()
        if plant is not None:
            plant.close()
    print(f"udp-out before the plant: {record.heartbeats_sent} HEARTBEATs until the first "
          f"HIL_SENSOR")
    assert report["lockstep"] is True and report["stopped_because"] == "duration"
    assert record.first_sensor_usec is not None and record.first_sensor_usec > 0
    assert record.backwards == [] and record.controls


def test_sitl_built_without_lockstep_runs_in_real_time():
    """PX4 SITL built without the lockstep scheduler sends ``flags = 0``: no lockstep."""
    port = free_tcp_port()
    flight = fly(f"tcpin:127.0.0.1:{port}", sitl(port, lockstep_build=False),
                 "--seed", "5", "--duration", "3")
    assert flight.plant["lockstep"] is False, flight.plant
    assert flight.plant["lockstep_reason"]
    assert flight.plant["stopped_because"] == "duration"
    assert flight.peer.controls and all(flags == 0 for *_, flags in flight.peer.controls)


# --- a HITL board ---------------------------------------------------------------------------
def test_hitl_board_runs_in_real_time():
    """A real board: HIL mode flag in ``mode``, a motor bitmap in ``flags`` (bit 0 set), its
    own clock in ``time_usec``, at its own pace: the plant must not take bit 0 for lockstep."""
    port = free_udp_port()
    config = PeerConfig(port=port, transport="udp-out", hitl=True, scenario=SCENARIO,
                        arm_after_s=1.0)
    flight = fly(f"udpin:127.0.0.1:{port}", config, "--seed", "5", "--duration", "4")
    plant, peer = flight.plant, flight.peer
    print_startup("HITL", flight)
    assert plant["lockstep"] is False, plant
    assert "HIL" in plant["lockstep_reason"], plant["lockstep_reason"]
    assert plant["stopped_because"] == "duration"
    assert plant["sim_time_s"] == pytest.approx(4.0)
    assert peer.controls
    assert motor_bitmap(config.airframe) == 0b1111  # ALIV3: outputs 1-4 are motors
    assert all(flags == 0b1111 and mode & MODE_FLAG_HIL for _, _, mode, flags in peer.controls)
    # stamped with the board's own clock, which only goes on (not the samples' time)
    stamps = [t for t, _, _, _ in peer.controls]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    assert peer.first_sensor_usec is not None and peer.first_sensor_usec > 0
    assert peer.states == []  # a board asks for no ground truth, and none came
    assert plant["armed_s"] > 0  # the armed bit counts among the board's other mode bits


# --- a board restart --------------------------------------------------------------------------
def test_a_board_restart_over_tcp_starts_a_second_run():
    """PX4 hangs up mid-run and a new PX4 connects: the run ends "board disconnected", and
    the next is a new run from a reset vehicle."""
    port = free_tcp_port()
    first = PX4Peer(sitl(port, hang_up_at_s=3.0))
    second = PX4Peer(sitl(port))
    plant: Plant | None = None
    try:
        first.start()
        plant = Plant(f"tcpin:127.0.0.1:{port}", "--seed", "5", "--duration", "6",
                      "--runs", "2", *FAST)
        record_1 = first.join(PLANT_EXIT_S)
        assert record_1.ended_because == "hung up"
        second.start()
        report = plant.finish()
        second.stop()
        record_2 = second.join()
    finally:
        first.stop()
        second.stop()
        if plant is not None:
            plant.close()
    runs = report["runs"]
    assert len(runs) == 2, runs
    assert runs[0]["stopped_because"] == "board disconnected"
    assert runs[0]["sim_time_s"] == pytest.approx(3.0, abs=0.1)
    assert runs[1]["stopped_because"] == "duration"
    assert runs[1]["sim_time_s"] == pytest.approx(6.0)
    assert runs[1]["lockstep"] is True
    # the new PX4 gets a new clock from the start, and it only increases
    assert record_2.first_sensor_usec == IMU_PERIOD_US
    assert record_2.backwards == []
    assert record_2.controls and record_2.controls_before_first_sensor == 0
