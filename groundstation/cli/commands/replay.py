"""``aliv replay LOG``: a flight log (ULog, tlog or our MCAP) in the browser view.

The log is read by ``replay.formats.reader.open_log`` into the flight schema's topics; the view
(:class:`web.view.ReplayView`) shows it at a cursor with a timeline slider, play and pause,
speed from 0.1x to 20x and steps; the 3D and the plots follow the cursor together. It binds
127.0.0.1 unless ``--host`` says otherwise, prints its URL and opens the default browser unless
``--no-browser``. A file that cannot be read is one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path

from groundstation.cli.commands.common import (
    add_airframe_option,
    add_view_options,
    airframe_from_args,
    load_flight,
)
from replay.flight import Flight


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="a flight log (ULog, tlog, MCAP) in the browser view",
                       description="Replay a flight log (ULog, tlog or aliv's MCAP) in the "
                                   "browser: 3D, plots, timeline, play/pause, 0.1x-20x.")
    p.add_argument("log", metavar="LOG", help="a .ulg, .tlog or .mcap file")
    add_view_options(p)
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="initial playback speed, 0.1 to 20 (default 1)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop serving after S seconds (default: until Ctrl-C)")
    add_airframe_option(p)
    p.set_defaults(run=run)


def load_replayable(path: Path) -> Flight:
    """The log as a flight with data to replay; ValueError (one line) otherwise."""
    flight = load_flight(path)
    topics = getattr(flight, "topics", None) or {}
    if not any(len(cols.get("t", ())) for cols in topics.values()):
        raise ValueError(f"{path}: the log holds no data to replay")
    return flight


def run(args: argparse.Namespace) -> int:
    from web.geometry import VehicleModel
    from web.playback import PlaybackConfig, check_speed
    from web.server import ServerConfig, check_host
    from web.view import ReplayView, ViewConfig

    check_speed(args.speed)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration {args.duration}: expected a positive number of seconds")
    airframe = airframe_from_args(args)
    check_host(args.host)
    path = Path(args.log)
    flight = load_replayable(path)
    config = ViewConfig(
        server=ServerConfig(host=args.host, port=args.port, open_browser=not args.no_browser),
        model=VehicleModel.from_airframe(airframe), playback=PlaybackConfig(speed=args.speed))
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
