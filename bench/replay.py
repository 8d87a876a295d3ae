"""Speed of the log readers (:mod:`replay`) on the real logs in ``../shared/flights``.

* ``tlog_msgs_per_s``: flight.tlog (23 min of a real ArduCopter radio link, 76,791 records,
  MAVLink 1, 1,314 broken frames) read into the flight schema with
  :func:`replay.formats.tlog.read_tlog` (records split and CRC-checked in compiled passes, the
  schema's messages decoded as the live ground station's decoder does, the most frequent in
  numpy columns, the rest counted), records per second, best of the repeats.
* ``pymavlink_msgs_per_s``: pymavlink's own tlog reader on the same file in the same run,
  ``mavutil.mavlink_connection(path)`` and a ``recv_match()`` loop to the end (messages it
  returns per second, best of the repeats). It only decodes; ours also fills the schema.
* ``ulog_mb_per_s``: quadrotor_local.ulg (3.9 MB, 92 s) through
:func:`replay.formats.reader.open_log`
  into the flight schema (pyulog's load and the conversion), MB per second, best of repeats.

Without ``../shared/flights`` the keys are there with null values and
``replay_bench_skipped`` says why. Run: ``python -m bench --only bench.replay [--quick]``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

FLIGHTS = Path(__file__).resolve().parents[1].parent / "shared" / "flights"
TLOG = FLIGHTS / "tlog" / "flight.tlog"
ULOG = FLIGHTS / "ulog" / "quadrotor_local.ulg"
KEYS = ("tlog_msgs_per_s", "pymavlink_msgs_per_s", "ulog_mb_per_s")


def _best(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    best, result = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def _pymavlink_count(path: Path) -> int:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path))
    n = 0
    try:
        while conn.recv_match() is not None:
            n += 1
    finally:
        conn.close()
    return n


def run(quick: bool) -> dict[str, object]:
    missing = [p for p in (TLOG, ULOG) if not p.is_file()]
    if missing:
        return {**dict.fromkeys(KEYS), "replay_bench_skipped":
                f"{', '.join(str(p) for p in missing)} absent (the real logs live in "
                "../shared/flights beside the clone)"}
    from replay.formats.reader import open_log
    from replay.formats.tlog import read_tlog, split_records

    repeats = 2 if quick else 5
    records = len(split_records(TLOG.read_bytes()))
    ours_s, flight = _best(lambda: read_tlog(TLOG), repeats)
    theirs_s, count = _best(lambda: _pymavlink_count(TLOG), repeats)
    ulog_s, _ = _best(lambda: open_log(ULOG), repeats)
    mb = ULOG.stat().st_size / 1e6
    return {
        "tlog_msgs_per_s": round(records / ours_s),
        "pymavlink_msgs_per_s": round(count / theirs_s),
        "ulog_mb_per_s": round(mb / ulog_s, 1),
        "tlog_records": records,
        "pymavlink_messages": count,
        "tlog_read_s": round(ours_s, 3),
        "pymavlink_read_s": round(theirs_s, 3),
        "tlog_vs_pymavlink": round(theirs_s / ours_s, 2),
        "tlog_rows": sum(flight.samples(k) for k in flight.topics),
        "ulog_file_mb": round(mb, 2),
        "ulog_read_s": round(ulog_s, 3),
    }
