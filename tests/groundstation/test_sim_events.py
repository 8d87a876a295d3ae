"""``aliv sim`` speaks PX4's events protocol (docs/px4-conformance.md): its FTP server serves
PX4's event definitions for the events it sends, the ground station reads them from it as it
reads PX4's, and a flight's arming, takeoff, landing and disarming come as PX4's own events
(ids and text of PX4 v1.14's ``all_events.json``), with the STATUSTEXT copies PX4 sends beside
them; a missed event is sent again when asked, one no longer held is answered with
RESPONSE_EVENT_ERROR.
"""

from __future__ import annotations

import json
import lzma
import threading

import pytest

from flightdata.mavlink.dialect import mavlink
from flightdata.mavlink.px4_events import DEFINITIONS_PATH, EventDefinitions
from groundstation.autopilot.endpoint import SimSettings, build_simulation
from groundstation.autopilot.events import (
    ARMED_BY,
    BUFFER_EVENTS,
    DISARMED_BY,
    KINDS,
    EventSender,
    definitions_file,
)
from groundstation.autopilot.ftp import FtpServer
from groundstation.link.connection import LinkConfig
from groundstation.link.ftp_client import FtpClient, FtpError
from groundstation.link.ftp_protocol import px4_crc32
from groundstation.link.protocol import free_udp_port, open_connection
from groundstation.station import GroundStation, StationConfig
from tests.helpers import wait_for
from tests.px4_sitl import PX4_SITL


class _Loopback:
    """The simulated vehicle's FTP server and the ground station's client, wired directly."""

    def __init__(self, files: dict[str, bytes]) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.replies: list = []
        self.server = FtpServer(mavlink.MAVLink(None, 1, 1), self.replies.append, files=files)

    def send(self, msg) -> None:
        msg._header = mavlink.MAVLink_header(110, srcSystem=255, srcComponent=190)
        self.server.handle(msg)

    def receive(self, timeout: float) -> list:
        out, self.replies[:] = list(self.replies), []
        for m in out:
            m._header = mavlink.MAVLink_header(110, srcSystem=1, srcComponent=1)
        return out


def test_the_ftp_server_serves_its_files_as_px4_does():
    contents = definitions_file()
    big = bytes(range(256)) * 200  # several bursts' worth
    link = _Loopback({DEFINITIONS_PATH: contents, "/etc/extras/big.bin": big})
    client = FtpClient(link, link.mav, 1, 1)
    assert client.read(DEFINITIONS_PATH) == contents
    assert client.read("/etc/extras/big.bin") == big
    assert client.read("/etc/extras/big.bin", single_reads=True) == big
    listing = {(e.name, e.is_dir, e.size) for e in client.list_directory("/etc/extras")}
    assert listing == {("all_events.json.xz", False, len(contents)),
                       ("big.bin", False, len(big))}
    assert {(e.name, e.is_dir) for e in client.list_directory("/")} == {("etc", True)}
    assert client.crc32(DEFINITIONS_PATH) == px4_crc32(contents)
    with pytest.raises(FtpError, match="file not found"):
        client.read("/etc/extras/parameters.json.xz")
    with pytest.raises(FtpError, match="file not found"):
        client.list_directory("/log")


def test_its_definitions_are_px4s_own():
    EventDefinitions.from_bytes(definitions_file(), "aliv sim")  # libevents reads them
    ours = json.loads(lzma.decompress(definitions_file()))["components"]["1"]
    assert ours["namespace"] == "px4"
    px4_file = PX4_SITL / "etc" / "extras" / "all_events.json.xz"
    if not px4_file.is_file():
        pytest.skip(f"{px4_file} is absent (PX4 SITL lives in ../shared/px4-sitl)")
    px4 = json.loads(lzma.decompress(px4_file.read_bytes()))["components"]["1"]
    events = {sub: e for group in px4["event_groups"].values()
              for sub, e in group["events"].items()}
    for kind in KINDS:  # the ids, names, texts and argument types PX4 v1.14 has
        theirs = events[str(kind.sub_id)]
        assert (theirs["name"], theirs["message"]) == (kind.name, kind.message)
        assert [a["type"] for a in theirs.get("arguments", [])] == list(kind.arguments)
    reasons = px4["enums"]["arm_disarm_reason_t"]["entries"]
    ours_reasons = ours["enums"]["arm_disarm_reason_t"]["entries"]
    assert {k: v["description"] for k, v in reasons.items()} == \
        {k: v["description"] for k, v in ours_reasons.items()}


def test_a_missed_event_is_sent_again_and_one_no_longer_held_is_an_error():
    sent: list = []
    sender = EventSender(sent.append, lambda: 1234)
    for _ in range(BUFFER_EVENTS + 5):
        sender.send(ARMED_BY, "command_external")
    assert sender.send(DISARMED_BY, "auto_disarm_land") == "Disarmed by landing"
    definitions = EventDefinitions.from_bytes(definitions_file())
    first = definitions.event(sent[0], 1, 1)
    assert (first.text, first.severity, first.sequence) == \
        ("Armed by external command", "INFO", 0)
    answers: list = []
    request = mavlink.MAVLink_request_event_message(1, 1, 24, 25)
    request._header = mavlink.MAVLink_header(412, srcSystem=255, srcComponent=190)
    sender.answer(request, answers.append)
    assert [m.sequence for m in answers] == [24, 25]
    assert definitions.event(answers[1], 1, 1).text == "Disarmed by landing"
    answers.clear()
    old = mavlink.MAVLink_request_event_message(1, 1, 2, 2)
    old._header = request._header
    sender.answer(old, answers.append)
    (error,) = answers
    assert error.get_type() == "RESPONSE_EVENT_ERROR"
    assert (error.sequence, error.sequence_oldest_available) == (2, 6)
    sender.tick(0.0)
    assert sent[-1].get_type() == "CURRENT_EVENT_SEQUENCE" and sent[-1].sequence == 25


@pytest.mark.realtime
@pytest.mark.usefixtures("no_threads_left")
def test_a_flight_on_aliv_sim_comes_as_px4s_events_with_their_text():
    gcs_port, api_port = free_udp_port(), free_udp_port()
    ep = build_simulation(SimSettings(connect=f"udpout:127.0.0.1:{gcs_port}",
                                      api=f"udpout:127.0.0.1:{api_port}", seed=4))
    station = GroundStation(StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{gcs_port}")))
    api = open_connection(f"udpin:127.0.0.1:{api_port}", 255, 190)
    stop = threading.Event()
    sim = threading.Thread(target=ep.run, kwargs={"speed": 4.0, "stop": stop})
    sim.start()

    def said() -> list[str]:
        return [m.text for m in station.vehicle_messages if m.source == "event"]

    def command(command_id: int, *params: float) -> int:
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        api.mav.command_long_send(1, 1, command_id, 0, *values)
        ack = wait_for(f"COMMAND_ACK {command_id}", lambda: api.recv_match(
            type="COMMAND_ACK", blocking=True, timeout=0.05), 30.0,
            step=lambda: station.poll(0.01))
        return ack.result

    try:
        wait_for("a heartbeat on the API link", lambda: api.recv_match(
            type="HEARTBEAT", blocking=True, timeout=0.05), 30.0)  # its address learnt
        wait_for("the definitions read from the vehicle",
                 lambda: station.event_definitions_source is not None, 60.0,
                 step=lambda: station.poll(0.05))
        assert station.event_definitions_source == f"{DEFINITIONS_PATH} of the vehicle"
        wait_for("the vehicle armable", lambda: command(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED, 60.0,
            step=lambda: station.poll(0.2))
        assert command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"),
                       float("nan"), float("nan")) == mavlink.MAV_RESULT_ACCEPTED
        wait_for("Takeoff detected", lambda: "Takeoff detected" in said(), 60.0,
                 step=lambda: station.poll(0.05))
        assert command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, float("nan"), float("nan"),
                       float("nan"), float("nan")) == mavlink.MAV_RESULT_ACCEPTED
        wait_for("Disarmed by landing", lambda: "Disarmed by landing" in said(), 120.0,
                 step=lambda: station.poll(0.05))
        summary = station.summary()
    finally:
        station.close()
        stop.set()
        sim.join()
        api.close()
        ep.close()
    assert said() == ["Armed by external command", "Takeoff detected", "Landing detected",
                      "Disarmed by landing"]
    # PX4's STATUSTEXT copies (ending in a tab) are left out once the events are read
    texts = [m.text for m in station.vehicle_messages]
    assert texts.count("Takeoff detected") == 1
    assert summary["link_errors"]["unknown_ids"] == {}
