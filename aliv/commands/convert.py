"""``aliv convert LOG -o OUT.mcap``: any supported log into our MCAP layout.

The flight's topics as JSON with schemas (``/flight/<topic>``), poses for Foxglove's 3D panel
(``/tf``, ``/pose``), the log's messages and, for a tlog, its frames on ``/mavlink/raw``
(see :mod:`flightdata.recording.flight_layout`); ``aliv info OUT.mcap`` reads back the same
topics and counts.
The input is never overwritten; an output that cannot be written is one line, exit code 2.
"""

from __future__ import annotations

import argparse
import sys

from aliv.commands.choices import ACTUATOR_NAMES, NAME_OUTPUTS
from aliv.commands.common import add_airframe_option, airframe_from_args, print_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("convert")
    parser.add_argument("log", help="a PX4 ULog, MAVLink tlog or MCAP file")
    parser.add_argument("-o", "--output", required=True, metavar="OUT.mcap",
                        help="the MCAP file to write (replaced if it exists; never the input)")
    parser.add_argument("--name-outputs", choices=NAME_OUTPUTS, default="auto",
                        help=f"fill actuator_outputs' {', '.join(ACTUATOR_NAMES)} from the "
                             "channels: auto (when the log can be an ALIV3's), always, never")
    add_airframe_option(parser)  # its output_mapping names the channels
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from replay.convert import convert
    from replay.formats.options import ReadOptions

    airframe = airframe_from_args(args)
    options = ReadOptions(output_mapping=tuple(airframe.output_mapping),
                          name_outputs=args.name_outputs)
    result = convert(args.log, args.output, options)
    flight, counts = result.flight, result.counts
    if args.json:
        print_json({"input": str(flight.path), "format": flight.format,
                    "output": str(result.output), "size_bytes": result.size_bytes,
                    "rows": counts.rows, "poses": counts.poses, "raw_frames": counts.raw_frames,
                    "messages": counts.messages,
                    "topics": {k: flight.samples(k) for k in flight.topics},
                    "warnings": flight.warnings})
    else:
        print(f"{result.output}: {counts.rows} rows of {len(flight.topics)} topics, "
              f"{counts.poses} poses, {counts.raw_frames} raw frames, {counts.messages} "
              f"messages ({result.size_bytes / 1e6:.1f} MB) from {flight.path.name}",
              file=sys.stderr)
    return 0
