"""``aliv vibration LOG [--plot out.png] [--json]``: the vibration of a flight.

Accelerometer and gyro power spectra per axis and flight phase (on the ground, in flight),
their dominant peaks and levels, the rotors behind them (from RPM, or from the motor command)
and PX4's vibration metric against Flight Review's thresholds (:mod:`replay.vibration`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from aliv.commands.common import print_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("vibration")
    parser.add_argument("log", help="a PX4 ULog, MAVLink tlog or MCAP file")
    parser.add_argument("--plot", metavar="PNG", help="write the spectra to this PNG file")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from replay.formats.reader import open_log
    from replay.vibration import format_text, plot, vibration_report

    if args.plot and not Path(args.plot).resolve().parent.is_dir():
        raise ValueError(f"--plot {args.plot}: no directory {Path(args.plot).parent}")
    report = vibration_report(open_log(args.log))
    if args.plot:
        plot(report, args.plot)
    if args.json:
        print_json(report)
    else:
        print(format_text(report))
    return 0
