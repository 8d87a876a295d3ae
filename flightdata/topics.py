"""Topic tables of a replayed flight: every schema column, one length, sorted by time.

A table is ``{column: array}`` with the columns of :mod:`flightdata.schema` (``columns``
then ``log_columns``). :func:`table` builds one from the columns a reader has (the others
NaN, or empty strings for text); :func:`sort_by_time` orders it and says how many samples
went backwards; :func:`concat` joins tables of one topic.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from flightdata.schema import TOPICS_BY_NAME

Table = dict[str, np.ndarray]


def table(topic: str, columns: Mapping[str, Any], n: int | None = None) -> Table:
    """The topic's full table from ``columns`` (arrays of one length, or scalars)."""
    tp = TOPICS_BY_NAME[topic]
    unknown = set(columns) - set(tp.all_column_names)
    if unknown:  # a reader's mistake, not the log's
        raise KeyError(f"topic {topic} has no columns {sorted(unknown)}")
    if n is None:
        n = len(columns["t"])
    out: Table = {}
    for col in tp.all_columns:
        value = columns.get(col.name)
        if col.is_text:
            arr = np.empty(n, dtype=object)
            arr[:] = "" if value is None else value
        elif value is None:
            arr = np.full(n, np.nan)
        else:
            arr = np.asarray(value, dtype=np.float64)
            if arr.ndim == 0:
                arr = np.full(n, float(arr))
            elif arr.shape != (n,):
                raise ValueError(f"topic {topic}.{col.name}: {arr.shape[0]} values, not {n}")
        out[col.name] = arr
    return out


def rows(tab: Table) -> int:
    return len(tab["t"])


def take(tab: Table, index: np.ndarray | slice) -> Table:
    return {name: values[index] for name, values in tab.items()}


def sort_by_time(tab: Table) -> tuple[Table, int]:
    """The table in time order (stable: ties keep their order), and the number of samples
    that were earlier than the one before them."""
    t = tab["t"]
    if t.shape[0] < 2:
        return tab, 0
    with np.errstate(invalid="ignore"):
        backward = int(np.count_nonzero(np.diff(t) < 0))
    if backward == 0:
        return tab, 0
    order = np.argsort(t, kind="stable")
    return take(tab, order), backward


def concat(tables: Iterable[Table]) -> Table | None:
    """Tables of one topic joined (None if there are none)."""
    parts = [t for t in tables if rows(t)]
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
