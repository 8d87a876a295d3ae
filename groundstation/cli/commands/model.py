"""``aliv model``: the airframe, the linear hover model and the LQR gains."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from analysis.control.linear_model import LinearModel, linearize_hover, seed_model
from analysis.control.lqr import WEIGHT_SETS, design_controller
from analysis.model.airframe import ACTUATOR_NAMES
from groundstation.cli.airframe_file import airframe_toml
from groundstation.cli.commands.common import (
    add_airframe_option,
    airframe_from_args,
    print_json,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("model", help="the airframe, linear hover model and LQR design")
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
    lqr.add_argument("--weights", choices=sorted(WEIGHT_SETS), default="design",
                     help="design: (24)-(26); simulation: (36) (default: design)")
    lqr.add_argument("--from", dest="source", choices=("seed", "model"), default="seed",
                     help="seed: design on (22)-(23), ALIV3 only; model: on the airframe's own "
                          "linearisation (default: seed)")
    lqr.add_argument("--json", action="store_true", help="print JSON")
    lqr.set_defaults(run=run_lqr)


def run_airframe(args: argparse.Namespace) -> int:
    sys.stdout.write(airframe_toml(airframe_from_args(args)))
    return 0


def run_linearize(args: argparse.Namespace) -> int:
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


def _sorted_poles(poles: np.ndarray) -> list[complex]:
    return sorted((complex(p) for p in poles), key=lambda p: (p.real, p.imag))


def _complex(p: complex) -> str:
    return f"{p.real:.3f}" if abs(p.imag) < 1e-9 else f"{p.real:.3f}{p.imag:+.3f}j"


def _print_matrix(title: str, m: np.ndarray, rows, cols) -> None:
    print(f"{title}:")
    print(" " * 10 + "".join(f"{c:>11}" for c in cols))
    for name, row in zip(rows, m, strict=True):
        print(f"{name:>10}" + "".join(f"{0.0 if abs(v) < 1e-9 else v:11.4g}" for v in row))
