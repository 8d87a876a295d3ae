"""The browser view: a viser app with the 3D vehicle, the time plots and the status panel.

* :class:`LiveView` follows a live :class:`~groundstation.station.GroundStation`. It is the
  ``View`` of ``aliv monitor`` and ``aliv demo``: its :meth:`LiveView.update` runs in the
  station's thread after every poll (``station.run(on_tick=view.update)``), where the ring
  buffers can be read without locks, and does work only when a throttle is due.
* :class:`ReplayView` shows a replayed log (``aliv replay``) at a cursor that plays, pauses,
  changes speed and steps (:mod:`web.playback`, :mod:`web.replay_controls`); its plots are a
  timeline over the whole flight (or the range zoomed to) with the cursor drawn in each, and
  an events strip (:mod:`web.timeline`, :mod:`web.events`); the 3D is drawn at the cursor.
  The cursor starts where the vehicle first arms.

Both views draw the vehicle at a readable size with the cameras following it (a toggle:
:class:`~web.scene.CameraFollow`), and an ALIV3's servo angles in the panel; both have the
field picker (:mod:`web.field_picker`: a plot of any numeric field, the replay's on its
timeline and cursor, the live one's on its window) and the path from above
(:mod:`web.flight_path`: the replay's whole path with the cursor's point, live what the ring
buffers hold with the newest point). Live, the panel gives the battery, GPS and altitude.

Rates: the 3D at up to ``scene_hz`` (the pose is small: a few numbers per node), live as each
new attitude sample arrives; the plots at ``plot_hz`` (each update sends whole windows; live,
one plot at a time in turn, so that the updates do not come in bursts); the status at
``status_hz``, the trail at ``trail_hz``. viser batches what is queued about every 1/60 s
and keeps only the newest value of a property when a client falls behind, so a slow browser
skips frames instead of lagging.
Both views are read-only: they are never given the link.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np
import viser

from flightdata.flight import FlightLike
from web.events import Event, describe_vehicle, first_armed_s, flies_aliv3, flight_events
from web.field_picker import (
    FieldPicker,
    FieldPlots,
    FieldRequest,
    carry_out,
    flight_fields,
    live_fields,
    sample_gap_s,
)
from web.flight_path import FlightPath, FlightPathPanel, flight_path
from web.frames import attitude_wxyz, ned_to_viser
from web.geometry import NodePose, VehicleModel, body_pose, rotor_state, servo_angles_deg
from web.live_panel import LivePanel, Status
from web.live_station import LiveStation
from web.pilot import pilot_figures
from web.playback import PlaybackClock, PlaybackConfig
from web.plots import PlotConfig, PlotPanel, nice_step
from web.replay_controls import ReplayControls
from web.scene import CameraFollow, SceneConfig, SceneFrame, VehicleScene
from web.server import (
    ServerConfig,
    announce,
    open_in_browser,
    server_url,
    start_server,
    stop_server,
)
from web.sources import DataSource, FlightSource, LiveSource
from web.timeline import TimelineConfig, TimelinePlots, render_events


@dataclass(frozen=True)
class ViewConfig:
    server: ServerConfig = field(default_factory=ServerConfig)
    model: VehicleModel = field(default_factory=VehicleModel)
    scene: SceneConfig = field(default_factory=SceneConfig)
    plots: PlotConfig = field(default_factory=PlotConfig)
    #: At most this many 3D frames a second. Live, a frame goes out on the station tick a new
    #: attitude sample arrives on, if the last frame is at least 1/scene_hz old (else that
    #: sample is skipped: a newer one comes), so a sample never waits for a clock; the vehicle
    #: streams ATTITUDE at 50 Hz (PX4) and each of its samples is shown. Without new samples,
    #: a frame every ``scene_idle_s``.
    scene_hz: float = 60.0
    scene_idle_s: float = 0.5
    plot_hz: float = 10.0
    #: The cameras follow the vehicle at most this often (each move is two messages to each
    #: browser; the vehicle moves little in a tenth of a second).
    follow_hz: float = 10.0
    timeline: TimelineConfig = field(default_factory=TimelineConfig)
    #: The live events list keeps the newest this many.
    live_events: int = 50
    status_hz: float = 4.0
    trail_hz: float = 4.0
    trail_s: float = 30.0
    #: The trail is the mean position over bins this long: the estimate's altitude noise
    #: (tenths of a metre at 30 Hz from a barometer) would draw a zigzag, not a path.
    trail_bin_s: float = 0.25
    #: Live, the flight path shows this much of the past (what the ring buffers still hold
    #: of it: about two minutes of LOCAL_POSITION_NED at 30 Hz).
    path_s: float = 600.0
    #: A setpoint older than this (relative to the attitude shown) draws no ghost.
    setpoint_max_age_s: float = 1.0
    plots_width_px: int = 480
    panel_width_px: int = 300
    playback: PlaybackConfig = field(default_factory=PlaybackConfig)


class Throttle:
    """Due at most every ``period``; keeps its phase (no drift) unless it fell behind."""

    def __init__(self, hz: float) -> None:
        self.period = 1.0 / hz
        self._next = -math.inf

    def due(self, now: float) -> bool:
        if now < self._next:
            return False
        self._next = (self._next + self.period if now - self._next < self.period
                      else now + self.period)
        return True


def _finite(row: dict[str, Any] | None, *names: str) -> dict[str, Any] | None:
    """``row`` if it has finite values in all ``names``, else None."""
    if row is None or not all(math.isfinite(row.get(n, math.nan)) for n in names):
        return None
    return row


def scene_frame(source: DataSource, t: float, config: ViewConfig,
                with_trail: bool) -> tuple[SceneFrame, float]:
    """The 3D picture at time ``t``, and the time stamp of the attitude sample it shows
    (NaN: none yet)."""
    euler = ("roll", "pitch", "yaw")
    # a log or link without ATTITUDE: the ground station's own estimate
    att = (_finite(source.row("attitude", t), *euler)
           or _finite(source.row("ground_estimate_full", t), *euler))
    pos = _finite(source.row("local_position", t), "x", "y", "z")
    position = (pos["x"], pos["y"], pos["z"]) if pos else (0.0, 0.0, 0.0)
    body: NodePose | None = None
    t_sample = math.nan
    ghost = None
    if att is not None:
        body = body_pose(att["roll"], att["pitch"], att["yaw"], position)
        t_sample = float(att["t"])
        sp = _finite(source.row("attitude_setpoint", t), *euler)
        if sp is not None and abs(t_sample - sp["t"]) <= config.setpoint_max_age_s:
            ghost = attitude_wxyz(sp["roll"], sp["pitch"], sp["yaw"])
    trail = None
    if with_trail:
        cols = source.columns("local_position", t - config.trail_s, t)
        if cols is not None and len(cols["t"]):
            xyz = np.stack([cols["x"], cols["y"], cols["z"]], axis=1)
            trail = ned_to_viser(bin_means(cols["t"], xyz, config.trail_bin_s))
    rotors = rotor_state(config.model, source.row("actuator_outputs", t))
    return SceneFrame(body, rotors, ghost, trail), t_sample


def bin_means(t: np.ndarray, values: np.ndarray, bin_s: float) -> np.ndarray:
    """The mean of the finite rows of ``values`` in each ``bin_s`` interval of ``t``
    (anchored to multiples of ``bin_s``, so that bins do not move as the window does)."""
    keep = np.isfinite(values).all(axis=1) & np.isfinite(t)
    t, values = t[keep], values[keep]
    if len(t) == 0:
        return values
    bins = np.floor(t / bin_s)
    starts = np.r_[0, np.flatnonzero(np.diff(bins)) + 1]
    counts = np.diff(np.r_[starts, len(t)])
    return np.add.reduceat(values, starts, axis=0) / counts[:, None]


class _Layout:
    """The viser server and the parts every view has: status panel, 3D scene, plots, and the
    camera's "follow" toggle."""

    def __init__(self, config: ViewConfig, stream: TextIO, what: str,
                 make_plots: Callable[[viser.ViserServer], Any]) -> None:
        self.config = config
        self.server = start_server(config.server)
        try:
            self.url = server_url(self.server, config.server.host)
            gui = self.server.gui
            main = gui.main_panel
            main.dock_left()
            main.set_width(config.panel_width_px)
            self.panel = LivePanel(self.server)
            self.follow_box = gui.add_checkbox("camera follows the vehicle", True)
            self.scene = VehicleScene(self.server, config.model, config.scene)
            self.camera = CameraFollow(self.server, config.scene.follow_step_m)
            self.follow_box.on_update(self._toggle_follow)
            plots = gui.add_panel()
            with plots.add_tab("Plots", viser.Icon.CHART_LINE):
                self.plots = make_plots(self.server)
            plots.dock_right()
            plots.set_width(config.plots_width_px)
        except BaseException:
            stop_server(self.server)
            raise
        announce(self.url, stream, what)
        if config.server.open_browser:
            open_in_browser(self.url)

    def _toggle_follow(self, _: viser.GuiEvent) -> None:
        self.camera.enabled = bool(self.follow_box.value)

    def servos_deg(self, frame: SceneFrame) -> dict[str, float] | None:
        """The servo angles the frame draws (an ALIV3), else None."""
        return servo_angles_deg(frame.rotors) if self.config.model.tilting else None

    def close(self) -> None:
        stop_server(self.server)


class LiveView:
    """The live view of a ground station (``station.run(on_tick=view.update)``)."""

    def __init__(self, station: LiveStation, config: ViewConfig | None = None,
                 stream: TextIO | None = None, what: str = "aliv view") -> None:
        self.config = config or ViewConfig()
        self.station = station
        self.events: list[Event] = []  # arming and mode changes seen, oldest first
        self._events_html: viser.GuiHtmlHandle | None = None
        self._last_state: tuple[bool | None, str | None] = (None, None)
        self.layout = _Layout(self.config, stream or sys.stdout, what, self._make_plots)
        self.server = self.layout.server
        self.url = self.layout.url
        self.scene = self.layout.scene
        self.sysid: int | None = None
        self._source: LiveSource | None = None
        cfg = self.config
        # live, the plots are redrawn one at a time, in turn (each at plot_hz): seven whole
        # windows at once are a burst that delays the 3D frames behind it, in the server and
        # in the browsers
        self._plot_count = len(self.layout.plots.plots)
        self._next_plot = 0
        self._scene_due = Throttle(cfg.scene_hz)
        self._plot_due = Throttle(cfg.plot_hz * max(self._plot_count, 1))
        self._status_due, self._trail_due = Throttle(cfg.status_hz), Throttle(cfg.trail_hz)
        self._follow_due = Throttle(cfg.follow_hz)
        self.frames = 0  # 3D frames sent
        self.update_cpu_s = 0.0  # thread CPU time spent in update(): the view's own cost
        self._attitude_samples = -1  # the attitude sample count at the last frame
        self._said = 0  # the station's vehicle messages shown in the events strip
        self._last_frame = -math.inf  # time.monotonic() of the last frame
        with self.server.gui.add_folder("flight path"):
            self.path_panel = FlightPathPanel(self.server, empty="no position yet")
        # live, home is the first point seen and GNSS metres are about the first fix seen:
        # the ring buffers' window moves on, the picture must not
        self._home: tuple[float, float] | None = None
        self._origin: tuple[float, float] | None = None

    def _make_plots(self, server: viser.ViserServer) -> PlotPanel:
        plots = PlotPanel(server, self.config.plots, None)
        # under the plots, what happened: live, the arming and mode changes and what the
        # vehicle said (its STATUSTEXTs and PX4's events, as text)
        self._events_html = server.gui.add_html(render_events((), None))
        self.picker = FieldPicker(server, {})
        return plots

    def _pick_fields(self, source: LiveSource, t_now: float) -> None:
        """The topics the station holds, for the picker; and the plots asked for."""
        self.picker.set_fields(live_fields(self.station, source.sysid))

        def gap_s(topic: str) -> float:
            cols = source.columns(topic, t_now - 30.0, t_now)
            return sample_gap_s(cols["t"]) if cols is not None else 0.5

        plots = self.layout.plots
        if carry_out(self.picker.take(), plots, gap_s):
            self.picker.show_added(plots.added)
            self._plot_count = len(plots.plots)
            self._plot_due = Throttle(self.config.plot_hz * max(self._plot_count, 1))
            self._next_plot %= max(self._plot_count, 1)

    def _show_path(self, source: LiveSource, t_now: float) -> None:
        """The path of what the ring buffers hold (the last minutes), home where it began."""
        window = self.config.path_s
        topics = {name: cols for name in ("local_position", "truth", "gps")
                  if (cols := source.columns(name, t_now - window, t_now)) is not None}
        path = flight_path(topics, self._origin)
        if path is None:
            return
        if self._home is None or path.origin != self._origin:
            self._home, self._origin = path.home, path.origin
        self.path_panel.show(dataclasses.replace(path, home=self._home), t_now)

    def _note_events(self, status: Status, t_s: float) -> None:
        """Append an event for each change of armed state or mode, and show the list."""
        armed, mode = self._last_state
        new = []
        if status.armed is not None and armed is not None and status.armed != armed:
            new.append(Event(t_s, "arming", "armed" if status.armed else "disarmed"))
        elif status.armed and armed is None:
            new.append(Event(t_s, "arming", "armed"))
        if status.mode and status.mode != mode:
            new.append(Event(t_s, "mode", f"mode {status.mode}"))
        self._last_state = (status.armed if status.armed is not None else armed,
                            status.mode or mode)
        new += self._vehicle_said()
        if new and self._events_html is not None:
            self.events = (self.events + new)[-self.config.live_events:]
            self._events_html.content = render_events(self.events, len(self.events) - 1)

    def _vehicle_said(self) -> list[Event]:
        """The station's vehicle messages (``VehicleMessage``: ground time, severity, text)
        since the last look, as events of the strip."""
        count = getattr(self.station, "vehicle_message_count", 0)
        said = getattr(self.station, "vehicle_messages", ())
        fresh = min(count - self._said, len(said))
        self._said = count
        if fresh <= 0:
            return []
        return list(flight_events({}, [(m.t, m.severity, m.text) for m in list(said)[-fresh:]],
                                  self.station.started_t))

    def _vehicle(self) -> LiveSource | None:
        """The vehicle shown: the lowest system id with an autopilot (not a GCS, a camera),
        else the lowest; kept once chosen unless an autopilot turns up."""
        vehicles = {s: self.station.vehicles[s] for s in self.station.vehicle_ids()}
        current = vehicles.get(self.sysid) if self.sysid is not None else None
        if current is None or current.autopilot_compid is None:
            ids = sorted(vehicles, key=lambda s: (vehicles[s].autopilot_compid is None, s))
            best = ids[0] if ids else None
            if best != self.sysid:
                self.sysid = best
                self._source = None if best is None else LiveSource(self.station, best)
        return self._source

    def _scene_is_due(self, source: LiveSource | None, now: float) -> bool:
        """A new attitude sample (the vehicle's, else the ground estimate) on this tick and
        the last frame at least 1/scene_hz old, or nothing new for ``scene_idle_s``."""
        if source is None:
            return self._scene_due.due(now)
        count = source.samples("attitude") or source.samples("ground_estimate_full")
        fresh = count != self._attitude_samples
        self._attitude_samples = count
        age = now - self._last_frame
        return (fresh and age >= self._scene_due.period) or age >= self.config.scene_idle_s

    def update(self, station: LiveStation) -> None:
        now = time.monotonic()
        source = self._vehicle()
        scene = self._scene_is_due(source, now)
        plots = self._plot_due.due(now)
        status = self._status_due.due(now)
        if not (scene or plots or status):
            return
        cpu0 = time.thread_time()
        t_now = station.clock() * 1e-9
        if not self.server.get_clients():  # nobody watching: a new client gets the next frame
            source = None
        trail = scene and self._trail_due.due(now)
        if source is not None and scene:
            frame, t_sample = scene_frame(source, t_now, self.config, with_trail=trail)
            with self.server.atomic():
                self.scene.show(frame)
                self.layout.panel.show_sample(t_sample, station.started_t,
                                              self.layout.servos_deg(frame))
                if frame.body is not None and self._follow_due.due(now):
                    self.layout.camera.follow(frame.body.position)
            self.server.flush()  # send the frame now, not at the end of viser's 1/60 s window
            self.frames += 1
            if trail:  # after the frame: the path (a few ms) must not delay it
                self._show_path(source, t_now)
        if scene:
            self._last_frame = now
        if source is not None and plots and self._plot_count:
            with self.server.atomic():  # a new y range arrives with the data it fits
                self.layout.plots.update(source, t_now, (self._next_plot,))
            self._next_plot = (self._next_plot + 1) % self._plot_count
        if status:
            if source is not None:
                self._pick_fields(source, t_now)
            shown = self.status(station)
            self.layout.panel.show(shown)
            if shown.vehicle is not None:
                self._note_events(shown, t_now - station.started_t)
        self.update_cpu_s += time.thread_time() - cpu0

    def status(self, station: LiveStation) -> Status:
        st = station.status()
        if self.sysid is None or self.sysid not in st["vehicles"]:
            return Status(waiting=f"waiting for a vehicle on {station.link_name or 'the link'}",
                          lines=_recording_lines(st))
        v = st["vehicles"][self.sysid]
        top = sorted(v["rates_hz"].items(), key=lambda kv: -kv[1])[:6]
        others = [str(s) for s in st["vehicles"] if s != self.sysid]
        lines = [f"{v['msgs_per_s']:.0f} msg/s, {v['bytes_per_s'] / 1000:.1f} kB/s, loss "
                 f"{v['loss_pct']:.1f}% (now {v['recent_loss_pct']:.1f}%)"]
        if others:
            lines.append("other systems: " + ", ".join(others))
        return Status(title=self.config.model.name, vehicle=f"system {self.sysid}",
                      armed=bool(v["armed"]), mode=v["mode"],
                      link_lost=bool(v["link_lost"]), pilot=pilot_figures(v),
                      rates_hz=tuple((k, float(r)) for k, r in top),
                      lines=tuple(lines + _recording_lines(st)))

    def close(self) -> None:
        self.layout.close()


def _recording_lines(status: dict[str, Any]) -> list[str]:
    lines = []
    if status.get("recording"):
        lines.append(f"recording {status['recording'][-1]}")
    if status.get("recorder_error"):
        lines.append(f"RECORDING FAILED: {status['recorder_error']}")
    return lines


def _flight_scene(source: FlightSource, config: SceneConfig, start_s: float) -> SceneConfig:
    """The scene for a replayed flight: the camera on the vehicle where the cursor starts,
    and a grid that holds the whole path flown (a real flight goes further than the demo)."""
    cols = source.topics.get("local_position")
    look_at, grid, cell = config.camera_look_at, config.grid_m, config.cell_m
    if cols is None or not {"x", "y", "z"} <= set(cols):
        return config
    # the position at the cursor, else the first one (the log may start before it)
    pos = (_finite(source.row("local_position", source.t_start + start_s), "x", "y", "z")
           or _finite({k: float(v[0]) for k, v in cols.items() if k in "xyzt"}, "x", "y", "z"))
    if pos is not None:
        look_at = tuple(float(v) for v in ned_to_viser((pos["x"], pos["y"], pos["z"])))
    reach = float(np.nanmax(np.abs(np.r_[cols["x"], cols["y"], 0.0])))
    if math.isfinite(reach) and 2.2 * reach > grid:
        grid = 10.0 * math.ceil(2.2 * reach / 10.0)
        # about 50 cells across: 1 m cells over a kilometre are a grey blur
        cell = max(cell, nice_step(grid / 12.5))
    return dataclasses.replace(config, camera_look_at=look_at, grid_m=grid, cell_m=cell)


class ReplayView:
    """A replayed flight at a cursor; :meth:`run` draws until stopped.

    The plots show the whole flight with the cursor (:mod:`web.timeline`); the cursor starts
    where the vehicle first arms (else at the start), and that instant is drawn at once, before
    any browser connects (viser gives a new client the scene as it is)."""

    def __init__(self, flight: FlightLike, config: ViewConfig | None = None,
                 stream: TextIO | None = None, what: str = "aliv replay",
                 name: str = "") -> None:
        cfg = config or ViewConfig()
        self.flight = flight
        self.name = name
        self.source = FlightSource(flight)
        self.events = flight_events(self.source.topics, getattr(flight, "messages", ()),
                                    self.source.t_start)
        # where the vehicle first arms; a log that starts armed: its first attitude, so that
        # the 3D shows the vehicle at once (the log's first rows may come before any)
        self.start_s = first_armed_s(self.events, self.source.duration_s)
        attitude = self.source.topics.get("attitude")
        if attitude is not None:
            first_attitude = float(attitude["t"][0]) - self.source.t_start
            if self.start_s < first_attitude <= self.source.duration_s:
                self.start_s = first_attitude
        self.config = cfg = dataclasses.replace(
            cfg, scene=_flight_scene(self.source, cfg.scene, self.start_s))
        vehicle = getattr(flight, "vehicle", None)
        vehicle = vehicle if isinstance(vehicle, dict) else {}
        self.title, self.firmware = describe_vehicle(vehicle, flies_aliv3(vehicle))
        self.clock = PlaybackClock(self.source.duration_s, cfg.playback)
        self.clock.seek(self.start_s)
        self.layout = _Layout(cfg, stream or sys.stdout, what, self._make_plots)
        self.server = self.layout.server
        self.url = self.layout.url
        self.scene = self.layout.scene
        self.timeline: TimelinePlots = self.layout.plots
        try:
            with self.server.gui.add_folder("replay"):
                self.controls = ReplayControls(self.server, self.clock)
            with self.server.gui.add_folder("flight path"):
                self.path_panel = FlightPathPanel(self.server)
            self.path: FlightPath | None = flight_path(self.source.topics)
        except BaseException:
            self.layout.close()
            raise
        self.stopped = threading.Event()
        self.frames = 0
        self.cursor_shown: float | None = None  # log seconds of the last frame drawn
        self._plots_at: float | None = None  # ... of the plots drawn
        self._trail_at: float | None = None  # ... of the trail drawn
        self.draw(self.start_s)
        self.layout.panel.show(self.status(self.start_s))

    def _make_plots(self, server: viser.ViserServer) -> TimelinePlots:
        cfg = self.config
        motors = cfg.model.motor_columns if not cfg.model.tilting else None
        timeline = TimelinePlots(server, self.source, self.events, cfg.timeline,
                                 motor_channels=motors)
        self.picker = FieldPicker(server, flight_fields(self.source.topics),
                                  on_request=self._wake)
        return timeline

    def _wake(self) -> None:
        """A request of the picker: the loop carries it out at once."""
        controls = getattr(self, "controls", None)
        if controls is not None:
            controls.changed.set()

    def apply_field_requests(self, requests: Sequence[FieldRequest] | None = None) -> None:
        """The plots the picker asked for (``requests``, by default those it holds), in the
        loop's thread, which owns the timeline."""
        plots: FieldPlots = self.timeline
        topics = self.source.topics
        asked = self.picker.take() if requests is None else requests
        if carry_out(asked, plots, lambda topic: sample_gap_s(topics[topic]["t"])):
            self.picker.show_added(self.timeline.added)

    @property
    def t_origin(self) -> float:
        return self.source.t_start

    def draw(self, cursor_s: float, plots: bool = True, trail: bool = True) -> None:
        """Draw the 3D (and the plots' cursor, the trail) at ``cursor_s`` log seconds from the
        start, in one atomic update: a client gets them together."""
        t = self.t_origin + cursor_s
        frame, t_sample = scene_frame(self.source, t, self.config, with_trail=trail)
        with self.server.atomic():
            self.scene.show(frame)
            self.layout.panel.show_sample(t_sample, self.t_origin, self.layout.servos_deg(frame))
            if frame.body is not None:
                self.layout.camera.follow(frame.body.position)
            if plots:
                self.timeline.show_cursor(cursor_s)
                self.path_panel.show(self.path, t)
        self.server.flush()
        self.cursor_shown = cursor_s
        if plots:
            self._plots_at = cursor_s
        if trail:
            self._trail_at = cursor_s
        self.frames += 1

    def status(self, cursor_s: float) -> Status:
        t = self.t_origin + cursor_s
        st = self.source.row("status", t)
        flight = self.flight
        lines = [f"{self.name or 'log'}: {getattr(flight, 'format', '?')}, "
                 f"{self.source.duration_s:.1f} s",
                 f"cursor {cursor_s:.2f} s, {self.clock.speed:g}x"
                 + (" (playing)" if self.clock.playing else " (paused)")]
        return Status(title=self.title, vehicle=self.firmware,
                      armed=None if st is None else bool(st.get("armed")),
                      mode=None if st is None else str(st.get("mode") or "-"),
                      lines=tuple(lines),
                      warnings=tuple(str(w) for w in getattr(flight, "warnings", ())[:5]))

    def run(self, duration_s: float | None = None) -> None:
        """Draw whenever the cursor moves, until :meth:`stop` (or ``duration_s`` wall s)."""
        cfg = self.config
        plot_due, status_due = Throttle(cfg.plot_hz), Throttle(cfg.status_hz)
        follow_due, trail_due = Throttle(5.0), Throttle(cfg.trail_hz)
        period = 1.0 / cfg.scene_hz
        end = None if duration_s is None else time.monotonic() + duration_s
        self.draw(self.clock.position())
        while not self.stopped.is_set():
            now = time.monotonic()
            if end is not None and now >= end:
                break
            user = self.controls.changed.is_set()
            self.controls.changed.clear()
            zoom, fields = self.controls.take_zoom(), self.picker.take()
            if zoom is not None or fields:
                with self.server.atomic():  # the new ranges and plots arrive with their data
                    if zoom is not None:
                        self.timeline.set_range(*zoom)
                    self.apply_field_requests(fields)
            cursor = self.clock.position()
            # the 3D follows every move; the trail at its own rate while the cursor moves, at
            # once after a user's action; the plots' cursor (every chart's whole data) at
            # plot_hz, also while a slider is dragged; both always end up at the cursor
            plots = cursor != self._plots_at and plot_due.due(now)
            trail = cursor != self._trail_at and (user or trail_due.due(now))
            if cursor != self.cursor_shown or user or plots or trail:
                self.draw(cursor, plots=plots, trail=trail)
                if self.clock.playing and follow_due.due(now):
                    self.controls.follow(cursor)
            if user or status_due.due(now):
                if not self.clock.playing:
                    self.controls.follow(cursor)
                self.controls.show_playing()
                self.layout.panel.show(self.status(cursor))
            self.controls.changed.wait(max(period - (time.monotonic() - now), 0.0))

    def stop(self) -> None:
        self.stopped.set()
        self.controls.changed.set()

    def close(self) -> None:
        self.stop()
        self.layout.close()
