"""The replay's clock: a cursor over a log that plays, pauses, changes speed and steps.

Pure (the wall clock is passed in), so the tests drive it with made-up times. The cursor is in
log seconds from the start, always within [0, duration]; playing past the end stops there,
paused. Thread-safe: the GUI's callbacks (viser's thread pool) and the replay loop share it.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

MIN_SPEED = 0.1
MAX_SPEED = 20.0
#: The speeds the GUI offers, slowest first.
SPEEDS = (0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0)


@dataclass(frozen=True)
class PlaybackConfig:
    speed: float = 1.0
    #: What one step moves the cursor by, log seconds.
    step_s: float = 0.1


class PlaybackClock:
    """Cursor = anchor + speed * (wall - wall at anchor) while playing; fixed when paused."""

    def __init__(self, duration_s: float, config: PlaybackConfig | None = None,
                 wall: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(duration_s) and duration_s >= 0):
            raise ValueError(f"duration must be a finite number of seconds >= 0, got "
                             f"{duration_s!r}")
        config = config or PlaybackConfig()
        self.duration_s = float(duration_s)
        self.step_s = config.step_s
        self._wall = wall
        self._lock = threading.Lock()
        self._speed = check_speed(config.speed)
        self._anchor = 0.0
        self._anchor_wall = wall()
        self._playing = False

    # --- reading ---------------------------------------------------------------------
    @property
    def playing(self) -> bool:
        with self._lock:
            self._settle()
            return self._playing

    @property
    def speed(self) -> float:
        return self._speed

    def position(self) -> float:
        """The cursor now, log seconds from the start."""
        with self._lock:
            return self._settle()

    # --- controls --------------------------------------------------------------------
    def play(self) -> None:
        with self._lock:
            at = self._settle()
            if at >= self.duration_s:  # at the end: play again from the start
                at = 0.0
            self._set(at, playing=True)

    def pause(self) -> None:
        with self._lock:
            self._set(self._settle(), playing=False)

    def toggle(self) -> bool:
        """Play if paused, pause if playing; True if it now plays."""
        if self.playing:
            self.pause()
            return False
        self.play()
        return True

    def set_speed(self, speed: float) -> None:
        speed = check_speed(speed)
        with self._lock:
            at = self._settle()
            self._speed = speed
            self._set(at, playing=self._playing)  # the cursor does not jump

    def seek(self, position_s: float) -> float:
        """Move the cursor (clamped to the log); playing goes on from there."""
        with self._lock:
            at = self._clamp(position_s)
            self._set(at, playing=self._playing and at < self.duration_s)
            return at

    def step(self, steps: int = 1) -> float:
        """Pause and move by ``steps`` steps (negative: back); the new cursor."""
        with self._lock:
            at = self._clamp(self._settle() + steps * self.step_s)
            self._set(at, playing=False)
            return at

    # --- internals (lock held) ---------------------------------------------------------
    def _clamp(self, t: float) -> float:
        if not math.isfinite(t):
            raise ValueError(f"cursor must be a finite time, got {t!r}")
        return min(max(float(t), 0.0), self.duration_s)

    def _set(self, at: float, playing: bool) -> None:
        self._anchor = at
        self._anchor_wall = self._wall()
        self._playing = playing

    def _settle(self) -> float:
        if not self._playing:
            return self._anchor
        at = self._anchor + self._speed * (self._wall() - self._anchor_wall)
        if at >= self.duration_s:  # the end: stop there
            self._set(self.duration_s, playing=False)
            return self.duration_s
        return at


def check_speed(speed: float) -> float:
    speed = float(speed)
    if not (MIN_SPEED - 1e-9 <= speed <= MAX_SPEED + 1e-9):
        raise ValueError(f"speed {speed!r}: expected {MIN_SPEED:g}x to {MAX_SPEED:g}x")
    return speed
