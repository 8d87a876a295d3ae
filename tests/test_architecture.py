"""The floors and rooms of docs/architecture.md and what each may import, checked against the
code.

Every import of every module under the six packages (function-level imports included: a
deferred import is still a dependency) is read with :mod:`ast` and must land in a room its own
room may use, on a lower floor. The module graph has no circle, and ``groundstation`` and
``replay`` never import each other: only the command line (:mod:`aliv`) wires them. The tables
below are the ones in docs/architecture.md: change both together.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("aliv", "analysis", "flightdata", "groundstation", "replay", "web")

SCHEMA = ("flightdata.schema", "flightdata.flight", "flightdata.topics")
MAVLINK = ("flightdata.mavlink",)
DECODING = ("flightdata.decoder", "flightdata.columns", "flightdata.telemetry",
            "flightdata.timesync", "flightdata.health")
RECORDING = ("flightdata.recording",)
FLIGHTDATA = (*SCHEMA, *MAVLINK, *DECODING, *RECORDING)
LINK = ("groundstation.link",)
PARAMETERS = ("groundstation.parameters",)
HIL = ("groundstation.hil",)
STATION = ("groundstation.station", "groundstation.station_report",
           "groundstation.ground_estimate", "groundstation.vehicle_events",
           "groundstation.log_download")
AUTOPILOT = ("groundstation.autopilot",)
FLIGHT_TEST = ("groundstation.flight_test",)
FORMATS = ("replay.formats",)
REPLAY = ("replay",)
WEB = ("web",)
ANALYSIS = ("analysis",)

#: room -> (its floor, the rooms it may import besides itself). Longest prefix wins. A room
#: imports only rooms on lower floors.
RULES: dict[tuple[str, ...], tuple[int, tuple[str, ...]]] = {
    ("analysis.model",): (0, ()),
    ("analysis.estimators",): (1, ("analysis.model",)),
    ("analysis.control",): (2, ("analysis.model", "analysis.estimators")),
    ("analysis.simulation",): (3, ("analysis.model", "analysis.estimators", "analysis.control")),
    ANALYSIS: (3, ()),  # the package's own __init__
    SCHEMA: (4, ("analysis.model",)),
    MAVLINK: (4, ()),
    DECODING: (5, (*MAVLINK, *SCHEMA, *ANALYSIS)),
    RECORDING: (6, (*MAVLINK, *SCHEMA, "analysis.model")),
    ("flightdata",): (7, ()),  # the package's own __init__
    LINK: (8, (*MAVLINK, *ANALYSIS)),
    PARAMETERS: (9, (*LINK, *MAVLINK, *ANALYSIS)),
    HIL: (9, (*LINK, *MAVLINK, *ANALYSIS)),
    STATION: (10, (*PARAMETERS, *LINK, *FLIGHTDATA, *ANALYSIS)),
    AUTOPILOT: (10, (*HIL, *PARAMETERS, *LINK, *MAVLINK, *ANALYSIS)),
    FLIGHT_TEST: (11, (*STATION, *PARAMETERS, *LINK, *FLIGHTDATA, *ANALYSIS)),
    ("groundstation",): (12, ()),  # the package's own __init__
    FORMATS: (8, (*FLIGHTDATA, *ANALYSIS)),
    REPLAY: (9, (*FORMATS, *FLIGHTDATA, *ANALYSIS)),
    WEB: (10, (*SCHEMA, *ANALYSIS)),
    ("aliv",): (13, ("analysis", "flightdata", "groundstation", "replay", "web")),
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
GRAPH = {module: sorted(set(_imports(module, path)) - {module}) for module, path in MODULES}


def _cycles(graph: dict[str, list[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in graph.get(node, []):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in graph:
        if node not in index:
            visit(node)
    return found


def test_every_module_is_in_a_room():
    assert len(MODULES) > 50
    for module, _ in MODULES:
        _room(module)


def test_every_room_imports_only_lower_floors():
    for room, (floor, allowed) in RULES.items():
        for other in allowed:
            other_floor = RULES[_room(other)][0]
            assert other_floor < floor, f"{room[0]} (floor {floor}) may import {other} " \
                                        f"(floor {other_floor})"


@pytest.mark.parametrize("module", [m for m, _ in MODULES])
def test_imports_follow_the_rooms(module: str):
    room = _room(module)
    allowed = (*room, *RULES[room][1])
    wrong = [name for name in GRAPH[module] if not _inside(name, allowed)]
    assert not wrong, f"{module} (room {room[0]}) imports {wrong}: see docs/architecture.md"


def test_the_import_graph_has_no_circle():
    assert _cycles(GRAPH) == []


def test_the_cycle_check_sees_a_deferred_import():
    # a circle closed by a function-level import is still a circle
    assert _cycles({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}) == [["a", "b", "c"]]


def test_groundstation_and_replay_never_import_each_other():
    for module, _ in MODULES:
        side = module.split(".")[0]
        other = {"groundstation": "replay", "replay": "groundstation"}.get(side)
        if other is None:
            continue
        crossing = [n for n in GRAPH[module] if n.split(".")[0] == other]
        assert not crossing, f"{module} imports {crossing}: only the aliv command wires them"
