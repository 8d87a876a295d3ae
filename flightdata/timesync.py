"""Vehicle boot time mapped to the ground clock.

Every reception satisfies ``ground = boot + offset + latency`` with latency >= 0, so the
smallest ``ground - boot`` seen lately is the offset plus the smallest latency: a jitter-free
estimate that follows slow clock drift. The minimum is kept over a sliding window in two
half-window buckets (O(1) per sample, no allocation): the estimate is the minimum over the
last half to full window.

A reboot restarts the boot clock near zero: a stamp that goes backwards by more than
``reboot_backstep_s`` *to* a boot time near zero (below ``reboot_near_zero_s`` and half the
time it came back from), or, from a stamp that did not go back, an offset that jumps by more
than ``reboot_offset_jump_s`` (a reboot hidden by a long outage), resets the estimate and is
reported to the caller, who emits a "vehicle_rebooted" event. Smaller steps back are not
reboots: PX4 stamps some messages with the time their data was taken, and over a radio
ATTITUDE's time_boot_ms steps back by about 100 ms now and then; ArduPilot's
GLOBAL_POSITION_INT lags its ATTITUDE by as much.
One :class:`ClockSync` per component: each has its own boot clock.

Stamps that already are Unix time (> ``EPOCH_THRESHOLD_S``, i.e. after 2001: some senders fill
``time_usec`` with it) are passed through unchanged and never taken for a reboot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EPOCH_THRESHOLD_S = 1.0e9
UINT32_US_WRAP_S = 2**32 * 1e-6


@dataclass(frozen=True)
class TimeSyncConfig:
    window_s: float = 20.0
    reboot_backstep_s: float = 1.0
    reboot_near_zero_s: float = 120.0
    reboot_offset_jump_s: float = 30.0


class ClockSync:
    """The offset estimate of one component's boot clock."""

    def __init__(self, config: TimeSyncConfig | None = None) -> None:
        self.config = config or TimeSyncConfig()
        self.reset()

    def reset(self) -> None:
        self.offset_s = math.nan  # ground - boot
        self.last_boot_s = -math.inf
        self.samples = 0
        self._bucket_start = -math.inf
        self._bucket_min = math.inf
        self._previous_min = math.inf

    @property
    def synced(self) -> bool:
        return self.samples > 0

    def observe(self, boot_s: float, ground_s: float) -> tuple[float, bool]:
        """Take one reception; return (boot time on the ground clock, rebooted?)."""
        if boot_s > EPOCH_THRESHOLD_S:
            return boot_s, False
        delta = ground_s - boot_s
        cfg = self.config
        rebooted = False
        went_back = boot_s < self.last_boot_s - cfg.reboot_backstep_s
        restarted = went_back and boot_s < min(cfg.reboot_near_zero_s, 0.5 * self.last_boot_s)
        # a stamp that went forward far less than the ground clock did: a reboot during an
        # outage long enough for the new boot clock to pass the old one
        hidden = not went_back and delta - self.offset_s > cfg.reboot_offset_jump_s
        if self.samples and (restarted or hidden):
            self.reset()
            rebooted = True
        half = 0.5 * cfg.window_s
        if ground_s - self._bucket_start >= half:
            self._previous_min = self._bucket_min
            self._bucket_min = math.inf
            self._bucket_start = ground_s
        if delta < self._bucket_min:
            self._bucket_min = delta
        self.offset_s = min(self._bucket_min, self._previous_min)
        if boot_s > self.last_boot_s:
            self.last_boot_s = boot_s
        self.samples += 1
        return boot_s + self.offset_s, rebooted

    def to_ground(self, boot_s: float) -> float:
        """A boot time on the ground clock with the current estimate (NaN before any)."""
        if boot_s > EPOCH_THRESHOLD_S:
            return boot_s
        return boot_s + self.offset_s

    def unwrap_us32(self, stamp_s: float) -> float:
        """A 32-bit microsecond stamp (wraps every 71.6 min) as boot seconds, near the
        newest full stamp of this clock; unchanged before any."""
        if not self.samples or not math.isfinite(self.last_boot_s):
            return stamp_s
        wraps = round((self.last_boot_s - stamp_s) / UINT32_US_WRAP_S)
        return stamp_s + wraps * UINT32_US_WRAP_S
