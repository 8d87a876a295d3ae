"""PX4 ULog files into a :class:`~flightdata.flight.Flight` (through pyulog).

pyulog loads the log; :mod:`replay.formats.ulog_topics` turns the topics the flight is made of
(:data:`ULOG_TOPICS`) into schema topics. What pyulog prints (it warns on stdout, which would
spoil ``aliv info --json``) is captured into the warnings, and any exception it raises on a
damaged file becomes one :class:`~replay.formats.detect.LogError` line. Every file is first walked
header by header (:func:`replay.formats.ulog_scan.walks_to_end`, ~4 ms/MB): when that or pyulog
finds
damage, :mod:`replay.formats.ulog_scan` says what was skipped, and pyulog reads the file through a
watch that stops it going round in circles (pyulog 1.3 can loop forever on a damaged file).

Reported in ``Flight.warnings``: corruption (bytes skipped, records dropped per topic, a cut
last message), Unix-time stamps (``time_base`` "unix"), appended data, logging dropouts,
backward / repeated stamps, extra instances, output units that are not PWM microseconds and
repairs (accelerometer re-timed, old sensor_baro in mbar). Time base "boot" otherwise.
"""

from __future__ import annotations

import contextlib
import io
import time
from pathlib import Path
from typing import Any

import numpy as np

from flightdata.flight import Flight, plain_text, robust_span
from flightdata.topics import Table
from replay.formats import ulog_topics as tp
from replay.formats.detect import LogError
from replay.formats.options import ReadOptions
from replay.formats.output_names import apply_names, decide, enum_name, ulog_can_be_aliv3
from replay.formats.px4_names import version_text
from replay.formats.ulog_scan import scan, walks_to_end, without_damage

#: The ULog topics the flight is made of (pyulog loads every topic: the others are checked
#: for backward time stamps and account for corruption).
ULOG_TOPICS = [
    "sensor_combined", "vehicle_magnetometer", "sensor_mag", "vehicle_air_data", "sensor_baro",
    "vehicle_attitude", "vehicle_local_position", "vehicle_attitude_setpoint",
    "vehicle_local_position_setpoint", "vehicle_status", "actuator_outputs",
    "actuator_motors", "actuator_servos", "vehicle_gps_position", "sensor_gps",
    "battery_status", "vehicle_attitude_groundtruth", "vehicle_local_position_groundtruth",
    "vehicle_global_position_groundtruth", "estimator_status_flags", "estimator_status",
    "vehicle_rates_setpoint", "vehicle_angular_velocity", "rate_ctrl_status",
    "hover_thrust_estimate",
]
EPOCH_US = 1.0e15  # a stamp beyond this (31 years) is Unix time, not time since boot
MAX_LISTED = 6  # topics named in one warning line
STRAY_AFTER_S = 60.0  # a stamp this long after the flight's data is a stray


class _Runaway(Exception):
    """pyulog keeps reading the same headers: it is going round in circles on damage."""


class _BoundedFile(io.BufferedReader):
    """The file as pyulog reads it, watched for a loop: pyulog 1.3 can loop forever on a
    damaged definitions section (near the end of the file it seeks back further than it
    read). It reads each message header with ``read(3)``; real progress, however slow (a
    byte at a time through a zero-filled range), reads each header further on than the last,
    and a loop does not, so ``STALL_READS`` header reads without a new furthest one stop it.
    Only for files that are not clean (the Python-level read costs 40 % on a clean one)."""

    STALL_READS = 100_000
    HEADER = 3

    def __init__(self, raw: io.RawIOBase | io.BytesIO) -> None:
        super().__init__(raw, 1 << 16)  # type: ignore[arg-type]
        self._pos = 0
        self._furthest_header = -1
        self._stalled = 0

    def read(self, size: int | None = -1) -> bytes:
        if size == self.HEADER:
            if self._pos > self._furthest_header:
                self._furthest_header = self._pos
                self._stalled = 0
            else:
                self._stalled += 1
                if self._stalled > self.STALL_READS:
                    raise _Runaway(f"going round before byte {self._furthest_header}")
        data = super().read(size)
        self._pos += len(data)
        return data

    def seek(self, offset: int, whence: int = 0) -> int:
        self._pos = super().seek(offset, whence)
        return self._pos


def _load(path: Path, clean: bool, data: bytes | None = None) -> tuple[Any, list[str]]:
    """pyulog's ULog of the file (or of ``data``, a repaired copy), and what it printed."""
    from pyulog import ULog

    printed = io.StringIO()
    source: Any
    if data is not None:
        source = _BoundedFile(io.BytesIO(data))
    else:
        source = str(path) if clean else _BoundedFile(io.FileIO(path, "r"))
    try:
        with contextlib.redirect_stdout(printed):
            ulog = ULog(source, disable_str_exceptions=True)
    except MemoryError:
        raise LogError(f"{path}: too large to load") from None
    except _Runaway as exc:
        raise LogError(f"{path}: a damaged ULog that pyulog cannot get through (it keeps "
                       f"{exc})") from None
    except Exception as exc:  # pyulog raises anything from struct.error to KeyError
        text = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
        raise LogError(f"{path}: not a readable ULog ({text})") from None
    finally:
        if not isinstance(source, str):
            source.close()
    lines = [line.strip() for line in printed.getvalue().splitlines() if line.strip()]
    return ulog, lines


def _number(value: Any) -> float | None:
    """A parameter's value as a float; None when a damaged log made it bytes or text."""
    if isinstance(value, bool | int | float):
        return float(value)
    return None


def _numbers(items: Any) -> tuple[dict[str, float], list[str]]:
    out: dict[str, float] = {}
    bad: list[str] = []
    for key, raw in items:
        value = _number(raw)
        if value is None:
            bad.append(str(key))
        else:
            out[str(key)] = value
    return out, bad


def _is_epoch(ulog: Any) -> bool:
    if ulog.start_timestamp > EPOCH_US:
        return True
    firsts = [int(d.data["timestamp"][0]) for d in ulog.data_list if len(d.data["timestamp"])]
    return bool(firsts) and float(np.median(firsts)) > EPOCH_US


def read_ulog(path: Path, options: ReadOptions | None = None) -> Flight:
    """The flight in a ULog file (LogError when it has no flight topic or cannot be read)."""
    options = options or ReadOptions()
    buf = path.read_bytes()
    clean = walks_to_end(buf)
    ulog, warnings = _load_with_repair(path, buf, clean)
    parameters, bad = _numbers(ulog.initial_parameters.items())
    if bad:
        warnings.append(f"{len(bad)} parameters whose value is not a number (damaged): "
                        f"{', '.join(bad[:MAX_LISTED])}{' ...' if len(bad) > MAX_LISTED else ''}")
    boot = not _is_epoch(ulog)
    if not boot:
        warnings.append("time stamps are Unix time (since 1970), not time since boot: "
                        "time base unix")
    warnings += _appended_and_dropouts(ulog)
    data = tp.UlogData.from_ulog(ulog, boot, parameters)
    topics, outputs, units = _topics(data)
    vehicle = _vehicle(ulog, parameters)
    if outputs is not None:
        warnings += _outputs(outputs, units, parameters, options, vehicle)
    warnings += data.notes + _time_notes(data) + _unused_topics(ulog, topics)
    if not topics:
        have = sorted({d.name for d in ulog.data_list})
        damaged = "; the file is damaged" if ulog.file_corruption or not clean else ""
        raise LogError(f"{path}: no flight topics in the ULog (it has "
                       f"{', '.join(have) if have else 'no data at all'}{damaged})")
    if "imu" not in topics:
        warnings.append("no IMU: the log has no sensor_combined")
    changes = [(ts * 1e-6, str(name), value) for ts, name, raw in ulog.changed_parameters
               if (value := _number(raw)) is not None]
    return Flight(format="ulog", path=path, topics=topics, vehicle=vehicle,
                  parameters=parameters, messages=_messages(ulog), warnings=warnings,
                  time_base="boot" if boot else "unix", parameter_changes=changes,
                  sources={k: data.sources.get(k, "") for k in topics})


def load_ulog(path: Path) -> tuple[Any, list[str]]:
    """pyulog's ULog of the file, read as :func:`read_ulog` reads it (a damaged file watched,
    read again without its damage if pyulog goes round in circles on it; topics without a
    timestamp field dropped), and the warnings about the file itself. For the raw topics
    (:mod:`replay.formats.tables`)."""
    buf = path.read_bytes()
    return _load_with_repair(path, buf, walks_to_end(buf))


def _load_with_repair(path: Path, buf: bytes, clean: bool) -> tuple[Any, list[str]]:
    """pyulog's ULog and the warnings about the file itself (what pyulog printed, what was
    damaged); a file pyulog goes round in circles on is read again without its damage."""
    repaired = None
    try:
        ulog, printed = _load(path, clean)
    except LogError as exc:
        if clean or "cannot get through" not in str(exc):
            raise
        res = scan(buf)
        if not res.skipped and not res.truncated_bytes:
            raise
        ulog, printed = _load(path, False, without_damage(buf, res))
        repaired = (f"pyulog went round in circles on the damage: read again with the "
                    f"{len(res.skipped)} damaged ranges ({res.skipped_bytes} bytes) cut out")
    warnings = [f"pyulog: {line}" for line in printed]
    if ulog.file_corruption or not clean:
        warnings += _corruption(buf, ulog)
    if repaired:
        warnings.append(repaired)
    stampless = sorted({d.name for d in ulog.data_list if "timestamp" not in d.data})
    if stampless:  # a damaged format lost its timestamp field: such data cannot be placed
        ulog.data_list[:] = [d for d in ulog.data_list if "timestamp" in d.data]
        warnings.append(f"topics whose format has no timestamp field (damaged), skipped: "
                        f"{', '.join(stampless[:MAX_LISTED])}"
                        f"{' ...' if len(stampless) > MAX_LISTED else ''}")
    return ulog, warnings


def _topics(data: tp.UlogData) -> tuple[dict[str, Table], Table | None, dict[int, str]]:
    """The schema topics the log has; actuator_outputs (also among them) and its units."""
    found: dict[str, Table | None] = dict(tp.topic_tables(data))
    outputs, units = tp.actuator_outputs(data)
    found["actuator_outputs"] = outputs
    return {k: v for k, v in found.items() if v is not None and len(v["t"])}, outputs, units


def _messages(ulog: Any) -> list[tuple[float, str, str]]:
    """Logged messages, plain and tagged, in time order; PX4's ANSI colours taken out."""
    logged = list(ulog.logged_messages)
    for tagged in ulog.logged_messages_tagged.values():
        logged += tagged
    out = [(m.timestamp * 1e-6, m.log_level_str(), plain_text(m.message)) for m in logged]
    return sorted(out, key=lambda m: m[0])


def _time_notes(data: tp.UlogData) -> list[str]:
    out = []
    for counts, what in ((data.backward, "backward time stamps (data put in time order)"),
                         (data.repeated, "rows repeating the previous time stamp (dropped)")):
        if counts:
            listed = ", ".join(f"{k} {n}" for k, n in counts.items())
            out.append(f"{what}: {listed}")
    return out


def _unused_topics(ulog: Any, topics: dict[str, Table]) -> list[str]:
    """Backward stamps and stray far stamps in topics the flight does not use (they do not
    touch the flight, but say that the log is odd)."""
    start, end = robust_span(tab["t"] for tab in topics.values())
    scale = 1e-6
    backward, strays = [], []
    for d in ulog.data_list:
        if d.name in ULOG_TOPICS:
            continue
        name = f"{d.name}{f'[{d.multi_id}]' if d.multi_id else ''}"
        ts = d.data["timestamp"]
        n = int(np.count_nonzero(ts[1:] < ts[:-1])) if ts.shape[0] > 1 else 0
        if n:
            backward.append(f"{name} {n}")
        t = ts.astype(np.float64) * scale
        far = t > end + STRAY_AFTER_S  # a latched topic may well predate the data: not odd
        if ts.shape[0] and far.any() and np.isfinite(end):
            strays.append(f"{name} {int(far.sum())} at {t[far][0]:.1f} s")
    out = []
    for found, what in ((backward, "backward time stamps in topics not used for the flight"),
                        (strays, f"time stamps far after the data ({start:.1f}-{end:.1f} s"
                                 ", not in its span)")):
        if found:
            more = f" and {len(found) - MAX_LISTED} more" if len(found) > MAX_LISTED else ""
            out.append(f"{what}: {', '.join(found[:MAX_LISTED])}{more}")
    return out


def _corruption(buf: bytes, ulog: Any) -> list[str]:
    """What pyulog skipped, from a header walk of the file."""
    res = scan(buf)
    out = []
    if ulog.file_corruption:
        out.append("pyulog found corrupt data and skipped what it could not parse")
    if res.skipped:
        first, size = res.skipped[0]
        zeros = not buf[first:first + size].strip(b"\0")
        what = "zero bytes (never written)" if zeros else "bytes that make no ULog message"
        more = (f"; {len(res.skipped) - 1} more ranges, {res.skipped_bytes} bytes in all"
                if len(res.skipped) > 1 else "")
        out.append(f"{size} {what} skipped at byte {first} of {res.size_bytes}{more}")
    if res.unknown_ids:
        ids = ", ".join(str(i) for i in sorted(res.unknown_ids))
        out.append(f"{sum(res.unknown_ids.values())} data records of message ids nothing "
                   f"subscribed to ({ids}): bit errors, skipped")
    have = {(d.name, d.multi_id): len(d.data["timestamp"]) for d in ulog.data_list}
    lost = {key: n - have.get(key, 0) for key, n in res.records_of().items()
            if n > have.get(key, 0)}
    if lost:
        ranked = sorted(lost.items(), key=lambda kv: -kv[1])
        named = ", ".join(f"{name}{f'[{m}]' if m else ''} {n}"
                          for (name, m), n in ranked[:MAX_LISTED])
        more = f" and {len(ranked) - MAX_LISTED} more topics" if len(ranked) > MAX_LISTED else ""
        out.append(f"{sum(lost.values())} data records dropped (wrong size or lost while "
                   f"resynchronising): {named}{more}")
    if res.truncated_bytes:
        out.append(f"the file is cut off: its last message is incomplete ({res.truncated_bytes}"
                   " bytes not read)")
    return out


def _appended_and_dropouts(ulog: Any) -> list[str]:
    out = []
    if ulog.has_data_appended:
        offsets = getattr(ulog, "_appended_offsets", [])
        where = f" at bytes {', '.join(map(str, offsets))}" if offsets else ""
        out.append(f"the log has appended data{where} (e.g. a crash dump): read with the rest")
    if ulog.dropouts:
        durations = [d.duration for d in ulog.dropouts]
        out.append(f"{len(durations)} logging dropouts, {sum(durations)} ms of data lost "
                   f"(longest {max(durations)} ms)")
    return out


def _outputs(outputs: Table, units: dict[int, str], parameters: dict[str, float],
             options: ReadOptions, vehicle: dict[str, str]) -> list[str]:
    out = []
    vehicle["actuator_outputs_units"] = ", ".join(f"{m}: {u}" for m, u in units.items())
    if len(units) > 1:
        out.append(f"actuator_outputs: {len(units)} instances, all kept (port = instance "
                   f"{', '.join(map(str, units))})")
    for multi, unit in units.items():
        if unit == "esc_raw":
            peak = np.nanmax(np.column_stack(
                [outputs[f"servo{i}"][outputs["port"] == multi] for i in range(1, 17)]))
            out.append(f"actuator_outputs instance {multi}: raw ESC units, not PWM "
                       f"microseconds (values up to {peak:.0f})")
    could_be, why = ulog_can_be_aliv3(parameters)
    named = decide(options.name_outputs, could_be)
    apply_names(outputs, options.output_mapping, named)
    if named:
        vehicle["output_names"] = "m1..s_theta4 from channels " + ", ".join(
            f"{name}=servo{i + 1}" for i, name in enumerate(options.output_mapping))
        if not could_be:
            out.append(f"actuator_outputs named by the ALIV3's output mapping as asked, "
                       f"although {why}")
    else:
        vehicle["output_names"] = f"raw channels servo1..16 only ({why})"
    return out


def _vehicle(ulog: Any, parameters: dict[str, float]) -> dict[str, str]:
    info = ulog.msg_info_dict
    name = info.get("sys_name")
    out: dict[str, str] = {"autopilot": name if isinstance(name, str) and name else "PX4"}
    release = info.get("ver_sw_release")
    version = version_text(release) if isinstance(release, int) else None
    git = info["ver_sw"][:8] if isinstance(info.get("ver_sw"), str) else ""
    firmware = " ".join(x for x in (version, f"(git {git})" if git else "") if x)
    if firmware:
        out["firmware"] = firmware
    for key, name in (("ver_hw", "hardware"), ("ver_hw_subtype", "hardware_subtype"),
                      ("ver_sw_branch", "branch"), ("sys_os_name", "os"),
                      ("sys_mcu", "mcu"), ("sys_uuid", "uuid"), ("sys_toolchain_ver",
                                                                 "toolchain")):
        if isinstance(info.get(key), str) and info[key]:
            out[name] = info[key]
    if "MAV_TYPE" in parameters:
        out["vehicle_type"] = enum_name("MAV_TYPE", int(parameters["MAV_TYPE"]))
    if "SYS_AUTOSTART" in parameters:
        out["airframe"] = str(int(parameters["SYS_AUTOSTART"]))
    out["sysid"] = str(int(parameters.get("MAV_SYS_ID", 1)))
    boot_utc = info.get("boot_time_utc_us")
    if isinstance(boot_utc, int) and 0 < boot_utc < 2**62:
        out["boot_time_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                             time.gmtime(int(boot_utc) * 1e-6))
    return out
