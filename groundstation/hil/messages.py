"""What crosses the link in hardware-in-the-loop: PX4's HIL messages <-> aliv's blocks.

Both halves of HIL use these conversions, so they agree by construction:
- the board (PX4 with SYS_HITL=1, or ``aliv sim --hil``) sends HIL_ACTUATOR_CONTROLS:
  ``controls[16]`` in the autopilot's output order; motors 0..1 (0 = minimum PWM), servos
  -1..1 about their centre, all 0 while disarmed (PX4 SITL sends them only when armed);
  ``flags`` bit 0 is PX4 SITL's lockstep flag (a HITL board puts a motor bitmap there:
  :mod:`groundstation.hil.lockstep`); ``mode`` carries the armed bit;
- the simulator (``aliv hil``) sends HIL_SENSOR (SI units, body frame, ``fields_updated``
  bits; pressure in hPa), HIL_GPS and HIL_STATE_QUATERNION (the truth).
Positions travel as latitude/longitude about a home point (flat-earth: metres are tiny here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.control.flight_controller import HorizontalState
from analysis.model.airframe import Airframe
from analysis.model.frames import euler_to_quaternion
from analysis.model.simulated_airframe import SensorReadings
from analysis.model.state import PHI, PSI, THETA
from flightdata.mavlink.dialect import mavlink
from groundstation.hil.lockstep import LOCKSTEP_FLAG  # noqa: F401  (beside the other flags)

EARTH_RADIUS_M = 6_378_137.0
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


@dataclass(frozen=True)
class Home:
    """The geodetic origin of the local NED frame (default: Lisbon, where ALIV flew)."""

    lat_deg: float = 38.7369
    lon_deg: float = -9.1395
    alt_m: float = 100.0

    def to_geodetic(self, x_m: float, y_m: float, z_m: float) -> tuple[int, int, int]:
        """NED metres -> (lat degE7, lon degE7, alt mm AMSL)."""
        lat = self.lat_deg + math.degrees(x_m / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(
            y_m / (EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg))))
        return round(lat * 1e7), round(lon * 1e7), round((self.alt_m - z_m) * 1000)

    def to_ned(self, lat_e7: int, lon_e7: int, alt_mm: int) -> tuple[float, float, float]:
        x = math.radians(lat_e7 / 1e7 - self.lat_deg) * EARTH_RADIUS_M
        y = (math.radians(lon_e7 / 1e7 - self.lon_deg) * EARTH_RADIUS_M
             * math.cos(math.radians(self.lat_deg)))
        return x, y, self.alt_m - alt_mm / 1000.0


# --- actuators ------------------------------------------------------------------------
def pwm_to_controls(pwm_us: np.ndarray, airframe: Airframe) -> list[float]:
    """Seed-order PWM -> HIL_ACTUATOR_CONTROLS.controls (output order, 16 entries)."""
    controls = [0.0] * 16
    for output, actuator in enumerate(airframe.output_mapping):
        i = _actuator_index(actuator)
        if i < 4:
            span = airframe.motor_pwm_max_us - airframe.motor_pwm_min_us
            value = (pwm_us[i] - airframe.motor_pwm_min_us) / span
            controls[output] = -1.0 if pwm_us[i] < airframe.motor_pwm_min_us else value
        else:
            half = (airframe.servo_pwm_max_us - airframe.servo_pwm_min_us) / 2
            controls[output] = (pwm_us[i] - airframe.servo_centre_us) / half
    return controls


def controls_to_pwm(controls: list[float] | np.ndarray, armed: bool,
                    airframe: Airframe) -> np.ndarray:
    """HIL_ACTUATOR_CONTROLS.controls -> seed-order PWM; disarmed motors are stopped."""
    pwm = np.zeros(8)
    for output, actuator in enumerate(airframe.output_mapping):
        i = _actuator_index(actuator)
        c = float(controls[output])
        if not math.isfinite(c):
            c = 0.0
        if i < 4:
            span = airframe.motor_pwm_max_us - airframe.motor_pwm_min_us
            pwm[i] = airframe.motor_pwm_min_us + span * c if armed and c >= 0.0 else 0.0
        else:
            half = (airframe.servo_pwm_max_us - airframe.servo_pwm_min_us) / 2
            pwm[i] = airframe.servo_centre_us + half * max(-1.0, min(1.0, c))
    return pwm


def _actuator_index(name: str) -> int:
    from analysis.model.airframe import ACTUATOR_NAMES

    return ACTUATOR_NAMES.index(name)


# --- sensors ---------------------------------------------------------------------------
def hil_sensor_message(r: SensorReadings, time_usec: int) -> mavlink.MAVLink_hil_sensor_message:
    a, g, m = r.accel_m_s2, r.gyro_rad_s, r.mag_gauss
    p_hpa = r.pressure_pa / 100.0
    pressure_alt = 44330.0 * (1.0 - (r.pressure_pa / 101325.0) ** (1.0 / 5.255))
    return mavlink.MAVLink_hil_sensor_message(
        time_usec, a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2], p_hpa, 0.0,
        pressure_alt, r.temperature_c, r.updated, 0)


def readings_from_hil_sensor(msg: mavlink.MAVLink_hil_sensor_message) -> SensorReadings:
    return SensorReadings(
        time_s=msg.time_usec * 1e-6,
        accel_m_s2=np.array([msg.xacc, msg.yacc, msg.zacc]),
        gyro_rad_s=np.array([msg.xgyro, msg.ygyro, msg.zgyro]),
        mag_gauss=np.array([msg.xmag, msg.ymag, msg.zmag]),
        pressure_pa=msg.abs_pressure * 100.0,
        temperature_c=msg.temperature,
        updated=msg.fields_updated,
    )


def hil_gps_message(home: Home, position_ned: np.ndarray, velocity_ned: np.ndarray,
                    time_usec: int) -> mavlink.MAVLink_hil_gps_message:
    lat, lon, alt = home.to_geodetic(*position_ned)
    vn, ve, vd = (round(v * 100) for v in velocity_ned)
    speed = round(math.hypot(velocity_ned[0], velocity_ned[1]) * 100)
    cog = round(math.degrees(math.atan2(velocity_ned[1], velocity_ned[0])) % 360 * 100)
    return mavlink.MAVLink_hil_gps_message(
        time_usec, 3, lat, lon, alt, 50, 80, speed, vn, ve, vd, cog if speed else 65535, 12)


def horizontal_from_hil_gps(msg: mavlink.MAVLink_hil_gps_message,
                            home: Home) -> HorizontalState:
    x, y, _ = home.to_ned(msg.lat, msg.lon, msg.alt)
    return HorizontalState(x, y, msg.vn / 100.0, msg.ve / 100.0)


def hil_state_message(home: Home, truth: np.ndarray, velocity_ned: np.ndarray,
                      accel_m_s2: np.ndarray,
                      time_usec: int) -> mavlink.MAVLink_hil_state_quaternion_message:
    q = euler_to_quaternion(truth[PHI], truth[THETA], truth[PSI])
    lat, lon, alt = home.to_geodetic(truth[9], truth[10], truth[11])
    vx, vy, vz = (round(v * 100) for v in velocity_ned)
    acc_mg = [round(a / 9.80665 * 1000) for a in accel_m_s2]
    return mavlink.MAVLink_hil_state_quaternion_message(
        time_usec, [float(v) for v in q], truth[0], truth[1], truth[2], lat, lon, alt, vx, vy,
        vz, 0, 0, *acc_mg)
