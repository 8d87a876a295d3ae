"""Speed of the live ground station: throughput of the receive path, and loopback latency.

* ``live_msgs_per_s``: pre-packed frames of a realistic mix (per second: HIGHRES_IMU 250,
  ATTITUDE 50, ATTITUDE_QUATERNION 50, SERVO_OUTPUT_RAW 50, LOCAL_POSITION_NED 30,
  ATTITUDE_TARGET 20, SCALED_PRESSURE 20, POSITION_TARGET_LOCAL_NED 10,
  ACTUATOR_OUTPUT_STATUS 10, SYS_STATUS 1, HEARTBEAT 1), grouped in datagrams as PX4 sends
  them (what is due in one 4 ms loop), handed to ``GroundStation.ingest_chunks`` in batches of
  poll's ``max_chunks`` (256), as the live loop reads them at saturation - its code path after
  ``recv``: the compiled frame split, decoding, ring buffers, time sync, health, and the
  recording with the real MCAP :class:`~flightdata.recording.writer.Recorder` (each chunk's
  raw bytes, poses, Foxglove's channels: the default), then the end of the poll
  (``periodic``), timed until the recorder's last chunk is written (``flush()``: everything
  is in the file; not the file's final fsync). One core.
  Also given: the same with the ground estimate (both EKFs and the KF on every IMU sample),
  without recording, in 4 KiB stream chunks (serial/TCP), with the recorder in a writer
  process (:class:`~flightdata.recording.process.RecorderProcess`, two cores, timed until
  the child has written everything, the decoded JSON channels included), with the decoded
  JSON channels written inline too (``_record_messages``, ``monitor --record-messages``),
  and pymavlink's ``parse_buffer`` alone on the same bytes, for scale.
  ``live_msgs_per_s_per_datagram``: ``ingest`` of each datagram alone (a poll at a vehicle's
  pace reads one or two). The variants and the parse run interleaved; the rates are the
  best of each.
* ``live_vs_parse_ratio``: a variant's rate over pymavlink's parse measured side by side:
  each run of a variant is paired with a parse of the same bytes just before and just after
  it, its ratio taken against the faster of the two, and the key is the median of those
  ratios over the rounds (issue 27's target is 1.0; ``live_vs_parse_ratio_with_ground_
  estimate``'s 0.8). This machine's speed swings by a third from one second to the next
  (a noisy neighbour: no steal time shows), so a ratio of two bests taken seconds apart
  can be off by as much; the pairs meet the same machine. ``live_vs_parse_ratio_best`` is
  ``live_msgs_per_s`` over ``parse_buffer_only_msgs_per_s``, for comparison.
  ``live_vs_parse_ratio_no_recording`` is the ceiling any recorder design can reach
  (decoding, health and ring buffers alone). The machine's 1-minute load average is given
  before and after (``live_load_average_1min_before``, ``_after``).
* ``live_latency_p99_ms``: a sender process sends HIGHRES_IMU at 250 Hz (with ATTITUDE and
  SERVO_OUTPUT_RAW at 50 Hz) over loopback UDP, each stamped with its Unix send time; the
  station's receive loop takes the difference when the sample has been decoded and stored.

Run: ``python -m bench.live [--quick]`` or ``python -m bench --only bench.live``.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import socket
import statistics
import sys
import tempfile
import time

import numpy as np

from analysis.model.airframe import GRAVITY_M_S2
from flightdata.mavlink.dialect import mavlink, px4_custom_mode
from groundstation.ground_estimate import GroundEstimateConfig
from groundstation.link.connection import LinkConfig
from groundstation.link.protocol import open_connection
from groundstation.station import GroundStation, StationConfig

MIX_HZ = {"HIGHRES_IMU": 250, "ATTITUDE": 50, "ATTITUDE_QUATERNION": 50,
          "SERVO_OUTPUT_RAW": 50, "LOCAL_POSITION_NED": 30, "ATTITUDE_TARGET": 20,
          "SCALED_PRESSURE": 20, "POSITION_TARGET_LOCAL_NED": 10, "ACTUATOR_OUTPUT_STATUS": 10,
          "SYS_STATUS": 1, "HEARTBEAT": 1}
TICK_S = 0.004
#: chunks poll() reads at most before decoding them together (its max_chunks)
POLL_CHUNKS = 256


def _message(name: str, t: float, rng: np.random.Generator):
    ms, us = int(t * 1000), int(t * 1e6)
    roll, pitch, yaw = 0.1 * math.sin(t), 0.1 * math.cos(0.7 * t), 0.01 * t
    if name == "HIGHRES_IMU":
        a = rng.normal(0, 0.05, 3) + (0.0, 0.0, -GRAVITY_M_S2)
        return mavlink.MAVLink_highres_imu_message(us, *a, *rng.normal(0, 0.01, 3), 0.2, 0.01,
                                                   0.43, 1013.25, 0, 0, 25, 0x1FFF, 0)
    if name == "ATTITUDE":
        return mavlink.MAVLink_attitude_message(ms, roll, pitch, yaw, 0.01, 0.02, 0.03)
    if name == "ATTITUDE_QUATERNION":
        return mavlink.MAVLink_attitude_quaternion_message(ms, 1, 0, 0, 0, 0, 0, 0, [0] * 4)
    if name == "SERVO_OUTPUT_RAW":
        return mavlink.MAVLink_servo_output_raw_message(us & 0xFFFFFFFF, 0,
                                                        *[1226 + i for i in range(16)])
    if name == "LOCAL_POSITION_NED":
        return mavlink.MAVLink_local_position_ned_message(ms, 0.1, 0.2, -1.0, 0, 0, 0)
    if name == "ATTITUDE_TARGET":
        return mavlink.MAVLink_attitude_target_message(ms, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)
    if name == "SCALED_PRESSURE":
        return mavlink.MAVLink_scaled_pressure_message(ms, 1013.25, 0.0, 2500, 0)
    if name == "POSITION_TARGET_LOCAL_NED":
        return mavlink.MAVLink_position_target_local_ned_message(ms, 1, 0, 0, 0, -1, 0, 0, 0,
                                                                 0, 0, 0, 0, 0)
    if name == "ACTUATOR_OUTPUT_STATUS":
        return mavlink.MAVLink_actuator_output_status_message(us, 0xFF, [0.5] * 32)
    if name == "SYS_STATUS":
        return mavlink.MAVLink_sys_status_message(0, 0, 0, 200, 12600, 500, 80, 0, 0, 0, 0, 0,
                                                  0)
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR,
                                             mavlink.MAV_AUTOPILOT_PX4, 0, px4_custom_mode(3),
                                             mavlink.MAV_STATE_STANDBY, 3)


def make_datagrams(seconds: float) -> tuple[list[bytes], int]:
    """(datagrams, message count): ``seconds`` of the mix, one datagram per 4 ms tick."""
    mav = mavlink.MAVLink(None, 1, 1)
    rng = np.random.default_rng(0)
    ticks = int(round(seconds / TICK_S))
    every = {name: round(1.0 / (hz * TICK_S)) for name, hz in MIX_HZ.items()}
    datagrams, count = [], 0
    for k in range(ticks):
        t = 10.0 + k * TICK_S
        parts = []
        for name, n in every.items():
            if k % n == 0:
                parts.append(bytes(_message(name, t, rng).pack(mav)))
                mav.seq = (mav.seq + 1) % 256
                count += 1
        if parts:
            datagrams.append(b"".join(parts))
    return datagrams, count


def _throughput(chunks: list[bytes], n_msgs: int, ground_estimate: bool = False,
                datagrams: bool = True, record: bool = True, writer_process: bool = False,
                record_messages: bool | None = None, batch: int = POLL_CHUNKS) -> float:
    from flightdata.recording.process import RecorderProcess
    from flightdata.recording.writer import Recorder

    with tempfile.TemporaryDirectory() as folder:
        config = StationConfig(datagrams=datagrams, record_messages=record_messages,
                               ground_estimate=GroundEstimateConfig() if ground_estimate
                               else None)
        recorder = None
        if record:
            recorder = RecorderProcess(folder) if writer_process else Recorder(folder)
        station = GroundStation(config, recorder=recorder)
        t_ns = time.time_ns()
        t0 = time.perf_counter()
        decoded = 0
        times = [t_ns + i * 4_000_000 for i in range(len(chunks))]
        if batch == 1:  # a chunk at a time (a vehicle's pace: one datagram per poll)
            for chunk, t in zip(chunks, times, strict=True):
                decoded += station.ingest(chunk, t)
        else:  # as poll() hands a backlog over, at saturation
            for lo in range(0, len(chunks), batch):
                decoded += station.ingest_chunks(chunks[lo:lo + batch], times[lo:lo + batch])
                station.periodic(times[min(lo + batch, len(chunks)) - 1] * 1e-9)  # poll's end
        # the end of a poll: what waits for it (the ground estimate's last batch) is done
        station.periodic((t_ns + len(chunks) * 4_000_000) * 1e-9)
        if recorder is not None:  # timed: every message is written (a writer process's too),
            recorder.flush()  # but not the file's end, whose fsync is not throughput
        elapsed = time.perf_counter() - t0
        station.close()
        assert station.recorder_error is None, station.recorder_error
        if recorder is not None:  # every chunk (and, decoded, every message) is in the file
            wanted = len(chunks) + (n_msgs if writer_process or record_messages else 0)
            assert recorder.message_count >= wanted, (recorder.message_count, wanted)
    assert decoded == n_msgs, (decoded, n_msgs)
    return n_msgs / elapsed


def _parse_only(chunks: list[bytes], n_msgs: int) -> float:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    t0 = time.perf_counter()
    for chunk in chunks:
        parser.parse_buffer(chunk)
    return n_msgs / (time.perf_counter() - t0)


def _sender(port: int, seconds: float) -> None:
    """The latency test's vehicle (a separate process): IMU at 250 Hz stamped with Unix time."""
    conn = open_connection(f"udpout:127.0.0.1:{port}", 1, 1)
    m = conn.mav
    m.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3)
    start = time.monotonic()
    k = 0
    while True:
        due = start + k * TICK_S
        now = time.monotonic()
        if now - start > seconds:
            break
        if due > now:
            time.sleep(due - now)
        if k % 250 == 0:
            m.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3)
        if k % 5 == 0:
            ms = int((time.monotonic() - start) * 1000) + 1
            m.attitude_send(ms, 0.1, 0.2, 0.3, 0, 0, 0)
            m.servo_output_raw_send(ms * 1000, 0, *([1500] * 16))
        m.highres_imu_send(time.time_ns() // 1000, 0, 0, -GRAVITY_M_S2, 0, 0, 0, 0.2, 0, 0.4,
                           1013.25, 0, 0, 25, 0x1FFF, 0)
        k += 1
    conn.close()


def _latency(seconds: float) -> dict[str, float]:
    from flightdata.recording.writer import Recorder

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    latencies: list[float] = []

    def on_message(msg, _t: float) -> None:
        if msg._type == "HIGHRES_IMU":
            latencies.append(time.time_ns() / 1e3 - msg.time_usec)

    with tempfile.TemporaryDirectory() as folder:
        station = GroundStation(StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{port}")),
                                recorder=Recorder(folder))
        station.message_hooks.append(on_message)
        ctx = multiprocessing.get_context("spawn")
        sender = ctx.Process(target=_sender, args=(port, seconds))
        sender.start()
        try:
            deadline = time.monotonic() + seconds + 20.0  # a spawned child needs to import
            while sender.is_alive() and time.monotonic() < deadline:
                station.poll(0.05)
            station.poll(0.05)
        finally:
            sender.join(5)
            if sender.is_alive():
                sender.kill()
                sender.join()
            station.close()
    lat_ms = np.array(latencies[250:] or latencies) / 1000.0  # skip the first second
    return {"live_latency_p50_ms": round(float(np.percentile(lat_ms, 50)), 3),
            "live_latency_p99_ms": round(float(np.percentile(lat_ms, 99)), 3),
            "live_latency_max_ms": round(float(lat_ms.max()), 3),
            "live_latency_samples": float(len(lat_ms))}


def run(quick: bool = False) -> dict[str, float]:
    seconds = 20.0 if quick else 50.0
    repeats = 2 if quick else 5
    datagrams, n = make_datagrams(seconds)
    stream = b"".join(datagrams)
    chunks = [stream[i:i + 4096] for i in range(0, len(stream), 4096)]
    _throughput(datagrams[:500], _count(datagrams[:500]), ground_estimate=True)  # warm up

    variants: dict[str, dict] = {
        "live_msgs_per_s": {},  # decode + ring buffers + time sync + health + recording
        "live_msgs_per_s_with_ground_estimate": {"ground_estimate": True},
        "live_msgs_per_s_no_recording": {"record": False},
        "live_msgs_per_s_4k_chunks": {"chunks": chunks, "datagrams": False},
        "live_msgs_per_s_writer_process": {"writer_process": True},
        # the decoded JSON channels written inline too (--record-messages)
        "live_msgs_per_s_record_messages": {"record_messages": True},
        # ingest() per datagram, as poll() at a vehicle's pace
        "live_msgs_per_s_per_datagram": {"batch": 1},
    }
    out: dict[str, float] = {"live_bench_messages": float(n),
                             "live_load_average_1min_before": round(os.getloadavg()[0], 2)}
    # interleaved, each run of a variant between two parses: its ratio meets the machine the
    # variant met (the module doc)
    runs: dict[str, list[float]] = {name: [] for name in (*variants, "parse")}
    ratios: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(repeats):
        parse = _parse_only(datagrams, n)
        runs["parse"].append(parse)
        for name, kw in variants.items():
            kw = dict(kw)
            rate = _throughput(kw.pop("chunks", datagrams), n, **kw)
            after = _parse_only(datagrams, n)
            runs[name].append(rate)
            runs["parse"].append(after)
            ratios[name].append(rate / max(parse, after))
            parse = after
    for name in variants:
        out[name] = round(max(runs[name]))
    out["parse_buffer_only_msgs_per_s"] = round(max(runs["parse"]))
    for key, name in (("live_vs_parse_ratio", "live_msgs_per_s"),
                      ("live_vs_parse_ratio_with_ground_estimate",
                       "live_msgs_per_s_with_ground_estimate"),
                      ("live_vs_parse_ratio_no_recording", "live_msgs_per_s_no_recording"),
                      ("live_vs_parse_ratio_writer_process", "live_msgs_per_s_writer_process"),
                      ("live_vs_parse_ratio_record_messages",
                       "live_msgs_per_s_record_messages"),
                      ("live_vs_parse_ratio_per_datagram", "live_msgs_per_s_per_datagram")):
        out[key] = round(statistics.median(ratios[name]), 3)
    out["live_vs_parse_ratio_best"] = round(
        out["live_msgs_per_s"] / out["parse_buffer_only_msgs_per_s"], 3)
    out.update(_latency(3.0 if quick else 10.0))
    out["live_load_average_1min_after"] = round(os.getloadavg()[0], 2)
    return out


def _count(datagrams: list[bytes]) -> int:
    parser = mavlink.MAVLink(None)
    return sum(len(parser.parse_buffer(d) or ()) for d in datagrams)


if __name__ == "__main__":
    import json

    print(json.dumps(run("--quick" in sys.argv[1:]), indent=2))
