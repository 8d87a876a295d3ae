"""``aliv sim`` against real peers, as PX4 SITL is used: MAVSDK on the API link (UDP 14540's
role) while a ground station listens on the other, and MAVProxy 1.8.75 headless on the
ground-station link.

- MAVSDK (mavsdk 4, the C++ library through its ctypes binding): ``health_all_ok``, battery
  and GPS info; a 5-waypoint plan uploaded and downloaded back the same, then flown (each
  waypoint judged by the simulator's truth when the ground-station link hears
  MISSION_ITEM_REACHED); ``goto_location`` (Hold's reposition) and ``return_to_launch``
  (home, landed, disarmed). The same test, unchanged, flies PX4 SITL itself on ``aliv
  hil`` (docs/px4-conformance.md says where the two differ).
- MAVProxy, run in a pipe as a user types into it: it connects, shows a known mode (Hold,
  AUTO.LOITER: no "UNKNOWN"), fetches every parameter, uploads a mission from a QGC WPL file
  and lists it back, changes mode, and prints no "fence breach" and no FTP timeout.

Both are ``realtime``: the vehicle runs paced (faster than real time where the peer does not
mind) and the tests wait for what the peers say or for the vehicle's simulated time, never
on the wall clock; the timeouts only end a test that would hang. The simulation is seeded.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from analysis.control.flight_params import PARAMS
from analysis.model.state import X_POS, Y_POS, Z_POS
from flightdata.mavlink.dialect import px4_mode_name
from groundstation.autopilot.endpoint import SimSettings, build_simulation
from groundstation.hil.bridge import HilBridge, HilConfig
from groundstation.hil.messages import Home
from groundstation.link.protocol import free_udp_port, open_connection
from tests.helpers import ROOT, OutputLines, wait_for
from tests.px4_sitl import GROUND_LINK, SPEED, Px4, generate_airframe

pytestmark = pytest.mark.realtime

SITE = Home()
TIMEOUT_S = 120.0  # ends a test that would hang; never a measurement
#: PX4's instance for the mission (:data:`tests.px4_sitl.INSTANCES`): PX4's own defaults
MISSION_INSTANCE = 0
WAYPOINTS = [(0.0, 0.0, 4.0), (8.0, 0.0, 4.0), (8.0, 8.0, 5.0), (0.0, 8.0, 5.0),
             (0.0, 0.0, 4.0)]  # north, east (m), altitude above home (m)


def _latlon(north_m: float, east_m: float) -> tuple[float, float]:
    lat, lon, _ = SITE.to_geodetic(north_m, east_m, 0.0)
    return lat / 1e7, lon / 1e7


@dataclass
class MissionPeer:
    """What the MAVSDK test needs of the vehicle under it, whichever it is: MAVSDK's
    connection on the API link, the ground-station link to listen on, and the simulator's
    truth now (the plant's state, :mod:`analysis.model.state`'s layout)."""

    api: str
    gcs: str
    truth: Callable[[], np.ndarray]


@contextmanager
def aliv_sim(_tmp_path: Path) -> Iterator[MissionPeer]:
    """``aliv sim`` in a thread, both links on the loopback, paced at 4x (MAVSDK's timers
    are the wall clock's, and it keeps up). After the flight: the simulated PX4's own count
    of what came on which link."""
    gcs_port, api_port = free_udp_port(), free_udp_port()
    ep = build_simulation(SimSettings(connect=f"udpout:127.0.0.1:{gcs_port}",
                                      api=f"udpout:127.0.0.1:{api_port}", seed=2))
    stop = threading.Event()
    sim = threading.Thread(target=ep.run, kwargs={"speed": 4.0, "stop": stop}, daemon=True)
    sim.start()
    try:
        yield MissionPeer(f"udpin://127.0.0.1:{api_port}", f"udpin:127.0.0.1:{gcs_port}",
                          lambda: ep.source.truth.copy())
    finally:
        stop.set()
        sim.join(timeout=30.0)
        ep.close()
    assert not sim.is_alive()
    summary = ep.summary()
    assert summary["mission"]["uploads"] == 1 and summary["mission"]["downloads"] >= 1
    # every item came over the API link (an item again too, where a stalled machine kept
    # MAVSDK past the vehicle's 0.5 s before it asks again, as PX4's mission protocol does)
    assert summary["links"]["api"]["messages_received"]["MISSION_ITEM_INT"] >= len(WAYPOINTS)
    assert "MISSION_ITEM_INT" not in summary["links"]["gcs"]["messages_received"]
    assert summary["command_results"].get("MAV_RESULT_DENIED", 0) == 0


@contextmanager
def px4_sitl(tmp_path: Path) -> Iterator[MissionPeer]:
    """PX4 SITL (instance 0: API link UDP 14540, ground-station link 14550) flying the
    ALIV3 airframe on aliv's HIL bridge, which runs in a thread here so that its truth can
    be read as the flight goes. After the flight: every lockstep step was answered."""
    airframe = generate_airframe(tmp_path)
    bridge = HilBridge(f"tcpin:127.0.0.1:{4560 + MISSION_INSTANCE}",
                       HilConfig(seed=2, speed=SPEED))
    hil = threading.Thread(target=bridge.run, daemon=True)
    hil.start()
    px4 = Px4(tmp_path / "px4", airframe, MISSION_INSTANCE)
    try:
        px4.wait_ready()
        yield MissionPeer(f"udpin://127.0.0.1:{14540 + MISSION_INSTANCE}", GROUND_LINK,
                          lambda: bridge.plant.body.state.copy())
    finally:
        px4.stop()
        bridge.stop()
        hil.join(timeout=30.0)
        bridge.link.close()
    assert not hil.is_alive()
    assert bridge.report.lockstep and bridge.report.unanswered_steps == 0


PEERS = {"aliv sim": aliv_sim, "PX4 SITL": px4_sitl}


@pytest.mark.parametrize("peer", ["aliv sim", pytest.param("PX4 SITL", marks=pytest.mark.px4)])
def test_mavsdk_flies_a_mission_goes_to_a_point_and_returns(peer, tmp_path, capfd):
    """The same MAVSDK session against aliv's simulated PX4 and against PX4 itself."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
    from mavsdk.plugins.telemetry import FixType, FlightMode, Telemetry

    stop = threading.Event()
    gcs_modes: set[str] = set()
    reached: dict[int, np.ndarray] = {}  # the truth when MISSION_ITEM_REACHED was heard
    latest: dict = {}

    def wait(what, predicate, timeout_s: float = TIMEOUT_S):
        wait_for(what, predicate, timeout_s, poll_s=0.05)

    with PEERS[peer](tmp_path) as vehicle:
        gcs = open_connection(vehicle.gcs, 255, 190)

        def listen_gcs() -> None:  # the other link, at the same time
            while not stop.is_set():
                msg = gcs.recv_match(type=["HEARTBEAT", "MISSION_ITEM_REACHED"],
                                     blocking=True, timeout=0.2)
                if msg is None:
                    continue
                if msg.get_type() == "MISSION_ITEM_REACHED":
                    reached.setdefault(msg.seq, vehicle.truth())
                elif msg.get_srcComponent() == 1:
                    gcs_modes.add(px4_mode_name(msg.custom_mode))

        listener = threading.Thread(target=listen_gcs, daemon=True)
        listener.start()
        try:
            with Mavsdk(Configuration.create_with_component_type(
                    ComponentType.GROUND_STATION)) as mavsdk:
                mavsdk.add_any_connection(vehicle.api)
                system = mavsdk.first_autopilot(60.0)
                assert system is not None, "MAVSDK did not find the autopilot on the API link"
                telemetry, action, mission = Telemetry(system), Action(system), Mission(system)
                telemetry.subscribe_flight_mode(lambda x, _: latest.__setitem__("mode", x))
                telemetry.subscribe_armed(lambda x, _: latest.__setitem__("armed", x))
                telemetry.subscribe_battery(lambda x, _: latest.__setitem__("battery", x))
                telemetry.subscribe_gps_info(lambda x, _: latest.__setitem__("gps", x))
                telemetry.subscribe_home(lambda x, _: latest.__setitem__("home", x))

                # PX4 reruns its checks twice a second, and a pass can be followed by a
                # failing one early on: the health is read once both say ready
                wait("health all ok", lambda: telemetry.health_all_ok()
                     and telemetry.health().is_armable)
                health = telemetry.health()
                assert all((health.is_gyrometer_calibration_ok,
                            health.is_accelerometer_calibration_ok,
                            health.is_magnetometer_calibration_ok, health.is_local_position_ok,
                            health.is_global_position_ok, health.is_home_position_ok,
                            health.is_armable))
                wait("battery, GPS, home and mode",
                     lambda: {"battery", "gps", "home", "mode"} <= set(latest))
                battery, gps = latest["battery"], latest["gps"]
                # a full 4S pack: PX4 SITL's battery simulator says 16.2 V (BAT1_V_CHARGED
                # 4.05 V a cell), aliv sim's LiPo 16.8 V (docs/px4-conformance.md)
                assert 4 * 4.05 - 0.1 <= battery.voltage_v <= 4 * 4.2 + 0.1
                assert battery.remaining_percent == pytest.approx(100.0, abs=1.0)
                assert gps.fix_type == FixType.FIX_3D and gps.num_satellites >= 6
                assert latest["mode"] == FlightMode.HOLD  # on the ground, as PX4

                plan = MissionPlan([MissionItem(*_latlon(n, e), relative_altitude_m=alt)
                                    for n, e, alt in WAYPOINTS])
                mission.upload_mission(plan)
                back = mission.download_mission()
                assert len(back.mission_items) == len(WAYPOINTS)
                for sent, got in zip(plan.mission_items, back.mission_items, strict=True):
                    assert got.latitude_deg == pytest.approx(sent.latitude_deg, abs=1e-7)
                    assert got.longitude_deg == pytest.approx(sent.longitude_deg, abs=1e-7)
                    assert got.relative_altitude_m == pytest.approx(sent.relative_altitude_m)
                    assert got.is_fly_through == sent.is_fly_through
                    assert math.isnan(got.speed_m_s) and math.isnan(got.loiter_time_s)

                action.arm()
                mission.start_mission()  # from the ground: PX4 takes off in Mission
                wait("Mission mode", lambda: latest.get("mode") == FlightMode.MISSION)
                wait("the mission finished", mission.is_mission_finished)
                progress = mission.mission_progress()
                assert (progress.current, progress.total) == (len(WAYPOINTS), len(WAYPOINTS))
                wait("every MISSION_ITEM_REACHED", lambda: len(reached) == len(WAYPOINTS))
                assert sorted(reached) == list(range(len(WAYPOINTS)))
                for seq, (north, east, alt) in enumerate(WAYPOINTS):
                    truth = reached[seq]  # MAVSDK's acceptance radius is 1 m; the margin is
                    # the vehicle's way between the word and its hearing
                    assert math.hypot(truth[X_POS] - north, truth[Y_POS] - east) < 1.5, seq
                    assert -truth[Z_POS] == pytest.approx(alt, abs=1.0), seq
                assert latest["mode"] == FlightMode.MISSION and latest["armed"]  # holds there

                # goto_location: Hold's reposition (MAVSDK switches to Hold first)
                lat, lon = _latlon(5.0, -5.0)
                home_amsl = latest["home"].absolute_altitude_m
                action.goto_location(lat, lon, home_amsl + 6.0, float("nan"))
                wait("Hold", lambda: latest.get("mode") == FlightMode.HOLD)

                def at_goto() -> bool:
                    t = vehicle.truth()
                    return bool(np.all(np.abs(t[[X_POS, Y_POS, Z_POS]] - [5, -5, -6]) < 0.5))

                wait("the vehicle at the point", at_goto)
                action.return_to_launch()
                wait("Return", lambda: latest.get("mode") == FlightMode.RETURN_TO_LAUNCH)
                wait("landed and disarmed", lambda: latest.get("armed") is False)
                truth = vehicle.truth()
                assert math.hypot(*truth[[X_POS, Y_POS]]) < 0.5
                assert truth[Z_POS] == pytest.approx(0.0, abs=0.02)
                wait("Hold on the ground", lambda: latest.get("mode") == FlightMode.HOLD)
                for plugin in (telemetry, action, mission):
                    plugin.destroy()
                system.destroy()
        finally:
            stop.set()
            listener.join(timeout=5.0)
            gcs.close()
    # the ground-station link saw the same flight, at the same time
    assert {"AUTO.LOITER", "AUTO.MISSION", "AUTO.RTL"} <= gcs_modes
    capfd.readouterr()  # MAVSDK's own log lines


# --- MAVProxy ---------------------------------------------------------------------------------
MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent)) or \
    shutil.which("mavproxy.py")

QGC_WPL = """QGC WPL 110
0\t1\t3\t22\t0\t0\t0\t0\t{lat0:.7f}\t{lon0:.7f}\t4\t1
1\t0\t3\t16\t0.5\t1\t0\t0\t{lat1:.7f}\t{lon1:.7f}\t4\t1
2\t0\t3\t16\t0.5\t1\t0\t0\t{lat2:.7f}\t{lon2:.7f}\t5\t1
3\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1
"""


class _Console:
    """MAVProxy's console through a pipe: type a line, wait for what it prints after it."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.out = OutputLines(proc.stdout)

    def type(self, line: str) -> int:
        mark = len(self.out.lines)
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return mark

    def wait(self, pattern: str, after: int = 0, timeout_s: float = TIMEOUT_S) -> re.Match:
        regex = re.compile(pattern)

        def found():
            return next((m for line in self.out.lines[after:] if (m := regex.search(line))),
                        None)

        return wait_for(lambda: f"MAVProxy to print {pattern!r} (last: "
                        f"{self.out.lines[-4:]})", found, timeout_s, poll_s=0.05)

    def text(self) -> str:
        return "".join(self.out.lines)


def test_mavproxy_headless_connects_lists_the_mission_and_changes_mode(tmp_path):
    # a missing peer is a failure, not a skip: scripts/in-venv installs it
    assert MAVPROXY is not None, "mavproxy.py is not installed (scripts/in-venv installs " \
        "MAVProxy 1.8.75 without its GUI's dependencies)"
    port = free_udp_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT), "HOME": str(tmp_path)}
    sim = subprocess.Popen(
        [sys.executable, "-m", "aliv.main", "sim", "--connect",
         f"udpout:127.0.0.1:{port}", "--api", "none", "--seed", "3", "--speed", "2",
         "--quiet"], cwd=tmp_path, env=env, stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    points = {f"{k}{i}": v for i, (n, e) in enumerate([(0, 0), (6, 0), (6, 6)])
              for k, v in zip(("lat", "lon"), _latlon(n, e), strict=True)}
    plan = tmp_path / "plan.txt"
    plan.write_text(QGC_WPL.format(**points))
    mavproxy = subprocess.Popen(
        [MAVPROXY, "--master", f"udpin:127.0.0.1:{port}", "--no-state"], cwd=tmp_path,
        env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    console = _Console(mavproxy)
    try:
        console.wait(r"Detected vehicle 1:1")
        console.wait(r"Mode LOITER")  # PX4's Hold on the ground: a mode MAVProxy names
        console.wait(rf"Received {len(PARAMS)} parameters")  # after its FTP try was refused
        mark = console.type(f"wp load {plan}")
        console.wait(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", mark)
        mark = console.type("wp list")
        console.wait(r"Requesting 4 waypoints", mark)
        console.wait(r"^21 3 ", mark)  # the last item: NAV_LAND
        lines = [line for line in console.out.lines[mark:] if re.match(r"^(16|21|22) 3 ", line)]
        assert [line.split()[0] for line in lines[:4]] == ["22", "16", "16", "21"]
        assert f"{points['lat2']:.7f}" in lines[2]
        mark = console.type("long DO_SET_MODE 1 3 0")  # POSCTL
        console.wait(r"DO_SET_MODE: ACCEPTED", mark)
        console.wait(r"Mode POSCTL", mark)
        mark = console.type("mode 4")  # base mode AUTO alone: PX4 makes it Mission
        console.wait(r"Mode MISSION", mark)
        mark = console.type("fence list")
        console.wait(r"Requesting 0 fence items", mark)
        mark = console.type("status HEARTBEAT")
        console.wait(r"HEARTBEAT \{", mark)
    finally:
        if mavproxy.poll() is None:
            mavproxy.stdin.close()  # end of input: MAVProxy stops
            try:
                mavproxy.wait(timeout=20)
            except subprocess.TimeoutExpired:
                mavproxy.kill()
                mavproxy.wait()
        sim.send_signal(signal.SIGTERM)
        try:
            sim.wait(timeout=20)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait()
    text = console.text()
    assert "UNKNOWN" not in text
    assert "fence breach" not in text
    assert "FTP: request timed out" not in text
    assert "Operation timeout" not in text
    assert sim.returncode == 0, sim.stderr.read()
