"""The replay as a timeline (web/timeline.py, web/events.py) and the vehicle as flown.

Server side only: what viser would send (the handles' data and scales) and the scene's poses.
The page itself is in test_web.py (``test_replay_of_a_real_flight_spans_it_and_seeks``).
"""

from __future__ import annotations

import argparse
import io
import math

import numpy as np

from aliv.commands.replay import vehicle_model
from tests.helpers import FakeFlight
from web.events import (
    describe_vehicle,
    first_armed_s,
    flies_aliv3,
    flight_events,
    motor_channels,
)
from web.geometry import VehicleModel, rotor_state
from web.live_panel import render_sample
from web.server import ServerConfig
from web.timeline import CURSOR_COLOR, insert_cursor, range_grid
from web.view import ReplayView, ViewConfig

T0 = 1.7e9


def _status(times, armed, modes) -> dict:
    t = T0 + np.asarray(times, dtype=float)
    return {"t": t, "armed": np.asarray(armed, dtype=float),
            "mode": np.asarray(modes, dtype=object)}


def _armed_flight(arm_at: float = 3.0) -> FakeFlight:
    """FakeFlight's 10 s, disarmed until ``arm_at``, then a mode change, a warning and a
    failsafe (with a terminal colour code, as PX4 sends some)."""
    flight = FakeFlight.make(t0=T0)
    flight.topics["status"] = _status([0, 1, arm_at, 6, 9], [0, 0, 1, 1, 0],
                                      ["MANUAL", "MANUAL", "MANUAL", "POSCTL", "POSCTL"])
    flight.messages = [(T0 + 4.0, "WARNING", "\x1b[33mLow battery\x1b[0m"),
                       (T0 + 5.0, "CRITICAL", "[failsafe] Failsafe activated"),
                       (T0 + 2.0, "INFO", "[commander] Takeoff detected")]
    return flight


def _view(flight, **config) -> ReplayView:
    return ReplayView(flight, ViewConfig(server=ServerConfig(port=0, open_browser=False),
                                         **config), stream=io.StringIO())


def test_events_are_arming_modes_messages_warnings_and_failsafes():
    flight = _armed_flight()
    events = flight_events(flight.topics, flight.messages, T0)
    assert [(e.t_s, e.kind, e.text) for e in events] == [
        (0.0, "mode", "mode MANUAL"),
        (2.0, "message", "INFO: [commander] Takeoff detected"),
        (3.0, "arming", "armed"),
        (4.0, "warning", "WARNING: Low battery"),
        (5.0, "failsafe", "CRITICAL: [failsafe] Failsafe activated"),
        (6.0, "mode", "mode POSCTL"),
        (9.0, "arming", "disarmed"),
    ]
    assert first_armed_s(events, 10.0) == 3.0
    assert first_armed_s(events[:2], 10.0) == 0.0  # never armed: the start


def test_the_vehicle_is_named_as_the_log_names_it():
    cube = {"autopilot": "PX4", "firmware": "v1.11.2-dev", "hardware": "CUBEORANGE",
            "vehicle_type": "VTOL_TILTROTOR", "output_names": "raw channels servo1..16 only"}
    assert describe_vehicle(cube, flies_aliv3(cube)) == ("vtol tiltrotor CUBEORANGE",
                                                         "PX4 v1.11.2-dev")
    aliv3 = {**cube, "output_names": "m1..s_theta4 from channels 1-8"}
    assert describe_vehicle(aliv3, flies_aliv3(aliv3))[0] == "ALIV3 CUBEORANGE"
    assert describe_vehicle({}, False) == ("vehicle", "firmware not in the log")
    px4 = {f"PWM_MAIN_FUNC{n}": f for n, f in enumerate((0, 103, 101, 102, 104), start=1)}
    assert motor_channels(px4) == ("servo3", "servo4", "servo2", "servo5")
    assert motor_channels({"PWM_MAIN_FUNC1": 101}) is None


def test_a_log_that_is_not_an_aliv3_flies_a_generic_quadrotor():
    flight = FakeFlight.make()
    flight.vehicle = {"vehicle_type": "QUADROTOR", "output_names": "raw channels only"}
    flight.parameters = {f"PWM_MAIN_FUNC{n}": 100 + n for n in range(1, 5)}
    model = vehicle_model(flight, argparse.Namespace(airframe=None))
    assert not model.tilting and model.motor_columns == ("servo1", "servo2", "servo3", "servo4")
    # quad x: motor 1 front right, 2 back left (FRD), all at one arm from the centre
    r = model.rotor_positions_frd
    assert np.allclose(np.linalg.norm(r, axis=1), model.arm_m)
    assert r[0][0] > 0 < r[0][1] and r[1][0] < 0 > r[1][1]
    state = rotor_state(model, {"servo1": 1500.0, "servo2": 1500.0, "servo3": 1500.0,
                                "servo4": 900.0, "s_theta2": 1900.0})
    assert state.thrust_n[0] > 0 and state.thrust_n[3] == 0.0  # 900 us: stopped
    assert state.tilt_theta == (0.0,) * 4  # no servos on a generic quadrotor
    flight.vehicle["output_names"] = "m1..s_theta4 from channels 1-8"
    assert vehicle_model(flight, argparse.Namespace(airframe=None)).tilting


def test_the_cursor_is_a_vertical_line_between_held_samples():
    x = range_grid(0.0, 10.0, 11)
    y = x * 2.0
    xs, ys, line = insert_cursor(x, [y], 4.5)
    i = int(np.flatnonzero(line == 0.0)[0])
    assert xs[i] == xs[i + 1] == 4.5 and line[i + 1] == 1.0
    assert np.isnan(np.delete(line, [i, i + 1])).all()
    assert ys[i] == ys[i + 1] == 8.0  # held: the sample at 4 s
    assert np.all(np.diff(xs) >= 0)  # uPlot needs x in order
    xs, ys, line = insert_cursor(x, [y], 12.0)  # outside the range: no line
    assert len(xs) == 11 and np.isnan(line).all()


def test_plots_span_the_whole_flight_and_the_cursor_moves_in_every_plot():
    view = _view(_armed_flight())
    try:
        plots = view.timeline
        assert set(plots.handles) >= {"Motors (us)", "Servos (us)", "Roll (deg)",
                                      "Altitude (m)"}
        for handle in (*plots.handles.values(), plots.events_handle):
            x = handle.data[0]
            assert x[0] == 0.0 and math.isclose(x[-1], 10.0)
            assert handle.scales["x"]["range"] == (0.0, 10.0)
            assert handle.series[-1]["stroke"] == CURSOR_COLOR
        motors = plots.handles["Motors (us)"].data
        assert np.isfinite(motors[1]).sum() >= 790  # the whole 10 s, not a 20 s window
        view.draw(7.25)
        for handle in (*plots.handles.values(), plots.events_handle):
            x, line = handle.data[0], handle.data[-1]
            assert list(x[line == 0.0]) == [7.25] and list(x[line == 1.0]) == [7.25]
        assert "mode POSCTL" in plots.events_html.content.split("font-weight:bold")[1]
        # the zoom: every plot at once, resampled there, the cursor kept
        plots.set_range(2.0, 4.0)
        for handle in plots.handles.values():
            assert handle.scales["x"]["range"] == (2.0, 4.0)
            assert handle.data[0][0] == 2.0 and handle.data[0][-1] == 4.0
            assert np.isnan(handle.data[-1]).all()  # 7.25 s is outside it
        m1 = plots.handles["Motors (us)"].data[1]
        assert np.nanmin(m1) >= 1100.0 + 200 * 0.2 - 1 and np.nanmax(m1) <= 1100 + 200 * 0.4 + 1
        plots.set_range(0.0, 10.0)
        assert plots.handles["Roll (deg)"].scales["x"]["range"] == (0.0, 10.0)
    finally:
        view.close()


def test_the_cursor_starts_where_the_vehicle_first_arms_and_is_drawn_at_once():
    flight = _armed_flight(arm_at=3.0)
    view = _view(flight)
    try:
        assert view.clock.position() == 3.0 and view.cursor_shown == 3.0
        assert view.controls.timeline.value == 3.0
        att = view.source.row("attitude", T0 + 3.0)
        from web.geometry import body_pose

        assert np.allclose(view.scene.body.wxyz,
                           body_pose(att["roll"], att["pitch"], att["yaw"]).wxyz)
        x, line = view.timeline.handles["Roll (deg)"].data[0], \
            view.timeline.handles["Roll (deg)"].data[-1]
        assert list(x[line == 1.0]) == [3.0]
        assert "servos" in view.layout.panel.sample_html.content  # the ALIV3's angles
    finally:
        view.close()


def test_the_panel_gives_the_servo_angles():
    html = render_sample(T0 + 1.0, T0, sent=T0, servos_deg={"phi2": 3.0, "theta2": -12.5,
                                                            "phi4": 0.0, "theta4": 1.25})
    assert "&theta;2 -12.5&deg;" in html and "&phi;2  +3.0&deg;" in html
    assert "servos" not in render_sample(T0, T0, sent=T0)


def test_a_log_of_one_instant_still_opens():
    t = np.array([T0])
    flight = FakeFlight({"attitude": {"t": t, "roll": t * 0, "pitch": t * 0, "yaw": t * 0}},
                        0.0)
    view = _view(flight, model=VehicleModel.generic_quad())
    try:
        assert view.clock.duration_s == 0.0 and view.cursor_shown == 0.0
        assert np.isfinite(view.scene.body.wxyz).all()
    finally:
        view.close()


def test_the_live_view_lists_arming_mode_changes_and_what_the_vehicle_said():
    from groundstation.station import GroundStation, StationConfig, VehicleMessage
    from web.live_panel import Status
    from web.view import LiveView

    station = GroundStation(StationConfig(ground_estimate=None))
    view = LiveView(station, ViewConfig(server=ServerConfig(port=0, open_browser=False)),
                    stream=io.StringIO())
    try:
        for t, armed, mode in ((1.0, False, "HOLD"), (2.0, False, "HOLD"), (3.0, True, "HOLD"),
                               (4.0, True, "OFFBOARD"), (9.0, False, "OFFBOARD")):
            view._note_events(Status(vehicle="system 1", armed=armed, mode=mode), t)
        assert [(e.t_s, e.text) for e in view.events] == [
            (1.0, "mode HOLD"), (3.0, "armed"), (4.0, "mode OFFBOARD"), (9.0, "disarmed")]
        assert "disarmed" in view._events_html.content.split("font-weight:bold")[1]
        # a PX4 event as text (the station read it with PX4's definitions), seconds later
        station._said(VehicleMessage(station.started_t + 12.0, 1, 1, "ERROR",
                                     "Vehicle is in safety configuration", "event"))
        view._note_events(Status(vehicle="system 1", armed=False, mode="OFFBOARD"), 12.5)
        said = view.events[-1]
        assert abs(said.t_s - 12.0) < 1e-6
        assert (said.kind, said.text) == ("warning", "ERROR: Vehicle is in safety configuration")
        assert "safety configuration" in view._events_html.content
        view._note_events(Status(vehicle="system 1", armed=False, mode="OFFBOARD"), 13.0)
        assert len(view.events) == 5  # shown once
    finally:
        view.close()
