"""A bare ``HOST:PORT`` is read as pymavlink reads it (issue 26): ``mavlink_connection`` opens
any string with a ``:`` and no known kind as ``mavudp(device, input=input)``, listening by
default (MAVProxy's ``--master 127.0.0.1:14550``) and sending for an output (MAVProxy opens
its ``--out`` with ``input=False``). aliv refused it as "no such serial device"."""

from __future__ import annotations

import json

import pytest

from aliv.main import main
from flightdata.mavlink.dialect import mavlink
from groundstation.link.protocol import free_udp_port, full_connection, open_connection
from groundstation.link.transport import Transport
from tests.helpers import FakeParamServer


@pytest.mark.parametrize(("given", "listening", "output"), [
    ("127.0.0.1:14550", "udpin:127.0.0.1:14550", "udpout:127.0.0.1:14550"),
    ("localhost:14551", "udpin:localhost:14551", "udpout:localhost:14551"),
    ("0.0.0.0:14550", "udpin:0.0.0.0:14550", "udpout:0.0.0.0:14550"),
    # what already names its kind, a serial device, and what is no HOST:PORT: unchanged
    ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14550", "udpout:127.0.0.1:14550"),
    ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760"),
    ("udpin:14550", "udpin:14550", "udpin:14550"),
    ("/dev/ttyACM0,921600", "/dev/ttyACM0,921600", "/dev/ttyACM0,921600"),
    ("host:port", "host:port", "host:port"),
])
def test_a_bare_host_port_gets_the_kind_pymavlink_gives_it(given, listening, output):
    assert full_connection(given) == listening
    assert full_connection(given, output=True) == output


def test_a_bare_host_port_listens_and_as_an_output_sends():
    port = free_udp_port()
    listener = open_connection(f"127.0.0.1:{port}", 255, 190)
    sender = open_connection(f"127.0.0.1:{port}", 1, 1, output=True)
    try:
        assert listener.udp_server and not sender.udp_server
        sender.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3)
        heard = listener.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert heard is not None and heard.get_srcSystem() == 1
    finally:
        listener.close()
        sender.close()


def test_a_transport_names_the_link_it_opened():
    port = free_udp_port()
    link = Transport(f"127.0.0.1:{port}", 255, 190)
    out = Transport(f"127.0.0.1:{port}", 255, 191, output=True)
    try:
        assert link.name == f"udpin:127.0.0.1:{port}" and link.listens
        assert out.name == f"udpout:127.0.0.1:{port}" and not out.listens
    finally:
        link.close()
        out.close()


@pytest.mark.usefixtures("no_threads_left")
def test_aliv_params_reads_a_vehicle_on_a_bare_host_port(capsys):
    port = free_udp_port()
    server = FakeParamServer(port)  # sends to 127.0.0.1:port, as PX4 SITL to 14550
    try:
        code = main(["params", f"127.0.0.1:{port}", "get", "MPC_XY_P", "--json",
                     "--timeout", "20"])
    finally:
        server.close()
    assert code == 0
    assert json.loads(capsys.readouterr().out)["value"] == pytest.approx(0.95)
