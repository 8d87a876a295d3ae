"""The telemetry a PX4 vehicle streams, built from the vehicle behind the endpoint.

Two parts: :class:`StreamSchedule` says which messages are due at a given simulated time
(each stream has a PX4-like default rate, :data:`~.defaults.STREAMS`, changed by ``--rate
MSG=HZ`` or by
MAV_CMD_SET_MESSAGE_INTERVAL), and :class:`TelemetryBuilder` builds each message from a
:class:`~groundstation.autopilot.sources.VehicleSource`. What PX4 reports as its state estimate is
the
controller's estimate (attitude EKF, altitude KF, and the horizontal position and velocity
the seed assumes known), not the simulator's truth. GPS_RAW_INT is the receiver's reading,
as PX4's is its ``sensor_gps``: the truth with the receiver's noise
(:meth:`TelemetryBuilder._gps_raw_int`).

Streams run on simulated time, as PX4's do in SITL lockstep: at ``--speed 2`` a 50 Hz stream
is 100 messages per wall-clock second.

Each link has its own schedule, as each of PX4's MAVLink instances has its own streams: the
ground-station link starts from PX4's "normal" mode with the rates PX4 SITL raises on it
(``streams_mode_normal`` in ``src/modules/mavlink/mavlink_main.cpp``, the ``mavlink stream
-r 50`` lines of ``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``), plus the raw IMU and
barometer that aliv's ground station filters; the API link starts from the "onboard" mode
(``streams_mode_onboard``), as PX4 SITL's link on 14540 does.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from analysis.model.airframe import ACTUATOR_NAMES
from analysis.model.battery import SimulatedBattery
from analysis.model.frames import body_to_ned, euler_to_quaternion
from analysis.model.sensors import GNSS_H_ACC_M, GNSS_V_ACC_M, GNSS_VEL_ACC_M_S
from analysis.model.state import PHI, PSI, THETA, U_VEL, V_VEL, W_VEL, X_POS, Y_POS, Z_POS
from flightdata.mavlink.dialect import mavlink
from groundstation.autopilot.defaults import (  # noqa: F401  (StreamSpec, parse_rate: here too)
    STREAMS,
    TRUTH_RATE_HZ,
    StreamSpec,
    check_rate,
    parse_rate,
)
from groundstation.autopilot.modes import (
    base_mode_of,
    custom_mode_of,
    custom_mode_of_nav,
    landed_state_of,
    system_status_of,
)
from groundstation.autopilot.sources import VehicleSource
from groundstation.hil.messages import Home, hil_state_message

STREAM_OF_ID: dict[int, str] = {
    getattr(mavlink, f"MAVLINK_MSG_ID_{name}"): name for name in STREAMS
}

HEARTBEAT_PERIOD_S = 1.0


class StreamSchedule:
    """Which streams are due, on simulated time; a stream is at most once per step."""

    def __init__(self, rates_hz: Mapping[str, float] | None = None,
                 profile: str = "normal") -> None:
        self.profile = profile
        self.rates_hz = {name: self.default_hz(name) for name in STREAMS}
        for name, hz in (rates_hz or {}).items():
            self.rates_hz[name] = check_rate(name, hz)
        self._next_s = dict.fromkeys(STREAMS, 0.0)

    def default_hz(self, name: str) -> float:
        spec = STREAMS[name]
        return spec.onboard_hz if self.profile == "onboard" else spec.default_hz

    def set_rate(self, name: str, hz: float, now_s: float) -> None:
        self.rates_hz[name] = check_rate(name, hz)
        self._next_s[name] = now_s  # the new rate starts now, not after the old interval

    def reset(self, name: str, now_s: float) -> None:
        self.set_rate(name, self.default_hz(name), now_s)

    def interval_us(self, name: str) -> int:
        """MESSAGE_INTERVAL's value: the interval, or -1 when the stream is off."""
        hz = self.rates_hz[name]
        return round(1e6 / hz) if hz > 0 else -1

    def due(self, now_s: float) -> list[str]:
        names = []
        for name, hz in self.rates_hz.items():
            if hz <= 0 or now_s + 1e-9 < self._next_s[name]:
                continue
            names.append(name)
            nxt = self._next_s[name] + 1.0 / hz
            # after a pause (or a rate above the step rate) start again rather than burst
            self._next_s[name] = nxt if nxt > now_s else now_s + 1.0 / hz
        return names


@dataclass(frozen=True)
class AutopilotIdentity:
    """What AUTOPILOT_VERSION says about the autopilot.

    The flight software version is PX4's, encoded as PX4 does (``px4_firmware_version()``
    in ``src/lib/version/version.c``: major, minor and patch in the upper three bytes, the
    release type in the lowest, 255 for an official release tag such as ``v1.14.3``).
    QGroundControl's PX4 plugin warns about any version below 1.4.1
    (``PX4FirmwarePlugin::_handleAutopilotVersion``).
    """

    version: tuple[int, int, int] = (1, 14, 3)
    release_type: int = 255  # FIRMWARE_VERSION_TYPE_OFFICIAL
    os_version: tuple[int, int, int] = (6, 1, 0)  # SITL runs on Linux
    uid: int = int.from_bytes(b"ALIV3SIM", "big")
    custom_version: bytes = b"aliv\0\0\0\0"  # PX4 puts its git hash here


def encode_version(version: tuple[int, int, int], release_type: int = 255) -> int:
    major, minor, patch = version
    return (major << 24) | (minor << 16) | (patch << 8) | release_type


#: The capability bits PX4 sets (``Mavlink::send_autopilot_capabilities()``), less
#: SET_ACTUATOR_TARGET: MAVLink 2, both mission protocols with fence and rally lists (stored,
#: not enforced), the parameter protocol with PX4's byte-wise encoding of integers,
#: COMMAND_INT, the offboard setpoints, and FTP (answered; there are no files to give).
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_FTP
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)

_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
            | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_GPS)
_ESTIMATION = mavlink.MAV_SYS_STATUS_AHRS
_CONTROL = (mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
_BATTERY = mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
#: Health bits that say nothing is wrong with what the vehicle does not have: no geofence is
#: breached (MAVProxy's fence module reads a clear GEOFENCE health bit as a breach).
_NOTHING_WRONG = mavlink.MAV_SYS_STATUS_GEOFENCE

# type_mask bits of the *_TARGET reports: which fields carry nothing
_ATT_TARGET_RATES_IGNORED = 0b111
_POS_TARGET_ONLY_POSITION_YAW = (0b111 << 3) | (0b111 << 6) | (1 << 11)

STANDARD_SEA_LEVEL_PA = 101325.0

# what HIL_GPS says of the simulated receiver (groundstation.hil.messages)
GPS_EPH_CM = round(GNSS_H_ACC_M * 100)  # HDOP and VDOP x 100, as the accuracies
GPS_EPV_CM = round(GNSS_V_ACC_M * 100)
GPS_SATELLITES = 12
GPS_NOISE_SEED = 0x6E55


class TelemetryBuilder:
    """The MAVLink messages that describe the vehicle now.

    ``nav_state`` (set by the endpoint) gives PX4's navigation state for HEARTBEAT; without
    it the controller's mode says. ``armable`` says whether an arm command would pass
    (SYS_STATUS's PREARM_CHECK health bit, MAVSDK's ``is_armable``).
    """

    def __init__(self, mav: mavlink.MAVLink, source: VehicleSource, home: Home,
                 battery: SimulatedBattery, identity: AutopilotIdentity | None = None,
                 ) -> None:
        self.mav = mav
        self.source = source
        self.site = home  # the NED origin on the Earth
        self.battery = battery
        self.identity = identity or AutopilotIdentity()
        self.home_ned = np.zeros(3)  # set at arming, as PX4 does
        self.home_yaw = 0.0
        self.load = 0.0  # fraction of the step period spent working (SYS_STATUS load)
        self.nav_state: Callable[[], str] | None = None
        self.armable: Callable[[], bool] | None = None
        self._imu_updated: dict[int, int] = {0: 0}  # HIGHRES_IMU fields_updated, per link
        self._link = 0
        # actuators (seed order) -> outputs: outputs[output_to_actuator] = actuators
        self._output_to_actuator = source.airframe.output_to_actuator
        self._builders = {name: getattr(self, f"_{name.lower()}") for name in STREAMS}

    def note_step(self) -> None:
        """Called after every step: gather which sensors were new for HIGHRES_IMU."""
        updated = self.source.readings.updated
        for link in self._imu_updated:
            self._imu_updated[link] |= updated

    def build(self, name: str, link: int = 0) -> mavlink.MAVLink_message | None:
        """The message of stream ``name`` now (for link ``link``: HIGHRES_IMU's
        ``fields_updated`` is since that link's last one), or None when there is nothing to
        send."""
        self._link = link
        self._imu_updated.setdefault(link, 0)
        return self._builders[name]()

    def set_home(self) -> None:
        """Home where the vehicle is now, as PX4 sets it at arming (HomePosition.cpp)."""
        x = self.source.controller.estimate
        self.home_ned = np.array(x[X_POS:Z_POS + 1])
        self.home_yaw = float(x[PSI])

    def home_amsl_m(self) -> float:
        return self.site.alt_m - float(self.home_ned[2])

    # --- on request ----------------------------------------------------------------------
    def heartbeat(self) -> mavlink.MAVLink_message:
        c = self.source.controller
        nav = self.nav_state() if self.nav_state is not None else None
        custom = custom_mode_of(c.mode) if nav is None else custom_mode_of_nav(nav)
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
            base_mode_of(c.mode, c.armed, nav), custom, system_status_of(c.armed))

    def autopilot_version(self) -> mavlink.MAVLink_message:
        ident = self.identity
        sw = encode_version(ident.version, ident.release_type)
        os_sw = encode_version(ident.os_version, ident.release_type)
        return self.mav.autopilot_version_encode(
            CAPABILITIES, sw, sw, os_sw, 0, list(ident.custom_version), [0] * 8, [0] * 8,
            0, 0, ident.uid)

    # --- streams -------------------------------------------------------------------------
    def _time_ms(self) -> int:
        return int(self.source.time_s * 1000.0) & 0xFFFFFFFF

    def _time_us(self) -> int:
        return int(self.source.time_s * 1e6)

    def _sys_status(self) -> mavlink.MAVLink_message:
        """As PX4's SYS_STATUS stream: a sensor present is enabled, healthy unless it has an
        error; PREARM_CHECK healthy when arming would pass (``streams/SYS_STATUS.hpp``)."""
        c = self.source.controller
        ready = c.estimator.ready
        present = _SENSORS | _ESTIMATION | _CONTROL | _BATTERY
        enabled = _SENSORS | _ESTIMATION | _BATTERY | (_CONTROL if c.armed else 0)
        health = _SENSORS | _CONTROL | _BATTERY | _NOTHING_WRONG | (_ESTIMATION if ready else 0)
        armable = self.armable() if self.armable is not None else (ready and not c.armed)
        if armable:
            health |= mavlink.MAV_SYS_STATUS_PREARM_CHECK
        b = self.battery
        return self.mav.sys_status_encode(
            present, enabled, health, min(1000, round(self.load * 1000)),
            round(b.voltage_v * 1000), round(b.current_a * 100), math.ceil(b.remaining * 100),
            0, 0, 0, 0, 0, 0)

    def _extended_sys_state(self) -> mavlink.MAVLink_message:
        c = self.source.controller
        return self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED,
                                                  landed_state_of(c.mode, c.armed))

    def _battery_status(self) -> mavlink.MAVLink_message:
        """As PX4's BATTERY_STATUS stream without cell voltages: the pack's voltage in the
        first cell, the others UINT16_MAX (``streams/BATTERY_STATUS.hpp``)."""
        b = self.battery
        voltages = [65535] * 10
        voltages[0] = min(65534, round(b.voltage_v * 1000))
        remaining = b.remaining
        state = (mavlink.MAV_BATTERY_CHARGE_STATE_OK if remaining > 0.15
                 else mavlink.MAV_BATTERY_CHARGE_STATE_LOW if remaining > 0.07
                 else mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL)
        return self.mav.battery_status_encode(
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, voltages,
            round(b.current_a * 100), round(b.used_ah * 1000), -1, round(remaining * 100), 0,
            state, [0, 0, 0, 0], mavlink.MAV_BATTERY_MODE_UNKNOWN, 0)

    def _home_position(self) -> mavlink.MAVLink_message:
        lat, lon, alt = self.site.to_geodetic(*self.home_ned)
        x, y, z = (float(v) for v in self.home_ned)
        half = self.home_yaw / 2.0
        return self.mav.home_position_encode(lat, lon, alt, x, y, z,
                                             [math.cos(half), 0.0, 0.0, math.sin(half)],
                                             0.0, 0.0, 0.0, self._time_us())

    def _gps_raw_int(self) -> mavlink.MAVLink_message:
        """The receiver's fix, as PX4 streams its ``sensor_gps``: the true position and
        velocity (the estimate's where the source knows no truth, in HIL) with white noise of
        the accuracy the message reports (h_acc and v_acc per axis, vel_acc per velocity
        axis). The noise is drawn from the fix's own time stamp, so every link and every run
        of the same flight sees the same fix."""
        time_us = self._time_us()
        truth = self.source.truth
        if truth is None:
            x = self.source.controller.estimate
            ned = np.array([x[X_POS], x[Y_POS], x[Z_POS]])
            vel = np.array(self._ned_velocity())
        else:
            ned = truth[X_POS:Z_POS + 1].copy()
            vel = body_to_ned(truth[PHI], truth[THETA], truth[PSI]) @ truth[U_VEL:W_VEL + 1]
        noise = np.random.default_rng((GPS_NOISE_SEED, time_us)).standard_normal(5)
        ned = ned + noise[:3] * (GNSS_H_ACC_M, GNSS_H_ACC_M, GNSS_V_ACC_M)
        vn, ve = vel[0] + GNSS_VEL_ACC_M_S * noise[3], vel[1] + GNSS_VEL_ACC_M_S * noise[4]
        lat, lon, alt = self.site.to_geodetic(*ned)
        speed = math.hypot(vn, ve)
        # always a course, as PX4 sends its receiver's (streams/GPS_RAW_INT.hpp): with the
        # noise, a course "unknown" at low speed would drop those fixes' velocity
        cog = round(math.degrees(math.atan2(ve, vn)) % 360 * 100) % 36000
        return self.mav.gps_raw_int_encode(
            time_us, mavlink.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, GPS_EPH_CM, GPS_EPV_CM,
            round(speed * 100), cog, GPS_SATELLITES, alt, round(GNSS_H_ACC_M * 1000),
            round(GNSS_V_ACC_M * 1000), round(GNSS_VEL_ACC_M_S * 1000), 0, 0)

    def _vfr_hud(self) -> mavlink.MAVLink_message:
        """No airspeed sensor: the airspeed is the ground speed, as PX4 reports it for a
        multicopter without one (``streams/VFR_HUD.hpp``)."""
        x = self.source.controller.estimate
        vn, ve, vd = self._ned_velocity()
        speed = math.hypot(vn, ve)
        heading = round(math.degrees(x[PSI])) % 360
        throttle = round(self.thrust_fraction() * 100) if self.source.controller.armed else 0
        return self.mav.vfr_hud_encode(speed, speed, heading, throttle,
                                       self.site.alt_m - x[Z_POS], -vd)

    def _attitude(self) -> mavlink.MAVLink_message:
        x = self.source.controller.estimate
        return self.mav.attitude_encode(self._time_ms(), x[PHI], x[THETA], x[PSI],
                                        x[0], x[1], x[2])

    def _attitude_quaternion(self) -> mavlink.MAVLink_message:
        x = self.source.controller.estimate
        q = euler_to_quaternion(x[PHI], x[THETA], x[PSI])
        return self.mav.attitude_quaternion_encode(self._time_ms(), *q, x[0], x[1], x[2])

    def _highres_imu(self) -> mavlink.MAVLink_message:
        r = self.source.readings
        updated = self._imu_updated[self._link] | r.updated
        self._imu_updated[self._link] = 0
        hpa = r.pressure_pa / 100.0
        return self.mav.highres_imu_encode(
            self._time_us(), *r.accel_m_s2, *r.gyro_rad_s, *r.mag_gauss, hpa, 0.0,
            pressure_altitude_m(r.pressure_pa), r.temperature_c,
            updated & ((1 << 13) - 1) & ~(1 << 10))  # no differential pressure sensor

    def _scaled_pressure(self) -> mavlink.MAVLink_message:
        r = self.source.readings
        return self.mav.scaled_pressure_encode(self._time_ms(), r.pressure_pa / 100.0, 0.0,
                                               round(r.temperature_c * 100))

    def outputs_us(self) -> np.ndarray:
        """The eight PWM outputs in the autopilot's output order (servo1..servo8)."""
        out = np.empty(len(ACTUATOR_NAMES))
        out[self._output_to_actuator] = self.source.controller.pwm_us
        return out

    def _servo_output_raw(self) -> mavlink.MAVLink_message:
        pwm = [min(65535, max(0, round(v))) for v in self.outputs_us()]
        return self.mav.servo_output_raw_encode(self._time_us() & 0xFFFFFFFF, 0, *pwm)

    def _actuator_output_status(self) -> mavlink.MAVLink_message:
        out = self.outputs_us()
        values = [float(v) for v in out] + [0.0] * (32 - out.size)
        return self.mav.actuator_output_status_encode(self._time_us(), (1 << out.size) - 1,
                                                      values)

    def _ned_velocity(self) -> tuple[float, float, float]:
        x = self.source.controller.estimate
        c, s = math.cos(x[PSI]), math.sin(x[PSI])
        return (c * x[U_VEL] - s * x[V_VEL], s * x[U_VEL] + c * x[V_VEL], x[W_VEL])

    def _hil_state_quaternion(self) -> mavlink.MAVLink_message | None:
        truth = self.source.truth
        if truth is None:
            return None
        velocity_ned = body_to_ned(truth[PHI], truth[THETA], truth[PSI]) @ truth[U_VEL:W_VEL + 1]
        return hil_state_message(self.site, truth, velocity_ned,
                                 self.source.readings.accel_m_s2,
                                 round(self.source.time_s * 1e6))

    def _local_position_ned(self) -> mavlink.MAVLink_message:
        x = self.source.controller.estimate
        return self.mav.local_position_ned_encode(self._time_ms(), x[X_POS], x[Y_POS],
                                                  x[Z_POS], *self._ned_velocity())

    def _global_position_int(self) -> mavlink.MAVLink_message:
        x = self.source.controller.estimate
        lat, lon, alt = self.site.to_geodetic(x[X_POS], x[Y_POS], x[Z_POS])
        vn, ve, vd = self._ned_velocity()
        heading = round(math.degrees(x[PSI]) * 100) % 36000
        return self.mav.global_position_int_encode(
            self._time_ms(), lat, lon, alt,
            round((self.home_ned[2] - x[Z_POS]) * 1000),
            _cm_s(vn), _cm_s(ve), _cm_s(vd), heading)

    def _attitude_target(self) -> mavlink.MAVLink_message:
        c = self.source.controller
        ref = c.reference
        q = euler_to_quaternion(ref[PHI], ref[THETA], ref[PSI])
        return self.mav.attitude_target_encode(self._time_ms(), _ATT_TARGET_RATES_IGNORED,
                                               q, 0.0, 0.0, 0.0, self.thrust_fraction())

    def _position_target_local_ned(self) -> mavlink.MAVLink_message:
        ref = self.source.controller.reference
        return self.mav.position_target_local_ned_encode(
            self._time_ms(), mavlink.MAV_FRAME_LOCAL_NED, _POS_TARGET_ONLY_POSITION_YAW,
            ref[X_POS], ref[Y_POS], ref[Z_POS], 0, 0, 0, 0, 0, 0, ref[PSI], 0)

    # --- derived -----------------------------------------------------------------------
    def thrust_fraction(self) -> float:
        """Mean motor command, 0 (minimum) to 1 (maximum)."""
        af = self.source.airframe
        motors = np.asarray(self.source.controller.pwm_us[:4])
        span = af.motor_pwm_max_us - af.motor_pwm_min_us
        return float(np.clip((motors.mean() - af.motor_pwm_min_us) / span, 0.0, 1.0))

    def thrust_ratio(self) -> float:
        """Total rotor thrust over the hover thrust (T ~ PWM^2; stopped below the minimum)."""
        af = self.source.airframe
        motors = np.asarray(self.source.controller.pwm_us[:4])
        running = motors >= af.motor_pwm_min_us
        return float(np.mean(np.where(running, motors, 0.0) ** 2) / af.hover_pwm_us ** 2)


def pressure_altitude_m(pressure_pa: float) -> float:
    """Standard-atmosphere altitude of a pressure (the inverse of the seed's (20))."""
    return 44330.0 * (1.0 - (pressure_pa / STANDARD_SEA_LEVEL_PA) ** (1.0 / 5.255))


def _cm_s(v: float) -> int:
    return max(-32768, min(32767, round(v * 100)))

