"""Throughput of the MCAP recorder (flightdata.recording.writer) on the live ground station's
path.

One "message" is what the ground station records per MAVLink message received: its raw frame
on ``/mavlink/raw`` plus its decoded fields as JSON on ``/mavlink/<TYPE>``. Decoding is not
timed (the fields are decoded beforehand): only the recorder's calls are, sustained over many
chunks (compression, chunk writes and fsync included), on one core.

``run(quick)`` returns ``recorder_msgs_per_s``, ``recorder_bytes_per_msg`` (file bytes per
message, zstd) and the extras: the rate with the standard library's JSON instead of orjson,
with lz4 and without compression, the cost of closing a chunk by age and of an fsync.
Run: ``python -m bench --only bench.recording [--quick]``.
"""

from __future__ import annotations

import math
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from analysis.model.airframe import GRAVITY_M_S2
from flightdata.recording import json_encoding  # noqa: E402
from flightdata.recording.writer import Recorder  # noqa: E402


def traffic(n: int, seed: int = 1) -> list[tuple[bytes, str, dict, int, int]]:
    """``n`` received messages as (frame, type, fields, sysid, compid): a PX4-like mix."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink.MAVLink(None)
    out: list[tuple[bytes, str, dict, int, int]] = []
    for i in range(n):
        t = i * 0.004
        kind = i % 10
        if kind < 4:
            msg = mavlink.MAVLink_highres_imu_message(
                int(t * 1e6), 0.1 * math.sin(t), 0.2, -GRAVITY_M_S2, 0.01, 0.02 * math.cos(t), 0.03,
                0.2, 0.0, 0.4, 1013.2, 0.01, 0.5, 21.5, 0x1FFF, 0)
        elif kind < 7:
            msg = mavlink.MAVLink_attitude_message(
                int(t * 1e3), 0.1 * math.sin(t), 0.05 * math.cos(t), 0.3 * t, 0.01, 0.02, 0.03)
        elif kind < 9:
            msg = mavlink.MAVLink_servo_output_raw_message(
                int(t * 1e6), 0, *[1500 + (i + k) % 400 for k in range(16)])
        else:
            msg = mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0x81, 0x60000, 4, 3)
        frame = bytes(msg.pack(mav))
        decoded = parser.parse_buffer(frame)[0]
        out.append((frame, decoded.get_type(), decoded.to_dict(), 1, 1))
    return out


def _record(folder: Path, data: list, repeats: int, **kwargs) -> tuple[float, float]:
    """Messages per second (best of ``repeats``) and file bytes per message."""
    best = math.inf
    size_per_msg = 0.0
    for r in range(repeats):
        sub = folder / f"run{r}"
        rec = Recorder(sub, **kwargs)
        raw, message = rec.raw, rec.message
        t = time.time_ns()
        t0 = time.perf_counter()
        for i, (frame, msg_type, fields, sysid, compid) in enumerate(data):
            ts = t + i * 250_000
            raw(ts, frame)
            message(ts, msg_type, fields, sysid, compid)
        rec.close()
        best = min(best, time.perf_counter() - t0)
        size_per_msg = sum(p.stat().st_size for p in rec.paths) / len(data)
        shutil.rmtree(sub)
    return len(data) / best, size_per_msg


def _chunk_close_cost(folder: Path, data: list, n: int) -> float:
    """Microseconds to end a small open chunk (as the age rule does each second)."""
    rec = Recorder(folder / "flush", max_chunk_age_s=3600, fsync_interval_s=None)
    costs = []
    for k in range(n):
        for frame, msg_type, fields, sysid, compid in data[k * 50:(k + 1) * 50]:
            rec.raw(k, frame)
            rec.message(k, msg_type, fields, sysid, compid)
        t0 = time.perf_counter()
        rec.flush()
        costs.append(time.perf_counter() - t0)
    rec.close()
    return statistics.median(costs) * 1e6


def _fsync_cost(folder: Path, n: int) -> float:
    """Milliseconds per fsync after writing one second of a busy link (~120 kB)."""
    path = folder / "fsync.bin"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT)
    costs = []
    try:
        for _ in range(n):
            os.write(fd, os.urandom(120_000))
            t0 = time.perf_counter()
            os.fsync(fd)
            costs.append(time.perf_counter() - t0)
    finally:
        os.close(fd)
    return statistics.median(costs) * 1e3


def run(quick: bool) -> dict:
    n = 30_000 if quick else 200_000
    repeats = 2 if quick else 3
    data = traffic(n)
    folder = Path(tempfile.mkdtemp(prefix="aliv-bench-recording-"))
    try:
        rate, size = _record(folder, data, repeats)
        results = {
            "recorder_msgs_per_s": round(rate),
            "recorder_bytes_per_msg": round(size, 1),
            "recorder_json_backend": json_encoding.JSON_BACKEND,
        }
        saved = json_encoding.fast_dumps
        json_encoding.fast_dumps = json_encoding.stdlib_dumps
        try:
            results["recorder_msgs_per_s_stdlib_json"] = round(_record(folder, data, repeats)[0])
        finally:
            json_encoding.fast_dumps = saved
        rate_lz4, size_lz4 = _record(folder, data, repeats, compression="lz4")
        rate_none, size_none = _record(folder, data, repeats, compression="none")
        results.update({
            "recorder_msgs_per_s_lz4": round(rate_lz4),
            "recorder_bytes_per_msg_lz4": round(size_lz4, 1),
            "recorder_msgs_per_s_uncompressed": round(rate_none),
            "recorder_bytes_per_msg_uncompressed": round(size_none, 1),
            "recorder_raw_frame_bytes_mean": round(sum(len(d[0]) for d in data) / n, 1),
            "recorder_chunk_close_us": round(_chunk_close_cost(folder, data, 40), 1),
            "recorder_fsync_ms": round(_fsync_cost(folder, 20 if quick else 50), 3),
        })
        return results
    finally:
        shutil.rmtree(folder, ignore_errors=True)
