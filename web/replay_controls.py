"""The replay's controls: a timeline slider (the seek), the zoom range of the plots and a
"whole flight" button, play/pause, step back/forward, and the speed.

They drive a :class:`~web.playback.PlaybackClock`; the replay loop reads the clock and draws.
Callbacks come from viser's thread pool (a browser) or from the thread that assigns a handle's
value (the server side, e.g. a test): both just move the clock. While the loop itself moves
the slider to follow the cursor, its own assignment must not seek, hence the thread-local
``_following`` flag.
"""

from __future__ import annotations

import threading

import viser

from web.playback import SPEEDS, PlaybackClock


def speed_label(speed: float) -> str:
    return f"{speed:g}x"


class ReplayControls:
    """GUI elements in the current container; ``changed`` is set whenever the user acts."""

    def __init__(self, server: viser.ViserServer, clock: PlaybackClock) -> None:
        self.clock = clock
        self.changed = threading.Event()
        self._following = threading.local()
        self._zoom_lock = threading.Lock()
        self._zoom: tuple[float, float] | None = None  # asked for, not yet shown
        gui = server.gui
        duration = clock.duration_s
        self.timeline = gui.add_slider("time (s)", min=0.0, max=duration, step=0.01,
                                       initial_value=round(clock.position(), 2),
                                       marks=((0.0, "0"), (duration, f"{duration:.0f}")),
                                       hint="the cursor: drag to seek")
        self.zoom = gui.add_multi_slider("zoom (s)", min=0.0, max=duration, step=0.1,
                                         initial_value=(0.0, duration),
                                         min_range=min(1.0, duration) or None,
                                         marks=((0.0, "0"), (duration, f"{duration:.0f}")),
                                         hint="the range every plot shows")
        self.whole_button = gui.add_button("Whole flight", icon=viser.Icon.ZOOM_RESET)
        with gui.add_folder("playback"):
            self.play_button = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.step_back_button = gui.add_button(f"-{clock.step_s:g} s",
                                                   icon=viser.Icon.PLAYER_TRACK_PREV)
            self.step_button = gui.add_button(f"+{clock.step_s:g} s",
                                              icon=viser.Icon.PLAYER_TRACK_NEXT)
            self.speed = gui.add_dropdown("speed", tuple(speed_label(s) for s in SPEEDS),
                                          initial_value=speed_label(clock.speed))

        @self.timeline.on_update
        def _(_: viser.GuiEvent) -> None:
            if getattr(self._following, "active", False):
                return
            self.clock.seek(float(self.timeline.value))
            self.changed.set()

        @self.zoom.on_update
        def _(_: viser.GuiEvent) -> None:
            lo, hi = (float(v) for v in self.zoom.value)
            with self._zoom_lock:
                self._zoom = (lo, hi)
            self.changed.set()

        @self.whole_button.on_click
        def _(_: viser.GuiEvent) -> None:
            self.zoom.value = (0.0, duration)  # its on_update asks for the range

        @self.play_button.on_click
        def _(_: viser.GuiEvent) -> None:
            self.clock.toggle()
            self.show_playing()
            self.changed.set()

        @self.step_back_button.on_click
        def _(_: viser.GuiEvent) -> None:
            self.follow(self.clock.step(-1))
            self.show_playing()
            self.changed.set()

        @self.step_button.on_click
        def _(_: viser.GuiEvent) -> None:
            self.follow(self.clock.step(1))
            self.show_playing()
            self.changed.set()

        @self.speed.on_update
        def _(_: viser.GuiEvent) -> None:
            self.clock.set_speed(float(self.speed.value.rstrip("x")))
            self.changed.set()

    def take_zoom(self) -> tuple[float, float] | None:
        """The zoom range asked for since the last call (None: no change)."""
        with self._zoom_lock:
            zoom, self._zoom = self._zoom, None
        return zoom

    def follow(self, position_s: float) -> None:
        """Move the slider to the cursor without seeking."""
        self._following.active = True
        try:
            self.timeline.value = round(position_s, 2)
        finally:
            self._following.active = False

    def show_playing(self) -> None:
        playing = self.clock.playing
        label = "Pause" if playing else "Play"
        if self.play_button.label != label:
            self.play_button.label = label
            self.play_button.icon = (viser.Icon.PLAYER_PAUSE if playing
                                     else viser.Icon.PLAYER_PLAY)
