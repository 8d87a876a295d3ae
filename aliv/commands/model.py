"""``aliv model``: the airframe, the linear hover model and the LQR gains."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from aliv.commands import choices
from aliv.commands.common import (
    add_airframe_option,
    airframe_from_args,
    print_json,
)

if TYPE_CHECKING:  # the runs import them: --help waits for no scipy
    import numpy as np

    from analysis.control.linear_model import LinearModel


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("model")
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True

    frame = actions.add_parser("airframe", help="print the airframe as a TOML description")
    add_airframe_option(frame)
    frame.set_defaults(run=run_airframe)

    lin = actions.add_parser("linearize", help="numerical linearisation at hover (A, B, trim)")
    add_airframe_option(lin)
    lin.add_argument("--json", action="store_true", help="print JSON")
    lin.set_defaults(run=run_linearize)

    lqr = actions.add_parser("lqr", help="LQR gains of the attitude, altitude, position loops")
    add_airframe_option(lqr)
    lqr.add_argument("--weights", choices=sorted(choices.WEIGHT_SETS), default="design",
                     help="design: (24)-(26); simulation: (36) (default: design)")
    lqr.add_argument("--from", dest="source", choices=("seed", "model"), default="seed",
                     help="seed: design on (22)-(23), ALIV3 only; model: on the airframe's own "
                          "linearisation (default: seed)")
    lqr.add_argument("--json", action="store_true", help="print JSON")
    lqr.set_defaults(run=run_lqr)

    modes = actions.add_parser(
        "modes", help="the attitude loop's closed-loop modes with actuator lags and a delay",
        description="The attitude loop's modes (frequency, damping) with the plant's first-order "
                    "motor and servo lags and a loop delay (Pade) as states, over a sweep of "
                    "both: why the LQR of (24), with only real poles on (22)-(23), rings on the "
                    "plant.")
    add_airframe_option(modes)
    modes.add_argument("--weights", choices=sorted(choices.WEIGHT_SETS), default="design",
                       help="design: (24); simulation: (36) (default: design)")
    modes.add_argument("--gains-from", choices=("seed", "model"), default="seed",
                       help="the model the LQR is designed on (default: seed, (22)-(23))")
    modes.add_argument("--plant", choices=("seed", "model"), default="model",
                       help="the model the loop closes on (default: model, the airframe's own "
                            "linearisation)")
    modes.add_argument("--lag-scale", type=_floats, default=(0.0, 1.0, 2.0), metavar="X,..",
                       help="the airframe's actuator time constants times these (0: ideal "
                            "actuators; default 0,1,2)")
    modes.add_argument("--delay-ms", type=_floats, default=(0.0, 10.0, 20.0, 30.0),
                       metavar="MS,..", help="loop delays (default 0,10,20,30)")
    modes.add_argument("--json", action="store_true", help="print JSON")
    modes.set_defaults(run=run_modes)

    px4 = actions.add_parser(
        "px4-airframe", help="a PX4 airframe script for the airframe (control allocation, "
        "servos, outputs, hover thrust, rate and attitude gains)",
        description="Write a PX4 airframe script (PX4's own format) for the airframe model: "
                    "Multirotor with Tilt allocation, the servos, the output functions in "
                    "the airframe's output order, THR_MDL_FAC and MPC_THR_HOVER, and rate and "
                    "attitude gains designed from the inertia and actuator lags. "
                    "`run-px4-sitl WD --airframe FILE --model MODEL` loads it "
                    "(README: 'Fly it with PX4').")
    add_airframe_option(px4)
    px4.add_argument("--hitl", action="store_true",
                     help="for a Pixhawk in HITL: SYS_HITL 1, HIL_ACT_FUNCn and the bench "
                          "circuit breakers (default: PX4 SITL, PWM_MAIN_FUNCn)")
    px4.add_argument("-o", "--output", metavar="NNNN_MODEL",
                     help="write the script to this file, named as PX4 finds airframes: "
                          "SYS_AUTOSTART NNNN, model MODEL (e.g. 4901_none_aliv3); default: "
                          "print it")
    px4.add_argument("--params", metavar="FILE.params",
                     help="also write the same values as a QGroundControl parameter file, for "
                          "a PX4 whose firmware has no such airframe (QGroundControl's Load, "
                          "or `aliv params CONN push FILE`; reboot after)")
    px4.add_argument("--sysid", type=int, default=1, metavar="N",
                     help="the vehicle's system id in the --params file (default 1)")
    px4.add_argument("--json", action="store_true",
                     help="print the parameters and the gain design as JSON")
    px4.set_defaults(run=run_px4_airframe)


def run_airframe(args: argparse.Namespace) -> int:
    from aliv.airframe_file import airframe_toml

    sys.stdout.write(airframe_toml(airframe_from_args(args)))
    return 0


def run_linearize(args: argparse.Namespace) -> int:
    from analysis.control.linear_model import linearize_hover
    from analysis.model.airframe import ACTUATOR_NAMES

    model = linearize_hover(airframe_from_args(args))
    data = {
        "state": list(model.state_names),
        "inputs": list(model.input_names),
        "A": model.A.tolist(),
        "B": model.B.tolist(),
        "controllability_rank": model.controllability_rank,
        "trim_pwm": model.trim_pwm_us.tolist(),
    }
    if args.json:
        print_json(data)
        return 0
    _print_matrix("A", model.A, model.state_names, model.state_names)
    _print_matrix("B", model.B, model.state_names, model.input_names)
    print(f"controllability rank: {data['controllability_rank']}")
    print("trim PWM [us]: " + ", ".join(f"{n}={v:.1f}" for n, v in
                                         zip(ACTUATOR_NAMES, model.trim_pwm_us, strict=True)))
    return 0


def run_lqr(args: argparse.Namespace) -> int:
    from analysis.control.linear_model import linearize_hover, seed_model
    from analysis.control.lqr import WEIGHT_SETS, design_controller
    from analysis.model.airframe import ACTUATOR_NAMES

    airframe = airframe_from_args(args)
    # (23) is ALIV3's: another airframe gets a one-line refusal, never ALIV3's gains
    model: LinearModel = (seed_model(airframe, strict=True) if args.source == "seed"
                          else linearize_hover(airframe))
    gains = design_controller(model, WEIGHT_SETS[args.weights])
    data = {
        loop.name: {
            "states": loop.state_names,
            "K": loop.K.tolist(),
            "poles": [[float(p.real), float(p.imag)] for p in _sorted_poles(loop.poles)],
        }
        for loop in gains.loops()
    }
    if args.json:
        print_json(data)
        return 0
    print(f"LQR, weights {args.weights}, designed on the {args.source}'s linear model")
    for loop in gains.loops():
        _print_matrix(f"K {loop.name}", loop.K, ACTUATOR_NAMES, loop.state_names)
        print("  poles: " + ", ".join(_complex(p) for p in _sorted_poles(loop.poles)))
    return 0


def _floats(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r}"
                                         ) from None
    if not values or any(not math.isfinite(v) or v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected numbers >= 0, got {text!r}")
    return values


def run_modes(args: argparse.Namespace) -> int:
    from analysis.control.linear_model import linearize_hover, seed_model
    from analysis.control.lqr import WEIGHT_SETS, design_controller
    from analysis.control.modes import attitude_modes, least_damped

    airframe = airframe_from_args(args)
    design: LinearModel = (seed_model(airframe, strict=True) if args.gains_from == "seed"
                           else linearize_hover(airframe))
    plant = design if args.plant == args.gains_from else (
        seed_model(airframe, strict=True) if args.plant == "seed" else linearize_hover(airframe))
    loop = design_controller(design, WEIGHT_SETS[args.weights]).attitude
    rows = []
    for scale in args.lag_scale:
        for delay_ms in args.delay_ms:
            modes = attitude_modes(plant, loop, airframe, scale, delay_ms / 1000.0)
            rows.append({
                "lag_scale": scale, "delay_ms": delay_ms,
                "tau_motor_s": scale * airframe.motor_time_constant_s,
                "tau_servo_s": scale * airframe.servo_time_constant_s,
                "stable": all(m.eigenvalue.real < 0 for m in modes),
                "least_damped": {axis: None if m is None else m.as_dict() for axis, m in (
                    (axis, least_damped(modes, axis=axis)) for axis in ("roll", "pitch", "yaw"))},
                "modes": [m.as_dict() for m in modes]})
    data = {"weights": args.weights, "gains_from": args.gains_from, "plant": args.plant,
            "rows": rows}
    if args.json:
        print_json(data)
        return 0
    print(f"attitude loop, weights {args.weights} designed on {args.gains_from}, closed on "
          f"{args.plant}: least damped oscillatory mode per axis (Hz, damping)")
    print(f"{'lag x':>6s} {'delay ms':>9s}  {'roll':>14s} {'pitch':>14s} {'yaw':>14s}  stable")
    for row in rows:
        cells = [("-" if m is None else f"{m['frequency_hz']:.2f} / {m['damping']:.2f}")
                 for m in row["least_damped"].values()]
        print(f"{row['lag_scale']:6g} {row['delay_ms']:9g}  " + " ".join(f"{c:>14s}" for c in cells)
              + f"  {'yes' if row['stable'] else 'NO'}")
    return 0


def run_px4_airframe(args: argparse.Namespace) -> int:
    from aliv.px4_airframe_file import airframe_script, check_file_name
    from analysis.control.px4_airframe import px4_airframe
    from flightdata.mavlink.dialect import mavlink
    from flightdata.recording.writer import SOFTWARE_VERSION
    from groundstation.parameters.files import qgc_text

    if args.output:
        check_file_name(args.output)
    if not 1 <= args.sysid <= 255:
        raise ValueError(f"--sysid must be 1..255, got {args.sysid}")
    design = px4_airframe(airframe_from_args(args), hitl=args.hitl)
    source = f"the airframe description {args.airframe}" if args.airframe else \
        "aliv's ALIV3 airframe model"
    script = airframe_script(design, source, SOFTWARE_VERSION)
    if args.output:
        path = Path(args.output)
        try:
            path.write_text(script, encoding="utf-8")
            os.chmod(path, 0o755)  # PX4 sources it; PX4's own airframes are executable
        except OSError as exc:
            raise ValueError(f"-o {path}: cannot write ({exc.strerror or exc})") from None
    if args.params:
        rows = [(p.name, float(p.value), mavlink.MAV_PARAM_TYPE_INT32 if isinstance(
            p.value, int) else mavlink.MAV_PARAM_TYPE_REAL32) for p in design.parameters]
        text = qgc_text(rows, args.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1,
                        comments=[f"aliv {SOFTWARE_VERSION}: aliv model px4-airframe"
                                  f"{' --hitl' if args.hitl else ''}, from {source}"])
        try:
            Path(args.params).write_text(text, encoding="utf-8")
        except OSError as exc:
            raise ValueError(f"--params {args.params}: cannot write "
                             f"({exc.strerror or exc})") from None
    if args.json:
        print_json({
            "hitl": args.hitl,
            "parameters": design.values(),
            "outputs": [{"output": n, "actuator": a, "function": f}
                        for n, a, f in design.output_functions()],
            "gains": {axis: d.as_dict() for axis, d in design.gains.items()},
            "file": str(args.output) if args.output else None,
            "params_file": str(args.params) if args.params else None,
        })
    elif not args.output and not args.params:
        sys.stdout.write(script)
    else:
        written = ", ".join(str(f) for f in (args.output, args.params) if f)
        sys.stderr.write(f"aliv model px4-airframe: wrote {written}\n")
    return 0


def _sorted_poles(poles: np.ndarray) -> list[complex]:
    return sorted((complex(p) for p in poles), key=lambda p: (p.real, p.imag))


def _complex(p: complex) -> str:
    return f"{p.real:.3f}" if abs(p.imag) < 1e-9 else f"{p.real:.3f}{p.imag:+.3f}j"


def _print_matrix(title: str, m: np.ndarray, rows, cols) -> None:
    print(f"{title}:")
    print(" " * 10 + "".join(f"{c:>11}" for c in cols))
    for name, row in zip(rows, m, strict=True):
        print(f"{name:>10}" + "".join(f"{0.0 if abs(v) < 1e-9 else v:11.4g}" for v in row))
