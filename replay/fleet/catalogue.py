"""The flight catalogue: one Parquet table, one row per log and task (pyarrow), queried with
DuckDB (``aliv catalogue``).

The columns are :data:`replay.fleet.tasks.COLUMNS` in that order, typed, then any
``vibration_*`` columns (doubles, booleans, strings or double lists, as the figures are).
pandas, polars and DuckDB read the file as it is. It is written whole to a temporary file
beside it and moved into place, so a batch stopped midway leaves the previous catalogue.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.parquet as pq

from replay.fleet.tasks import COLUMNS

if TYPE_CHECKING:
    from flightdata.flight import JsonValue

ARROW_TYPES = {
    "string": pa.string(), "double": pa.float64(), "int64": pa.int64(), "bool": pa.bool_(),
    "list<string>": pa.list_(pa.string()), "list<double>": pa.list_(pa.float64()),
    "timestamp": pa.timestamp("us", tz="UTC"),
}
#: what ``aliv catalogue`` shows without ``--columns``
DEFAULT_COLUMNS = ("name", "task", "status", "format", "duration_s", "attitude_rmse_roll",
                   "attitude_rmse_pitch", "attitude_rmse_yaw", "nis_inside_95", "improved",
                   "error")


def _extra_type(values: list[Any]) -> pa.DataType:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.float64()
    if present and all(isinstance(v, list) for v in present):
        return pa.list_(pa.float64())
    return pa.string()


def rows_to_table(rows: list[dict[str, Any]]) -> pa.Table:
    """The rows as an Arrow table with the catalogue's schema (module doc)."""
    extra = sorted({k for r in rows for k in r} - set(COLUMNS))
    fields = [pa.field(name, ARROW_TYPES[kind]) for name, kind in COLUMNS.items()]
    for name in extra:
        values = [r.get(name) for r in rows]
        kind = _extra_type(values)
        if kind == pa.string():
            for r in rows:
                if r.get(name) is not None and not isinstance(r[name], str):
                    r[name] = str(r[name])
        fields.append(pa.field(name, kind))
    schema = pa.schema(fields)
    columns = {}
    for f in schema:
        values = [r.get(f.name) for r in rows]
        if f.type == pa.float64():
            values = [None if v is None or (isinstance(v, float) and math.isnan(v))
                      else float(v) for v in values]
        columns[f.name] = pa.array(values, type=f.type)
    return pa.table(columns, schema=schema)


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The catalogue's rows (an absent file: none); ValueError when it is not a catalogue."""
    path = Path(path)
    if not path.exists():
        return []
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise ValueError(f"{path}: not a Parquet catalogue ({' '.join(str(exc).split())})"
                         ) from None
    missing = [c for c in ("path", "sha256", "task", "aliv_version", "options")
               if c not in table.column_names]
    if missing:
        raise ValueError(f"{path}: not an aliv catalogue (no column {', '.join(missing)})")
    return table.to_pylist()


def write_rows(path: str | Path, rows: list[dict[str, Any]]) -> None:
    """Write the catalogue (module doc), rows sorted by path and task."""
    path = Path(path)
    order = sorted(rows, key=lambda r: (r["path"], r["task"]))
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(rows_to_table(order), tmp)
    os.replace(tmp, path)


def resume_key(row: dict[str, Any]) -> tuple[str, str, str, str, str]:
    """A row with the same key is not redone: the same file (by content and path), task,
    aliv version and options."""
    return (row["path"], row["sha256"], row["task"], row["aliv_version"], row["options"])


def merged(old: Iterable[dict[str, Any]], new: Iterable[dict[str, Any]],
           hashes: dict[str, str]) -> list[dict[str, Any]]:
    """The old rows with the new ones in their place (per path and task); the old rows of a
    path whose content changed (``hashes``: path -> its sha256 now) are dropped."""
    table = {(r["path"], r["task"]): r for r in old
             if r["path"] not in hashes or r["sha256"] == hashes[r["path"]]}
    table.update({(r["path"], r["task"]): r for r in new})
    return list(table.values())


def _sql_string(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


def query(path: str | Path, where: str | None = None,
          columns: list[str] | None = None) -> tuple[list[str], list[tuple[Any, ...]]]:
    """``SELECT columns FROM the catalogue WHERE where`` through DuckDB: (names, rows).
    ValueError (one line) for an unknown column or SQL that DuckDB refuses."""
    import duckdb

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    try:
        names = pq.read_schema(path).names
    except (OSError, pa.ArrowException) as exc:
        raise ValueError(f"{path}: not a Parquet catalogue ({' '.join(str(exc).split())})"
                         ) from None
    if columns:
        unknown = [c for c in columns if c not in names]
        if unknown:
            raise ValueError(f"--columns: no column {', '.join(unknown)} in {path.name} "
                             f"(it has {', '.join(names)})")
        chosen = columns
    else:
        chosen = [c for c in DEFAULT_COLUMNS if c in names]
    select = ", ".join('"' + c.replace('"', '""') + '"' for c in chosen)
    sql = f"SELECT {select} FROM read_parquet({_sql_string(str(path))})"
    if where:
        if ";" in where:
            raise ValueError("--where: one SQL condition, without ';'")
        sql += f" WHERE {where}"
    sql += " ORDER BY path, task" if {"path", "task"} <= set(names) else ""
    try:
        with duckdb.connect(":memory:") as con:
            result = con.execute(sql)
            return [d[0] for d in result.description], result.fetchall()
    except duckdb.Error as exc:
        text = " ".join(str(exc).split())
        # DuckDB appends the candidates and the query itself: the first sentence is the news
        text = text.split(" Candidate functions:")[0].split(" LINE 1:")[0]
        text = text if len(text) <= 240 else text[:237] + "..."
        raise ValueError(f"--where {where!r}: {text}" if where else text) from None


def json_value(v: object) -> JsonValue:
    """A DuckDB value as JSON: times as ISO 8601, NaN as null."""
    if isinstance(v, datetime):
        return v.isoformat()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, list):
        return [json_value(x) for x in v]
    return v
