"""``aliv tune LOG``: tune the attitude EKF's diagonal Q and R on a log (:mod:`replay.tune`).

Tunes on the first part of the flight, judges on the held-back rest (``--holdout``, default
the last 40 %), prints a before/after table; ``-o TUNED.toml`` writes the configuration that
``aliv estimate --config`` reads and, beside it, ``TUNED.params`` in QGroundControl's format
(:func:`groundstation.parameters.files.qgc_text`: its header and a
``sysid<TAB>compid<TAB>name<TAB>value<TAB>type`` line per parameter, REAL32 for the noise
values), which QGroundControl loads and ``aliv params push`` sends. Its system id is the
log's vehicle's (``--sysid`` to choose another; QGroundControl refuses a file saved for
another system), its component id the log's autopilot's (1 when the log does not say).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING

from aliv.commands.common import load_flight, print_json
from aliv.commands.estimate import load_configs_arg
from aliv.commands.estimator_option import add_estimator_option

if TYPE_CHECKING:
    from replay.tune import TuneResult


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tune")
    p.add_argument("log", nargs="?", help="flight log: PX4 ULog, MAVLink tlog or an aliv MCAP "
                   "recording (or --across)")
    add_estimator_option(p, "the estimator tuned, with the knobs it searches", knobs=True)
    p.add_argument("--objective", choices=("reference", "innovation"),
                   help="reference: RMS of the roll and pitch errors against the truth or "
                        "the vehicle's estimate; innovation: negative log-likelihood of the "
                        "innovations (default: reference when the log has one; innovation for "
                        "ins, whose innovations are consistent)")
    p.add_argument("--holdout", type=float, default=0.4, metavar="FRACTION",
                   help="the last FRACTION of the flight is held back to judge (default 0.4)")
    p.add_argument("--config", metavar="FILE.toml", help="start from this configuration")
    p.add_argument("--max-evaluations", type=int, default=150, metavar="N",
                   help="reruns at most (default 150)")
    p.add_argument("-o", "--output", metavar="TUNED.toml",
                   help="write the tuned configuration, and TUNED.params beside it")
    p.add_argument("--sysid", type=int, metavar="N",
                   help="the system id TUNED.params is for (default: the log's vehicle's, "
                        "else 1); QGroundControl loads it only into that system")
    p.add_argument("--across", metavar="PATTERN", action="append",
                   help="tune one Q/R over several flights (files, folders, quoted globs; may "
                        "be repeated), the objective summed over them on a Dask cluster, "
                        "judged on the held-back last --holdout of the flights")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="--across: an existing Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="--across: local worker processes (default: one per core)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(run=run)


def _file_ids(flight, sysid: int | None) -> tuple[int, int]:
    """(sysid, compid) for TUNED.params: ``--sysid``, else the log's vehicle's; the log's
    autopilot component, else 1 (MAV_COMP_ID_AUTOPILOT1)."""
    def number(text: object, low: int) -> int | None:
        try:
            value = int(str(text))
        except ValueError:
            return None
        return value if low <= value <= 255 else None

    vehicle = getattr(flight, "vehicle", None) or {}
    if sysid is None:
        sysid = number(vehicle.get("sysid"), 1) or 1
    compid = number(vehicle.get("compid"), 1) or 1
    return sysid, compid


def _f(v: float | None, digits: int = 3) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def run(args: argparse.Namespace) -> int:
    from analysis.estimators.registry import estimator
    from groundstation.parameters.files import aliv3_param_type, qgc_text
    from replay.config import dump_configs, params_lines
    from replay.progress import Progress
    from replay.references import preferred_reference, references
    from replay.sensor_inputs import sensor_inputs
    from replay.tune import tune
    from replay.tune_json import tune_json

    if args.across:
        from aliv.commands.batch import run_across

        return run_across(args)
    if not args.log:
        raise ValueError("a LOG to tune on, or --across PATTERN")
    if not 0.0 < args.holdout < 1.0:
        raise ValueError(f"--holdout {args.holdout}: expected a fraction between 0 and 1")
    if args.max_evaluations < 1:
        raise ValueError("--max-evaluations: expected at least 1")
    if args.sysid is not None and not 1 <= args.sysid <= 255:
        raise ValueError(f"--sysid {args.sysid}: expected a MAVLink system id, 1-255")
    out = Path(args.output) if args.output else None
    if out is not None and (out.suffix.lower() != ".toml" or not out.parent.is_dir()):
        raise ValueError(f"-o {args.output}: expected a .toml file in an existing directory")
    base = load_configs_arg(args.config)
    name = Path(args.log).name
    flight = load_flight(args.log)
    inputs = sensor_inputs(flight, name)
    ref = preferred_reference(references(flight, inputs.t0))
    with Progress(args.max_evaluations, f"aliv tune {name}") as prog:
        result = tune(inputs, args.estimator, ref, args.objective, args.holdout, base,
                      args.max_evaluations,
                      progress=lambda n, best: prog.update(n, f"best {best:.4g}"))
    data = tune_json(result, inputs, ref, name)
    before, after = data["before"], data["after"]
    if out is not None:
        header = (f"aliv tune {name}: {args.estimator} EKF, objective {result.objective}, "
                  f"tuned on the first {100 * (1 - result.holdout):.0f} % "
                  f"({result.evaluations} reruns)")
        fields = tuple(dict.fromkeys(k.field for k in estimator(args.estimator).knobs
                                     if k.name in result.knobs))  # those searched here
        out.write_text(dump_configs(result.configs, (args.estimator,),
                                    {args.estimator: fields}, header), encoding="utf-8")
        params = out.with_suffix(".params")
        sysid, compid = _file_ids(flight, args.sysid)
        rows = [(n, v, aliv3_param_type(n)) for n, v in params_lines(result.configs,
                                                                      args.estimator)]
        params.write_text(qgc_text(rows, sysid, compid, [header]), encoding="utf-8")
        data["written"] = [str(out), str(params)]
        data["params_file"] = {"sysid": sysid, "compid": compid, "format": "qgc"}
    if args.json:
        print_json(data)
        return 0
    print(f"{name}: {args.estimator} EKF tuned on the first {100 * (1 - result.holdout):.0f} % "
          f"({result.evaluations} reruns, {result.elapsed_s:.1f} s), objective "
          f"{result.objective}: {result.objective_before:.4g} -> {result.objective_after:.4g}")
    print(f"held-back part {result.t_split:.1f}-{inputs.t[-1]:.1f} s, reference "
          f"{before['reference'] or 'none'}:")
    print(f"{'':24}{'default':>10}{'tuned':>10}")
    rows = [("roll RMSE (deg)", lambda s: (s["attitude_rmse_deg"] or {}).get("roll")),
            ("pitch RMSE (deg)", lambda s: (s["attitude_rmse_deg"] or {}).get("pitch")),
            ("yaw RMSE (deg)", lambda s: (s["attitude_rmse_deg"] or {}).get("yaw")),
            ("roll+pitch RMS (deg)", lambda s: s["roll_pitch_rmse_deg"]),
            ("NIS inside 95 %", lambda s: s["nis_inside_95"])]
    for label, get in rows:
        print(f"{label:24}{_f(get(before)):>10}{_f(get(after)):>10}")
    for k, (b, a) in result.knobs.items():
        print(f"{k:24}{b:>10.3g}{a:>10.3g}")
    if result.on_bound:
        print(f"on a bound of the search: {', '.join(result.on_bound)} (the data would take "
              "them further than a Pixhawk-class sensor goes: a model error, not noise)")
    for note in result.notes:
        print(note)
    print(_verdict(result))
    if out is not None:
        sysid, compid = data["params_file"]["sysid"], data["params_file"]["compid"]
        print(f"wrote {out} and {out.with_suffix('.params')} (QGroundControl's format, for "
              f"system {sysid}, component {compid})")
    return 0


def _verdict(result: TuneResult) -> str:
    """One line: whether the tuned values did better than the default where they were not
    tuned (the held-back part), by the tuning objective."""
    b, a = result.held_back_before, result.held_back_after
    what = ("roll+pitch RMS" if result.objective == "reference"
            else "innovation NLL per sample")
    if result.unchanged:
        return "the search found nothing better than the default on the tuning part"
    if result.improved is None:
        return f"held-back part: no {what} to judge by"
    if result.improved:
        return f"held-back part: the tuned values do better ({what} {b:.4g} -> {a:.4g})"
    return (f"held-back part: the tuned values do not do better ({what} {b:.4g} -> {a:.4g}); "
            "they fit the tuning part only: keep the default")
