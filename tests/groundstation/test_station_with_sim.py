"""The ground station and ``aliv params`` against the real simulated vehicle (aliv sim)."""

from __future__ import annotations

import json
import threading
import time

import pytest

from groundstation.cli.main import main
from groundstation.link.connection import LinkConfig
from groundstation.station import GroundStation, StationConfig
from tests.groundstation.test_station import free_udp_port, no_threads_left  # noqa: F401

sim_vehicle = pytest.importorskip("groundstation.autopilot.endpoint")


@pytest.fixture
def sim():
    port = free_udp_port()
    endpoint = sim_vehicle.build_simulation(
        sim_vehicle.SimSettings(connect=f"udpout:127.0.0.1:{port}"))
    stop = threading.Event()
    thread = threading.Thread(target=endpoint.run, kwargs={"speed": 1.0, "stop": stop})
    thread.start()
    yield port
    stop.set()
    thread.join()
    endpoint.close()


def test_monitor_and_params_on_the_simulated_vehicle(sim, capsys):
    port = sim
    station = GroundStation(StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{port}")))
    try:
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            station.poll(0.05)
            est = station.latest(1, "ground_estimate_full")
            if est is not None and station.buffer(1, "ground_estimate_full").total > 400:
                break
        status = station.status()["vehicles"][1]
        assert status["mode"].startswith("AUTO") and not status["armed"]
        assert status["rates_hz"].get("HIGHRES_IMU", 0) > 150  # asked for 250 Hz
        onboard, ground = status["attitude"], status["ground_attitude"]["full"]
        assert abs(onboard["roll"] - ground["roll"]) < 0.05
        assert abs(onboard["pitch"] - ground["pitch"]) < 0.05
        assert station.summary()["bad_frames"] == 0
    finally:
        station.close()

    link = f"udpin:127.0.0.1:{port}"
    assert main(["params", link, "get", "MIS_TAKEOFF_ALT", "--json", "--timeout", "5"]) == 0
    assert json.loads(capsys.readouterr().out)["value"] == pytest.approx(2.5)
    assert main(["params", link, "set", "MIS_TAKEOFF_ALT", "3", "--timeout", "5"]) == 0
    assert "-> 3" in capsys.readouterr().out
    assert main(["params", link, "set", "MIS_TAKEOFF_ALT", "1000", "--timeout", "5"]) == 1
    assert "kept 3" in capsys.readouterr().out  # out of range: the vehicle refused it
    assert main(["params", link, "list", "--json", "--timeout", "10"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert listed["params"]["MIS_TAKEOFF_ALT"] == pytest.approx(3.0)
    assert listed["count"] > 30
