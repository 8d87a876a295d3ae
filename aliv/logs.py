"""Flight logs in Python (a notebook, a script): open a log, list its topics, get one as a
numpy structured array or a pandas DataFrame.

::

    from aliv.logs import open_log

    log = open_log("flight.ulg")         # a PX4 ULog, a MAVLink tlog or an MCAP file
    log.topics                           # ['actuator_outputs_0', ..., 'sensor_combined_0', ...]
    imu = log.table("sensor_combined")   # numpy structured array (the only instance, _0)
    imu["timestamp"], imu["gyro_rad[0]"]
    df = log.dataframe("sensor_combined_0")  # pandas, when it is installed
    log.flight()                         # the same log in aliv's flight schema (Flight)

The topics are the log's own, named as it names them and as ``aliv export`` writes them
(:mod:`replay.formats.tables`): a ULog's topics and multi-instances as pyulog's ``ulog2csv``
names its files (``sensor_combined_0``, ``timestamp`` in µs first, arrays as ``name[i]``), a
tlog's MAVLink message types (``ATTITUDE``: ``time_s``, ``sysid``, ``compid``, the fields), an
MCAP file's channels (``/flight/imu``: ``log_time`` in ns, a JSON message's keys).
:meth:`Log.flight` is what every ``aliv`` command reads instead: the flight schema's topics
in SI units on one time base (:mod:`flightdata.schema`).

It lives in the ``aliv`` package, beside the command line, as the other way in for a person:
it may wire any tower (a live link's tables beside a log's, one day), and nothing of aliv's
imports it. A log that cannot be read raises :class:`~replay.formats.detect.LogError` (a
ValueError) of one line; a topic the log lacks, a KeyError naming a few it has.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from flightdata.flight import Flight
from replay.formats.detect import LogError
from replay.formats.reader import open_log as open_flight
from replay.formats.tables import LogTables, read_tables, unknown_names

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Log", "LogError", "open_log"]


class Log:
    """One log's topics (see the module doc). Tables are built on first use and kept."""

    def __init__(self, tables: LogTables) -> None:
        self._tables = tables
        self._flight: Flight | None = None

    @property
    def path(self) -> Path:
        return self._tables.path

    @property
    def format(self) -> str:
        """``"ulog"``, ``"tlog"`` or ``"mcap"``: told by the file's content."""
        return self._tables.format

    @property
    def topics(self) -> list[str]:
        """The names of the log's tables, in order."""
        return list(self._tables.names)

    @property
    def time_column(self) -> str:
        """Every table's first column: ``timestamp`` (ULog, µs, as logged), ``time_s`` (tlog:
        the record's time, s since 1970) or ``log_time`` (MCAP, ns)."""
        return self._tables.time_column

    @property
    def notes(self) -> list[str]:
        """What was left out or repaired while reading (damage, unknown or broken frames)."""
        return list(self._tables.notes)

    def table(self, name: str) -> np.ndarray:
        """The topic ``name`` as a numpy structured array (``arr["timestamp"]``,
        ``arr.dtype.names``). A ULog topic's own name (``sensor_combined``) stands for its
        one instance; with several, name the one you want (``sensor_accel_1``)."""
        return self._tables.table(self._resolve(name))

    def dataframe(self, name: str) -> pd.DataFrame:
        """The topic ``name`` as a pandas DataFrame, one column per field (pandas is not a
        dependency of aliv: ImportError saying how to get it when it is missing)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Log.dataframe needs pandas, which is not installed: pip install "
                              "pandas (or use Log.table for a numpy array)") from None
        table = self.table(name)
        return pd.DataFrame({column: table[column] for column in table.dtype.names or ()})

    def flight(self) -> Flight:
        """The log in aliv's flight schema, as ``aliv info``, ``estimate`` and the rest read
        it (read on first use)."""
        if self._flight is None:
            self._flight = open_flight(self._tables.path)
        return self._flight

    def _resolve(self, name: str) -> str:
        tables = self._tables
        if name in tables.names:
            return name
        instances = tables.instances.get(name, [])
        if len(instances) == 1:
            return instances[0]
        if instances:
            raise KeyError(f"{name} has {len(instances)} instances in {tables.path}: "
                           f"{', '.join(instances)}")
        raise KeyError(unknown_names([name], tables))

    def __repr__(self) -> str:
        return f"Log({str(self.path)!r}, {self.format}, {len(self._tables.names)} topics)"


def open_log(path: Path | str) -> Log:
    """The log at ``path``, a PX4 ULog, MAVLink tlog or MCAP file (LogError when it cannot be
    read)."""
    return Log(read_tables(path))
