"""The protocols PX4 serves beyond telemetry, client side, against stand-ins that do what PX4's
source does (``mavlink_log_handler.cpp``, ``mavlink_ftp.cpp``, ``mavlink_events.cpp``) with
losses on the way: the messages pymavlink lacks, the events' text and sequence, MAVLink FTP,
the log protocol. ``test_px4_sitl.py`` checks the same against PX4 SITL itself.
"""

from __future__ import annotations

import io
import lzma
import random
from pathlib import Path

import pytest

from flightdata.mavlink.dialect import mavlink
from flightdata.mavlink.extra_messages import CLASSES, DEFINITIONS
from flightdata.mavlink.px4_events import (
    EventDefinitions,
    EventDefinitionsError,
    EventSequence,
    sequence_after,
)
from groundstation.link.ftp_client import FileRead, FtpClient, FtpError
from groundstation.link.ftp_protocol import (
    CMD_BURST_READ_FILE,
    CMD_LIST_DIRECTORY,
    CMD_OPEN_FILE_RO,
    CMD_READ_FILE,
    CMD_TERMINATE_SESSION,
    ERR_EOF,
    ERR_FILE_NOT_FOUND,
    MAX_DATA,
    RSP_ACK,
    RSP_NAK,
    FtpPayload,
    pack,
    px4_crc32,
)
from groundstation.log_download import LogClient, LogEntry, _holes
from tests.px4_sitl import PX4_SITL

#: mavgen's CRC extras for these messages (pymavlink's generator on mavlink's common.xml)
MAVGEN_CRC_EXTRA = {8: 117, 290: 251, 291: 10, 380: 232, 410: 160, 411: 106, 412: 33, 413: 77}
#: an EVENT of PX4 SITL v1.14 as it came on the wire (MAVLink 2, trailing zeros cut):
#: check_modes_local_pos, "No valid local position estimate", sequence 65528 at 2.080 s
PX4_EVENT_FRAME = bytes.fromhex("fd12000000010" "19a0100b91bd3012008000"
                                "0f8ff0000333c007e001435b9")


def test_the_missing_messages_are_mavgens_and_decode_a_px4_frame():
    for msg_id, name, _ in DEFINITIONS:
        cls = mavlink.mavlink_map[msg_id]
        assert cls is CLASSES[name] and cls.crc_extra == MAVGEN_CRC_EXTRA[msg_id]
    parser = mavlink.MAVLink(None)
    msgs = parser.parse_buffer(PX4_EVENT_FRAME)
    assert [m.get_type() for m in msgs] == ["EVENT"]
    event = msgs[0]
    assert (event.id, event.event_time_boot_ms, event.sequence, event.log_levels) == (
        0x01D31BB9, 2080, 65528, 0x33)
    assert event.arguments[:5] == [0x3C, 0, 0x7E, 0, 0x14] and len(event.arguments) == 40
    # and back: what aliv sends (REQUEST_EVENT) packs as mavgen's would, CRC included
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = mavlink.MAVLink_request_event_message(1, 1, 65530, 65531).pack(sender)
    again = mavlink.MAVLink(None).parse_buffer(frame)[0]
    assert (again.first_sequence, again.last_sequence, again.target_system) == (65530, 65531, 1)


@pytest.fixture(scope="module")
def definitions() -> EventDefinitions:
    path = PX4_SITL / "etc" / "extras" / "all_events.json.xz"
    if not path.is_file():
        pytest.skip(f"{path} is absent (../shared/px4-sitl)")
    return EventDefinitions.from_file(path)


@pytest.mark.px4
def test_px4s_events_read_as_qgroundcontrol_shows_them(definitions):
    event = mavlink.MAVLink(None).parse_buffer(PX4_EVENT_FRAME)[0]
    read = definitions.event(event, 1, 1)
    assert (read.name, read.group, read.severity) == ("check_modes_local_pos", "arming_check",
                                                      "ERROR")
    assert read.text == "No valid local position estimate" and read.for_people
    assert read.time_boot_s == pytest.approx(2.08)
    # an argument in the text: "Gyro {3} uncalibrated" (check_gyro_not_calibrated)
    gyro = mavlink.MAVLink_event_message(0, 0, 0x01143D71, 5000, 7, 0x33,
                                         [0x3C, 0, 0x7E, 0, 0x14, 2] + [0] * 34)
    assert definitions.event(gyro, 1, 1).text == "Gyro 2 uncalibrated"
    unknown = mavlink.MAVLink_event_message(0, 0, 0x01ABCDEF, 1, 8, 0x66, [0] * 40)
    assert definitions.event(unknown, 1, 1).text.startswith("[unknown event 0x01abcdef")


def test_event_definitions_that_are_not_refused_in_one_line(tmp_path):
    bad = tmp_path / "all_events.json.xz"
    bad.write_bytes(lzma.compress(b"[1, 2]"))
    with pytest.raises(EventDefinitionsError, match="all_events.json.xz: not an event"):
        EventDefinitions.from_file(bad)
    with pytest.raises(EventDefinitionsError, match="cannot read"):
        EventDefinitions.from_file(tmp_path / "missing.json")


def test_the_events_sequence_as_libevents_keeps_it():
    assert sequence_after(0, 65535) and not sequence_after(65535, 0)
    seq = EventSequence()
    assert seq.take(65533) and seq.take(65534)
    assert not seq.take(65534)  # sent again: shown once
    assert seq.take(1) and seq.missing == [65535, 0]  # a gap across the wrap: asked for
    assert seq.take(0) and seq.missing == [65535]  # one of them came
    seq.current(4, reset=False)
    assert seq.missing == [65535, 2, 3, 4] and seq.latest == 4
    seq.unavailable(65535, oldest_available=3)  # PX4's buffer no longer holds 65535 or 2
    assert seq.missing == [3, 4] and seq.lost == 2
    seq.current(100, reset=True)  # a reboot: nothing is missing any more
    assert seq.missing == [] and seq.latest == 100


# --- MAVLink FTP ---------------------------------------------------------------------------
class FakePx4Ftp:
    """PX4's FTP server, as mavlink_ftp.cpp serves (and as measured on SITL): one session,
    bursts of 168 packets of 239 bytes, NAK end-of-file, and the last small reply repeated
    to a reused sequence number; ``loss`` drops that share of the replies."""

    def __init__(self, files: dict[str, bytes], loss: float = 0.0, seed: int = 1) -> None:
        self.files = files
        self.loss = loss
        self.rng = random.Random(seed)
        self.outbox: list[bytes] = []
        self.session: str | None = None
        self.requests = 0

    def handle(self, raw: bytes) -> None:
        req = FtpPayload.unpack(raw)
        assert req is not None
        self.requests += 1
        seq = req.seq + 1
        path = req.data.split(b"\0", 1)[0].decode()

        def reply(opcode: int, data: bytes = b"", offset: int = 0, burst: bool = False,
                  s: int | None = None) -> None:
            payload = bytes(pack(seq if s is None else s, opcode, data, offset=offset,
                                 req_opcode=req.opcode, burst_complete=burst))
            if self.rng.random() >= self.loss:
                self.outbox.append(payload)

        if req.opcode == CMD_OPEN_FILE_RO:
            if path not in self.files:
                reply(RSP_NAK, bytes([ERR_FILE_NOT_FOUND]))
            else:
                self.session = path
                reply(RSP_ACK, len(self.files[path]).to_bytes(4, "little"))
        elif req.opcode in (CMD_READ_FILE, CMD_BURST_READ_FILE):
            data = self.files[self.session]
            count = 1 if req.opcode == CMD_READ_FILE else 168
            for k in range(count):
                at = req.offset + k * MAX_DATA
                if at >= len(data):
                    reply(RSP_NAK, bytes([ERR_EOF]), at, s=seq + k)
                    break
                reply(RSP_ACK, data[at:at + MAX_DATA], at, burst=k == count - 1, s=seq + k)
        elif req.opcode == CMD_TERMINATE_SESSION:
            self.session = None
            reply(RSP_ACK)
        elif req.opcode == CMD_LIST_DIRECTORY:
            names = sorted(p.rsplit("/", 1)[1] for p in self.files if p.startswith(path + "/"))
            listing = [f"F{n}\t{len(self.files[path + '/' + n])}".encode() + b"\0"
                       for n in names][req.offset:]
            if not listing:
                reply(RSP_NAK, bytes([ERR_EOF]))
            else:
                reply(RSP_ACK, b"".join(listing))


class FtpLink:
    """A link to the fake server: what the client sends is answered at once."""

    def __init__(self, server: FakePx4Ftp) -> None:
        self.server = server
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def send(self, msg) -> None:
        self.server.handle(bytes(msg.payload))

    def receive(self, timeout: float) -> list:
        out, self.server.outbox = self.server.outbox, []
        msgs = []
        for raw in out:
            m = mavlink.MAVLink_file_transfer_protocol_message(0, 255, 190, list(raw))
            m._header = mavlink.MAVLink_header(110, srcSystem=1, srcComponent=1)
            msgs.append(m)
        return msgs


class StepClock:
    """A clock that moves a tenth of a second each time it is read: waits pass at once."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 0.1
        return self.t


@pytest.mark.parametrize("loss", [0.0, 0.05])
def test_ftp_reads_a_file_whole_through_bursts_and_losses(loss):
    data = random.Random(7).randbytes(100_000)
    server = FakePx4Ftp({"/log/2026-12-24/20_59_06.ulg": data}, loss=loss)
    client = FtpClient(FtpLink(server), FtpLink(server).mav, 1, 1, clock=StepClock())
    got = client.read("/log/2026-12-24/20_59_06.ulg")
    assert got == data
    # and a read that goes on from where an earlier one stopped
    rest = io.BytesIO()
    assert client.read_into("/log/2026-12-24/20_59_06.ulg", rest, start=60_000) == 40_000
    assert rest.getvalue() == data[60_000:]
    listing = client.list_directory("/log/2026-12-24")
    assert [(e.name, e.size, e.is_dir) for e in listing] == [("20_59_06.ulg", 100_000, False)]


def test_an_ftp_read_cut_off_leaves_a_prefix_to_go_on_from():
    data = random.Random(8).randbytes(50_000)
    server = FakePx4Ftp({"/log/a.ulg": data})
    client = FtpClient(FtpLink(server), FtpLink(server).mav, 1, 1, clock=StepClock())
    handle = server.handle

    def vanishes_after_the_first_burst(raw: bytes) -> None:
        if server.requests < 2:
            handle(raw)
        else:
            server.requests += 1  # the link is cut: nothing answers
    server.handle = vanishes_after_the_first_burst
    sink = io.BytesIO()
    with pytest.raises(FtpError, match="no answer"):
        client.read_into("/log/a.ulg", sink)
    assert sink.getvalue() == data[:168 * MAX_DATA]
    server.handle = handle
    rest = io.BytesIO()
    client.read_into("/log/a.ulg", rest, start=len(sink.getvalue()))
    assert sink.getvalue() + rest.getvalue() == data


def test_ftp_says_what_the_vehicle_refused():
    server = FakePx4Ftp({})
    reader = FileRead("/etc/extras/all_events.json.xz")
    for request in reader.start(0.0):
        server.handle(bytes(request))
    for raw in server.outbox:
        reader.take(raw, 0.1)
    assert reader.done and "file not found" in str(reader.error)


def test_px4s_crc32_is_crc32part():
    assert px4_crc32(b"") == 0
    assert px4_crc32(b"123456789") == 0x2DFD2D88  # init 0, no final XOR (not zlib's)
    assert px4_crc32(b"6789", px4_crc32(b"12345")) == px4_crc32(b"123456789")


# --- the log protocol ----------------------------------------------------------------------
class FakePx4Logs:
    """PX4's log handler: LOG_ENTRY per log, LOG_DATA of 90 bytes for a request, count 0
    past the end; ``loss`` drops that share of the LOG_DATA."""

    def __init__(self, logs: list[bytes], loss: float = 0.0, seed: int = 2) -> None:
        self.logs = logs
        self.loss = loss
        self.rng = random.Random(seed)
        self.outbox: list = []
        self.requests = 0

    def send(self, msg) -> None:
        kind = msg.get_type()
        if kind == "LOG_REQUEST_LIST":
            for i, log in enumerate(self.logs):
                self.outbox.append(mavlink.MAVLink_log_entry_message(
                    i, len(self.logs), len(self.logs) - 1, 1_798_000_000 + i, len(log)))
        elif kind == "LOG_REQUEST_DATA":
            self.requests += 1
            log = self.logs[msg.id]
            if msg.ofs >= len(log):
                self.outbox.append(mavlink.MAVLink_log_data_message(msg.id, msg.ofs, 0,
                                                                    [0] * 90))
                return
            for at in range(msg.ofs, min(msg.ofs + msg.count, len(log)), 90):
                chunk = log[at:min(at + 90, msg.ofs + msg.count, len(log))]
                if self.rng.random() >= self.loss:
                    self.outbox.append(mavlink.MAVLink_log_data_message(
                        msg.id, at, len(chunk), list(chunk) + [0] * (90 - len(chunk))))

    def receive(self, timeout: float) -> list:
        out, self.outbox = self.outbox, []
        for m in out:
            m._header = mavlink.MAVLink_header(m.id, srcSystem=1, srcComponent=1)
        return out


@pytest.mark.parametrize("loss", [0.0, 0.1])
def test_a_log_comes_whole_through_losses_and_goes_on_after_a_cut(loss):
    logs = [random.Random(3).randbytes(30_000), random.Random(4).randbytes(123_457)]
    link = FakePx4Logs(logs, loss=loss)
    client = LogClient(link, 1, 1, clock=StepClock())
    entries = client.list()
    assert [(e.id, e.size) for e in entries] == [(0, 30_000), (1, 123_457)]
    sink = io.BytesIO()
    assert client.download(entries[1], sink) == 123_457
    assert sink.getvalue() == logs[1]
    resumed = io.BytesIO(logs[1][:50_000])
    resumed.seek(50_000)
    client.download(entries[1], resumed, start=50_000)
    assert resumed.getvalue() == logs[1]


def test_a_rate_limited_download_asks_for_small_windows():
    link = FakePx4Logs([bytes(9000)])
    clock = StepClock()
    client = LogClient(link, 1, 1, clock=clock)
    sink = io.BytesIO()
    client.download(LogEntry(0, 0, 9000), sink, rate_limit=2000.0)
    assert sink.getvalue() == bytes(9000)
    assert link.requests >= 9  # 990-byte windows (half a second of 2 kB/s)
    assert clock.t >= 9000 / 2000.0  # never ahead of the rate


def test_holes_are_the_missing_90_byte_bins():
    got = {0: b"a" * 90, 180: b"c" * 90, 360: b"e" * 40}
    assert _holes(got, 0, 400) == [(90, 180), (270, 360)]
    assert _holes({}, 100, 200) == [(100, 200)]


def test_an_unreadable_events_file_is_named(tmp_path: Path):
    path = tmp_path / "events.json"
    path.write_text("{not json")
    with pytest.raises(EventDefinitionsError, match="events.json: not an event definitions"):
        EventDefinitions.from_file(path)
