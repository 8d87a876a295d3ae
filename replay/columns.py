"""A flight's numeric columns as the analyses read them: float arrays, stacked, in time order."""

from __future__ import annotations

import numpy as np

from analysis.estimators.aiding import monotonic as _sorted_unique
from flightdata.flight import FlightLike


def column(flight: FlightLike, topic: str, name: str) -> np.ndarray:
    """One column as float64."""
    return np.asarray(flight.topics[topic][name], dtype=np.float64)


def stacked(flight: FlightLike, topic: str, names: tuple[str, ...]) -> np.ndarray:
    """Several columns as the columns of one (N, k) array."""
    return np.column_stack([column(flight, topic, c) for c in names])


def first_columns(flight: FlightLike, topic: str,
                  *options: tuple[str, ...]) -> tuple[str, ...] | None:
    """The first of ``options`` (column names) that the topic has, or None."""
    for names in options:
        if flight.has(topic, *names):
            return names
    return None


def monotonic(t: np.ndarray, *columns: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`analysis.estimators.aiding.monotonic`, without the sort when t already
    increases (the readers' topics are sorted)."""
    t = np.asarray(t)
    if t.shape[0] < 2 or bool(np.all(t[1:] > t[:-1])):
        return (t, *(np.asarray(c) for c in columns))
    return _sorted_unique(t, *columns)
