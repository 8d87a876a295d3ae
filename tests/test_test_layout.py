"""The tests' own layout: no module under tests/ imports from a ``test_`` module.

A helper two test modules share lives in ``tests/helpers.py`` (a fixture in a conftest.py),
never in a ``test_`` module: importing one runs its module-level code and its fixtures in the
importer, and a ``test_`` function imported by name is collected and run a second time. Every
file under tests/ is read with :mod:`ast` (imports inside functions too, relative ones
resolved against the file's package); an import whose module, or a name it imports, has a
last name starting with ``test_`` fails, naming the file and line.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"


def _module_name(path: Path) -> tuple[str, bool]:
    """The dotted name of ``path`` (a file under the clone) and whether it is a package."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def imported(source: str, path: Path) -> Iterator[tuple[int, str]]:
    """(line, dotted name) of everything ``source`` (the text of ``path``) imports: each
    module, and for ``from M import n`` also ``M.n`` (n may be a module or a test)."""
    module, is_package = _module_name(path)
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source, filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".") if package else []
                base = ".".join(parts[:len(parts) - (node.level - 1)])
                origin = ".".join(p for p in (base, node.module) if p)
            else:
                origin = node.module or ""
            yield node.lineno, origin
            for alias in node.names:
                yield node.lineno, f"{origin}.{alias.name}"


def imports_from_test_modules(source: str, path: Path) -> list[str]:
    """The imports of ``source`` (the text of ``path``) from a ``test_`` module, as
    ``file:line: name``."""
    return [f"{path.relative_to(ROOT)}:{line}: {name}" for line, name in imported(source, path)
            if name.rpartition(".")[2].startswith("test_")]


def test_no_test_module_imports_another():
    files = sorted(TESTS.rglob("*.py"))
    assert Path(__file__).resolve() in files and len(files) > 50  # the whole tree is read
    found = [bad for path in files for bad in imports_from_test_modules(path.read_text(), path)]
    assert not found, ("imports from test_ modules (move the helper to tests/helpers.py, or a "
                       "fixture to a conftest.py):\n" + "\n".join(found))


@pytest.mark.parametrize(("source", "bad"), [
    ("from tests.web.test_web import FakeFlight", "tests.web.test_web"),
    ("from .test_web import FakeFlight", "tests.web.test_web"),
    ("from . import test_web", "tests.web.test_web"),
    ("from .. import helpers, test_architecture", "tests.test_architecture"),
    ("import tests.web.test_web as web", "tests.web.test_web"),
    ("def f():\n    from tests.groundstation.test_station import frame\n",
     "tests.groundstation.test_station"),
    ("from tests.helpers import test_something", "tests.helpers.test_something"),
    ("from tests.helpers import FakeFlight\nfrom tests import helpers\nimport pytest\n"
     "from .px4_peer import Peer\nfrom ..px4_sitl import Sitl", None),
])
def test_the_check_sees_every_form_of_import(source, bad):
    """The check itself, on a module that would be tests/web/test_x.py."""
    found = imports_from_test_modules(source, TESTS / "web" / "test_x.py")
    assert [f.partition(": ")[2] for f in found] == ([] if bad is None else [bad])
    assert all(f.startswith("tests/web/test_x.py:") for f in found)
