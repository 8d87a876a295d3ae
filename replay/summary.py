"""What ``aliv info`` shows of a flight: topics with counts and rates, span, vehicle,
parameters and the problems found; as a JSON-ready dict and as text."""

from __future__ import annotations

import math
import time
from typing import Any

from replay.flight import Flight
from replay.schema import TOPICS_BY_NAME

FORMAT_NAMES = {"ulog": "PX4 ULog", "tlog": "MAVLink tlog", "mcap": "MCAP"}


def _num(x: float, digits: int = 6) -> float | None:
    return round(x, digits) if math.isfinite(x) else None


def _utc(t: float) -> str | None:
    if not math.isfinite(t):
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + f".{int(t % 1 * 1000):03d}Z"


def summarize(flight: Flight) -> dict[str, Any]:
    """The JSON of ``aliv info --json``."""
    start, end = flight.span()
    data_start, data_end = flight.data_span()
    order = [name for name in TOPICS_BY_NAME if name in flight.topics]
    topics = {}
    for name in order:
        t0, t1 = flight.topic_span(name)
        topics[name] = {"samples": flight.samples(name), "rate_hz": _num(flight.rate_hz(name), 3),
                        "start": _num(t0), "end": _num(t1),
                        "source": flight.sources.get(name, "")}
    out: dict[str, Any] = {
        "file": str(flight.path), "format": flight.format, "time_base": flight.time_base,
        "duration_s": _num(flight.duration_s, 3), "start": _num(start), "end": _num(end),
        "data_start": _num(data_start), "data_end": _num(data_end),
        "topics": topics, "vehicle": dict(flight.vehicle),
        "parameters": len(flight.parameters),
        "parameter_changes": len(flight.parameter_changes),
        "messages": len(flight.messages), "warnings": list(flight.warnings),
    }
    if flight.time_base == "unix":
        out["start_utc"], out["end_utc"] = _utc(start), _utc(end)
    return out


def format_text(summary: dict[str, Any]) -> str:
    """The text of ``aliv info``."""
    base = ("s since boot" if summary["time_base"] == "boot" else "UTC")
    if summary["time_base"] == "unix" and summary.get("start_utc"):
        when = f"{summary['start_utc']} to {summary['end_utc']}"
    elif summary["start"] is not None:
        when = f"{summary['start']:.3f} to {summary['end']:.3f} {base}"
    else:
        when = "no time stamps"
    lines = [f"{summary['file']}: {FORMAT_NAMES.get(summary['format'], summary['format'])}, "
             f"{summary['duration_s']:.1f} s ({when})"]
    v = summary["vehicle"]
    facts = [v.get("autopilot"), v.get("firmware"), v.get("hardware"), v.get("vehicle_type"),
             f"airframe {v['airframe']}" if v.get("airframe") else None,
             f"sysid {v['sysid']}" if v.get("sysid") else None,
             f"MAVLink {v['mavlink']}" if v.get("mavlink") else None]
    if any(facts):
        lines.append("vehicle: " + ", ".join(f for f in facts if f))
    if v.get("output_names"):
        lines.append(f"outputs: {v['output_names']}")
    lines.append(f"parameters: {summary['parameters']} ({summary['parameter_changes']} changed "
                 f"in the log); messages: {summary['messages']}")
    width = max([len(n) for n in summary["topics"]] + [5])
    lines.append(f"{'topic':<{width}}  {'samples':>8}  {'rate_hz':>8}  {'span_s':>8}  source")
    for name, t in summary["topics"].items():
        rate = f"{t['rate_hz']:.1f}" if t["rate_hz"] is not None else "-"
        span = (f"{t['end'] - t['start']:.1f}" if t["start"] is not None else "-")
        lines.append(f"{name:<{width}}  {t['samples']:>8}  {rate:>8}  {span:>8}  {t['source']}")
    warnings = summary["warnings"]
    if warnings:
        lines.append(f"problems found ({len(warnings)}):")
        lines += [f"  - {w}" for w in warnings]
    else:
        lines.append("problems found: none")
    return "\n".join(lines)
