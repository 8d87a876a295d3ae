"""``aliv params`` against a tiny fake parameter server on a real UDP link, and (``realtime``)
against the simulated vehicle, ``aliv sim`` in its own process: save, diff and push of
QGroundControl, MAVProxy and Mission Planner files, and of ``aliv tune``'s output."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from aliv.main import main
from analysis.control.flight_params import PARAMS
from flightdata.mavlink.dialect import mavlink
from groundstation.link.protocol import free_udp_port
from groundstation.parameters.client import ParamError, read_param_file
from tests.helpers import FakeParamServer, aliv3_param_types, qgc_load

pytestmark = pytest.mark.usefixtures("no_threads_left")
REAL32, INT32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32


@pytest.fixture
def server():
    port = free_udp_port()
    s = FakeParamServer(port)
    s.port = port
    yield s
    s.close()


def params(capsys, server, *argv: str, timeout: float = 20.0) -> tuple[int, str, str]:
    """``aliv params`` on the fake server; ``timeout`` is the command's own (generous: the
    server answers at once, the timeout only ends a wait for what never comes)."""
    code = main(["params", f"udpin:127.0.0.1:{server.port}", *argv, "--timeout", str(timeout)])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_list_fetches_missing_indices_and_decodes_integers(capsys, server):
    code, out, _ = params(capsys, server, "list", "--json")
    data = json.loads(out)
    assert code == 0 and data["count"] == len(server.names)
    assert data["params"]["P_03"] == 3.0 and data["params"]["P_07"] == 7.0  # re-requested
    assert data["params"]["SYS_AUTOSTART"] == 4001 and data["types"]["SYS_AUTOSTART"] == "INT32"
    assert data["params"]["MPC_XY_P"] == pytest.approx(0.95)
    assert server.sets == 0  # reading sends nothing that changes the vehicle


def test_get_and_set(capsys, server):
    code, out, _ = params(capsys, server, "get", "MPC_XY_P")
    assert code == 0 and out.strip() == "MPC_XY_P = 0.95"
    # the timeout bounds finding the vehicle too: long enough for a loaded machine's heartbeat
    code, out, err = params(capsys, server, "get", "NOPE", timeout=2.0)
    assert code == 2 and "no parameter NOPE" in err
    code, out, _ = params(capsys, server, "set", "SYS_AUTOSTART", "4002", "--json")
    assert code == 0 and json.loads(out)["value"] == 4002 and json.loads(out)["before"] == 4001
    assert server.params["SYS_AUTOSTART"] == (4002.0, INT32)
    code, out, err = params(capsys, server, "set", "LIM_MAX", "50")
    assert code == 1 and "kept 10" in out and err.count("\n") == 1  # the vehicle clamped it
    code, _, err = params(capsys, server, "set", "SYS_AUTOSTART", "1.5")
    assert code == 2 and "integer" in err


def test_push_verifies_by_reading_back(capsys, server, tmp_path):
    good = tmp_path / "good.params"
    good.write_text("# Onboard parameters for Vehicle 1\n#\n"
                    "# Vehicle-Id Component-Id Name Value Type\n"
                    "1\t1\tMPC_XY_P\t1.25\t9\n1\t1\tSYS_AUTOSTART\t4010\t6\n"
                    "1\t1\tP_05\t55\t9\n\n1\t1\tP_06\t66\t9\n")
    code, out, _ = params(capsys, server, "push", str(good))
    assert code == 0, out
    assert "4 of 4 parameters verified" in out
    assert server.params["MPC_XY_P"][0] == pytest.approx(1.25)
    assert server.params["P_05"][0] == 55 and server.params["P_06"][0] == 66
    assert server.params["SYS_AUTOSTART"] == (4010.0, INT32)
    plain = tmp_path / "plain.parm"  # MAVProxy's NAME VALUE, Mission Planner's NAME,VALUE
    plain.write_text("P_05 56  # a comment\nP_06,67\n")
    code, out, _ = params(capsys, server, "push", str(plain))
    assert code == 0 and "2 of 2 parameters verified" in out
    assert server.params["P_05"][0] == 56 and server.params["P_06"][0] == 67

    clamped = tmp_path / "clamped.params"
    clamped.write_text("LIM_MAX 99\nP_01 1\n")
    code, out, _ = params(capsys, server, "push", str(clamped), "--json")
    data = json.loads(out)
    assert code == 1 and not data["ok"]
    status = {p["name"]: p["status"] for p in data["params"]}
    assert status == {"LIM_MAX": "DIFFERS", "P_01": "unchanged"}


def test_push_refuses_bad_files_and_unknown_names_before_sending(capsys, server, tmp_path):
    unknown = tmp_path / "unknown.params"
    unknown.write_text("P_01 2\nNOT_THERE 1\n")
    sets = server.sets
    code, _, err = params(capsys, server, "push", str(unknown))
    assert code == 2 and "NOT_THERE" in err and server.sets == sets
    bad = tmp_path / "bad.params"
    bad.write_text("P_01 two\n")
    code, _, err = params(capsys, server, "push", str(bad))
    assert code == 2 and "bad.params:1" in err and err.count("\n") == 1


def test_param_file_formats(tmp_path):
    f = tmp_path / "x.params"
    for text in ("A 1\nB 2.5\n# c\nC 3\n", "A,1\nB,2.5\n#c\nC,3\n",
                 "# Onboard parameters for Vehicle 1\n1\t1\tA\t1\t6\n1\t1\tB\t2.5\t9\n"
                 "1\t1\tC\t3\t9\n"):
        f.write_text(text)
        assert read_param_file(f) == [("A", 1.0), ("B", 2.5), ("C", 3.0)]
    f.write_text("A 1\n1\t1\tB\t2.5\t9\n")  # one format per file
    with pytest.raises(ParamError, match="x.params:2: .*one format all through"):
        read_param_file(f)


def test_push_checks_a_qgroundcontrol_files_ids_and_types(capsys, server, tmp_path):
    other = tmp_path / "other.params"
    other.write_text("2\t1\tP_01\t11\t9\n2\t1\tSYS_AUTOSTART\t4011\t6\n")
    code, _, err = params(capsys, server, "push", str(other))
    assert code == 2 and err.count("\n") == 1 and server.sets == 0
    assert "is for system 2" in err and "vehicle is system 1" in err and "--force" in err
    code, out, err = params(capsys, server, "push", str(other), "--force")
    assert code == 0 and "2 of 2 parameters verified" in out and "--force" in err
    assert server.params["P_01"][0] == 11 and server.params["SYS_AUTOSTART"][0] == 4011
    component = tmp_path / "component.params"
    component.write_text("1\t100\tP_01\t12\t9\n")
    code, _, err = params(capsys, server, "push", str(component))
    assert code == 2 and "component 100" in err and server.params["P_01"][0] == 11
    typed = tmp_path / "typed.params"  # SYS_AUTOSTART is INT32 on the vehicle
    typed.write_text("1\t1\tSYS_AUTOSTART\t4012\t9\n1\t1\tP_01\t13\t9\n")
    sets = server.sets
    code, _, err = params(capsys, server, "push", str(typed))
    assert code == 2 and err.count("\n") == 1 and server.sets == sets
    assert "SYS_AUTOSTART is REAL32 in the file and INT32 on the vehicle" in err
    code, out, err = params(capsys, server, "push", str(typed), "--force", "--json")
    assert code == 0 and json.loads(out)["ok"] and server.params["SYS_AUTOSTART"] == (
        4012.0, INT32)


def test_diff_lists_both_sides(capsys, server, tmp_path):
    f = tmp_path / "d.params"
    f.write_text("1\t1\tMPC_XY_P\t0.95\t9\n1\t1\tP_02\t2.5\t9\n1\t1\tSYS_AUTOSTART\t4001\t9\n"
                 "1\t1\tNOT_THERE\t1\t9\n")
    code, out, _ = params(capsys, server, "diff", str(f), "--json")
    data = json.loads(out)
    assert code == 1 and server.sets == 0
    rows = {r["name"]: r for r in data["differences"]}
    assert rows["P_02"] == {"name": "P_02", "status": "differs", "vehicle": 2.0, "file": 2.5,
                            "vehicle_type": "REAL32", "file_type": "REAL32"}
    assert rows["SYS_AUTOSTART"]["status"] == "type differs"
    assert rows["NOT_THERE"]["status"] == "not on the vehicle"
    assert rows["NOT_THERE"]["vehicle"] is None
    assert rows["LIM_MAX"]["status"] == "not in the file" and rows["LIM_MAX"]["file"] is None
    assert "MPC_XY_P" not in rows and data["same"] == 1 and data["format"] == "qgc"
    assert len(rows) == 3 + len(server.names) - 3
    code, out, _ = params(capsys, server, "diff", str(f))
    lines = out.splitlines()
    assert code == 1 and lines[0].split() == ["NAME", "VEHICLE", "FILE", "STATUS"]
    assert lines[1].split() == ["P_02", "2", "2.5", "differs"]
    assert "1 the same; 1 differs, 1 type differs, 1 not on the vehicle, 20 not in the file" in out
    same = tmp_path / "same.parm"
    same.write_text("MPC_XY_P 0.95\nP_02 2\n")
    code, out, _ = params(capsys, server, "diff", str(same))
    assert code == 0 and "2 the same" in out  # what the file leaves out does not count
    fraction = tmp_path / "fraction.parm"  # not an integer where the vehicle has one
    fraction.write_text("SYS_AUTOSTART 4001.5\n")
    code, out, _ = params(capsys, server, "diff", str(fraction), "--json")
    row = json.loads(out)["differences"][0]
    assert code == 1 and (row["vehicle"], row["file"], row["status"]) == (4001, 4001.5,
                                                                          "differs")
    code, out, _ = params(capsys, server, "diff", str(fraction))
    assert out.splitlines()[1].split() == ["SYS_AUTOSTART", "4001", "4001.5", "differs"]


# --- against the simulated vehicle (aliv sim, in its own process) ---------------------------
@pytest.fixture
def sim_port(tmp_path):
    """``aliv sim`` sending to a free port (its own process, stopped after the test; what it
    says on stderr is in the failure message of a test it did not serve)."""
    port = free_udp_port()
    log = (tmp_path / "sim.stderr").open("w+")
    proc = subprocess.Popen([sys.executable, "-m", "aliv.main", "sim",
                             "--connect", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=log, text=True)
    try:
        yield port
    finally:
        early = proc.poll()
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.seek(0)
        said = log.read()
        log.close()
        if early is not None or said.strip():  # shown with a failure (captured otherwise)
            sys.stderr.write(f"aliv sim {'exited early, ' if early is not None else ''}"
                             f"exit {proc.returncode}; its stderr:\n{said[-4000:]}\n")


def sim_params(capsys, port: int, *argv: str) -> tuple[int, str, str]:
    """``aliv params`` on the simulated vehicle; its timeout only ends a wait for what never
    comes (the first call also waits for the vehicle to start)."""
    code = main(["params", f"udpin:127.0.0.1:{port}", *argv, "--timeout", "60"])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.realtime
def test_save_diff_and_push_on_the_simulated_vehicle(capsys, sim_port, tmp_path):
    saved = tmp_path / "aliv3.params"
    code, out, _ = sim_params(capsys, sim_port, "save", str(saved), "--json")
    assert code == 0 and json.loads(out) == {"file": str(saved), "format": "qgc", "sysid": 1,
                                             "compid": 1, "count": len(PARAMS)}
    text = saved.read_text()
    # QGroundControl loads every line of it into the simulated ALIV3, with its types
    loaded = qgc_load(text, 1, aliv3_param_types())
    assert loaded["refused"] is None and not loaded["skipped_lines"]
    assert not loaded["missing"] and not loaded["type_mismatch"] and not loaded["invalid"]
    assert len(loaded["set"]) == len(PARAMS) and loaded["set"]["MIS_TAKEOFF_ALT"] == 2.5
    assert "1\t1\tSYS_HITL\t0\t6" in text.splitlines()  # the vehicle's INT32
    names = [line.split("\t")[2] for line in text.splitlines() if not line.startswith("#")]
    assert names == sorted(names)  # as QGroundControl saves them

    code, out, _ = sim_params(capsys, sim_port, "diff", str(saved))
    assert code == 0 and f"{len(PARAMS)} the same" in out

    edited = tmp_path / "edited.params"
    edited.write_text(text.replace("\tMIS_TAKEOFF_ALT\t2.5\t", "\tMIS_TAKEOFF_ALT\t3.5\t"))
    code, out, _ = sim_params(capsys, sim_port, "diff", str(edited), "--json")
    data = json.loads(out)
    assert code == 1 and data["differences"] == [
        {"name": "MIS_TAKEOFF_ALT", "status": "differs", "vehicle": 2.5, "file": 3.5,
         "vehicle_type": "REAL32", "file_type": "REAL32"}]
    code, out, _ = sim_params(capsys, sim_port, "push", str(edited))
    assert code == 0 and f"{len(PARAMS)} of {len(PARAMS)} parameters verified" in out
    assert [line.split() for line in out.splitlines() if line.endswith(" set")] == [
        ["MIS_TAKEOFF_ALT", "3.5", "2.5", "3.5", "set"]]
    code, out, _ = sim_params(capsys, sim_port, "diff", str(edited))
    assert code == 0


@pytest.mark.realtime
def test_push_refusals_and_other_formats_on_the_simulated_vehicle(capsys, sim_port, tmp_path):
    other = tmp_path / "other.params"
    other.write_text("# Onboard parameters for Vehicle 2\n2\t1\tMIS_TAKEOFF_ALT\t4\t9\n")
    code, _, err = sim_params(capsys, sim_port, "push", str(other))
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err == (f"aliv params: error: {other} is for system 2 (its lines' first field) and "
                   "the vehicle is system 1: nothing sent (--force pushes it anyway)\n")
    code, out, _ = sim_params(capsys, sim_port, "get", "MIS_TAKEOFF_ALT")
    assert out.strip() == "MIS_TAKEOFF_ALT = 2.5"  # nothing was sent
    code, out, err = sim_params(capsys, sim_port, "push", str(other), "--force")
    assert code == 0 and "1 of 1 parameters verified" in out and "--force" in err

    typed = tmp_path / "typed.params"
    typed.write_text("1\t1\tMIS_TAKEOFF_ALT\t5\t6\n")
    code, _, err = sim_params(capsys, sim_port, "push", str(typed))
    assert code == 2 and "MIS_TAKEOFF_ALT is INT32 in the file and REAL32 on the vehicle" in err

    from pymavlink.mavparm import MAVParmDict

    mavproxy = MAVParmDict()
    mavproxy.update({"MIS_TAKEOFF_ALT": 3.25, "TRIM_PHI2": 12.5})
    mavproxy.save(str(tmp_path / "mav.parm"), "*")  # MAVProxy's "param save"
    code, out, _ = sim_params(capsys, sim_port, "push", str(tmp_path / "mav.parm"), "--json")
    assert code == 0 and json.loads(out)["format"] == "mavproxy" and json.loads(out)["ok"]
    (tmp_path / "mp.param").write_text("MIS_TAKEOFF_ALT,2.75\r\nTRIM_PHI2,-3\r\n")
    code, out, _ = sim_params(capsys, sim_port, "push", str(tmp_path / "mp.param"), "--json")
    assert code == 0 and json.loads(out)["format"] == "missionplanner"
    code, out, _ = sim_params(capsys, sim_port, "list", "--json")
    listed = json.loads(out)["params"]
    assert listed["MIS_TAKEOFF_ALT"] == 2.75 and listed["TRIM_PHI2"] == -3.0


@pytest.mark.realtime
def test_tune_output_pushes_to_the_simulated_vehicle(capsys, sim_port, tmp_path, monkeypatch):
    import aliv.commands.tune as tune_cmd
    from replay.synthetic import synthetic_flight

    flight = synthetic_flight(40.0, seed=8, accel_sigma=0.8)
    monkeypatch.setattr(tune_cmd, "load_flight", lambda path: flight)
    toml = tmp_path / "tuned.toml"
    assert main(["tune", "flight.ulg", "--max-evaluations", "12", "-o", str(toml)]) == 0
    capsys.readouterr()
    tuned = toml.with_suffix(".params")
    code, out, _ = sim_params(capsys, sim_port, "diff", str(tuned))
    assert code == 1 and "FEKF_Q_ANG" in out  # the tuned values are not the defaults
    code, out, _ = sim_params(capsys, sim_port, "push", str(tuned))
    assert code == 0 and "9 of 9 parameters verified" in out
    code, out, _ = sim_params(capsys, sim_port, "diff", str(tuned))
    assert code == 0 and "9 the same" in out
