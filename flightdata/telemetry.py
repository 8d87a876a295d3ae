"""Decoded telemetry: MAVLink messages into the flight schema's topics, in ring buffers.

One :class:`RingBuffer` per topic and vehicle: a fixed-capacity float64 array (rows x
columns) written in place, so an append is O(1) and allocates nothing; readers get column
arrays in arrival order (which is time order). :class:`VehicleTelemetry` holds one vehicle's
buffers and the per-message decoders (units converted to SI, outputs named by the airframe's
output mapping). It is on the hot path: each decoder reads the message's attributes directly
(no ``to_dict``) and writes one tuple.

Invalid values (NaN, or beyond the column's ``limit`` in :mod:`flightdata.schema`, e.g. an
attitude beyond 2 pi): the row is KEPT and the offending values are stored as NaN (a plot then
shows a gap rather than a spike that ruins its scale); each is counted per topic in
``VehicleTelemetry.invalid_values``. The raw bytes are recorded unchanged in any case.
"""

from __future__ import annotations

import math
import operator
import struct
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from analysis.model.airframe import ACTUATOR_NAMES, DEFAULT_OUTPUT_MAPPING
from analysis.model.frames import euler_to_quaternion_scalar, quaternion_to_euler_scalar
from flightdata import schema
from flightdata.mavlink.dialect import mavlink, px4_mode_name
from flightdata.schema import GROUND_ESTIMATE_PREFIX, TOPICS_BY_NAME, Topic

NAN = math.nan
#: A GPS time stamp above this (2001-09-09 in microseconds) is UNIX time, not time since boot.
UNIX_EPOCH_US_FLOOR = 1e15

#: Default history kept per topic and vehicle, in rows: about a minute at the default rates.
DEFAULT_CAPACITY = 4096
#: Every ground estimate steps on each IMU sample: as many rows as the IMU's.
GROUND_ESTIMATE_CAPACITY = 16384
CAPACITY_BY_TOPIC: dict[str, int] = {
    "imu": 16384,  # 250 Hz: 65 s
    "attitude": 4096, "attitude_quaternion": 4096, "actuator_outputs": 4096,
    "hil_actuator_controls": 16384, "truth": 8192,
    "status": 1024, "sys_status": 1024, "link": 1024,
}


class RingBuffer:
    """Rows of one topic, newest last; at most ``capacity`` (older ones are overwritten).

    Numeric columns live in one (capacity x columns) float64 array; ``"text"`` columns (only
    ``status.mode``) in object arrays beside it. Not locked: a reader in another thread sees
    every completed row; the row being written at that instant may show half old values.
    """

    def __init__(self, topic: Topic, capacity: int) -> None:
        if capacity < 1:
            raise ValueError("capacity must be at least 1")
        self.topic = topic
        self.capacity = capacity
        self.names = topic.column_names
        self._text = tuple(i for i, c in enumerate(topic.columns) if c.is_text)
        self._numeric = tuple(i for i in range(len(self.names)) if i not in self._text)
        self._col = {name: j for j, name in enumerate(self.names[i] for i in self._numeric)}
        self._data = np.full((capacity, len(self._numeric)), np.nan)
        # a row is written with struct into the array's own memory: half the time of numpy's
        # row assignment from a tuple, on the hot path (every message)
        self._row_bytes = 8 * len(self._numeric)
        self._memory = memoryview(self._data).cast("B")
        self._pack_row = struct.Struct(f"{len(self._numeric)}d").pack_into
        self._texts = {self.names[i]: np.full(capacity, "", dtype=object) for i in self._text}
        self._next = 0  # slot of the next row
        self.total = 0  # rows ever appended

    def __len__(self) -> int:
        return min(self.total, self.capacity)

    def append(self, row: Sequence[float | str]) -> None:
        """One row, every column of the topic in order (text columns as str)."""
        i = self._next
        if self._text:
            self._data[i] = [row[k] for k in self._numeric]
            for k in self._text:
                self._texts[self.names[k]][i] = row[k]
        else:
            self._pack_row(self._memory, i * self._row_bytes, *row)
        self._next = i + 1 if i + 1 < self.capacity else 0
        self.total += 1

    def append_block(self, block: np.ndarray) -> None:
        """Rows at once (a float array, rows x every column; numeric topics only): the
        ground estimate's batch, in one or two slice copies."""
        if self._text:
            raise ValueError(f"{self.topic.name} has text columns: append its rows one by one")
        n = len(block)
        if n > self.capacity:  # only the newest fit
            self.total += n - self.capacity
            block = block[n - self.capacity:]
            n = self.capacity
        i = self._next
        first = min(n, self.capacity - i)
        self._data[i:i + first] = block[:first]
        if first < n:  # wraps round
            self._data[:n - first] = block[first:]
        self._next = (i + n) % self.capacity
        self.total += n

    def _order(self) -> np.ndarray | slice:
        if self.total <= self.capacity:
            return slice(0, self.total)
        return np.r_[self._next:self.capacity, 0:self._next]

    def latest(self) -> dict[str, float | str] | None:
        """The newest row as {column: value}, or None when empty."""
        if self.total == 0:
            return None
        i = self._next - 1 if self._next else self.capacity - 1
        values = self._data[i].tolist()  # Python floats, in the numeric columns' order
        if not self._texts:  # they are all the columns
            return dict(zip(self.names, values, strict=True))
        out: dict[str, float | str] = dict(zip(self._col, values, strict=True))
        for name, arr in self._texts.items():
            out[name] = arr[i]
        return {n: out[n] for n in self.names}

    def last(self, n: int) -> dict[str, np.ndarray]:
        """The newest ``n`` rows as column arrays, oldest first (copies)."""
        n = max(0, min(n, len(self)))
        idx = (np.arange(self._next - n, self._next) % self.capacity) if n else np.arange(0)
        return self._columns(idx)

    def window(self, seconds: float, now: float | None = None) -> dict[str, np.ndarray]:
        """Rows with ``t`` within ``seconds`` of ``now`` (default: the newest row's ``t``),
        as column arrays in arrival order (copies)."""
        if self.total == 0:
            return self._columns(np.arange(0))
        order = self._order()
        t = self._data[order, 0]
        end = t[-1] if now is None else now
        keep = t >= end - seconds
        idx = (np.arange(len(self))[order] if isinstance(order, slice) else order)[keep]
        return self._columns(idx)

    def all(self) -> dict[str, np.ndarray]:
        """Every row held, oldest first (copies)."""
        order = self._order()
        return self._columns(np.arange(len(self))[order] if isinstance(order, slice) else order)

    def _columns(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        block = self._data[idx]
        out: dict[str, np.ndarray] = {n: block[:, j] for n, j in self._col.items()}
        for name, arr in self._texts.items():
            out[name] = arr[idx]
        return {n: out[n] for n in self.names}


@dataclass(frozen=True)
class TelemetryConfig:
    #: Which actuator each output servo1..servo8 carries (the airframe's output mapping).
    output_mapping: tuple[str, ...] = DEFAULT_OUTPUT_MAPPING
    capacity_by_topic: dict[str, int] = field(default_factory=lambda: dict(CAPACITY_BY_TOPIC))
    default_capacity: int = DEFAULT_CAPACITY
    #: ATTITUDE_QUATERNION fills ``attitude`` only when no ATTITUDE came for this long.
    attitude_fallback_s: float = 1.0

    def __post_init__(self) -> None:
        if sorted(self.output_mapping) != sorted(ACTUATOR_NAMES):
            raise ValueError("output_mapping must list each of " + ", ".join(ACTUATOR_NAMES)
                             + " exactly once")


class _Checked:
    """A topic's buffer with the columns that have a limit checked on append.

    ``valid(row)`` is one generated expression, ``-limit <= row[i] <= limit and ...`` over
    the checked columns (false for NaN too): a loop over the checks costs twice as much, on
    every message."""

    __slots__ = ("block_checks", "buffer", "checks", "topic", "valid")

    def __init__(self, buffer: RingBuffer) -> None:
        self.buffer = buffer
        self.topic = buffer.topic.name
        self.checks = tuple((i, c.limit) for i, c in enumerate(buffer.topic.columns)
                            if c.limit is not None)
        self.block_checks = (np.array([i for i, _ in self.checks], dtype=np.intp),
                             np.array([limit for _, limit in self.checks], dtype=float))
        terms = " and ".join(f"{-float(limit)!r} <= row[{i}] <= {float(limit)!r}"
                             for i, limit in self.checks) or "True"
        self.valid: Callable[[Sequence[float]], bool] = eval(  # noqa: S307 - our own text
            f"lambda row: {terms}", {"inf": math.inf})


#: Decoder signature: (vehicle, msg, t_ground_s, t_boot_s) -> None
Decoder = Callable[["VehicleTelemetry", object, float, float], None]


class VehicleTelemetry:
    """One vehicle's ring buffers and the decoders that fill them."""

    def __init__(self, sysid: int, config: TelemetryConfig | None = None) -> None:
        self.sysid = sysid
        self.config = config or TelemetryConfig()
        self.buffers: dict[str, RingBuffer] = {}
        self._checked: dict[str, _Checked] = {}
        self.invalid_values: Counter[str] = Counter()  # topic -> values stored as NaN
        self._actuator_index = tuple(self.config.output_mapping.index(n)
                                     for n in ACTUATOR_NAMES)
        self._named_outputs = operator.itemgetter(*self._actuator_index)
        self.last_attitude_msg_t = -math.inf
        #: Latest attitude quaternion (w x y z), for poses; None until an attitude arrives.
        self.quaternion: tuple[float, float, float, float] | None = None
        self.position_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
        #: The newest SERVO_OUTPUT_RAW's PWMs of ACTUATOR_NAMES (us; NaN for a port other
        #: than 0), as its actuator_outputs row has them: for the vehicle model
        self.outputs: tuple[float, ...] | None = None
        # latest HEARTBEAT facts, for the status display
        self.armed = False
        self.mode = ""
        self.autopilot = -1
        self.vehicle_type = -1
        self.system_status = -1

    # --- buffers -----------------------------------------------------------------------
    def buffer(self, name: str) -> RingBuffer:
        """The buffer of topic ``name`` (created empty on first use)."""
        checked = self._checked.get(name)
        if checked is None:
            checked = self._make(name)
        return checked.buffer

    def _make(self, name: str) -> _Checked:
        cfg = self.config
        capacity = cfg.capacity_by_topic.get(name, GROUND_ESTIMATE_CAPACITY if name.startswith(
            GROUND_ESTIMATE_PREFIX) else cfg.default_capacity)
        buf = RingBuffer(TOPICS_BY_NAME[name], capacity)
        self.buffers[name] = buf
        checked = self._checked[name] = _Checked(buf)
        return checked

    def append(self, name: str, row: tuple) -> None:
        """Append a row, blanking (to NaN) and counting values that are NaN or absurd."""
        checked = self._checked.get(name)
        if checked is None:
            checked = self._make(name)
        if not checked.valid(row):  # a NaN or an absurd value
            row = self._blank(checked, row)
        checked.buffer.append(row)

    def append_block(self, name: str, block: np.ndarray) -> None:
        """Rows at once (rows x every column), blanked and counted as :meth:`append` does."""
        checked = self._checked.get(name)
        if checked is None:
            checked = self._make(name)
        if checked.checks and len(block):
            columns, limits = checked.block_checks
            values = block[:, columns]
            good = np.abs(values) <= limits  # false for NaN too
            if not good.all():
                block = block.copy()
                values[~good] = NAN
                block[:, columns] = values
                self.invalid_values[checked.topic] += int(good.size - good.sum())
        checked.buffer.append_block(block)

    def _blank(self, checked: _Checked, row: tuple) -> tuple:
        values = list(row)
        for i, limit in checked.checks:
            if not -limit <= values[i] <= limit:
                values[i] = NAN
                self.invalid_values[checked.topic] += 1
        return tuple(values)

    # --- decoders (one per message type; units to SI) ----------------------------------
    def heartbeat(self, m, t: float, tb: float) -> None:
        self.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.autopilot, self.vehicle_type, self.system_status = (m.autopilot, m.type,
                                                                 m.system_status)
        self.mode = (px4_mode_name(m.custom_mode) if m.autopilot == mavlink.MAV_AUTOPILOT_PX4
                     else str(m.custom_mode))
        self.append("status", (t, tb, self.sysid, float(self.armed), m.base_mode, m.custom_mode,
                               self.mode, m.system_status, m.autopilot, m.type,
                               m.get_srcComponent()))

    def attitude(self, m, t: float, tb: float) -> None:
        self.attitude_pose(t, m.roll, m.pitch, m.yaw)
        self.append("attitude", (t, tb, self.sysid, m.roll, m.pitch, m.yaw, m.rollspeed,
                                 m.pitchspeed, m.yawspeed, 0.0))

    def attitude_pose(self, t: float, roll: float, pitch: float, yaw: float) -> None:
        """What an ATTITUDE at ``t`` leaves for the next pose: its time, its quaternion."""
        self.last_attitude_msg_t = t
        # a non-finite angle (anyone may send one: unsigned links take every frame) gives no
        # pose; its row is stored with NaN and counted, as every out-of-range value is
        if math.isfinite(roll + pitch + yaw):
            self.quaternion = euler_to_quaternion_scalar(roll, pitch, yaw)

    def attitude_quaternion(self, m, t: float, tb: float) -> None:
        self.append("attitude_quaternion", (t, tb, self.sysid, m.q1, m.q2, m.q3, m.q4,
                                            m.rollspeed, m.pitchspeed, m.yawspeed))
        if self.quaternion_pose(t, (m.q1, m.q2, m.q3, m.q4)):
            roll, pitch, yaw = quaternion_to_euler_scalar(m.q1, m.q2, m.q3, m.q4)
            self.append("attitude", (t, tb, self.sysid, roll, pitch, yaw, m.rollspeed,
                                     m.pitchspeed, m.yawspeed, 1.0))

    def quaternion_pose(self, t: float, q: tuple[float, float, float, float]) -> bool:
        """An ATTITUDE_QUATERNION at ``t``: whether it stands in for ATTITUDE (none came for
        ``attitude_fallback_s``), and then its quaternion is the next pose's."""
        if t - self.last_attitude_msg_t > self.config.attitude_fallback_s:
            self.quaternion = q
            return True
        return False

    def highres_imu(self, m, t: float, tb: float) -> None:
        self.append("imu", (t, tb, self.sysid, m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro,
                            m.zgyro, m.xmag, m.ymag, m.zmag, m.temperature,
                            m.abs_pressure * 100.0, m.fields_updated, m.id,
                            schema.IMU_SOURCE_HIGHRES, 0.0))

    def hil_sensor(self, m, t: float, tb: float) -> None:
        self.append("imu", (t, tb, self.sysid, m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro,
                            m.zgyro, m.xmag, m.ymag, m.zmag, m.temperature,
                            m.abs_pressure * 100.0, m.fields_updated, m.id,
                            schema.IMU_SOURCE_HIL_SENSOR, 0.0))

    def scaled_imu(self, m, t: float, tb: float) -> None:
        g = 9.80665e-3  # mG -> m/s^2
        self.append("imu", (t, tb, self.sysid, m.xacc * g, m.yacc * g, m.zacc * g,
                            m.xgyro * 1e-3, m.ygyro * 1e-3, m.zgyro * 1e-3, m.xmag * 1e-3,
                            m.ymag * 1e-3, m.zmag * 1e-3, m.temperature * 0.01, NAN, NAN, 0.0,
                            schema.IMU_SOURCE_SCALED, 0.0))

    def raw_imu(self, m, t: float, tb: float) -> None:
        # raw ADC counts: kept as they are (flagged), bypassing the SI limits
        buf = self.buffer("imu")
        buf.append((t, tb, self.sysid, m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro,
                    m.xmag, m.ymag, m.zmag, m.temperature * 0.01, NAN, NAN, m.id,
                    schema.IMU_SOURCE_RAW, 1.0))

    def scaled_pressure(self, m, t: float, tb: float) -> None:
        self.append("baro", (t, tb, self.sysid, m.press_abs * 100.0, m.press_diff * 100.0,
                             m.temperature * 0.01))

    def servo_output_raw(self, m, t: float, tb: float) -> None:
        raw = (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw, m.servo5_raw,
               m.servo6_raw, m.servo7_raw, m.servo8_raw, m.servo9_raw, m.servo10_raw,
               m.servo11_raw, m.servo12_raw, m.servo13_raw, m.servo14_raw, m.servo15_raw,
               m.servo16_raw)
        named = self.outputs = self.named_outputs(raw, m.port)
        self.append("actuator_outputs", (t, tb, self.sysid, *named, *raw, m.port))

    def named_outputs(self, raw: Sequence[float], port: int) -> tuple[float, ...]:
        """The PWMs of ACTUATOR_NAMES among a SERVO_OUTPUT_RAW's channels (the output
        mapping's); NaN for a port other than 0 (servo9 and up carry none of them)."""
        return self._named_outputs(raw) if port == 0 else (NAN,) * 8

    def actuator_output_status(self, m, t: float, tb: float) -> None:
        values = tuple(m.actuator)
        if len(values) < schema.N_ACTUATOR_STATUS:
            values += (NAN,) * (schema.N_ACTUATOR_STATUS - len(values))
        self.append("actuator_output_status", (t, tb, self.sysid, m.active, *values))

    def local_position_ned(self, m, t: float, tb: float) -> None:
        self.position_ned = (m.x, m.y, m.z)
        self.append("local_position", (t, tb, self.sysid, m.x, m.y, m.z, m.vx, m.vy, m.vz))

    def gps_raw_int(self, m, t: float, tb: float) -> None:
        """GPS_RAW_INT into the gps topic: the receiver's fix as the vehicle sends it (the
        rerun takes the earth field's declination at the first 3D fix, and the GNSS height,
        from it). The message carries ground speed and course, not a NED velocity: vn and
        ve come from them, vd is unknown, so the velocity is not marked valid for aiding."""
        speed = NAN if m.vel == 0xFFFF else m.vel * 1e-2
        course = NAN if m.cog == 0xFFFF else math.radians(m.cog * 1e-2)

        def accuracy_m(name: str) -> float:  # MAVLink 2 extensions (mm, mm/s), 0: unknown
            value = getattr(m, name, 0) or 0
            return value * 1e-3 if value > 0 else NAN

        stamp = float(m.time_usec)
        utc = stamp * 1e-6 if stamp > UNIX_EPOCH_US_FLOOR else NAN
        self.append("gps", (t, tb, self.sysid, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3,
                            speed * math.cos(course), speed * math.sin(course), NAN, 0.0,
                            accuracy_m("vel_acc"), accuracy_m("h_acc"), accuracy_m("v_acc"),
                            float(m.fix_type),
                            NAN if m.satellites_visible == 255 else float(m.satellites_visible),
                            utc))

    def attitude_target(self, m, t: float, tb: float) -> None:
        q = m.q
        roll, pitch, yaw = quaternion_to_euler_scalar(q[0], q[1], q[2], q[3])
        self.append("attitude_setpoint", (t, tb, self.sysid, roll, pitch, yaw, m.body_roll_rate,
                                          m.body_pitch_rate, m.body_yaw_rate, m.thrust,
                                          m.type_mask))

    def position_target_local_ned(self, m, t: float, tb: float) -> None:
        self.append("position_setpoint", (t, tb, self.sysid, m.x, m.y, m.z, m.vx, m.vy, m.vz,
                                          m.afx, m.afy, m.afz, m.yaw, m.yaw_rate, m.type_mask,
                                          m.coordinate_frame))

    def sys_status(self, m, t: float, tb: float) -> None:
        volts = NAN if m.voltage_battery == 0xFFFF else m.voltage_battery * 1e-3
        amps = NAN if m.current_battery == -1 else m.current_battery * 1e-2
        remaining = NAN if m.battery_remaining == -1 else float(m.battery_remaining)
        self.append("sys_status", (t, tb, self.sysid, volts, amps, remaining, m.load * 0.1,
                                   m.drop_rate_comm * 0.01, m.errors_comm,
                                   m.onboard_control_sensors_present,
                                   m.onboard_control_sensors_enabled,
                                   m.onboard_control_sensors_health))

    def hil_actuator_controls(self, m, t: float, tb: float) -> None:
        self.append("hil_actuator_controls", (t, tb, self.sysid, *m.controls, m.mode, m.flags))

    def hil_state_quaternion(self, m, t: float, tb: float) -> None:
        q = m.attitude_quaternion
        roll, pitch, yaw = quaternion_to_euler_scalar(q[0], q[1], q[2], q[3])
        g = 9.80665e-3
        self.append("truth", (t, tb, self.sysid, roll, pitch, yaw, m.rollspeed, m.pitchspeed,
                              m.yawspeed, q[0], q[1], q[2], q[3], m.lat * 1e-7, m.lon * 1e-7,
                              m.alt * 1e-3, m.vx * 1e-2, m.vy * 1e-2, m.vz * 1e-2,
                              m.xacc * g, m.yacc * g, m.zacc * g))


#: How each message's boot time stamp reads: "ms" (time_boot_ms), "us" (time_usec, 64 bit),
#: "us32" (SERVO_OUTPUT_RAW's time_usec is 32 bit and wraps every 71.6 min), "us_or_unix"
#: (GPS_RAW_INT's time_usec, "UNIX epoch or time since boot": a boot stamp when it is below
#: UNIX_EPOCH_US_FLOOR, mapped with the clock the other messages keep but not fed to it, since a
#: receiver's stamp is its fix's time, older than the message), None (no stamp).
CLOCK_MS, CLOCK_US, CLOCK_US32, CLOCK_US_OR_UNIX = "ms", "us", "us32", "us_or_unix"

#: Message name -> (decoder, clock).
DECODERS: dict[str, tuple[Decoder, str | None]] = {
    "HEARTBEAT": (VehicleTelemetry.heartbeat, None),
    "ATTITUDE": (VehicleTelemetry.attitude, CLOCK_MS),
    "ATTITUDE_QUATERNION": (VehicleTelemetry.attitude_quaternion, CLOCK_MS),
    "HIGHRES_IMU": (VehicleTelemetry.highres_imu, CLOCK_US),
    "HIL_SENSOR": (VehicleTelemetry.hil_sensor, CLOCK_US),
    "SCALED_IMU": (VehicleTelemetry.scaled_imu, CLOCK_MS),
    "RAW_IMU": (VehicleTelemetry.raw_imu, CLOCK_US),
    "SCALED_PRESSURE": (VehicleTelemetry.scaled_pressure, CLOCK_MS),
    "SERVO_OUTPUT_RAW": (VehicleTelemetry.servo_output_raw, CLOCK_US32),
    "ACTUATOR_OUTPUT_STATUS": (VehicleTelemetry.actuator_output_status, CLOCK_US),
    "LOCAL_POSITION_NED": (VehicleTelemetry.local_position_ned, CLOCK_MS),
    "GPS_RAW_INT": (VehicleTelemetry.gps_raw_int, CLOCK_US_OR_UNIX),
    "ATTITUDE_TARGET": (VehicleTelemetry.attitude_target, CLOCK_MS),
    "POSITION_TARGET_LOCAL_NED": (VehicleTelemetry.position_target_local_ned, CLOCK_MS),
    "SYS_STATUS": (VehicleTelemetry.sys_status, None),
    "HIL_ACTUATOR_CONTROLS": (VehicleTelemetry.hil_actuator_controls, CLOCK_US),
    "HIL_STATE_QUATERNION": (VehicleTelemetry.hil_state_quaternion, CLOCK_US),
}
