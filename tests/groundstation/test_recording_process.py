"""The recorder's chunk writer and its writer process (issue 14, "Load held").

The chunk writer must write what the mcap library's Writer writes (byte for byte), and the
writer process must record what the in-process Recorder records, with its failures reported
the same way: once, as a RecordingError, while the station goes on decoding.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from mcap.writer import CompressionType, Writer

from flightdata.mavlink.dialect import mavlink
from flightdata.recording.foxglove import LOCATION_TOPIC, LOG_TOPIC, VEHICLE_MODEL_TOPIC
from flightdata.recording.mcap_chunks import ChunkWriter
from flightdata.recording.process import RecorderProcess
from flightdata.recording.reader import read_recording, scan_recording
from flightdata.recording.writer import Recorder, RecorderConfig, RecordingError
from groundstation.station import GroundStation, StationConfig
from tests.helpers import ROOT, wait_for

T0_NS = 1_800_000_000_000_000_000


class _Bytes:
    """A sink for both writers (the library's asks for tell() and flush())."""

    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, data: bytes) -> int:
        self.data += data
        return len(data)

    def tell(self) -> int:
        return len(self.data)

    def flush(self) -> None:
        pass


def _same_calls(writer) -> None:
    writer.start(profile="", library="test")
    writer.add_metadata("aliv", {"file_index": "0"})
    schema = writer.register_schema("s", "jsonschema", b"{}")
    json_channel = writer.register_channel("/a", "json", schema)
    raw_channel = writer.register_channel("/raw", "mavlink", 0, {"link": "udp"})
    for i in range(3000):  # out-of-order times, several chunks, an early flush
        t = T0_NS + (i * 7919) % 1000
        writer.add_message(raw_channel if i % 3 == 0 else json_channel, t, b"x" * (i % 40), t, i)
        if i == 1500:
            writer.flush()
    writer.finish()


@pytest.mark.parametrize(("ours", "theirs"), [("zstd", CompressionType.ZSTD),
                                              ("lz4", CompressionType.LZ4),
                                              ("", CompressionType.NONE)])
def test_the_chunk_writer_writes_what_the_mcap_library_writes(ours, theirs) -> None:
    mine, library = _Bytes(), _Bytes()
    # (at the library's zstd level: the recorder's own, 1, is faster)
    _same_calls(ChunkWriter(mine, chunk_bytes=4096, compression=ours, zstd_level=3))
    _same_calls(Writer(library, chunk_size=4096, compression=theirs))
    assert len(mine.data) > 20_000
    assert mine.data == library.data


def _frames() -> list[bytes]:
    """Two seconds of a vehicle: every kind of record the station writes (raw, decoded,
    events, /tf and /pose, Foxglove's location and log channels)."""
    mav = mavlink.MAVLink(None, 1, 1)
    out = []
    for k in range(100):
        ms = 1000 + 20 * k
        msgs = [mavlink.MAVLink_attitude_message(ms, 0.1, 0.2, 0.01 * k, 0, 0, 0),
                mavlink.MAVLink_local_position_ned_message(ms, 1.0, 2.0, -3.0, 0, 0, 0),
                mavlink.MAVLink_highres_imu_message(ms * 1000, 0, 0, -9.8, 0, 0, 0, 0.2, 0,
                                                    0.4, 1013.0, 0, 0, 25, 0x1FFF, 0)]
        if k % 25 == 0:
            msgs += [mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3),
                     mavlink.MAVLink_global_position_int_message(ms, 473977420, 85455940,
                                                                 500000, 1000, 0, 0, 0, 0),
                     mavlink.MAVLink_statustext_message(4, f"note {k}".encode())]
        out.append(b"".join(bytes(m.pack(mav)) for m in msgs))
    return out


def _record(recorder, record_messages: bool | None = None) -> list:
    station = GroundStation(StationConfig(ground_estimate=None,
                                          record_messages=record_messages), recorder=recorder)
    for i, frame in enumerate(_frames()):
        station.ingest(frame, T0_NS + i * 20_000_000)
    station.close()
    assert station.recorder_error is None
    return [item for path in recorder.paths for item in read_recording(path)]


def test_the_writer_process_records_what_the_recorder_records(tmp_path: Path) -> None:
    """The child decodes the raw chunks itself (derive_messages): the same records as an
    inline recorder asked for the decoded messages (``record_messages=True``); only their
    order within one chunk's time differs (each chunk's messages follow its raw bytes)."""
    in_process = _record(Recorder(tmp_path / "in"), record_messages=True)
    writer = RecorderProcess(tmp_path / "child")
    child = _record(writer)
    topics = {topic for topic, _, _ in in_process}
    assert {"/mavlink/raw", "/mavlink/ATTITUDE", "/mavlink/STATUSTEXT", "/events", "/tf",
            "/pose", LOCATION_TOPIC, LOG_TOPIC, VEHICLE_MODEL_TOPIC} <= topics

    def in_order(records: list) -> list:
        return sorted(records, key=lambda r: (r[1], r[0], repr(r[2])))

    assert in_order(child) == in_order(in_process)
    assert writer.closed and scan_recording(writer.paths[0]).complete


def test_an_inline_recorder_keeps_the_raw_bytes_and_not_their_json(tmp_path: Path) -> None:
    """By default the receive path records each chunk once: the decoded JSON channels are
    the writer process's (or aliv convert's), and the raw channel decodes to the same."""
    records = _record(Recorder(tmp_path / "in"))
    topics = {topic for topic, _, _ in records}
    assert "/mavlink/raw" in topics and {"/tf", "/pose", LOG_TOPIC} <= topics
    assert not {t for t in topics if t.startswith("/mavlink/") and t != "/mavlink/raw"}


def test_a_writer_that_fails_reports_one_recording_error(tmp_path: Path) -> None:
    folder = tmp_path / "rec"
    writer = RecorderProcess(folder, RecorderConfig(rotate_bytes=4096, chunk_bytes=1024))
    shutil.rmtree(folder)  # the next file (rotation) cannot be created
    with pytest.raises(RecordingError, match="creating a file failed"):
        for i in range(2000):
            writer.raw(T0_NS + i, b"\xfd" * 200)
        writer.flush()
    assert writer.error is not None
    writer.raw(T0_NS, b"after")  # dropped silently, as the Recorder does
    assert writer.dropped >= 1
    writer.close()


def test_a_dead_writer_stops_the_recording_not_the_station(tmp_path: Path) -> None:
    writer = RecorderProcess(tmp_path)
    station = GroundStation(StationConfig(ground_estimate=None), recorder=writer)
    frames = _frames()
    station.ingest(frames[0], T0_NS)
    os.kill(writer.writer_pid, signal.SIGKILL)
    wait_for("the station to notice the writer's death",
             lambda: station.recorder_error is not None,
             step=lambda: station.periodic(T0_NS * 1e-9))
    assert "writer process" in station.recorder_error
    decoded = sum(station.ingest(f, T0_NS + i * 20_000_000) for i, f in enumerate(frames[1:]))
    assert decoded == sum(len(mavlink.MAVLink(None).parse_buffer(f)) for f in frames[1:])
    assert any(e.kind == "recording_failed" for e in station.events)
    station.close()


_KILLED_STATION = textwrap.dedent("""
    import sys
    from flightdata.recording.process import RecorderProcess
    if __name__ == "__main__":
        writer = RecorderProcess(sys.argv[1])
        for i in range(500):
            writer.raw(1_800_000_000_000_000_000 + i, b"frame %d" % i)
        writer.flush()
        print("flushed", flush=True)
        if sys.argv[2] == "kill":
            sys.stdin.read()  # until killed
        # "exit": the interpreter ends with the recorder still open
""")


@pytest.mark.realtime
@pytest.mark.parametrize("end", ["kill", "exit"])
def test_a_killed_or_exiting_station_leaves_a_finished_file(tmp_path: Path, end: str) -> None:
    script = tmp_path / "station.py"
    script.write_text(_KILLED_STATION)
    folder = tmp_path / "rec"
    proc = subprocess.Popen([sys.executable, str(script), str(folder), end], cwd=ROOT,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert proc.stdout.readline().strip() == "flushed"
        if end == "kill":
            proc.kill()  # SIGKILL: the station's process cannot finish anything
        assert proc.wait(timeout=60) == (-signal.SIGKILL if end == "kill" else 0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    files = sorted(folder.glob("*.mcap"))
    assert len(files) == 1
    info = wait_for("the writer to finish the file",
                    lambda: (i := scan_recording(files[0])).complete and i)
    assert info.topics["/mavlink/raw"] == 500
