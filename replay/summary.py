"""What ``aliv info`` shows of a flight: topics with counts and rates, span, vehicle,
parameters and the problems found; as a JSON-ready dict and as text.

Two views of the topics: ``topics`` (the flight schema's, what every command reads) and
``log_topics`` (everything the file holds, as pyulog's ``ulog_info`` lists it: each ULog topic
and multi-instance, each MAVLink message type, each MCAP channel; see
:mod:`replay.formats.inventory`). Logged messages and PX4 events are counted by level, and those
at WARNING or worse are problems, as are the reader's warnings. Parameters are compared with
the ULog's own defaults (PX4 logs the defaults of the parameters that differ from them).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any

from flightdata.flight import Flight
from flightdata.schema import TOPICS_BY_NAME
from replay.formats.inventory import Inventory, inventory

FORMAT_NAMES = {"ulog": "PX4 ULog", "tlog": "MAVLink tlog", "mcap": "MCAP"}
#: Message levels that make a problem (syslog's, as PX4 and MAVLink's MAV_SEVERITY use them).
PROBLEM_LEVELS = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING")
LEVELS = (*PROBLEM_LEVELS, "NOTICE", "INFO", "DEBUG")
MAX_QUOTED = 3  # distinct texts quoted in one problem line


def _num(x: float, digits: int = 6) -> float | None:
    return round(x, digits) if math.isfinite(x) else None


def _finite(x: float | None) -> float | None:
    """A value JSON can hold (no NaN or infinity: a damaged log's parameter)."""
    return x if x is not None and math.isfinite(x) else None


def _utc(t: float) -> str | None:
    if not math.isfinite(t):
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + f".{int(t % 1 * 1000):03d}Z"


def summarize(flight: Flight, *, messages: bool = False, params: bool = False,
              changed_params: bool = False, complete: bool = True) -> dict[str, Any]:
    """The JSON of ``aliv info --json``.

    ``complete``: also read the file again for everything it holds (``log_topics``, PX4
    events, default parameters); ``messages``, ``params``, ``changed_params``: add the lists
    (``logged_messages``, ``parameter_values``, ``changed_parameters``)."""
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
    inv = _inventory(flight) if complete else None
    events = inv.events if inv else []
    logged = ([(t, lv, text, "message") for t, lv, text in flight.messages]
              + [(t, lv, text, "event") for t, lv, text in events])
    logged.sort(key=lambda m: m[0])
    if inv is not None:
        out["log_topics_kind"] = inv.kind
        out["log_topics"] = [{"name": e.name, "instance": e.instance, "samples": e.samples,
                              "rate_hz": _num(e.rate_hz, 3), "start": _num(e.start),
                              "end": _num(e.end), **e.extra} for e in inv.entries]
        out["events"] = len(events)
    out["message_levels"] = _levels(logged)
    out["problems"] = list(flight.warnings) + _message_problems(logged) + (
        inv.notes if inv else [])
    out.update(_defaults(flight, inv, changed_params, start))
    if messages:  # t in the log's time base (epoch seconds for a tlog), t_flight_s from its start
        out["logged_messages"] = [{"t": _num(t), "t_flight_s": _num(t - start, 3), "level": lv,
                                   "text": text, "source": src} for t, lv, text, src in logged]
    if params:
        out["parameter_values"] = {k: _finite(v) for k, v in sorted(flight.parameters.items())}
    return out


def _inventory(flight: Flight) -> Inventory | None:
    if not flight.path.is_file() or flight.format not in FORMAT_NAMES:
        return None  # a flight made in memory (replay.synthetic) has no file to list
    return inventory(flight.path, flight.format)


def _levels(logged: list[tuple[float, str, str, str]]) -> dict[str, int]:
    counts = Counter(lv for _, lv, _, _ in logged)
    ordered = {lv: counts[lv] for lv in LEVELS if counts[lv]}
    ordered.update({lv: n for lv, n in sorted(counts.items()) if lv not in ordered})
    return ordered


def _message_problems(logged: list[tuple[float, str, str, str]]) -> list[str]:
    """One line per level at WARNING or worse: how many, and the texts (most frequent
    first), e.g. ``4 ERROR messages logged: "[sensors] no barometer found" (4x)``."""
    out = []
    for level in PROBLEM_LEVELS:
        texts = Counter(text for _, lv, text, _ in logged if lv == level)
        if not texts:
            continue
        total = sum(texts.values())
        quoted = ", ".join(f'"{text}"' + (f" ({n}x)" if n > 1 else "")
                           for text, n in texts.most_common(MAX_QUOTED))
        more = f" and {len(texts) - MAX_QUOTED} more" if len(texts) > MAX_QUOTED else ""
        out.append(f"{total} {level} message{'s' if total > 1 else ''} logged: {quoted}{more}")
    return out


def _defaults(flight: Flight, inv: Inventory | None, listed: bool,
              start: float) -> dict[str, Any]:
    """``default_parameters`` (how many of each kind the log has, or None with a note) and
    ``changed_from_default``; with ``listed`` the ``changed_parameters`` themselves and the
    changes made during the log."""
    out: dict[str, Any] = {}
    system = inv.defaults.get("system", {}) if inv else {}
    setup = inv.defaults.get("current_setup", {}) if inv else {}
    if system or setup:
        out["default_parameters"] = {"system": len(system), "current_setup": len(setup)}
        changed = {name: {"value": _finite(value), "default": _finite(system.get(name)),
                          "setup_default": _finite(setup.get(name))}
                   for name, value in sorted(flight.parameters.items())
                   if name in system and system[name] != value
                   or name in setup and setup[name] != value}
        out["changed_from_default"] = len(changed)
    else:
        out["default_parameters"] = None
        out["defaults_note"] = (
            "the log holds no default parameters (older PX4 versions write none; tlogs and "
            "MCAP files carry none): changes from the defaults cannot be told")
        changed = {}
        out["changed_from_default"] = None
    if listed:
        out["changed_parameters"] = changed
        out["changed_in_log"] = [{"t": _num(t), "t_flight_s": _num(t - start, 3), "name": name,
                                  "value": _finite(value)}
                                 for t, name, value in flight.parameter_changes]
    return out


def format_text(summary: dict[str, Any]) -> str:
    """The text of ``aliv info``: the lists (messages, parameters) when the summary has them."""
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
             f"MAVLink {v['mavlink']}" + (f" ({v['mavlink_dialect']} dialect)"
                                          if v.get("mavlink_dialect") else "")
             if v.get("mavlink") else None]
    if any(facts):
        lines.append("vehicle: " + ", ".join(f for f in facts if f))
    if v.get("output_names"):
        lines.append(f"outputs: {v['output_names']}")
    lines.append(f"parameters: {summary['parameters']} ({summary['parameter_changes']} changed "
                 f"in the log{_default_text(summary)}); messages: {summary['messages']}"
                 f"{_events_text(summary)}")
    lines += _table("flight topic", [(name, t["samples"], t["rate_hz"], t["start"], t["end"],
                                      t["source"]) for name, t in summary["topics"].items()])
    if "log_topics" in summary:
        kind = summary["log_topics_kind"]
        lines += _table(f"{kind} ({len(summary['log_topics'])})", [
            (f"{e['name']}[{e['instance']}]" if kind == "ULog topic" and e["instance"]
             else e["name"], e["samples"], e["rate_hz"], e["start"], e["end"], _extra(e))
            for e in summary["log_topics"]])
    lines += _lists_text(summary)
    problems = summary.get("problems", summary["warnings"])
    if problems:
        lines.append(f"problems found ({len(problems)}):")
        lines += [f"  - {w}" for w in problems]
    else:
        lines.append("problems found: none")
    return "\n".join(lines)


def _default_text(summary: dict[str, Any]) -> str:
    n = summary.get("changed_from_default")
    return "" if n is None else f", {n} differ from their defaults"


def _events_text(summary: dict[str, Any]) -> str:
    """", PX4 events: 8 (2 WARNING, 24 INFO)": the levels count messages and events."""
    events = f", PX4 events: {summary['events']}" if summary.get("events") else ""
    levels = summary.get("message_levels") or {}
    counted = ", ".join(f"{n} {lv}" for lv, n in levels.items())
    return f"{events} ({counted})" if counted else events


def _extra(entry: dict[str, Any]) -> str:
    if "schema" in entry:
        return f"{entry['schema'] or '(no schema)'} ({entry['message_encoding']})"
    if "sources" in entry:
        text = ", ".join(f"{src}: {n}" for src, n in entry["sources"].items())
        return text + (f"; {entry['bad_crc']} bad CRC" if entry.get("bad_crc") else "")
    if "message_bytes" in entry:
        return f"{entry['message_bytes']} B"
    return ""


def _table(title: str, rows: list[tuple[str, int, Any, Any, Any, str]]) -> list[str]:
    width = max([len(r[0]) for r in rows] + [len(title)])
    out = [f"{title:<{width}}  {'samples':>8}  {'rate_hz':>8}  {'span_s':>8}  source"]
    for name, samples, rate, start, end, source in rows:
        rate_text = f"{rate:.1f}" if rate is not None else "-"
        span = f"{end - start:.1f}" if start is not None and end is not None else "-"
        out.append(f"{name:<{width}}  {samples:>8}  {rate_text:>8}  {span:>8}  {source}")
    return out


def _lists_text(summary: dict[str, Any]) -> list[str]:
    out: list[str] = []
    if "logged_messages" in summary:
        out.append(f"logged messages ({len(summary['logged_messages'])}, at s from the log's "
                   "start):")
        out += [f"  {_flight_time(m)}  {m['level']:<9} "
                f"{'[event] ' if m['source'] == 'event' else ''}{m['text']}"
                for m in summary["logged_messages"] if m["t"] is not None]
    if "parameter_values" in summary:
        out.append(f"parameters ({len(summary['parameter_values'])}):")
        out += [f"  {name:<16} {_value(value)}"
                for name, value in summary["parameter_values"].items()]
    if "changed_parameters" in summary:
        if summary.get("default_parameters") is None:
            out.append(f"changed parameters: {summary['defaults_note']}")
        else:
            changed = summary["changed_parameters"]
            out.append(f"parameters that differ from their defaults ({len(changed)}):")
            out += [f"  {name:<16} {_value(c['value']):>12}  (default "
                    f"{_value(c['default'])}, airframe {_value(c['setup_default'])})"
                    for name, c in changed.items()]
        if summary["changed_in_log"]:
            out.append(f"changed during the log ({len(summary['changed_in_log'])}, at s from "
                       "the log's start):")
            out += [f"  {_flight_time(c)}  {c['name']:<16} {_value(c['value'])}"
                    for c in summary["changed_in_log"]]
    return out


def _flight_time(item: dict[str, Any]) -> str:
    """When, in s from the log's start (its epoch or boot time when the start is unknown)."""
    t = item.get("t_flight_s")
    return f"{t:9.3f}" if t is not None else f"{item['t']:.3f}"


def _value(value: float | None) -> str:
    if value is None:
        return "-"
    return str(int(value)) if float(value).is_integer() else f"{value:.6g}"
