"""``aliv identify LOG [--json] [-o AIRFRAME.toml]``: servo trims and actuator effectiveness
from a flight's PWMs, IMU and attitude (:mod:`replay.identify`).

Prints, per servo, the trim offset (us from the model's servo centre, with its 95 %
interval) and, per actuator, the effectiveness relative to the model's column of (23); what
the log cannot support is said per quantity. ``-o`` writes an airframe TOML that
``--airframe`` reads, with what was identified: the servo centre moved by the mean trim (the
airframe has one centre for the four servos; the rest of each servo's trim is given as its
``TRIM_*`` parameter in a comment), the servo gain and the motors' thrust scaled by their
mean effectiveness when all four of the kind were identified. Exit code 0 when something was
identified, 1 when the log supports nothing (nothing is written), 2 for a log that cannot
be read.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from aliv.commands.common import (
    add_airframe_option,
    airframe_from_args,
    load_flight,
    print_json,
)

if TYPE_CHECKING:  # imported where used: replay.identify brings scipy, --help need not wait
    from analysis.model.airframe import Airframe
    from replay.identify import Identification


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("identify")
    p.add_argument("log", help="flight log: PX4 ULog, MAVLink tlog or an aliv MCAP recording")
    add_airframe_option(p)
    p.add_argument("-o", "--output", metavar="AIRFRAME.toml",
                   help="write the identified airframe (reads back with --airframe)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(run=run)


def identified_airframe(model: Airframe, result: Identification) -> tuple[Airframe, list[str]]:
    """The model with what ``result`` identified, and comment lines saying what changed."""
    from analysis.model.airframe import ACTUATOR_NAMES
    from replay.identify import SERVO_NAMES, TRIM_PARAMS

    notes: list[str] = []
    trims = result.servo_trim_us
    changes: dict[str, float] = {}
    if all(trims[n].supported for n in SERVO_NAMES):
        mean = sum(trims[n].value or 0.0 for n in SERVO_NAMES) / 4
        changes["servo_centre_us"] = model.servo_centre_us + mean
        notes.append(f"servo_centre_us: {model.servo_centre_us:g} + {mean:.1f} us, the mean "
                     "identified trim")
        for n in SERVO_NAMES:
            notes.append(f"  {TRIM_PARAMS[n]} = {(trims[n].value or 0.0) - mean:.1f}  "
                         f"(servo {n}: {trims[n].value:.1f} us from {model.servo_centre_us:g})")
    else:
        missing = ", ".join(n for n in SERVO_NAMES if not trims[n].supported)
        notes.append(f"servo_centre_us unchanged: no trim identified for {missing}")
        for n in SERVO_NAMES:
            if trims[n].supported:
                notes.append(f"  {TRIM_PARAMS[n]} = {trims[n].value:.1f}")
    eff = result.effectiveness
    for kind, names, key in (("servo", ACTUATOR_NAMES[4:], "servo_gain_rad_per_us"),
                             ("motor", ACTUATOR_NAMES[:4], "thrust_per_pwm2_n_per_us2")):
        if all(eff[n].supported for n in names):
            k = sum(eff[n].value or 0.0 for n in names) / 4
            changes[key] = getattr(model, key) * k
            notes.append(f"{key}: the model's times {k:.3f}, the mean {kind} effectiveness")
        else:
            notes.append(f"{key} unchanged: the {kind} effectiveness is not identified for all "
                         "four")
    return replace(model, **changes), notes


def _format(result: Identification) -> str:
    def hz(v: float | None) -> str:
        return "none" if v is None else f"{v:.0f} Hz"

    lines = [f"{result.log}: {result.format}, {result.airborne_s:.1f} s in the air used, "
             f"{result.samples} samples (IMU {hz(result.imu_rate_hz)}, outputs "
             f"{hz(result.output_rate_hz)})"]
    lines += [f"cannot identify: {why}" for why in result.why_not]
    lines.append("servo trim, us from the model's centre (95 % interval):")
    for name, est in result.servo_trim_us.items():
        if est.supported and est.value is not None and est.ci95 is not None:
            note = f"  [{est.extra['note']}]" if est.extra.get("note") else ""
            lines.append(f"  {name:9s} {est.value:+7.1f}  [{est.ci95[0]:+.1f}, "
                         f"{est.ci95[1]:+.1f}]{note}")
        else:
            lines.append(f"  {name:9s} not identified: {_why(result, est.why_not)}")
    lines.append("effectiveness relative to the model's column of (23) (95 % interval):")
    for name, est in result.effectiveness.items():
        if est.supported and est.value is not None and est.ci95 is not None:
            lines.append(f"  {name:9s} {est.value:7.3f}  [{est.ci95[0]:.3f}, {est.ci95[1]:.3f}]")
        else:
            lines.append(f"  {name:9s} not identified: {_why(result, est.why_not)}")
    return "\n".join(lines)


def _why(result: Identification, why: str | None) -> str:
    return "see above" if result.why_not and why == "; ".join(result.why_not) else str(why)


def run(args: argparse.Namespace) -> int:
    from aliv.airframe_file import airframe_toml
    from replay.identify import identify

    model = airframe_from_args(args)
    flight = load_flight(args.log)
    result = identify(flight, model, source=str(args.log))
    data = result.as_dict()
    written = None
    if args.output and result.supported:
        frame, notes = identified_airframe(model, result)
        text = airframe_toml(frame)
        header = [f"# identified by aliv identify from {Path(args.log).name}"]
        header += [f"# {line}" for line in notes]
        try:
            Path(args.output).write_text("\n".join(header) + "\n" + text)
        except OSError as exc:
            raise ValueError(f"{args.output}: cannot write ({exc.strerror or exc})") from None
        written = str(args.output)
    data["airframe_written"] = written
    if args.json:
        print_json(data)
    else:
        print(_format(result))
        if written:
            print(f"airframe written to {written}")
        elif args.output:
            print(f"nothing identified: {args.output} not written")
    return 0 if result.supported else 1
