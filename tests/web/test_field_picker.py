"""The field picker (web/field_picker.py) and the flight path from above (web/flight_path.py),
in the replay and the live view.

Server side only: what viser would send (the handles' data, scales, options and HTML). The
page itself: ``test_replay_slider_moves_the_vehicle`` in test_web.py adds a plot from the
browser and watches the path's cursor.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

from flightdata.mavlink.dialect import mavlink
from tests.helpers import FakeClock, FakeFlight, encoder, frame, heartbeat, offline_station
from web.field_picker import NO_PLOT, flight_fields, sample_gap_s
from web.flight_path import CURSOR_ELEMENT_ID, flight_path, to_metres
from web.server import ServerConfig
from web.view import LiveView, ReplayView, ViewConfig

T0 = 1.7e9
CONFIG = ViewConfig(server=ServerConfig(port=0, open_browser=False))


def _flight() -> FakeFlight:
    """FakeFlight's 10 s with a battery at 1 Hz, a text column and a column of NaN only."""
    flight = FakeFlight.make(t0=T0)
    t = T0 + np.arange(0.0, 10.5, 1.0)
    flight.topics["sys_status"] = {"t": t, "t_boot_s": t - T0, "sysid": np.ones(len(t)),
                                   "battery_voltage_v": 16.0 - 0.1 * (t - T0),
                                   "battery_current_a": np.full(len(t), np.nan)}
    flight.topics["status"] = {"t": t, "t_boot_s": t - T0, "sysid": np.ones(len(t)),
                               "armed": np.ones(len(t)),
                               "mode": np.array(["POSCTL"] * len(t), dtype=object)}
    return flight


def _cursor_x(handle) -> list[float]:
    x, line = handle.data[0], handle.data[-1]
    return list(x[line == 1.0])


def test_the_picker_lists_numeric_fields_and_adds_a_plot_on_the_timeline():
    view = ReplayView(_flight(), CONFIG, stream=io.StringIO())
    try:
        picker, timeline = view.picker, view.timeline
        assert picker.fields == flight_fields(view.source.topics)
        assert picker.fields["local_position"] == ("t_boot_s", "sysid", "x", "y", "z")
        assert picker.fields["status"] == ("t_boot_s", "sysid", "armed")  # no text "mode"
        assert picker.fields["sys_status"] == ("t_boot_s", "sysid", "battery_voltage_v")
        picker.topic.value = "sys_status"  # as the page's dropdown does: its fields follow
        assert picker.field.options == picker.fields["sys_status"]
        view.draw(4.0)
        picker.request_add("sys_status", "battery_voltage_v")
        view.apply_field_requests()
        title = "sys_status.battery_voltage_v (V)"
        added = timeline.handles[title]
        motors = timeline.handles["Motors (us)"]
        # the same seconds and the same cursor as the fixed plots
        assert np.array_equal(added.data[0], motors.data[0])
        assert added.scales["x"] == motors.scales["x"] and _cursor_x(added) == [4.0]
        assert added.axes[1]["label"] == "V"
        volts = added.data[1]
        assert np.isfinite(volts).all()  # 1 Hz held between samples (3 intervals)
        assert volts[0] == 16.0 and math.isclose(np.nanmin(volts), 15.0)
        assert timeline.added_folder.visible and picker.added.options == (title,)
        assert picker.remove_button.visible
        view.draw(7.5)
        assert _cursor_x(added) == [7.5]
        timeline.set_range(2.0, 4.0)  # the zoom: resampled there too
        assert added.scales["x"]["range"] == (2.0, 4.0)
        assert np.allclose((np.nanmin(added.data[1]), np.nanmax(added.data[1])), (15.6, 15.8))
        picker.request_add("sys_status", "battery_voltage_v")  # twice: one plot
        picker.request_add("local_position", "z")
        view.apply_field_requests()
        assert timeline.added == [title, "local_position.z (m)"]
        picker.request_remove(title)
        view.apply_field_requests()
        assert title not in timeline.handles and timeline.added == ["local_position.z (m)"]
        picker.request_remove("local_position.z (m)")
        view.apply_field_requests()
        assert not timeline.added_folder.visible and picker.added.options == (NO_PLOT,)
        assert "Motors (us)" in timeline.handles  # the fixed plots stay
    finally:
        view.close()
    assert sample_gap_s(np.array([0.0, 0.02, 0.04])) == 0.5
    assert sample_gap_s(T0 + np.arange(0.0, 5.0, 1.0)) == 3.0


def test_the_path_from_above_from_local_position_else_gnss():
    flight = _flight()
    path = flight_path(flight.topics)
    local = flight.topics["local_position"]
    assert path.source == "local_position" and path.home == (0.0, 0.0)
    assert np.array_equal(path.north, local["x"]) and np.array_equal(path.east, local["y"])
    assert path.at(T0 + 5.0) == (1.0, pytest.approx(0.0, abs=1e-9))
    assert path.at(T0 - 1.0) is None
    # no local position: GNSS latitude and longitude in metres about the first fix; rows
    # without a fix (a receiver reports 0, 0 there) left out
    t = T0 + np.arange(4.0)
    gps = {"t": t, "lat_deg": np.array([0.0, 47.0, 47.0001, 47.0001]),
           "lon_deg": np.array([0.0, 8.0, 8.0, 8.0002]), "fix_type": np.array([0, 3, 3, 3.0])}
    path = flight_path({"gps": gps})
    assert path.origin == (47.0, 8.0) and path.home == (0.0, 0.0) and len(path.t) == 3
    assert path.north[1] == pytest.approx(11.12, abs=0.01)  # 1e-4 deg of latitude
    assert path.east[2] == pytest.approx(0.0002 * 111_195 * math.cos(math.radians(47)), 1e-6)
    truth = {"t": t, "lat_deg": np.full(4, 10.0), "lon_deg": np.full(4, 20.0)}
    assert flight_path({"gps": gps, "truth": truth}).source.startswith("truth")
    assert flight_path({"attitude": flight.topics["attitude"]}) is None
    assert to_metres(np.array([47.0]), np.array([8.0]), (47.0, 8.0))[0][0] == 0.0
    # the replay draws it, the vehicle at the cursor
    view = ReplayView(flight, CONFIG, stream=io.StringIO())
    try:
        view.draw(5.0)
        page = view.path_panel.handle.content
        assert f'id="{CURSOR_ELEMENT_ID}" data-north="1.0" data-east="0.0"' in page
        assert "<polyline" in page and "home" in page and "from local_position" in page
        view.draw(10.0)
        assert 'data-north="2.0"' in view.path_panel.handle.content
    finally:
        view.close()


def test_the_live_picker_offers_what_the_station_holds_and_the_panel_the_pilots_figures():
    clock = FakeClock()
    station, _ = offline_station(clock, ground_estimate=None)
    view = LiveView(station, CONFIG, stream=io.StringIO())
    try:
        mav = encoder()
        for k in range(30):  # 3 s of a vehicle at 10 Hz, its battery at 1 Hz
            msgs = [mavlink.MAVLink_attitude_message(1000 + 100 * k, 0.1, 0.0, 0.0, 0, 0, 0),
                    mavlink.MAVLink_local_position_ned_message(1000 + 100 * k, 0.1 * k, 0.0,
                                                               -2.0, 0, 0, 0)]
            if k % 10 == 0:
                msgs += [heartbeat(armed=True), mavlink.MAVLink_sys_status_message(
                    0, 0, 0, 250, 15_800 - k, 1_000, 80, 0, 0, 0, 0, 0, 0)]
            station.ingest(b"".join(frame(mav, m) for m in msgs), clock())
            clock.advance(0.1)
        source = view._vehicle()
        t_now = clock() * 1e-9
        view._pick_fields(source, t_now)
        fields = view.picker.fields
        assert {"attitude", "local_position", "sys_status", "status"} <= set(fields)
        assert "battery_remaining_pct" in fields["sys_status"]
        assert "mode" not in fields["status"]  # text
        view.picker.request_add("sys_status", "battery_voltage_v")
        view._pick_fields(source, t_now)
        plots = view.layout.plots
        assert plots.added == ["sys_status.battery_voltage_v (V)"]
        assert view._plot_count == len(plots.plots) == 8
        plots.update(source, t_now)
        volts = plots.handles["sys_status.battery_voltage_v (V)"].data[1]
        assert np.nanmax(volts) == pytest.approx(15.8)  # held across its 1 s gaps
        assert np.isfinite(volts[-25:]).all()
        view._show_path(source, t_now)
        assert 'data-north="2.9"' in view.path_panel.handle.content  # now, 2.9 m north
        status = view.status(station)
        assert status.pilot == ("battery 15.8 V 80%", "GPS -", "alt 2.0 m")
        view.layout.panel.show(status)
        assert 'id="aliv-pilot"' in view.layout.panel.status_html.content
    finally:
        view.close()
        station.close()
