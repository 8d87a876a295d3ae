"""The compiled frame splitter against pymavlink, its reference: the same messages, byte for
byte, from the same bytes.

:class:`flightdata.mavlink.framing.FrameReader` must give, for every chunk, what
``MAVLink.parse_buffer`` (robust parsing) gives: every frame pymavlink accepts accepted
identically (class, id, header, every field, ``_msgbuf``, CRC, signature verdict and link id)
and every item it rejects rejected the same way (``BAD_DATA`` with the same bytes and reason,
``UNKNOWN_<id>``). Checked on every shared tlog (each record a datagram, and the frames as one
stream in 4 KiB reads), on a recording aliv made of its simulated vehicle, on 50,000 fuzzed
datagrams and on a signed link with pymavlink's own signing rules and counters.
"""

from __future__ import annotations

import random
import threading
from pathlib import Path
from typing import Any

import pytest

from flightdata.mavlink.dialect import dialect_module, drop_partial_frame, mavlink
from flightdata.mavlink.framing import FrameReader
from flightdata.recording.reader import read_recording
from flightdata.recording.writer import RAW_TOPIC, Recorder
from groundstation.autopilot.endpoint import SimSettings, build_simulation
from groundstation.link.connection import RATE_PROFILES, LinkConfig
from groundstation.link.protocol import free_udp_port, require_signing
from groundstation.station import GroundStation, StationConfig
from replay.formats.tlog import split_records, tlog_dialect
from tests.helpers import flight_files, wait_for


def _snapshot(msg: Any) -> dict[str, Any]:
    """Everything a message object holds, its header's fields included."""
    fields = dict(vars(msg))
    fields["_header"] = dict(vars(fields["_header"]))
    fields["_class"] = type(msg).__name__
    for key in ("_msgbuf", "_payload", "data"):  # pymavlink's are bytearrays, ours bytes
        if isinstance(fields.get(key), bytearray | bytes):
            fields[key] = bytes(fields[key])
    return fields


def _reference(dialect: str = "common") -> mavlink.MAVLink:
    parser = dialect_module(dialect).MAVLink(None)
    parser.robust_parsing = True
    return parser


def assert_same_messages(chunks: list[bytes], datagrams: bool = True,
                         dialect: str = "common",
                         reference: mavlink.MAVLink | None = None,
                         parser: mavlink.MAVLink | None = None) -> int:
    """Feed ``chunks`` to pymavlink and to a FrameReader; every message must be the same.
    Returns how many messages there were."""
    reference = reference or _reference(dialect)
    reader = FrameReader(parser or _reference(dialect), datagrams)
    count = 0
    for i, chunk in enumerate(chunks):
        theirs = reference.parse_buffer(chunk) or []
        if datagrams and reference.buf_len():
            drop_partial_frame(reference)
        ours = reader.split(chunk)
        assert [m._type for m in ours] == [m._type for m in theirs], f"chunk {i}"
        for mine, reference_msg in zip(ours, theirs, strict=True):
            assert _snapshot(mine) == _snapshot(reference_msg), f"chunk {i}"
        count += len(theirs)
    return count


# --- real bytes -----------------------------------------------------------------------------
@pytest.mark.parametrize("path", flight_files("tlog/*.tlog"))
def test_every_shared_tlog_splits_as_pymavlink_parses_it(path: Path) -> None:
    records = split_records(Path(path).read_bytes())
    dialect = tlog_dialect(records)
    frames = records.frames
    # each record as a datagram: every frame, its CRC verdict (flight.tlog has bad ones)
    n = assert_same_messages(frames, dialect=dialect)
    assert n >= len(frames)
    # the frames as one stream read 4 KiB at a time: frames cut between reads join up
    stream = b"".join(frames)
    reads = [stream[i:i + 4096] for i in range(0, len(stream), 4096)]
    assert assert_same_messages(reads, datagrams=False, dialect=dialect) == n


def test_a_recording_of_the_simulated_vehicle_splits_as_pymavlink_parses_it(tmp_path):
    """aliv's own recording: the raw chunks the station kept of its simulated vehicle (the
    USB profile's telemetry, parameters, events), each a datagram as it came."""
    port = free_udp_port()
    endpoint = build_simulation(SimSettings(connect=f"udpout:127.0.0.1:{port}",
                                            scenario="demo"))
    station = GroundStation(StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{port}",
                                                          rates_hz=RATE_PROFILES["usb"]),
                                          ground_estimate=None),
                            recorder=Recorder(tmp_path))
    stop = threading.Event()
    thread = threading.Thread(target=endpoint.run, kwargs={"speed": 1.0, "stop": stop})
    thread.start()
    try:
        wait_for("two seconds of the vehicle's IMU",
                 lambda: (b := station.buffer(1, "imu")) is not None and b.total >= 500,
                 120.0, step=lambda: station.poll(0.05))
    finally:
        station.close()
        stop.set()
        thread.join()
        endpoint.close()
    chunks = [payload for path in station.recording for topic, _, payload in
              read_recording(path) if topic == RAW_TOPIC]
    assert len(chunks) > 100
    assert assert_same_messages(chunks) >= 1000


# --- fuzzed bytes ---------------------------------------------------------------------------
def _frames(rng: random.Random) -> list[bytes]:
    """Frames of every shape: MAVLink 1 and 2, trailing zeros cut, arrays, strings, PX4's
    extra messages, an id the dialect lacks, a signed frame."""
    mav = mavlink.MAVLink(None, 1, 1)
    v1 = mavlink.MAVLink(None, 1, 1)
    signer = mavlink.MAVLink(None, 1, 1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signer.signing.timestamp = 1
    msgs = [
        mavlink.MAVLink_highres_imu_message(10**6, 0.1, -0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0,
                                            0.4, 1013.25, 0, 0, 25, 0x1FFF, 0),
        mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0),
        mavlink.MAVLink_servo_output_raw_message(10**6, 0, *range(1100, 1116)),
        mavlink.MAVLink_statustext_message(4, b"Preflight Fail: baro", 0, 0),
        mavlink.MAVLink_param_value_message(b"MC_ROLL_P", 6.5, 9, 500, 12),
        mavlink.MAVLink_heartbeat_message(2, 12, 81, 0, 4, 3),
        mavlink.MAVLink_actuator_output_status_message(10**6, 0xFF, [0.5] * 32),
        mavlink.MAVLink_attitude_quaternion_message(1000, 1, 0, 0, 0, 0, 0, 0, [0] * 4),
        mavlink.MAVLink_sys_status_message(0, 0, 0, 200, 12600, 500, 80, 0, 0, 0, 0, 0, 0),
    ]
    event = mavlink.mavlink_map.get(410)  # EVENT, one of PX4's extra messages
    if event is not None:
        msgs.append(event(1, 2, 3, 4, 5, 6, bytes(40)))
    out = [bytes(m.pack(mav)) for m in msgs]
    out += [bytes(m.pack(v1, force_mavlink1=True)) for m in msgs[:3]]
    out += [bytes(m.pack(signer)) for m in msgs[:3]]
    unknown = bytearray(out[1])
    unknown[7:10] = (0x39, 0x30, 0x00)  # id 12345: no such message
    out.append(bytes(unknown))
    return out


def _mutate(frames: list[bytes], rng: random.Random) -> bytes:
    """One datagram: a few frames, possibly broken as a radio or an attacker breaks them."""
    data = bytearray(b"".join(rng.choice(frames) for _ in range(rng.randint(1, 4))))
    for _ in range(rng.choice((0, 0, 1, 1, 2, 3, 6))):
        op = rng.random()
        i = rng.randrange(len(data) + 1)
        if op < 0.3 and data:  # a flipped bit (a CRC error, or a broken length or marker)
            j = rng.randrange(len(data))
            data[j] ^= 1 << rng.randrange(8)
        elif op < 0.45:  # a stray marker
            data.insert(i, rng.choice((0xFD, 0xFE)))
        elif op < 0.6:  # garbage
            data[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 12)))
        elif op < 0.75:  # cut short (the datagram ends inside a frame)
            del data[rng.randrange(len(data) + 1):]
        elif op < 0.85 and len(data) > 2:  # a MAVLink 2 flag byte changed
            j = rng.randrange(len(data) - 2)
            if data[j] == 0xFD:
                data[j + 2] = rng.choice((0x01, 0x02, 0x80, 0xFF))
        elif data:  # bytes missing from the middle
            del data[i:i + rng.randint(1, 8)]
    return bytes(data)


def test_fifty_thousand_fuzzed_datagrams_split_as_pymavlink_parses_them() -> None:
    rng = random.Random(27)
    frames = _frames(rng)
    datagrams = [_mutate(frames, rng) for _ in range(50_000)]
    n = assert_same_messages(datagrams)
    assert n > 50_000
    # every kind of item was met: decoded, CRC errors, bad prefixes, bad flags, unknown ids
    reasons = set()
    reference = _reference()
    for datagram in datagrams[:5000]:
        for msg in reference.parse_buffer(datagram) or []:
            reasons.add(msg._type if msg._type != "BAD_DATA" else msg.reason.split()[0:2][-1])
        drop_partial_frame(reference)
    assert {"HIGHRES_IMU", "UNKNOWN_12345", "prefix", "MAVLink", "incompat_flags"} <= reasons
    # the same bytes as a stream, read in odd sizes
    stream = b"".join(datagrams[:5000])
    reads, i = [], 0
    while i < len(stream):
        step = rng.randint(1, 700)
        reads.append(stream[i:i + step])
        i += step
    assert assert_same_messages(reads, datagrams=False) > 5000


def test_a_signed_link_is_checked_with_pymavlink_s_rules_and_counters() -> None:
    """With a key set (``require_signing``): good signatures accepted with their link id,
    unsigned frames only for the allowed ids, forged and replayed ones refused; every
    counter of pymavlink's signing state moves the same."""
    key = bytes(range(32))
    signer = mavlink.MAVLink(None, 1, 1)
    signer.signing.secret_key = key
    signer.signing.sign_outgoing = True
    signer.signing.link_id = 3
    signer.signing.timestamp = 10**9
    plain = mavlink.MAVLink(None, 1, 1)
    forger = mavlink.MAVLink(None, 1, 1)
    forger.signing.secret_key = bytes(32)
    forger.signing.sign_outgoing = True
    forger.signing.timestamp = 10**9
    attitude = mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0, 0, 0)
    heartbeat = mavlink.MAVLink_heartbeat_message(2, 12, 81, 0, 4, 3)
    good = [bytes(attitude.pack(signer)) for _ in range(5)]
    chunks = [good[0], bytes(heartbeat.pack(plain)), bytes(attitude.pack(plain)), good[1],
              bytes(attitude.pack(forger)), good[1], good[2] + good[3], good[4]]

    class Conn:  # what require_signing sets up: a connection's parser
        def __init__(self) -> None:
            self.mav = _reference()

        def setup_signing(self, secret_key, sign_outgoing, allow_unsigned_callback):
            self.mav.signing.secret_key = secret_key
            self.mav.signing.sign_outgoing = sign_outgoing
            self.mav.signing.allow_unsigned_callback = allow_unsigned_callback

    theirs, ours = Conn(), Conn()
    for conn in (theirs, ours):
        require_signing(conn, key, unsigned_allowed=(mavlink.MAVLINK_MSG_ID_HEARTBEAT,))
    assert_same_messages(chunks, reference=theirs.mav, parser=ours.mav)
    counters = ("sig_count", "goodsig_count", "badsig_count", "unsigned_count", "reject_count",
                "timestamp", "stream_timestamps")
    assert {c: getattr(ours.mav.signing, c) for c in counters} == \
        {c: getattr(theirs.mav.signing, c) for c in counters}
    assert theirs.mav.signing.goodsig_count == 5 and theirs.mav.signing.reject_count >= 2


def test_a_read_of_many_frames_outgrows_the_table_and_splits_the_same() -> None:
    """A serial port's or a file's big read holds thousands of frames: more rows than the
    reader's first table (ROWS), which grows; the messages are those of pymavlink."""
    from flightdata.mavlink.framing import ROWS

    rng = random.Random(5)
    frames = _frames(rng)
    read = b"".join(_mutate(frames, rng) for _ in range(3 * ROWS))
    assert assert_same_messages([read[:len(read) // 2], read[len(read) // 2:]],
                                datagrams=False) > 2 * ROWS
