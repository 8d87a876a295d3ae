"""``aliv params`` against a tiny fake parameter server on a real UDP link."""

from __future__ import annotations

import json
import struct
import threading
import time

import pytest

from groundstation.cli.main import main
from groundstation.link.protocol import free_udp_port, mavlink, open_connection
from groundstation.params import read_param_file

pytestmark = pytest.mark.usefixtures("no_threads_left")
REAL32, INT32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32


class FakeParamServer:
    """PX4-like: integers byte-wise; drops two indices of the first list; LIM_MAX <= 10."""

    def __init__(self, port: int) -> None:
        self.params: dict[str, tuple[float, int]] = {
            "MPC_XY_P": (0.95, REAL32), "SYS_AUTOSTART": (4001.0, INT32), "LIM_MAX": (5.0, REAL32),
            **{f"P_{i:02d}": (float(i), REAL32) for i in range(20)}}
        self.names = list(self.params)
        self.sets = 0
        self.list_requests = 0
        self._stop = threading.Event()
        self.conn = open_connection(f"udpout:127.0.0.1:{port}", 1, 1)
        self.thread = threading.Thread(target=self._run)
        self.thread.start()

    def _value(self, name: str):
        value, kind = self.params[name]
        if kind == INT32:
            value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return self.conn.mav.param_value_send(name.encode(), value, kind, len(self.names),
                                              self.names.index(name))

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb:
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR,
                                             mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3)
                next_hb = time.monotonic() + 0.1
            m = self.conn.recv_match(blocking=True, timeout=0.02)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "PARAM_REQUEST_LIST":
                self.list_requests += 1
                for i, name in enumerate(self.names):
                    if self.list_requests == 1 and i in (3, 7):
                        continue  # lost on the radio
                    self._value(name)
            elif kind == "PARAM_REQUEST_READ":
                name = (self.names[m.param_index] if 0 <= m.param_index < len(self.names)
                        else m.param_id)
                if name in self.params:
                    self._value(name)
            elif kind == "PARAM_SET" and m.param_id in self.params:
                value = m.param_value
                if m.param_type == INT32:
                    value = struct.unpack("<i", struct.pack("<f", value))[0]
                if m.param_id == "LIM_MAX":
                    value = min(value, 10.0)
                self.params[m.param_id] = (float(value), self.params[m.param_id][1])
                self.sets += 1
                self._value(m.param_id)

    def close(self) -> None:
        self._stop.set()
        self.thread.join()
        self.conn.close()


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
    code, out, err = params(capsys, server, "get", "NOPE", timeout=0.5)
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
    good.write_text("# QGroundControl export\n# vehicle 1\n"
                    "1\t1\tMPC_XY_P\t1.25\t9\n1\t1\tSYS_AUTOSTART\t4010\t6\n"
                    "P_05 55  # a plain line\n\nP_06,66\n")
    code, out, _ = params(capsys, server, "push", str(good))
    assert code == 0, out
    assert "4 of 4 parameters verified" in out
    assert server.params["MPC_XY_P"][0] == pytest.approx(1.25)
    assert server.params["P_05"][0] == 55 and server.params["P_06"][0] == 66
    assert server.params["SYS_AUTOSTART"] == (4010.0, INT32)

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
    f.write_text("A 1\n1\t1\tB\t2.5\t9\n# c\nC,3\n")
    assert read_param_file(f) == [("A", 1.0), ("B", 2.5), ("C", 3.0)]
