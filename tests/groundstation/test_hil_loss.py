"""HIL through a lossy link: `aliv hil` and `aliv sim --hil` in lockstep through a seeded proxy
that loses 5 % of the datagrams each way (issue 14).

A lost sample or answer is found by the resend timer (a few times the measured round trip,
never under a few milliseconds) and recovered by sending the sample again, or stepped past,
so the pair finishes its 30 simulated seconds; a run that cannot finish is a non-zero exit.
Both are real processes (``realtime``); the board timeout only ends a test whose board never
answers, it measures nothing.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from aliv.main import main
from flightdata.mavlink.dialect import mavlink
from groundstation.hil.lockstep import ResendTimer
from groundstation.link.protocol import free_udp_port
from tests.groundstation.udp_proxy import LossyUdpProxy
from tests.helpers import stop_process

ALIV = str(Path(sys.executable).with_name("aliv"))


@pytest.mark.realtime
def test_the_pair_flies_30_s_in_lockstep_through_5_percent_loss_both_ways():
    hil_port, gcs_port = free_udp_port(), free_udp_port()
    with LossyUdpProxy(hil_port, loss_to_target=0.05, loss_to_client=0.05, seed=14) as proxy:
        plant = subprocess.Popen(
            [ALIV, "hil", f"udpin:127.0.0.1:{hil_port}", "--seed", "3", "--duration", "30",
             "--speed", "inf", "--board-timeout", "300", "--json", "--quiet"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        board = subprocess.Popen(
            [ALIV, "sim", "--hil", f"udpout:127.0.0.1:{proxy.port}", "--connect",
             f"udpout:127.0.0.1:{gcs_port}", "--api", "none", "--scenario", "att-step-roll",
             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            out, err = plant.communicate(timeout=600)
        finally:
            board_err = stop_process(board)
        tally = proxy.tally
    assert plant.returncode == 0, err
    assert "Traceback" not in board_err, board_err
    report = json.loads(out)
    assert report["completed"] is True
    assert report["lockstep"] is True and report["stopped_because"] == "duration"
    assert report["steps"] == 7500 and report["sim_time_s"] == pytest.approx(30.0)
    # the proxy really lost datagrams both ways, and the plant made up for each lost step
    assert tally.to_target.dropped > 100 and tally.to_client.dropped > 100
    assert report["resent_samples"] >= 0.5 * (tally.to_target.dropped
                                              + tally.to_client.dropped) / 2
    assert report["unanswered_steps"] < report["resent_samples"]
    assert 0 < report["round_trip_ms"] <= report["resend_after_ms"] <= 1000
    # and the flight is the scenario's: the 5 degree roll step, then a hover in place
    assert 4.0 < report["max_abs_roll_deg"] < 6.5
    assert 2.0 < report["max_altitude_m"] < 3.0 and report["position_drift_m"] < 1.0


def _board_that_falls_silent(port: int, answers: int, done: threading.Event) -> None:
    """A PX4 SITL-like board on ``udpout``: a HEARTBEAT until the first sample comes (the
    plant may not listen yet), then controls stamped with each sample's time for the first
    ``answers`` samples, then nothing."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    plant = ("127.0.0.1", port)
    heard = False
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(0.1)
        while not done.is_set() and answers > 0:
            if not heard:
                sock.sendto(mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                                 mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(mav),
                            plant)
            try:
                data = sock.recv(65535)
            except (TimeoutError, ConnectionRefusedError):
                continue
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "HIL_SENSOR" and answers > 0:
                    heard, answers = True, answers - 1
                    sock.sendto(mav.hil_actuator_controls_encode(
                        msg.time_usec, [0.0] * 16, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                        1).pack(mav), plant)


@pytest.mark.realtime
def test_a_run_that_cannot_finish_is_a_stall_and_a_non_zero_exit(capsys):
    """The board answers 100 samples in lockstep and falls silent: the run ends as ``board
    silent`` before its duration, said on one line, exit 1 (``aliv hil`` run in-process)."""
    port = free_udp_port()
    done = threading.Event()
    board = threading.Thread(target=_board_that_falls_silent, args=(port, 100, done),
                             daemon=True)
    board.start()
    interrupt = signal.getsignal(signal.SIGINT)
    try:
        code = main(["hil", f"udpin:127.0.0.1:{port}", "--duration", "30", "--speed", "inf",
                     "--board-timeout", "1", "--json", "--quiet"])
    finally:
        done.set()
        board.join(10)
    # Ctrl-C is ignored only while the summary is written: a process that ran aliv hil
    # (and every process it starts after) still stops on it
    assert signal.getsignal(signal.SIGINT) is interrupt
    out, err = capsys.readouterr()
    assert code == 1, err
    assert len(err.splitlines()) == 1 and "could not finish: board silent" in err, err
    report = json.loads(out)
    assert report["completed"] is False and report["stopped_because"] == "board silent"
    assert report["lockstep"] is True and 0 < report["sim_time_s"] < 30.0


def test_the_resend_wait_follows_the_round_trip_between_its_floor_and_ceiling():
    timer = ResendTimer(floor_s=0.005, ceiling_s=1.0)
    assert timer.timeout_s == 1.0  # nothing measured yet: the ceiling
    for _ in range(50):
        timer.observe(0.0008)
    assert timer.timeout_s == 0.005  # a sub-millisecond round trip: the floor
    for _ in range(50):
        timer.observe(0.040)
    assert 0.040 < timer.timeout_s < 0.2  # a slow board: a few round trips
    assert timer.backed_off(0.6) == 1.0  # never over the ceiling
    for _ in range(50):
        timer.observe(5.0)
    assert timer.timeout_s == 1.0
