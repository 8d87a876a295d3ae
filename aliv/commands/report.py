"""``aliv report LOG [-o report.html]``: Flight Review's set of plots for one log in one
self-contained HTML file that works offline (:mod:`replay.flight_report`).

The summary, attitude and rate tracking, each rate loop's step response (rise time and
overshoot per axis in ``--json``), power and hover thrust, GNSS accuracy and jamming, the
estimator's flags and test ratios, aliv's estimator rerun, the IMU's spectrogram with the
filter frequencies, the parameters that changed and the messages; every time plot zooms and
pans with the others, shaded by flight mode. A ULog has them all; a tlog or an aliv recording
has the sections its messages carry, and each other section says what is missing. A bad log
or output path: one line, exit 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from aliv.commands.common import finite, load_flight, print_json
from aliv.commands.estimator_option import add_estimator_option

if TYPE_CHECKING:
    from replay.flight_report import FlightReport


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report")
    p.add_argument("log", help="flight log: PX4 ULog, MAVLink tlog or an aliv MCAP recording")
    p.add_argument("-o", "--output", metavar="OUT.html",
                   help="the report to write (default: the log's name with .html, here)")
    add_estimator_option(p, "the estimator rerun in the report's estimator section")
    p.add_argument("--no-rerun", action="store_true",
                   help="leave out aliv's estimator rerun (the slowest section)")
    p.add_argument("--json", action="store_true",
                   help="print the summary, the step response figures and the sections")
    p.set_defaults(run=run)


def output_path(log: str, output: str | None) -> Path:
    """The report's path: ``-o``, or the log's name with .html in the current folder;
    ValueError (one line) for a path that cannot be an HTML file."""
    out = Path(output) if output else Path(Path(log).stem + ".html")
    if out.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"-o {out}: expected an .html file name")
    if not out.parent.is_dir():
        raise ValueError(f"-o {out}: no directory {out.parent}")
    if out.is_dir():
        raise ValueError(f"-o {out}: is a directory")
    return out


def run(args: argparse.Namespace) -> int:
    from replay.flight_report import ReportOptions, flight_report, write_flight_report
    from replay.progress import Progress

    out = output_path(args.log, args.output)
    started = time.perf_counter()
    with Progress(None, "aliv report") as prog:
        prog.stage("reading the log")
        flight = load_flight(args.log)
        prog.stage("making the sections" + ("" if args.no_rerun
                                            else f" (the {args.estimator} EKF rerun)"))
        report = flight_report(flight, ReportOptions(args.estimator, not args.no_rerun))
        prog.stage(f"writing {out.name}")
        try:
            size = write_flight_report(out, report)
        except OSError as exc:
            raise ValueError(f"-o {out}: cannot write ({exc.strerror or exc})") from None
    elapsed = time.perf_counter() - started
    if args.json:
        print_json(finite({**report.as_json(), "output": str(out), "size_bytes": size,
                           "elapsed_s": round(elapsed, 3)}))
        return 0
    print(f"{out}: {len(report.sections)} sections, {size / 1e6:.1f} MB, {elapsed:.1f} s")
    for axis, fig in report.step_response.items():
        if isinstance(fig, dict) and fig.get("rise_time_s") is not None:
            print(f"  {axis} rate step: rise {fig['rise_time_s'] * 1e3:.0f} ms, overshoot "
                  f"{fig['overshoot_pct']:.0f} % ({fig['windows']} windows)")
        else:
            why = fig.get("note") if isinstance(fig, dict) else None
            print(f"  {axis} rate step: none ({why or _why_none(report)})")
    sys.stdout.flush()
    return 0


def _why_none(report: FlightReport) -> str:
    section = next((s for s in report.sections if s.id == "step_response"), None)
    return "; ".join(section.notes) if section is not None and section.notes else "no estimate"
