"""``aliv monitor`` on real vehicles' traffic: the tlogs of ../shared/flights/tlog played onto
UDP at a multiple of their recorded pace, one frame per datagram as a radio bridge sends them.

flight.tlog is a real ArduCopter over a telemetry radio, recorded by its ground station: beside
the vehicle (system 1) it carries the ground station's own heartbeats (system 255,
MAV_TYPE_GCS) and the radio's RADIO_STATUS (system 51, component 68), as a PX4 link recorded
by QGroundControl does. The monitor must list the vehicle and only the vehicle, see its one
real reboot and no other in its stamps (which step back by a tenth of a second between
messages), and record every byte it was sent.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bench.hostile import kernel_drops
from flightdata.recording.reader import read_recording
from flightdata.recording.writer import RAW_TOPIC
from groundstation.link.protocol import free_udp_port
from replay.formats.tlog import split_records
from tests.helpers import OutputLines, flight_path, wait_for

pytestmark = [pytest.mark.realtime, pytest.mark.reallogs]
ALIV = str(Path(sys.executable).with_name("aliv"))
#: faster than recorded: 1,700 datagrams/s
PACE = 30.0
#: the first 400 s of flight.tlog's 23 minutes (28,000 of its 77,000 frames, 13 s at PACE):
#: the parameter download, the vehicle's real reboot (silent from 236 to 242 s) and two and
#: a half minutes of flight after it
PLAYED_S = 400.0
#: but no faster than a link could carry them: the log's stamps put a parameter download's
#: hundreds of frames at one instant, which no radio delivers (and a burst of them would
#: overflow the socket's buffer before any reader could take it)
MAX_DATAGRAMS_PER_S = 2500.0


def play(frames: list[bytes], stamps_us: list[int], port: int) -> None:
    """Send each frame in its own datagram at ``PACE`` times its recorded timing."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        t0, s0 = time.monotonic(), stamps_us[0]
        next_free = t0
        for stamp, data in zip(stamps_us, frames, strict=True):
            due = max(t0 + (stamp - s0) * 1e-6 / PACE, next_free)
            delay = due - time.monotonic()
            if delay < -0.05:  # a stalled player goes on from now, never in a burst
                t0 -= delay
                due -= delay
            elif delay > 0:
                time.sleep(delay)
            sock.sendto(data, ("127.0.0.1", port))
            next_free = due + 1.0 / MAX_DATAGRAMS_PER_S


def monitor(port: int, folder: Path) -> tuple[subprocess.Popen, OutputLines]:
    # the writer process records here (a real radio's traffic, every byte compared); the
    # other monitor tests record inline
    proc = subprocess.Popen([ALIV, "monitor", f"udpin:127.0.0.1:{port}", "--headless",
                             "--json", "--record", str(folder), "--record-writer", "process"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err = OutputLines(proc.stderr)
    err.wait_for(r"waiting for a vehicle on udpin", timeout_s=120)  # bound: ready
    return proc, err


def settled(err: OutputLines) -> None:
    """Wait until the monitor has taken all that was sent: its once-a-second link line
    (frames, bad bytes, unknown ids) reads the same twice after the playback ended."""
    seen = len(err.lines)

    def same_twice() -> bool:
        links = [line for line in err.lines[seen:] if line.startswith("link: ")]
        return len(links) >= 2 and links[-1] == links[-2]

    wait_for("the monitor's counts to settle", same_twice, 120.0, poll_s=0.2)


def stop(proc: subprocess.Popen) -> dict:
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0
    return json.loads(out)


def test_a_real_radio_link_shows_the_vehicle_only_no_false_reboot_and_records_every_byte(
        tmp_path):
    records = split_records(flight_path("tlog/flight.tlog").read_bytes())
    end = PLAYED_S * 1e6 + records.stamps_us[0]
    played = sum(1 for stamp in records.stamps_us if stamp <= end)
    frames, stamps = records.frames[:played], records.stamps_us[:played]
    port = free_udp_port()
    proc, err = monitor(port, tmp_path)
    try:
        play(frames, stamps, port)
        settled(err)
        # what the kernel dropped before the monitor read it (a full socket buffer on a
        # machine that stalled the monitor): then "every byte" cannot hold, and this says why
        dropped = kernel_drops(port)
    finally:
        summary = stop(proc)
    assert dropped == 0, (f"the kernel dropped {dropped} datagrams on 127.0.0.1:{port} "
                          "(net.core.rmem_max caps the link's receive buffer)")
    assert list(summary["vehicles"]) == ["1"], summary["vehicles"].keys()
    # one reboot, the real one: after 18 s of silence the ArduCopter's boot clock starts
    # again at 19 s (from 279 s), in every message; none of the 0.1 s steps back between
    # its messages' stamps counts
    assert summary["vehicles"]["1"]["reboots"] == 1
    others = summary["other_systems"]
    assert others["255"]["kind"] == "gcs" and others["51"]["kind"] == "radio"
    recorded = b"".join(payload for topic, _, payload in read_recording(
        next(tmp_path.glob("*.mcap"))) if topic == RAW_TOPIC)
    assert recorded == b"".join(frames)
