"""The ``aliv`` command line: one console script, one module per subcommand.

Every failure the user can fix (a bad argument, a file that cannot be read, an airframe that
makes no physical sense) ends in one line on stderr naming what is wrong, and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from analysis.model.airframe import AirframeError
from groundstation.cli.commands import (
    batch,
    catalogue,
    convert,
    demo,
    estimate,
    flight_test,
    hil,
    identify,
    info,
    model,
    monitor,
    params,
    replay,
    scenario,
    sim,
    tune,
    vibration,
    warmup,
)
from groundstation.link.protocol import LinkError


class CliError(Exception):
    """A problem with the user's input: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the usage text is one --help away)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message} (see --help)\n")
        raise SystemExit(2)


COMMANDS = (model, scenario, hil, sim, monitor, params, estimate, tune, demo, replay, info, convert,
            warmup, identify, batch, catalogue, vibration, flight_test)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="aliv", description="Ground station, HIL bridge and flight-log "
                     "analysis for the ALIV3 tilt-quadrotor.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (CliError, AirframeError, LinkError, ValueError) as exc:
        sys.stderr.write(f"aliv {args.command}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
