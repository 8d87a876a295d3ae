"""``aliv estimate LOG``: rerun the attitude EKF and the altitude KF over a log's sensors.

Compares the rerun with the log's truth (simulator) or, without one, the vehicle's own
estimate: RMSE, maximum error and lag per angle (deg, yaw wrapped) and for the altitude (m),
and the innovations' NIS against their 95 % chi-square bounds (:mod:`replay.estimate`).
``--config`` takes the TOML ``aliv tune -o`` writes; ``-o`` writes the estimates as CSV or
MCAP, ``--report`` the flight report of ``aliv report`` (one self-contained HTML file), its
estimator section this rerun. A log without an IMU: one line naming the missing topics,
exit 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from aliv.commands.choices import ALTITUDE_TABLE
from aliv.commands.common import load_flight, print_json
from aliv.commands.estimator_option import add_estimator_option
from analysis.estimators import listing

if TYPE_CHECKING:
    from flightdata.flight import FlightLike
    from replay.estimate import Estimate


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("estimate")
    p.add_argument("log", help="flight log: PX4 ULog, MAVLink tlog or an aliv MCAP recording")
    add_estimator_option(p, "the estimator rerun")
    p.add_argument("--config", metavar="FILE.toml",
                   help="estimator configuration: a table per estimator ("
                        f"{', '.join(f'[{t}]' for t in _tables())}) with the config "
                        "fields (q, r, r_acc, r_mag, r_pa2, accel_noise...), "
                        "as `aliv tune -o` writes")
    p.add_argument("-o", "--output", metavar="OUT",
                   help="write the estimates and the reference: OUT.csv or OUT.mcap")
    p.add_argument("--output-rate", type=float, metavar="HZ",
                   help="rows per second in -o (default: every IMU sample for CSV, 50 for "
                        "MCAP)")
    p.add_argument("--report", metavar="OUT.html",
                   help="write the flight report of `aliv report` (self-contained HTML) with "
                        "this rerun as its estimator section")
    p.add_argument("--no-mag", action="store_true", help="leave the magnetometer out")
    p.add_argument("--no-velocity", action="store_true",
                   help="leave the velocity out (the full EKF's aiding, the INS EKF's "
                        "measurement)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(run=run)


def _tables() -> tuple[str, ...]:
    """The tables a configuration file may hold (:func:`replay.config.table_names`, which
    loads the registry): one per estimator and the altitude KF's."""
    return (*listing.names(), ALTITUDE_TABLE)


def load_configs_arg(path: str | None):
    from analysis.estimators.registry import Configs
    from replay.config import load_configs

    return load_configs(path) if path else Configs()


def _output_path(path: str) -> tuple[Path, str]:
    out = Path(path)
    kind = out.suffix.lower().lstrip(".")
    if kind not in ("csv", "mcap"):
        raise ValueError(f"-o {path}: expected a .csv or .mcap file name")
    if not out.parent.is_dir():
        raise ValueError(f"-o {path}: no directory {out.parent}")
    return out, kind


def _fmt(v: float | None, digits: int = 3) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def print_summary(s: dict, name: str) -> None:
    att = s.get("attitude_rmse_deg") or {}
    mx = s.get("attitude_max_deg") or {}
    lag = s.get("lag_ms") or {}
    print(f"{name}: {s['estimator']} EKF over {s['samples']} IMU samples "
          f"({s['duration_s']:.1f} s); inputs {', '.join(s['inputs_used'])}; reference "
          f"{s['reference'] or 'none'}")
    print(f"{'':14}{'RMSE':>9}{'max':>9}{'lag ms':>9}")
    for a in ("roll", "pitch", "yaw"):
        print(f"{a + ' (deg)':14}{_fmt(att.get(a)):>9}{_fmt(mx.get(a)):>9}"
              f"{_fmt(lag.get(a), 1):>9}")
    print(f"{'z (m)':14}{_fmt(s.get('altitude_rmse_m')):>9}{_fmt(s.get('altitude_max_m')):>9}"
          f"{_fmt(lag.get('z'), 1):>9}")
    groups = ", ".join(f"{k} {_fmt(v['inside_95'], 3)} (mean {_fmt(v['mean_nis'], 2)}, "
                       f"{v['dof']:g} dof)" for k, v in s["nis"].items() if v["samples"])
    print(f"NIS inside 95 %: {_fmt(s.get('nis_inside_95'))} pooled; {groups}")
    for w in s.get("warnings", []):
        print(f"note: {w}")


def write_estimate_report(path: str, flight: FlightLike, est: Estimate, estimator: str,
                          name: str) -> None:
    """The flight report (``aliv report``) with this rerun as its estimator section."""
    from replay.flight_report import ReportOptions, flight_report, write_flight_report

    report = flight_report(flight, ReportOptions(estimator, title=f"aliv estimate: {name} "
                                                 f"({estimator} EKF)"), estimate=est)
    try:
        write_flight_report(path, report)
    except OSError as exc:
        raise ValueError(f"--report {path}: cannot write ({exc.strerror or exc})") from None


def run(args: argparse.Namespace) -> int:
    from replay.estimate import estimate
    from replay.output import estimate_table, write_csv, write_mcap
    from replay.progress import Progress

    out = _output_path(args.output) if args.output else None
    if args.report and not Path(args.report).parent.is_dir():
        raise ValueError(f"--report {args.report}: no directory {Path(args.report).parent}")
    if args.output_rate is not None and not (args.output_rate > 0):
        raise ValueError(f"--output-rate {args.output_rate}: expected a positive rate")
    configs = load_configs_arg(args.config)
    name = Path(args.log).name
    with Progress(None, "aliv estimate") as prog:
        prog.stage("reading the log")
        flight = load_flight(args.log)
        prog.stage(f"rerunning the {args.estimator} EKF and the altitude KF")
        est = estimate(flight, args.estimator, configs, name, use_mag=not args.no_mag,
                       use_velocity=not args.no_velocity)
        summary = est.summary
        if out is not None:
            prog.stage(f"writing {out[0].name}")
            rate = args.output_rate or (50.0 if out[1] == "mcap" else None)
            imu_hz = summary["inputs"]["imu_hz"] or 1.0
            step = 1 if rate is None else max(1, int(round(imu_hz / rate)))
            rows = estimate_table(est.rerun, est.reference, est.inputs.log_time, step,
                                  summary.get("altitude_offset_m") or 0.0)
            if out[1] == "csv":
                write_csv(out[0], rows)
            else:
                write_mcap(out[0], rows, args.estimator, name)
        if args.report:
            prog.stage(f"writing {Path(args.report).name}")
            write_estimate_report(args.report, flight, est, args.estimator, name)
    if args.json:
        print_json(summary)
    else:
        print_summary(summary, name)
        sys.stdout.flush()
    return 0
