"""Link health: message rates, packet loss, bytes, silence, and what arrived broken.

Per component (sysid, compid), because each has its own sequence counter:

* loss from the MAVLink sequence number (a uint8, so gaps are taken modulo 256). A backward
  step (a gap of 128 or more) is a duplicate or reordered frame: counted as out of order, not
  as loss. After a reboot or a lost link the count restarts (the gap over an outage says
  nothing: it may have wrapped any number of times).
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


@dataclass(frozen=True)
class HealthConfig:
    lost_after_s: float = 3.0


class ComponentHealth:
    """Counters of one (sysid, compid)."""

    def __init__(self, sysid: int, compid: int, t: float) -> None:
        self.sysid = sysid
        self.compid = compid
        self.counts: Counter[str] = Counter()
        self.received = 0  # frames with a sequence number (known and unknown ids)
        self.lost = 0
        self.out_of_order = 0
        self.bytes = 0
        self.last_seq = -1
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

    def sequence(self, seq: int) -> None:
        last = self.last_seq
        if last >= 0:
            gap = (seq - last - 1) & 0xFF
            if gap:
                if gap < 128:
                    self.lost += gap
                else:
                    self.out_of_order += 1
        self.last_seq = seq
        self.received += 1

    def restart_sequence(self) -> None:
        self.last_seq = -1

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
    unknown_ids: Counter[int] = field(default_factory=Counter)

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
