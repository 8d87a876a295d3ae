"""``aliv info LOG [--json]``: what a flight log holds (PX4 ULog, MAVLink tlog, MCAP).

Topics of the flight schema with their sample counts, rates and sources, the time span
(robust to a stray far time stamp), the vehicle and its firmware, the parameter count and
the problems found (what was skipped or repaired). A file with nothing usable in it (missing,
empty, of no known format, no flight topic) is one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse

from groundstation.cli.commands.common import print_json
from replay.formats.reader import open_log
from replay.summary import format_text, summarize


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("info", help="what a flight log holds (ULog, tlog, MCAP)")
    parser.add_argument("log", help="a PX4 ULog, MAVLink tlog or MCAP file (told apart by "
                        "its content)")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    summary = summarize(open_log(args.log))
    if args.json:
        print_json(summary)
    else:
        print(format_text(summary))
    return 0
