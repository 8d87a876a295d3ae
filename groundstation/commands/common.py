"""Options and helpers shared by several subcommands."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from analysis.airframe import ALIV3, Airframe
from groundstation.airframe_file import load_airframe


def add_airframe_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--airframe", metavar="FILE",
                        help="airframe description (TOML; `aliv model airframe` prints one); "
                             "default: ALIV3")


def airframe_from_args(args: argparse.Namespace) -> Airframe:
    return load_airframe(args.airframe) if args.airframe else ALIV3


def print_json(data: Any) -> None:
    json.dump(data, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def rounded(values: Any, digits: int = 6) -> Any:
    """Nested lists of floats rounded for printing (JSON stays exact enough and readable)."""
    if isinstance(values, list | tuple):
        return [rounded(v, digits) for v in values]
    if isinstance(values, float):
        return round(values, digits)
    return values
