"""The smaller items of issue 14: where ``aliv sim``'s sockets listen, whom a ``udpin`` link
answers, and two refusals that had no test of their own (``params set NAME nan``,
``sim --require-signing``)."""

from __future__ import annotations

import json
import os
import signal
import socket
import threading
import time

import pytest

from aliv.main import main
from analysis.control.flight_params import PARAMS
from flightdata.mavlink.dialect import mavlink
from groundstation.link.protocol import free_udp_port, load_signing_key, open_connection
from groundstation.link.transport import MAX_UDP_PEERS, Transport
from tests.helpers import FakeParamServer


@pytest.mark.parametrize("connection", ["udpout:127.0.0.1:{port}", "udpout:localhost:{port}"])
def test_a_udpout_link_to_this_machine_speaks_from_loopback_only(connection):
    """Before, the kernel bound the sending socket on 0.0.0.0 at its first send: anyone on
    the network could talk to ``aliv sim``'s default link."""
    conn = open_connection(connection.format(port=free_udp_port()), 1, 1)
    try:
        assert conn.port.getsockname()[0] == "127.0.0.1"
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert conn.port.getsockname()[0] == "127.0.0.1"
    finally:
        conn.close()


def test_a_udpout_link_to_another_host_is_left_to_the_kernel():
    conn = open_connection("udpout:192.0.2.1:14550", 1, 1)  # TEST-NET-1: never reached
    try:
        assert conn.port.getsockname()[0] == "0.0.0.0"  # not bound yet: the route decides
    finally:
        conn.close()


@pytest.mark.usefixtures("no_threads_left")
@pytest.mark.parametrize("value", ["nan", "inf"])
def test_params_set_of_a_non_finite_value_on_a_real_name_is_refused_before_sending(
        capsys, value):
    port = free_udp_port()
    server = FakeParamServer(port)  # MPC_XY_P is a real PX4 name, at 0.95 there
    try:
        code = main(["params", f"udpin:127.0.0.1:{port}", "set", "MPC_XY_P", value,
                     "--timeout", "20"])
        err = capsys.readouterr().err
    finally:
        server.close()
    assert code == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "MPC_XY_P" in err or value in err
    assert server.sets == 0 and server.params["MPC_XY_P"][0] == pytest.approx(0.95)


def _ground_station(port: int, key: bytes, answers: dict, done: threading.Event) -> None:
    """Ask the simulated vehicle for one parameter unsigned, then another one signed; the
    sim answers in order, so once the signed answer is in, the unsigned one never will be.
    Then stop ``aliv sim`` as a user would (SIGTERM)."""
    unsigned_name, signed_name = PARAMS[0].name, PARAMS[1].name
    gcs = open_connection(f"udpin:127.0.0.1:{port}", 255, 190)
    try:
        deadline = time.monotonic() + 120  # ends a hung test only
        gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=120)  # the sim is up
        gcs.mav.param_request_read_send(1, 1, unsigned_name.encode(), -1)
        gcs.setup_signing(key, sign_outgoing=True)
        gcs.mav.param_request_read_send(1, 1, signed_name.encode(), -1)
        while time.monotonic() < deadline and signed_name not in answers:
            msg = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if msg is not None:
                answers[msg.param_id] = msg._signed
    finally:
        gcs.close()
        done.set()
        os.kill(os.getpid(), signal.SIGTERM)  # aliv sim stops cleanly on it


@pytest.mark.realtime
def test_sim_require_signing_ignores_unsigned_frames_and_answers_signed_ones(capsys, tmp_path):
    key_file = tmp_path / "key.txt"
    key_file.write_text("issue 14 passphrase\n")
    port = free_udp_port()
    answers: dict = {}
    done = threading.Event()
    gcs = threading.Thread(target=_ground_station,
                           args=(port, load_signing_key(key_file), answers, done), daemon=True)
    gcs.start()
    code = main(["sim", "--connect", f"udpout:127.0.0.1:{port}", "--api", "none",
                 "--signing-key", str(key_file), "--require-signing", "--quiet", "--json"])
    gcs.join(30)
    summary = json.loads(capsys.readouterr().out)
    assert done.is_set() and code == 0
    assert answers.get(PARAMS[1].name) is True  # the signed request: answered, signed
    assert PARAMS[0].name not in answers  # the unsigned one: ignored
    assert summary["rejected_by_type"] == {"PARAM_REQUEST_READ": 1}


def test_a_udpin_link_answers_a_bounded_number_of_mavlink_senders_and_no_junk_sender():
    """pymavlink sends everything to every sender it heard: a junk flood from many ports
    would have been answered by each heartbeat, stream request and parameter fetch."""
    port = free_udp_port()
    link = Transport(f"udpin:127.0.0.1:{port}", 255, 190)
    mav = mavlink.MAVLink(None, 1, 1)
    heartbeat = mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                     0, 0, 0).pack(mav)
    senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(20)]
    try:
        for i, sock in enumerate(senders):
            sock.sendto(b"\x00junk" if i % 2 == 0 else heartbeat, ("127.0.0.1", port))
        read = 0
        while read < len(senders):
            assert link.wait(30.0), "the datagrams sent on loopback never came"
            while link.read():
                read += 1
        mavlink_ports = {s.getsockname()[1] for i, s in enumerate(senders) if i % 2}
        peers = {address[1] for address in link.conn.clients}
        assert len(peers) == MAX_UDP_PEERS and peers <= mavlink_ports
        assert link.unanswered_senders == len(senders) - MAX_UDP_PEERS
    finally:
        for sock in senders:
            sock.close()
        link.close()
