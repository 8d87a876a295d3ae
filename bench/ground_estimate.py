"""The ground estimate's own cost per IMU sample, without the receive path around it.

``run(quick)`` feeds a vehicle's sensor stream (HIGHRES_IMU at 250 Hz with the magnetometer at
50 Hz, LOCAL_POSITION_NED at 30 Hz: the velocity aiding, SCALED_PRESSURE at 20 Hz) through
:class:`~groundstation.ground_estimate.GroundEstimate` as the station's hooks do, with the
station's periodic flush every 50 ms (its poll timeout), and returns microseconds per IMU
sample: ``ground_estimate_us_per_imu_sample`` for the estimate's calls alone (both default
estimators and the altitude KF), ``ground_estimate_us_per_imu_sample_with_buffers`` with the
rows appended to the ring buffers too (what the live path pays), and
``ground_estimate_us_per_imu_sample_block`` for the same events as numpy columns through one
:meth:`~groundstation.ground_estimate.GroundEstimate.take_block` and a flush (the station's
way with a poll's backlog; here the whole stream is one block, so it is the staging kernel's
and the batches' cost without a per-poll call). The messages and columns are built
beforehand; compile time is excluded (one warm-up pass). Issue 27 asks for at most about
5-8 us a sample, so the estimate keeps up at wire speed.

Run: ``python -m bench.ground_estimate [--quick]``.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from analysis.model.airframe import GRAVITY_M_S2
from flightdata.mavlink.dialect import mavlink
from flightdata.telemetry import VehicleTelemetry
from groundstation.ground_estimate import (
    EVENT_COLUMNS,
    IMU,
    PRESSURE,
    PRESSURE_PA,
    VD,
    VELOCITY,
    VN,
    XACC,
    GroundEstimate,
)

TICK_S = 0.004  # one IMU sample
FLUSH_S = 0.05  # the station's poll timeout: periodic() runs at least this often


def sensor_stream(seconds: float, seed: int = 0) -> list[tuple[str, object, float, float]]:
    """(kind, message, t_ground, t_boot) of a vehicle rocking gently: ``imu`` messages,
    ``velocity`` and ``pressure`` tuples of what the station's hooks pass on."""
    rng = np.random.default_rng(seed)
    out: list[tuple[str, object, float, float]] = []
    for k in range(int(round(seconds / TICK_S))):
        tb = 10.0 + k * TICK_S
        tg = 1000.0 + k * TICK_S
        phi, theta = 0.1 * math.sin(tb), 0.1 * math.cos(0.7 * tb)
        f = (GRAVITY_M_S2 * math.sin(theta), -GRAVITY_M_S2 * math.sin(phi) * math.cos(theta),
             -GRAVITY_M_S2 * math.cos(phi) * math.cos(theta))
        a = np.array(f) + rng.normal(0.0, 0.05, 3)
        w = (0.1 * math.cos(tb), -0.07 * math.sin(0.7 * tb), 0.0) + rng.normal(0.0, 0.01, 3)
        fields = 0x3F | 0x1000 | (0x1C0 if k % 5 == 0 else 0)
        out.append(("imu", mavlink.MAVLink_highres_imu_message(
            int(tb * 1e6), *a, *w, 0.2, 0.01, 0.43, 1013.25, 0.0, 0.0, 25.0, fields, 0), tg, tb))
        if k % 8 == 0:  # 31 Hz
            out.append(("velocity", (0.1 * math.sin(tb), 0.2, 0.0), tg, tb))
        if k % 12 == 0:  # 21 Hz
            out.append(("pressure", 101325.0 + rng.normal(0.0, 2.0), tg, tb))
    return out


def _feed(stream: list[tuple[str, object, float, float]], buffers: bool) -> tuple[float, int]:
    """Seconds spent and IMU samples fed."""
    estimate = GroundEstimate(1)
    telemetry = VehicleTelemetry(1)
    flush = getattr(estimate, "flush", None)
    next_flush = stream[0][2] + FLUSH_S
    n_imu = 0
    t0 = time.process_time()
    for kind, value, tg, tb in stream:
        if kind == "imu":
            n_imu += 1
            rows = estimate.imu(value, tg, tb)
            if buffers:
                for name, block in rows:
                    telemetry.append_block(name, block)
        elif kind == "velocity":
            estimate.velocity(tb, value)
        else:
            estimate.pressure(value, tg)
        if flush is not None and tg >= next_flush:
            next_flush = tg + FLUSH_S
            rows = flush()
            if buffers:
                for name, block in rows:
                    telemetry.append_block(name, block)
    elapsed = time.process_time() - t0
    assert estimate.aided_samples > 0.9 * n_imu - 100, "the aiding did not run"
    return elapsed, n_imu


Columns = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def columns(stream: list[tuple[str, object, float, float]]) -> Columns:
    """The stream as the station's decoded columns: kinds, t_ground, t_boot, values."""
    n = len(stream)
    kinds = np.zeros(n, dtype=np.int8)
    t_ground, t_boot, values = np.zeros(n), np.zeros(n), np.zeros((n, EVENT_COLUMNS))
    for i, (kind, value, tg, tb) in enumerate(stream):
        t_ground[i], t_boot[i] = tg, tb
        if kind == "imu":
            m = value
            kinds[i] = IMU
            values[i, XACC:] = (m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro, m.xmag,
                                m.ymag, m.zmag, m.abs_pressure, m.temperature,
                                m.fields_updated)
        elif kind == "velocity":
            kinds[i] = VELOCITY
            values[i, VN:VD + 1] = value
        else:
            kinds[i] = PRESSURE
            values[i, PRESSURE_PA] = value
    return kinds, t_ground, t_boot, values


def _feed_block(block: Columns) -> tuple[float, int]:
    """Seconds spent and IMU samples fed, the events as one block."""
    estimate = GroundEstimate(1)
    t0 = time.process_time()
    estimate.take_block(*block)
    estimate.flush()
    elapsed = time.process_time() - t0
    n_imu = int(np.sum(block[0] == IMU))
    assert estimate.samples == n_imu and estimate.aided_samples > 0.9 * n_imu - 100
    return elapsed, n_imu


def run(quick: bool = False) -> dict[str, float]:
    stream = sensor_stream(10.0 if quick else 60.0)
    block = columns(stream)
    _feed(stream[:2000], True)  # compiles the kernels
    _feed_block(columns(stream[:2000]))

    def best(buffers: bool) -> float:
        return min(s / n for s, n in (_feed(stream, buffers) for _ in range(5))) * 1e6

    block_us = min(s / n for s, n in (_feed_block(block) for _ in range(5))) * 1e6
    return {"ground_estimate_us_per_imu_sample": round(best(False), 2),
            "ground_estimate_us_per_imu_sample_with_buffers": round(best(True), 2),
            "ground_estimate_us_per_imu_sample_block": round(block_us, 2)}


if __name__ == "__main__":
    import json

    print(json.dumps(run("--quick" in sys.argv[1:]), indent=2))
