"""The flight schema's rows of many MAVLink messages of one id at once: numpy over their
payloads, for a replay (:class:`replay.formats.mavlink_replay.ReplayDecoder`) and the live
station's batches of chunks (:meth:`flightdata.decoder.MavlinkDecoder.ingest_chunks`).

The live decoder (:mod:`flightdata.telemetry`) turns each message into one row in Python:
about 3.5 us a message, most of a tlog's reading time once the frames are split at compiled
speed. A replay has all frames at hand (and the live station a backlog's), so for the
messages a log carries most (IMU, attitude, GPS, pressure, outputs, battery, local position)
the rows are computed per id: the payloads
of all frames of the id, zero-padded to the message's size (MAVLink 2 drops trailing zeros, a
MAVLink 1 frame lacks the extensions: pymavlink pads both) and viewed through the message's
numpy dtype (:func:`payload_dtype`), then the decoder's formulas on whole columns.

Each ``_<message>`` below is the twin of the :class:`~flightdata.telemetry.VehicleTelemetry`
method of the same name, formula for formula, in the same order of operations and in float64
(every field is converted first: numpy 2 keeps float32 for ``float32 array * 100.0`` where
Python computes in double), with ``math``'s cosine and sine per value where the decoder calls
them (numpy's may differ in the last bit). ``tests/replay/test_mavlink_columns.py`` checks
every twin against its decoder on random payloads, bit for bit, and the replay with and
without them on every shared tlog; a decoder changed without its twin fails there.

What is left to the per-message path: messages with state between messages beyond the clock
(HEARTBEAT; ATTITUDE_QUATERNION, whose attitude fallback reads the time of the last
ATTITUDE), text (STATUSTEXT), what the replay's hook keeps (PARAM_VALUE, AUTOPILOT_VERSION)
and the rare ones.
"""

from __future__ import annotations

import math
import re
from collections import defaultdict, namedtuple
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
from numba import njit

from analysis.model.airframe import ACTUATOR_NAMES
from analysis.model.frames import euler_to_quaternion_scalar, quaternion_to_euler_scalar
from flightdata import schema
from flightdata.telemetry import (
    CLOCK_MS,
    DECODERS,
    NAN,
    UNIX_EPOCH_US_FLOOR,
    VehicleTelemetry,
)

_STRUCT_TO_NUMPY = {"Q": "<u8", "q": "<i8", "I": "<u4", "i": "<i4", "H": "<u2", "h": "<i2",
                    "B": "u1", "b": "i1", "f": "<f4", "d": "<f8"}
_TOKEN = re.compile(r"(\d*)([a-zA-Z])")


def payload_dtype(cls: type) -> np.dtype | None:
    """The numpy dtype of a pymavlink message class's payload (its ``unpacker`` format,
    packed, little-endian), fields by name; None when it has text (char) fields."""
    spec: Any = cls
    fields: list[tuple[Any, ...]] = []
    tokens = _TOKEN.findall(spec.unpacker.format.lstrip("<"))
    for (count, code), name in zip(tokens, spec.ordered_fieldnames, strict=True):
        if code not in _STRUCT_TO_NUMPY:
            return None
        n = int(count or 1)
        fields.append((name, _STRUCT_TO_NUMPY[code], (n,)) if n > 1 else
                      (name, _STRUCT_TO_NUMPY[code]))
    dtype = np.dtype(fields)
    return dtype if dtype.itemsize == spec.unpacker.size else None


@njit(cache=True, nogil=True)
def _gather(buf: np.ndarray, starts: np.ndarray, out: np.ndarray) -> None:
    """Row r of ``out`` (zeroed, uint8, one message's size wide): the payload of the frame at
    ``starts[r]``, cut or zero-padded to the width, as pymavlink pads it."""
    size = out.shape[1]
    for r in range(starts.size):
        start = starts[r]
        at = start + (10 if buf[start] == 0xFD else 6)
        n = min(np.int64(buf[start + 1]), size)
        for i in range(n):
            out[r, i] = buf[at + i]


def payloads(data: bytes, starts: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """The payloads of the (whole, checked) frames at ``starts`` of ``data``, as one record
    of ``dtype`` each."""
    out = np.zeros((starts.size, dtype.itemsize), dtype=np.uint8)
    _gather(np.frombuffer(data, dtype=np.uint8), starts, out)
    return out.view(dtype).reshape(starts.size)


class Fields:
    """A message's fields as float64 columns (``m.xacc``), as the decoders read them."""

    def __init__(self, records: np.ndarray) -> None:
        self._records = records

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            column = self._records[name]
        except (KeyError, ValueError):
            raise AttributeError(name) from None
        value = column.astype(np.float64)  # (under topic_rows' errstate)
        setattr(self, name, value)
        return value


#: A twin: (telemetry, fields, t ground, t boot) -> the row's columns (arrays or scalars).
Twin = Callable[[VehicleTelemetry, Fields, np.ndarray, np.ndarray], tuple[Any, ...]]


def _where(condition: np.ndarray, a: Any, b: Any) -> np.ndarray:
    return np.where(condition, a, b).astype(np.float64)


def _cos(x: np.ndarray) -> np.ndarray:
    return np.array([math.cos(v) for v in x.tolist()], dtype=np.float64)


def _sin(x: np.ndarray) -> np.ndarray:
    return np.array([math.sin(v) for v in x.tolist()], dtype=np.float64)


# --- the twins (flightdata.telemetry.VehicleTelemetry's decoders) ------------------------
def _attitude(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
              ) -> tuple[Any, ...]:
    return (t, tb, tel.sysid, m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed,
            0.0)


def _attitude_quaternion(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                         ) -> tuple[Any, ...]:
    return (t, tb, tel.sysid, m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed, m.yawspeed)


def _attitude_of_quaternion(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                            ) -> tuple[Any, ...]:
    """An ATTITUDE_QUATERNION's ``attitude`` row, where no ATTITUDE came for a while."""
    euler = [quaternion_to_euler_scalar(*v) for v in
             zip(m.q1.tolist(), m.q2.tolist(), m.q3.tolist(), m.q4.tolist(), strict=True)]
    roll, pitch, yaw = (np.array([e[k] for e in euler], dtype=np.float64) for k in range(3))
    return (t, tb, tel.sysid, roll, pitch, yaw, m.rollspeed, m.pitchspeed, m.yawspeed, 1.0)


def _highres_imu(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                 ) -> tuple[Any, ...]:
    return (t, tb, tel.sysid, m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro, m.xmag,
            m.ymag, m.zmag, m.temperature, m.abs_pressure * 100.0, m.fields_updated, m.id,
            schema.IMU_SOURCE_HIGHRES, 0.0)


def _hil_sensor(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                ) -> tuple[Any, ...]:
    return (t, tb, tel.sysid, m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro, m.xmag,
            m.ymag, m.zmag, m.temperature, m.abs_pressure * 100.0, m.fields_updated, m.id,
            schema.IMU_SOURCE_HIL_SENSOR, 0.0)


def _scaled_imu(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                ) -> tuple[Any, ...]:
    g = 9.80665e-3  # mG -> m/s^2
    return (t, tb, tel.sysid, m.xacc * g, m.yacc * g, m.zacc * g, m.xgyro * 1e-3,
            m.ygyro * 1e-3, m.zgyro * 1e-3, m.xmag * 1e-3, m.ymag * 1e-3, m.zmag * 1e-3,
            m.temperature * 0.01, NAN, NAN, 0.0, schema.IMU_SOURCE_SCALED, 0.0)


def _raw_imu(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
             ) -> tuple[Any, ...]:
    return (t, tb, tel.sysid, m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro, m.xmag,
            m.ymag, m.zmag, m.temperature * 0.01, NAN, NAN, m.id, schema.IMU_SOURCE_RAW, 1.0)


def _scaled_pressure(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                     ) -> tuple[Any, ...]:
    return (t, tb, tel.sysid, m.press_abs * 100.0, m.press_diff * 100.0,
            m.temperature * 0.01)


def _servo_output_raw(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                      ) -> tuple[Any, ...]:
    raw = tuple(getattr(m, f"servo{i}_raw") for i in range(1, 17))
    port0 = m.port == 0
    named = tuple(_where(port0, raw[i], NAN) for i in tel._actuator_index)
    return (t, tb, tel.sysid, *named, *raw, m.port)


def _local_position_ned(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                        ) -> tuple[Any, ...]:
    return (t, tb, tel.sysid, m.x, m.y, m.z, m.vx, m.vy, m.vz)


def _gps_raw_int(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                 ) -> tuple[Any, ...]:
    speed = _where(m.vel == 0xFFFF, NAN, m.vel * 1e-2)
    course = _where(m.cog == 0xFFFF, NAN, (m.cog * 1e-2) * (math.pi / 180.0))  # radians()

    def accuracy_m(value: np.ndarray) -> np.ndarray:
        return _where(value > 0, value * 1e-3, NAN)

    stamp = m.time_usec
    utc = _where(stamp > UNIX_EPOCH_US_FLOOR, stamp * 1e-6, NAN)
    return (t, tb, tel.sysid, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, speed * _cos(course),
            speed * _sin(course), NAN, 0.0, accuracy_m(m.vel_acc), accuracy_m(m.h_acc),
            accuracy_m(m.v_acc), m.fix_type,
            _where(m.satellites_visible == 255, NAN, m.satellites_visible), utc)


def _sys_status(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                ) -> tuple[Any, ...]:
    volts = _where(m.voltage_battery == 0xFFFF, NAN, m.voltage_battery * 1e-3)
    amps = _where(m.current_battery == -1, NAN, m.current_battery * 1e-2)
    remaining = _where(m.battery_remaining == -1, NAN, m.battery_remaining)
    return (t, tb, tel.sysid, volts, amps, remaining, m.load * 0.1, m.drop_rate_comm * 0.01,
            m.errors_comm, m.onboard_control_sensors_present,
            m.onboard_control_sensors_enabled, m.onboard_control_sensors_health)


def _attitude_target(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                     ) -> tuple[Any, ...]:
    q = m.q
    euler = [quaternion_to_euler_scalar(*v) for v in q.tolist()]  # math's, per value
    roll, pitch, yaw = (np.array([e[k] for e in euler], dtype=np.float64) for k in range(3))
    return (t, tb, tel.sysid, roll, pitch, yaw, m.body_roll_rate, m.body_pitch_rate,
            m.body_yaw_rate, m.thrust, m.type_mask)


def _position_target_local_ned(tel: VehicleTelemetry, m: Fields, t: np.ndarray,
                               tb: np.ndarray) -> tuple[Any, ...]:
    return (t, tb, tel.sysid, m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.yaw,
            m.yaw_rate, m.type_mask, m.coordinate_frame)


def _actuator_output_status(tel: VehicleTelemetry, m: Fields, t: np.ndarray, tb: np.ndarray
                            ) -> tuple[Any, ...]:
    values = m.actuator  # the dialect's 32 (topic_rows checks the topic has as many)
    return (t, tb, tel.sysid, m.active, *(values[:, k] for k in range(values.shape[1])))


@dataclass(frozen=True)
class ColumnDecoder:
    """What the replay needs of a message decoded in columns."""

    name: str  # the message
    topic: str
    twin: Twin
    #: its decoder checks the limits (``VehicleTelemetry.append``); RAW_IMU's does not
    checked: bool = True


#: Message -> its column decoder (the decoders' clocks are DECODERS's).
COLUMN_DECODERS: dict[str, ColumnDecoder] = {c.name: c for c in (
    ColumnDecoder("ATTITUDE", "attitude", _attitude),
    ColumnDecoder("ATTITUDE_QUATERNION", "attitude_quaternion", _attitude_quaternion),
    ColumnDecoder("HIGHRES_IMU", "imu", _highres_imu),
    ColumnDecoder("HIL_SENSOR", "imu", _hil_sensor),
    ColumnDecoder("SCALED_IMU", "imu", _scaled_imu),
    ColumnDecoder("RAW_IMU", "imu", _raw_imu, checked=False),
    ColumnDecoder("SCALED_PRESSURE", "baro", _scaled_pressure),
    ColumnDecoder("SERVO_OUTPUT_RAW", "actuator_outputs", _servo_output_raw),
    ColumnDecoder("LOCAL_POSITION_NED", "local_position", _local_position_ned),
    ColumnDecoder("GPS_RAW_INT", "gps", _gps_raw_int),
    ColumnDecoder("SYS_STATUS", "sys_status", _sys_status),
    ColumnDecoder("ATTITUDE_TARGET", "attitude_setpoint", _attitude_target),
    ColumnDecoder("POSITION_TARGET_LOCAL_NED", "position_setpoint", _position_target_local_ned),
    ColumnDecoder("ACTUATOR_OUTPUT_STATUS", "actuator_output_status", _actuator_output_status),
)}
assert set(COLUMN_DECODERS) <= set(DECODERS)
#: ATTITUDE_QUATERNION's second row, in ``attitude``, when no ATTITUDE came within
#: ``attitude_fallback_s`` (``VehicleTelemetry.attitude_quaternion``; :meth:`Columned.blocks`)
QUATERNION_FALLBACK = ColumnDecoder("ATTITUDE_QUATERNION", "attitude", _attitude_of_quaternion)

#: Topic -> every message whose decoder may write it (the schema's sources): a topic is
#: decoded in columns only while all of those in the frames at hand are.
WRITERS: dict[str, frozenset[str]] = {
    tp.name: frozenset(tp.sources) | frozenset(
        c.name for c in COLUMN_DECODERS.values() if c.topic == tp.name)
    for tp in schema.TOPICS}


def topic_rows(tel: VehicleTelemetry, decoder: ColumnDecoder, records: np.ndarray,
               t: np.ndarray, tb: np.ndarray) -> np.ndarray:
    """The rows (float64, one per message, the topic's live columns) of messages of one id
    and one vehicle: payload ``records`` (:func:`payloads`), ground and boot times."""
    with np.errstate(invalid="ignore"):  # a signalling NaN quietened, as struct does
        values = decoder.twin(tel, Fields(records), t, tb)
    topic = schema.TOPICS_BY_NAME[decoder.topic]
    if len(values) != len(topic.columns):
        raise ValueError(f"{decoder.name}: {len(values)} values for {len(topic.columns)} "
                         f"columns of {topic.name}")
    block = np.empty((records.shape[0], len(values)), dtype=np.float64)
    for j, value in enumerate(values):
        block[:, j] = value
    return block


def blank_invalid(topic: schema.Topic, block: np.ndarray, checked: np.ndarray
                  ) -> tuple[int, int]:
    """``VehicleTelemetry.append``'s check on rows ``block`` (those where ``checked``): a
    value beyond its column's limit, or NaN, becomes NaN. Returns (values blanked, the first
    row with one, -1 when none)."""
    bad_rows = np.zeros(block.shape[0], dtype=np.bool_)
    count = 0
    for j, column in enumerate(topic.columns):
        if column.limit is None:
            continue
        v = block[:, j]
        with np.errstate(invalid="ignore"):
            bad = ~((-column.limit <= v) & (v <= column.limit)) & checked
        if bad.any():
            v[bad] = NAN
            count += int(bad.sum())
            bad_rows |= bad
    return count, int(np.argmax(bad_rows)) if count else -1


#: A dialect's ids decoded in columns: id -> (its decoder, its payload dtype).
Plan = dict[int, tuple[ColumnDecoder, np.dtype]]
_PLANS: dict[str, Plan] = {}


def column_plan(module: ModuleType) -> Plan:
    """The ids of dialect ``module`` decoded in columns, with their decoders and dtypes."""
    plan = _PLANS.get(module.__name__)
    if plan is None:
        plan = _PLANS[module.__name__] = {}
        for msg_id, cls in module.mavlink_map.items():
            decoder = COLUMN_DECODERS.get(cls.msgname)
            dtype = payload_dtype(cls) if decoder is not None else None
            if decoder is not None and dtype is not None:
                plan[msg_id] = (decoder, dtype)
    return plan


def ids_in(ids: np.ndarray, wanted: Iterable[int]) -> np.ndarray:
    """``np.isin(ids, wanted)`` for the few ids of a batch's plan: a comparison each, a
    tenth of isin's time on a poll's few hundred frames (isin sorts)."""
    out = np.zeros(ids.shape, dtype=np.bool_)
    for msg_id in wanted:
        out |= ids == msg_id
    return out


def all_writers_columned(names: dict[int, str], ids: np.ndarray, message: np.ndarray,
                         columned: np.ndarray, plan: Plan) -> np.ndarray:
    """``columned`` (frames of ids ``ids``; ``message``: those that are messages) less the
    frames of topics some of whose writers among these frames are not columned: a topic's
    rows of a batch come one way or the other, so that they stay in arrival order."""
    present = {names[i]: i for i in set(ids[message].tolist())}
    for topic in {c.topic for c, _ in plan.values()}:
        writers = [i for name, i in present.items() if name in WRITERS[topic]]
        if not writers:
            continue
        writing = message & ids_in(ids, writers)
        if (writing & ~columned).any():
            columned = columned & ~writing
    return columned


class Columned:
    """The columned frames of a batch (their indices ``columned`` among frames starting at
    ``starts`` of ``data``, of ids ``ids``): per id where they are and their payloads; per
    frame (None, NaN for the others) the decoder's message, topic, clock and boot stamp as
    the decoder reads it (``time_boot_ms * 1e-3`` or ``time_usec * 1e-6``, in float64)."""

    def __init__(self, data: bytes, starts: np.ndarray, ids: np.ndarray, columned: np.ndarray,
                 plan: Plan) -> None:
        n = starts.shape[0]
        self.plan = plan
        self.by_id: dict[int, np.ndarray] = {}
        self.records: dict[int, np.ndarray] = {}
        self.names: list[str | None] = [None] * n
        self.topics: list[str | None] = [None] * n
        self.clocks: list[str | None] = [None] * n
        boots = np.full(n, math.nan)
        chosen = ids[columned]
        for msg_id in sorted(set(chosen.tolist())):
            where = self.by_id[msg_id] = columned[chosen == msg_id]
            decoder, dtype = plan[msg_id]
            records = self.records[msg_id] = payloads(data, starts[where], dtype)
            clock = DECODERS[decoder.name][1]
            if clock is CLOCK_MS:
                boots[where] = records["time_boot_ms"].astype(np.float64) * 1e-3
            elif clock is not None:
                boots[where] = records["time_usec"].astype(np.float64) * 1e-6
            for i in where.tolist():
                self.names[i], self.topics[i], self.clocks[i] = \
                    decoder.name, decoder.topic, clock
        self.boots: list[float] = boots.tolist()

    def values(self, msg_id: int) -> list[Any]:
        """The columned messages of ``msg_id``, in order, each as a named tuple of its
        fields as pymavlink gives them (Python numbers: a float32 widened exactly), for work
        that reads a message's fields one message at a time (``m.xacc``)."""
        records = self.records[msg_id]
        row = row_class(self.plan[msg_id][0].name, records.dtype)
        # column by column (an array field as lists of Python numbers, as pymavlink's)
        columns = [records[name].tolist() for name in records.dtype.names]
        return list(map(row._make, zip(*columns, strict=True)))

    def blocks(self, vehicles: dict[int, Any], sysids: np.ndarray, kept: np.ndarray,
               tg: np.ndarray, tb: np.ndarray,
               attitude_before: Mapping[int, float] | None = None
               ) -> Iterator[tuple[int, schema.Topic, np.ndarray, np.ndarray, np.ndarray]]:
        """Per vehicle and topic: (sysid, topic, its rows in the frames' order, each row's
        frame index, whether its decoder checks the limits), for the frames ``kept`` (those
        decoded: their vehicle known), with each frame's ground and boot times ``tg``,
        ``tb``. What the decoders leave behind in the telemetry (the last attitude's time
        and pose, the last position) is left there. ``attitude_before``: each vehicle's
        ``last_attitude_msg_t`` before these frames (default: as the telemetry has it now),
        for ATTITUDE_QUATERNION's fallback rows (:data:`QUATERNION_FALLBACK`)."""
        groups: dict[tuple[int, str], list[tuple[ColumnDecoder, np.ndarray, np.ndarray]]] = \
            defaultdict(list)
        for msg_id, where in self.by_id.items():
            decoder = self.plan[msg_id][0]
            ok = kept[where]
            for sysid in _vehicles(sysids[where[ok]]):
                mine = ok & (sysids[where] == sysid)
                groups[(sysid, decoder.topic)].append((decoder, where[mine],
                                                       self.records[msg_id][mine]))
        for (sysid, name), parts in list(groups.items()):
            if name == "attitude_quaternion":
                fallback = _fallback_part(vehicles[sysid].telemetry, parts,
                                          groups.get((sysid, "attitude"), []), tg,
                                          attitude_before)
                if fallback is not None:
                    groups[(sysid, "attitude")].append(fallback)
        for (sysid, name), parts in groups.items():
            telemetry = vehicles[sysid].telemetry
            topic = schema.TOPICS_BY_NAME[name]
            blocks, order, checked = [], [], []
            for decoder, where, recs in parts:
                blocks.append(topic_rows(telemetry, decoder, recs, tg[where], tb[where]))
                order.append(where)
                checked.append(np.full(where.size, decoder.checked))
                if decoder is not QUATERNION_FALLBACK:
                    left_behind(telemetry, decoder.name, blocks[-1])
            if name == "attitude":
                _attitude_left_behind(telemetry, parts, blocks)
            at = np.concatenate(order)
            arrival = np.argsort(at, kind="stable")
            yield (sysid, topic, np.concatenate(blocks)[arrival], at[arrival],
                   np.concatenate(checked)[arrival])


def _vehicles(sysids: np.ndarray) -> list[int]:
    """The distinct system ids of ``sysids``, sorted (one vehicle's, the usual case, without
    np.unique's sort)."""
    if sysids.size and (sysids != sysids[0]).any():
        return np.unique(sysids).tolist()
    return sysids[:1].tolist()


_ROWS: dict[tuple[str, np.dtype], type] = {}


def row_class(name: str, dtype: np.dtype) -> type:
    """A named tuple class of ``dtype``'s fields, its ``_type`` the message's name (as
    pymavlink's ``msg._type``)."""
    row = _ROWS.get((name, dtype))
    if row is None:
        row = _ROWS[(name, dtype)] = namedtuple(name, dtype.names)
        row._type = name
    return row


def _fallback_part(telemetry: VehicleTelemetry,
                   quaternions: list[tuple[ColumnDecoder, np.ndarray, np.ndarray]],
                   attitudes: list[tuple[ColumnDecoder, np.ndarray, np.ndarray]],
                   tg: np.ndarray, attitude_before: Mapping[int, float] | None
                   ) -> tuple[ColumnDecoder, np.ndarray, np.ndarray] | None:
    """The ATTITUDE_QUATERNIONs of one vehicle (``quaternions``: its parts of topic
    attitude_quaternion) that also give an ``attitude`` row: those more than
    ``attitude_fallback_s`` after the vehicle's last ATTITUDE (in ``attitudes``, or before
    these frames), as ``VehicleTelemetry.attitude_quaternion`` decides one by one."""
    where, records = quaternions[0][1], quaternions[0][2]
    att = [w for d, w, _ in attitudes if d.name == "ATTITUDE"]
    att_where = att[0] if att else np.zeros(0, dtype=np.intp)
    before = (telemetry.last_attitude_msg_t if attitude_before is None
              else attitude_before.get(telemetry.sysid, -math.inf))
    last = np.full(where.shape, before)  # the time of the last ATTITUDE before each
    if att_where.size:
        previous = np.searchsorted(att_where, where) - 1
        seen = previous >= 0
        last[seen] = tg[att_where[previous[seen]]]
    due = tg[where] - last > telemetry.config.attitude_fallback_s
    if not due.any():
        return None
    return QUATERNION_FALLBACK, where[due], records[due]


def _attitude_left_behind(telemetry: VehicleTelemetry,
                          parts: list[tuple[ColumnDecoder, np.ndarray, np.ndarray]],
                          blocks: list[np.ndarray]) -> None:
    """The pose the last attitude leaves (``telemetry.quaternion``): the last finite
    ATTITUDE's, or a later fallback ATTITUDE_QUATERNION's own quaternion (NaN or not, as
    one by one); and the last ATTITUDE's time."""
    best, pose = -1, None
    for (decoder, where, records), block in zip(parts, blocks, strict=True):
        if decoder is QUATERNION_FALLBACK:
            k = int(where[-1])
            if k > best:
                r = records[-1]
                best, pose = k, tuple(float(r[f]) for f in ("q1", "q2", "q3", "q4"))
            continue
        telemetry.last_attitude_msg_t = float(block[-1, 0])
        roll, pitch, yaw = block[:, 3], block[:, 4], block[:, 5]
        finite = np.flatnonzero(np.isfinite(roll + pitch + yaw))
        if finite.size and int(where[finite[-1]]) > best:
            k = finite[-1]
            best, pose = int(where[k]), euler_to_quaternion_scalar(
                float(roll[k]), float(pitch[k]), float(yaw[k]))
    if pose is not None:
        telemetry.quaternion = pose


def left_behind(telemetry: VehicleTelemetry, name: str, block: np.ndarray) -> None:
    """What the decoder of ``name`` keeps of its last message (``block``: its rows), but an
    attitude's (:func:`_attitude_left_behind`)."""
    if name == "LOCAL_POSITION_NED":
        telemetry.position_ned = (float(block[-1, 3]), float(block[-1, 4]),
                                  float(block[-1, 5]))
    elif name == "SERVO_OUTPUT_RAW":  # the named PWMs follow t, t_boot_s, sysid
        telemetry.outputs = tuple(block[-1, 3:3 + len(ACTUATOR_NAMES)].tolist())
