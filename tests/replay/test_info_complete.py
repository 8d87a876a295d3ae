"""``aliv info`` as complete as pyulog's ``ulog_info``: every topic and multi-instance, the
logged messages and PX4 events with their levels (warnings and errors as problems), the
parameters against the log's defaults; every MAVLink message type of a tlog, every MCAP
channel with its schema."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from aliv.main import main
from flightdata.flight import Flight
from replay.formats.inventory import inventory
from replay.formats.ulog_scan import walks_to_end
from replay.summary import format_text, summarize
from tests.helpers import flight_files, flight_path

#: The keys of ``aliv info --json`` before it listed everything: scripts read them.
OLD_KEYS = {"file", "format", "time_base", "duration_s", "start", "end", "data_start",
            "data_end", "topics", "vehicle", "parameters", "parameter_changes", "messages",
            "warnings"}


def _pyulog(path: Path):
    from pyulog import ULog

    with contextlib.redirect_stdout(io.StringIO()):
        return ULog(str(path), disable_str_exceptions=True)


@pytest.mark.parametrize("path", flight_files("ulog/*.ulg"))
def test_every_topic_ulog_info_lists_is_listed(path: Path):
    """What ulog_info prints (show_info: every entry of ``data_list``, by name and multi id,
    with its number of data points) is in the inventory; the same counts for a clean file
    (a damaged one is read with its damage cut out, which recovers a few records)."""
    ulog = _pyulog(path)
    theirs = {(d.name, d.multi_id): len(d.data["timestamp"]) for d in ulog.data_list}
    ours = {(e.name, e.instance): e.samples for e in inventory(path, "ulog").entries}
    assert set(theirs) <= set(ours), set(theirs) - set(ours)
    if walks_to_end(path.read_bytes()):
        assert ours == theirs
    else:
        assert all(ours[key] >= n for key, n in theirs.items())


@pytest.mark.reallogs
def test_sample_ulog_info_json_is_complete_and_keeps_its_keys(capsys):
    path = flight_path("ulog/sample.ulg")
    assert main(["info", "--json", "--messages", "--changed-params", str(path)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert set(info) >= OLD_KEYS
    # the schema's: estimator_sources, estimator_checks and rates_setpoint too
    assert len(info["topics"]) == 11 and info["messages"] == 4
    assert len(info["log_topics"]) == 15 and info["log_topics_kind"] == "ULog topic"
    by_name = {e["name"]: e for e in info["log_topics"]}
    assert by_name["sensor_combined"]["samples"] == 17070
    assert by_name["sensor_combined"]["rate_hz"] == pytest.approx(248, abs=1)
    assert info["message_levels"] == {"ERROR": 4}
    barometer = [p for p in info["problems"] if "ERROR" in p]
    assert len(barometer) == 1 and barometer[0].startswith("4 ERROR messages logged")
    assert "no barometer found" in barometer[0]
    assert [m["level"] for m in info["logged_messages"]] == ["ERROR"] * 4
    assert info["default_parameters"] is None and "no default parameters" in info["defaults_note"]
    assert len(info["changed_in_log"]) == info["parameter_changes"] == 6


@pytest.mark.reallogs
def test_px4_events_and_parameters_against_the_logs_defaults(capsys):
    path = flight_path("ulog/sample_px4_events.ulg")
    assert main(["info", "--json", "--messages", "--changed-params", "--params",
                 str(path)]) == 0
    info = json.loads(capsys.readouterr().out)
    events = [m for m in info["logged_messages"] if m["source"] == "event"]
    assert len(events) == info["events"] == 8
    assert any(m["text"] == "Armed by internal command" for m in events)  # decoded, not ids
    ulog = _pyulog(path)
    system = ulog.get_default_parameters(0)
    changed = info["changed_parameters"]
    assert changed and info["changed_from_default"] == len(changed)
    assert changed["SYS_AUTOSTART"] == {"value": 10017, "default": 0, "setup_default": 0}
    for name, c in changed.items():
        assert c["value"] == ulog.initial_parameters[name]
        assert c["value"] != system.get(name, c["value"]) or c["setup_default"] is not None
    assert len(info["parameter_values"]) == info["parameters"] == len(ulog.initial_parameters)
    assert any("WARNING" in p and "GPS fix too low" in p for p in info["problems"])
    text = format_text(info)
    assert "parameters that differ from their defaults" in text and "[event] Armed" in text


@pytest.mark.reallogs
def test_tlog_lists_every_message_type_and_statustext_severities():
    path = flight_path("tlog/vtol.tlog")
    from replay.formats.reader import open_log

    info = summarize(open_log(path), messages=True)
    assert set(info) >= OLD_KEYS and info["log_topics_kind"] == "MAVLink message"
    by_name = {e["name"]: e for e in info["log_topics"]}
    assert len(by_name) == len(info["log_topics"]) > 30
    assert by_name["HEARTBEAT"]["rate_hz"] == pytest.approx(1.0, abs=0.05)
    assert by_name["HEARTBEAT"]["sources"] == {"1/1": by_name["HEARTBEAT"]["samples"]}
    assert by_name["STATUSTEXT"]["samples"] >= info["messages"] > 0
    assert sum(info["message_levels"].values()) == info["messages"]
    assert {m["source"] for m in info["logged_messages"]} == {"message"}


def test_mcap_channels_with_schema_count_and_rate(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "two.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("pose", "jsonschema", b"{}")
        fast = w.register_channel("/fast", "json", schema)
        slow = w.register_channel("/slow", "json", 0)
        for i in range(101):
            w.add_message(fast, log_time=i * 10_000_000, data=b"{}", publish_time=0)
        for i in range(3):
            w.add_message(slow, log_time=i * 500_000_000, data=b"{}", publish_time=0)
        w.finish()
    inv = inventory(path, "mcap")
    assert inv.kind == "MCAP channel"
    fast_entry, slow_entry = inv.entries
    assert (fast_entry.name, fast_entry.samples, fast_entry.extra["schema"]) == ("/fast", 101,
                                                                                 "pose")
    assert fast_entry.rate_hz == pytest.approx(100.0)
    assert fast_entry.extra["message_encoding"] == "json"
    assert (slow_entry.name, slow_entry.samples, slow_entry.extra["schema"]) == ("/slow", 3, "")


def test_warnings_and_errors_are_problems_grouped_by_text(tmp_path):
    t = np.arange(10.0)
    flight = Flight(format="ulog", path=tmp_path / "made.ulg", topics={"imu": {"t": t}},
                    messages=[(1.0, "INFO", "takeoff"), (2.0, "WARNING", "low battery"),
                              (3.0, "WARNING", "low battery"), (4.0, "CRITICAL", "motor")],
                    warnings=["something skipped"])
    info = summarize(flight, messages=True)
    assert "log_topics" not in info  # no file to list
    assert info["message_levels"] == {"CRITICAL": 1, "WARNING": 2, "INFO": 1}
    assert info["problems"] == ["something skipped", '1 CRITICAL message logged: "motor"',
                                '2 WARNING messages logged: "low battery" (2x)']
    assert info["warnings"] == ["something skipped"]
    text = format_text(info)
    assert "problems found (3):" in text and "WARNING   low battery" in text
