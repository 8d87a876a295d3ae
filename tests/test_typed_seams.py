"""No bare ``Any`` at a room's boundary: every public function and method of the six packages
names what it takes and gives.

A parameter (``*args`` and ``**kwargs`` too) or a return annotated ``Any`` or ``typing.Any``
(alone, or in a union such as ``Any | None``) is refused; ``Any`` inside a subscript
(``dict[str, Any]``, a JSON object) is allowed. What the station, a flight or a message is
has a name: ``web.live_station.LiveStation``, ``flightdata.flight.FlightLike`` and
``JsonValue``, ``flightdata.mavlink.dialect.MavlinkMessage``; where a function really takes
anything, ``object`` says so. Public: a name without a leading underscore, or a dunder
(``__init__``, ``__call__``), at any depth (methods, functions defined in functions).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from flightdata.flight import Flight, FlightLike
from replay.synthetic import SimpleFlight

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("aliv", "analysis", "flightdata", "groundstation", "replay", "web")



def is_any(annotation: ast.expr | None) -> bool:
    """``Any``, ``typing.Any`` (or quoted), or a union with one of them."""
    if annotation is None:
        return False
    if isinstance(annotation, ast.Name):
        return annotation.id == "Any"
    if isinstance(annotation, ast.Attribute):
        return (annotation.attr == "Any" and isinstance(annotation.value, ast.Name)
                and annotation.value.id == "typing")
    if isinstance(annotation, ast.Constant) and isinstance(annotation.value, str):
        try:
            return is_any(ast.parse(annotation.value, mode="eval").body)
        except SyntaxError:
            return False
    if isinstance(annotation, ast.BinOp) and isinstance(annotation.op, ast.BitOr):
        return is_any(annotation.left) or is_any(annotation.right)
    if isinstance(annotation, ast.Subscript) and isinstance(annotation.value, ast.Name) \
            and annotation.value.id == "Optional":
        return is_any(annotation.slice)
    return False


def is_public(name: str) -> bool:
    return not name.startswith("_") or (name.startswith("__") and name.endswith("__"))


def bare_any(source: str) -> list[tuple[int, str, str]]:
    """(line, function, what) of each parameter or return annotated bare ``Any``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) \
                or not is_public(node.name):
            continue
        args = node.args
        for arg in (*args.posonlyargs, *args.args, *args.kwonlyargs):
            if is_any(arg.annotation):
                found.append((node.lineno, node.name, arg.arg))
        if args.vararg is not None and is_any(args.vararg.annotation):
            found.append((node.lineno, node.name, "*" + args.vararg.arg))
        if args.kwarg is not None and is_any(args.kwarg.annotation):
            found.append((node.lineno, node.name, "**" + args.kwarg.arg))
        if is_any(node.returns):
            found.append((node.lineno, node.name, "return"))
    return found


def _files() -> list[str]:
    out = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            out.append(path.relative_to(ROOT).as_posix())
    return out


FILES = _files()


def test_the_files_are_found():
    assert len(FILES) > 100


@pytest.mark.parametrize("name", FILES)
def test_no_public_signature_is_bare_any(name: str):
    found = bare_any((ROOT / name).read_text(encoding="utf-8"))
    assert not found, f"{name}: " + "; ".join(
        f"line {line} {function}: {what} is Any" for line, function, what in found)


def test_the_check_sees_each_kind_of_bare_any():
    source = '''
import typing
from typing import Any, Optional

def a(x: Any) -> None: ...
def b(*args: Any, **kwargs: Any) -> None: ...
def c() -> typing.Any: ...
def d(x: Any | None = None) -> "Any": ...
def e(x: Optional[Any]) -> None: ...
class C:
    def __init__(self, x: Any) -> None: ...
    def m(self) -> None:
        def inner(y: Any) -> None: ...

def fine(x: dict[str, Any], y: list[Any] | None, z: object) -> tuple[Any, ...]: ...
def _private(x: Any) -> Any: ...
'''
    assert bare_any(source) == [
        (5, "a", "x"), (6, "b", "*args"), (6, "b", "**kwargs"), (7, "c", "return"),
        (8, "d", "x"), (8, "d", "return"), (9, "e", "x"), (11, "__init__", "x"),
        (13, "inner", "y")]


@pytest.mark.parametrize("flight", [
    Flight(format="ulog", path=Path("x.ulg"), topics={}), SimpleFlight(topics={})],
    ids=["Flight", "SimpleFlight"])
def test_the_flights_have_what_flight_like_names(flight: object):
    names = set(FlightLike.__annotations__) | {
        n for n in vars(FlightLike) if not n.startswith("_")}
    assert {"topics", "format", "has"} <= names
    assert [n for n in sorted(names) if not hasattr(flight, n)] == []
