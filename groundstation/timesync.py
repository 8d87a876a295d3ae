"""Vehicle boot time mapped to the ground clock.

Every reception satisfies ``ground = boot + offset + latency`` with latency >= 0, so the
smallest ``ground - boot`` seen lately is the offset plus the smallest latency: a jitter-free
estimate that follows slow clock drift. The minimum is kept over a sliding window in two
half-window buckets (O(1) per sample, no allocation): the estimate is the minimum over the
last half to full window.

A reboot restarts the boot clock: a stamp that goes backwards by more than
``reboot_backstep_s`` (or an offset that jumps by more than ``reboot_offset_jump_s``, a reboot
hidden by a long outage) resets the estimate and is reported to the caller, who emits a
"vehicle_rebooted" event. One :class:`ClockSync` per component: each has its own boot clock.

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
        if self.samples and (boot_s < self.last_boot_s - cfg.reboot_backstep_s
                             or delta - self.offset_s > cfg.reboot_offset_jump_s):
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
