"""No production module over 800 lines and no function or method over 120 (issue 24).

Every module of the six packages is counted in lines (``str.splitlines``), and every function,
method and nested function in it is measured with :mod:`ast` from its ``def`` line to its last
line (``end_lineno - lineno + 1``: decorators not counted, its docstring and comments are).
A module over the limit is split by concern into sibling modules; a function over it, into
named steps.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("aliv", "analysis", "flightdata", "groundstation", "replay", "web")
MAX_MODULE_LINES = 800
MAX_FUNCTION_LINES = 120


def _modules() -> list[str]:
    return sorted(path.relative_to(ROOT).as_posix() for package in PACKAGES
                  for path in (ROOT / package).rglob("*.py"))


MODULES = _modules()


def long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> list[tuple[str, int, int]]:
    """(qualified name, first line, lines) of each function longer than ``limit`` lines."""
    found: list[tuple[str, int, int]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                name = prefix + child.name
                lines = child.end_lineno - child.lineno + 1
                if lines > limit:
                    found.append((name, child.lineno, lines))
                visit(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return found


def test_the_modules_are_found():
    assert len(MODULES) > 100


@pytest.mark.parametrize("name", MODULES)
def test_the_module_is_at_most_800_lines(name: str):
    lines = len((ROOT / name).read_text(encoding="utf-8").splitlines())
    assert lines <= MAX_MODULE_LINES, (
        f"{name}: {lines} lines, over {MAX_MODULE_LINES}: split it by concern")


@pytest.mark.parametrize("name", MODULES)
def test_no_function_is_over_120_lines(name: str):
    found = long_functions((ROOT / name).read_text(encoding="utf-8"))
    assert not found, f"{name}: " + "; ".join(
        f"{function} (line {line}) is {lines} lines, over {MAX_FUNCTION_LINES}"
        for function, line, lines in found)


_SAMPLE = """
def a():
    x = 1
    return x

@decorated
async def b():
    x = 1
    return x

class C:
    def m(self):
        x = 1
        return x

def outer():
    def inner():
        x = 1
        return x
    return inner
"""


def test_the_check_measures_every_kind_of_function():
    assert long_functions(_SAMPLE, limit=2) == [
        ("a", 2, 3), ("b", 7, 3), ("C.m", 12, 3), ("outer", 16, 5), ("outer.inner", 17, 3)]
    assert long_functions(_SAMPLE, limit=3) == [("outer", 16, 5)]
