"""PX4's events (the MAVLink events protocol) into text, and the bookkeeping of their sequence.

PX4 v1.14 reports its arming checks, its health and most of what it tells a pilot as events:
EVENT (410) carries an id, the vehicle's boot time, a 16-bit sequence number, its log levels
and up to 40 bytes of arguments; CURRENT_EVENT_SEQUENCE (411) says every 3 s which sequence is
the latest; a ground station asks for one it missed with REQUEST_EVENT (412), and PX4 sends it
again or answers RESPONSE_EVENT_ERROR (413) when its 20-event buffer no longer holds it
(``src/modules/mavlink/mavlink_events.cpp``; the messages are in
:mod:`flightdata.mavlink.extra_messages`).

The text is in PX4's event definitions, ``all_events.json.xz`` (its component metadata: in the
SITL package ``etc/extras/``, on the vehicle ``/etc/extras/`` over MAVLink FTP). An event's id
is ``component << 24 | sub_id``; its arguments are packed little-endian in the order the
definition lists them, and its message a template with ``{1}``, ``{2:.1m/s}``, ``<param>`` and
enum names. pyulog's port of libevents' parser (``pyulog.libevents_parse``) does the
formatting, as QGroundControl's libevents does, in its "dev" profile.

``log_levels``: the low 4 bits are the level for the pilot (0 emergency .. 7 debug, 8
protocol: not for a person, 9 disabled), the high 4 bits PX4's own log's.
"""

from __future__ import annotations

import json
import lzma
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pyulog.libevents_parse.parser import Parser, ParserException

if TYPE_CHECKING:  # the dialect's import registers PX4's messages: not needed to read events
    from flightdata.mavlink.dialect import MavlinkMessage

LEVELS = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG",
          "PROTOCOL", "DISABLED")
#: the external level from which an event is not for a person
PROTOCOL_LEVEL = 8
#: the groups PX4's health and arming report uses (QGroundControl shows them in its
#: arming-check panel rather than as messages)
CHECK_GROUPS = frozenset({"arming_check", "health"})
#: where PX4 keeps its event definitions (ROMFS; in SITL, WORKDIR/etc through rootfs/etc)
DEFINITIONS_PATH = "/etc/extras/all_events.json.xz"
SEQUENCE_MODULO = 1 << 16


class EventDefinitionsError(ValueError):
    """Event definitions that cannot be read (one line naming the file)."""


@dataclass(frozen=True)
class VehicleEvent:
    """One of PX4's events, with its text."""

    sysid: int
    compid: int
    sequence: int
    time_boot_s: float
    event_id: int
    #: the definition's name and group (``default``, ``arming_check``, ``health``), or
    #: empty when the id is not in the definitions
    name: str
    group: str
    #: the external log level (index of :data:`LEVELS`)
    level: int
    text: str
    description: str = ""
    #: a summary of PX4's health and arming report (no text of its own)
    summary: bool = False

    @property
    def severity(self) -> str:
        return LEVELS[self.level] if 0 <= self.level < len(LEVELS) else str(self.level)

    @property
    def for_people(self) -> bool:
        """Whether a pilot is meant to read it: not a protocol event or a summary."""
        return self.level < PROTOCOL_LEVEL and not self.summary

    def as_dict(self) -> dict[str, Any]:
        return {"sysid": self.sysid, "compid": self.compid, "sequence": self.sequence,
                "time_boot_s": self.time_boot_s, "id": self.event_id, "name": self.name,
                "group": self.group, "severity": self.severity, "text": self.text,
                "description": self.description}


class EventDefinitions:
    """PX4's event definitions (libevents' JSON), and the text of an EVENT."""

    def __init__(self, data: dict[str, Any], source: str = "event definitions") -> None:
        self.source = source
        self._parser = Parser()
        try:
            self._parser.load_definitions(data)
        except (ParserException, KeyError, TypeError, ValueError, AttributeError) as exc:
            raise EventDefinitionsError(f"{source}: not PX4 event definitions ({exc})") \
                from None
        self._parser.set_profile("dev")
        self.data = data

    @classmethod
    def from_bytes(cls, raw: bytes, source: str = "event definitions") -> EventDefinitions:
        """From ``all_events.json`` or its ``.xz``, as PX4 ships it."""
        try:
            text = lzma.decompress(raw) if raw[:6] == b"\xfd7zXZ\x00" else raw
            data = json.loads(text)
        except (lzma.LZMAError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise EventDefinitionsError(f"{source}: not an event definitions file "
                                        f"({str(exc).splitlines()[0]})") from None
        if not isinstance(data, dict):
            raise EventDefinitionsError(f"{source}: not an event definitions file")
        return cls(data, source)

    @classmethod
    def from_file(cls, path: str | Path) -> EventDefinitions:
        path = Path(path)
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise EventDefinitionsError(f"{path}: cannot read ({exc.strerror or exc})") \
                from None
        return cls.from_bytes(raw, str(path))

    def event(self, msg: MavlinkMessage, sysid: int, compid: int) -> VehicleEvent:
        """An EVENT message (pymavlink's, or anything with its fields) with its text; an
        id the definitions do not have is named by its number."""
        arguments = bytes(msg.arguments)
        level = msg.log_levels & 0x0F
        common = dict(sysid=sysid, compid=compid, sequence=msg.sequence,
                      time_boot_s=msg.event_time_boot_ms * 1e-3, event_id=msg.id, level=level)
        try:
            parsed = self._parser.parse(msg.id, arguments)
            if parsed is None:
                return VehicleEvent(name="", group="", text=f"[unknown event {msg.id:#010x}]",
                                    **common)
            return VehicleEvent(name=parsed.name(), group=parsed.group(),
                                text=parsed.message(), description=parsed.description(),
                                summary=parsed.type() == "summary", **common)
        except (KeyError, IndexError, ValueError, TypeError, ParserException) as exc:
            return VehicleEvent(name="", group="", text=f"[event {msg.id:#010x} that its "
                                f"definition cannot format: {exc}]", **common)


# --- the sequence -------------------------------------------------------------------------
def sequence_after(a: int, b: int) -> bool:
    """Whether sequence ``a`` comes after ``b`` (16 bits, wrapping as PX4's do)."""
    return 0 < (a - b) % SEQUENCE_MODULO < SEQUENCE_MODULO // 2


@dataclass
class EventSequence:
    """What a ground station keeps of one component's events, as libevents'
    ``ReceiveProtocol`` does for QGroundControl: the latest sequence taken in order, and the
    ones to ask for again. An event that arrives after a gap is still shown (a radio loses
    some; the text matters more than the order), and the gap is asked for."""

    latest: int | None = None
    #: sequences known to be missing, oldest first
    missing: list[int] = field(default_factory=list)
    lost: int = 0

    def take(self, sequence: int) -> bool:
        """An EVENT with ``sequence``: True when it is new (not one seen before)."""
        if sequence in self.missing:
            self.missing.remove(sequence)
            return True
        if self.latest is None:
            self.latest = sequence
            return True
        if not sequence_after(sequence, self.latest):
            return False  # a duplicate, or an old one asked again and already had
        gap = (sequence - self.latest) % SEQUENCE_MODULO - 1
        self.missing.extend((self.latest + 1 + k) % SEQUENCE_MODULO for k in range(min(gap, 20)))
        self.latest = sequence
        return True

    def current(self, sequence: int, reset: bool) -> None:
        """CURRENT_EVENT_SEQUENCE: the vehicle's latest; events after ours are missing."""
        if reset or self.latest is None:
            self.latest = sequence
            self.missing.clear()
            return
        if sequence_after(sequence, self.latest):
            gap = (sequence - self.latest) % SEQUENCE_MODULO
            self.missing.extend((self.latest + 1 + k) % SEQUENCE_MODULO
                                for k in range(min(gap, 20)))
            self.latest = sequence

    def unavailable(self, sequence: int, oldest_available: int) -> None:
        """RESPONSE_EVENT_ERROR: the vehicle no longer has ``sequence`` (nor anything
        before ``oldest_available``)."""
        before = len(self.missing)
        self.missing = [s for s in self.missing
                        if s != sequence and not sequence_after(oldest_available, s)]
        self.lost += before - len(self.missing)


def texts(events: Iterable[VehicleEvent]) -> list[str]:
    """The events a person reads, as ``SEVERITY: text`` lines."""
    return [f"{e.severity}: {e.text}" for e in events if e.for_people]
