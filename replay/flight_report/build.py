"""The flight report of one log: its sections in order, its JSON, its page.

:func:`flight_report` reads what it needs from the flight (and, for the parameters' defaults
and the messages, the file again: :func:`replay.summary.summarize`), reruns the estimator
(:func:`replay.estimate.estimate`) unless told not to or given one already done (``aliv
estimate --report``), and returns a :class:`FlightReport`; :func:`write_flight_report` writes
its page. A section the log has no data for is still there, saying what is missing.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from flightdata.flight import Flight, FlightLike, JsonValue
from replay.estimate import Estimate
from replay.flight_report.control import attitude_section, rates_section, step_section
from replay.flight_report.estimator import estimator_section
from replay.flight_report.parameters import messages_section, parameters_section
from replay.flight_report.plots import Context, Section, make_context
from replay.flight_report.rerun import rerun_section
from replay.flight_report.spectrogram import spectrogram_section
from replay.flight_report.summary import flight_summary
from replay.flight_report.vehicle import gps_section, power_section


@dataclass(frozen=True)
class ReportOptions:
    """What the report reruns: ``estimator`` (a registered name) over the flight, unless
    ``rerun`` is False; ``title`` of the page (default: the log's name)."""

    estimator: str = "full"
    rerun: bool = True
    title: str | None = None


@dataclass
class FlightReport:
    """The sections, the summary, the step response figures and the context they share."""

    ctx: Context
    title: str
    summary: dict[str, JsonValue]
    step_response: dict[str, JsonValue]
    sections: list[Section]
    warnings: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0

    def as_json(self) -> dict[str, JsonValue]:
        """``--json``: ``summary``, ``step_response`` (roll, pitch, yaw: ``rise_time_s``,
        ``overshoot_pct``, ...), ``sections`` (id, title, plots, facts, notes) and the log's
        ``warnings``."""
        return {"title": self.title, "summary": self.summary,
                "step_response": self.step_response,
                "sections": [s.as_json() for s in self.sections],
                "warnings": list(self.warnings), "elapsed_s": round(self.elapsed_s, 3)}


def _info(flight: FlightLike) -> dict:
    """``aliv info``'s figures of the parameters and messages; a flight made in memory has no
    file to read them from again."""
    from replay.summary import summarize

    if isinstance(flight, Flight):
        return summarize(flight, messages=True, changed_params=True)
    return {"default_parameters": None, "logged_messages": [],
            "defaults_note": "a flight made in memory: no parameters' defaults"}


def _rerun(flight: FlightLike, options: ReportOptions, done: Estimate | None
           ) -> tuple[Estimate | None, str | None]:
    if done is not None:
        return done, None
    if not options.rerun:
        return None, "not rerun (--no-rerun)"
    from replay.estimate import estimate

    name = getattr(getattr(flight, "path", None), "name", "")
    try:
        return estimate(flight, options.estimator, None, name), None
    except ValueError as exc:  # no IMU and the like: the section says why
        return None, " ".join(str(exc).split())


def flight_report(flight: FlightLike, options: ReportOptions | None = None,
                  estimate: Estimate | None = None) -> FlightReport:
    """The report of ``flight`` (module doc); ``estimate``: a rerun already done."""
    started = time.perf_counter()
    options = options or ReportOptions()
    ctx = make_context(flight)
    info = _info(flight)
    est, why_not = _rerun(flight, options, estimate)
    steps, step_figures = step_section(ctx)
    sections = [attitude_section(ctx), rates_section(ctx), steps, power_section(ctx),
                gps_section(ctx), estimator_section(ctx), rerun_section(ctx, est, why_not),
                spectrogram_section(ctx), parameters_section(ctx, info),
                messages_section(ctx, info)]
    path = getattr(flight, "path", None)
    title = options.title or f"aliv report: {path.name if path is not None else 'flight'}"
    return FlightReport(ctx, title, flight_summary(ctx), step_figures, sections,
                        list(flight.warnings), time.perf_counter() - started)


def write_flight_report(path: str | Path, report: FlightReport) -> int:
    """Write the page; its size in bytes."""
    from replay.flight_report.page import render

    data = report.as_json()
    text = render(report.ctx, report.title, report.summary, report.sections,
                  _json_safe(data))
    out = Path(path)
    out.write_text(text, encoding="utf-8")
    return out.stat().st_size


def _json_safe(value: JsonValue) -> JsonValue:
    """NaN and infinities as null (the page's JSON is strict)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value
