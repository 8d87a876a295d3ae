"""``aliv info LOG [--json] [--messages] [--params] [--changed-params]``: what a flight log holds
(PX4 ULog, MAVLink tlog, MCAP).

The flight schema's topics with their sample counts, rates and sources, and everything else
the file holds (every ULog topic and multi-instance as pyulog's ``ulog_info`` lists them, every
MAVLink message type, every MCAP channel with its schema), the time span (robust to a stray far
time stamp), the vehicle and its firmware, the parameters and how many differ from the log's
defaults, the logged messages and PX4 events counted by level, and the problems found (what
was skipped or repaired, messages at WARNING or worse). A file with nothing usable in it
(missing, empty, of no known format, no flight topic) is one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse

from aliv.commands.common import print_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("info")
    parser.add_argument("log", help="a PX4 ULog, MAVLink tlog or MCAP file (told apart by "
                        "its content)")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument("--messages", action="store_true", help="list the logged messages "
                        "(STATUSTEXT for a tlog) and PX4 events with their levels")
    parser.add_argument("--params", action="store_true", help="list the parameters (their "
                        "values at the start of the log)")
    parser.add_argument("--changed-params", action="store_true", help="list the parameters "
                        "that differ from the log's defaults (ULog default parameters) and "
                        "those changed during the log")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from replay.formats.reader import open_log
    from replay.summary import format_text, summarize

    summary = summarize(open_log(args.log), messages=args.messages, params=args.params,
                        changed_params=args.changed_params)
    if args.json:
        print_json(summary)
    else:
        print(format_text(summary))
    return 0
