"""HIL: how soon ``aliv hil`` answers a PX4 SITL that connects, and how fast it steps.

- ``hil_px4_startup_s``: median wall time from a TCP connect to ``aliv hil tcpin:...`` (a
  fresh process, as a user starts it) to the first HIL_SENSOR, which must carry a clock above
  0. PX4 SITL connects, sends its HEARTBEAT and asks for HIL_STATE_QUATERNION, then waits for
  that sample before anything runs (issue 11: within 1 s).
- ``hil_lockstep_sim_s_per_wall_s``: simulated seconds per wall second of the plant in
  lockstep against a board that answers every sample at once with PX4 SITL's disarmed
  controls (the plant's own cost per step: model, sensors, encoding, one round trip).
"""

from __future__ import annotations

import math
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

from flightdata.mavlink.dialect import mavlink
from groundstation.hil.bridge import HilBridge, HilConfig

ALIV = str(Path(sys.executable).with_name("aliv"))
SITL_MODE = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _connect(port: int, timeout_s: float) -> socket.socket:
    """PX4's loop: try to connect every 0.5 ms until the simulator accepts."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.0005)


def _first_sensor_after_connect(timeout_s: float = 60.0) -> float:
    port = _free_tcp_port()
    plant = subprocess.Popen([ALIV, "hil", f"tcpin:127.0.0.1:{port}", "--quiet",
                              "--board-timeout", "30"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        sock = _connect(port, timeout_s)
        connected = time.monotonic()
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        sock.sendall(mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                          0, 0, 0).pack(mav))
        sock.sendall(mav.command_long_encode(
            0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 5000, 0, 0, 0, 0, 0).pack(mav))
        while time.monotonic() - connected < timeout_s:
            for msg in mav.parse_buffer(sock.recv(65536)) or []:
                if msg.get_type() == "HIL_SENSOR" and msg.id == 0:
                    if msg.time_usec <= 0:
                        raise RuntimeError("the first HIL_SENSOR has a clock at 0")
                    elapsed = time.monotonic() - connected
                    sock.close()
                    return elapsed
        raise TimeoutError("no HIL_SENSOR")
    finally:
        plant.terminate()
        plant.wait(30)


def _echo_board(port: int, stop: threading.Event) -> None:
    sock = _connect(port, 30.0)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    with sock:
        sock.settimeout(0.5)
        while not stop.is_set():
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            if not data:
                return
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "HIL_SENSOR":
                    sock.sendall(mav.hil_actuator_controls_encode(
                        msg.time_usec, [0.0] * 16, SITL_MODE, 1).pack(mav))


def _lockstep_speed(sim_s: float) -> float:
    port = _free_tcp_port()
    bridge = HilBridge(f"tcpin:127.0.0.1:{port}", HilConfig(duration_s=sim_s, speed=math.inf))
    stop = threading.Event()
    board = threading.Thread(target=_echo_board, args=(port, stop), daemon=True)
    board.start()
    t0 = time.perf_counter()
    report = bridge.run()
    wall = time.perf_counter() - t0
    stop.set()
    board.join(5)
    if not report.lockstep or report.stopped_because != "duration":
        raise RuntimeError(f"the lockstep run did not complete: {report.as_dict()}")
    return report.sim_time_s / wall


def run(quick: bool = False) -> dict[str, float]:
    startups = [_first_sensor_after_connect() for _ in range(3 if quick else 5)]
    return {
        "hil_px4_startup_s": round(statistics.median(startups), 4),
        "hil_px4_startup_max_s": round(max(startups), 4),
        "hil_lockstep_sim_s_per_wall_s": round(_lockstep_speed(5.0 if quick else 20.0), 2),
    }
