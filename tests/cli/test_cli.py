"""The ``aliv`` command-line contracts: subcommands, flags, JSON keys, one-line errors."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from aliv.airframe_file import airframe_toml
from aliv.main import COMMANDS, build_parser, main
from analysis.control.linear_model import SEED_B
from analysis.model.airframe import ALIV3

ROOT = Path(__file__).resolve().parents[2]


def run_json(capsys, *argv: str) -> dict:
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def test_model_linearize_json(capsys):
    data = run_json(capsys, "model", "linearize", "--json")
    assert data["state"] == ["p", "q", "r", "u", "v", "w", "phi", "theta", "psi", "x", "y", "z"]
    assert data["inputs"] == ["m1", "m2", "m3", "m4", "s_phi2", "s_phi4", "s_theta2",
                              "s_theta4"]
    assert len(data["A"]) == 12 and all(len(row) == 12 for row in data["A"])
    assert len(data["B"]) == 12 and all(len(row) == 8 for row in data["B"])
    assert data["controllability_rank"] == 12
    assert data["trim_pwm"][:4] == pytest.approx([ALIV3.hover_pwm_us] * 4)
    assert data["B"][5][0] == pytest.approx(SEED_B[5, 0], rel=0.05)


@pytest.mark.parametrize("weights", ["design", "simulation"])
@pytest.mark.parametrize("source", ["seed", "model"])
def test_model_lqr_json(capsys, weights, source):
    data = run_json(capsys, "model", "lqr", "--weights", weights, "--from", source, "--json")
    sizes = {"attitude": 6, "altitude": 2, "position": 4}
    assert set(data) == set(sizes)
    for loop, n in sizes.items():
        assert len(data[loop]["states"]) == n
        assert len(data[loop]["K"]) == 8 and all(len(row) == n for row in data[loop]["K"])
        assert len(data[loop]["poles"]) == n
        assert all(re < 0 for re, _ in data[loop]["poles"])
    assert data["attitude"]["states"] == ["p", "q", "r", "phi", "theta", "psi"]


def test_scenario_json_and_plot(capsys, tmp_path):
    png = tmp_path / "x.png"
    data = run_json(capsys, "scenario", "x-step", "--seed", "2", "--plot", str(png), "--json")
    assert data["name"] == "x-step" and data["duration_s"] > 0
    assert set(data["signals"]) == {"roll_deg", "pitch_deg", "yaw_deg", "x_m", "y_m", "z_m"}
    for metrics in data["signals"].values():
        assert set(metrics) == {"step", "rise_time_s", "settling_time_s", "overshoot_pct",
                                "steady_state_error", "peak_abs", "damping_ratio", "ringing_hz"}
    assert data["signals"]["x_m"]["step"] == 1.0
    assert data["signals"]["y_m"]["step"] is None
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_scenario_list(capsys):
    assert main(["scenario", "--list"]) == 0
    names = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert names == ["att-step-roll", "att-step-pitch", "att-step-yaw", "alt-step", "x-step",
                     "y-step", "pitch-hold", "estimators-in-loop", "est-attitude",
                     "est-altitude", "trim-fault", "yaw-90", "fore-aft", "yaw-motors-servos",
                     "yaw-360"]


def test_airframe_file_round_trip_and_use(capsys, tmp_path):
    path = tmp_path / "frame.toml"
    path.write_text(airframe_toml(ALIV3).replace("mass_kg = 1.903", "mass_kg = 2.2"))
    data = run_json(capsys, "model", "linearize", "--airframe", str(path), "--json")
    assert data["trim_pwm"][0] > ALIV3.hover_pwm_us


@pytest.mark.parametrize(
    ("content", "named"),
    [
        ("mass_kg = -1.0", "mass_kg"),
        ("ixx_kg_m2 = -0.01", "ixx_kg_m2"),
        ("motor_pwm_min_us = 2100.0", "motor_pwm_min_us"),
        ("colour = 'red'", "colour"),
        (None, "arm_m"),  # a missing key
        ("mass_kg = ", "not valid TOML"),
    ],
)
def test_bad_airframe_is_one_line_exit_2(tmp_path, content, named):
    text = airframe_toml(ALIV3)
    if content is None:
        text = "\n".join(line for line in text.splitlines() if not line.startswith("arm_m"))
    else:
        key = content.split("=")[0].strip()
        lines = [line for line in text.splitlines() if not line.startswith(key + " ")]
        text = "\n".join(lines + [content])
    path = tmp_path / "bad.toml"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "aliv.main", "scenario", "x-step",
                           "--airframe", str(path)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    assert named in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["scenario", "no-such"],
        ["scenario"],
        ["model", "lqr", "--weights", "nope"],
        ["scenario", "x-step", "--seed", "abc"],
        ["scenario", "x-step", "--airframe", "/no/such/file.toml"],
        ["scenario", "x-step", "--plot", "/no/such/dir/out.png"],
        ["frobnicate"],
        ["monitor", "udpin:127.0.0.1:9", "--headless", "--record", "/dev/null"],  # issue 14
        ["monitor", "udpin:127.0.0.1:9", "--headless", "--rates", "satellite"],
    ],
)
def test_bad_arguments_are_one_line_exit_2(argv):
    proc = subprocess.run([sys.executable, "-m", "aliv.main", *argv],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr


def test_console_script_is_installed():
    aliv = Path(sys.executable).with_name("aliv")
    assert aliv.exists()
    proc = subprocess.run([str(aliv), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "scenario" in proc.stdout


def test_the_parsers_names_are_their_sources():
    """aliv/commands/choices.py copies the names the parsers offer from modules that import
    numpy, scipy or numba; every copy must be its source."""
    from aliv.commands import choices
    from analysis.control.flight_controller import TRUTH
    from analysis.control.lqr import WEIGHT_SETS
    from analysis.model.airframe import ACTUATOR_NAMES
    from analysis.simulation.closed_loop import FEEDBACK_MODES
    from analysis.simulation.scenario_types import SHAPINGS
    from analysis.simulation.scenarios import TRIM_ERROR_US
    from analysis.simulation.sensor_noise import SENSOR_NOISE
    from groundstation.flight_test.manoeuvres import MANOEUVRES
    from groundstation.hil.lockstep import LockstepOption
    from groundstation.link.connection import RATE_PROFILES
    from replay.config import ALTITUDE
    from replay.export import FORMATS
    from replay.formats.options import NAME_OUTPUTS

    assert tuple(sorted(WEIGHT_SETS)) == choices.WEIGHT_SETS
    assert tuple(FEEDBACK_MODES) == choices.FEEDBACK_MODES
    assert tuple(SHAPINGS) == choices.SHAPINGS
    assert tuple(SENSOR_NOISE) == choices.SENSOR_NOISE
    assert choices.TRIM_ERROR_US == TRIM_ERROR_US
    assert tuple(o.value for o in LockstepOption) == choices.LOCKSTEP
    assert choices.TRUTH == TRUTH
    assert tuple(sorted(RATE_PROFILES)) == choices.RATE_PROFILES
    assert choices.ALTITUDE_TABLE == ALTITUDE
    assert tuple(ACTUATOR_NAMES) == choices.ACTUATOR_NAMES
    assert tuple(NAME_OUTPUTS) == choices.NAME_OUTPUTS
    assert tuple(MANOEUVRES) == choices.MANOEUVRES
    assert tuple(FORMATS) == choices.EXPORT_FORMATS


#: what no subcommand's --help may wait for (issue 26: each --help under 0.5 s)
HEAVY = ("numpy", "scipy", "numba", "pymavlink", "matplotlib", "mcap", "pyulog", "dask",
         "distributed", "pyarrow", "duckdb", "filterpy", "viser", "importlib.metadata")
_HELP_IMPORTS = """
import sys
from aliv.main import COMMANDS, build_parser, main
try:
    main([{command!r}, "--help"])
except SystemExit:
    pass
sys.stderr.write(" ".join(m for m in {heavy!r} if m in sys.modules))
"""


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_subcommands_help_imports_nothing_heavy(command):
    proc = subprocess.run([sys.executable, "-c", _HELP_IMPORTS.format(command=command,
                                                                      heavy=HEAVY)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "usage: aliv" in proc.stdout, proc.stderr
    assert proc.stderr == "", f"aliv {command} --help imports {proc.stderr}"


@pytest.mark.parametrize("option", ["--out", "--forward"])
def test_hil_forwards_with_out_as_monitor_does_and_forward_still(option):
    argv = ["hil", "tcpin:127.0.0.1:4560", option, "udpout:127.0.0.1:14550"]
    assert build_parser(argv).parse_args(argv).forward == "udpout:127.0.0.1:14550"


def test_monitor_vehicle_duration_counts_the_vehicles_clock_across_a_reboot():
    """``aliv monitor --vehicle-duration S``: S seconds of the vehicle's own clock (ATTITUDE's
    boot time), however long the ground waited; a reboot neither ends it nor restarts it."""
    from aliv.commands.monitor import UntilVehicleTime
    from flightdata.mavlink.dialect import mavlink
    from tests.helpers import FakeClock, encoder, frame, heartbeat, offline_station

    class Quiet:
        def update(self, station: object) -> None: ...
        def close(self) -> None: ...

    clock = FakeClock()
    station, _ = offline_station(clock)
    stops: list[bool] = []
    station.stop = lambda: stops.append(True)  # type: ignore[method-assign]
    view = UntilVehicleTime(Quiet(), 10.0)
    mav = encoder()
    view.update(station)  # nothing heard yet: no clock to count
    station.ingest(frame(mav, heartbeat()), clock())
    for boot_s in (100.0, 104.0, 0.5, 5.5):  # 4 s, a reboot, 5 s more: 9 s of its clock
        clock.advance(60.0)  # the ground's minutes do not count
        station.ingest(frame(mav, mavlink.MAVLink_attitude_message(
            int(boot_s * 1000), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)), clock())
        view.update(station)
    assert view.elapsed == pytest.approx(9.0) and not stops
    station.ingest(frame(mav, mavlink.MAVLink_attitude_message(6600, 0, 0, 0, 0, 0, 0)), clock())
    view.update(station)
    assert stops


@pytest.mark.parametrize(("argv", "says"), [
    (["estimate", "/no/such/flight.ulg", "--json"], "/no/such/flight.ulg: no such file"),
    (["estimate", "--json"], "the following arguments are required: log"),  # argparse's
    (["model", "lqr", "--weights", "nope", "--json"], "invalid choice: 'nope'"),
    (["model", "airframe", "--json"], "unrecognized arguments: --json"),  # it has none
    (["info", "/no/such/flight.ulg", "--js"], "/no/such/flight.ulg"),  # argparse's abbreviation
])
def test_with_json_an_error_is_json_on_stdout_and_one_line_on_stderr(capsys, argv, says):
    try:
        code = main(argv)
    except SystemExit as exit_:  # a usage error exits from argparse, as before
        code = exit_.code
    out, err = capsys.readouterr()
    assert code == 2
    data = json.loads(out)
    assert data == {"error": data["error"], "exit_code": 2, "command": argv[0]}
    assert says in data["error"]
    assert len(err.splitlines()) == 1 and data["error"] in err


def test_without_json_an_error_is_only_the_line_on_stderr(capsys):
    assert main(["estimate", "/no/such/flight.ulg"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err == "aliv estimate: error: /no/such/flight.ulg: no such file\n"


_WITHOUT_FLEET = """
import sys
for name in ("dask", "distributed", "pyarrow", "duckdb"):
    sys.modules[name] = None  # as if aliv[fleet] were not installed
from aliv.main import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("argv", [["batch", "flights"], ["batch", "flights", "--do", "info"],
                                  ["catalogue", "c.parquet"],
                                  ["tune", "--across", "flights"]])
def test_without_the_fleet_extra_a_fleet_command_names_it_in_one_line(argv, tmp_path):
    proc = subprocess.run([sys.executable, "-c", _WITHOUT_FLEET, *argv, "--json"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.splitlines()) == 1 and "Traceback" not in proc.stderr
    assert "pip install 'aliv[fleet]'" in proc.stderr
    assert json.loads(proc.stdout)["error"] in proc.stderr


def test_every_imported_package_is_declared():
    """Each third-party package the product imports is in pyproject.toml's dependencies or an
    extra (the tests' own in the test extra): not only there through another package."""
    import ast
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = {_requirement_name(r) for r in project["dependencies"]}
    extras = {name: {_requirement_name(r) for r in reqs}
              for name, reqs in project["optional-dependencies"].items()}
    # import name -> distribution name, where they differ
    distribution = {"PIL": "pillow", "serial": "pyserial", "yaml": "pyyaml"}
    own = {"aliv", "analysis", "flightdata", "groundstation", "replay", "web", "tests", "bench",
           "scripts"}
    missing = []
    for folder in ("aliv", "analysis", "flightdata", "groundstation", "replay", "web", "tests"):
        allowed = declared.union(*(reqs for name, reqs in extras.items() if name != "test"),
                                 extras["test"] if folder == "tests" else set())
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if top in sys.stdlib_module_names or top in own:
                        continue
                    if distribution.get(top, top).lower() not in allowed:
                        missing.append(f"{path.relative_to(ROOT)}: {top}")
    # playwright drives the browser for the tests and the benchmark only (web/headless.py)
    assert sorted(set(m for m in missing if not m.endswith(": playwright")
                      or not m.startswith("web/"))) == []


def _requirement_name(requirement: str) -> str:
    return re.split(r"[\s<>=!~\[;(]", requirement, maxsplit=1)[0].lower()
