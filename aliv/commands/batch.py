"""``aliv batch PATTERN...``: the per-log work of info, estimate, tune, identify, vibration and
report over many logs on Dask distributed, into one Parquet catalogue (:mod:`replay.fleet`);
``--do report`` writes one flight report per log (``aliv report``) into ``--report-dir``.

A LocalCluster with one worker process per core (``--workers N``), or an existing cluster
(``--scheduler tcp://host:8786``; its workers read the logs by the same paths). Resumable: a
log whose rows are in the catalogue with the same content hash, aliv version and options is
not redone (``--redo`` forces it). Prints one summary line (``--json``: the figures); exit 0
when every log has its rows, 1 when some could not be done (they are named).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from aliv.commands.common import print_json
from aliv.commands.estimator_option import add_estimator_option


def _tasks(text: str) -> tuple[str, ...]:
    from replay.fleet.tasks import TASKS

    names = tuple(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))
    wrong = [t for t in names if t not in TASKS]
    if wrong or not names:
        raise argparse.ArgumentTypeError(
            f"{', '.join(wrong) or text!r}: expected a comma-separated list of "
            f"{', '.join(TASKS)}")
    return names


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("batch")
    p.add_argument("patterns", nargs="+", metavar="PATTERN",
                   help="log files, folders or globs ('flights/**/*'; quote them); from a "
                        "folder or glob only .ulg, .ulog, .tlog and .mcap files are taken")
    p.add_argument("--do", type=_tasks, default=("info", "estimate"), metavar="TASKS",
                   help="comma-separated: info, estimate, tune, identify, vibration, report "
                        "(default: info,estimate)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler (tcp://host:8786); default: a local "
                        "cluster")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("-o", "--output", default="catalogue.parquet", metavar="CATALOGUE.parquet",
                   help="the catalogue to update (default: catalogue.parquet)")
    p.add_argument("--report", metavar="FLEET.html",
                   help="also write the fleet's self-contained HTML page")
    p.add_argument("--report-dir", metavar="DIR",
                   help="--do report: the folder for the logs' flight reports (default: "
                        "CATALOGUE_reports beside the catalogue)")
    p.add_argument("--redo", action="store_true",
                   help="redo every log, even those already in the catalogue")
    add_estimator_option(p, "the attitude EKF of estimate and tune")
    p.add_argument("--holdout", type=float, default=0.4, metavar="FRACTION",
                   help="tune: the held-back last fraction of each flight (default 0.4)")
    p.add_argument("--max-evaluations", type=int, default=150, metavar="N",
                   help="tune: reruns at most per log (default 150)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from replay.fleet.batch import ClusterSpec, run_batch
    from replay.fleet.discover import find_logs
    from replay.fleet.tasks import TaskOptions, vibration_function

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers {args.workers}: expected at least 1")
    if args.scheduler and args.workers is not None:
        raise ValueError("--workers is for the local cluster: leave it out with --scheduler")
    if not 0.0 < args.holdout < 1.0:
        raise ValueError(f"--holdout {args.holdout}: expected a fraction between 0 and 1")
    if args.max_evaluations < 1:
        raise ValueError("--max-evaluations: expected at least 1")
    out = Path(args.output)
    if out.suffix.lower() != ".parquet" or not out.parent.is_dir():
        raise ValueError(f"-o {args.output}: expected a .parquet file in an existing directory")
    if args.report and (Path(args.report).suffix.lower() not in (".html", ".htm")
                        or not Path(args.report).parent.is_dir()):
        raise ValueError(f"--report {args.report}: expected an .html file in an existing "
                         "directory")
    if "vibration" in args.do:
        vibration_function()  # a clear line now rather than a row of errors per log
    found = find_logs(args.patterns)
    if not found.paths:
        raise ValueError(f"{' '.join(args.patterns)}: no log among the "
                         f"{len(found.ignored)} files matched (.ulg, .ulog, .tlog, .mcap)")
    options = TaskOptions(args.estimator, args.holdout, args.max_evaluations,
                          report_folder(args, out) if "report" in args.do else "")
    result = run_batch(found.paths, args.do, options, out,
                       ClusterSpec(args.scheduler, args.workers), redo=args.redo,
                       progress=sys.stderr.isatty())
    written = None
    if args.report:
        from replay.fleet.report import write_report

        carry = (_carry_over(out, args) if "tune" in args.do and not result.lost else None)
        write_report(args.report, out, carry)
        written = args.report
    if args.json:
        print_json({**result.as_json(), "catalogue": str(out), "report": written,
                    "ignored": len(found.ignored), "tasks": list(args.do)})
    else:
        print(result.line())
        if found.ignored:
            print(f"ignored {len(found.ignored)} files that are not logs by their name")
        for path in result.lost:
            print(f"could not be done: {path} ({result.why_lost.get(path, '?')})")
        print(f"catalogue: {out}" + (f"; report: {written}" if written else ""))
    return 1 if result.lost else 0


def report_folder(args: argparse.Namespace, catalogue: Path) -> str:
    """``--report-dir``, or CATALOGUE_reports beside the catalogue; made if missing (its
    parent must exist: a typo is one line, exit 2)."""
    folder = (Path(args.report_dir) if args.report_dir
              else catalogue.parent / f"{catalogue.stem}_reports")
    if not folder.parent.is_dir():
        raise ValueError(f"--report-dir {folder}: no directory {folder.parent}")
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"--report-dir {folder}: not a directory")
    folder.mkdir(exist_ok=True)
    return str(folder.resolve())


#: the carry-over matrix is N x N reruns: left out of the report beyond this many flights
CARRY_OVER_MAX = 16


def _carry_over(catalogue_path: Path, args: argparse.Namespace) -> dict | None:
    """Each flight's own tuned values (the catalogue's ``tune`` rows) judged on the others,
    on the cluster again (:func:`replay.fleet.across.carry_over`)."""
    import json

    from replay.fleet.across import carry_over
    from replay.fleet.batch import ClusterSpec, open_client
    from replay.fleet.catalogue import read_rows

    rows = [r for r in read_rows(catalogue_path) if r["task"] == "tune"
            and r["status"] == "ok" and r.get("estimator") == args.estimator]
    objectives = {r.get("tune_objective") for r in rows}
    if not 2 <= len(rows) <= CARRY_OVER_MAX or len(objectives) != 1:
        return None
    tuned = {r["path"]: {k: v["after"] for k, v in
                         json.loads(r["result_json"])["parameters"].items()} for r in rows}
    with open_client(ClusterSpec(args.scheduler, args.workers)) as client:
        data = carry_over(client, tuned, {p: p for p in tuned}, args.estimator,
                          objectives.pop())
    data["flights"] = [Path(p).name for p in data["flights"]]
    return data


def run_across(args: argparse.Namespace) -> int:
    """``aliv tune --across PATTERN``: one Q/R over several flights (:mod:`replay.fleet.across`),
    judged on the held-back flights; ``-o`` writes the TOML ``aliv estimate --config`` reads."""
    from analysis.estimators.registry import estimator
    from replay.config import dump_configs
    from replay.fleet.across import tune_across
    from replay.fleet.batch import ClusterSpec, open_client
    from replay.fleet.discover import find_logs
    from replay.tune import default_objective

    if args.log:
        raise ValueError("give either a LOG or --across PATTERN, not both")
    if not 0.0 < args.holdout < 1.0:
        raise ValueError(f"--holdout {args.holdout}: the fraction of the flights held back, "
                         "between 0 and 1")
    if args.max_evaluations < 1:
        raise ValueError("--max-evaluations: expected at least 1")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers {args.workers}: expected at least 1")
    out = Path(args.output) if args.output else None
    if out is not None and (out.suffix.lower() != ".toml" or not out.parent.is_dir()):
        raise ValueError(f"-o {args.output}: expected a .toml file in an existing directory")
    found = find_logs(args.across)
    if len(found.paths) < 2:
        raise ValueError(f"--across: {len(found.paths)} log(s) found; at least 2 are needed")
    with open_client(ClusterSpec(args.scheduler, args.workers)) as client:
        data = tune_across(client, list(found.paths), args.estimator,
                           args.objective or default_objective(args.estimator), args.holdout,
                           args.max_evaluations)
    configs = data.pop("configs")
    if out is not None:
        header = (f"aliv tune --across: {args.estimator} EKF, objective {data['objective']}, "
                  f"tuned on {len(data['tuned_on'])} flights, judged on "
                  f"{len(data['held_back'])}")
        fields = tuple(dict.fromkeys(k.field for k in estimator(args.estimator).knobs))
        out.write_text(dump_configs(configs, (args.estimator,), {args.estimator: fields},
                                    header), encoding="utf-8")
        data["written"] = [str(out)]
    if args.json:
        print_json(data)
        return 0
    held = data["held_back_mean"]
    print(f"{args.estimator} EKF tuned on {len(data['tuned_on'])} flights "
          f"({data['evaluations']} evaluations, {data['elapsed_s']:.1f} s), objective "
          f"{data['objective']}: {data['objective_before']:.4g} -> "
          f"{data['objective_after']:.4g}")
    for name, v in data["held_back_objective"].items():
        print(f"held back {name}: {_num(v['before'])} -> {_num(v['after'])}")
    for name, why in data["left_out"].items():
        print(f"left out {name}: {why}")
    for k, v in data["parameters"].items():
        print(f"{k:12}{v['before']:>10.3g}{v['after']:>10.3g}")
    verdict = {True: "the tuned values do better on the held-back flights",
               False: "the tuned values do not do better on the held-back flights: keep "
                      "the default", None: "no held-back objective to judge by"}
    print(f"{verdict[data['improved']]} (mean {_num(held['before'])} -> "
          f"{_num(held['after'])})")
    if out is not None:
        print(f"wrote {out}")
    return 0


def _num(v: object) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)
