"""The warm-up: compile the numba kernels ahead of time, so that nothing waits for them.

``python -m aliv.commands.warmup [--if-needed] [--check]``; the module has the
``add_parser``/``run`` of a subcommand, so naming it in ``aliv/main.py``'s
COMMANDS makes it ``aliv warmup``.

The hot paths of :mod:`analysis` are numba kernels with ``cache=True``, and
``analysis/__init__.py`` keeps their machine code in ``~/.cache/aliv/numba/<hash of the
analysis sources>``. On a fresh clone that folder is empty, and whatever calls a kernel first
compiles it: ``aliv sim`` (the vehicle of ``aliv demo``) spends about half a minute of this
machine's time in its warm-up before it sends a single frame, and the demo shows an empty
scene meanwhile. This command calls every kernel once, through the paths that use them (the
simulated vehicle, the ground station's own estimate, the estimators' reruns over a log, the
closed-loop scenarios), so that numba writes them all to the cache; later processes load
them in a second or two. ``scripts/in-venv`` runs it after installing and whenever the cache
of the current sources is missing (``python -m aliv.commands.warmup
--if-needed``: a few milliseconds when it is there).

Why a command module and not ``analysis/warmup.py``: the warm-up has to go through the
ground station's and replay's entry points too (they choose the argument types numba
compiles for), and analysis/ imports neither of them; and a file outside analysis/ is not
part of the hash the cache is keyed on, so editing the warm-up does not throw away the
compiled kernels it exists to keep.

A complete warm-up leaves :data:`MARKER` in the cache folder, holding how long it took here
and how many kernels it compiled; ``aliv demo`` reads it to say whether (and about how long)
the vehicle will be compiling.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import pkgutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

import analysis  # sets NUMBA_CACHE_DIR to the folder of the current sources (module doc)

MARKER = "aliv-warmup.json"
#: What a warm-up took on a 2-core Debian machine with nothing else running (all stages);
#: used until this machine has timed one itself.
TYPICAL_S = 60.0
#: ... and the simulated vehicle's share of it: what ``aliv sim`` compiles before it sends.
TYPICAL_VEHICLE_S = 25.0


def cache_dir() -> Path:
    """Where numba keeps the kernels of the current analysis/ sources."""
    return Path(os.environ["NUMBA_CACHE_DIR"])


def is_warm() -> bool:
    """True once a complete warm-up ran for the current sources."""
    return (cache_dir() / MARKER).is_file()


def _timings(path: Path) -> dict[str, float]:
    """A marker's seconds per stage, if that warm-up compiled most of the kernels (one that
    found them cached says nothing about compiling)."""
    try:
        data = json.loads(path.read_text())
        if 2 * int(data["compiled"]) < int(data["kernels"]):
            return {}
        return {str(k): float(v) for k, v in data["stages_s"].items()}
    except (OSError, ValueError, KeyError, AttributeError, TypeError):
        return {}


def expected_seconds(stage: str | None = None) -> float:
    """About how long compiling takes here: as long as the newest warm-up that compiled (for
    earlier sources: the kernels change little from one edit to the next), else the
    typical figure. ``stage``: one stage's share (``"vehicle"``), else the whole warm-up."""
    markers = sorted(cache_dir().parent.glob(f"*/{MARKER}"),
                     key=lambda p: p.stat().st_mtime, reverse=True)
    for path in markers:
        stages = _timings(path)
        if stages:
            return stages.get(stage, 0.0) if stage else sum(stages.values())
    return TYPICAL_VEHICLE_S if stage == "vehicle" else TYPICAL_S


# --- the stages ---------------------------------------------------------------------------
def _vehicle() -> None:
    """``aliv sim``'s own start (its warm-up flight included), for both onboard estimators.
    The link is opened and closed: nothing is sent."""
    from analysis.estimators.registry import live_names
    from groundstation.autopilot.endpoint import SimSettings, build_simulation
    from groundstation.link.protocol import free_udp_port

    for estimator in live_names():
        endpoint = build_simulation(SimSettings(connect=f"udpout:127.0.0.1:{free_udp_port()}",
                                                estimator=estimator))
        endpoint.close()


def _ground_station() -> None:
    """The ground station's estimate (``aliv monitor``, ``aliv demo``): one second of a level
    vehicle's HIGHRES_IMU, SCALED_PRESSURE and LOCAL_POSITION_NED (the velocity aiding)
    through the station's ingest."""
    from flightdata.mavlink.dialect import mavlink
    from groundstation.station import GroundStation, StationConfig

    station = GroundStation(StationConfig())
    mav = mavlink.MAVLink(None, 1, 1)
    t_ns = station.clock()
    chunks: list[bytes] = []
    for i in range(250):
        frames = [mavlink.MAVLink_highres_imu_message(
            4000 * i + 1, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.25, 0.0, 0.0,
            20.0, 0x3F | (0x1C0 if i % 5 == 0 else 0) | 0x200, 0)]
        if i % 5 == 0:
            frames.append(mavlink.MAVLink_scaled_pressure_message(4 * i, 1013.25, 0.0, 2000, 0))
        if i % 8 == 0:
            frames.append(mavlink.MAVLink_local_position_ned_message(
                4 * i + 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        chunks.append(b"".join(bytes(f.pack(mav)) for f in frames))
    # a chunk at a time (a vehicle's pace), then a backlog as poll() reads it: one batch
    for i, chunk in enumerate(chunks[:50]):
        station.ingest(chunk, t_ns + 4_000_000 * i)
    station.ingest_chunks(chunks[50:], [t_ns + 4_000_000 * i for i in range(50, len(chunks))])
    station.close()


def _reruns() -> None:
    """``aliv estimate`` / ``aliv tune`` (the reruns with their innovations) and the plain
    offline runs, on a short synthetic flight."""
    from analysis.estimators import registry
    from analysis.estimators.altitude_kf import AltitudeKfConfig, run_altitude_kf
    from replay.estimate import estimate
    from replay.sensor_inputs import sensor_inputs
    from replay.synthetic import synthetic_flight

    flight = synthetic_flight(5.0)
    inp = sensor_inputs(flight)
    for name in registry.names():  # every registered estimator, and its own extra kernels
        estimate(flight, name)
        entry = registry.estimator(name)
        if entry.warm_up is not None:
            entry.warm_up(inp)
    baro = flight.topics["baro"]
    for store_cov in (False, True):
        run_altitude_kf(AltitudeKfConfig(), baro["t"], baro["pressure_pa"], store_cov=store_cov)


def _logs() -> None:
    """``aliv info``, ``estimate`` and ``batch`` on a tlog: its compiled record walk, frame
    checks and column decoders, on a few seconds of a vehicle written to a temporary tlog."""
    import struct
    import tempfile

    from flightdata.mavlink.dialect import mavlink
    from replay.formats.tlog import read_tlog

    mav = mavlink.MAVLink(None, 1, 1)
    records = bytearray()
    for i in range(500):
        t_us = 1_800_000_000_000_000 + 4000 * i
        msgs = [mavlink.MAVLink_highres_imu_message(4000 * i + 1, 0.0, 0.0, -9.81, 0.0, 0.0,
                                                    0.0, 0.2, 0.0, 0.4, 1013.25, 0.0, 0.0,
                                                    20.0, 0x1FFF, 0),
                mavlink.MAVLink_attitude_message(4 * i + 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)]
        if i % 5 == 0:
            msgs += [mavlink.MAVLink_scaled_pressure_message(4 * i + 1, 1013.25, 0.0, 2000, 0),
                     mavlink.MAVLink_servo_output_raw_message(4000 * i + 1, 0,
                                                              *([1500] * 16)),
                     mavlink.MAVLink_local_position_ned_message(4 * i + 1, 0.0, 0.0, 0.0, 0.0,
                                                                0.0, 0.0)]
        if i % 250 == 0:
            msgs.append(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
        for msg in msgs:
            records += struct.pack(">Q", t_us) + bytes(msg.pack(mav))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "warmup.tlog"
        path.write_bytes(bytes(records))
        read_tlog(path)


def _closed_loop() -> None:
    """``aliv scenario``: the closed-loop kernel (one scenario compiles it for all)."""
    from analysis.simulation.scenarios import run_scenario

    run_scenario("att-step-roll")


def _model() -> None:
    """The kernels no stage above reaches: those only the tests call from Python, and the
    in-flight weighting of the full EKF, which only a vibrating real flight turns on."""
    import numpy as np

    from analysis.estimators.full_ekf import FullEkfConfig
    from analysis.estimators.full_ekf_updates import accel_r_scales
    from analysis.model.airframe import ALIV3
    from analysis.model.rotors import forces_and_moments

    zeros = np.zeros(4)
    forces_and_moments(zeros, zeros, zeros, zeros, ALIV3.as_array())
    cfg = FullEkfConfig()
    accel_r_scales(np.tile([0.0, 0.0, -cfg.g], (4, 1)), float(cfg.g), float(cfg.inflate_scale),
                   float(cfg.gate))


#: (key, what it is, the call): in the order a newcomer meets them.
STAGES: tuple[tuple[str, str, Callable[[], None]], ...] = (
    ("vehicle", "the simulated vehicle (aliv sim, aliv demo)", _vehicle),
    ("ground", "the ground station's estimate (aliv monitor)", _ground_station),
    ("reruns", "the estimators over a log (aliv estimate, aliv tune)", _reruns),
    ("logs", "reading a tlog (aliv info, aliv estimate on a tlog)", _logs),
    ("closed_loop", "the closed loop (aliv scenario)", _closed_loop),
    ("others", "the kernels only real flights or the tests reach", _model),
)


def warm_up(stream: TextIO = sys.stderr) -> dict[str, float]:
    """Run every stage (numba compiles what its cache lacks), say how it goes on ``stream``,
    and leave the marker. Returns the seconds per stage."""
    about = expected_seconds()
    stream.write(f"aliv warmup: compiling the model's kernels (first run only, about "
                 f"{about:.0f} s)...\n")
    stream.flush()
    stages: dict[str, float] = {}
    for key, label, call in STAGES:
        stream.write(f"aliv warmup:   {label}... ")
        stream.flush()
        started = time.perf_counter()
        call()
        stages[key] = round(time.perf_counter() - started, 1)
        stream.write(f"{stages[key]:.1f} s\n")
        stream.flush()
    folder = cache_dir()
    if not (folder / MARKER).exists():  # the first warm-up of these sources did the compiling
        found = kernels()
        compiled = sum(1 for kernel in found.values() if kernel.stats.cache_misses)
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".{MARKER}.{os.getpid()}"
        tmp.write_text(json.dumps({"stages_s": stages, "kernels": len(found),
                                   "compiled": compiled}) + "\n")
        tmp.replace(folder / MARKER)  # atomic: a reader sees all of it or nothing
    stream.write(f"aliv warmup: done in {sum(stages.values()):.0f} s (cached in {folder})\n")
    stream.flush()
    return stages


def kernels() -> dict[str, Callable]:
    """Every numba kernel defined in analysis/ and flightdata/, by its dotted name."""
    from numba.core.dispatcher import Dispatcher

    import flightdata  # the frame splitter's kernels (flightdata.mavlink.framing)

    found: dict[str, Callable] = {}
    infos = [*pkgutil.walk_packages(analysis.__path__, "analysis."),
             *pkgutil.walk_packages(flightdata.__path__, "flightdata.")]
    for info in infos:
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if isinstance(obj, Dispatcher) and obj.py_func.__module__ == module.__name__:
                found[f"{module.__name__}.{name}"] = obj
    return found


def unreached() -> list[str]:
    """The kernels of analysis/ that nothing in this process has called: neither compiled
    or loaded here (numba lists its signatures) nor named by a kernel that was (a kernel
    loaded from the cache carries its callees' code, whose own dispatchers stay empty).
    After :func:`warm_up`, empty when the warm-up reaches every kernel."""
    found = kernels()
    names = {id(kernel): name for name, kernel in found.items()}
    reached = {name for name, kernel in found.items() if kernel.signatures}
    todo = list(reached)
    while todo:
        func = found[todo.pop()].py_func
        for global_name in func.__code__.co_names:
            callee = names.get(id(func.__globals__.get(global_name)))
            if callee is not None and callee not in reached:
                reached.add(callee)
                todo.append(callee)
    return sorted(set(found) - reached)


# --- the command ----------------------------------------------------------------------------
def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("warmup", description="Compile every numba kernel once, so that the first "
                                   "aliv demo, sim or estimate does not wait for them.")
    _add_options(p)
    p.set_defaults(run=run)


def _add_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--if-needed", action="store_true",
                   help="do nothing when the cache of the current sources is complete")
    p.add_argument("--check", action="store_true",
                   help="warm up, then list the kernels of analysis/ it did not reach (exit "
                        "1 if any)")


def run(args: argparse.Namespace) -> int:
    if args.if_needed and is_warm():
        return 0
    warm_up()
    if args.check:
        missing = unreached()
        for name in missing:
            sys.stdout.write(f"{name}\n")
        return 1 if missing else 0
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m aliv.commands.warmup``: what scripts/in-venv runs."""
    parser = argparse.ArgumentParser(prog="aliv warmup", description=__doc__.splitlines()[0])
    _add_options(parser)
    try:
        return run(parser.parse_args(argv))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())

