"""Hostile frames (issue 14): a seeded fuzz campaign against the ground station.

- ``fuzz_datagrams_per_s_survived``: fuzzed datagrams per wall second that the station
  decodes and records (raw frames and decoded messages) while a real vehicle's stream runs
  interleaved, one valid frame per 25 fuzzed datagrams: 50,000 of them (20,000 with
  ``--quick``). "Survived" means all of it held: no exception, every valid frame decoded and
  none counted lost, only the real vehicle listed, the tallies bounded, and the recording
  readable by ``aliv info``; otherwise the benchmark fails rather than print a figure.

- ``kernel_drops_pct``: a sender process floods ``aliv monitor``'s receive path (a station on
  ``udpin`` with the real recorder) with those fuzzed datagrams at about 90 kB/s, what a
  921600-baud link can carry, a vehicle's frame among every 25; the share of all datagrams
  sent that the kernel dropped before the station read them, from the kernel's own counter
  for the station's socket (the ``drops`` column of ``/proc/net/udp``).

The fuzzer (:func:`fuzzed_datagram`) is shared with tests/groundstation/test_flood.py.
"""

from __future__ import annotations

import contextlib
import io
import json
import multiprocessing
import random
import socket
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from flightdata.health import MAX_UNKNOWN_IDS
from flightdata.mavlink.dialect import mavlink
from flightdata.recording.writer import Recorder
from groundstation.link.connection import LinkConfig
from groundstation.station import GroundStation, StationConfig

VALID_EVERY = 25  # one real frame per this many fuzzed datagrams
T0_NS = 1_800_000_000 * 10**9


def _frame(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes:
    data = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return data


def vehicle_heartbeat() -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mavlink.MAV_STATE_ACTIVE, 3)


def attitude(i: int) -> mavlink.MAVLink_attitude_message:
    return mavlink.MAVLink_attitude_message(1000 + 20 * i, 0.01 * (i % 7), 0.02, 0.3, 0, 0, 0)


def fuzz_templates(sysid: int = 42) -> list[bytes]:
    """Real frames of another system (a ground station) to mangle: no fuzzed frame can pass
    for the vehicle's own, so the vehicle's frames can be counted exactly."""
    other = mavlink.MAVLink(None, sysid, 1)
    return [_frame(other, mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)),
            _frame(other, attitude(0)),
            _frame(other, mavlink.MAVLink_sys_status_message(
                0, 0, 0, 500, 12000, -1, 80, 0, 0, 0, 0, 0, 0))]


def fuzzed_datagram(rng: random.Random, templates: list[bytes]) -> bytes:
    """One hostile datagram: a bit-flipped copy of a real frame (the CRC catches it), a
    well-formed frame of an id no dialect has from any system id, a frame cut short, one
    whose length field lies, frames glued to noise, or plain noise."""
    kind = rng.randrange(6)
    base = bytearray(rng.choice(templates))
    if kind == 0:
        for _ in range(rng.randint(1, 4)):
            base[rng.randrange(len(base))] ^= 1 << rng.randrange(8)
        return bytes(base)
    if kind == 1:
        base[5] = rng.randint(2, 255)
        base[7:10] = rng.randbytes(3)
        return bytes(base)
    if kind == 2:
        return bytes(base[:rng.randrange(1, len(base))])
    if kind == 3:
        base[1] = rng.randrange(256)
        return bytes(base)
    if kind == 4:
        return rng.randbytes(rng.randrange(0, 40)) + bytes(base) + rng.randbytes(8)
    return rng.randbytes(rng.randrange(1, 300))


@dataclass(frozen=True)
class FuzzResult:
    datagrams: int
    valid_frames: int
    decoded_valid_frames: int
    lost_valid_frames: int
    vehicle_ids: list[int]
    bad_frames: int
    unknown_id_keys: int
    systems_kept: int
    systems_budget: int  # the vehicle, the fuzzer's ground station, the unheard budget
    recorder_error: str | None
    recording: Path
    wall_s: float

    def problems(self) -> list[str]:
        out = []
        if self.decoded_valid_frames != self.valid_frames or self.lost_valid_frames:
            out.append(f"{self.decoded_valid_frames} of {self.valid_frames} valid frames "
                       f"decoded, {self.lost_valid_frames} counted lost")
        if self.vehicle_ids != [1]:
            out.append(f"vehicles listed: {self.vehicle_ids}")
        if self.unknown_id_keys > MAX_UNKNOWN_IDS or self.systems_kept > self.systems_budget:
            out.append(f"tallies unbounded: {self.unknown_id_keys} unknown ids, "
                       f"{self.systems_kept} systems kept")
        if self.recorder_error:
            out.append(f"recording failed: {self.recorder_error}")
        return out


def fuzz_campaign(folder: Path, datagrams: int, seed: int = 14) -> FuzzResult:
    """``datagrams`` fuzzed datagrams interleaved with a vehicle's stream, into a station
    recording in ``folder`` (a fake clock: 0.5 ms of ground time per datagram)."""
    rng = random.Random(seed)
    templates = fuzz_templates()
    recorder = Recorder(folder)
    t_ns = T0_NS
    station = GroundStation(StationConfig(), recorder=recorder, clock=lambda: t_ns)
    vehicle = mavlink.MAVLink(None, 1, 1)
    valid = 0
    started = time.perf_counter()
    try:
        for i in range(datagrams):
            if i % VALID_EVERY == 0:
                msg = vehicle_heartbeat() if valid % 50 == 0 else attitude(valid)
                station.ingest(_frame(vehicle, msg), t_ns)
                valid += 1
            station.ingest(fuzzed_datagram(rng, templates), t_ns)
            t_ns += 500_000
        station.periodic(t_ns * 1e-9)
    finally:
        station.close()
    wall = time.perf_counter() - started
    health = station.health.components[(1, 1)]
    return FuzzResult(
        datagrams, valid, health.counts["HEARTBEAT"] + health.counts["ATTITUDE"], health.lost,
        station.vehicle_ids(), station.health.counters.bad_frames,
        len(station.health.counters.unknown_ids), len(station.vehicles),
        2 + station.decoder_config.max_unheard_systems, station.recorder_error,
        recorder.paths[0], wall)


def readable_by_info(recording: Path) -> bool:
    from aliv.main import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = main(["info", str(recording), "--json"])
    return code == 0 and bool(json.loads(out.getvalue()))


FLOOD_BYTES_PER_S = 90_000


def _flooder(port: int, seconds: float, sent: multiprocessing.Value) -> None:
    """The flood (a separate process): fuzzed datagrams paced at FLOOD_BYTES_PER_S, with
    the vehicle's frames among them."""
    rng = random.Random(14)
    templates = fuzz_templates()
    vehicle = mavlink.MAVLink(None, 1, 1)
    count, nbytes, valid = 0, 0, 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        start = time.monotonic()
        while (now := time.monotonic()) - start < seconds:
            due = start + nbytes / FLOOD_BYTES_PER_S
            if due > now:
                time.sleep(due - now)
            if count % VALID_EVERY == 0:
                data = _frame(vehicle, vehicle_heartbeat() if valid % 50 == 0
                              else attitude(valid))
                valid += 1
            else:
                data = fuzzed_datagram(rng, templates)
            sock.sendto(data, ("127.0.0.1", port))
            count += 1
            nbytes += len(data)
    sent.value = count


def kernel_drops(port: int) -> int:
    """The kernel's drop counter of the IPv4 UDP socket bound on loopback ``port``."""
    local = f"0100007F:{port:04X}"
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[1] == local:
            return int(fields[-1])
    raise RuntimeError(f"no UDP socket on 127.0.0.1:{port} in /proc/net/udp")


def _kernel_drops_pct(seconds: float) -> float:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ctx = multiprocessing.get_context("spawn")
    sent = ctx.Value("q", 0)
    with tempfile.TemporaryDirectory() as folder:
        station = GroundStation(StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{port}")),
                                recorder=Recorder(folder))
        flooder = ctx.Process(target=_flooder, args=(port, seconds, sent))
        flooder.start()
        try:
            deadline = time.monotonic() + seconds + 20.0  # a spawned child needs to import
            while flooder.is_alive() and time.monotonic() < deadline:
                station.poll(0.05)
            while station.poll(0.05):
                pass  # what is still queued
            drops = kernel_drops(port)
        finally:
            flooder.join(5)
            if flooder.is_alive():
                flooder.kill()
                flooder.join()
            station.close()
    if sent.value == 0:
        raise RuntimeError("the flood sent nothing")
    return 100.0 * drops / sent.value


def run(quick: bool = False) -> dict[str, float]:
    datagrams = 20_000 if quick else 50_000
    with tempfile.TemporaryDirectory() as folder:
        result = fuzz_campaign(Path(folder), datagrams)
        problems = result.problems()
        if not readable_by_info(result.recording):
            problems.append("the recording is not readable by aliv info")
    if problems:
        raise RuntimeError("the fuzz campaign was not survived: " + "; ".join(problems))
    return {"fuzz_datagrams_per_s_survived": round(result.datagrams / result.wall_s, 1),
            "kernel_drops_pct": round(_kernel_drops_pct(4.0 if quick else 10.0), 3)}
