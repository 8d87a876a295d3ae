"""Lockstep or real time: decided from what the board really sends, as PX4's source defines it.

PX4 SITL (``SimulatorMavlink::actuator_controls_from_outputs()``) sets ``flags = 1`` when it was
built with the lockstep scheduler (``#if defined(ENABLE_LOCKSTEP_SCHEDULER) msg->flags |= 1``),
and ``mode`` is only CUSTOM_MODE_ENABLED plus SAFETY_ARMED. A real board in HITL
(``streams/HIL_ACTUATOR_CONTROLS.hpp``) never runs lockstep: its ``mode`` carries
MAV_MODE_FLAG_HIL_ENABLED, and in newer PX4 ``flags`` is a bitmap of the outputs that are
motors, so bit 0 is set whenever output 1 is a motor. Bit 0 alone is therefore not a lockstep
test; bit 0 without the HIL mode flag is. docs/px4-simulator-interface.md has the citations.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from flightdata.mavlink.dialect import mavlink

#: defined here, not in :mod:`.messages` beside the other flags: the messages module imports the
#: flight controller (LQR, scipy), which ``aliv hil --help`` (``--lockstep``) need not wait for
LOCKSTEP_FLAG = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP  # 1
HIL_MODE_FLAG = mavlink.MAV_MODE_FLAG_HIL_ENABLED  # 32


class LockstepOption(StrEnum):
    AUTO = "auto"
    ON = "on"
    OFF = "off"


@dataclass(frozen=True)
class LockstepDecision:
    lockstep: bool
    reason: str
    #: the board is PX4 SITL as its source describes it: its HEARTBEAT comes once, when its
    #: simulator link starts, so a later one means a new PX4 (a restart)
    px4_sitl: bool = False


def decide_lockstep(flags: int, mode: int,
                    option: LockstepOption = LockstepOption.AUTO) -> LockstepDecision:
    """The decision for a board whose first HIL_ACTUATOR_CONTROLS had ``flags`` and ``mode``."""
    sitl = bool(flags & LOCKSTEP_FLAG) and not mode & HIL_MODE_FLAG
    if option is LockstepOption.ON:
        return LockstepDecision(True, "--lockstep on", px4_sitl=sitl)
    if option is LockstepOption.OFF:
        return LockstepDecision(False, "--lockstep off")
    if mode & HIL_MODE_FLAG:
        return LockstepDecision(False, "mode has MAV_MODE_FLAG_HIL_ENABLED: a HITL board, "
                                       "which runs on its own clock (real time)")
    if flags & LOCKSTEP_FLAG:
        return LockstepDecision(True, "flags bit 0 (HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP) "
                                      "without the HIL mode flag: PX4 SITL built with lockstep",
                                px4_sitl=True)
    return LockstepDecision(False, "flags bit 0 clear: the board does not run lockstep "
                                   "(real time)")


class ResendTimer:
    """How long to wait for the answer to a lockstep sample before it counts as lost.

    TCP's retransmission timer (RFC 6298) over the round trips of answered samples: the
    smoothed round trip plus four times its mean deviation, held between ``floor_s`` and
    ``ceiling_s``. A round trip of a sample that was sent again is not measured (Karn's rule:
    whose answer came is unknown), and every wait after a resend is twice the last (the
    backoff), so a board that is only slow for a moment is not taken for a lost datagram.
    Before the first answered sample the wait is the ceiling.
    """

    def __init__(self, floor_s: float, ceiling_s: float) -> None:
        self.floor_s = floor_s
        self.ceiling_s = max(floor_s, ceiling_s)
        self.smoothed_s: float | None = None
        self.deviation_s = 0.0

    def observe(self, round_trip_s: float) -> None:
        if self.smoothed_s is None:
            self.smoothed_s, self.deviation_s = round_trip_s, round_trip_s / 2
            return
        self.deviation_s += (abs(self.smoothed_s - round_trip_s) - self.deviation_s) / 4
        self.smoothed_s += (round_trip_s - self.smoothed_s) / 8

    @property
    def timeout_s(self) -> float:
        if self.smoothed_s is None:
            return self.ceiling_s
        wait = self.smoothed_s + 4 * self.deviation_s
        return min(self.ceiling_s, max(self.floor_s, wait))

    def backed_off(self, wait_s: float) -> float:
        return min(self.ceiling_s, 2 * wait_s)
