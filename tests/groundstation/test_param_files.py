"""Parameter files (:mod:`groundstation.parameters.files`): what ``aliv tune`` writes, checked
by QGroundControl's own loader re-implemented from its source; MAVProxy's and Mission
Planner's files as their own code writes them; the errors.

QGroundControl's rules, from ``ParameterManager::readParametersFromStream`` and
``ParameterManager::writeParametersToStream`` (mavlink/qgroundcontrol,
src/FactSystem/ParameterManager.cc, commit e7680e08cb5469f5cd830623114d71770b540381; the
later ``ParameterFileTextIO::read`` / ``ParameterTextLine::parseLine`` keep them):

* the writer's header: ``"# Onboard parameters for Vehicle " << _vehicle->id()``, ``"#"``,
  ``# Stack/Vehicle/Version/Git Revision`` lines, ``"#"``,
  ``"# Vehicle-Id Component-Id Name Value Type"``; then per parameter
  ``_vehicle->id() << "\\t" << componentId << "\\t" << paramName << "\\t" <<
  fact->rawValueStringFullPrecision() << "\\t" << _factTypeToMavType(fact->type())``;
* the reader: :func:`tests.helpers.qgc_load` re-implements ``readParametersFromStream``
  rule by rule, each quoted there: a line of other than five tab-separated fields is skipped
  without a word, a file saved from another system id is refused whole, a parameter not on
  the vehicle or of another type is skipped, a value Qt's ``toInt`` / ``toFloat`` refuses
  (beyond FLT_MAX, underflowing) is not set.

PX4's types: INT32 = 6 and REAL32 = 9 (MAV_PARAM_TYPE).

MAVProxy: ``param save`` calls pymavlink's ``MAVParmDict.save`` (``"%-16.16s %f\\n"`` per
parameter) and ``param load`` its ``load`` (ArduPilot/MAVProxy MAVProxy/modules/
mavproxy_param.py; pymavlink mavparm.py, the copy installed here is the one run below).
Mission Planner: ``ParamFile.SaveParamFile`` writes ``item + "," + value`` (InvariantCulture)
and ``loadParamFile`` skips ``line.StartsWith("#")``, splits at ``' ', ',', '\\t'`` and skips a
line of other than two items (ArduPilot/MissionPlanner ExtLibs/Utilities/ParamFile.cs).
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest

from aliv.main import main
from groundstation.parameters.client import read_param_file
from groundstation.parameters.files import (
    INT32,
    MAVPROXY,
    MISSION_PLANNER,
    QGC,
    REAL32,
    ParamFileError,
    format_file_value,
    load_param_file,
    parse_param_text,
    qgc_text,
)
from replay.config import Configs, params_lines
from replay.synthetic import synthetic_flight
from tests.helpers import aliv3_param_types, qgc_load


def _header_ok(text: str, sysid: int) -> None:
    lines = text.splitlines()
    assert lines[0] == f"# Onboard parameters for Vehicle {sysid}"  # writeParametersToStream
    header = [line for line in lines if line.startswith("#")]
    assert header[-1] == "# Vehicle-Id Component-Id Name Value Type"
    assert lines.index(header[-1]) == len(header) - 1  # the header, then the parameters




@pytest.fixture
def tuned(monkeypatch, tmp_path, capsys):
    """``aliv tune`` on a synthetic flight with ``-o``: (toml path, its JSON)."""
    import json

    import aliv.commands.tune as tune_cmd

    flight = synthetic_flight(40.0, seed=8, accel_sigma=0.8)
    monkeypatch.setattr(tune_cmd, "load_flight", lambda path: flight)

    def run(*argv: str) -> tuple[Path, dict]:
        toml = tmp_path / "tuned.toml"
        assert main(["tune", "flight.ulg", "--max-evaluations", "12", "-o", str(toml),
                     "--json", *argv]) == 0
        return toml, json.loads(capsys.readouterr().out)

    run.flight = flight  # type: ignore[attr-defined]
    return run


@pytest.mark.parametrize("estimator", ["full", "seed"])
def test_tune_params_file_loads_by_qgroundcontrols_rules(tuned, estimator):
    toml, data = tuned("--estimator", estimator)
    path = toml.with_suffix(".params")
    text = path.read_text(encoding="utf-8")
    _header_ok(text, 1)
    body = [line for line in text.splitlines() if not line.startswith("#")]
    assert body and all(len(line.split("\t")) == 5 for line in body)  # five tab-separated
    loaded = qgc_load(text, 1, aliv3_param_types())
    assert loaded["refused"] is None and loaded["skipped_lines"] == []
    assert loaded["missing"] == [] and loaded["type_mismatch"] == [] and loaded["invalid"] == []
    from replay.config import load_configs

    expected = params_lines(load_configs(toml), estimator)
    assert list(loaded["set"]) == [n for n, _ in expected]  # every parameter, none skipped
    for name, value in expected:  # the vehicle gets the tuned value, as its float32
        assert loaded["set"][name] == float(np.float32(value)), name
    assert {line.split("\t")[4] for line in body} == {"9"}  # noise values: REAL32
    assert data["params_file"] == {"sysid": 1, "compid": 1, "format": "qgc"}
    # and aliv reads it back as it wrote it
    assert read_param_file(path) == expected


def test_tune_params_file_for_the_logs_vehicle_or_sysid(tuned):
    tuned.flight.vehicle.update({"sysid": "7", "compid": "1"})
    toml, data = tuned()
    text = toml.with_suffix(".params").read_text()
    _header_ok(text, 7)
    assert data["params_file"]["sysid"] == 7
    sim = aliv3_param_types()
    assert qgc_load(text, 7, {(1, n): t for (_, n), t in sim.items()})["set"]
    assert "System Id 7" in qgc_load(text, 1, sim)["refused"]  # QGC: not for vehicle 1
    toml, data = tuned("--sysid", "3")
    _header_ok(toml.with_suffix(".params").read_text(), 3)


def test_the_old_name_value_file_is_what_qgroundcontrol_skipped():
    """The issue's finding, by the same rules: ``NAME VALUE`` lines load nothing."""
    old = "# aliv tune\nFEKF_Q_ANG 1e-06\nFEKF_R_ACC 0.5\n"
    loaded = qgc_load(old, 1, aliv3_param_types())
    assert loaded["set"] == {} and loaded["skipped_lines"] == [2, 3]


def test_writer_values_by_qgroundcontrols_conversion():
    rows = [("A_F", 0.3, REAL32), ("B_F", float(np.float32(0.3)), REAL32), ("C_I", 4001, INT32),
            ("D_F", 1e-14, REAL32), ("E_F", 2.5e9, REAL32), ("F_I", -7, INT32),
            ("G_F", -0.0, REAL32), ("H_F", 1.23456789e-9, REAL32)]
    text = qgc_text(rows, 1, 1)
    vehicle = {(1, name): kind for name, _, kind in rows}
    loaded = qgc_load(text, 1, vehicle)
    assert loaded["invalid"] == [] and len(loaded["set"]) == len(rows)
    for name, value, _ in rows:
        assert loaded["set"][name] == float(np.float32(value)), name
    assert "\t0.3\t" in text and "\t4001\t" in text and "e" not in text.split("Type\n")[1]
    assert format_file_value(4001.0, REAL32) == "4001"
    assert format_file_value(float(np.float32(0.1)), REAL32) == "0.1"  # not 0.100000001
    back = parse_param_text(text).values()  # the same float32 (or double, or integer)
    assert [(n, np.float32(v)) for n, v in back] == [(n, np.float32(v)) for n, v, _ in rows]


# --- MAVProxy and Mission Planner ------------------------------------------------------------
def test_mavproxy_file_as_pymavlink_writes_and_reads_it(tmp_path):
    from pymavlink.mavparm import MAVParmDict

    saved = MAVParmDict()
    saved.update({"MPC_XY_P": 0.95, "SYS_AUTOSTART": 4001.0, "FEKF_R_ACC": 0.0625})
    path = tmp_path / "mav.parm"
    saved.save(str(path), "*")  # MAVProxy's "param save"
    with path.open("a") as f:
        f.write("# a comment\nLIM_MAX,10   # MAVProxy reads a comma as a space\n\n")
    theirs = MAVParmDict()
    theirs.load(str(path))  # MAVProxy's "param load" without a vehicle
    ours = load_param_file(path)
    assert ours.format == MAVPROXY and ours.sysids == [] and ours.types() == {}
    assert dict(ours.values()) == {k: float(v) for k, v in theirs.items()}
    assert len(ours.entries) == 4


def test_mission_planner_file(tmp_path):
    path = tmp_path / "mp.param"
    # SaveParamFile: item + "," + value, sorted; loadParamFile skips lines starting with '#'
    path.write_text("#NOTE: 2024-05-01 Mission Planner\r\nFEKF_R_ACC,0.0625\r\n"
                    "MPC_XY_P,0.95\r\nSYS_AUTOSTART,4001\r\n")
    f = load_param_file(path)
    assert f.format == MISSION_PLANNER and f.format_name == "Mission Planner"
    assert f.values() == [("FEKF_R_ACC", 0.0625), ("MPC_XY_P", 0.95), ("SYS_AUTOSTART", 4001.0)]


def test_qgroundcontrol_file_as_qgroundcontrol_saves_it(tmp_path):
    path = tmp_path / "qgc.params"
    path.write_text("# Onboard parameters for Vehicle 1\n#\n# Stack: PX4 Pro\n"
                    "# Vehicle: Multi-Rotor\n# Version: 1.14.3 dev\n# Git Revision: 1a2b3c\n#\n"
                    "# Vehicle-Id Component-Id Name Value Type\n"
                    "1\t1\tBAT_LOW_THR\t0.150000005960464478\t9\n"
                    "1\t1\tSYS_AUTOSTART\t4001\t6\n")
    f = load_param_file(path)
    assert f.format == QGC and f.sysids == [1] and f.compids == [1]
    assert f.types() == {"BAT_LOW_THR": 9, "SYS_AUTOSTART": 6}
    assert f.values()[0][1] == pytest.approx(0.15) and f.values()[1] == ("SYS_AUTOSTART", 4001.0)


# --- errors: one line naming the file and the line ----------------------------------------
@pytest.mark.parametrize("text, line, what", [
    ("1\t1\tA\t1.5\t9\nB 2\n", 2, "QGroundControl would skip it"),  # a short line in a QGC file
    ("# Onboard parameters for Vehicle 1\n1 1 A 1.5 9\n", 2, "spaces, not tabs"),
    ("1\t1\tA\t1.5\t9\n1\t1\tB\t2\t9  # c\n", 2, "comment"),  # QGC: "9  # c".toUInt() fails
    ("1\t1\tA\t1.5\t9\n1\t1\tB\t2\t9\t# c\n", 2, "comment"),  # QGC: 6 fields, skipped
    ("1\t1\tA\t1.5\t9\n1\t1\tB\t2\n", 2, "4 tab-separated fields"),
    ("1\t1\tSYS_AUTOSTART\t4001.0\t6\n", 1, "not an integer"),  # QGC: toInt fails
    ("1\t1\tA\tone\t9\n", 1, "not a number"),
    ("1\t1\tA\t1\t11\n", 1, "not a MAV_PARAM_TYPE"),
    ("x\t1\tA\t1\t9\n", 1, "system id"),
    ("0\t1\tA\t1\t9\n", 1, "system id"),
    ("1\t1\tA\t99999999999\t6\n", 1, "out of range"),
    ("1\t1\t A\t1\t9\n", 1, "spaces around it"),
    ("1\t1\tA\t1\t9\n1\t1\tA\t2\t9\n", 2, "twice"),
    ("A 1\n1\t1\tB\t2.5\t9\n", 2, "one format all through"),  # a QGC line in a MAVProxy file
    ("A 1\nB\n", 2, "expected NAME VALUE"),
    ("A 1 2\n", 1, "expected NAME VALUE"),
    ("A,1,2\n", 1, "expected NAME VALUE"),
    ("A 1e999\n", 1, "too large"),
    ("THIS_NAME_IS_TOO_LONG 1\n", 1, "not a parameter name"),
])
def test_malformed_lines(tmp_path, text, line, what):
    path = tmp_path / "bad.params"
    path.write_text(text)
    with pytest.raises(ParamFileError) as err:
        load_param_file(path)
    message = str(err.value)
    assert message.startswith(f"{path}:{line}: ") and what in message, message
    assert "\n" not in message


def test_unreadable_files(tmp_path):
    with pytest.raises(ParamFileError, match=r"missing.params: cannot read \(No such file"):
        load_param_file(tmp_path / "missing.params")
    with pytest.raises(ParamFileError, match="cannot read"):
        load_param_file(tmp_path)  # a directory
    (tmp_path / "bin.params").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe")
    with pytest.raises(ParamFileError, match="not a text file"):
        load_param_file(tmp_path / "bin.params")
    (tmp_path / "empty.params").write_text("# only a comment\n\n")
    with pytest.raises(ParamFileError, match="empty.params: no parameters"):
        load_param_file(tmp_path / "empty.params")


def test_detection_details():
    assert parse_param_text("\ufeff# x\nA\t1\n").format == MAVPROXY  # NAME<TAB>VALUE
    assert parse_param_text("A 1 # x y z\n").format == MAVPROXY  # a comment's words
    assert parse_param_text("A 0x10\n").values() == [("A", 16.0)]  # pymavlink: int(v[2:], 16)
    f = parse_param_text("1\t1\tA\tnan\t9\n\n  \n  # indented comment\n")
    assert f.format == QGC and math.isnan(f.values()[0][1])  # Qt's toFloat reads nan
    # a file for two components holds a name once per component
    two = parse_param_text("1\t1\tA\t1\t9\n1\t100\tA\t2\t9\n")
    assert two.compids == [1, 100] and len(two.entries) == 2


@pytest.mark.parametrize("action", ["push", "diff"])
def test_cli_refuses_a_bad_file_before_any_io(tmp_path, capsys, action):
    """Nothing listens on the connection: the file is read and refused first."""
    bad = tmp_path / "bad.params"
    bad.write_text("1\t1\tSYS_AUTOSTART\t4001.5\t6\n")
    code = main(["params", "udpin:127.0.0.1:9", action, str(bad), "--timeout", "0.2"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"aliv params: error: {bad}:1: SYS_AUTOSTART is INT32")
    code = main(["params", "udpin:127.0.0.1:9", action, str(tmp_path / "nope.params")])
    err = capsys.readouterr().err
    assert code == 2 and "nope.params: cannot read" in err and err.count("\n") == 1


def test_cli_save_refuses_a_bad_path_before_any_io(tmp_path, capsys):
    code = main(["params", "udpin:127.0.0.1:9", "save", str(tmp_path / "no" / "x.params")])
    err = capsys.readouterr().err
    assert code == 2 and "no directory" in err and err.count("\n") == 1
    code = main(["params", "udpin:127.0.0.1:9", "save", str(tmp_path)])
    assert code == 2 and "is a directory" in capsys.readouterr().err


def test_qgc_rules_catch_what_they_should():
    """The re-implemented loader is not a rubber stamp: each rule bites."""
    vehicle = {(1, "A"): REAL32, (1, "I"): INT32}
    assert qgc_load("1\t1\tA\t1\t9\n", 2, vehicle)["refused"].startswith(
        "The parameters in the stream have been saved from System Id 1")
    assert qgc_load("1\t1\tB\t1\t9\n", 1, vehicle)["missing"] == ["B"]
    assert qgc_load("1\t2\tA\t1\t9\n", 1, vehicle)["missing"] == ["A"]  # another component
    assert qgc_load("1\t1\tA\t1\t6\n", 1, vehicle)["type_mismatch"] == ["A"]
    assert qgc_load("1\t1\tI\t1\t99\n", 1, vehicle)["set"] == {"I": 1}  # unknown: INT32
    assert qgc_load("1\t1\tI\t1.0\t6\n", 1, vehicle)["invalid"] == ["I"]
    assert qgc_load("1\t1\tA\t1e-50\t9\n", 1, vehicle)["invalid"] == ["A"]  # underflow
    assert qgc_load("1\t1\tA\t1e39\t9\n", 1, vehicle)["invalid"] == ["A"]  # > FLT_MAX
    assert qgc_load("#\n\n1 1 A 1 9\n", 1, vehicle)["skipped_lines"] == [2, 3]
    assert qgc_load("1\t1\tA\t0.25\t9\r\n", 1, vehicle)["set"] == {"A": 0.25}
    assert struct.pack("<f", qgc_load("1\t1\tA\t0.1\t9\n", 1, vehicle)["set"]["A"]) == \
        struct.pack("<f", 0.1)


def test_configs_default_params_file_loads_too():
    """The default configuration's values (the sim's defaults) through the same writer."""
    rows = [(n, v, REAL32) for n, v in params_lines(Configs(), "seed")]
    loaded = qgc_load(qgc_text(rows, 1, 1, ["x"]), 1, aliv3_param_types())
    assert len(loaded["set"]) == len(rows) and not loaded["skipped_lines"]
