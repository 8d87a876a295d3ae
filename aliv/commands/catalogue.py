"""``aliv catalogue CATALOGUE.parquet [--where SQL] [--columns a,b] [--json]``: query the
catalogue ``aliv batch`` writes, through DuckDB (:func:`replay.fleet.catalogue.query`).

``--where`` is one SQL condition on its columns (``attitude_rmse_roll > 0.5``,
``task = 'estimate' AND status = 'error'``); bad SQL or an unknown column is one line and
exit 2. Prints a table, or ``--json`` a list of objects.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from aliv.commands.common import print_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("catalogue")
    p.add_argument("catalogue", metavar="CATALOGUE.parquet")
    p.add_argument("--where", metavar="SQL", help="an SQL condition on the columns")
    p.add_argument("--columns", metavar="a,b,...",
                   help="the columns to show (default: name, task, status, format, "
                        "duration and the estimator figures); 'all' for every one")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(run=run)


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "-" if not math.isfinite(v) else f"{v:.4g}"
    if isinstance(v, list):
        return ",".join(_cell(x) for x in v)
    text = str(v)
    return text if len(text) <= 60 else text[:57] + "..."


def run(args: argparse.Namespace) -> int:
    import pyarrow.parquet as pq

    from replay.fleet.catalogue import json_value, query

    columns = None
    if args.columns:
        columns = [c.strip() for c in args.columns.split(",") if c.strip()]
        if columns == ["all"]:
            try:
                columns = pq.read_schema(args.catalogue).names
            except Exception:  # query() names the problem with the file in one line
                columns = None
    names, rows = query(args.catalogue, args.where, columns)
    if args.json:
        print_json([{n: json_value(v) for n, v in zip(names, r, strict=True)} for r in rows])
        return 0
    table = [[_cell(v) for v in r] for r in rows]
    widths = [max([len(n)] + [len(r[i]) for r in table]) for i, n in enumerate(names)]
    print("  ".join(n.ljust(w) for n, w in zip(names, widths, strict=True)).rstrip())
    for r in table:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    print(f"({len(rows)} rows)")
    return 0
