"""``open_log(path) -> Flight``: any supported log, told apart by its content.

The first bytes decide (:mod:`replay.formats.detect`): ULog magic -> :mod:`replay.formats.ulog`,
MCAP magic
-> :mod:`replay.formats.mcap`, anything else is tried as a MAVLink tlog
(:mod:`replay.formats.tlog`), whose
reader says "not a ULog, MCAP or tlog" when no record makes sense. The extension is never
used. Every failure is a :class:`~replay.formats.detect.LogError` (a ValueError) of one line naming
the file: missing, a directory, empty, unreadable, of no known format, or with nothing
usable in it. A damaged file that still holds data opens, with warnings saying what was
skipped.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from flightdata.flight import Flight, clusters
from replay.formats.detect import LogError, check_file, sniff
from replay.formats.options import ReadOptions

#: Segments of data further apart than this are reported (a log holding several sessions).
SEGMENT_NOTE_GAP_S = 60.0
MAX_ERROR_TEXT = 160  # characters of an unexpected error's text in the one line


def open_log(path: Path | str, options: ReadOptions | None = None) -> Flight:
    """The flight in ``path`` (see the module doc; LogError when it cannot be read)."""
    path = check_file(path)
    kind = sniff(path)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            # numpy's "all-NaN slice" and the like would be stray lines on stderr
            warnings.simplefilter("ignore", RuntimeWarning)
            flight = _read(path, kind, options)
    except LogError:
        raise
    except MemoryError:
        raise LogError(f"{path}: too large to read into memory") from None
    except Exception as exc:  # a reader's bug must still be one line for the user
        text = str(exc).splitlines()[0][:MAX_ERROR_TEXT] if str(exc) else ""
        raise LogError(f"{path}: could not be read as {kind} ({type(exc).__name__}"
                       f"{': ' + text if text else ''})") from exc
    flight.warnings += _segments(flight)
    return flight


def _read(path: Path, kind: str, options: ReadOptions | None) -> Flight:
    if kind == "ulog":
        from replay.formats.ulog import read_ulog

        return read_ulog(path, options)
    if kind == "mcap":
        from replay.formats.mcap import read_mcap

        return read_mcap(path, options)
    from replay.formats.tlog import read_tlog

    return read_tlog(path, options)


def _segments(flight: Flight) -> list[str]:
    runs = clusters(table["t"] for table in flight.topics.values())
    gaps = [b[0] - a[1] for a, b in zip(runs, runs[1:], strict=False)]
    if not gaps or max(gaps) < SEGMENT_NOTE_GAP_S:
        return []
    spans = ", ".join(f"{a:.1f}-{b:.1f}" for a, b, _ in runs)
    return [f"the data fall in {len(runs)} separate time segments ({spans} s, time base "
            f"{flight.time_base}): gaps of up to {max(gaps):.0f} s without data"]


__all__ = ["Flight", "LogError", "ReadOptions", "open_log"]
