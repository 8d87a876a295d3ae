"""Airframe descriptions on disk: TOML files keyed like
:class:`analysis.model.airframe.Airframe`."""

from __future__ import annotations

import tomllib
from pathlib import Path

from analysis.model.airframe import (
    Airframe,
    AirframeError,
    airframe_from_mapping,
    airframe_to_mapping,
)


def load_airframe(path: str | Path) -> Airframe:
    """Read an airframe TOML file. Raises :class:`AirframeError` with a one-line message."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            table = tomllib.load(fh)
    except OSError as exc:
        raise AirframeError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"{path}: not valid TOML ({exc})") from None
    return airframe_from_mapping(table, source=str(path))


def airframe_toml(frame: Airframe) -> str:
    """The airframe as a TOML document that :func:`load_airframe` reads back unchanged."""
    lines = [f"# {frame.__class__.__name__} description for aliv (--airframe FILE)"]
    for key, value in airframe_to_mapping(frame).items():
        if isinstance(value, list):
            rendered = "[" + ", ".join(f'"{v}"' for v in value) + "]"
        else:
            rendered = repr(float(value))
        lines.append(f"{key} = {rendered}")
    return "\n".join(lines) + "\n"
