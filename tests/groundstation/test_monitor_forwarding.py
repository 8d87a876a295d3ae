"""``aliv monitor --out``: MAVSDK shares the vehicle through the ground station, as a
QGroundControl would through MAVProxy's ``--out``. The vehicle is aliv's simulated PX4 (in a
thread, so the test can see its controller); the monitor is a real process; MAVSDK is the
real client library. Commands from the forwarded peer reach the vehicle, and the monitor asks
the vehicle for no stream rates.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from groundstation.autopilot.endpoint import SimSettings, build_simulation
from groundstation.link.protocol import free_udp_port
from tests.helpers import OutputLines, wait_for

pytestmark = pytest.mark.realtime
ALIV = str(Path(sys.executable).with_name("aliv"))


def test_mavsdk_reaches_the_vehicle_through_the_monitor(tmp_path):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry

    vehicle_port, out_port = free_udp_port(), free_udp_port()
    monitor = subprocess.Popen(
        [ALIV, "monitor", f"udpin:127.0.0.1:{vehicle_port}", "--out",
         f"udpout:127.0.0.1:{out_port}", "--headless", "--json", "--record", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err = OutputLines(monitor.stderr)
    err.wait_for(r"waiting for a vehicle", timeout_s=120)
    ep = build_simulation(SimSettings(connect=f"udpout:127.0.0.1:{vehicle_port}", seed=4))
    asked_rates: list[int] = []
    on_command = ep._on_command

    def noting_commands(msg) -> None:  # what reaches the vehicle, whoever sent it
        if msg.command == 511:  # MAV_CMD_SET_MESSAGE_INTERVAL
            asked_rates.append(msg.get_srcSystem())
        on_command(msg)

    ep._on_command = noting_commands
    stop = threading.Event()
    sim = threading.Thread(target=ep.run, kwargs={"stop": stop}, daemon=True)
    sim.start()
    armed: list[bool] = []
    try:
        with Mavsdk(Configuration.create_with_component_type(
                ComponentType.GROUND_STATION)) as mavsdk:
            mavsdk.add_any_connection(f"udpin://127.0.0.1:{out_port}")
            system = mavsdk.first_autopilot(60.0)
            assert system is not None, "MAVSDK did not find the autopilot through --out"
            telemetry = Telemetry(system)  # kept: a plugin's subscriptions live with it
            telemetry.subscribe_armed(lambda x, _: armed.append(x))
            c = ep.source.controller
            assert Param(system).get_param_float("LQR_ATT_Q_PHI") == pytest.approx(
                c.params["LQR_ATT_Q_PHI"], rel=1e-6)
            wait_for("the estimator", lambda: c.estimator.ready, 60.0)
            Action(system).arm()  # MAVSDK's command, through the monitor, to the vehicle
            wait_for("the vehicle armed", lambda: c.armed, 60.0)
            wait_for("MAVSDK to see it armed", lambda: True in armed, 60.0)
        # the monitor's own fetch done (its status line), while the vehicle still answers
        err.wait_for(r" params (\d+)/\1(?![\d?])", timeout_s=120)
    finally:
        stop.set()
        sim.join(30)
        monitor.send_signal(signal.SIGINT)
        out, _ = monitor.communicate(timeout=120)
        ep.close()
    assert monitor.returncode == 0
    summary = json.loads(out)
    assert summary["forwarded_chunks"]["to_outs"] > 0 < summary["forwarded_chunks"]["from_outs"]
    assert list(summary["vehicles"]) == ["1"]
    assert summary["vehicles"]["1"]["parameters"]["complete"] is True  # fetched, as QGC does
    # nobody asked the vehicle for stream rates: not the monitor (none asked for), and
    # MAVSDK only for what it needs itself, if anything
    assert 255 not in asked_rates
