"""The per-log work of ``aliv batch``: what a worker runs for one log.

Each task calls the function its single-log command calls (``info``:
:func:`replay.summary.summarize`, ``estimate``: :func:`replay.estimate.estimate`, ``tune``:
:func:`replay.tune.tune` with :func:`replay.tune_json.tune_json`, ``identify``:
:func:`replay.identify.identify`, ``vibration``: ``replay.vibration.vibration_report``,
``report``: :func:`replay.flight_report.flight_report`, its page written into
``TaskOptions.report_dir``), so a catalogue row holds the figures ``aliv <task> LOG --json``
prints. :func:`process_log` reads
the log once and returns one row per task: the file's facts (hash, format, vehicle, firmware,
start, duration, topics), the status (``ok`` or ``error`` with its one-line message), the
whole JSON, and its figures flattened into typed columns (:data:`COLUMNS`).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flightdata.flight import Flight, JsonValue

TASKS = ("info", "estimate", "tune", "identify", "vibration", "report")
ANGLES = ("roll", "pitch", "yaw")
SERVOS = ("s_phi2", "s_phi4", "s_theta2", "s_theta4")
ACTUATORS = ("m1", "m2", "m3", "m4", *SERVOS)
#: the knobs of the built-in estimators (``Estimator.knobs``) given typed columns (any other
#: knob a later search adds still gets a ``tuned_<name>`` column, a double)
TUNE_KNOBS = ("q_angle", "q_bias", "r_acc", "r_acc_aided", "r_acc_flight", "r_mag", "q_phi",
              "q_theta", "q_psi", "r_ax", "r_ay", "r_phi_mag", "r_theta_mag", "r_nz")


def aliv_version() -> str:
    try:
        return version("aliv")
    except PackageNotFoundError:  # pragma: no cover - a source tree without its metadata
        return "unknown"


@dataclass(frozen=True)
class TaskOptions:
    """What changes a task's result besides the log and aliv's version (part of the resume
    key: a row done with other options is redone)."""

    #: the attitude EKF of ``estimate`` and ``tune``: "full" or "seed"
    estimator: str = "full"
    #: ``tune``: the held-back last fraction of each flight
    holdout: float = 0.4
    #: ``tune``: reruns at most per log
    max_evaluations: int = 150
    #: ``report``: the folder the flight reports are written into (one per log)
    report_dir: str = ""

    def key(self, task: str) -> str:
        """The options ``task`` depends on, as canonical JSON."""
        used = {"info": (), "identify": (), "vibration": (), "estimate": ("estimator",),
                "tune": ("estimator", "holdout", "max_evaluations"),
                "report": ("estimator", "report_dir")}[task]
        values = asdict(self)
        return json.dumps({k: values[k] for k in used}, sort_keys=True)


#: The typed columns of a catalogue row ("string", "double", "int64", "bool",
#: "list<string>", "list<double>", "timestamp"); vibration's figures are added as
#: ``vibration_*`` columns by :func:`flatten_generic`.
COLUMNS: dict[str, str] = {
    "path": "string", "name": "string", "sha256": "string", "size_bytes": "int64",
    "task": "string", "status": "string", "error": "string",
    "aliv_version": "string", "options": "string", "elapsed_s": "double",
    "done_at": "timestamp",
    "format": "string", "vehicle": "string", "firmware": "string", "hardware": "string",
    "sysid": "string", "time_base": "string", "start_time": "timestamp", "start_s": "double",
    "duration_s": "double", "topics": "list<string>", "parameters": "int64",
    "log_warnings": "int64",
    # estimate
    "estimator": "string", "reference": "string", "samples": "int64",
    **{f"attitude_rmse_{a}": "double" for a in ANGLES},
    **{f"attitude_max_{a}": "double" for a in ANGLES},
    "roll_pitch_rmse": "double", "altitude_rmse_m": "double", "altitude_max_m": "double",
    "nis_inside_95": "double",
    # tune
    "tune_objective": "string", "tune_objective_before": "double",
    "tune_objective_after": "double", "tune_held_back_before": "double",
    "tune_held_back_after": "double", "tune_evaluations": "int64", "improved": "bool",
    "tuned_q": "list<double>", "tuned_r": "list<double>",
    **{f"tuned_{k}": "double" for k in TUNE_KNOBS},
    # identify
    "identify_supported": "bool", "airborne_s": "double",
    **{f"trim_{s}_us{part}": "double" for s in SERVOS for part in ("", "_lo", "_hi")},
    **{f"effectiveness_{a}{part}": "double" for a in ACTUATORS for part in ("", "_lo", "_hi")},
    # report
    "report_path": "string", "report_bytes": "int64",
    **{f"step_{figure}_{a}": "double" for a in ANGLES
       for figure in ("rise_time_s", "overshoot_pct", "delay_s")},
    "result_json": "string",
}


def file_sha256(path: str) -> tuple[str, int]:
    """The file's sha256 (hex) and size: run on the worker, which reads the file anyway."""
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            digest.update(chunk)
            size += len(chunk)
    return digest.hexdigest(), size


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v) if math.isfinite(v) else None


def _file_facts(summary: dict[str, Any]) -> dict[str, Any]:
    vehicle = summary.get("vehicle") or {}
    start = summary.get("data_start")
    start_time = None
    if summary.get("time_base") == "unix" and start is not None:
        start_time = datetime.fromtimestamp(start, UTC)
    return {
        "format": summary.get("format"), "vehicle": vehicle.get("vehicle_type"),
        "firmware": vehicle.get("firmware"), "hardware": vehicle.get("hardware"),
        "sysid": None if vehicle.get("sysid") is None else str(vehicle.get("sysid")),
        "time_base": summary.get("time_base"), "start_time": start_time,
        "start_s": _num(start), "duration_s": _num(summary.get("duration_s")),
        "topics": list(summary.get("topics") or {}),
        "parameters": summary.get("parameters"),
        "log_warnings": len(summary.get("warnings") or []),
    }


def flatten_estimate(data: dict[str, Any]) -> dict[str, Any]:
    rmse = data.get("attitude_rmse_deg") or {}
    peak = data.get("attitude_max_deg") or {}
    return {
        "estimator": data.get("estimator"), "reference": data.get("reference"),
        "samples": data.get("samples"),
        **{f"attitude_rmse_{a}": _num(rmse.get(a)) for a in ANGLES},
        **{f"attitude_max_{a}": _num(peak.get(a)) for a in ANGLES},
        "roll_pitch_rmse": _num(data.get("roll_pitch_rmse_deg")),
        "altitude_rmse_m": _num(data.get("altitude_rmse_m")),
        "altitude_max_m": _num(data.get("altitude_max_m")),
        "nis_inside_95": _num(data.get("nis_inside_95")),
    }


def flatten_tune(data: dict[str, Any]) -> dict[str, Any]:
    held = data.get("held_back_objective") or {}
    out = {
        "estimator": data.get("estimator"), "tune_objective": data.get("objective"),
        "tune_objective_before": _num(data.get("objective_before")),
        "tune_objective_after": _num(data.get("objective_after")),
        "tune_held_back_before": _num(held.get("before")),
        "tune_held_back_after": _num(held.get("after")),
        "tune_evaluations": data.get("evaluations"), "improved": data.get("improved"),
        "tuned_q": [float(v) for v in data.get("Q") or []],
        "tuned_r": [float(v) for v in data.get("R") or []],
    }
    for name, values in (data.get("parameters") or {}).items():
        out[f"tuned_{name}"] = _num(values.get("after"))
    after = data.get("after") or {}
    rmse = after.get("attitude_rmse_deg") or {}
    out.update({f"attitude_rmse_{a}": _num(rmse.get(a)) for a in ANGLES})
    out["nis_inside_95"] = _num(after.get("nis_inside_95"))
    return out


def flatten_identify(data: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"identify_supported": data.get("supported"),
                           "airborne_s": _num(data.get("airborne_s"))}
    for prefix, names, key, unit in (("trim", SERVOS, "servo_trim_us", "_us"),
                                     ("effectiveness", ACTUATORS, "effectiveness", "")):
        for name in names:
            est = (data.get(key) or {}).get(name) or {}
            ci = est.get("ci95") or [None, None]
            out[f"{prefix}_{name}{unit}"] = _num(est.get("value"))
            out[f"{prefix}_{name}{unit}_lo"] = _num(ci[0])
            out[f"{prefix}_{name}{unit}_hi"] = _num(ci[1])
    return out


#: keys of a generic JSON left out of the columns: spectra (in ``result_json``) and labels
GENERIC_SKIP = ("spectrum", "source", "unit", "file", "format", "note", "thresholds")
#: a list of objects (peaks) gives columns for its first few items only
GENERIC_ITEMS = 3
#: longer number lists (spectra) stay in ``result_json`` only
GENERIC_LIST = 16


def flatten_generic(prefix: str, data: JsonValue) -> dict[str, Any]:
    """Scalars of nested dicts as ``prefix_key_subkey`` columns (numbers as floats), short
    lists of numbers as float lists, the first items of lists of objects as
    ``prefix_key_0_subkey``: for a task whose JSON has no fixed layout here (vibration).
    Spectra and labels (:data:`GENERIC_SKIP`) are left to ``result_json``."""
    out: dict[str, Any] = {}
    if isinstance(data, dict):
        for k, v in data.items():
            if not any(word in str(k) for word in GENERIC_SKIP):
                out.update(flatten_generic(f"{prefix}_{k}", v))
    elif isinstance(data, bool) or data is None or isinstance(data, str):
        out[prefix] = data
    elif isinstance(data, int | float):
        out[prefix] = _num(data)
    elif isinstance(data, list | tuple) and data:
        if all(isinstance(v, dict) for v in data):
            for i, item in enumerate(data[:GENERIC_ITEMS]):
                out.update(flatten_generic(f"{prefix}_{i}", item))
        elif len(data) <= GENERIC_LIST and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in data):
            out[prefix] = [float(v) if math.isfinite(v) else math.nan for v in data]
    return out


def _run_info(flight: Any, path: str, options: TaskOptions) -> tuple[dict, dict]:
    from replay.summary import summarize

    data = summarize(flight)
    return data, {}


def _run_estimate(flight: Any, path: str, options: TaskOptions) -> tuple[dict, dict]:
    from replay.estimate import estimate

    data = estimate(flight, options.estimator, None, Path(path).name).summary
    return data, flatten_estimate(data)


def _run_tune(flight: Any, path: str, options: TaskOptions) -> tuple[dict, dict]:
    from replay.references import preferred_reference, references
    from replay.sensor_inputs import sensor_inputs
    from replay.tune import tune
    from replay.tune_json import tune_json

    name = Path(path).name
    inputs = sensor_inputs(flight, name)
    ref = preferred_reference(references(flight, inputs.t0))
    result = tune(inputs, options.estimator, ref, None, options.holdout, None,
                  options.max_evaluations)
    data = tune_json(result, inputs, ref, name)
    return data, flatten_tune(data)


def _run_identify(flight: Any, path: str, options: TaskOptions) -> tuple[dict, dict]:
    from analysis.model.airframe import ALIV3
    from replay.identify import identify

    data = identify(flight, ALIV3, source=path).as_dict()
    return data, flatten_identify(data)


def vibration_function() -> Callable[[Any], dict]:
    """``replay.vibration.vibration_report``; ValueError (one line) when this aliv has none."""
    try:
        module = importlib.import_module("replay.vibration")
    except ModuleNotFoundError as exc:
        if exc.name != "replay.vibration":
            raise
        raise ValueError("--do vibration: this aliv has no vibration analysis "
                         "(replay.vibration)") from None
    fn = getattr(module, "vibration_report", None)
    if fn is None:
        raise ValueError("--do vibration: replay.vibration has no vibration_report()")
    return fn


def _run_vibration(flight: Any, path: str, options: TaskOptions) -> tuple[dict, dict]:
    data = vibration_function()(flight)
    return data, flatten_generic("vibration", data)


def report_file(report_dir: str, path: str) -> Path:
    """Where the report of the log at ``path`` goes: its name with .html, and 8 hex digits of
    its path's hash, so that two logs of one name in two folders do not overwrite each
    other."""
    tag = hashlib.sha256(str(Path(path).resolve()).encode()).hexdigest()[:8]
    return Path(report_dir) / f"{Path(path).stem}-{tag}.html"


def _run_report(flight: Any, path: str, options: TaskOptions) -> tuple[dict, dict]:
    from replay.flight_report import ReportOptions, flight_report, write_flight_report

    if not options.report_dir:
        raise ValueError("--do report: no folder for the reports (TaskOptions.report_dir)")
    report = flight_report(flight, ReportOptions(options.estimator))
    out = report_file(options.report_dir, path)
    size = write_flight_report(out, report)
    data = {**report.as_json(), "output": str(out), "size_bytes": size}
    columns: dict[str, Any] = {"report_path": str(out), "report_bytes": size}
    for axis in ANGLES:
        fig = report.step_response.get(axis)
        for figure in ("rise_time_s", "overshoot_pct", "delay_s"):
            columns[f"step_{figure}_{axis}"] = (_num(fig.get(figure)) if isinstance(fig, dict)
                                                else None)
    return data, columns


RUNNERS: dict[str, Callable[[Any, str, TaskOptions], tuple[dict, dict]]] = {
    "info": _run_info, "estimate": _run_estimate, "tune": _run_tune,
    "identify": _run_identify, "vibration": _run_vibration, "report": _run_report,
}


def _json_text(data: Any) -> str:
    """The task's JSON without its run time (the row has ``elapsed_s``): the same work gives
    the same text."""
    if isinstance(data, dict):
        data = {k: v for k, v in data.items() if k != "elapsed_s"}
    return json.dumps(data, sort_keys=True, default=str,
                      allow_nan=True).replace("NaN", "null").replace("Infinity", "null")


def read_flight(path: str) -> Flight:
    """The log as a flight, or ValueError with one line naming the file (as every command
    reports a bad log)."""
    from replay.formats.reader import open_log

    try:
        return open_log(Path(path))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise ValueError(_one_line(exc) or f"{path}: cannot read it") from None
    except Exception as exc:  # any other reader failure is a log we cannot read either
        raise ValueError(f"{path}: cannot read it as a ULog, tlog or MCAP log "
                         f"({_one_line(exc)})") from None


def process_log(path: str, sha256: str, size: int, tasks: tuple[str, ...],
                options: TaskOptions) -> list[dict[str, Any]]:
    """One row per task for the log in ``path`` (module doc). Never raises for a bad log or a
    failing task: the row says ``status="error"`` with the one-line message."""
    base = {"path": path, "name": Path(path).name, "sha256": sha256, "size_bytes": size,
            "aliv_version": aliv_version()}
    rows = []
    started = time.perf_counter()
    try:
        flight = read_flight(path)
        from replay.summary import summarize

        facts = _file_facts(summarize(flight))
        read_error = None
    except Exception as exc:
        flight, facts, read_error = None, {}, _one_line(exc)
    read_s = time.perf_counter() - started
    for task in tasks:
        t0 = time.perf_counter()
        row = {**base, **facts, "task": task, "options": options.key(task)}
        if read_error is not None:
            row.update(status="error", error=read_error)
        else:
            try:
                data, columns = RUNNERS[task](flight, path, options)
                row.update(columns, status="ok", error=None, result_json=_json_text(data))
            except Exception as exc:  # a task that fails on this log is its row's error
                row.update(status="error", error=_one_line(exc))
        row["elapsed_s"] = round(time.perf_counter() - t0 + read_s / len(tasks), 4)
        row["done_at"] = datetime.now(UTC)
        rows.append(row)
    return rows


@dataclass(frozen=True)
class LogOutcome:
    """What one log's batch task sends back: its content hash (empty when unreadable), the
    rows it made, and whether every task was already done (nothing run)."""

    sha256: str
    rows: list[dict[str, Any]]
    skipped: bool = False


def hash_and_process(path: str, tasks: tuple[str, ...], options: TaskOptions,
                     done_before: frozenset[tuple[str, str]] = frozenset()) -> LogOutcome:
    """The batch's one task per log, on its worker: hash the file, then run the ``tasks``
    not already done for that content (``done_before``: (sha256, task) pairs the catalogue
    holds with this aliv version and options). An unreadable file is a row per task with
    its error."""
    sha, size, error = hash_file(path)
    if error is not None:
        return LogOutcome("", [{"path": path, "name": Path(path).name, "sha256": "",
                                "task": t, "status": "error", "error": error,
                                "aliv_version": aliv_version(), "options": options.key(t)}
                               for t in tasks])
    todo = tuple(t for t in tasks if (sha, t) not in done_before)
    if not todo:
        return LogOutcome(sha, [], skipped=True)
    return LogOutcome(sha, process_log(path, sha, size, todo, options))


def hash_file(path: str) -> tuple[str, int, str | None]:
    """(sha256, size, None), or ("", 0, the one-line error) for a file that cannot be read."""
    try:
        sha, size = file_sha256(path)
    except OSError as exc:
        return "", 0, f"{path}: cannot read ({exc.strerror or exc})"
    return sha, size, None
