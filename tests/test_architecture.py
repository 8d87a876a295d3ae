"""The rooms of docs/architecture.md and what each may import, checked against the code.

Every import of every module under analysis/, groundstation/, replay/ and web/ (function-level
imports included) is read with :mod:`ast` and must land in a room its own room may use. The
table below is the one in docs/architecture.md: change both together.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("analysis", "groundstation", "replay", "web")

SCHEMA = ("flightdata.schema", "flightdata.flight", "flightdata.topics")
LINK = ("groundstation.link",)
DECODING = ("flightdata.decoder", "flightdata.telemetry", "flightdata.timesync",
            "flightdata.health")
RECORDING = ("flightdata.recording",)
STATION = ("groundstation.station", "groundstation.ground_estimate", "groundstation.params",
           "groundstation.param_fetch", "groundstation.vehicle_events",
           "groundstation.log_download")

#: room -> the rooms it may import (its own always). Longest prefix wins.
RULES: dict[tuple[str, ...], tuple[str, ...]] = {
    ("analysis",): (),
    ("analysis.model",): (),
    ("analysis.estimators",): ("analysis.model",),
    ("analysis.control",): ("analysis.model", "analysis.estimators"),
    ("analysis.simulation",): ("analysis.model", "analysis.estimators", "analysis.control"),
    SCHEMA: ("analysis.model",),
    LINK: ("analysis",),
    DECODING: (*LINK, *SCHEMA, "analysis"),
    RECORDING: (*LINK, *SCHEMA, "analysis.model"),
    STATION: (*DECODING, *LINK, *RECORDING, "analysis"),
    ("groundstation.autopilot",): (*LINK, "analysis"),
    ("groundstation.hil",): (*LINK, "analysis"),
    ("groundstation.flight_test",): (*STATION, *DECODING, *LINK, *RECORDING, "analysis"),
    ("aliv",): PACKAGES,
    ("groundstation",): (),
    ("replay.formats",): (*SCHEMA, *DECODING, *LINK, *RECORDING, "analysis"),
    ("replay",): ("replay", *RECORDING, "analysis"),
    ("web",): (*SCHEMA, "analysis"),
}


def _room(module: str) -> tuple[str, ...]:
    best: tuple[str, ...] | None = None
    best_len = -1
    for room in RULES:
        for prefix in room:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best_len:
                best, best_len = room, len(prefix)
    assert best is not None, module
    return best


def _inside(module: str, prefixes: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def _modules() -> list[tuple[str, Path]]:
    out = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out.append((".".join(parts), path))
    return out


def _imports(module: str, path: Path) -> list[str]:
    """The project modules ``module`` imports (``from a.b import c``: a.b.c when that is a
    module, else a.b)."""
    names = []
    is_package = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base[:len(base) - node.level + (1 if is_package else 0)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                full = f"{target}.{alias.name}"
                names.append(full if (ROOT / Path(*full.split("."))).with_suffix(".py").exists()
                             or (ROOT / Path(*full.split("."))).is_dir() else target)
    return [n for n in names if n.split(".")[0] in PACKAGES]


MODULES = _modules()


def test_every_module_is_in_a_room():
    assert len(MODULES) > 50
    for module, _ in MODULES:
        _room(module)


@pytest.mark.parametrize("module,path", MODULES, ids=[m for m, _ in MODULES])
def test_imports_follow_the_rooms(module: str, path: Path):
    room = _room(module)
    allowed = (*room, *RULES[room])
    wrong = [name for name in _imports(module, path) if not _inside(name, allowed)]
    assert not wrong, f"{module} (room {room[0]}) imports {wrong}: see docs/architecture.md"


def test_nothing_offline_uses_the_live_station():
    for module, path in MODULES:
        if module.startswith("replay"):
            used = [n for n in _imports(module, path) if _inside(n, STATION)]
            assert not used, f"{module} imports the live station: {used}"
