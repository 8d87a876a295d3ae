"""What happened during a replayed flight, and what flew it: the events strip and the title.

* :func:`flight_events`: arming and disarming and mode changes (the ``status`` topic), and the
  vehicle's log messages / STATUSTEXT (``Flight.messages``), split into plain messages,
  warnings (WARNING and worse) and failsafes (a message that says so), in log seconds from
  the start of the timeline.
* :func:`first_armed_s`: where a replay's cursor starts: the vehicle's first arming, else 0.
* :func:`describe_vehicle`: the title, from the log's own metadata (``Flight.vehicle``: the
  ULog's ``sys_name``/``ver_hw``/``ver_sw_release``, a tlog's HEARTBEAT and AUTOPILOT_VERSION),
  so that a CubeOrange VTOL is not called an ALIV3.
* :func:`flies_aliv3`: whether the log's eight outputs are the ALIV3's (its reader mapped them
  to m1..s_theta4), and :func:`motor_channels`: which raw output channels a PX4 log's motors
  are on (``PWM_MAIN_FUNCn`` = 101..104), for a vehicle that is not an ALIV3.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Event kinds, top lane first, with the colour each is drawn in.
KINDS: tuple[tuple[str, str], ...] = (
    ("arming", "#c92a2a"),
    ("mode", "#1c7ed6"),
    ("message", "#868e96"),
    ("warning", "#f08c00"),
    ("failsafe", "#862e9c"),
)
#: Terminal colour codes some PX4 messages carry ("\x1b[32mReady for takeoff!\x1b[0m").
_ANSI = re.compile(r"\x1b\[[0-9;]*m|\[[0-9;]*m(?=\S)")
WARNING_LEVELS = frozenset({"EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING"})
#: PX4's output function numbers of motors 1..4 (``PWM_MAIN_FUNCn``).
PX4_MOTOR_FUNCTIONS = (101, 102, 103, 104)


@dataclass(frozen=True)
class Event:
    t_s: float
    """Seconds from the start of the timeline."""
    kind: str
    """One of :data:`KINDS`' names."""
    text: str
    """What it says: "armed", "mode STABILIZED", the message's text."""


def _status_events(status: Mapping[str, np.ndarray] | None, t_start: float) -> list[Event]:
    if not status or not len(status.get("t", ())):
        return []
    t = np.asarray(status["t"], dtype=float)
    events: list[Event] = []
    armed = status.get("armed")
    if armed is not None:
        a = np.asarray(armed, dtype=float)
        known = np.isfinite(a)
        state = a > 0.5
        previous: bool | None = None
        for i in np.flatnonzero(known):
            if previous is None or state[i] != previous:
                # a log that starts armed says so at its first row; one that starts disarmed
                # has nothing to tell until it arms
                if previous is not None or state[i]:
                    events.append(Event(float(t[i] - t_start), "arming",
                                        "armed" if state[i] else "disarmed"))
                previous = bool(state[i])
    modes = status.get("mode")
    if modes is not None:
        last = None
        for i, mode in enumerate(modes):
            name = str(mode) if mode is not None else ""
            if name and name != "nan" and name != last:
                events.append(Event(float(t[i] - t_start), "mode", f"mode {name}"))
                last = name
    return events


def _message_kind(level: str, text: str) -> str:
    if "failsafe" in text.lower():
        return "failsafe"
    return "warning" if level.upper() in WARNING_LEVELS else "message"


def flight_events(topics: Mapping[str, Mapping[str, np.ndarray]],
                  messages: Sequence[tuple[float, str, str]], t_start: float) -> tuple[Event, ...]:
    """Every event of the flight, in time order (stable: same time, the order found)."""
    events = _status_events(topics.get("status"), t_start)
    for t, level, raw in messages:
        text = _ANSI.sub("", str(raw))
        if math.isfinite(t):
            events.append(Event(float(t - t_start), _message_kind(str(level), str(text)),
                                f"{level}: {text}" if level else str(text)))
    return tuple(sorted(events, key=lambda e: e.t_s))


def first_armed_s(events: Sequence[Event], duration_s: float) -> float:
    """Where the cursor starts: the first arming within the timeline, else its start."""
    for event in events:
        if event.kind == "arming" and event.text == "armed" and 0.0 <= event.t_s <= duration_s:
            return event.t_s
    return 0.0


def flies_aliv3(vehicle: Mapping[str, Any]) -> bool:
    """The reader mapped the log's outputs to the ALIV3's four motors and four servos."""
    return str(vehicle.get("output_names", "")).startswith("m1..s_theta4")


def motor_channels(parameters: Mapping[str, float]) -> tuple[str, ...] | None:
    """The raw output columns (``servoN``) of motors 1..4 by PX4's ``PWM_MAIN_FUNCn``; None
    when the log does not say where all four are."""
    where: dict[int, str] = {}
    for n in range(1, 17):
        value = parameters.get(f"PWM_MAIN_FUNC{n}")
        if value is not None and int(value) in PX4_MOTOR_FUNCTIONS:
            where.setdefault(int(value), f"servo{n}")
    if all(f in where for f in PX4_MOTOR_FUNCTIONS):
        return tuple(where[f] for f in PX4_MOTOR_FUNCTIONS)
    return None


def describe_vehicle(vehicle: Mapping[str, Any] | None, aliv3: bool) -> tuple[str, str]:
    """(title, subtitle) for the panel: the airframe and board, then autopilot and firmware,
    e.g. ("quadrotor PX4_FMU_V6C", "PX4 v1.16.1-rc (git 94cb2012)")."""
    vehicle = vehicle or {}
    kind = "ALIV3" if aliv3 else str(vehicle.get("vehicle_type", "") or "vehicle").lower()
    kind = kind.replace("_", " ")
    board = str(vehicle.get("hardware", "") or "")
    title = f"{kind} {board}".strip()
    firmware = " ".join(str(vehicle[k]) for k in ("autopilot", "firmware")
                        if vehicle.get(k))
    return title, firmware or "firmware not in the log"
