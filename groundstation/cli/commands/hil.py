"""``aliv hil CONNECTION``: be the plant for a board running with SYS_HITL=1."""

from __future__ import annotations

import argparse
import signal
import sys

from groundstation.cli.commands.common import add_airframe_option, airframe_from_args, print_json
from groundstation.hil.bridge import HilBridge, HilConfig
from groundstation.link.protocol import load_signing_key


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "hil", help="hardware in the loop: simulate the vehicle for a board with SYS_HITL=1")
    parser.add_argument("connection", help="MAVLink connection to the board, e.g. "
                        "/dev/ttyACM0,921600 or udpin:127.0.0.1:14560")
    parser.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S simulated seconds (default: run until stopped)")
    parser.add_argument("--board-timeout", type=float, default=10.0, metavar="S",
                        help="give up when the board is silent this long (default 10 s)")
    parser.add_argument("--signing-key", metavar="FILE", help="sign what is sent (passphrase file)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary at the end")
    add_airframe_option(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise ValueError("--duration must be positive")
    key = load_signing_key(args.signing_key) if args.signing_key else None
    config = HilConfig(seed=args.seed, duration_s=args.duration,
                       board_timeout_s=args.board_timeout)
    bridge = HilBridge(args.connection, config, airframe_from_args(args), key)
    signal.signal(signal.SIGTERM, lambda *_: bridge.stop())
    try:
        report = bridge.run()
    except KeyboardInterrupt:
        bridge.stop()
        report = bridge.report
    if args.json:
        print_json(report.as_dict())
    else:
        print(f"HIL: {report.sim_time_s:.1f} s simulated in {report.steps} steps, lockstep "
              f"{report.lockstep}; max |roll| {report.max_abs_roll_deg:.2f} deg, max |pitch| "
              f"{report.max_abs_pitch_deg:.2f} deg, drift {report.position_drift_m:.3f} m "
              f"({report.stopped_because or 'stopped'})", file=sys.stderr)
    return 0
