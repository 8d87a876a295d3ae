"""The ground station and ``aliv params`` against the real simulated vehicle (aliv sim),
paced in real time in a thread of this process (``realtime``).

The vehicle shares the GIL with the station here, so nothing is judged by the wall clock:
rates are counted on the vehicle's own time stamps.
"""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from aliv.main import main
from groundstation.autopilot.endpoint import SimSettings, build_simulation
from groundstation.link.connection import RATE_PROFILES, LinkConfig
from groundstation.link.protocol import free_udp_port
from groundstation.station import GroundStation, StationConfig
from tests.helpers import wait_for

pytestmark = [pytest.mark.realtime, pytest.mark.usefixtures("no_threads_left")]


@pytest.fixture
def sim():
    port = free_udp_port()
    endpoint = build_simulation(SimSettings(connect=f"udpout:127.0.0.1:{port}"))
    stop = threading.Event()
    thread = threading.Thread(target=endpoint.run, kwargs={"speed": 1.0, "stop": stop})
    thread.start()
    yield port
    stop.set()
    thread.join()
    endpoint.close()


def test_monitor_and_params_on_the_simulated_vehicle(sim, capsys):
    port = sim
    # asked for the USB profile: the raw IMU at 250 Hz (by default nothing is asked)
    station = GroundStation(StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{port}",
                                                          rates_hz=RATE_PROFILES["usb"])))
    try:
        def estimated() -> bool:
            buf = station.buffer(1, "ground_estimate_full")
            return buf is not None and buf.total > 400

        wait_for("400 samples of the ground's own estimate", estimated, 120.0,
                 step=lambda: station.poll(0.05))
        status = station.status()["vehicles"][1]
        assert status["mode"].startswith("AUTO") and not status["armed"]
        # the station asked for HIGHRES_IMU at 250 Hz: the vehicle's own time stamps say so
        t_boot = station.buffer(1, "imu").all()["t_boot_s"][-300:]
        assert np.median(np.diff(t_boot)) == pytest.approx(0.004, abs=1e-6)
        onboard, ground = status["attitude"], status["ground_attitude"]["full"]
        assert abs(onboard["roll"] - ground["roll"]) < 0.05
        assert abs(onboard["pitch"] - ground["pitch"]) < 0.05
        assert station.summary()["bad_frames"] == 0
    finally:
        station.close()

    link = f"udpin:127.0.0.1:{port}"
    # the command's own timeouts: generous, the vehicle answers at once
    assert main(["params", link, "get", "MIS_TAKEOFF_ALT", "--json", "--timeout", "30"]) == 0
    assert json.loads(capsys.readouterr().out)["value"] == pytest.approx(2.5)
    assert main(["params", link, "set", "MIS_TAKEOFF_ALT", "3", "--timeout", "30"]) == 0
    assert "-> 3" in capsys.readouterr().out
    assert main(["params", link, "set", "MIS_TAKEOFF_ALT", "1000", "--timeout", "30"]) == 1
    assert "kept 3" in capsys.readouterr().out  # out of range: the vehicle refused it
    assert main(["params", link, "list", "--json", "--timeout", "60"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert listed["params"]["MIS_TAKEOFF_ALT"] == pytest.approx(3.0)
    assert listed["count"] > 30
