"""Options and helpers shared by several subcommands.

Every command module imports this one before it parses anything, so it imports nothing heavy:
the airframe (numpy) and the log readers are imported by the helpers that need them, and a
subcommand's ``--help`` waits for neither.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from analysis.model.airframe import Airframe
    from flightdata.flight import Flight, JsonValue


def add_airframe_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--airframe", metavar="FILE",
                        help="airframe description (TOML; `aliv model airframe` prints one); "
                             "default: ALIV3")


def add_view_options(parser: argparse.ArgumentParser) -> None:
    """``--port``, ``--host`` and ``--no-browser``: where the browser view listens, and whether
    the default browser opens it (``aliv demo``, ``aliv replay``, ``aliv monitor``)."""
    parser.add_argument("--port", type=int, default=8080, help="browser view port (default "
                        "8080; the next free one if taken; 0: any free port)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address the view listens on (default 127.0.0.1: this machine "
                             "only)")
    parser.add_argument("--no-browser", action="store_true", help="do not open a browser")


def airframe_from_args(args: argparse.Namespace) -> Airframe:
    if args.airframe:
        from aliv.airframe_file import load_airframe

        return load_airframe(args.airframe)
    from analysis.model.airframe import ALIV3

    return ALIV3


def print_json(data: JsonValue) -> None:
    json.dump(data, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def finite(value: JsonValue) -> JsonValue:
    """JSON has no NaN or infinity: None instead, in nested dicts and lists."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def rounded(values: JsonValue, digits: int = 6) -> JsonValue:
    """Nested lists of floats rounded for printing (JSON stays exact enough and readable)."""
    if isinstance(values, list | tuple):
        return [rounded(v, digits) for v in values]
    if isinstance(values, float):
        return round(values, digits)
    return values


def load_flight(path: str | Path) -> Flight:
    """The log in ``path`` as a flight; ValueError (one line naming the file) if it cannot be
    read, so that every command reports a bad log the same way (exit 2)."""
    from replay.formats.reader import open_log

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    try:
        return open_log(path)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ValueError as exc:  # LogError: one line naming the file already
        raise ValueError(" ".join(str(exc).split()) or f"{path}: cannot read it") from None
    except Exception as exc:  # any other reader failure is a log we cannot read either
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise ValueError(f"{path}: cannot read it as a ULog, tlog or MCAP log ({text})"
                         ) from None
