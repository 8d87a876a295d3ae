"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED and SET_ATTITUDE_TARGET, as PX4 takes them.

A setpoint feeds the controller's offboard target whatever the mode (PX4 keeps the latest one
ready for a switch to OFFBOARD); switching to OFFBOARD needs a recent one, and losing the
stream for longer than :attr:`OffboardConfig.timeout_s` while in OFFBOARD falls back to hold
(PX4's offboard-loss failsafe, COM_OF_LOSS_T, holds position by default).

Supported: positions (and yaw) in MAV_FRAME_LOCAL_NED, and attitudes (the quaternion; the
controller holds altitude and position itself, so the thrust field is not used). Velocity,
acceleration and rate-only setpoints are ignored and counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from analysis.control.flight_controller import FlightController
from analysis.model.frames import quaternion_to_euler_scalar
from flightdata.mavlink.dialect import mavlink

# POSITION_TARGET_TYPEMASK bits
_POSITION_IGNORED = 0b111
_YAW_IGNORED = 1 << 10
# ATTITUDE_TARGET_TYPEMASK bit
_ATTITUDE_IGNORED = 1 << 7


@dataclass(frozen=True)
class OffboardConfig:
    timeout_s: float = 0.5  # PX4's COM_OF_LOSS_T default


def normalised_quaternion_to_euler(w: float, x: float, y: float, z: float
                                   ) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw; rad) of a body-to-NED quaternion [w x y z] of any
    non-zero length (a setpoint's quaternion need not be normalised); ValueError if zero."""
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not norm > 0:  # also catches NaN
        raise ValueError("quaternion of zero length")
    return quaternion_to_euler_scalar(w / norm, x / norm, y / norm, z / norm)


class OffboardSetpoints:
    """Feeds setpoints to the controller and watches that they keep coming."""

    def __init__(self, controller: FlightController, config: OffboardConfig | None = None,
                 ) -> None:
        self.controller = controller
        self.config = config or OffboardConfig()
        self.last_setpoint_s: float | None = None
        self.accepted = 0
        self.ignored = 0

    def recent(self, now_s: float) -> bool:
        return (self.last_setpoint_s is not None
                and now_s - self.last_setpoint_s <= self.config.timeout_s)

    def on_position_target(self, msg: mavlink.MAVLink_message, now_s: float) -> bool:
        mask = msg.type_mask
        if (msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED
                or mask & _POSITION_IGNORED == _POSITION_IGNORED):
            self.ignored += 1
            return False
        values = [math.nan if mask & (1 << i) else float(v)
                  for i, v in enumerate((msg.x, msg.y, msg.z))]
        yaw = math.nan if mask & _YAW_IGNORED else float(msg.yaw)
        self.controller.set_position_target(*values, yaw)
        return self._accepted(now_s)

    def on_attitude_target(self, msg: mavlink.MAVLink_message, now_s: float) -> bool:
        if msg.type_mask & _ATTITUDE_IGNORED:
            self.ignored += 1
            return False
        try:
            roll, pitch, yaw = normalised_quaternion_to_euler(*msg.q)
        except ValueError:
            self.ignored += 1
            return False
        self.controller.set_attitude_target(roll, pitch, yaw)
        return self._accepted(now_s)

    def _accepted(self, now_s: float) -> bool:
        self.accepted += 1
        self.last_setpoint_s = now_s
        return True

    def check_stream(self, now_s: float) -> str | None:
        """In OFFBOARD without a recent setpoint: hold, and say why (else None)."""
        if self.controller.mode != "offboard" or self.recent(now_s):
            return None
        self.controller.hold()
        return "Offboard setpoints lost: holding position"
