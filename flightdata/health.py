"""Link health: message rates, packet loss, bytes, silence, and what arrived broken.

Per component (sysid, compid), because each has its own sequence counter:

* loss from the MAVLink sequence number, as RTP receivers count it: the 8-bit number is
  unwrapped into a running count, lost = (highest - first + 1) - frames received. A frame
  that comes late (behind the highest, within the last 256) is received, not lost: it fills
  the hole its absence made, and is counted as out of order; a repeat is a duplicate. So
  reordering and jitter cost no loss (the first version counted every late frame as lost).
  A step of 128 or more is ambiguous in 8 bits (late, or a burst of lost frames): it is read
  as a burst when the silence before it held that many frames at the component's own rate
  (and lasted :data:`SILENCE_MIN_S` at least), with as many wraps as the silence held. After
  a reboot or a lost link the count restarts (the gap over an outage says nothing: it may
  have wrapped any number of times).
* "link lost" after ``lost_after_s`` (3 s) without any message from a component that has
  sent a heartbeat (a component that never heartbeats cannot be judged by its silence), and
  "regained" at its next message.

For the whole link (:class:`LinkCounters`): bytes, garbage between frames, CRC errors, bad
signatures, wrong lengths, frames cut short, and frames of message ids the dialect does not
know (those from a known component still advance its sequence counter: PX4 sends several).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

#: Distinct unknown message ids tallied one by one; frames of further ids only counted.
MAX_UNKNOWN_IDS = 64
WINDOW_MASK = (1 << 256) - 1  # the 256 frames behind the highest that 8 bits can tell apart
#: A silence shorter than this is never read as a burst of lost frames: the live loop reads
#: a backlog of chunks at once (``GroundStation.poll``), each stamped as it is read, so the
#: frames of one read look faster than the link and the time between two reads (the decoding
#: of the first) like a silence of hundreds of frames. 128 frames are half a second at 250 Hz.
SILENCE_MIN_S = 0.25


@dataclass(frozen=True)
class HealthConfig:
    lost_after_s: float = 3.0


class ComponentHealth:
    """Counters of one (sysid, compid)."""

    def __init__(self, sysid: int, compid: int, t: float) -> None:
        self.sysid = sysid
        self.compid = compid
        self.counts: Counter[str] = Counter()
        self.received = 0  # frames with a sequence number (known and unknown ids), repeats not
        self.out_of_order = 0  # frames that came after a later one
        self.duplicates = 0
        self.bytes = 0
        self.last_seq = -1
        self._first_ext = 0  # the unwrapped sequence numbers: the first and the highest
        self._max_ext = -1
        self._window = 0  # bit i: frame (highest - i) was received
        self._received_since = 0  # frames counted since the sequence (re)started
        self._lost_before = 0  # lost in the stretches before the last restart
        self.first_t = t
        self.last_t = t
        self.last_heartbeat_t = math.nan
        self.link_lost = False
        self.lost_events = 0
        self.regained_events = 0
        self.reboots = 0
        # the last interval, for live rates
        self.rates_hz: dict[str, float] = {}
        self.msgs_per_s = 0.0
        self.bytes_per_s = 0.0
        self.recent_loss_pct = 0.0
        self._prev: tuple[float, Counter[str], int, int, int] = (t, Counter(), 0, 0, 0)

    def sequence(self, seq: int, t: float | None = None) -> None:
        """Take the sequence number of a frame that arrived at ``t`` (s; the previous frame's
        time is :attr:`last_t`, still unchanged)."""
        self.last_seq = seq
        if self._max_ext < 0:
            self._first_ext = self._max_ext = seq
            self._window = 1
            self._count()
            return
        ahead = (seq - self._max_ext) & 0xFF
        # _frames_in_silence, inline: this runs for every frame
        since = self._received_since
        if t is None or since < 32 or t - self.last_t < SILENCE_MIN_S:
            silent = 0.0
        else:
            span = self.last_t - self.first_t
            silent = (t - self.last_t) * since / span if span > 0 else 0.0
        if silent >= 128:  # a burst went by unseen: forward, by as many wraps as it held
            step = ahead + 256 * max(0, round((silent - ahead) / 256))
        elif ahead == 0:
            self.duplicates += 1
            return
        elif ahead < 128:
            step = ahead
        else:  # behind the highest by 256 - ahead: a late frame, or a repeat
            back = 256 - ahead
            bit = 1 << back
            if self._window & bit:
                self.duplicates += 1
                return
            self._window |= bit
            self._first_ext = min(self._first_ext, self._max_ext - back)  # before the first
            self.out_of_order += 1
            self._count()
            return
        if step == 0:
            self.duplicates += 1
            return
        self._max_ext += step
        self._window = ((self._window << step) | 1) & WINDOW_MASK
        self.received += 1
        self._received_since += 1

    def _count(self) -> None:
        self.received += 1
        self._received_since += 1

    def _frames_in_silence(self, t: float | None) -> float:
        """How many frames the silence before this one held, at the component's own rate
        (0 without the history to tell)."""
        if t is None or self._received_since < 32 or t - self.last_t < SILENCE_MIN_S:
            return 0.0
        span = self.last_t - self.first_t
        return (t - self.last_t) * self._received_since / span if span > 0 else 0.0

    def restart_sequence(self) -> None:
        self._lost_before += self._lost_now()
        self.last_seq = -1
        self._max_ext = -1
        self._window = 0
        self._received_since = 0

    def _lost_now(self) -> int:
        if self._max_ext < 0:
            return 0
        expected = self._max_ext - self._first_ext + 1
        return max(0, expected - self._received_since)

    @property
    def lost(self) -> int:
        """Frames never received, over every stretch the sequence was followed."""
        return self._lost_before + self._lost_now()

    @property
    def loss_pct(self) -> float:
        total = self.received + self.lost
        return 100.0 * self.lost / total if total else 0.0

    def since_heartbeat_s(self, now: float) -> float:
        return now - self.last_heartbeat_t

    def tick(self, now: float) -> None:
        t0, counts0, bytes0, received0, lost0 = self._prev
        dt = now - t0
        if dt <= 0:
            return
        self.rates_hz = {k: (n - counts0.get(k, 0)) / dt for k, n in self.counts.items()}
        received, lost = self.received - received0, self.lost - lost0
        self.msgs_per_s = sum(self.counts.values()) - sum(counts0.values())
        self.msgs_per_s /= dt
        self.bytes_per_s = (self.bytes - bytes0) / dt
        lost = max(0, lost)  # late frames of the last interval fill earlier holes
        self.recent_loss_pct = 100.0 * lost / (received + lost) if received + lost else 0.0
        self._prev = (now, Counter(self.counts), self.bytes, self.received, self.lost)

    def average_rates_hz(self) -> dict[str, float]:
        span = self.last_t - self.first_t
        if span <= 0:
            return {k: 0.0 for k in self.counts}
        return {k: n / span for k, n in self.counts.items()}


@dataclass
class LinkCounters:
    """What arrived on the link as a whole, good and bad."""

    bytes: int = 0
    chunks: int = 0
    frames: int = 0  # decoded, known message ids
    garbage_bytes: int = 0  # bytes outside any frame
    garbage_runs: int = 0
    crc_errors: int = 0
    signature_rejects: int = 0
    length_errors: int = 0
    truncated_frames: int = 0  # a datagram ending inside a frame
    other_errors: int = 0
    unknown_ids: Counter[int] = field(default_factory=Counter)  # at most MAX_UNKNOWN_IDS keys
    unknown_ids_other: int = 0  # frames of ids beyond those (a junk flood invents thousands)
    #: frames from system ids beyond the decoder's budget of systems never heard in a
    #: HEARTBEAT (not decoded), the first MAX_UNKNOWN_IDS such ids one by one
    unheard_systems: Counter[int] = field(default_factory=Counter)
    unheard_systems_other: int = 0

    def unheard_system(self, sysid: int) -> None:
        """A frame from a system over the budget of systems without a HEARTBEAT."""
        if sysid in self.unheard_systems or len(self.unheard_systems) < MAX_UNKNOWN_IDS:
            self.unheard_systems[sysid] += 1
        else:
            self.unheard_systems_other += 1

    def unknown_id(self, msg_id: int) -> None:
        """A well-formed frame of an id the dialect lacks (the tally stays bounded)."""
        if msg_id in self.unknown_ids or len(self.unknown_ids) < MAX_UNKNOWN_IDS:
            self.unknown_ids[msg_id] += 1
        else:
            self.unknown_ids_other += 1

    @property
    def bad_frames(self) -> int:
        return (self.garbage_runs + self.crc_errors + self.signature_rejects
                + self.length_errors + self.truncated_frames + self.other_errors)

    def bad_data(self, reason: str, nbytes: int) -> None:
        """Classify one of pymavlink's BAD_DATA messages by its reason."""
        if reason.startswith("Bad prefix"):
            self.garbage_runs += 1
            self.garbage_bytes += nbytes
        elif "CRC" in reason:
            self.crc_errors += 1
        elif "signature" in reason:
            self.signature_rejects += 1
        elif "length" in reason or "unpack" in reason.lower() or "Bad message" in reason:
            self.length_errors += 1
        else:
            self.other_errors += 1

    def as_dict(self) -> dict[str, object]:
        return {
            "bytes": self.bytes, "frames": self.frames, "bad_frames": self.bad_frames,
            "garbage_bytes": self.garbage_bytes, "garbage_runs": self.garbage_runs,
            "crc_errors": self.crc_errors, "signature_rejects": self.signature_rejects,
            "length_errors": self.length_errors, "truncated_frames": self.truncated_frames,
            "other_errors": self.other_errors,
            "unknown_ids": {str(k): v for k, v in sorted(self.unknown_ids.items())},
            "unknown_ids_other": self.unknown_ids_other,
            "unheard_systems": {str(k): v for k, v in sorted(self.unheard_systems.items())},
            "unheard_systems_other": self.unheard_systems_other,
        }


class LinkHealth:
    """Health of every component heard on one link."""

    def __init__(self, config: HealthConfig | None = None) -> None:
        self.config = config or HealthConfig()
        self.components: dict[tuple[int, int], ComponentHealth] = {}
        self.counters = LinkCounters()
        self.started_t: float | None = None

    def component(self, sysid: int, compid: int, t: float) -> ComponentHealth:
        key = (sysid, compid)
        h = self.components.get(key)
        if h is None:
            h = self.components[key] = ComponentHealth(sysid, compid, t)
        return h

    def check_silence(self, now: float) -> list[ComponentHealth]:
        """Components whose link is now lost (state set, counted): one event each."""
        newly_lost = []
        limit = self.config.lost_after_s
        for h in self.components.values():
            if (not h.link_lost and not math.isnan(h.last_heartbeat_t)
                    and now - h.last_t > limit):
                h.link_lost = True
                h.lost_events += 1
                h.restart_sequence()
                newly_lost.append(h)
        return newly_lost

    def regained(self, h: ComponentHealth) -> None:
        h.link_lost = False
        h.regained_events += 1

    def tick(self, now: float) -> None:
        for h in self.components.values():
            h.tick(now)

    def by_vehicle(self) -> dict[int, list[ComponentHealth]]:
        out: dict[int, list[ComponentHealth]] = {}
        for (sysid, _), h in sorted(self.components.items()):
            out.setdefault(sysid, []).append(h)
        return out
