"""``aliv flight-test CONNECTION --scenario NAME``: arm a PX4, take off, fly one of the seed's
manoeuvres, land, disarm, and print the step metrics of ``aliv scenario`` from its telemetry."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from aliv.commands.choices import MANOEUVRES
from aliv.commands.common import finite, print_json
from aliv.commands.monitor import open_recorder

if TYPE_CHECKING:  # the run imports them: the flight test stands on the whole station
    from groundstation.flight_test.runner import FlightTestConfig, FlightTestResult
    from groundstation.flight_test.vehicle import VehicleWatch


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "flight-test",
        description="A scripted flight test through PX4's own interfaces (its commands and "
                    "offboard setpoints): arm, take off, hover at --altitude, fly the "
                    "manoeuvre, stop, land and disarm, then print the step metrics of `aliv "
                    "scenario` from the vehicle's telemetry. A refused arm, a failsafe or a "
                    "lost link ends it with one line, the vehicle told to land, exit 1. "
                    "README: 'Fly it with PX4'.")
    parser.add_argument("connection", help="the vehicle: udpin:127.0.0.1:14540 (PX4 SITL's "
                        "API link; 14540+N for instance N), udpin:0.0.0.0:14550 (a bare "
                        "HOST:PORT is udpin, as pymavlink reads it), or a serial device such "
                        "as /dev/ttyUSB0,57600")
    parser.add_argument("--scenario", required=True, metavar="NAME",
                        help="one of " + ", ".join(MANOEUVRES))
    parser.add_argument("--altitude", type=float, default=2.5, metavar="M",
                        help="the test altitude above the take-off point (default 2.5 m)")
    parser.add_argument("--yes", action="store_true",
                        help="arm without asking (scripts, tests): the vehicle flies")
    parser.add_argument("--sysid", type=int, metavar="N",
                        help="the vehicle's system id (default: the first autopilot heard)")
    parser.add_argument("--record", metavar="DIR",
                        help="record the link to MCAP in DIR (default: no recording)")
    parser.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                        help="wall seconds to hear the vehicle (default 30)")
    parser.add_argument("--ready-timeout", type=float, default=120.0, metavar="S",
                        help="seconds of the vehicle's time to wait for its pre-arm checks "
                             "before arming anyway (it then says why it refuses; default 120)")
    parser.add_argument("--signing-key", metavar="FILE", help="sign what is sent (passphrase "
                        "file)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    parser.set_defaults(run=run)


def config_from_args(args: argparse.Namespace) -> FlightTestConfig:
    from groundstation.flight_test.manoeuvres import manoeuvre
    from groundstation.flight_test.runner import FlightTestConfig
    from groundstation.link.protocol import load_signing_key

    m = manoeuvre(args.scenario)
    if not (math.isfinite(args.altitude) and 1.0 <= args.altitude <= 50.0):
        raise ValueError(f"--altitude must be 1..50 m above the take-off point, got "
                         f"{args.altitude!r}")
    if not (math.isfinite(args.connect_timeout) and args.connect_timeout > 0):
        raise ValueError(f"--connect-timeout must be positive, got {args.connect_timeout!r}")
    if not (math.isfinite(args.ready_timeout) and args.ready_timeout >= 0):
        raise ValueError(f"--ready-timeout must be 0 or more seconds, got {args.ready_timeout!r}")
    if args.sysid is not None and not 1 <= args.sysid <= 255:
        raise ValueError(f"--sysid must be 1..255, got {args.sysid}")
    key = load_signing_key(args.signing_key) if args.signing_key else None
    return FlightTestConfig(args.connection, m, altitude_m=args.altitude, sysid=args.sysid,
                            signing_key=key, connect_timeout_s=args.connect_timeout,
                            ready_timeout_s=args.ready_timeout)


def run(args: argparse.Namespace) -> int:
    from groundstation.flight_test.runner import FlightTest

    config = config_from_args(args)
    confirm = None if args.yes else _confirmation(args)
    recorder = open_recorder(Path(args.record)) if args.record else None
    log = None if args.quiet else _log
    test = FlightTest(config, recorder=recorder, confirm=confirm, log=log)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        result = test.run()
    finally:
        signal.signal(signal.SIGTERM, previous)
    if args.json:
        print_json(finite(result.as_dict()))
    else:
        _print(result)
    if not result.completed:
        _log(result.stopped_because or "the flight test did not complete")
        return 1
    return 0


def _interrupt(*_: object) -> None:
    raise KeyboardInterrupt  # the test then tells the vehicle to land


def _confirmation(args: argparse.Namespace):
    """Ask on the terminal before arming; refuse (exit 2) when there is none."""
    if not sys.stdin.isatty():
        raise ValueError("the flight test arms and flies the vehicle: answer its question on "
                         "a terminal, or pass --yes")

    def confirm(watch: VehicleWatch) -> bool:
        sys.stderr.write(f"Arm system {watch.sysid} on {args.connection} ({watch.mode}, "
                         f"{watch.landed}), take off to {args.altitude:g} m and fly "
                         f"{args.scenario}? [y/N] ")
        sys.stderr.flush()
        return sys.stdin.readline().strip().lower() in ("y", "yes")
    return confirm


def _print(result: FlightTestResult) -> None:
    data = result.as_dict()
    print(f"{data['scenario']}: {data['description']} "
          f"({'completed' if result.completed else 'not completed'})")
    for name, m in data["signals"].items():
        if m["step"] is None:
            print(f"  {name:10s} peak {m['peak_abs']:.3f}")
        else:
            settle = m["settling_time_s"]
            print(f"  {name:10s} step {m['step']:g}: rise {_s(m['rise_time_s'])}, settling "
                  f"{_s(settle)}, overshoot {m['overshoot_pct']:.1f} %, steady-state error "
                  f"{m['steady_state_error']:.3f}")
    for key, value in data["figures"].items():
        print(f"  {key}: {value:.4g}" if isinstance(value, float) else f"  {key}: {value}")


def _s(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f} s"


def _log(line: str) -> None:
    sys.stderr.write(f"aliv flight-test: {line}\n")
    sys.stderr.flush()
