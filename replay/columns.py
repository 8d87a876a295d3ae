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


def held(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``values`` (logged at ``t_src``, in any order) held until the next sample, at the times
    ``t``: a zero-order hold, with the first value before the first sample (:func:`held_from`
    for NaN there)."""
    order = np.argsort(t_src, kind="stable")
    t_src, values = t_src[order], values[order]
    i = np.searchsorted(t_src, t, side="right") - 1
    return values[np.clip(i, 0, len(values) - 1)]


def held_from(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """:func:`held` of float ``values``, NaN before the first sample and without any."""
    if len(values) == 0:
        return np.full(np.shape(t), np.nan)
    out = held(t_src, np.asarray(values, dtype=np.float64), t)
    return np.where(t >= np.min(t_src), out, np.nan)
