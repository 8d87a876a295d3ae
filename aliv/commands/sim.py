"""``aliv sim``: a simulated ALIV3 that speaks MAVLink like PX4 SITL.

The nonlinear plant, estimators and LQR controller of ``analysis/`` behind a MAVLink
endpoint (:mod:`groundstation.autopilot.endpoint`): QGroundControl, MAVSDK or ``aliv`` itself
connect to it as to a PX4 vehicle. Like PX4 SITL it serves two links: a ground station on
``--connect`` (udp 127.0.0.1:14550 by default) and an API/offboard program (MAVSDK) on
``--api`` (udp 127.0.0.1:14540; ``none`` turns it off). It waits on the ground, in Hold, for
commands, a mission, or flies a ``--scenario`` until an operator takes over. It sends the
simulator's truth (HIL_STATE_QUATERNION) only with ``--truth``, as PX4 sends none.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from typing import TYPE_CHECKING

from aliv.commands.choices import TRUTH
from aliv.commands.common import (
    add_airframe_option,
    airframe_from_args,
    print_json,
)
from aliv.commands.estimator_option import add_estimator_option
from groundstation.autopilot.defaults import (
    DEFAULT_API_CONNECTION,
    DEFAULT_CONNECTION,
    STREAMS,
    TRUTH_RATE_HZ,
    parse_rate,
)

if TYPE_CHECKING:  # the run imports it: the simulated vehicle is the heavy part of aliv
    from groundstation.autopilot.endpoint import SimSettings


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "sim", description="Simulate the ALIV3 (plant, estimators, LQR, PX4-like modes) behind a "
                    "MAVLink endpoint, system 1 component 1, as PX4 SITL.")
    parser.add_argument("--connect", metavar="CONN", default=DEFAULT_CONNECTION,
                        help=f"MAVLink connection (default {DEFAULT_CONNECTION}, where a "
                             "ground station listens; udpin:HOST:PORT, tcpin:..., a bare "
                             "HOST:PORT as pymavlink reads it (udpin), a serial device)")
    parser.add_argument("--api", metavar="CONN|none", default=DEFAULT_API_CONNECTION,
                        help=f"the API/offboard link, as PX4 SITL's (default "
                             f"{DEFAULT_API_CONNECTION}, where MAVSDK listens); 'none': the "
                             "ground-station link only")
    parser.add_argument("--truth", action="store_true",
                        help=f"send the simulator's truth (HIL_STATE_QUATERNION, "
                             f"{TRUTH_RATE_HZ:g} Hz) to the ground station, for recordings "
                             "that `aliv estimate` compares with it (PX4 sends none: off by "
                             "default)")
    parser.add_argument("--hil", metavar="CONNECTION",
                        help="the board half of HIL: run only the estimators and controller, "
                             "fed by HIL_SENSOR from `aliv hil` on CONNECTION, answering with "
                             "HIL_ACTUATOR_CONTROLS in lockstep")
    parser.add_argument("--scenario", metavar="NAME",
                        help="arm, take off and fly a seed scenario by itself, then hold; "
                             "'demo' loops through the figure 4-7 steps (aliv scenario --list)")
    parser.add_argument("--speed", type=float, default=1.0, metavar="X",
                        help="simulated seconds per wall-clock second (default 1; inf: as "
                             "fast as possible)")
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S seconds of simulated time, the vehicle's clock (S/X "
                             "wall seconds at --speed X; default: until Ctrl-C)")
    add_estimator_option(parser, "what the controller is fed", live=True,
                         also=((TRUTH, "the simulator's truth"),))
    parser.add_argument("--rate", action="append", default=[], metavar="MSG=HZ",
                        help="stream rate of a message on the ground-station link (0 turns "
                             "it off); repeatable. Streams (default Hz): "
                             + ", ".join(f"{s.name} ({s.default_hz:g})" for s in STREAMS.values()))
    parser.add_argument("--api-rate", action="append", default=[], metavar="MSG=HZ",
                        help="the same on the API link (defaults: PX4's onboard mode: "
                             + ", ".join(f"{s.name} {s.onboard_hz:g}" for s in STREAMS.values()
                                         if s.onboard_hz) + ")")
    parser.add_argument("--signing-key", metavar="FILE",
                        help="MAVLink 2 signing: sign everything sent with the key in FILE "
                             "(a passphrase)")
    parser.add_argument("--require-signing", action="store_true",
                        help="with --signing-key: drop unsigned or wrongly signed commands, "
                             "parameter messages and setpoints")
    parser.add_argument("--quiet", action="store_true",
                        help="no status line on stderr every second")
    parser.add_argument("--json", action="store_true", help="print a JSON summary at the end")
    add_airframe_option(parser)
    parser.set_defaults(run=run)


def settings_from_args(args: argparse.Namespace) -> SimSettings:
    from groundstation.autopilot.endpoint import EndpointConfig, SimSettings
    from groundstation.link.protocol import load_signing_key

    if args.require_signing and not args.signing_key:
        raise ValueError("--require-signing needs --signing-key FILE")
    if not args.speed > 0:
        raise ValueError(f"--speed must be positive, got {args.speed!r}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be a positive number of seconds, got "
                         f"{args.duration!r}")
    rates = tuple(parse_rate(text) for text in args.rate)
    api_rates = tuple(parse_rate(text, "--api-rate") for text in args.api_rate)
    api = None if args.api.strip().lower() in ("none", "off", "") else args.api
    if api is not None and api == args.connect:
        raise ValueError(f"--api {api}: the same connection as --connect")
    key = load_signing_key(args.signing_key) if args.signing_key else None
    return SimSettings(
        connect=args.connect, api=api, seed=args.seed, estimator=args.estimator,
        airframe=airframe_from_args(args), scenario=args.scenario, hil=args.hil,
        endpoint=EndpointConfig(rates_hz=rates, api_rates_hz=api_rates, signing_key=key,
                                require_signing=args.require_signing, truth=args.truth),
    )


def run(args: argparse.Namespace) -> int:
    from groundstation.autopilot.endpoint import build_simulation

    endpoint = build_simulation(settings_from_args(args))
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())  # stop cleanly, as Ctrl-C
    status = None if args.quiet else _print_status
    try:
        endpoint.run(speed=args.speed, duration_s=args.duration, stop=stop, status=status)
    except KeyboardInterrupt:
        pass  # Ctrl-C: a normal way to stop; the summary still follows
    finally:
        signal.signal(signal.SIGTERM, previous)
        endpoint.close()
    if not args.quiet:
        _print_status(endpoint.status_line())
    if args.json:
        print_json(endpoint.summary())
    return 0


def _print_status(line: str) -> None:
    sys.stderr.write(f"aliv sim: {line}\n")
    sys.stderr.flush()
