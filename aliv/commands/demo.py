"""``aliv demo``: the simulated ALIV3 flying the seed's manoeuvres, monitored, recorded, and shown
in the browser.

Three parts on one machine:

* the vehicle: ``aliv sim --scenario demo --truth`` in a child process (its own interpreter: the
  plant, estimators and LQR run at 250 Hz without sharing the GIL with the ground station),
  sending to a loopback UDP port;
* the ground station listening there (``udpin:127.0.0.1:PORT``), recording to ``./recordings``
  unless ``--no-record``;
* the browser view (:mod:`web.view`) on http://127.0.0.1:8080 (``--port``, ``--host``).

``--duration S`` ends it once the vehicle has flown S seconds since its first frame, by its own
clock (ATTITUDE's time_boot_ms), so the recording holds at least S seconds of its telemetry
however long it took to start (below) or however busy the machine is; Ctrl-C or SIGTERM end
it cleanly: the station stops, the recording is closed, the view and the vehicle are stopped.

Until the vehicle sends, the terminal and the page say what it is doing. On a fresh clone
whose numba cache was never filled (``scripts/in-venv`` fills it:
:mod:`aliv.commands.warmup`), ``aliv sim`` compiles its model's kernels before
its first frame, which takes about half a minute on a small machine; with the cache, a few
seconds.
"""

from __future__ import annotations

import argparse
import math
import signal
import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, TextIO

from aliv.commands import warmup
from aliv.commands.common import (
    add_airframe_option,
    add_view_options,
    airframe_from_args,
)
from aliv.commands.monitor import LineView, open_station, vehicle_time, view_config

if TYPE_CHECKING:  # the run imports the station: --help waits for none of it
    from groundstation.station import GroundStation
    from web.live_panel import Status
    from web.live_station import LiveStation
    from web.view import LiveView, ViewConfig

#: The vehicle outlives a --duration by this much at most, should we die without stopping it.
SIM_GRACE_S = 30.0
#: While the vehicle starts, the terminal hears how it goes this often.
STARTING_LINE_PERIOD_S = 5.0
#: A vehicle that has sent nothing after this long (compiling included) is not coming.
START_TIMEOUT_S = 600.0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo", description="Fly the simulated ALIV3 through the seed's manoeuvres in a "
                    "loop, monitor and record it, and show it in the browser.")
    add_view_options(p)
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop once the vehicle has flown S seconds of simulated time (its own "
                        "clock, from its first frame; not wall time: its start and a busy "
                        "machine do not count)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    rec = p.add_mutually_exclusive_group()
    rec.add_argument("--record", metavar="DIR", default="recordings",
                     help="recording folder (default: ./recordings)")
    rec.add_argument("--no-record", action="store_true", help="record nothing")
    add_airframe_option(p)
    p.set_defaults(run=run)


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Linux: the vehicle gets SIGTERM if the demo dies without stopping it."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def start_vehicle(args: argparse.Namespace, port: int) -> subprocess.Popen:
    # --truth: the recording carries the simulator's truth, which `aliv estimate` compares
    # the estimators with (aliv sim sends none by default, as PX4)
    cmd = [sys.executable, "-m", "aliv.main", "sim", "--scenario", "demo",
           "--seed", str(args.seed), "--connect", f"udpout:127.0.0.1:{port}", "--truth",
           "--quiet"]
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


class VehicleStart:
    """What the demo tells the user until the vehicle's first frame, and when that came.

    ``compiling``: the numba cache of the current sources is not complete (no warm-up ran
    for them), so the vehicle compiles its model first, for about ``about_s``.
    """

    def __init__(self, clock: Callable[[], float], compiling: bool, about_s: float) -> None:
        self.clock = clock
        self.started = clock()
        self.compiling = compiling
        self.about_s = about_s
        self.first_frame: float | None = None  # station time of the vehicle's first frame
        self._next_line = self.started + STARTING_LINE_PERIOD_S

    def describe(self) -> str:
        what = "starting the simulated vehicle"
        if self.compiling:
            what += f": compiling its model, first run only, about {self.about_s:.0f} s"
        return what

    def waiting(self) -> str | None:
        """The page's line while the vehicle is not yet sending (None once it is)."""
        if self.first_frame is not None:
            return None
        return f"{self.describe()} ({self.clock() - self.started:.0f} s so far)"

    def update(self, station: GroundStation, out: TextIO) -> bool:
        """Note the first frame (True on the tick it came); a line on ``out`` every
        :data:`STARTING_LINE_PERIOD_S` until then."""
        if self.first_frame is not None:
            return False
        now = self.clock()
        if station.vehicle_ids():
            self.first_frame = now
            out.write(f"aliv demo: the simulated vehicle is sending (after "
                      f"{now - self.started:.1f} s)\n")
            out.flush()
            return True
        if now >= self._next_line:
            self._next_line = now + STARTING_LINE_PERIOD_S
            out.write(f"aliv demo: still {self.describe()} ({now - self.started:.0f} s so "
                      "far)\n")
            out.flush()
        return False


def demo_view(station: GroundStation, settings: ViewConfig, start: VehicleStart,
              stream: TextIO) -> LiveView:
    """The live view (:class:`web.view.LiveView`), whose status says what the vehicle is
    doing until it sends (web.view is imported here: every other command goes without it)."""
    from web.view import LiveView

    class DemoView(LiveView):
        def status(self, station: LiveStation) -> Status:
            status = super().status(station)
            waiting = start.waiting()
            return status if waiting is None else replace(status, waiting=waiting)

    return DemoView(station, settings, stream=stream, what="aliv demo")


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration {args.duration}: expected a positive number of seconds")
    from flightdata.telemetry import TelemetryConfig
    from groundstation.link.connection import RATE_PROFILES, LinkConfig
    from groundstation.link.protocol import free_udp_port
    from groundstation.station import StationConfig
    from web.server import check_host

    airframe = airframe_from_args(args)
    check_host(args.host)
    view_settings = view_config(args, airframe)
    port = free_udp_port()
    config = StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{port}",
                                           rates_hz=RATE_PROFILES["usb"]),
                           telemetry=TelemetryConfig(output_mapping=airframe.output_mapping),
                           # a simulated vehicle's few hundred messages a second: its
                           # recording has the decoded JSON channels too, for Foxglove
                           record_messages=True)
    station = open_station(config, args)
    vehicle = None
    view = None
    silent = False  # the vehicle never sent anything
    previous = signal.signal(signal.SIGTERM, lambda *_: station.stop())
    try:
        vehicle = start_vehicle(args, port)
        start = VehicleStart(lambda: station.clock() * 1e-9, not warmup.is_warm(),
                             warmup.expected_seconds("vehicle"))
        sys.stdout.write(f"aliv demo: the simulated ALIV3 (aliv sim --scenario demo --seed "
                         f"{args.seed}) sends to udpin:127.0.0.1:{port}\n")
        view = demo_view(station, view_settings, start, sys.stdout)
        sys.stdout.write(f"aliv demo: {start.describe()}\n")
        sys.stdout.flush()
        lines: LineView | None = None  # the status lines, once there is something to say
        flown_from: float | None = None  # the vehicle's clock at its first ATTITUDE

        def tick(st: GroundStation) -> None:
            nonlocal lines, flown_from, silent
            if start.update(st, sys.stdout):
                lines = LineView(sys.stdout, period_s=5.0)
                if args.duration is not None:
                    sys.stdout.write(f"aliv demo: stopping after {args.duration:g} s of its "
                                     "flight\n")
            view.update(st)
            if lines is not None:
                lines.update(st)
                if args.duration is not None:
                    now = vehicle_time(st)
                    if flown_from is None:
                        flown_from = now
                    elif now is not None and now - flown_from >= args.duration:
                        st.stop()
                    # a vehicle that stalls or goes quiet ends it too, in the wall's time
                    if start.clock() - start.first_frame > args.duration + SIM_GRACE_S:
                        st.stop()
            if vehicle.poll() is not None:  # the vehicle died: nothing left to show
                sys.stderr.write(f"aliv demo: the simulated vehicle stopped (exit "
                                 f"{vehicle.returncode})\n")
                st.stop()
            elif start.first_frame is None and start.clock() - start.started > START_TIMEOUT_S:
                silent = True
                sys.stderr.write(f"aliv demo: error: the simulated vehicle sent nothing in "
                                 f"{START_TIMEOUT_S:.0f} s\n")
                st.stop()

        station.run(None, on_tick=tick)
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
    failed = silent or (vehicle is not None and vehicle.returncode not in (0, -signal.SIGTERM))
    return 1 if failed else 0
