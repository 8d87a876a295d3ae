"""The browser view (web/): frames, geometry, playback, plots, the commands, and a real browser.

The browser tests (the ``browser`` fixture, marked ``browser``) drive Debian's Chromium headless
through playwright (no browser download). Without /usr/bin/chromium they skip, unless
ALIV_REQUIRE_BROWSER is set (CI), where they fail (tests/conftest.py). The ``aliv demo`` and
``aliv monitor`` runs are ``realtime``: they wait for what the commands print or record, not
for a time. Screenshots go to $ALIV_SCREENSHOT_DIR, by default <tmp>/aliv-web-test/
(live.png, replay.png).
"""

from __future__ import annotations

import argparse
import io
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from aliv.commands.replay import vehicle_model
from aliv.main import main
from analysis.model.actuators import rotor_thrust, saturate_pwm
from analysis.model.airframe import ALIV3
from analysis.model.frames import body_to_ned, quaternion_to_matrix
from flightdata.mavlink.dialect import mavlink, px4_custom_mode
from groundstation.station import GroundStation, StationConfig
from tests.helpers import ROOT, FakeFlight, OutputLines, wait_for
from web import headless
from web.frames import (
    attitude_wxyz,
    frd_to_viser,
    ned_to_viser,
    rotate,
    viser_to_ned,
)
from web.geometry import (
    VehicleModel,
    body_pose,
    motor_thrust,
    rotor_poses,
    rotor_state,
    thrust_arrows,
)
from web.playback import PlaybackClock, PlaybackConfig
from web.plots import MOTOR_COLORS, hold, stable_range, time_grid
from web.server import ServerConfig
from web.sources import FlightSource

MODEL = VehicleModel.from_airframe(ALIV3)
D = ALIV3.arm_m
SCREENSHOTS = Path(os.environ.get("ALIV_SCREENSHOT_DIR")
                   or Path(tempfile.gettempdir()) / "aliv-web-test")
LEVEL = {"m1": 1226.0, "m2": 1226.0, "m3": 1226.0, "m4": 1226.0,
         "s_phi2": 1500.0, "s_phi4": 1500.0, "s_theta2": 1500.0, "s_theta4": 1500.0}


# --- NED -> viser, and the node poses -------------------------------------------------------
def test_ned_to_viser_is_a_fixed_right_handed_turn():
    assert np.allclose(ned_to_viser((1.0, 2.0, 3.0)), (1.0, -2.0, -3.0))  # north, west, up
    assert np.allclose(viser_to_ned(ned_to_viser((4.0, -5.0, 6.0))), (4.0, -5.0, 6.0))
    c = np.diag([1.0, -1.0, -1.0])
    assert np.isclose(np.linalg.det(c), 1.0)  # a rotation: handedness kept
    rng = np.random.default_rng(1)
    for roll, pitch, yaw in rng.uniform(-math.pi / 2, math.pi / 2, (20, 3)):
        # the body node's rotation in viser is C S C, S of (15)
        expected = c @ body_to_ned(roll, pitch, yaw) @ c
        assert np.allclose(quaternion_to_matrix(attitude_wxyz(roll, pitch, yaw)), expected)


def _world(pose, body_point_frd):
    """A body point (FRD) in viser's world, as the browser places a child of the body node."""
    return pose.position + rotate(pose.wxyz, frd_to_viser(body_point_frd))


def test_positive_roll_lowers_the_right_arm():
    pose = body_pose(math.radians(20), 0.0, 0.0)
    right, left = _world(pose, (0, D, 0)), _world(pose, (0, -D, 0))
    assert right[2] < -0.1 and left[2] > 0.1  # viser z is up
    assert viser_to_ned(right)[2] > 0  # NED: down is positive


def test_positive_pitch_raises_the_nose():
    pose = body_pose(0.0, math.radians(20), 0.0)
    nose, tail = _world(pose, (D, 0, 0)), _world(pose, (-D, 0, 0))
    assert nose[2] > 0.1 and tail[2] < -0.1


def test_positive_yaw_turns_the_nose_east():
    pose = body_pose(0.0, 0.0, math.radians(90))
    nose = viser_to_ned(_world(pose, (D, 0, 0)))
    assert np.allclose(nose, (0.0, D, 0.0), atol=1e-12)  # east of the centre
    assert _world(pose, (D, 0, 0))[1] < 0  # viser y is west


def test_position_moves_the_body_node():
    pose = body_pose(0.0, 0.0, 0.0, (1.0, 2.0, -3.0))  # 3 m up, 2 m east, 1 m north
    assert np.allclose(pose.position, (1.0, -2.0, 3.0))


def test_positive_theta2_tilts_rotor_2_thrust_backwards_as_5_says():
    outputs = dict(LEVEL, s_theta2=1600.0)
    state = rotor_state(MODEL, outputs)
    theta2 = ALIV3.servo_gain_rad_per_us * 100.0
    assert state.tilt_theta == (0.0, theta2, 0.0, 0.0) and state.tilt_phi == (0.0,) * 4
    t2 = ALIV3.thrust_per_pwm2_n_per_us2 * 1226.0 ** 2
    force = state.forces_frd()[1]
    # (5): Fx = -T2 sin(theta2) cos(phi2): backwards; the thrust stays T2
    assert np.isclose(force[0], -t2 * math.sin(theta2)) and force[0] < 0
    assert np.isclose(np.linalg.norm(force), t2) and force[2] < 0  # and still lifts
    # the arrow the browser draws and the rotor disc's axis point the same way (viser body)
    arrows = thrust_arrows(MODEL, state)
    assert np.allclose(arrows[1, 0], frd_to_viser((0, -D, 0)))  # rotor 2: left
    assert np.allclose(arrows[1, 1] - arrows[1, 0], frd_to_viser(MODEL.arrow_m_per_n * force))
    disc_axis = rotate(rotor_poses(MODEL, state)[1].wxyz, (0.0, 0.0, 1.0))
    assert np.allclose(disc_axis, frd_to_viser(force / t2))
    # untilted rotors thrust straight up the body
    for i in (0, 2, 3):
        assert np.allclose(state.forces_frd()[i], (0.0, 0.0, -t2))


def test_positive_phi4_tilts_rotor_4_thrust_right():
    state = rotor_state(MODEL, dict(LEVEL, s_phi4=1600.0))
    phi4 = ALIV3.servo_gain_rad_per_us * 100.0
    force = state.forces_frd()[3]  # (6): Fy = T4 sin(phi4) cos(theta4)
    assert np.isclose(force[1], motor_thrust(MODEL, 1226.0) * math.sin(phi4)) and force[1] > 0
    disc_axis = rotate(rotor_poses(MODEL, state)[3].wxyz, (0.0, 0.0, 1.0))
    assert np.allclose(viser_to_ned(disc_axis), force / np.linalg.norm(force))


def test_the_thrust_arrows_are_those_of_the_spinning_rotors():
    from web.geometry import IDLE, RotorState
    from web.scene import SceneConfig, SceneFrame, VehicleScene
    from web.server import start_server, stop_server

    server = start_server(ServerConfig(port=0, open_browser=False))
    try:
        scene = VehicleScene(server, MODEL, SceneConfig(arrow_step_m=0.0))
        spinning = rotor_state(MODEL, LEVEL)
        scene.show(SceneFrame(body=None, rotors=spinning))
        assert scene.thrust.visible
        assert np.allclose(scene.thrust.points, thrust_arrows(MODEL, spinning), atol=1e-6)
        # rotor 3 stopped (a motor failure): three arrows, the others'
        one_off = RotorState((1.0, 2.0, 0.0, 3.0), spinning.tilt_phi, spinning.tilt_theta)
        scene.show(SceneFrame(body=None, rotors=one_off))
        assert np.allclose(scene.thrust.points, thrust_arrows(MODEL, one_off)[[0, 1, 3]],
                           atol=1e-6)
        scene.show(SceneFrame(body=None, rotors=IDLE))
        assert not scene.thrust.visible
    finally:
        stop_server(server)


def test_thrust_and_servo_models_match_the_plant():
    params = ALIV3.as_array()
    for pwm in (0.0, 900.0, 999.0, 1000.0, 1226.0, 1800.0, 2100.0):
        cmd = saturate_pwm(np.array([pwm] * 4 + [1500.0] * 4), params)
        assert math.isclose(motor_thrust(MODEL, pwm), rotor_thrust(cmd[0], params))
    assert motor_thrust(MODEL, 990.0) == 0.0  # stopped below the minimum
    hover = ALIV3.hover_pwm_us
    assert math.isclose(motor_thrust(MODEL, hover), ALIV3.hover_thrust_per_rotor_n)
    assert motor_thrust(MODEL, math.nan) == 0.0
    clipped = rotor_state(MODEL, dict(LEVEL, s_theta4=2500.0))  # beyond the servo's range
    assert math.isclose(clipped.tilt_theta[3], ALIV3.servo_gain_rad_per_us * 500.0)
    assert rotor_state(MODEL, None).thrust_n == (0.0,) * 4


# --- playback clock ---------------------------------------------------------------------------
class FakeWall:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_playback_clock_plays_pauses_steps_and_keeps_in_bounds():
    wall = FakeWall()
    clock = PlaybackClock(10.0, PlaybackConfig(step_s=0.5), wall=wall)
    assert clock.position() == 0.0 and not clock.playing
    clock.play()
    wall.now += 2.0
    assert math.isclose(clock.position(), 2.0)
    clock.set_speed(20.0)  # the cursor does not jump when the speed changes
    assert math.isclose(clock.position(), 2.0)
    wall.now += 0.1
    assert math.isclose(clock.position(), 4.0)
    clock.set_speed(0.1)
    wall.now += 10.0
    assert math.isclose(clock.position(), 5.0)
    clock.pause()
    wall.now += 50.0
    assert math.isclose(clock.position(), 5.0) and not clock.playing
    assert math.isclose(clock.step(), 5.5) and math.isclose(clock.step(-3), 4.0)
    clock.play()
    assert math.isclose(clock.step(), 4.5) and not clock.playing  # a step pauses
    for bad in (0.05, 0.0, -1.0, 25.0, math.nan):
        with pytest.raises(ValueError):
            clock.set_speed(bad)
    assert clock.speed == 0.1
    assert clock.seek(-3.0) == 0.0 and clock.seek(99.0) == 10.0 and clock.step(5) == 10.0
    assert clock.step(-100) == 0.0
    with pytest.raises(ValueError):
        clock.seek(math.inf)
    clock.set_speed(1.0)
    clock.seek(9.0)
    clock.play()
    wall.now += 5.0  # plays past the end: stops there, paused
    assert clock.position() == 10.0 and not clock.playing
    clock.play()  # at the end, play starts over
    assert clock.position() == 0.0 and clock.playing
    with pytest.raises(ValueError):
        PlaybackClock(10.0, PlaybackConfig(speed=30.0))


# --- plots --------------------------------------------------------------------------------
def test_plot_grid_hold_and_stable_ranges():
    grid = time_grid(10.03, 20.0, 401)
    assert len(grid) == 401 and math.isclose(grid[-1], 10.0) and math.isclose(grid[0], -10.0)
    t = np.array([0.0, 1.0, 2.0, 5.0])
    v = np.array([1.0, 2.0, 3.0, 4.0])
    out = hold(t, v, np.array([-1.0, 0.0, 0.5, 1.0, 2.4, 3.0, 5.2]), max_gap_s=0.5)
    assert np.array_equal(out, [np.nan, 1.0, 1.0, 2.0, 3.0, np.nan, 4.0], equal_nan=True)
    assert np.isnan(hold(np.array([]), np.array([]), grid, 1.0)).all()
    r = stable_range(None, 1190.0, 1260.0)
    assert r[0] < 1190.0 and r[1] > 1260.0
    assert stable_range(r, 1200.0, 1250.0) == r  # inside: unchanged (the chart stays)
    assert stable_range(r, 1000.0, 1250.0) != r  # outside: a new range
    assert stable_range(r, math.nan, math.nan) == r
    assert stable_range((0.0, 1000.0), 5.0, 6.0) != (0.0, 1000.0)  # far too wide: shrink


def test_trail_is_the_mean_path_over_bins():
    from web.view import bin_means

    t = np.array([0.0, 0.1, 0.2, 0.3, 0.6, 0.7])
    xyz = np.array([[0, 0, 0], [2, 0, 0], [np.nan, 0, 0], [1, 1, 1], [3, 3, 3], [5, 5, 5.0]])
    assert np.allclose(bin_means(t, xyz, 0.25), [[1, 0, 0], [1, 1, 1], [4, 4, 4]])
    assert bin_means(t[:0], xyz[:0], 0.25).shape == (0, 3)


# --- the view server ----------------------------------------------------------------------
def _listening(port: int) -> set[str]:
    """Local addresses listening on TCP ``port`` (from /proc/net/tcp and tcp6)."""
    found = set()
    for name in ("tcp", "tcp6"):
        path = Path("/proc/net") / name
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.split(":")
            if state == "0A" and int(p, 16) == port:
                found.add(addr)
    return found


def test_view_binds_127_0_0_1_by_default():
    from web.view import LiveView, ViewConfig

    assert ViewConfig().server.host == "127.0.0.1"
    station = GroundStation(StationConfig(ground_estimate=None))
    view = LiveView(station, ViewConfig(server=ServerConfig(port=0, open_browser=False)),
                    stream=io.StringIO())
    try:
        port = view.server.get_port()
        assert view.url == f"http://127.0.0.1:{port}"
        if Path("/proc/net/tcp").exists():
            assert _listening(port) == {"0100007F"}  # 127.0.0.1, nothing else
        view.update(station)  # no vehicle yet: says it waits
        assert "waiting for a vehicle" in view.layout.panel.status_html.content
    finally:
        view.close()


def test_demo_says_the_vehicle_is_starting_until_its_first_frame():
    """On the terminal and in the page, what ``aliv demo`` waits for (its clock is the
    test's here)."""
    from aliv.commands.demo import VehicleStart, demo_view
    from web.live_panel import WAITING_ELEMENT_ID
    from web.view import ViewConfig

    station = GroundStation(StationConfig(ground_estimate=None))
    now = [100.0]
    start = VehicleStart(lambda: now[0], compiling=True, about_s=25.0)
    view = demo_view(station, ViewConfig(server=ServerConfig(port=0, open_browser=False)),
                     start, io.StringIO())
    try:
        terminal = io.StringIO()
        now[0] += 7.0
        assert not start.update(station, terminal)
        assert terminal.getvalue() == ("aliv demo: still starting the simulated vehicle: "
                                       "compiling its model, first run only, about 25 s "
                                       "(7 s so far)\n")
        view.update(station)
        page = view.layout.panel.status_html.content
        assert f'id="{WAITING_ELEMENT_ID}"' in page
        assert "compiling its model, first run only, about 25 s (7 s so far)" in page
        # the first frame: the terminal says so once, the page shows the vehicle
        mav = mavlink.MAVLink(None, 1, 1)
        station.ingest(bytes(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, px4_custom_mode(3),
            mavlink.MAV_STATE_STANDBY, 3).pack(mav)), station.clock())
        now[0] += 1.5
        assert start.update(station, terminal) and not start.update(station, terminal)
        assert terminal.getvalue().endswith("is sending (after 8.5 s)\n")
        view.update(station)  # picks the vehicle to show
        status = view.status(station)
        assert status.waiting is None and status.vehicle == "system 1"
        assert "compiling" not in VehicleStart(lambda: 0.0, False, 25.0).describe()
    finally:
        view.close()


def test_host_that_is_not_this_machine_is_one_line_exit_2(capsys, tmp_path):
    bad = tmp_path / "x.tlog"
    bad.write_bytes(b"\0" * 10)
    assert main(["replay", str(bad), "--host", "999.1.1.1", "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--host 999.1.1.1" in err


@pytest.mark.realtime
def test_monitor_takes_the_view_options(capsys):
    link = "udpin:127.0.0.1:0"
    assert main(["monitor", link, "--host", "999.1.1.1", "--no-browser", "--no-record",
                 "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--host 999.1.1.1" in err
    # no vehicle on the link: the view ran, and the exit code says nothing was heard (issue 26)
    assert main(["monitor", link, "--port", "0", "--no-browser", "--no-record",
                 "--duration", "0.5"]) == 1
    out, err = capsys.readouterr()
    assert "aliv monitor: open http://127.0.0.1:" in out
    assert err.startswith("aliv monitor: no vehicle heard on udpin:127.0.0.1:0 in ")


# --- the commands ---------------------------------------------------------------------------
def test_replay_of_a_bad_file_is_one_line_exit_2(capsys, tmp_path):
    bad = tmp_path / "garbage.ulg"
    bad.write_bytes(b"not a log at all\n" * 100)
    assert main(["replay", str(bad), "--no-browser", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("aliv replay: error: ")
    assert main(["replay", str(tmp_path / "missing.mcap"), "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such file" in err
    assert main(["replay", str(bad), "--speed", "50", "--no-browser"]) == 2
    assert "speed" in capsys.readouterr().err


DEMO_S = 5.0


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """``aliv demo --duration 5 --no-browser``, as a user runs it, in an empty folder. The
    timeout only ends a demo that would hang (the vehicle compiles its model first when the
    numba cache is empty)."""
    folder = tmp_path_factory.mktemp("demo")
    proc = subprocess.run(
        [sys.executable, "-m", "aliv.main", "demo", "--duration", f"{DEMO_S:g}",
         "--no-browser", "--port", "0"],
        cwd=folder, capture_output=True, text=True, timeout=600,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    return proc, folder


@pytest.mark.realtime
def test_demo_runs_for_its_duration_and_records(demo_run):
    proc, folder = demo_run
    assert proc.returncode == 0, proc.stderr
    assert "aliv demo: open http://127.0.0.1:" in proc.stdout
    assert "aliv demo: starting the simulated vehicle" in proc.stdout  # said while it starts
    assert "aliv demo: the simulated vehicle is sending" in proc.stdout
    files = sorted((folder / "recordings").glob("*.mcap"))
    assert files and f"aliv demo: recorded recordings/{files[0].name}" in proc.stdout
    from flightdata.recording.reader import RecordingReader, scan_recording

    info = scan_recording(files[0])
    assert info.complete  # closed properly
    assert info.topics.get("/mavlink/HEARTBEAT") and info.topics.get("/mavlink/ATTITUDE")
    # --duration counts the vehicle's flight from its first frame, by its own clock: the
    # recording holds at least that much ATTITUDE, and the demo (not the vehicle's own
    # limit, SIM_GRACE_S later) ended it
    from aliv.commands.demo import SIM_GRACE_S

    boot_ms = [r.payload["time_boot_ms"]
               for r in RecordingReader(files[0]).records(["/mavlink/ATTITUDE"])]
    flown_s = (max(boot_ms) - min(boot_ms)) / 1000
    assert DEMO_S <= flown_s < DEMO_S + SIM_GRACE_S, flown_s


def _processes_mentioning(text: str) -> list[int]:
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if text.encode() in cmdline.read_bytes():
                found.append(int(cmdline.parent.name))
        except OSError:
            pass
    return found


@pytest.mark.realtime
def test_demo_ctrl_c_stops_everything_and_closes_the_recording(tmp_path):
    """Ctrl-C once the vehicle is sending (the demo says so) and the recording has some of
    it."""
    import signal

    proc = subprocess.Popen(
        [sys.executable, "-m", "aliv.main", "demo", "--no-browser", "--port", "0"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    out, err = OutputLines(proc.stdout), OutputLines(proc.stderr)
    try:
        link = out.wait_for(r"sends to udpin:127\.0\.0\.1:(\d+)")
        vehicle = f"udpout:127.0.0.1:{link.group(1)}"
        out.wait_for(r"aliv demo: open http://127\.0\.0\.1:")
        assert _processes_mentioning(vehicle)  # the vehicle's process
        out.wait_for(r"aliv demo: the simulated vehicle is sending", 600)

        def recorded() -> int:
            from flightdata.recording.reader import scan_recording

            files = sorted((tmp_path / "recordings").glob("*.mcap"))
            return files and scan_recording(files[0]).topics.get("/mavlink/ATTITUDE", 0)

        wait_for("ATTITUDE in the recording", recorded, 60, poll_s=0.1)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err.text()
    from flightdata.recording.reader import scan_recording

    files = sorted((tmp_path / "recordings").glob("*.mcap"))
    assert scan_recording(files[0]).complete
    assert f"recorded recordings/{files[0].name}" in out.text()
    wait_for("the vehicle's process to end", lambda: not _processes_mentioning(vehicle), 60,
             poll_s=0.1)


@pytest.mark.realtime
def test_replay_view_opens_the_demo_recording(demo_run):
    """The demo's recording through the replay readers (replay.formats.reader.open_log)."""
    from replay.formats.reader import open_log
    from web.view import ReplayView, ViewConfig

    proc, folder = demo_run
    flight = open_log(sorted((folder / "recordings").glob("*.mcap"))[0])
    view = ReplayView(flight, ViewConfig(server=ServerConfig(port=0, open_browser=False)),
                      stream=io.StringIO())
    try:
        view.draw(view.clock.duration_s)
        assert np.isfinite(view.scene.body.wxyz).all()
        motors = view.layout.plots.handles["Motors (us)"].data
        assert np.isfinite(motors[1]).any()
    finally:
        view.close()


# --- in a real browser ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """A headless Chromium context (conftest marks its users ``browser`` and skips or fails
    them when /usr/bin/chromium is absent)."""
    from playwright.sync_api import sync_playwright

    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        context = headless.launch(pw, tmp_path_factory.mktemp("chromium-profile"))
        try:
            yield context
        finally:
            context.close()


def _open(context, url: str, frames: int = 2):
    """A page on the view, once it shows the sample element (and ``frames`` 3D frames came)."""
    page = context.new_page()
    page.add_init_script(headless.PROBE_JS)
    page.goto(url)
    page.wait_for_selector("canvas", timeout=30_000)
    page.wait_for_selector("#aliv-sample", timeout=30_000)
    page.wait_for_function(f"window.__alivProbe && window.__alivProbe.frames >= {frames}",
                           timeout=30_000)
    close = page.locator(".mantine-Notification-closeButton")  # the software-WebGL notice
    if close.count():
        close.first.click()
    return page


def _scene_canvas(page) -> dict:
    """The 3D canvas (the largest one): its box in CSS pixels."""
    return page.evaluate("""() => {
        const cs = Array.from(document.querySelectorAll('canvas'));
        const c = cs.sort((a, b) => b.width * b.height - a.width * a.height)[0];
        const r = c.getBoundingClientRect();
        return {x: r.x, y: r.y, width: r.width, height: r.height, pixels: c.width * c.height};
    }""")


def _pixels(page, box: dict, path: Path | None = None) -> np.ndarray:
    from PIL import Image

    png = page.screenshot(path=str(path) if path else None)
    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    x, y = int(box["x"]), int(box["y"])
    return image[y:y + int(box["height"]), x:x + int(box["width"])].astype(int)


def _colours(pixels: np.ndarray) -> int:
    return len({tuple(p) for p in pixels[::4, ::4].reshape(-1, 3)})


def _wait(predicate, timeout: float = 30.0) -> bool:
    """Whether ``predicate()`` came true within ``timeout`` (generous: a page on software
    WebGL is slow; the caller asserts, saying what it waited for)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


class Telemetry(threading.Thread):
    """A vehicle's telemetry, packed as MAVLink and fed to a station without a link, whose
    view is updated in this same thread (as ``station.run(on_tick=view.update)`` does)."""

    def __init__(self, station: GroundStation, view) -> None:
        super().__init__(daemon=True)
        self.station, self.view = station, view
        self.stop = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self._run()
        except BaseException as exc:  # surfaced by the test
            self.error = exc

    def _run(self) -> None:
        mav = mavlink.MAVLink(None, 1, 1)
        t0 = time.monotonic()
        last_hb = -1.0
        while not self.stop.is_set():
            t = time.monotonic() - t0
            ms, us = int(t * 1000) + 1, int(t * 1e6) + 1
            roll, pitch, yaw = 0.3 * math.sin(t), 0.2 * math.sin(0.7 * t), math.sin(0.5 * t)
            motors = [1226 + 150 * math.sin(t + i) for i in range(4)]
            servos = [1500 + 300 * math.sin(0.8 * t + i) for i in range(4)]
            msgs = [mavlink.MAVLink_attitude_message(ms, roll, pitch, yaw, 0, 0, 0),
                    mavlink.MAVLink_servo_output_raw_message(
                        us & 0xFFFFFFFF, 0, *[int(p) for p in motors + servos], *[0] * 8),
                    mavlink.MAVLink_local_position_ned_message(ms, math.sin(0.3 * t), 0.0,
                                                               -1.5, 0, 0, 0)]
            if t - last_hb >= 1.0:
                last_hb = t
                msgs += [mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                    mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    px4_custom_mode(3), mavlink.MAV_STATE_ACTIVE, 3),
                    mavlink.MAVLink_sys_status_message(0, 0, 0, 250, 15_830, 1_240, 87, 0, 0,
                                                       0, 0, 0, 0),
                    mavlink.MAVLink_gps_raw_int_message(us, 3, 473_977_420, 85_455_940,
                                                        488_000, 80, 120, 150, 9000, 12,
                                                        h_acc=900)]
            self.station.ingest(b"".join(m.pack(mav) for m in msgs), self.station.clock())
            self.station.poll(0.0)
            self.view.update(self.station)
            time.sleep(0.01)


def test_live_view_renders_and_its_plots_advance(browser):
    from web.headless import UPLOT_STATE_JS
    from web.view import LiveView, ViewConfig

    station = GroundStation(StationConfig(ground_estimate=None))
    view = LiveView(station, ViewConfig(server=ServerConfig(port=0, open_browser=False)),
                    stream=io.StringIO())
    feed = Telemetry(station, view)
    feed.start()
    try:
        page = _open(browser, view.url)
        box = _scene_canvas(page)
        assert box["width"] > 100 and box["height"] > 100 and box["pixels"] > 0

        def plots():
            return page.evaluate(UPLOT_STATE_JS)

        # a software-rendered page may stall a few seconds on its first frames (shaders)
        assert _wait(lambda: all(t in plots() and None not in plots()[t]["last"]
                                 for t in ("Motors (us)", "Servos (us)")), 30), plots()
        before = plots()
        frames = page.evaluate("window.__alivProbe.frames")
        for title in ("Motors (us)", "Servos (us)"):  # the data advance
            assert _wait(lambda t=title: plots()[t]["last"] != before[t]["last"], 20), title
        after = plots()
        for title in ("Motors (us)", "Servos (us)"):
            assert after[title]["width"] > 100 and after[title]["points"] == 400
        assert 1000 < after["Motors (us)"]["last"][0] < 1500
        assert _wait(lambda: page.evaluate("window.__alivProbe.frames") > frames + 10, 20)
        pixels = _pixels(page, box, SCREENSHOTS / "live.png")
        assert _colours(pixels) > 20, "the 3D canvas is one flat colour"
        status = page.inner_text("#aliv-status")
        assert "ARMED" in status and "system 1" in status
        # what a pilot looks at (issue 26)
        assert _wait(lambda: "battery 15.8 V 87%" in page.inner_text("#aliv-status"), 10)
        assert "GPS 3D fix 12 sat eph 0.9 m" in page.inner_text("#aliv-pilot")
        assert "alt 1.5 m" in page.inner_text("#aliv-pilot")
        # the camera follows from the replay's 1.9 m (SceneConfig.camera_offset), not from
        # viser's default 5.2 m that the page shows while it loads (issue 26)
        near = float(np.linalg.norm(view.config.scene.camera_offset))

        def camera() -> tuple[float, float]:
            (client,) = view.server.get_clients().values()
            cam = client.camera
            pos = station.latest(1, "local_position")
            vehicle = ned_to_viser((pos["x"], pos["y"], pos["z"]))
            return (float(np.linalg.norm(cam.position - cam.look_at)),
                    float(np.linalg.norm(cam.look_at - vehicle)))

        assert _wait(lambda: abs(camera()[0] - near) < 0.05 and camera()[1] < 0.2, 20), \
            (camera(), near)
        # the server's pose becomes the geometry of the latest sample: the feed stopped first,
        # so that no sample comes between the view's update and the comparison
        feed.stop.set()
        feed.join(5)
        att = station.latest(1, "attitude")
        latest = body_pose(att["roll"], att["pitch"], att["yaw"]).wxyz

        def shows_the_latest() -> bool:
            view.update(station)  # as the station's tick does
            return bool(np.allclose(view.scene.body.wxyz, latest, atol=1e-4))

        assert _wait(shows_the_latest, 10), (view.scene.body.wxyz, latest)
        page.close()
    finally:
        feed.stop.set()
        feed.join(5)
        view.close()
    assert feed.error is None, feed.error


def test_flight_source_reads_rows_at_a_time_and_windows():
    source = FlightSource(FakeFlight.make())
    assert math.isclose(source.duration_s, 10.0)
    row = source.row("attitude", source.t_start + 5.01)
    assert math.isclose(row["t"], source.t_start + 5.0)
    assert source.row("attitude", source.t_start - 1) is None
    cols = source.columns("attitude", source.t_start + 1.0, source.t_start + 2.0)
    assert len(cols["t"]) == 51 and source.columns("nope", 0, 1) is None
    assert source.has("attitude", "roll") and not source.has("link", "msgs_per_s")


class CountingSource:
    """A live source reduced to what the 3D schedule reads: how many attitude samples came."""

    def __init__(self) -> None:
        self.count = 0

    def samples(self, topic: str) -> int:
        return self.count if topic == "attitude" else 0


def test_live_frames_leave_with_new_samples_capped_and_idle():
    from web.view import LiveView, ViewConfig

    station = GroundStation(StationConfig(ground_estimate=None))
    view = LiveView(station, ViewConfig(server=ServerConfig(port=0, open_browser=False),
                                        scene_hz=60.0, scene_idle_s=0.5),
                    stream=io.StringIO())
    try:
        for period_ms in (20, 10):  # ATTITUDE at 50 and 100 Hz: 50 frames a second each
            source, shown, waits = CountingSource(), [], []
            start = 100.0 + 2.0 * (20 - period_ms)  # after the first loop's last frame
            for tick in range(1000):  # 1 s of station ticks every 1 ms
                now = start + tick * 1e-3
                if tick % period_ms == 0:
                    source.count += 1
                if view._scene_is_due(source, now):
                    view._last_frame = now
                    shown.append(source.count)
                    waits.append(tick % period_ms)  # ms since the newest sample arrived
            # a frame leaves on the tick its sample arrives (no wait for a clock), shows a
            # sample no frame showed before, and at most 60 go out a second
            assert max(waits) == 0 and len(set(shown)) == len(shown)
            assert abs(len(shown) - 50) <= 1
        # no new sample: a frame every scene_idle_s all the same
        idle = [k for k in range(2000) if view._scene_is_due(source, 130.0 + k * 1e-3)
                and not setattr(view, "_last_frame", 130.0 + k * 1e-3)]
        assert len(idle) == 4
    finally:
        view.close()


def test_plots_update_only_those_asked_for():
    from web.plots import PlotPanel
    from web.server import start_server, stop_server

    server = start_server(ServerConfig(port=0, open_browser=False))
    try:
        source = FlightSource(FakeFlight.make())
        panel = PlotPanel(server, source=source)
        before = [h.data[1].copy() for h in panel.handles.values()]
        panel.update(source, source.t_start + 8.0, (0,))
        after = [h.data[1] for h in panel.handles.values()]
        changed = [not np.array_equal(a, b, equal_nan=True)
                   for a, b in zip(before, after, strict=True)]
        assert changed[0] and not any(changed[1:])
        panel.update(source, source.t_start + 8.0)
        assert all(np.isfinite(h.data[1]).any() for h in panel.handles.values())
    finally:
        stop_server(server)


def _expected_body(flight: FakeFlight, cursor: float):
    source = FlightSource(flight)
    att = source.row("attitude", source.t_start + cursor)
    pos = source.row("local_position", source.t_start + cursor)
    return body_pose(att["roll"], att["pitch"], att["yaw"], (pos["x"], pos["y"], pos["z"]))


def test_replay_slider_moves_the_vehicle(browser):
    from web.geometry import tilt_wxyz
    from web.view import ReplayView, ViewConfig

    flight = FakeFlight.make()
    view = ReplayView(flight, ViewConfig(server=ServerConfig(port=0, open_browser=False)),
                      stream=io.StringIO())
    loop = threading.Thread(target=view.run, daemon=True)
    loop.start()
    try:
        page = _open(browser, view.url, frames=0)  # paused: nothing moves until we do
        box = _scene_canvas(page)
        assert np.allclose(view.scene.body.wxyz, _expected_body(flight, 0.0).wxyz)
        assert _wait(lambda: _colours(_pixels(page, box)) > 20, 30)
        # not a measurement: lets the software renderer finish the frame that is the
        # reference (were it unfinished, the check below would pass anyway, never fail)
        time.sleep(0.5)
        first = _pixels(page, box)
        # drag the timeline to its end in the page (keyboard on the slider's thumb)
        thumb = page.get_by_role("slider").first
        thumb.focus()
        thumb.press("End")
        assert _wait(lambda: view.cursor_shown == 10.0), view.cursor_shown
        assert view.controls.timeline.value == 10.0
        end = _expected_body(flight, 10.0)
        assert np.allclose(view.scene.body.wxyz, end.wxyz)
        assert np.allclose(view.scene.body.position, end.position)  # 2 m north, 2 m up
        theta2 = ALIV3.servo_gain_rad_per_us * 250.0
        assert np.allclose(view.scene.rotors[1].wxyz, tilt_wxyz(0.0, theta2))
        assert view.scene.setpoint.visible
        assert _wait(lambda: np.abs(_pixels(page, box) - first).mean() > 0.5, 20), \
            "the page did not change"
        time.sleep(0.5)  # the screenshot for people to look at: the frame finished
        _pixels(page, box, SCREENSHOTS / "replay.png")
        # the server's handle moves it too; plots follow the same cursor
        view.controls.timeline.value = 5.0
        assert _wait(lambda: view.cursor_shown == 5.0)
        assert np.allclose(view.scene.body.wxyz, _expected_body(flight, 5.0).wxyz)
        motors = view.layout.plots.handles["Motors (us)"]  # the cursor line there
        assert _wait(lambda: list(motors.data[0][motors.data[-1] == 1.0]) == [5.0])
        # the path from above marks the vehicle at the cursor: 1 m north at 5 s
        assert _wait(lambda: page.get_attribute("#aliv-path-cursor", "data-north") == "1.0")
        # the field picker, from the page: local_position's z joins the plots, on the cursor
        page.get_by_label("topic").click()
        page.get_by_role("option", name="local_position").click()
        page.get_by_label("field", exact=True).click()
        page.get_by_role("option", name="z", exact=True).click()
        page.get_by_role("button", name="Add plot").click()
        title = "local_position.z (m)"
        page.wait_for_function("(t) => Array.from(document.querySelectorAll('.u-title'))"
                               ".some(e => e.textContent === t)", arg=title, timeout=30_000,
                               polling=100)
        added = view.timeline.handles[title]
        assert list(added.data[0][added.data[-1] == 1.0]) == [5.0]
        assert np.nanmin(added.data[1]) == -2.0  # z from -1 to -2 m: the whole flight
        # play, at 10x, from the page's button
        view.controls.speed.value = "10x"
        assert view.clock.speed == 10.0
        drawn: list[float] = []  # every cursor the view drew, not what a poll happened to see
        draw = view.draw

        def drawing(cursor_s: float, **kwargs) -> None:
            drawn.append(cursor_s)
            draw(cursor_s, **kwargs)

        view.draw = drawing
        page.get_by_role("button", name="Play").click()
        assert _wait(lambda: not view.clock.playing and view.cursor_shown == 10.0
                     and any(5.0 < c < 10.0 for c in drawn)), drawn
        assert drawn == sorted(drawn)  # forward, through the frames between
        page.close()
    finally:
        view.close()
        loop.join(5)
    assert not loop.is_alive()


def _plot_area(page, title: str) -> dict:
    """The drawing area of the chart titled ``title``, CSS pixels: uPlot's ``.u-over`` (whose
    width viser leaves at 0) to the canvas's right edge less the 12 px of right padding."""
    return page.evaluate("""(title) => {
        const u = Array.from(document.querySelectorAll('.uplot'))
            .find(p => p.querySelector('.u-title').textContent === title);
        const r = u.querySelector('.u-over').getBoundingClientRect();
        const c = u.querySelector('canvas').getBoundingClientRect();
        return {x: r.x, y: r.y, width: c.right - 12 - r.x, height: r.height};
    }""", title)


def _clip(page, box: dict) -> np.ndarray:
    """The pixels of ``box`` only (a screenshot of that clip: cheaper than the page's)."""
    from PIL import Image

    png = page.screenshot(clip={k: box[k] for k in ("x", "y", "width", "height")})
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def _columns_of(pixels: np.ndarray, rgb: tuple[int, int, int], tol: int = 40,
                min_rows: int = 1) -> np.ndarray:
    """The x of the pixel columns with at least ``min_rows`` pixels of about that colour."""
    near = (np.abs(pixels - np.array(rgb)).max(axis=2) <= tol).sum(axis=0)
    return np.flatnonzero(near >= min_rows)


def test_replay_of_a_real_flight_spans_it_and_seeks(browser, flights):
    """``aliv replay quadrotor_local.ulg`` (its view, in this process): every plot shows the
    whole 92 s flight as the page opens, and seeking to 50 s from the page moves the cursor
    line of each plot there and the vehicle to where it was at 50 s."""
    from replay.formats.reader import open_log
    from web.timeline import CURSOR_COLOR
    from web.view import ReplayView, ViewConfig

    flight = open_log(flights / "ulog" / "quadrotor_local.ulg")
    args = argparse.Namespace(airframe=None)
    view = ReplayView(flight, ViewConfig(server=ServerConfig(port=0, open_browser=False),
                                         model=vehicle_model(flight, args)),
                      stream=io.StringIO())
    loop = threading.Thread(target=view.run, daemon=True)
    loop.start()
    try:
        duration = view.source.duration_s
        assert 90 < duration < 95
        assert view.title == "quadrotor PX4_FMU_V6C"  # not "ALIV3"
        titles = list(view.timeline.handles)
        page = browser.new_page()  # no latency probe: nothing here is timed
        page.goto(view.url)
        # polled on a timer: the default (each animation frame) waits on the software 3D
        page.wait_for_function(f"document.querySelectorAll('.uplot').length >= {len(titles) + 1}",
                               timeout=30_000, polling=100)
        page.wait_for_selector("#aliv-sample", timeout=30_000)
        assert "quadrotor PX4_FMU_V6C" in page.inner_text("#aliv-status")
        cursor_rgb = tuple(int(CURSOR_COLOR[i:i + 2], 16) for i in (1, 3, 5))
        box = _plot_area(page, "Motors (us)")
        motor_rgbs = [tuple(int(c[i:i + 2], 16) for i in (1, 3, 5)) for c in MOTOR_COLORS]

        def motor_columns() -> np.ndarray:
            pixels = _clip(page, box)
            return np.unique(np.concatenate([_columns_of(pixels, rgb) for rgb in motor_rgbs]))

        def cursor_x() -> float | None:
            pixels = _clip(page, box)
            cols = _columns_of(pixels, cursor_rgb, 30, min_rows=int(0.8 * box["height"]))
            return float(cols.mean()) / box["width"] if len(cols) else None

        # the motors' traces from the first seconds to the last (the whole flight, not 20 s)
        assert _wait(lambda: len(motor_columns()) > 0.9 * box["width"]), len(motor_columns())
        trace = motor_columns()
        assert trace.min() < 0.05 * box["width"] and trace.max() > 0.95 * box["width"]
        _pixels(page, {"x": 0, "y": 0, "width": 1400, "height": 900},
                SCREENSHOTS / "replay_opened.png")
        assert cursor_x() is None or cursor_x() < 0.02  # at the start (0.07 s), on the axis
        # seek from the page: type 50 in the timeline's box
        box_input = page.locator("input.mantine-NumberInput-input").first
        box_input.fill("50")
        box_input.press("Enter")
        assert _wait(lambda: view.cursor_shown == 50.0), view.cursor_shown
        want = 50.0 / duration
        assert _wait(lambda: (c := cursor_x()) is not None and abs(c - want) < 0.02), \
            (cursor_x(), want)
        for title in titles[1:]:  # the same in every plot
            box = _plot_area(page, title)
            assert _wait(lambda: (c := cursor_x()) is not None and abs(c - want) < 0.02), title
        pos = view.source.row("local_position", view.source.t_start + 50.0)
        assert np.allclose(view.scene.body.position,
                           ned_to_viser((pos["x"], pos["y"], pos["z"])), atol=1e-6)
        shown = float(page.inner_text("#aliv-sample").split("=")[1].split()[0])
        assert 49.8 < shown <= 50.0  # the attitude sample at or before 50 s, on the page
        _pixels(page, {"x": 0, "y": 0, "width": 1400, "height": 900},
                SCREENSHOTS / "replay_50s.png")
        page.close()
    finally:
        view.close()
        loop.join(5)
    assert not loop.is_alive()
