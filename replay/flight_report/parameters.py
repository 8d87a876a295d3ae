"""The parameters that changed, and the vehicle's messages (Flight Review's "Changed
Parameters" and "Logged Messages" tables, ``plotted_tables.py``).

Changed from what: a newer ULog (PX4 1.14 on) carries the defaults of the parameters that
differ from them, the system's and the airframe's (pyulog's ``get_default_parameters``), so
the table lists each parameter whose value at the start differs from either, with both. An
older ULog, a tlog or an MCAP carries none: the note says so and the table lists every
parameter the log has (Flight Review compares against the defaults of the PX4 release it
ships, which aliv does not carry). The changes made during the log follow, with their times
(also marked on every time plot as a dashed line). The figures are
:func:`replay.summary.summarize`'s, as ``aliv info --changed-params --messages`` prints them.
"""

from __future__ import annotations

import html

from flightdata.flight import JsonValue
from replay.flight_report.plots import Context, Section

MAX_MESSAGES = 400  # rows of the messages table (the JSON counts them all)


def _value(v: JsonValue) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return str(int(v)) if v.is_integer() else f"{v:.6g}"
    return html.escape(str(v))


def _table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table class=\"data\"><tr>{head}</tr>{body}</table>"


def parameters_section(ctx: Context, info: dict) -> Section:
    """``info``: :func:`replay.summary.summarize` with ``changed_params`` and ``messages``."""
    sec = Section("parameters", "Parameters that changed",
                  "The parameters whose value at the start of the log differs from PX4's "
                  "default (the system's, and the airframe's where it sets one), and those "
                  "changed during the log.")
    parts = []
    changed = info.get("changed_parameters") or {}
    if info.get("default_parameters") is None:
        sec.notes.append(info.get("defaults_note") or "the log holds no default parameters")
        rows = [(html.escape(k), _value(v)) for k, v in sorted(ctx.flight.parameters.items())]
        parts.append(f"<details><summary>all {len(rows)} parameters of the log</summary>"
                     f"{_table(('parameter', 'value'), rows)}</details>")
    else:
        rows = [(html.escape(k), _value(c["value"]), _value(c["default"]),
                 _value(c["setup_default"])) for k, c in changed.items()]
        parts.append(f"<p>{len(rows)} differ from their defaults.</p>"
                     + _table(("parameter", "value", "PX4 default", "airframe default"), rows))
    in_log = info.get("changed_in_log") or []
    if in_log:
        rows = [(f"{c['t'] - ctx.origin:.2f}" if isinstance(c["t"], float) else "-",
                 html.escape(c["name"]), _value(c["value"])) for c in in_log]
        parts.append(f"<h3>Changed during the log ({len(rows)})</h3>"
                     + _table(("time [s]", "parameter", "new value"), rows))
    else:
        parts.append("<p>No parameter was changed during the log.</p>")
    sec.html = "".join(parts)
    sec.facts = {"defaults_in_log": info.get("default_parameters") is not None,
                 "changed_from_default": info.get("changed_from_default"),
                 "changed_parameters": changed, "changed_in_log": in_log}
    return sec


def messages_section(ctx: Context, info: dict) -> Section:
    sec = Section("messages", "Logged messages",
                  "The vehicle's own messages and PX4's events, with their levels.")
    logged = info.get("logged_messages") or []
    rows = [(f"{m['t'] - ctx.origin:.2f}" if isinstance(m["t"], float) else "-",
             html.escape(m["level"]), html.escape(m["text"]))
            for m in logged[:MAX_MESSAGES]]
    sec.html = (_table(("time [s]", "level", "message"), rows) if rows
                else "<p>The log holds no messages.</p>")
    if len(logged) > MAX_MESSAGES:
        sec.notes.append(f"the first {MAX_MESSAGES} of {len(logged)} messages are listed")
    problems = info.get("problems") or []
    if problems:
        sec.html += "<h3>Problems found</h3><ul>" + "".join(
            f"<li>{html.escape(p)}</li>" for p in problems) + "</ul>"
    sec.facts = {"messages": len(logged), "levels": info.get("message_levels") or {},
                 "problems": problems}
    return sec
