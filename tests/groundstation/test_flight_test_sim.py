"""``aliv flight-test`` against aliv's own simulated PX4 (``aliv sim``), which speaks PX4's
MAVLink (commands, modes, offboard setpoints): the flight test's sequence and its lost-link
end without a PX4 SITL (``test_px4_sitl.py`` flies the real one).

The simulated vehicle flies aliv's LQR, not PX4's controllers, so the figures are the LQR's;
what is checked is that the sequence runs through and reads them, and that a vehicle that
vanishes in the air ends the test with one line and exit 1.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.link.protocol import free_udp_port
from tests.helpers import OutputLines

pytestmark = pytest.mark.realtime
ALIV = str(Path(sys.executable).with_name("aliv"))
FLIGHT_S = 300.0  # ends a hung test; never a measurement


def _sim(api_port: int) -> subprocess.Popen:
    return subprocess.Popen(
        [ALIV, "sim", "--connect", f"udpout:127.0.0.1:{free_udp_port()}", "--api",
         f"udpout:127.0.0.1:{api_port}", "--speed", "4", "--seed", "2"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_a_roll_step_on_the_simulated_px4():
    port = free_udp_port()
    sim = _sim(port)
    try:
        done = subprocess.run([ALIV, "flight-test", f"udpin:127.0.0.1:{port}", "--scenario",
                               "att-step-roll", "--yes", "--json"], capture_output=True,
                              text=True, timeout=FLIGHT_S)
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=60)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["completed"] and result["sysid"] is not None
    assert [p["name"] for p in result["phases"]] == ["ready", "arm", "takeoff", "hover",
                                                     "att-step-roll", "stop", "land", "disarm"]
    roll = result["signals"]["roll_deg"]
    assert roll["step"] == 5.0 and roll["settling_time_s"] is not None
    assert result["figures"]["max_abs_roll_deg"] == pytest.approx(5.0, abs=1.0)
    assert result["hover_thrust"] is not None


def test_a_vehicle_lost_in_the_air_ends_the_test_with_one_line():
    port = free_udp_port()
    sim = _sim(port)
    test = subprocess.Popen([ALIV, "flight-test", f"udpin:127.0.0.1:{port}", "--scenario",
                             "hover", "--yes", "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    err, out = OutputLines(test.stderr), OutputLines(test.stdout)
    try:
        err.wait_for("offboard: holding", FLIGHT_S)
        sim.kill()
        test.wait(timeout=FLIGHT_S)
    finally:
        sim.kill()
        sim.wait(timeout=60)
        if test.poll() is None:
            test.kill()
    assert test.returncode == 1
    result = json.loads(out.text())
    assert not result["completed"]
    assert result["stopped_because"].startswith("lost the link to the vehicle")
    lines = err.text()
    assert "telling the vehicle to land" in lines
    assert lines.strip().splitlines()[-1] == f"aliv flight-test: {result['stopped_because']}"
