"""``aliv replay LOG``: a flight log (ULog, tlog or our MCAP) in the browser view.

The log is read by ``replay.formats.reader.open_log`` into the flight schema's topics; the view
(:class:`web.view.ReplayView`) shows it at a cursor: the plots over the whole flight (or the
range zoomed to) with the cursor line, the events strip, and the 3D vehicle at the cursor; a
timeline slider seeks, play and pause, speed from 0.1x to 20x and steps move it. The cursor
starts where the vehicle first arms. The vehicle drawn is the ALIV3 for a log whose outputs are
the ALIV3's (or with ``--airframe``), a generic quadrotor otherwise; the title is the log's own
vehicle and firmware. It binds 127.0.0.1 unless ``--host`` says otherwise, prints its URL and
opens the default browser unless ``--no-browser``. A file that cannot be read is one line on
stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from aliv.commands.common import (
    add_airframe_option,
    add_view_options,
    airframe_from_args,
    load_flight,
)

if TYPE_CHECKING:
    from flightdata.flight import Flight


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay", description="Replay a flight log (ULog, tlog or aliv's MCAP) in the "
                    "browser: the whole flight in every plot with a cursor, "
                    "the events, the 3D vehicle at the cursor; seek, zoom, "
                    "play/pause, 0.1x-20x.")
    p.add_argument("log", metavar="LOG", help="a .ulg, .tlog or .mcap file")
    add_view_options(p)
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="initial playback speed, 0.1 to 20 (default 1)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop serving after S seconds of wall-clock time (not the log's: "
                        "the playback speed does not change it; default: until Ctrl-C)")
    add_airframe_option(p)
    p.set_defaults(run=run)


def load_replayable(path: Path) -> Flight:
    """The log as a flight with data to replay; ValueError (one line) otherwise."""
    flight = load_flight(path)
    topics = getattr(flight, "topics", None) or {}
    if not any(len(cols.get("t", ())) for cols in topics.values()):
        raise ValueError(f"{path}: the log holds no data to replay")
    return flight


def vehicle_model(flight: Flight, args: argparse.Namespace):
    """The ALIV3 (its airframe, or the user's ``--airframe``) for a log whose eight outputs
    are the ALIV3's or when ``--airframe`` is given; a generic quadrotor otherwise, its motors
    on the channels the log's PX4 parameters say (else m1..m4)."""
    from web.events import flies_aliv3, motor_channels
    from web.geometry import VehicleModel

    if args.airframe or flies_aliv3(flight.vehicle):
        return VehicleModel.from_airframe(airframe_from_args(args))
    kind = str(flight.vehicle.get("vehicle_type", "") or "quadrotor").lower()
    return VehicleModel.generic_quad(motor_channels(flight.parameters), name=kind)


def run(args: argparse.Namespace) -> int:
    from web.playback import PlaybackConfig, check_speed
    from web.server import ServerConfig, check_host
    from web.view import ReplayView, ViewConfig

    check_speed(args.speed)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration {args.duration}: expected a positive number of seconds")
    airframe_from_args(args)  # a bad --airframe is an error before the log is read
    check_host(args.host)
    path = Path(args.log)
    flight = load_replayable(path)
    config = ViewConfig(
        server=ServerConfig(host=args.host, port=args.port, open_browser=not args.no_browser),
        model=vehicle_model(flight, args), playback=PlaybackConfig(speed=args.speed))
    try:
        view = ReplayView(flight, config, stream=sys.stdout, name=path.name)
    except KeyboardInterrupt:  # Ctrl-C while the view starts
        return 0
    previous = signal.signal(signal.SIGTERM, lambda *_: view.stop())
    try:
        view.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        view.close()
    return 0
