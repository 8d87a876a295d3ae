"""PX4's events protocol, as the simulated vehicle speaks it.

PX4 v1.14 tells its pilot what happened (armed, took off, landed, disarmed) as events: EVENT
(410) with the id of a definition, the boot time, a 16-bit sequence number, the log levels and
the packed arguments, each also sent as a STATUSTEXT ending in a tab for ground stations
without events; every 3 s a CURRENT_EVENT_SEQUENCE (411) says which sequence is the latest, and
a ground station that missed one asks with REQUEST_EVENT (412), answered from a buffer of the
last 20 or with RESPONSE_EVENT_ERROR (413) (``src/modules/mavlink/mavlink_events.cpp``,
``src/lib/events``). The definitions are PX4's component metadata, served over MAVLink FTP at
``/etc/extras/all_events.json.xz``.

The simulated vehicle says the same things with PX4's own definitions: :data:`DEFINITIONS` is
the subset of PX4 v1.14's ``all_events.json`` (``../shared/px4-sitl/etc/extras/``) for the
events it sends, ids, names, messages and the enum they use copied as they are there, so that
QGroundControl or ``aliv monitor`` read them as they read PX4's.
"""

from __future__ import annotations

import json
import lzma
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from flightdata.mavlink.dialect import mavlink
from flightdata.mavlink.extra_messages import EVENT_ERROR_UNAVAILABLE
from flightdata.mavlink.px4_events import SEQUENCE_MODULO

#: PX4's ``events::px4`` component: an event's id is ``1 << 24 | sub_id``
PX4_COMPONENT = 1
BUFFER_EVENTS = 20  # PX4's mavlink_events.cpp keeps the last 20
CURRENT_SEQUENCE_PERIOD_S = 3.0
INFO = 6  # the log level, external and internal (``events::Log::Info``)

#: PX4's ``arm_disarm_reason_t`` (the values of all_events.json's enum)
ARM_REASONS = {"transition_to_standby": (0, "Transition to standby"),
               "rc_stick": (1, "RC"), "rc_switch": (2, "RC (switch)"),
               "command_internal": (3, "internal command"),
               "command_external": (4, "external command"),
               "mission_start": (5, "mission start"), "auto_disarm_land": (6, "landing"),
               "auto_disarm_preflight": (7, "auto preflight disarming"),
               "kill_switch": (8, "kill switch"), "lockdown": (9, "lockdown"),
               "failure_detector": (10, "failure detector"), "shutdown": (11, "shutdown request"),
               "unit_test": (12, "unit tests"), "rc_button": (13, "RC (button)"),
               "failsafe": (14, "failsafe")}


@dataclass(frozen=True)
class EventKind:
    """One of PX4's event definitions: its sub id in the ``px4`` component, its name, its
    message (libevents' template) and its arguments' types."""

    sub_id: int
    name: str
    message: str
    arguments: tuple[str, ...] = ()

    @property
    def event_id(self) -> int:
        return PX4_COMPONENT << 24 | self.sub_id

    def text(self, *names: str) -> str:
        """The message as libevents formats it, for the STATUSTEXT copy (enum arguments by
        their description, the only kind these take)."""
        out = self.message
        for i, name in enumerate(names, start=1):
            out = out.replace(f"{{{i}}}", ARM_REASONS[name][1])
        return out


ARMED_BY = EventKind(9489139, "commander_armed_by", "Armed by {1}", ("px4::arm_disarm_reason_t",))
DISARMED_BY = EventKind(16017271, "commander_disarmed_by", "Disarmed by {1}",
                        ("px4::arm_disarm_reason_t",))
TAKEOFF_DETECTED = EventKind(4277609, "commander_takeoff_detected", "Takeoff detected")
LANDING_DETECTED = EventKind(9844908, "commander_landing_detected", "Landing detected")
KINDS = (ARMED_BY, DISARMED_BY, TAKEOFF_DETECTED, LANDING_DETECTED)


def definitions() -> dict:
    """The libevents JSON (version 2) of :data:`KINDS`, as PX4's ``all_events.json`` has
    them."""
    events = {str(k.sub_id): {"name": k.name, "message": k.message,
                              **({"arguments": [{"name": f"arg{i}", "type": t}
                                                for i, t in enumerate(k.arguments)]}
                                 if k.arguments else {})}
              for k in KINDS}
    reasons = {"type": "uint8_t", "description": "Reason for arming/disarming",
               "entries": {str(v): {"name": n, "description": d}
                           for n, (v, d) in ARM_REASONS.items()}}
    return {"version": 2, "components": {str(PX4_COMPONENT): {
        "namespace": "px4", "enums": {"arm_disarm_reason_t": reasons},
        "event_groups": {"default": {"events": events}}}}}


def definitions_file() -> bytes:
    """:func:`definitions` as PX4 ships them: JSON, xz-compressed."""
    return lzma.compress(json.dumps(definitions(), sort_keys=True).encode(),
                         format=lzma.FORMAT_XZ)


class EventSender:
    """The vehicle's side of the protocol: numbers and keeps what it sends, and answers
    REQUEST_EVENT. ``broadcast`` goes to every link; ``reply`` to the one asking."""

    def __init__(self, broadcast: Callable[[mavlink.MAVLink_message], None],
                 boot_ms: Callable[[], int]) -> None:
        self.broadcast = broadcast
        self.boot_ms = boot_ms
        self.sequence = 0  # the next one
        self.sent = 0
        self._buffer: deque[mavlink.MAVLink_message] = deque(maxlen=BUFFER_EVENTS)
        self._next_current_s = 0.0

    def send(self, kind: EventKind, *reasons: str) -> str:
        """EVENT on every link; returns the text for the STATUSTEXT copy."""
        arguments = b"".join(struct.pack("<B", ARM_REASONS[r][0]) for r in reasons)
        msg = mavlink.MAVLink_event_message(
            0, 0, kind.event_id, self.boot_ms() & 0xFFFFFFFF, self.sequence,
            INFO << 4 | INFO, list(arguments.ljust(40, b"\0")))
        self.sequence = (self.sequence + 1) % SEQUENCE_MODULO
        self.sent += 1
        self._buffer.append(msg)
        self.broadcast(msg)
        return kind.text(*reasons)

    def tick(self, now_s: float) -> None:
        """CURRENT_EVENT_SEQUENCE every :data:`CURRENT_SEQUENCE_PERIOD_S` of vehicle time."""
        if now_s >= self._next_current_s:
            latest = (self.sequence - 1) % SEQUENCE_MODULO
            self.broadcast(mavlink.MAVLink_current_event_sequence_message(latest, 0))
            self._next_current_s = now_s + CURRENT_SEQUENCE_PERIOD_S

    def answer(self, msg: mavlink.MAVLink_message,
               reply: Callable[[mavlink.MAVLink_message], None]) -> None:
        """REQUEST_EVENT: each sequence asked for, from the buffer, or the error that it is
        gone (with the oldest one still held)."""
        held = {m.sequence: m for m in self._buffer}
        oldest = self._buffer[0].sequence if self._buffer else self.sequence
        count = (msg.last_sequence - msg.first_sequence) % SEQUENCE_MODULO + 1
        for k in range(min(count, BUFFER_EVENTS)):
            sequence = (msg.first_sequence + k) % SEQUENCE_MODULO
            if sequence in held:
                reply(held[sequence])
            else:
                reply(mavlink.MAVLink_response_event_error_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), sequence, oldest,
                    EVENT_ERROR_UNAVAILABLE))
                return
