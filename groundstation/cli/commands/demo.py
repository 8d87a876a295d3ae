"""``aliv demo``: the simulated ALIV3 flying the seed's manoeuvres, monitored, recorded, and shown
in the browser.

Three parts on one machine:

* the vehicle: ``aliv sim --scenario demo`` in a child process (its own interpreter: the
  plant, estimators and LQR run at 250 Hz without sharing the GIL with the ground station),
  sending to a loopback UDP port;
* the ground station listening there (``udpin:127.0.0.1:PORT``), recording to ``./recordings``
  unless ``--no-record``;
* the browser view (:mod:`web.view`) on http://127.0.0.1:8080 (``--port``, ``--host``).

``--duration S`` ends it after S seconds; Ctrl-C or SIGTERM end it cleanly: the station stops,
the recording is closed, the view and the vehicle are stopped.
"""

from __future__ import annotations

import argparse
import math
import signal
import socket
import subprocess
import sys

from groundstation.cli.commands.common import (
    add_airframe_option,
    add_view_options,
    airframe_from_args,
)
from groundstation.cli.commands.monitor import LineView, open_station, view_config
from groundstation.link.connection import LinkConfig
from groundstation.station import GroundStation, StationConfig
from groundstation.telemetry import TelemetryConfig

#: The vehicle outlives a --duration by this much at most, should we die without stopping it.
SIM_GRACE_S = 30.0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the simulated ALIV3 flying the seed's manoeuvres, "
                       "monitored, recorded and shown in the browser",
                       description="Fly the simulated ALIV3 through the seed's manoeuvres in a "
                                   "loop, monitor and record it, and show it in the browser.")
    add_view_options(p)
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    rec = p.add_mutually_exclusive_group()
    rec.add_argument("--record", metavar="DIR", default="recordings",
                     help="recording folder (default: ./recordings)")
    rec.add_argument("--no-record", action="store_true", help="record nothing")
    add_airframe_option(p)
    p.set_defaults(run=run)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Linux: the vehicle gets SIGTERM if the demo dies without stopping it."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def start_vehicle(args: argparse.Namespace, port: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "groundstation.cli.main", "sim", "--scenario", "demo",
           "--seed", str(args.seed), "--connect", f"udpout:127.0.0.1:{port}", "--quiet"]
    if args.airframe:
        cmd += ["--airframe", str(args.airframe)]
    if args.duration is not None:
        cmd += ["--duration", f"{args.duration + SIM_GRACE_S:g}"]
    # its own session: Ctrl-C reaches the demo only, which stops the vehicle last
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, start_new_session=True,
                            preexec_fn=_die_with_parent if sys.platform == "linux" else None)


def stop_vehicle(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()  # aliv sim stops cleanly on SIGTERM
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration {args.duration}: expected a positive number of seconds")
    from web.server import check_host
    from web.view import LiveView

    airframe = airframe_from_args(args)
    check_host(args.host)
    view_settings = view_config(args, airframe)
    port = free_udp_port()
    config = StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{port}"),
                           telemetry=TelemetryConfig(output_mapping=airframe.output_mapping))
    station = open_station(config, args)
    vehicle = None
    view = None
    previous = signal.signal(signal.SIGTERM, lambda *_: station.stop())
    try:
        vehicle = start_vehicle(args, port)
        sys.stdout.write(f"aliv demo: the simulated ALIV3 (aliv sim --scenario demo --seed "
                         f"{args.seed}) sends to udpin:127.0.0.1:{port}\n")
        view = LiveView(station, view_settings, stream=sys.stdout, what="aliv demo")
        lines = LineView(sys.stdout, period_s=5.0)

        def tick(st: GroundStation) -> None:
            view.update(st)
            lines.update(st)
            if vehicle.poll() is not None:  # the vehicle died: nothing left to show
                sys.stderr.write(f"aliv demo: the simulated vehicle stopped (exit "
                                 f"{vehicle.returncode})\n")
                st.stop()

        station.run(args.duration, on_tick=tick)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        try:
            station.close()  # the recording is closed first: nothing recorded is lost
        finally:
            if view is not None:
                view.close()
            if vehicle is not None:
                stop_vehicle(vehicle)
    for path in station.recording:
        sys.stdout.write(f"aliv demo: recorded {path}\n")
    failed = vehicle is not None and vehicle.returncode not in (0, -signal.SIGTERM)
    return 1 if failed else 0
