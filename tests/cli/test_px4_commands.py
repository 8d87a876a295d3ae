"""``aliv model px4-airframe`` and ``aliv flight-test``: their contracts and their refusals,
without a PX4 (``tests/groundstation/test_px4_sitl.py`` flies them on one)."""

from __future__ import annotations

import io
import json
import os
import socket
import sys

import pytest

from aliv.airframe_file import airframe_toml
from aliv.main import main
from analysis.model.airframe import ALIV3
from groundstation.flight_test.manoeuvres import MANOEUVRES


def test_px4_airframe_writes_the_file_px4_finds(tmp_path, capsys):
    path = tmp_path / "4901_none_aliv3"
    assert main(["model", "px4-airframe", "-o", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == {"hitl", "parameters", "outputs", "gains", "file", "params_file"}
    assert data["file"] == str(path) and not data["hitl"]
    assert [o["function"] for o in data["outputs"]] == [101, 102, 103, 104, 201, 202, 203, 204]
    assert set(data["gains"]) == {"roll", "pitch", "yaw"}
    assert os.access(path, os.X_OK)
    text = path.read_text()
    assert text.startswith("#!/bin/sh\n") and "param set-default CA_AIRFRAME 8" in text
    assert f"param set-default MPC_THR_HOVER {data['parameters']['MPC_THR_HOVER']:.6g}" in text


def test_px4_airframe_follows_an_edited_airframe_file(tmp_path, capsys):
    edited = tmp_path / "frame.toml"
    edited.write_text(airframe_toml(ALIV3).replace("arm_m = 0.32", "arm_m = 0.3"))
    assert main(["model", "px4-airframe", "--airframe", str(edited), "--hitl"]) == 0
    script = capsys.readouterr().out
    assert "param set-default CA_ROTOR0_PX 0.3\n" in script
    assert "param set SYS_HITL 1\n" in script and "HIL_ACT_FUNC8 204" in script
    assert str(edited) in script  # the header names the description it came from


@pytest.mark.parametrize("argv,named", [
    (["model", "px4-airframe", "-o", "aliv3"], "NNNN_MODEL"),
    (["model", "px4-airframe", "-o", "10017_x"], "jMAVSim"),
    (["model", "px4-airframe", "-o", "/no/such/dir/4901_none_aliv3"], "cannot write"),
    (["flight-test", "udpin:127.0.0.1:1", "--scenario", "loop"], "--scenario 'loop'"),
    (["flight-test", "udpin:127.0.0.1:1", "--scenario", "hover", "--yes", "--altitude",
      "0.2"], "--altitude"),
    (["flight-test", "nowhere", "--scenario", "hover", "--yes"], "nowhere"),
])
def test_bad_input_is_one_line_exit_2(argv, named, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and named in err


def test_flight_test_without_yes_asks_and_sends_nothing_off_a_terminal(capsys, monkeypatch):
    """Arming is never a default: with no terminal to answer on, it refuses before opening
    the link (a listening vehicle hears nothing)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        vehicle.bind(("127.0.0.1", 0))
        vehicle.settimeout(0.5)
        port = vehicle.getsockname()[1]
        monkeypatch.setattr(sys, "stdin", io.StringIO("y\n"))  # not a terminal
        assert main(["flight-test", f"udpout:127.0.0.1:{port}", "--scenario", "hover"]) == 2
        assert "--yes" in capsys.readouterr().err
        with pytest.raises(TimeoutError):
            vehicle.recv(1024)


def test_flight_test_with_no_vehicle_says_so(capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["flight-test", f"udpin:127.0.0.1:{port}", "--scenario", "hover", "--yes",
                 "--connect-timeout", "1", "--quiet"]) == 2
    assert "no autopilot heartbeat within 1 s" in capsys.readouterr().err


def test_the_flight_tests_are_the_issues_and_name_their_scenario():
    assert {"hover", "att-step-roll", "att-step-pitch", "yaw-90", "yaw-360", "alt-step",
            "x-step"} <= set(MANOEUVRES)
    assert MANOEUVRES["hover"].duration_s == 60.0
    for name, m in MANOEUVRES.items():
        assert m.scenario in (None, name)
