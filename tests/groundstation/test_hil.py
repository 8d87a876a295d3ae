"""HIL end to end: `aliv sim --hil` (the board half, a real process) and the HIL bridge.

The bridge is the plant for the board; in lockstep the pair runs faster than real time and
the same seed gives the same trajectory. The board is a real process paced by the bridge
(``realtime``): the board timeout only ends a test whose board never answers (on a machine
whose numba cache is empty the board compiles its model first).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.model.state import PHI, THETA, X_POS, Y_POS, Z_POS
from analysis.simulation.step_metrics import step_metrics
from groundstation.hil.bridge import HilBridge, HilConfig
from groundstation.link.protocol import free_udp_port
from tests.helpers import stop_process

pytestmark = pytest.mark.realtime
ALIV = str(Path(sys.executable).with_name("aliv"))


def fly_pair(seed: int, duration_s: float) -> tuple[HilBridge, dict]:
    """The issue's direction: the board (``aliv sim --hil udpout``) speaks first, with a
    HEARTBEAT once it is ready, and the plant (``udpin``) answers; so the board sees every
    sample, whenever it started, and a seed gives one flight."""
    hil_port, gcs_port = free_udp_port(), free_udp_port()
    bridge = HilBridge(f"udpin:127.0.0.1:{hil_port}",
                       HilConfig(seed=seed, duration_s=duration_s, keep_trajectory=True,
                                 board_timeout_s=300.0, speed=math.inf,
                                 # aliv's board answers a resent sample again, so a sample
                                 # is never stepped on unanswered: a stalled machine waits
                                 step_on_after_s=60.0))
    board = subprocess.Popen(
        [ALIV, "sim", "--hil", f"udpout:127.0.0.1:{hil_port}",
         "--connect", f"udpout:127.0.0.1:{gcs_port}", "--scenario", "att-step-roll",
         "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        report = bridge.run()
    finally:
        err = stop_process(board)
    assert "Traceback" not in err, err
    report_json = report.as_dict()
    assert report_json["unanswered_steps"] == 0, report_json  # the lockstep held throughout
    return bridge, report_json


@pytest.fixture(scope="module")
def hil_flights() -> tuple[tuple[HilBridge, dict], tuple[HilBridge, dict]]:
    # the second, shorter, for determinism: the same seed flies the same first 15 s
    return fly_pair(seed=7, duration_s=60.0), fly_pair(seed=7, duration_s=15.0)


def test_hover_holds_for_60_s_and_the_roll_step_settles(hil_flights):
    bridge, report = hil_flights[0]
    assert report["lockstep"] is True
    assert "PX4 SITL" in report["lockstep_reason"]
    assert report["stopped_because"] == "duration"
    # the plant spoke first with a running clock, and aliv's board answered its first sample
    assert report["freewheel_steps"] >= 1 and report["first_sensor_after_s"] is not None
    assert report["state_messages"] == 0  # aliv's board does not ask for the truth
    assert report["sim_time_s"] == pytest.approx(60.0)
    assert report["steps"] == 15000
    traj = np.array(bridge.trajectory)
    t, roll = traj[:, 0], np.degrees(traj[:, 1 + PHI])
    altitude = -traj[:, 1 + Z_POS]
    airborne = altitude > 2.0
    took_off_at = t[np.argmax(airborne)]
    # the board's pilot: take off, then the scenario's 5 degree roll step 1 s into it
    rolled = t[np.argmax(roll > 2.5)]
    step_time = rolled - 0.3
    window = (t > step_time - 0.5) & (t < step_time + 4.5)
    m = step_metrics(t[window], roll[window], step_time, 0.0, 5.0)
    assert m.steady_state_error < 0.25  # 5% of the step
    assert m.settling_time_s is not None and m.settling_time_s < 3.0
    # and it hovers: level, at the take-off altitude, holding position, until the end
    hover = t > max(took_off_at, step_time + 10.0)
    assert hover.sum() > 250 * 30  # at least 30 s of hover after the manoeuvre
    assert np.all(np.abs(np.degrees(traj[hover, 1 + PHI])) < 2.0)
    assert np.all(np.abs(np.degrees(traj[hover, 1 + THETA])) < 2.0)
    assert np.all(np.abs(altitude[hover] - 2.5) < 0.5)
    drift = np.hypot(traj[hover, 1 + X_POS], traj[hover, 1 + Y_POS])
    assert drift.max() < 1.0
    assert report["max_abs_roll_deg"] == pytest.approx(np.abs(roll[t > took_off_at]).max(),
                                                       abs=0.5)
    assert math.isfinite(report["position_drift_m"])


def test_lockstep_makes_two_runs_with_one_seed_identical(hil_flights):
    """The freewheel before the first controls lasts as long as the board takes to answer
    (wall time), yet the flights are identical: until it arms, the board's controls are all
    0, as PX4 SITL's are, so the vehicle rests the same whichever step they begin at. That
    holds while the board answers its first sample before its pilot arms (0.2 s of its clock):
    the board warms its kernels before it says hello, and scripts/in-venv fills the numba
    cache; a board still compiling then would arm in a world it did not control."""
    (a, _), (b, report_b) = hil_flights
    first, second = np.array(a.trajectory), np.array(b.trajectory)
    assert report_b["sim_time_s"] == pytest.approx(15.0) and second.shape[0] > 3000
    np.testing.assert_array_equal(first[:second.shape[0]], second)


def test_the_readme_direction_through_the_cli_holds_the_hover():
    """``aliv hil udpout`` started first speaks to a board that is not there yet: it
    freewheels until ``aliv sim --hil udpin`` is up and answers, then flies in lockstep."""
    hil_port, gcs_port = free_udp_port(), free_udp_port()
    plant = subprocess.Popen([ALIV, "hil", f"udpout:127.0.0.1:{hil_port}", "--seed", "5",
                              "--duration", "20", "--board-timeout", "300", "--speed", "inf",
                              "--json"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    board = subprocess.Popen(
        [ALIV, "sim", "--hil", f"udpin:127.0.0.1:{hil_port}",
         "--connect", f"udpout:127.0.0.1:{gcs_port}", "--scenario", "att-step-roll",
         "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        out, err = plant.communicate(timeout=300)
    finally:
        board_err = stop_process(board)
    assert plant.returncode == 0, err
    assert "Traceback" not in board_err, board_err
    report = json.loads(out)
    assert report["lockstep"] is True and report["stopped_because"] == "duration"
    assert report["steps"] == 5000 and len(report["runs"]) == 1
    assert report["freewheel_steps"] >= 1
    assert 4.0 < report["max_abs_roll_deg"] < 6.5  # the 5 degree step, flown
    assert report["max_abs_pitch_deg"] < 2.0 and report["position_drift_m"] < 1.0
    assert 2.0 < report["max_altitude_m"] < 3.0
    assert "first controls after" in err and "lockstep, because" in err


def test_hil_cli_a_board_that_never_answers_is_a_one_line_error():
    port = free_udp_port()
    proc = subprocess.run([ALIV, "hil", f"udpout:127.0.0.1:{port}", "--duration", "1",
                           "--board-timeout", "1", "--json", "--quiet"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    assert "HIL_ACTUATOR_CONTROLS" in proc.stderr and len(proc.stderr.splitlines()) == 1
    # with --json the error is JSON on stdout too, with the exit code (issue 26)
    error = json.loads(proc.stdout)
    assert error["exit_code"] == 2 and error["error"] in proc.stderr


@pytest.mark.parametrize("args, expected", [
    (["--runs", "0"], "--runs"), (["--board-timeout", "-1"], "--board-timeout"),
    (["--state-rate", "nan"], "--state-rate"), (["--lockstep", "maybe"], "--lockstep"),
    (["--duration", "0"], "--duration"), (["--speed", "0"], "--speed"),
])
def test_hil_cli_bad_options_are_one_line_errors(args, expected):
    proc = subprocess.run([ALIV, "hil", "udpout:127.0.0.1:9", *args], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    assert expected in proc.stderr and "Traceback" not in proc.stderr
