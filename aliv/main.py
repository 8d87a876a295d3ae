"""The ``aliv`` command line: one console script, one module per subcommand.

Every failure the user can fix (a bad argument, a file that cannot be read, an airframe that
makes no physical sense) ends in one line on stderr naming what is wrong, and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from types import ModuleType

from analysis.model.airframe import AirframeError
from groundstation.link.protocol import LinkError


class CliError(Exception):
    """A problem with the user's input: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the usage text is one --help away)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message} (see --help)\n")
        raise SystemExit(2)


#: the subcommands, as ``aliv --help`` lists them: name -> its module under
#: ``aliv.commands`` (``add_parser(sub)`` and the ``run`` it sets)
COMMANDS: dict[str, str] = {
    "model": "model", "scenario": "scenario", "hil": "hil", "sim": "sim",
    "monitor": "monitor", "params": "params", "estimate": "estimate", "tune": "tune",
    "demo": "demo", "replay": "replay", "info": "info", "convert": "convert",
    "warmup": "warmup", "identify": "identify", "batch": "batch", "catalogue": "catalogue",
    "vibration": "vibration", "flight-test": "flight_test", "logs": "logs",
    "export": "export",
}


def command_module(name: str) -> ModuleType:
    return importlib.import_module(f"aliv.commands.{COMMANDS[name]}")


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv`` naming a command, only that command's module is imported
    (the others stay names: their modules pull in scipy, numba and the rest, and every
    command would wait a second or more for them)."""
    parser = _Parser(prog="aliv", description="Ground station, HIL bridge and flight-log "
                     "analysis for the ALIV3 tilt-quadrotor.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    chosen = _command_named(argv)
    for name in COMMANDS:
        if chosen is None or name == chosen:
            command_module(name).add_parser(sub)
        else:
            sub.add_parser(name)  # a name only, so that the choices argparse names stay whole
    return parser


def _command_named(argv: Sequence[str] | None) -> str | None:
    """The command ``argv`` runs (its first word; aliv's own options are only -h)."""
    words = list(sys.argv[1:] if argv is None else argv)
    return words[0] if words and words[0] in COMMANDS else None


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser(argv)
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
