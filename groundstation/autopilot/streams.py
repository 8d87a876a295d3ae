"""The telemetry a PX4 vehicle streams, built from the vehicle behind the endpoint.

Two parts: :class:`StreamSchedule` says which messages are due at a given simulated time
(each stream has a PX4-like default rate, changed by ``--rate MSG=HZ`` or by
MAV_CMD_SET_MESSAGE_INTERVAL), and :class:`TelemetryBuilder` builds each message from a
:class:`~groundstation.autopilot.sources.VehicleSource`. What PX4 reports as its state estimate is
the
controller's estimate (attitude EKF, altitude KF, and the horizontal position and velocity
the seed assumes known), not the simulator's truth.

Streams run on simulated time, as PX4's do in SITL lockstep: at ``--speed 2`` a 50 Hz stream
is 100 messages per wall-clock second.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from analysis.model.airframe import ACTUATOR_NAMES
from analysis.model.battery import SimulatedBattery
from analysis.model.frames import body_to_ned, euler_to_quaternion
from analysis.model.state import PHI, PSI, THETA, U_VEL, V_VEL, W_VEL, X_POS, Y_POS, Z_POS
from groundstation.autopilot.modes import (
    base_mode_of,
    custom_mode_of,
    landed_state_of,
    system_status_of,
)
from groundstation.autopilot.sources import VehicleSource
from groundstation.link.hil_messages import Home, hil_state_message
from groundstation.link.protocol import mavlink


@dataclass(frozen=True)
class StreamSpec:
    name: str  # the MAVLink message
    default_hz: float
    max_hz: float


#: The streamed messages and their default rates (PX4's "normal" and "onboard" profiles,
#: rounded; the attitude at 50 Hz, the raw IMU at 50 Hz of the 250 Hz available).
STREAMS: dict[str, StreamSpec] = {s.name: s for s in (
    StreamSpec("SYS_STATUS", 1.0, 10.0),
    StreamSpec("EXTENDED_SYS_STATE", 2.0, 50.0),
    StreamSpec("HOME_POSITION", 0.0, 10.0),  # sent on request and after arming
    StreamSpec("ATTITUDE", 50.0, 250.0),
    StreamSpec("ATTITUDE_QUATERNION", 50.0, 250.0),
    StreamSpec("HIGHRES_IMU", 50.0, 250.0),
    StreamSpec("SCALED_PRESSURE", 20.0, 50.0),
    StreamSpec("SERVO_OUTPUT_RAW", 50.0, 250.0),
    StreamSpec("ACTUATOR_OUTPUT_STATUS", 10.0, 250.0),
    StreamSpec("LOCAL_POSITION_NED", 30.0, 250.0),
    StreamSpec("GLOBAL_POSITION_INT", 10.0, 250.0),
    StreamSpec("ATTITUDE_TARGET", 20.0, 250.0),
    StreamSpec("POSITION_TARGET_LOCAL_NED", 20.0, 250.0),
    # The simulator's ground truth, as HIL sends it: so that a recording of the simulated
    # vehicle carries what the estimators are judged against (not sent in HIL: no truth).
    StreamSpec("HIL_STATE_QUATERNION", 25.0, 250.0),
)}

STREAM_OF_ID: dict[int, str] = {
    getattr(mavlink, f"MAVLINK_MSG_ID_{name}"): name for name in STREAMS
}

HEARTBEAT_PERIOD_S = 1.0


def parse_rate(text: str) -> tuple[str, float]:
    """``MSG=HZ`` of ``--rate`` (MSG any case); ValueError naming what is wrong."""
    name, sep, hz_text = text.partition("=")
    name = name.strip().upper()
    if not sep or not name:
        raise ValueError(f"--rate {text!r}: expected MSG=HZ, e.g. ATTITUDE=100")
    if name not in STREAMS:
        raise ValueError(f"--rate {text!r}: {name} is not streamed; one of: "
                         + ", ".join(STREAMS))
    try:
        hz = float(hz_text)
    except ValueError:
        raise ValueError(f"--rate {text!r}: {hz_text!r} is not a number") from None
    check_rate(name, hz)
    return name, hz


def check_rate(name: str, hz: float) -> float:
    spec = STREAMS[name]
    if not (math.isfinite(hz) and 0.0 <= hz <= spec.max_hz):
        raise ValueError(f"{name}: rate {hz!r} Hz outside 0..{spec.max_hz:g} (0 turns it off)")
    return hz


class StreamSchedule:
    """Which streams are due, on simulated time; a stream is at most once per step."""

    def __init__(self, rates_hz: Mapping[str, float] | None = None) -> None:
        self.rates_hz = {name: spec.default_hz for name, spec in STREAMS.items()}
        for name, hz in (rates_hz or {}).items():
            self.rates_hz[name] = check_rate(name, hz)
        self._next_s = dict.fromkeys(STREAMS, 0.0)

    def set_rate(self, name: str, hz: float, now_s: float) -> None:
        self.rates_hz[name] = check_rate(name, hz)
        self._next_s[name] = now_s  # the new rate starts now, not after the old interval

    def reset(self, name: str, now_s: float) -> None:
        self.set_rate(name, STREAMS[name].default_hz, now_s)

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
    """What AUTOPILOT_VERSION says about the autopilot."""

    #: MAJOR.MINOR.PATCH of aliv, with PX4's release-type byte (255 = official)
    version: tuple[int, int, int] = (0, 1, 0)
    uid: int = int.from_bytes(b"ALIV3SIM", "big")
    custom_version: bytes = b"aliv\0\0\0\0"


#: The capability bits MAVSDK and ground stations look at: MAVLink 2, the parameter
#: protocol with PX4's byte-wise encoding of integers, COMMAND_INT, the offboard setpoints.
#: No FTP (a client would try to fetch component metadata over it) and no mission protocol
#: (MISSION_INT is set because MAVSDK expects it of PX4; missions are refused at upload).
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)

_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
            | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
_ESTIMATION = mavlink.MAV_SYS_STATUS_AHRS
_CONTROL = (mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
_BATTERY = mavlink.MAV_SYS_STATUS_SENSOR_BATTERY

# type_mask bits of the *_TARGET reports: which fields carry nothing
_ATT_TARGET_RATES_IGNORED = 0b111
_POS_TARGET_ONLY_POSITION_YAW = (0b111 << 3) | (0b111 << 6) | (1 << 11)

STANDARD_SEA_LEVEL_PA = 101325.0


class TelemetryBuilder:
    """The MAVLink messages that describe the vehicle now."""

    def __init__(self, mav: mavlink.MAVLink, source: VehicleSource, home: Home,
                 battery: SimulatedBattery, identity: AutopilotIdentity | None = None,
                 ) -> None:
        self.mav = mav
        self.source = source
        self.site = home  # the NED origin on the Earth
        self.battery = battery
        self.identity = identity or AutopilotIdentity()
        self.home_ned = np.zeros(3)  # set at arming, as PX4 does
        self.load = 0.0  # fraction of the step period spent working (SYS_STATUS load)
        self._imu_updated = 0  # HIGHRES_IMU fields_updated since the last one sent
        # actuators (seed order) -> outputs: outputs[output_to_actuator] = actuators
        self._output_to_actuator = source.airframe.output_to_actuator
        self._builders = {name: getattr(self, f"_{name.lower()}") for name in STREAMS}

    def note_step(self) -> None:
        """Called after every step: gather which sensors were new for HIGHRES_IMU."""
        self._imu_updated |= self.source.readings.updated

    def build(self, name: str) -> mavlink.MAVLink_message | None:
        """The message of stream ``name`` now, or None when there is nothing to send."""
        return self._builders[name]()

    # --- on request ----------------------------------------------------------------------
    def heartbeat(self) -> mavlink.MAVLink_message:
        c = self.source.controller
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
            base_mode_of(c.mode, c.armed), custom_mode_of(c.mode), system_status_of(c.armed))

    def autopilot_version(self) -> mavlink.MAVLink_message:
        ident = self.identity
        major, minor, patch = ident.version
        sw = (major << 24) | (minor << 16) | (patch << 8) | 255
        return self.mav.autopilot_version_encode(
            CAPABILITIES, sw, 0, 0, 0, list(ident.custom_version), [0] * 8, [0] * 8,
            0, 0, ident.uid)

    # --- streams -------------------------------------------------------------------------
    def _time_ms(self) -> int:
        return int(self.source.time_s * 1000.0) & 0xFFFFFFFF

    def _time_us(self) -> int:
        return int(self.source.time_s * 1e6)

    def _sys_status(self) -> mavlink.MAVLink_message:
        c = self.source.controller
        ready = c.estimator.ready
        present = _SENSORS | _ESTIMATION | _CONTROL | _BATTERY
        enabled = _SENSORS | _ESTIMATION | _BATTERY | (_CONTROL if c.armed else 0)
        health = _SENSORS | _CONTROL | _BATTERY | (_ESTIMATION if ready else 0)
        b = self.battery
        return self.mav.sys_status_encode(
            present, enabled, health, min(1000, round(self.load * 1000)),
            round(b.voltage_v * 1000), round(b.current_a * 100), round(b.remaining * 100),
            0, 0, 0, 0, 0, 0)

    def _extended_sys_state(self) -> mavlink.MAVLink_message:
        c = self.source.controller
        return self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED,
                                                  landed_state_of(c.mode, c.armed))

    def _home_position(self) -> mavlink.MAVLink_message:
        lat, lon, alt = self.site.to_geodetic(*self.home_ned)
        x, y, z = (float(v) for v in self.home_ned)
        return self.mav.home_position_encode(lat, lon, alt, x, y, z, [1.0, 0, 0, 0],
            0.0, 0.0, 0.0, self._time_us())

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
        updated, self._imu_updated = self._imu_updated | r.updated, 0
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

