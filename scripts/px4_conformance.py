"""``python scripts/px4_conformance.py --peer sim|px4 [--seconds 20] [--json]``: what a client
sees of a vehicle on the ground, measured the same way on ``aliv sim`` and on PX4 SITL
(flown by ``aliv hil``), for the table in docs/px4-conformance.md.

The peer is started here as a user starts it (``aliv sim`` with PX4 SITL's two links;
``aliv hil`` and ``../shared/px4-sitl/run-px4-sitl`` with the airframe ``aliv model
px4-airframe`` writes). Then, on the ground-station link (UDP 14550) and the API link
(UDP 14540), for ``--seconds``: every message type the vehicle sends and its rate; the
heartbeat's fields; AUTOPILOT_VERSION asked for with MAV_CMD_REQUEST_MESSAGE; the parameter
count (PARAM_VALUE's ``param_count``); the answer to a few commands a ground station sends
(a message interval asked and set back, an unknown command, the mode set to Hold); whether
MAVLink FTP lists ``/`` and the events protocol speaks (CURRENT_EVENT_SEQUENCE).

Nothing here flies: the vehicle stays disarmed. PX4 SITL is needed for ``--peer px4``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from flightdata.mavlink.dialect import mavlink, px4_mode_name  # noqa: E402
from groundstation.flight_test.commands import PX4_HOLD, RESULTS  # noqa: E402
from groundstation.link.ftp_client import FtpClient, FtpError  # noqa: E402
from groundstation.link.protocol import open_connection  # noqa: E402

ALIV = str(Path(sys.executable).with_name("aliv"))
RUN_PX4 = ROOT.parent / "shared" / "px4-sitl" / "run-px4-sitl"
GCS_LINK, API_LINK = "udpin:127.0.0.1:14550", "udpin:127.0.0.1:14540"


def start_peer(peer: str, workdir: Path) -> list[subprocess.Popen]:
    """The vehicle, as a user starts it; its processes, the last one started first stopped."""
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    if peer == "sim":
        return [subprocess.Popen([ALIV, "sim", "--connect", "udpout:127.0.0.1:14550", "--api",
                                  "udpout:127.0.0.1:14540", "--seed", "1", "--quiet"],
                                 **quiet)]
    if not RUN_PX4.is_file():
        raise SystemExit(f"px4_conformance: {RUN_PX4} is absent (PX4 SITL lives in "
                         "../shared/px4-sitl)")
    airframe = workdir / "4901_none_aliv3"
    subprocess.run([ALIV, "model", "px4-airframe", "-o", str(airframe)], check=True, **quiet)
    hil = subprocess.Popen([ALIV, "hil", "tcpin:127.0.0.1:4560", "--seed", "1"], **quiet)
    time.sleep(3.0)  # aliv hil listening (PX4 waits for it anyway)
    px4 = subprocess.Popen([str(RUN_PX4), str(workdir / "px4"), "--airframe", str(airframe),
                            "--model", "none_aliv3"], **quiet)
    return [hil, px4]


def stop_peer(processes: list[subprocess.Popen]) -> None:
    for process in reversed(processes):
        if process.poll() is None:
            process.send_signal(signal.SIGINT if process is processes[0] else signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


class Listener:
    """One link: the vehicle's autopilot component's messages, counted."""

    def __init__(self, connection: str) -> None:
        self.conn = open_connection(connection, 255, 190)
        self.counts: Counter[str] = Counter()
        self.unknown: Counter[int] = Counter()
        self.first_s: dict[str, float] = {}
        self.latest: dict[str, Any] = {}
        self.sysid: int | None = None

    def pump(self, seconds: float, until: Any = None) -> Any:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "BAD_DATA" or kind.startswith("UNKNOWN_"):
                self.unknown[getattr(msg, "get_msgId", lambda: -1)()] += 1
                continue
            if msg.get_srcComponent() != 1 or msg.get_srcSystem() in (0, 255):
                continue
            if self.sysid is None and kind == "HEARTBEAT":
                self.sysid = msg.get_srcSystem()
            self.counts[kind] += 1
            self.first_s.setdefault(kind, time.monotonic())
            self.latest[kind] = msg
            if until is not None and until(msg):
                return msg
        return None

    def rates(self, over_s: float) -> dict[str, float]:
        return {k: round(v / over_s, 2) for k, v in sorted(self.counts.items())}

    def command(self, command: int, *params: float) -> str:
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.sysid, 1, command, 0, *values)
        ack = self.pump(3.0, lambda m: m.get_type() == "COMMAND_ACK" and m.command == command)
        return "no answer" if ack is None else RESULTS.get(ack.result, str(ack.result))


class _FtpLink:
    """A pymavlink connection as :class:`FtpClient`'s link."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn

    def send(self, msg: Any) -> None:
        self.conn.mav.send(msg)

    def receive(self, timeout: float) -> list:
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        return [] if msg is None else [msg]


def probe(seconds: float) -> dict[str, Any]:
    gcs, api = Listener(GCS_LINK), Listener(API_LINK)
    for link in (gcs, api):
        if link.pump(60.0, lambda m: m.get_type() == "HEARTBEAT" and
                     m.get_srcComponent() == 1) is None:
            raise SystemExit("px4_conformance: no heartbeat within 60 s")
    # what the vehicle sends unasked, on both links at once
    began = time.monotonic()
    while time.monotonic() - began < seconds:
        gcs.pump(0.05)
        api.pump(0.05)
    rates = {"gcs": gcs.rates(seconds), "api": api.rates(seconds)}
    hb = gcs.latest["HEARTBEAT"]
    out: dict[str, Any] = {
        "rates_hz": rates,
        "unknown_ids": {"gcs": dict(gcs.unknown), "api": dict(api.unknown)},
        "heartbeat": {"type": hb.type, "autopilot": hb.autopilot, "base_mode": hb.base_mode,
                      "custom_mode": px4_mode_name(hb.custom_mode),
                      "system_status": hb.system_status,
                      "mavlink_version": hb.mavlink_version, "sysid": gcs.sysid},
        "events_protocol": "CURRENT_EVENT_SEQUENCE" in gcs.counts or "EVENT" in gcs.counts,
    }
    # asked for, on the API link (as MAVSDK asks)
    version_ack = api.command(mavlink.MAV_CMD_REQUEST_MESSAGE,
                              mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    version = api.pump(2.0, lambda m: m.get_type() == "AUTOPILOT_VERSION") or \
        api.latest.get("AUTOPILOT_VERSION")
    out["autopilot_version"] = {"ack": version_ack} | ({} if version is None else {
        "capabilities": hex(version.capabilities),
        "flight_sw_version": hex(version.flight_sw_version),
        "board_version": version.board_version, "vendor_id": version.vendor_id,
        "product_id": version.product_id, "uid": version.uid})
    api.conn.mav.param_request_list_send(api.sysid, 1)
    first = api.pump(10.0, lambda m: m.get_type() == "PARAM_VALUE")
    out["parameters"] = None if first is None else first.param_count
    api.pump(5.0)  # the rest of the list goes by
    out["commands"] = {
        "GET_MESSAGE_INTERVAL(ATTITUDE)": api.command(
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE),
        "SET_MESSAGE_INTERVAL(ATTITUDE, default)": api.command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0),
        "MAV_CMD_USER_1 (unknown)": api.command(mavlink.MAV_CMD_USER_1),
        "DO_SET_MODE(Hold)": api.command(mavlink.MAV_CMD_DO_SET_MODE,
                                         mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *PX4_HOLD),
        "REQUEST_MESSAGE(COMPONENT_METADATA)": api.command(
            mavlink.MAV_CMD_REQUEST_MESSAGE, 397),
    }
    ftp = FtpClient(_FtpLink(api.conn), api.conn.mav, api.sysid, 1)
    try:
        out["ftp_root"] = sorted(e.name for e in ftp.list_directory("/"))[:12]
    except FtpError as exc:
        out["ftp_root"] = f"refused: {exc}"
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="px4_conformance", description=__doc__.split("\n")[0])
    parser.add_argument("--peer", choices=("sim", "px4"), required=True)
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="px4-conformance-") as tmp:
        processes = start_peer(args.peer, Path(tmp))
        try:
            result = probe(args.seconds)
        finally:
            stop_peer(processes)
    json.dump({"peer": args.peer, **result}, sys.stdout, indent=2, default=str)
    print()
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
