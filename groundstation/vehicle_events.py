"""The live station's side of PX4's events protocol: the definitions fetched from the vehicle,
and the events it missed asked for again, as QGroundControl does.

- **Definitions.** When a PX4 autopilot appears and the station has none, it reads them from
  the vehicle over MAVLink FTP (:data:`flightdata.mavlink.px4_events.DEFINITIONS_PATH`, the
  component metadata PX4 serves; :class:`groundstation.link.ftp_client.FileRead`, driven by
  the station's own loop). A vehicle that has no such file (not a PX4, or an old one) is asked
  once: the events then stay numbers, and the station says so in an event.
- **Missed events.** Per component, the sequence numbers (:class:`EventSequence`): a gap, or a
  CURRENT_EVENT_SEQUENCE ahead of the last one heard, asks for the first one missing with
  REQUEST_EVENT, one at a time, again after :attr:`EventsConfig.retry_s` up to
  :attr:`EventsConfig.tries` times (PX4 answers each with the EVENT or, when its 20-event
  buffer no longer holds it, RESPONSE_EVENT_ERROR; then it is lost). The requests are a few
  bytes, and only after a loss: a radio link carries them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from flightdata.mavlink.dialect import MavlinkMessage, mavlink
from flightdata.mavlink.extra_messages import EVENT_SEQUENCE_RESET
from flightdata.mavlink.px4_events import (
    DEFINITIONS_PATH,
    EventDefinitions,
    EventDefinitionsError,
    EventSequence,
)
from groundstation.link.ftp_client import FileRead


@dataclass(frozen=True)
class EventsConfig:
    #: read PX4's event definitions from a PX4 vehicle over MAVLink FTP when none are given
    fetch: bool = True
    #: ask again for the events missed (REQUEST_EVENT)
    request_missed: bool = True
    #: definitions given (``aliv monitor --events FILE``): no fetch
    definitions: EventDefinitions | None = field(default=None, compare=False)
    retry_s: float = 0.2
    tries: int = 3


@dataclass
class _Request:
    sysid: int
    compid: int
    sequence: int
    sent_t: float
    tries: int = 1


class EventService:
    """What the station does about events, beside decoding them (see the module doc)."""

    def __init__(self, config: EventsConfig,
                 sequences: dict[tuple[int, int], EventSequence]) -> None:
        self.config = config
        #: the decoder's (which takes each EVENT's sequence as it decodes it)
        self.sequences = sequences
        self.fetch: FileRead | None = None
        self.fetch_target: tuple[int, int] | None = None
        self.fetch_tried = False
        self.requests: dict[tuple[int, int], _Request] = {}
        self.requested = 0
        self.lost = 0
        self.outbox: list[mavlink.MAVLink_message] = []

    # --- definitions ---------------------------------------------------------------------
    def start_fetch(self, sysid: int, compid: int, autopilot: int, t: float) -> None:
        """A vehicle appeared: read the definitions from it if it is a PX4 and none came."""
        if not self.config.fetch or self.fetch_tried or self.config.definitions is not None \
                or autopilot != mavlink.MAV_AUTOPILOT_PX4:
            return
        self.fetch_tried = True
        self.fetch = FileRead(DEFINITIONS_PATH, seq=int(t * 1000) & 0x7FFF)
        self.fetch_target = (sysid, compid)
        self._ftp(self.fetch.start(t))

    def _ftp(self, payloads: list[list[int]]) -> None:
        assert self.fetch_target is not None
        for payload in payloads:
            self.outbox.append(mavlink.MAVLink_file_transfer_protocol_message(
                0, *self.fetch_target, payload))

    def ftp_reply(self, msg: MavlinkMessage, t: float) -> EventDefinitions | str | None:
        """A FILE_TRANSFER_PROTOCOL from the vehicle: the definitions once read, a reason
        (text) when they cannot be, else None."""
        fetch = self.fetch
        if fetch is None or (msg.get_srcSystem(), msg.get_srcComponent()) != self.fetch_target:
            return None
        self._ftp(fetch.take(bytes(msg.payload), t))
        return self._fetched()

    def _fetched(self) -> EventDefinitions | str | None:
        fetch = self.fetch
        if fetch is None or not fetch.done:
            return None
        self.fetch = None
        if fetch.error is not None:
            return str(fetch.error)
        try:
            return EventDefinitions.from_bytes(bytes(fetch.data),
                                               f"{DEFINITIONS_PATH} of the vehicle")
        except EventDefinitionsError as exc:
            return str(exc)

    # --- sequences -----------------------------------------------------------------------
    def _sequence(self, sysid: int, compid: int) -> EventSequence:
        return self.sequences.setdefault((sysid, compid), EventSequence())

    def event(self, sysid: int, compid: int, sequence: int, t: float) -> None:
        """An EVENT (its sequence already taken by the decoder): the next one missing."""
        request = self.requests.get((sysid, compid))
        if request is not None and request.sequence == sequence:
            del self.requests[(sysid, compid)]
        self._ask(sysid, compid, t)

    def current(self, sysid: int, compid: int, msg: MavlinkMessage, t: float) -> None:
        self._sequence(sysid, compid).current(msg.sequence,
                                              bool(msg.flags & EVENT_SEQUENCE_RESET))
        self._ask(sysid, compid, t)

    def unavailable(self, sysid: int, compid: int, msg: MavlinkMessage, t: float) -> None:
        seq = self._sequence(sysid, compid)
        before = seq.lost
        seq.unavailable(msg.sequence, msg.sequence_oldest_available)
        self.lost += seq.lost - before
        self.requests.pop((sysid, compid), None)
        self._ask(sysid, compid, t)

    def _ask(self, sysid: int, compid: int, t: float) -> None:
        if not self.config.request_missed or (sysid, compid) in self.requests:
            return
        seq = self._sequence(sysid, compid)
        if seq.missing:
            self._send_request(_Request(sysid, compid, seq.missing[0], t))

    def _send_request(self, request: _Request) -> None:
        self.requests[(request.sysid, request.compid)] = request
        self.requested += 1
        self.outbox.append(mavlink.MAVLink_request_event_message(
            request.sysid, request.compid, request.sequence, request.sequence))

    # --- the clock -------------------------------------------------------------------------
    def service(self, now: float) -> EventDefinitions | str | None:
        """Requests to send again, a fetch to go on with; the fetch's end, if it ended."""
        for key, request in list(self.requests.items()):
            if now - request.sent_t < self.config.retry_s:
                continue
            if request.tries >= self.config.tries:
                del self.requests[key]
                seq = self._sequence(*key)
                if request.sequence in seq.missing:
                    seq.missing.remove(request.sequence)
                    seq.lost += 1
                    self.lost += 1
                self._ask(*key, now)
                continue
            request.tries += 1
            request.sent_t = now
            self.requested += 1
            self.outbox.append(mavlink.MAVLink_request_event_message(
                request.sysid, request.compid, request.sequence, request.sequence))
        if self.fetch is not None:
            self._ftp(self.fetch.tick(now))
            return self._fetched()
        return None

    def take_outbox(self) -> list[mavlink.MAVLink_message]:
        out, self.outbox = self.outbox, []
        return out

    def status(self) -> dict[str, Any]:
        return {"requested": self.requested, "lost": self.lost,
                "missing": sum(len(s.missing) for s in self.sequences.values()),
                "fetching": self.fetch is not None}

