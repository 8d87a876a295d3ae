"""``aliv export LOG [--topics A,B] [--format csv|parquet] -o DIR [--json]``: every topic of a
log as a table, one file each, the names as the log has them.

A ULog's topics as pyulog's ``ulog2csv`` writes them (``sensor_combined_0.csv``: the topic and
its multi-instance, ``timestamp`` in µs first, arrays as ``name[i]``), a tlog's MAVLink message
types (``ATTITUDE.csv``: ``time_s``, ``sysid``, ``compid``, the fields), an MCAP file's channels
(``flight_imu.csv`` for ``/flight/imu``: ``log_time`` in ns, a JSON message's keys); see
:mod:`replay.formats.tables`. ``--topics`` takes exact names: a table's, or a ULog topic's
(all its instances). ``DIR`` is made if missing (not its parent); files in it of the same
names are replaced. A log that cannot be read, a name the log lacks, a folder that cannot be
made: one line on stderr, exit code 2.
"""

from __future__ import annotations

import argparse

from aliv.commands.choices import EXPORT_FORMATS
from aliv.commands.common import print_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("export")
    parser.add_argument("log", help="a PX4 ULog, MAVLink tlog or MCAP file")
    parser.add_argument("-o", "--output", required=True, metavar="DIR",
                        help="the folder to write into (made if missing; its parent must be "
                             "there)")
    parser.add_argument("--topics", metavar="A,B", help="only these, by exact name: a "
                        "table's (sensor_combined_0, ATTITUDE, /flight/imu) or a ULog topic's "
                        "(sensor_combined: all its instances)")
    parser.add_argument("--format", choices=EXPORT_FORMATS, default="csv",
                        help="csv (default) or parquet (pyarrow)")
    parser.add_argument("--json", action="store_true", help="print what was written as JSON")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from replay.export import export_tables, output_folder
    from replay.formats.tables import read_tables

    folder = output_folder(args.output)  # before the log is read
    tables = read_tables(args.log)
    wanted = [t.strip() for t in (args.topics or "").split(",") if t.strip()]
    names = tables.select(wanted) if wanted else list(tables.names)
    written = export_tables(tables, names, folder, args.format)
    if args.json:
        print_json({"input": str(tables.path), "format": tables.format,
                    "output": str(folder), "file_format": args.format,
                    "time_column": tables.time_column,
                    "tables": {w.name: {"file": str(w.path), "rows": w.rows,
                                        "columns": w.columns} for w in written},
                    "notes": tables.notes})
        return 0
    width = max([len(w.name) for w in written] + [5])
    for w in written:
        print(f"{w.name:<{width}}  {w.rows:>8} rows  {w.path}")
    print(f"{len(written)} tables, {sum(w.rows for w in written)} rows, written to {folder} "
          f"as {args.format} (time column {tables.time_column})")
    for note in tables.notes:
        print(f"note: {note}")
    return 0
