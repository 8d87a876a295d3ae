"""PX4 ULog topics (as pyulog loads them) into the flight schema's topics.

:data:`TOPICS` has one :class:`UlogTopic` per schema topic: the ULog topics it can come from,
the columns copied (each with its conversion) and, where a topic needs more than copies, a
small named function for the rest; :func:`extract` reads any of them, :func:`topic_tables`
all, noting what was repaired or chosen. actuator_outputs (every instance) is
:func:`actuator_outputs`. Conventions:

* time: ``timestamp_sample`` where a topic has it (the sensor's sample time), else
  ``timestamp``; integer microseconds are first put in order (a stable sort: backward stamps
  of out-of-order or appended data), rows repeating the previous stamp are dropped;
* one instance (multi_id 0) of each topic, except actuator_outputs (every instance, ``port``
  = instance); the other instances are named in the notes;
* field names of several PX4 generations (1.4 to 1.16): e.g. the magnetometer in
  sensor_combined (old) or vehicle_magnetometer / sensor_mag, attitude setpoints as
  roll_body.. or q_d, sensor_baro in mbar (old) or Pa.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from analysis.model.frames import quaternion_to_euler as quat_to_euler_zyx
from flightdata import schema
from flightdata.topics import Table, table
from replay.formats.px4_names import (
    ARMING_STATE_ARMED,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_STATE_ACTIVE,
    MAV_STATE_STANDBY,
    nav_state_mode,
)

if TYPE_CHECKING:
    from pyulog import ULog

INVALID_RELATIVE = 0x7FFFFFFF  # PX4's RELATIVE_TIMESTAMP_INVALID
MAV_AUTOPILOT_PX4 = 12
#: HIGHRES_IMU fields_updated bits: accel xyz, gyro xyz (0-5); mag xyz (6-8)
ACCEL_GYRO_BITS = 0x3F
MAG_BITS = 0x1C0
MAV_FRAME_LOCAL_NED = 1


@dataclass
class UlogData:
    """The loaded log, its time base and what the conversions noticed."""

    datasets: dict[tuple[str, int], dict[str, np.ndarray]]
    boot_time: bool  # False: the stamps are Unix time
    sysid: float
    parameters: dict[str, float]
    notes: list[str] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)
    backward: dict[str, int] = field(default_factory=dict)  # topic -> backward stamps
    repeated: dict[str, int] = field(default_factory=dict)  # topic -> repeated stamps dropped

    @classmethod
    def from_ulog(cls, ulog: ULog, boot_time: bool, parameters: dict[str, float]) -> UlogData:
        datasets = {(d.name, d.multi_id): d.data for d in ulog.data_list}
        return cls(datasets, boot_time, float(parameters.get("MAV_SYS_ID", 1)), parameters)

    def instances(self, name: str) -> list[int]:
        return sorted(m for (n, m) in self.datasets if n == name)

    def get(self, name: str, multi: int = 0) -> dict[str, np.ndarray] | None:
        d = self.datasets.get((name, multi))
        return d if d is not None and len(d.get("timestamp", ())) else None

    def first(self, topic: str, *names: str) -> tuple[str, dict[str, np.ndarray]] | None:
        """The first of ``names`` the log has (instance 0), noting other instances."""
        for name in names:
            d = self.get(name)
            if d is not None:
                others = [m for m in self.instances(name) if m != 0]
                if others:
                    self.notes.append(f"{topic}: {name} has {len(others) + 1} instances; "
                                      "instance 0 used")
                self.sources[topic] = name
                return name, d
        return None

    def ordered(self, topic: str, d: dict[str, np.ndarray], us: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """(row order, stamps in it): sorted by stamp, repeated stamps dropped, noted."""
        if us is None:
            us = stamp_us(d)
        order = np.argsort(us, kind="stable")
        backward = int(np.count_nonzero(np.diff(us) < 0))
        s = us[order]
        keep = np.concatenate([[True], np.diff(s) != 0]) if s.shape[0] else s.astype(bool)
        repeated = int(s.shape[0] - np.count_nonzero(keep))
        if backward:
            self.backward[topic] = self.backward.get(topic, 0) + backward
        if repeated:
            self.repeated[topic] = self.repeated.get(topic, 0) + repeated
        return order[keep], s[keep]

    def times(self, us: np.ndarray) -> dict[str, Any]:
        t = us.astype(np.float64) * 1e-6
        return {"t": t, "t_boot_s": t if self.boot_time else np.nan, "sysid": self.sysid}


def stamp_us(d: dict[str, np.ndarray]) -> np.ndarray:
    """``timestamp_sample`` where present and set, else ``timestamp`` (int64 us)."""
    ts = d["timestamp"].astype(np.int64)
    sample = d.get("timestamp_sample")
    if sample is None:
        return ts
    sample = sample.astype(np.int64)
    return np.where(sample > 0, sample, ts)


def col(d: dict[str, np.ndarray], name: str, order: np.ndarray) -> np.ndarray | None:
    values = d.get(name)
    return None if values is None else values[order].astype(np.float64)


def cols(d: dict[str, np.ndarray], pattern: str, count: int, order: np.ndarray
         ) -> list[np.ndarray] | None:
    """Fields ``pattern.format(i)`` for i < count, or None if the first is missing."""
    if pattern.format(0) not in d:
        return None
    n = order.shape[0]
    return [d[pattern.format(i)][order].astype(np.float64) if pattern.format(i) in d
            else np.full(n, np.nan) for i in range(count)]


def first_col(d: dict[str, np.ndarray], order: np.ndarray, *names: str) -> np.ndarray | None:
    for name in names:
        values = col(d, name, order)
        if values is not None:
            return values
    return None


def _euler(q: list[np.ndarray]) -> np.ndarray:
    return quat_to_euler_zyx(np.column_stack(q))


# --- the table ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Found:
    """The ULog topic a schema topic is read from: its fields ``d`` (ULog topic ``name``,
    instance 0), the row order that puts them in time order and their stamps ``us`` in it, and
    the schema tables read before it."""

    data: UlogData
    name: str
    d: dict[str, np.ndarray]
    order: np.ndarray
    us: np.ndarray
    tables: Mapping[str, Table]

    def col(self, name: str) -> np.ndarray | None:
        return col(self.d, name, self.order)

    def cols(self, pattern: str, count: int) -> list[np.ndarray] | None:
        return cols(self.d, pattern, count, self.order)


#: The columns a topic needs more than copies for, from what was found; None: no table.
Special = Callable[[Found], dict[str, Any] | None]


@dataclass(frozen=True)
class Column:
    """A schema column copied from the first of ``fields`` the ULog topic has (NaN when it has
    none), through ``convert`` when given."""

    name: str
    fields: tuple[str, ...]
    convert: Callable[[np.ndarray], np.ndarray] | None = None


def _copies(*names: str, **renamed: str) -> tuple[Column, ...]:
    """Columns named as their ULog fields (``names``) or renamed (column=field)."""
    return tuple(Column(n, (n,)) for n in names) + tuple(
        Column(n, (f,)) for n, f in renamed.items())


@dataclass(frozen=True)
class UlogTopic:
    """How one schema topic is read from a ULog (see :func:`extract`).

    ``sources``: the ULog topics it can come from (the first the log has is read, instance 0);
    ``columns`` copied, ``fixed`` values, ``special`` the rest (None from it: no table);
    ``also``: more schema topics made of the same columns (each takes those its schema has);
    ``stamps``: the rows' stamps (us); ``missing``: the table when no source is there."""

    topic: str
    sources: tuple[str, ...]
    columns: tuple[Column, ...] = ()
    fixed: tuple[tuple[str, float], ...] = ()
    special: Special | None = None
    also: tuple[str, ...] = ()
    stamps: Callable[[dict[str, np.ndarray]], np.ndarray] = stamp_us
    missing: Callable[[UlogData], Table | None] | None = None


def extract(data: UlogData, spec: UlogTopic, tables: Mapping[str, Table]) -> dict[str, Table]:
    """``spec``'s table (and its ``also`` tables) from the log, or none; ``tables``: the ones
    read before (the IMU's rows carry the magnetometer's readings)."""
    found = data.first(spec.topic, *spec.sources)
    if found is None:
        alone = None if spec.missing is None else spec.missing(data)
        return {} if alone is None else {spec.topic: alone}
    name, d = found
    order, us = data.ordered(spec.topic, d, spec.stamps(d))
    f = Found(data, name, d, order, us, tables)
    special = {} if spec.special is None else spec.special(f)
    if special is None:
        return {}
    columns: dict[str, Any] = {**data.times(us), **dict(spec.fixed)}
    for c in spec.columns:
        values = first_col(d, order, *c.fields)
        columns[c.name] = values if values is None or c.convert is None else c.convert(values)
    columns.update(special)
    if not spec.also:
        return {spec.topic: table(spec.topic, columns)}
    names = {t: schema.TOPICS_BY_NAME[t].all_column_names for t in (spec.topic, *spec.also)}
    unknown = set(columns).difference(*names.values())
    if unknown:  # a reader's mistake, not the log's
        raise KeyError(f"topics {', '.join(names)} have no columns {sorted(unknown)}")
    for t in spec.also:
        data.sources[t] = name
    return {t: table(t, {k: v for k, v in columns.items() if k in have})
            for t, have in names.items()}


def topic_tables(data: UlogData) -> dict[str, Table]:
    """Every schema topic of :data:`TOPICS` the log has, read in that order; listed with the
    IMU first, as a flight lists them (it is read after the magnetometer)."""
    tables: dict[str, Table] = {}
    for spec in TOPICS:
        tables.update(extract(data, spec, tables))
    return dict(sorted(tables.items(), key=lambda item: item[0] != "imu"))


def _timestamp_us(d: dict[str, np.ndarray]) -> np.ndarray:
    """``timestamp`` (int64 us), the IMU's: sensor_combined's gyro time."""
    return d["timestamp"].astype(np.int64)


def _positive(values: np.ndarray) -> np.ndarray:
    return np.where(values > 0, values, np.nan)


def _non_negative(values: np.ndarray) -> np.ndarray:
    return np.where(values >= 0, values, np.nan)


def _percent(fraction: np.ndarray) -> np.ndarray:
    return np.where(fraction >= 0, fraction * 100.0, np.nan)


def _utc_seconds(usec: np.ndarray) -> np.ndarray:
    return np.where(usec > 0, usec * 1e-6, np.nan)


# --- sensors ---------------------------------------------------------------------------------
def _mag_xyz(f: Found) -> dict[str, Any] | None:
    calibrated = f.name == "vehicle_magnetometer"
    xyz = f.cols("magnetometer_ga[{}]", 3) if calibrated else [f.col(a) for a in "xyz"]
    if xyz is None or any(v is None for v in xyz):
        return None
    return {"mag_x": xyz[0], "mag_y": xyz[1], "mag_z": xyz[2],
            "calibrated": 1.0 if calibrated else 0.0}


def _mag_in_sensor_combined(data: UlogData) -> Table | None:
    """PX4 before 1.8: the magnetometer rides in sensor_combined; a new reading is where its
    own stamp (timestamp + magnetometer_timestamp_relative) changes."""
    sc = data.get("sensor_combined")
    if sc is None or "magnetometer_ga[0]" not in sc:
        return None
    rel = sc["magnetometer_timestamp_relative"].astype(np.int64)
    valid = rel != INVALID_RELATIVE
    us = sc["timestamp"].astype(np.int64) + np.where(valid, rel, 0)
    fields = [sc[f"magnetometer_ga[{i}]"].astype(np.float64) for i in range(3)]
    fresh = valid & (np.linalg.norm(np.column_stack(fields), axis=1) > 0)
    if not fresh.any():
        return None
    idx = np.flatnonzero(fresh)
    keep = np.concatenate([[True], np.diff(us[idx]) != 0])
    idx = idx[keep]
    order, us2 = data.ordered("mag", sc, us[idx])
    data.sources["mag"] = "sensor_combined (magnetometer_ga)"
    return table("mag", {**data.times(us2), "mag_x": fields[0][idx][order],
                         "mag_y": fields[1][idx][order], "mag_z": fields[2][idx][order],
                         "mag_id": 0.0, "calibrated": 1.0})


def _imu_columns(f: Found) -> dict[str, Any] | None:
    """Gyro and accelerometer (the accelerometer put on the gyro's times where it was stamped
    apart), and the magnetometer's readings on the IMU rows."""
    gyro = f.cols("gyro_rad[{}]", 3)
    accel = f.cols("accelerometer_m_s2[{}]", 3)
    if gyro is None or accel is None:
        return None
    us = f.us
    rel = f.col("accelerometer_timestamp_relative")
    if rel is not None:
        invalid = rel == INVALID_RELATIVE
        for a in accel:
            a[invalid] = np.nan
        offset = np.where(invalid, 0, rel).astype(np.int64)
        if np.any(offset != 0):
            # the accelerometer sampled at its own time: put it on the gyro's
            ta = us + offset
            ok = ~invalid
            sa = np.argsort(ta[ok], kind="stable")
            for i, a in enumerate(accel):
                accel[i] = np.interp(us, ta[ok][sa], a[ok][sa], left=np.nan, right=np.nan)
            f.data.notes.append("imu: accelerometer stamped apart from the gyro (up to "
                                f"{np.abs(offset).max() / 1e3:.1f} ms): interpolated onto the "
                                "gyro times")
    n = us.shape[0]
    finite = np.isfinite(np.column_stack(accel + gyro)).all(axis=1)
    updated = np.where(finite, float(ACCEL_GYRO_BITS), 0.0)
    mxyz = [np.full(n, np.nan) for _ in range(3)]
    mag_table = f.tables.get("mag")
    if mag_table is not None and n:
        # each reading on the first IMU row at or after it (the last wins on a shared row)
        k = np.searchsorted(us * 1e-6, mag_table["t"], side="left")
        inside = k < n
        for i, axis in enumerate("xyz"):
            mxyz[i][k[inside]] = mag_table[f"mag_{axis}"][inside]
        updated[k[inside]] += MAG_BITS
    return {"accel_x": accel[0], "accel_y": accel[1], "accel_z": accel[2], "gyro_x": gyro[0],
            "gyro_y": gyro[1], "gyro_z": gyro[2], "mag_x": mxyz[0], "mag_y": mxyz[1],
            "mag_z": mxyz[2], "fields_updated": updated}


def _baro_pressure(f: Found) -> dict[str, Any] | None:
    if f.name == "vehicle_air_data":
        p = f.col("baro_pressure_pa")
        temp = f.col("baro_temp_celcius")
    else:
        p = f.col("pressure")
        temp = f.col("temperature")
        if p is not None and p.size and np.nanmedian(p) < 2000.0:
            p = p * 100.0  # PX4 before 1.10 logged sensor_baro in mbar
            f.data.notes.append("baro: sensor_baro.pressure in mbar (PX4 < 1.10): converted "
                                "to Pa")
    if p is None:
        return None
    if not np.any(p > 0):
        f.data.notes.append(f"baro: {f.name} reads 0 (no barometer)")
    return {"pressure_pa": p, "temperature_c": temp}


def _baro_altitude_only(data: UlogData) -> None:
    sc = data.get("sensor_combined")
    if sc is not None and "baro_alt_meter" in sc and np.any(sc["baro_alt_meter"] != 0):
        data.notes.append("baro: logged as an altitude only (sensor_combined."
                          "baro_alt_meter), no pressure: no baro topic")


def _gps_position(f: Found) -> dict[str, Any]:
    """Degrees and metres (PX4 >= 1.14), else 1e-7 degrees and millimetres (lat, lon, alt)."""
    lat = f.col("latitude_deg")
    lon = f.col("longitude_deg")
    if lat is None and "lat" in f.d:
        lat, lon = f.col("lat") * 1e-7, f.col("lon") * 1e-7
    alt = f.col("altitude_msl_m")
    if alt is None and "alt" in f.d:
        alt = f.col("alt") * 1e-3
    return {"lat_deg": lat, "lon_deg": lon, "alt_m": alt}


# --- estimates ---------------------------------------------------------------------------------
_RATES = _copies(roll_rate="rollspeed", pitch_rate="pitchspeed", yaw_rate="yawspeed")


def _attitude_angles(f: Found) -> dict[str, Any] | None:
    """Euler angles and the quaternion (attitude and attitude_quaternion), PX4's resets."""
    q = f.cols("q[{}]", 4)
    if q is None:
        return None
    e = _euler(q)
    return {"roll": e[:, 0], "pitch": e[:, 1], "yaw": e[:, 2], "q_w": q[0], "q_x": q[1],
            "q_y": q[2], "q_z": q[3], "yaw_reset": _yaw_resets(f)}


def _yaw_resets(f: Found) -> np.ndarray | float:
    """The yaw step of each of PX4's attitude resets at the sample where its
    ``quat_reset_counter`` changes (``delta_q_reset``: the rotation applied), else 0; NaN
    when the log does not say."""
    counter = f.col("quat_reset_counter")
    dq = f.cols("delta_q_reset[{}]", 4)
    if counter is None or dq is None:
        return math.nan
    steps = np.zeros(counter.size)
    at = np.flatnonzero(np.diff(counter) != 0) + 1
    w, x, y, z = (q[at] for q in dq)
    steps[at] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return steps


def _estimator_sources(f: Found) -> dict[str, Any] | None:
    """What EKF2 fused: estimator_status_flags' ``cs_*`` fields (PX4 1.13 on), or the bits of
    estimator_status.control_mode_flags (before)."""
    out: dict[str, Any] = {}
    if f.name == "estimator_status_flags":
        for name, _ in schema.ESTIMATOR_SOURCES:
            value = f.col(f"cs_{name}")
            if value is None and name == "gps":  # PX4 1.14 calls it cs_gnss_pos
                value = f.col("cs_gnss_pos")
            if value is not None:
                out[name] = value.astype(np.float64)
    else:
        flags = f.col("control_mode_flags")
        if flags is None:
            return None
        flags = flags.astype(np.uint64)
        for name, bit in schema.ESTIMATOR_SOURCE_BITS.items():
            out[name] = ((flags >> np.uint64(bit)) & np.uint64(1)).astype(np.float64)
    return out or None


#: PX4's older names of an aid source topic (1.13: gps for gnss)
_AID_OLD_NAMES = {"gnss_yaw": ("gps_yaw",), "gnss_hgt": ("gps_hgt",), "gnss_pos": ("gps_pos",),
                  "gnss_vel": ("gps_vel",)}


def _aid_source(dim: int, f: Found) -> dict[str, Any] | None:
    """An aid source's observation, innovation and test ratio per axis (PX4's ``name`` for one
    axis, ``name[i]`` for more), fused and rejected."""
    out: dict[str, Any] = {}
    for i, axis in enumerate(schema.aid_columns(dim)):
        for name in ("observation", "observation_variance", "innovation",
                     "innovation_variance", "test_ratio"):
            value = f.col(name if dim == 1 else f"{name}[{i}]")
            if value is None:
                return None
            out[f"{name}{axis}"] = value.astype(np.float64)
    for name, field_name in (("fused", "fused"), ("rejected", "innovation_rejected")):
        value = f.col(field_name)
        out[name] = (np.full(f.us.shape[0], np.nan) if value is None
                     else value.astype(np.float64))
    return out


def _truth(f: Found) -> dict[str, Any] | None:
    """The simulator's attitude, with its position and velocity (logged at their own, lower
    rates) interpolated onto the attitude's times, NaN outside their span."""
    q = f.cols("q[{}]", 4)
    if q is None:
        return None
    e = _euler(q)
    out: dict[str, Any] = {"roll": e[:, 0], "pitch": e[:, 1], "yaw": e[:, 2],
                           "q_w": q[0], "q_x": q[1], "q_y": q[2], "q_z": q[3]}
    t = f.us.astype(np.float64)
    data = f.data
    for name, fields in (("vehicle_local_position_groundtruth",
                          {"vn": "vx", "ve": "vy", "vd": "vz"}),
                         ("vehicle_global_position_groundtruth",
                          {"lat_deg": "lat", "lon_deg": "lon", "alt_m": "alt"})):
        g = data.get(name)
        if g is None:
            continue
        go, gus = data.ordered("truth", g)
        for key, fname in fields.items():
            v = col(g, fname, go)
            if v is not None:
                out[key] = np.interp(t, gus.astype(np.float64), v, left=np.nan, right=np.nan)
        data.sources["truth"] += f" + {name} (interpolated)"
    if _altitude_against_its_own_velocity(data.times(f.us)["t"], out):
        out["alt_m"] = -out["alt_m"]
        data.notes.append("truth: vehicle_global_position_groundtruth.alt falls as its own "
                          "vel_d says it climbs (PX4 1.7's simulator): its sign is flipped")
    return out


def _altitude_against_its_own_velocity(t: np.ndarray, out: dict[str, Any]) -> bool:
    """The ground truth's altitude runs against its own vertical velocity: alt - alt_0
    follows +integral(vd) (down) rather than -integral(vd), over a climb of a metre or more.
    Old PX4 SITL logs (1.7) wrote the simulator's z with the wrong sign."""
    alt, vd = out.get("alt_m"), out.get("vd")
    if not isinstance(alt, np.ndarray) or not isinstance(vd, np.ndarray):
        return False
    ok = np.isfinite(alt) & np.isfinite(vd) & np.isfinite(t)
    if np.count_nonzero(ok) < 10:
        return False
    tt, a, v = t[ok], alt[ok], vd[ok]
    down = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(tt))])
    rise = a - a[0]
    if np.ptp(rise) < 1.0 or np.ptp(down) < 1.0:
        return False
    return float(np.corrcoef(rise, down)[0, 1]) > 0.9


# --- control ---------------------------------------------------------------------------------
def _setpoint_angles(f: Found) -> dict[str, Any] | None:
    """roll_body.. (PX4 < 1.14) or from q_d; the thrust, or the norm of thrust_body (PX4 >=
    1.11: a body-frame vector)."""
    if "roll_body" in f.d:
        euler = [f.col(k) for k in ("roll_body", "pitch_body", "yaw_body")]
    else:
        q = f.cols("q_d[{}]", 4)
        if q is None:
            return None
        e = _euler(q)
        euler = [e[:, 0], e[:, 1], e[:, 2]]
    thrust = f.col("thrust")
    body = f.cols("thrust_body[{}]", 3)
    if thrust is None and body is not None:
        thrust = np.sqrt(body[0] ** 2 + body[1] ** 2 + body[2] ** 2)
    return {"roll": euler[0], "pitch": euler[1], "yaw": euler[2], "thrust": thrust}


def _setpoint_acceleration(f: Found) -> dict[str, Any]:
    acc = f.cols("acceleration[{}]", 3) or [f.col(k) for k in ("acc_x", "acc_y", "acc_z")]
    return {"afx": acc[0], "afy": acc[1], "afz": acc[2]}


def _status_modes(f: Found) -> dict[str, Any]:
    """Armed, the MAVLink mode and state PX4 reports for its nav_state, the vehicle type."""
    armed = (f.col("arming_state") == ARMING_STATE_ARMED).astype(np.float64)
    nav = f.col("nav_state")
    n = f.us.shape[0]
    modes = np.empty(n, dtype=object)
    custom = np.zeros(n)
    if nav is not None:
        for value in np.unique(nav):
            name, cm = nav_state_mode(int(value))
            where = nav == value
            modes[where] = name
            custom[where] = cm
    else:
        modes[:] = ""
    mav_type = f.data.parameters.get("MAV_TYPE")
    return {"armed": armed,
            "base_mode": MAV_MODE_FLAG_CUSTOM_MODE_ENABLED + armed * MAV_MODE_FLAG_SAFETY_ARMED,
            "custom_mode": custom, "mode": modes,
            "system_status": np.where(armed > 0, MAV_STATE_ACTIVE, MAV_STATE_STANDBY),
            "vehicle_type": np.nan if mav_type is None else float(mav_type)}


def _rate_setpoint_thrust(f: Found) -> dict[str, Any]:
    """The collective thrust: ``thrust`` (PX4 < 1.11) or the norm of ``thrust_body``."""
    thrust = f.col("thrust")
    body = f.cols("thrust_body[{}]", 3)
    if thrust is None and body is not None:
        thrust = np.sqrt(body[0] ** 2 + body[1] ** 2 + body[2] ** 2)
    return {"thrust": thrust}


def _angular_velocity(f: Found) -> dict[str, Any] | None:
    """vehicle_angular_velocity's ``xyz`` (PX4 1.11 on), else rate_ctrl_status's rollspeed..
    (PX4 1.9-1.10, which logged the controller's rates there)."""
    xyz = f.cols("xyz[{}]", 3)
    if xyz is None:
        xyz = [f.col(k) for k in ("rollspeed", "pitchspeed", "yawspeed")]
        if any(v is None for v in xyz):
            return None  # newer rate_ctrl_status carries the integrators only
    return {"roll_rate": xyz[0], "pitch_rate": xyz[1], "yaw_rate": xyz[2]}


def _estimator_checks(f: Found) -> dict[str, Any] | None:
    """The test ratios (``hdg_test_ratio`` was ``mag_test_ratio`` before PX4 1.11) and flags."""
    out: dict[str, Any] = {}
    for name, _ in schema.ESTIMATOR_TEST_RATIOS:
        value = f.col(f"{name}_test_ratio")
        if value is None and name == "hdg":
            value = f.col("mag_test_ratio")
        out[f"{name}_test_ratio"] = value
    for name, _ in schema.ESTIMATOR_FLAGS:
        out[name] = f.col(name)
    return out if any(v is not None for v in out.values()) else None


def _controls(prefix: str, count: int, f: Found) -> dict[str, Any] | None:
    """Normalised actuator controls ``control[i]`` as ``<prefix>1``..``<prefix><count>``."""
    values = f.cols("control[{}]", count)
    if values is None:
        return None
    return {f"{prefix}{i + 1}": v for i, v in enumerate(values)}


#: The schema topics, in the order they are read.
TOPICS: tuple[UlogTopic, ...] = (
    UlogTopic("mag", ("vehicle_magnetometer", "sensor_mag"), fixed=(("mag_id", 0.0),),
              special=_mag_xyz, missing=_mag_in_sensor_combined),
    UlogTopic("imu", ("sensor_combined",), stamps=_timestamp_us, special=_imu_columns,
              fixed=(("imu_id", 0.0), ("msg_id", float(schema.IMU_SOURCE_ULOG)),
                     ("raw_counts", 0.0))),
    UlogTopic("baro", ("vehicle_air_data", "sensor_baro"), special=_baro_pressure,
              missing=_baro_altitude_only),
    UlogTopic("gps", ("vehicle_gps_position", "sensor_gps"), special=_gps_position,
              columns=(*_copies("fix_type", vn="vel_n_m_s", ve="vel_e_m_s", vd="vel_d_m_s",
                                vel_valid="vel_ned_valid", speed_accuracy_m_s="s_variance_m_s",
                                eph_m="eph", epv_m="epv", satellites="satellites_used",
                                noise_per_ms="noise_per_ms",
                                jamming_indicator="jamming_indicator"),
                       Column("time_utc_s", ("time_utc_usec",), _utc_seconds))),
    UlogTopic("attitude", ("vehicle_attitude",), also=("attitude_quaternion",),
              columns=_RATES, fixed=(("from_quaternion", 1.0),), special=_attitude_angles),
    UlogTopic("local_position", ("vehicle_local_position",),
              columns=_copies("x", "y", "z", "vx", "vy", "vz", "xy_valid", "z_valid",
                              "v_xy_valid", "v_z_valid", eph_m="eph", epv_m="epv",
                              evh_m_s="evh", evv_m_s="evv")),
    UlogTopic("truth", ("vehicle_attitude_groundtruth",), columns=_RATES, special=_truth),
    UlogTopic("attitude_setpoint", ("vehicle_attitude_setpoint",), special=_setpoint_angles),
    UlogTopic("position_setpoint", ("vehicle_local_position_setpoint",),
              columns=_copies("x", "y", "z", "vx", "vy", "vz", "yaw", yaw_rate="yawspeed"),
              fixed=(("coordinate_frame", MAV_FRAME_LOCAL_NED),),
              special=_setpoint_acceleration),
    UlogTopic("status", ("vehicle_status",), columns=_copies("nav_state"),
              fixed=(("autopilot", MAV_AUTOPILOT_PX4), ("compid", 1.0)), special=_status_modes),
    UlogTopic("sys_status", ("battery_status",), columns=(
        Column("battery_voltage_v", ("voltage_filtered_v", "voltage_v"), _positive),
        Column("battery_current_a", ("current_filtered_a", "current_a"), _non_negative),
        Column("battery_remaining_pct", ("remaining",), _percent))),
    UlogTopic("actuator_motors", ("actuator_motors",), columns=_copies("reversible_flags"),
              special=partial(_controls, "motor", schema.N_MOTORS)),
    UlogTopic("actuator_servos", ("actuator_servos",),
              special=partial(_controls, "servo", schema.N_SERVOS)),
    UlogTopic("estimator_sources", ("estimator_status_flags", "estimator_status"),
              special=_estimator_sources),
    UlogTopic("rates_setpoint", ("vehicle_rates_setpoint",),
              columns=_copies(roll_rate="roll", pitch_rate="pitch", yaw_rate="yaw"),
              special=_rate_setpoint_thrust),
    UlogTopic("angular_velocity", ("vehicle_angular_velocity", "rate_ctrl_status"),
              special=_angular_velocity),
    UlogTopic("hover_thrust", ("hover_thrust_estimate",),
              columns=_copies("hover_thrust", "hover_thrust_var", "valid")),
    UlogTopic("estimator_checks", ("estimator_status",), special=_estimator_checks),
    *(UlogTopic(f"{schema.AID_TOPIC_PREFIX}{name}",
                tuple(f"estimator_aid_src_{n}" for n in (name, *_AID_OLD_NAMES.get(name, ()))),
                special=partial(_aid_source, dim))
      for name, dim, _, _ in schema.AID_SOURCES),
)


# --- outputs ---------------------------------------------------------------------------------
def output_unit(values: np.ndarray) -> str:
    """What an actuator_outputs instance's numbers are: "us" (PWM), "esc_raw" (beyond any
    PWM: UAVCAN / raw ESC commands), "unused" (all 0 or NaN)."""
    finite = values[np.isfinite(values)]
    if finite.size == 0 or not np.any(finite != 0):
        return "unused"
    if finite.max() > 2500.0:
        return "esc_raw"
    return "us"


def actuator_outputs(data: UlogData) -> tuple[Table | None, dict[int, str]]:
    """Every instance, ``port`` = instance; and each instance's unit."""
    parts: list[Table] = []
    units: dict[int, str] = {}
    for multi in data.instances("actuator_outputs"):
        d = data.get("actuator_outputs", multi)
        if d is None:
            continue
        order, us = data.ordered(f"actuator_outputs[{multi}]", d)
        n = us.shape[0]
        count = col(d, "noutputs", order)
        channels: dict[str, Any] = {}
        for i in range(schema.N_RAW_OUTPUTS):
            v = col(d, f"output[{i}]", order)
            if v is None:
                continue
            if count is not None:
                v = np.where(i < count, v, np.nan)
            channels[f"servo{i + 1}"] = v
        block = np.column_stack(list(channels.values())) if channels else np.empty((n, 0))
        units[multi] = output_unit(block)
        parts.append(table("actuator_outputs", {**data.times(us), **channels,
                                                "port": float(multi)}))
    if not parts:
        return None, units
    data.sources["actuator_outputs"] = "actuator_outputs" + (
        f" (instances {', '.join(map(str, units))})" if len(units) > 1 else "")
    merged = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.argsort(merged["t"], kind="stable")
    return {k: v[order] for k, v in merged.items()}, units
