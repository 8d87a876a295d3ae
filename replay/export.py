"""A log's raw tables (:mod:`replay.formats.tables`) written out, one file per table: what
``aliv export`` does.

CSV (the standard library's writer): a header of the column names, then one line per row;
integers as they are, floats as the shortest text that reads back to the same value of their
type (numpy's, as pyulog's ``ulog2csv`` writes them: ``0.1`` for a float32 0.1, ``nan``), text
quoted where CSV needs it. Parquet (pyarrow, imported when asked for): the columns with their
types (uint64 time stamps, float32 fields, text as strings), zstd-compressed.

A file is named after its table, with what a file name should not hold replaced by ``_``
(``/flight/imu`` -> ``flight_imu.csv``); two tables that would share a name get ``_2``, ``_3``.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from replay.formats.tables import LogTables

FORMATS = ("csv", "parquet")
_UNSAFE = re.compile(r"[^A-Za-z0-9_.\-\[\]]+")


@dataclass(frozen=True)
class Written:
    """One table written: its name in the log, its file, rows and columns."""

    name: str
    path: Path
    rows: int
    columns: int


def file_stem(name: str) -> str:
    """A table's name as a file name (without extension)."""
    stem = _UNSAFE.sub("_", name.strip("/")).strip("._") or "table"
    return stem


def output_folder(path: Path | str) -> Path:
    """The folder to write into, checked before anything is read: it is a folder, or it is
    missing and its parent is there (:func:`export_tables` makes it). ValueError (one line)
    otherwise."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{folder}: exists and is not a folder")
    if not folder.exists() and not folder.absolute().parent.is_dir():
        raise ValueError(f"{folder}: its parent folder {folder.absolute().parent} does not "
                         "exist")
    return folder


def export_tables(tables: LogTables, names: list[str], folder: Path, fmt: str = "csv"
                  ) -> list[Written]:
    """Write the tables ``names`` of ``tables`` into ``folder`` (made if missing) as ``fmt``."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r} (csv or parquet)")
    write = write_csv if fmt == "csv" else _parquet_writer()
    try:
        folder.mkdir(exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{folder}: cannot make the folder ({exc.strerror or exc})") from None
    out = []
    used: set[str] = set()
    for name in names:
        stem = file_stem(name)
        unique, n = stem, 1
        while unique.lower() in used:
            n += 1
            unique = f"{stem}_{n}"
        used.add(unique.lower())
        path = folder / f"{unique}.{fmt}"
        table = tables.table(name)
        try:
            write(table, path)
        except OSError as exc:
            raise ValueError(f"{path}: cannot write ({exc.strerror or exc})") from None
        out.append(Written(name, path, len(table), len(table.dtype.names or ())))
    return out


def csv_cells(column: np.ndarray) -> list[str]:
    """A column as CSV text, one cell per row (see the module doc)."""
    if column.dtype.kind in "fc":
        if column.dtype.itemsize < 8:
            return column.astype(str).tolist()  # numpy's shortest text of the float32
        return list(map(repr, column.tolist()))
    if column.dtype.kind in "US":
        return column.tolist()
    return list(map(str, column.tolist()))


def write_csv(table: np.ndarray, path: Path) -> None:
    names = list(table.dtype.names or ())
    cells = [csv_cells(table[name]) for name in names]
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(names)
        writer.writerows(zip(*cells, strict=True))


def _parquet_writer() -> Callable[[np.ndarray, Path], None]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ValueError("--format parquet needs pyarrow: pip install pyarrow") from None

    def write_parquet(table: np.ndarray, path: Path) -> None:
        names = list(table.dtype.names or ())
        arrays = [pa.array(np.ascontiguousarray(table[name])) for name in names]
        pq.write_table(pa.Table.from_arrays(arrays, names=names), path, compression="zstd")

    return write_parquet
