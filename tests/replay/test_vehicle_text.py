"""What the vehicle said, as aliv prints and keeps it (issue 26): PX4's ANSI colours taken out
(ULog logged messages, STATUSTEXT live and in logs, the monitor's lines), and ``aliv info
--messages`` at flight time (s from the log's start), the log's own time kept in the JSON.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from aliv.main import main
from flightdata.decoder import DecoderConfig, MavlinkDecoder
from flightdata.flight import Flight, plain_text
from flightdata.mavlink.dialect import mavlink
from replay.summary import format_text, summarize
from tests.helpers import flight_path

COLOURED = "[commander] \x1b[32mReady for takeoff!\x1b[0m"


def test_plain_text_takes_out_escape_sequences_only():
    assert plain_text(COLOURED) == "[commander] Ready for takeoff!"
    assert plain_text("\x1b[1;31;40mFAIL\x1b[K: x\x1b]0;title\x07\0\0") == "FAIL: x"
    assert plain_text("  [x] 5 [m/s] \t") == "[x] 5 [m/s]"  # brackets without ESC stay


def test_a_coloured_statustext_is_plain_for_the_pilot():
    decoder = MavlinkDecoder(DecoderConfig())
    mav = mavlink.MAVLink(None, 1, 1)
    frame = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO,
                                               COLOURED.encode()).pack(mav)
    decoder.ingest(bytes(frame), 1_000_000_000)
    [said] = decoder.vehicle_messages
    assert said.text == "[commander] Ready for takeoff!" and said.severity == "INFO"


@pytest.mark.reallogs
def test_a_px4_ulog_with_colours_lists_plain_messages_at_flight_time(capsys):
    path = flight_path("ulog/sample_px4_events.ulg")  # Unix time stamps, one coloured message
    assert main(["info", str(path), "--messages", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    logged = info["logged_messages"]
    assert not [m for m in logged if "\x1b" in m["text"]]
    ready = next(m for m in logged if m["text"] == "[commander] Ready for takeoff!")
    assert ready["t"] > 1.7e9  # the log's time base, kept
    assert ready["t_flight_s"] == pytest.approx(ready["t"] - info["start"], abs=1e-3)
    assert 0 < ready["t_flight_s"] < info["duration_s"]
    assert main(["info", str(path), "--messages"]) == 0
    text = capsys.readouterr().out
    assert f"{ready['t_flight_s']:9.3f}  INFO      [commander] Ready for takeoff!" in text
    assert f"{ready['t']:.3f}" not in text


def test_info_messages_of_a_unix_time_log_are_at_flight_time(tmp_path):
    t = 1_700_000_000.0 + np.arange(100.0)
    flight = Flight(format="tlog", path=tmp_path / "none.tlog", topics={"imu": {"t": t}},
                    messages=[(t[0] + 12.5, "WARNING", "low battery")], time_base="unix",
                    parameter_changes=[(t[0] + 30.0, "MPC_XY_VEL_MAX", 5.0)])
    info = summarize(flight, messages=True, changed_params=True)
    [m] = info["logged_messages"]
    assert (m["t"], m["t_flight_s"]) == (t[0] + 12.5, 12.5)
    [c] = info["changed_in_log"]
    assert (c["t"], c["t_flight_s"]) == (t[0] + 30.0, 30.0)
    text = format_text(info)
    assert "   12.500  WARNING   low battery" in text and "1700000012" not in text
    assert "   30.000  MPC_XY_VEL_MAX" in text
