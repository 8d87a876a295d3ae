"""Offboard setpoints for PX4 (``mavlink_receiver.cpp``, ``handle_message_set_*_target``) and
the altitude hold of an attitude manoeuvre.

PX4 flies offboard only while setpoints keep coming: it refuses to switch to OFFBOARD without
them and leaves it (a failsafe) when none came for ``COM_OF_LOSS_T`` (1 s) of its own time.
The test sends one at every new vehicle time stamp it sees, at most :data:`SETPOINT_PERIOD_S`
apart in the vehicle's time and never more than :data:`SETPOINT_WALL_PERIOD_S` apart on the
wall clock, so the stream follows a PX4 SITL running faster or slower than real time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from analysis.model.frames import euler_to_quaternion_scalar
from flightdata.mavlink.dialect import mavlink

SETPOINT_PERIOD_S = 0.02  # 50 Hz of the vehicle's time
SETPOINT_WALL_PERIOD_S = 0.1
GRAVITY_M_S2 = 9.80665

#: position and yaw only (POSITION_TARGET_TYPEMASK: velocity, acceleration, yaw rate ignored)
POSITION_ONLY = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
                 | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
                 | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
                 | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
                 | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                 | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                 | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
#: attitude and thrust only (ATTITUDE_TARGET_TYPEMASK: body rates ignored)
ATTITUDE_ONLY = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                 | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                 | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)


@dataclass(frozen=True)
class PositionSetpoint:
    """A position (local NED, m) and a yaw (rad)."""

    x: float
    y: float
    z: float
    yaw: float

    def message(self, t_boot_s: float, sysid: int, compid: int
                ) -> mavlink.MAVLink_set_position_target_local_ned_message:
        return mavlink.MAVLink_set_position_target_local_ned_message(
            _ms(t_boot_s), sysid, compid, mavlink.MAV_FRAME_LOCAL_NED, POSITION_ONLY,
            self.x, self.y, self.z, 0, 0, 0, 0, 0, 0, self.yaw, 0)


@dataclass(frozen=True)
class AttitudeSetpoint:
    """An attitude (ZYX Euler, rad) and a collective thrust (PX4's 0..1)."""

    roll: float
    pitch: float
    yaw: float
    thrust: float

    def message(self, t_boot_s: float, sysid: int, compid: int
                ) -> mavlink.MAVLink_set_attitude_target_message:
        q = list(euler_to_quaternion_scalar(self.roll, self.pitch, self.yaw))
        return mavlink.MAVLink_set_attitude_target_message(
            _ms(t_boot_s), sysid, compid, ATTITUDE_ONLY, q, 0, 0, 0, self.thrust)


Setpoint = PositionSetpoint | AttitudeSetpoint


@dataclass(frozen=True)
class AltitudeHold:
    """The collective thrust that holds an altitude while the core is tilted: PX4's hover
    thrust over the tilt, plus a critically damped correction of the height error
    (``omega`` rad/s), as a pilot holds the height in stabilised flight."""

    hover_thrust: float
    z_m: float
    omega_rad_s: float = 2.0
    damping: float = 1.0
    thrust_range: tuple[float, float] = (0.02, 0.95)

    def thrust(self, roll: float, pitch: float, z: float, vz: float) -> float:
        # NED: below the target (z > z_m) or sinking (vz > 0) asks for more thrust
        accel = self.omega_rad_s ** 2 * (z - self.z_m) + 2.0 * self.damping * \
            self.omega_rad_s * vz
        tilt = max(math.cos(roll) * math.cos(pitch), 0.5)
        t = self.hover_thrust / tilt * (1.0 + accel / GRAVITY_M_S2)
        low, high = self.thrust_range
        return min(max(t, low), high)


def _ms(t_boot_s: float) -> int:
    return int(max(0.0, t_boot_s) * 1000) & 0xFFFFFFFF if math.isfinite(t_boot_s) else 0
