"""``aliv report``: the flight report (replay/flight_report) on the real logs, a PX4 SITL
flight (14_19_29.ulg) and an aliv recording; the step response against loops whose answer is
known; and the page in headless Chromium with the network off: every section's plots render,
with no console error, and a wheel over one time plot zooms it and the plots linked to it.

The two reports are made once for the module (quadrotor_local's with the estimator rerun,
about 10 s; 14_19_29's without, 5 s); the browser test opens quadrotor_local's (Bokeh draws
some hundred canvases: about 10 s more).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from aliv.main import main
from flightdata.mavlink.dialect import mavlink, px4_custom_mode
from flightdata.recording.writer import Recorder
from replay.flight_report.step_response import step_response
from tests.helpers import flight_path

SECTIONS = ("attitude", "rates", "step_response", "power", "gps", "estimator_flags",
            "estimator_rerun", "spectrogram", "parameters", "messages")


def _loop(rate_hz: float, wn: float, zeta: float, seed: int = 1,
          duration_s: float = 60.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rate loop answering random setpoint steps (up to 170 deg/s) as a second-order system
    (``wn`` rad/s, damping ``zeta``): times, setpoint, rate (rad/s)."""
    from scipy.signal import lsim

    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    hold = int(0.3 * rate_hz)
    sp = np.repeat(rng.uniform(-3.0, 3.0, t.size // hold + 1), hold)[:t.size]
    _, y, _ = lsim(([wn ** 2], [1.0, 2.0 * zeta * wn, wn ** 2]), sp, t)
    return t, sp, y + 0.01 * rng.standard_normal(t.size)


def test_the_step_response_of_a_known_loop():
    # zeta 0.5, wn 40: rise (10-90 %) 1.8 / wn = 0.041 s, overshoot 16 %
    t, sp, y = _loop(250.0, 40.0, 0.5)
    fig = step_response("roll", t, sp, y).figures()
    assert fig["rise_time_s"] == pytest.approx(0.041, abs=0.006)
    assert fig["overshoot_pct"] == pytest.approx(16.3, abs=4.0)
    assert fig["final"] == pytest.approx(1.0, abs=0.08) and fig["windows"] > 900
    assert fig["note"] is None and fig["sample_rate_hz"] == pytest.approx(250.0)
    # well damped: little overshoot; slower: a longer rise
    slow = step_response("pitch", *_loop(250.0, 20.0, 0.9)).figures()
    assert slow["overshoot_pct"] < 5.0 and slow["rise_time_s"] > 1.5 * fig["rise_time_s"]


def test_a_loop_never_excited_says_why():
    t = np.arange(0.0, 30.0, 0.004)
    calm = np.full(t.size, 0.05)  # 3 deg/s: hovering
    fig = step_response("yaw", t, calm, calm).figures()
    assert fig["rise_time_s"] is None and fig["windows"] == 0
    assert "never goes beyond 20 deg/s" in fig["note"]
    slow = step_response("yaw", t[::50], calm[::50], calm[::50]).figures()
    assert "too slow for a step response" in slow["note"]


@pytest.fixture(scope="module")
def reports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[dict, Path]]:
    """quadrotor_local's and 14_19_29's reports: (the --json, the page). Set up by the first
    test that asks, which is marked ``reallogs``."""
    folder = tmp_path_factory.mktemp("reports")
    out: dict[str, tuple[dict, Path]] = {}
    # the estimator rerun's section on one of them: on the other it is the same code, and
    # its Bokeh figures are a third of the time
    for name, extra in (("quadrotor_local", ()), ("14_19_29", ("--no-rerun",))):
        page = folder / f"{name}.html"
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            code = main(["report", str(flight_path(f"ulog/{name}.ulg")), "-o", str(page),
                         "--json", *extra])
        assert code == 0
        out[name] = (json.loads(buf.getvalue()), page)
    return out


def _self_contained(page: Path) -> str:
    text = page.read_text(encoding="utf-8")
    low = text.lower()
    assert text.lstrip().startswith("<!DOCTYPE html>")
    assert not re.search(r"<script[^>]*\bsrc=", low), "a script fetched from elsewhere"
    assert "<link" not in low and "Bokeh" in text  # Bokeh's JavaScript is in the file
    return text


@pytest.mark.reallogs
def test_quadrotor_local_has_every_section_and_its_step_response(reports):
    data, page = reports["quadrotor_local"]
    by_id = {s["id"]: s for s in data["sections"]}
    assert tuple(by_id) == SECTIONS
    for sid in ("attitude", "rates", "step_response", "power", "gps", "estimator_flags",
                "estimator_rerun", "spectrogram"):
        assert by_id[sid]["plots"] > 0, (sid, by_id[sid]["notes"])
    summary = data["summary"]
    assert summary["firmware"].startswith("v1.16") and summary["hardware"] == "PX4_FMU_V6C"
    assert summary["duration_s"] == pytest.approx(93, abs=1)
    assert summary["armed_s"] > 80 and summary["modes_s"] == {"STABILIZED": pytest.approx(
        summary["armed_s"])}
    assert 20 < summary["voltage_min_v"] < summary["voltage_start_v"] < 35
    assert summary["current_max_a"] > summary["current_average_a"] > 5
    assert 0 < summary["max_tilt_deg"] < 30 and summary["airframe"] == "4001"
    for axis in ("roll", "pitch", "yaw"):
        fig = data["step_response"][axis]
        assert set(fig) >= {"rise_time_s", "overshoot_pct", "delay_s", "final", "windows"}
        assert fig["windows"] > 0 and 0 < fig["rise_time_s"] < 0.5
        assert fig["overshoot_pct"] >= 0 and fig["sample_rate_hz"] == pytest.approx(48, abs=2)
    spec = by_id["spectrogram"]["facts"]
    assert spec["gyro_filters"]["IMU_GYRO_CUTOFF"] == {
        "hz": 40.0, "bandwidth_hz": None, "drawn": True, "what": "gyro low-pass"}
    params = by_id["parameters"]["facts"]
    assert params["defaults_in_log"] and params["changed_from_default"] > 0
    assert by_id["estimator_flags"]["facts"]["test_ratios"]["hgt"]["max"] < 1
    assert by_id["estimator_rerun"]["facts"]["estimator"] == "full"
    assert data["size_bytes"] == page.stat().st_size and 1e6 < data["size_bytes"] < 8e6
    text = _self_contained(page)
    for sid in SECTIONS:
        assert f'id="{sid}"' in text


@pytest.mark.reallogs
def test_a_px4_sitl_flight_has_the_sections_its_log_carries(reports):
    data, page = reports["14_19_29"]
    by_id = {s["id"]: s for s in data["sections"]}
    assert tuple(by_id) == SECTIONS
    for sid in ("attitude", "rates", "power", "gps", "estimator_flags", "spectrogram"):
        assert by_id[sid]["plots"] > 0, (sid, by_id[sid]["notes"])
    assert by_id["estimator_rerun"]["notes"] == ["not rerun (--no-rerun)"]
    assert by_id["rates"]["facts"] == {"setpoint_topic": "rates_setpoint",
                                       "measured_topic": "attitude"}  # PX4 1.7: no filtered rate
    assert data["summary"]["hardware"] == "SITL" and data["summary"]["distance_m"] > 1
    assert data["summary"]["modes_s"].keys() == {"AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.RTL"}
    # a gentle take-off and return: the roll and yaw setpoints never pass 20 deg/s
    for axis in ("roll", "yaw"):
        fig = data["step_response"][axis]
        assert fig["rise_time_s"] is None and "never goes beyond" in fig["note"]
    assert set(data["step_response"]["pitch"]) >= {"rise_time_s", "overshoot_pct"}
    assert any("no default parameters" in n for n in by_id["parameters"]["notes"])
    _self_contained(page)


def _aliv_recording(folder: Path) -> Path:
    """A small aliv recording (the raw MAVLink the station records): 60 s at 50 Hz of an
    armed PX4 in POSCTL whose roll rate answers its ATTITUDE_TARGET setpoint as a loop of
    known rise time and overshoot (wn 40, zeta 0.5), with its battery."""
    t, sp, y = _loop(50.0, 40.0, 0.5)
    mav = mavlink.MAVLink(None, 1, 1)
    rec = Recorder(folder, fsync_interval_s=None)
    t0 = 1_700_000_000_000_000_000
    for i in range(t.size):
        ms = int(1000 + t[i] * 1000)
        msgs = [mavlink.MAVLink_attitude_message(ms, 0.0, 0.0, 0.0, y[i], 0.0, 0.0),
                mavlink.MAVLink_attitude_target_message(ms, 0, [1.0, 0.0, 0.0, 0.0], sp[i],
                                                        0.0, 0.0, 0.5)]
        if i % 50 == 0:
            msgs.append(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 129 | 128,
                px4_custom_mode(3), 4, 3))
            msgs.append(mavlink.MAVLink_sys_status_message(
                0, 0, 0, 500, int(16800 - t[i] * 5), 1800, 90, 0, 0, 0, 0, 0, 0))
        data = b""
        for m in msgs:
            data += bytes(m.pack(mav))
            mav.seq = (mav.seq + 1) % 256
        rec.raw(t0 + int(t[i] * 1e9), data, link="udpin:0.0.0.0:14550")
    rec.close()
    return rec.path


def test_an_aliv_recording_gives_the_sections_its_messages_carry(tmp_path, capsys):
    log = _aliv_recording(tmp_path / "rec")
    out = tmp_path / "rec.html"
    assert main(["report", str(log), "-o", str(out), "--json", "--no-rerun"]) == 0
    data = json.loads(capsys.readouterr().out)
    by_id = {s["id"]: s for s in data["sections"]}
    assert by_id["rates"]["facts"] == {"setpoint_topic": "attitude_setpoint",
                                       "measured_topic": "attitude"}
    assert by_id["power"]["plots"] == 2 and data["summary"]["voltage_start_v"] == 16.8
    assert data["summary"]["modes_s"] == {"POSCTL": pytest.approx(59, abs=1.5)}
    roll = data["step_response"]["roll"]  # the loop's own: rise 41 ms, overshoot 16 %
    assert roll["rise_time_s"] == pytest.approx(0.041, abs=0.012)
    assert roll["overshoot_pct"] == pytest.approx(16, abs=8)
    assert "never goes beyond" in data["step_response"]["pitch"]["note"]
    assert any("no IMU" in n for n in by_id["spectrogram"]["notes"])
    _self_contained(out)


def test_bad_input_is_one_line_exit_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "none.ulg")]) == 2
    err = capsys.readouterr().err
    assert "no such file" in err and err.count("\n") == 1
    log = tmp_path / "x.ulg"
    log.write_bytes(b"not a log at all")
    for args, what in (([str(log), "-o", str(tmp_path / "r.png")], "expected an .html"),
                       ([str(log), "-o", str(tmp_path / "no" / "r.html")], "no directory"),
                       ([str(log), "-o", str(tmp_path / "r.html")], "x.ulg")):
        assert main(["report", *args]) == 2
        err = capsys.readouterr().err
        assert what in err and err.count("\n") == 1, err


# --- in headless Chromium, offline ------------------------------------------------------------
@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory):
    """A headless Chromium context with the network off (conftest marks its users ``browser``
    and skips or fails them without /usr/bin/chromium)."""
    from playwright.sync_api import sync_playwright

    from web import headless

    with sync_playwright() as pw:
        context = headless.launch(pw, tmp_path_factory.mktemp("chromium-profile"))
        context.set_offline(True)
        # and nothing but the file itself: any other request is refused (and would show)
        context.route(re.compile(r"^(?!file:).*"), lambda route: route.abort())
        try:
            yield context
        finally:
            context.close()


X_RANGE_JS = """() => { const r = Bokeh.documents[0].get_model_by_name('time_x');
  return [r.start, r.end]; }"""
LINKED_JS = """() => { const doc = Bokeh.documents[0];
  const plots = [...doc.all_models].filter(m => m.x_range !== undefined
    && m.x_range.name === 'time_x');
  return plots.map(p => [p.x_range.start, p.x_range.end]); }"""


@pytest.mark.reallogs
def test_the_report_renders_offline_and_its_plots_zoom_together(reports, browser):
    _, page_path = reports["quadrotor_local"]
    page = browser.new_page()
    errors: list[str] = []
    asked: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("request", lambda r: asked.append(r.url))
    page.goto(page_path.as_uri())
    page.wait_for_function("window.Bokeh && Bokeh.documents.length > 0 && "
                           "Bokeh.documents[0].roots().length > 0", timeout=60_000)
    roots = page.evaluate("Bokeh.documents[0].roots().map(r => r.name)")
    with_plots = ("attitude", "rates", "step_response", "power", "gps", "estimator_flags",
                  "estimator_rerun", "spectrogram")
    assert roots == [f"section_{s}" for s in with_plots]
    for sid in with_plots:  # each section's figures drawn: their canvases are there
        page.wait_for_function(
            f"document.querySelector(\"div.plots[data-section='{sid}']\") !== null", timeout=30_000)
        canvas = page.locator(f"div.plots[data-section='{sid}'] canvas")
        canvas.first.wait_for(timeout=30_000)
        assert canvas.count() > 0, sid
    assert not errors, errors
    assert [u for u in asked if not u.startswith("file:")] == []
    before = page.evaluate(X_RANGE_JS)
    linked = page.evaluate(LINKED_JS)
    assert len(linked) > 20 and all(r == before for r in linked)
    # a wheel over the first attitude plot zooms in, and every time plot follows
    plot = page.locator("div.plots[data-section='attitude'] canvas").first
    plot.scroll_into_view_if_needed()
    box = plot.bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
    for _ in range(3):
        page.mouse.wheel(0, -240)
        page.wait_for_timeout(150)
    page.wait_for_function(f"(() => {{ const r = Bokeh.documents[0].get_model_by_name("
                           f"'time_x'); return r.end - r.start < {0.9 * (before[1] - before[0])};"
                           f" }})()", timeout=10_000)
    after = page.evaluate(X_RANGE_JS)
    assert after[1] - after[0] < 0.9 * (before[1] - before[0])
    assert before[0] <= after[0] and after[1] <= before[1]
    assert all(r == after for r in page.evaluate(LINKED_JS))
    # and Bokeh's own API: a range set by hand is the range every time plot shows
    page.evaluate("() => { const r = Bokeh.documents[0].get_model_by_name('time_x'); "
                  "r.start = 10; r.end = 20; }")
    assert all(r == [10, 20] for r in page.evaluate(LINKED_JS))
    assert not errors, errors
    assert math.isfinite(after[0])
    page.close()


@pytest.mark.reallogs
def test_the_batch_report_task_writes_the_log_s_report(tmp_path):
    """``aliv batch --do report``'s task, as a worker runs it: the page in the report folder,
    the step response figures in typed catalogue columns."""
    from aliv.commands.batch import _tasks
    from replay.fleet.catalogue import read_rows, write_rows
    from replay.fleet.tasks import TaskOptions, file_sha256, process_log, report_file

    assert _tasks("info,report") == ("info", "report")
    log = str(flight_path("ulog/sample_log_small.ulg"))
    sha, size = file_sha256(log)
    options = TaskOptions(report_dir=str(tmp_path))
    [row] = process_log(log, sha, size, ("report",), options)
    assert row["status"] == "ok", row["error"]
    page = report_file(str(tmp_path), log)
    assert row["report_path"] == str(page) and row["report_bytes"] == page.stat().st_size
    assert set(json.loads(row["result_json"])["step_response"]) == {"roll", "pitch", "yaw"}
    assert {f"step_rise_time_s_{a}" for a in ("roll", "pitch", "yaw")} <= set(row)
    assert json.loads(options.key("report")) == {"estimator": "full",
                                                 "report_dir": str(tmp_path)}
    write_rows(tmp_path / "c.parquet", [row])
    [back] = read_rows(tmp_path / "c.parquet")
    assert back["report_path"] == str(page)
    _self_contained(page)
