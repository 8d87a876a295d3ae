"""The ``aliv`` command line: one console script, one module per subcommand.

Every failure the user can fix (a bad argument, a file that cannot be read, an airframe that
makes no physical sense) ends in one line on stderr naming what is wrong, and exit code 2. A
command line with ``--json`` also gets it on stdout, ``{"error": ..., "exit_code": 2, "command":
...}``, where a script reads the command's JSON.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from types import ModuleType


class CliError(Exception):
    """A problem with the user's input: printed as one line, exit code 2."""


class _UsageError(SystemExit):
    """A usage error, its line written: exit code 2, the message kept for ``--json``."""

    def __init__(self, message: str) -> None:
        super().__init__(2)
        self.message = message


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the usage text is one --help away)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message} (see --help)\n")
        raise _UsageError(message)


#: the subcommands, as ``aliv --help`` lists them: name -> its module under ``aliv.commands``
#: (``add_parser(sub)`` and the ``run`` it sets) and its line in ``aliv --help``. The lines are
#: here, not in the modules, so that ``aliv --help`` imports none of them.
COMMANDS: dict[str, tuple[str, str]] = {
    "model": ("model", "the airframe, linear hover model and LQR design"),
    "scenario": ("scenario", "run one of the seed's closed-loop scenarios"),
    "hil": ("hil", "hardware in the loop: simulate the vehicle for PX4 SITL or a board with "
            "SYS_HITL=1"),
    "sim": ("sim", "a simulated ALIV3 speaking MAVLink like PX4 (SITL)"),
    "monitor": ("monitor", "live ground station: telemetry, link health, ground estimate, "
                "recording"),
    "params": ("params", "read and write the vehicle's parameters"),
    "report": ("report", "Flight Review's plots of a log in one offline HTML file: summary, "
               "tracking, step response, power, GNSS, estimator, spectrogram, parameters"),
    "estimate": ("estimate", "rerun the attitude EKF and altitude KF over a log and compare "
                 "them with its reference"),
    "tune": ("tune", "tune the attitude EKF's Q and R on a log"),
    "demo": ("demo", "the simulated ALIV3 flying the seed's manoeuvres, monitored, recorded "
             "and shown in the browser"),
    "replay": ("replay", "a flight log (ULog, tlog, MCAP) in the browser view"),
    "info": ("info", "what a flight log holds (ULog, tlog, MCAP)"),
    "convert": ("convert", "a flight log (ULog, tlog, MCAP) into our MCAP layout, for Foxglove "
                "and `aliv info`"),
    "warmup": ("warmup", "compile the numba kernels ahead of time (scripts/in-venv does it "
               "after installing)"),
    "identify": ("identify", "servo trims and actuator effectiveness from a log"),
    "batch": ("batch", "the per-log analyses over many logs on Dask, into a Parquet catalogue"),
    "catalogue": ("catalogue", "query a catalogue written by aliv batch (DuckDB)"),
    "vibration": ("vibration", "accelerometer and gyro spectra, peaks and vibration levels of a "
                  "flight log"),
    "flight-test": ("flight_test", "arm a PX4 (SITL, HITL or real), take off, fly one of the "
                    "seed's manoeuvres, land, and report its step metrics"),
    "logs": ("logs", "list and download the vehicle's logs (MAVLink log protocol, MAVLink FTP)"),
    "export": ("export", "every topic of a log (ULog, tlog, MCAP) as a CSV or Parquet table"),
}


def command_module(name: str) -> ModuleType:
    return importlib.import_module(f"aliv.commands.{COMMANDS[name][0]}")


def version() -> str:
    """aliv's version as installed (the package metadata), or the source tree's."""
    import importlib.metadata  # 50 ms: only for --version

    try:
        return importlib.metadata.version("aliv")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


class _Version(argparse.Action):
    """``--version``, as argparse's own, but the version is looked up only when asked for."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS,
                 help: str = "show program's version number and exit") -> None:
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        sys.stdout.write(f"aliv {version()}\n")
        parser.exit()


class _SubParsers(argparse._SubParsersAction):
    """Each command's parser gets its ``aliv --help`` line from :data:`COMMANDS`."""

    def add_parser(self, name: str, **kwargs):  # type: ignore[no-untyped-def]
        if name in COMMANDS:
            kwargs.setdefault("help", COMMANDS[name][1])
        return super().add_parser(name, **kwargs)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv`` naming a command, only that command's module is imported
    (the others stay names: their modules pull in scipy, numba and the rest, and every
    command would wait a second or more for them); ``aliv --help`` imports none."""
    parser = _Parser(prog="aliv", description="Ground station, HIL bridge and flight-log "
                     "analysis for the ALIV3 tilt-quadrotor.")
    parser.register("action", "parsers", _SubParsers)
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    chosen = _command_named(argv)
    for name in COMMANDS:
        if name == chosen:
            command_module(name).add_parser(sub)
        else:
            sub.add_parser(name)  # a name and its line, so that the choices stay whole
    return parser


def _command_named(argv: Sequence[str] | None) -> str | None:
    """The command ``argv`` runs (its first word; aliv's own options are only -h)."""
    words = list(sys.argv[1:] if argv is None else argv)
    return words[0] if words and words[0] in COMMANDS else None


#: errors the user can fix, by the module that defines them: looked up only once one is raised
#: (its module is loaded then), so that the command line does not import numpy and pymavlink
#: before it knows what it runs
_USER_ERRORS = (("analysis.model.airframe", "AirframeError"),
                ("groundstation.link.protocol", "LinkError"))


#: the packages of aliv's optional extras (pyproject.toml), by the name they are imported as:
#: a command that needs one that is not installed says which extra brings it
EXTRAS = {"dask": "fleet", "distributed": "fleet", "pyarrow": "fleet", "duckdb": "fleet"}


def missing_extra(exc: BaseException) -> str | None:
    """The one line for an import of an extra's package that is not installed, else None."""
    if not isinstance(exc, ModuleNotFoundError) or not exc.name:
        return None
    package = exc.name.split(".")[0]
    extra = EXTRAS.get(package)
    if extra is None:
        return None
    brings = ", ".join(p for p, e in EXTRAS.items() if e == extra)
    return (f"{package} is not installed: it comes with aliv's {extra} extra ({brings}): "
            f"pip install 'aliv[{extra}]' (scripts/in-venv installs it)")


def _is_user_error(exc: Exception) -> bool:
    if isinstance(exc, CliError | ValueError):
        return True
    for module_name, class_name in _USER_ERRORS:
        module = sys.modules.get(module_name)
        if module is not None and isinstance(exc, getattr(module, class_name)):
            return True
    return False


def _asks_for_json(words: Sequence[str]) -> bool:
    """The command line has ``--json`` (or argparse's abbreviation of it), before any ``--``."""
    for word in words:
        if word == "--":
            return False
        if word.startswith("--j") and "--json".startswith(word):
            return True
    return False


def _json_error(message: str, command: str | None, exit_code: int = 2) -> None:
    """The one-line error as JSON on stdout, where a ``--json`` caller reads the result."""
    sys.stdout.write(json.dumps({"error": message, "exit_code": exit_code,
                                 "command": command}) + "\n")
    sys.stdout.flush()


def main(argv: Sequence[str] | None = None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(words)
        args = parser.parse_args(words)
    except _UsageError as exc:
        if _asks_for_json(words):
            _json_error(exc.message, _command_named(words))
        raise
    except ModuleNotFoundError as exc:  # a command module that needs an extra at its top
        message = missing_extra(exc)
        if message is None:
            raise
        command = _command_named(words)
        sys.stderr.write(f"aliv {command}: error: {message}\n")
        if _asks_for_json(words):
            _json_error(message, command)
        return 2
    try:
        return int(args.run(args) or 0)
    except Exception as exc:
        message = missing_extra(exc)
        if message is None:
            if not _is_user_error(exc):
                raise
            message = str(exc)
        sys.stderr.write(f"aliv {args.command}: error: {message}\n")
        if getattr(args, "json", False) or _asks_for_json(words):
            _json_error(message, args.command)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
