"""PX4 ULog topics (as pyulog loads them) into the flight schema's topics.

One function per schema topic; each takes a :class:`UlogData` and returns the topic's table
(or None when the log has nothing for it) and notes what it repaired or chose. Conventions:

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
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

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
    def from_ulog(cls, ulog: Any, boot_time: bool, parameters: dict[str, float]) -> UlogData:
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


# --- sensors ---------------------------------------------------------------------------------
def mag(data: UlogData) -> Table | None:
    found = data.first("mag", "vehicle_magnetometer", "sensor_mag")
    if found is not None:
        name, d = found
        order, us = data.ordered("mag", d)
        xyz = (cols(d, "magnetometer_ga[{}]", 3, order) if name == "vehicle_magnetometer"
               else [col(d, a, order) for a in "xyz"])
        if xyz is None or any(v is None for v in xyz):
            return None
        calibrated = 1.0 if name == "vehicle_magnetometer" else 0.0
        return table("mag", {**data.times(us), "mag_x": xyz[0], "mag_y": xyz[1],
                             "mag_z": xyz[2], "mag_id": 0.0, "calibrated": calibrated})
    sc = data.get("sensor_combined")
    if sc is None or "magnetometer_ga[0]" not in sc:
        return None
    # PX4 before 1.8: the magnetometer rides in sensor_combined; a new reading is where its
    # own stamp (timestamp + magnetometer_timestamp_relative) changes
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


def imu(data: UlogData, mag_table: Table | None) -> Table | None:
    found = data.first("imu", "sensor_combined")
    if found is None:
        return None
    _, d = found
    order, us = data.ordered("imu", d, d["timestamp"].astype(np.int64))
    gyro = cols(d, "gyro_rad[{}]", 3, order)
    accel = cols(d, "accelerometer_m_s2[{}]", 3, order)
    if gyro is None or accel is None:
        return None
    rel = col(d, "accelerometer_timestamp_relative", order)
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
            data.notes.append("imu: accelerometer stamped apart from the gyro (up to "
                              f"{np.abs(offset).max() / 1e3:.1f} ms): interpolated onto the "
                              "gyro times")
    n = us.shape[0]
    finite = np.isfinite(np.column_stack(accel + gyro)).all(axis=1)
    updated = np.where(finite, float(ACCEL_GYRO_BITS), 0.0)
    mxyz = [np.full(n, np.nan) for _ in range(3)]
    if mag_table is not None and n:
        # each reading on the first IMU row at or after it (the last wins on a shared row)
        k = np.searchsorted(us * 1e-6, mag_table["t"], side="left")
        inside = k < n
        for i, axis in enumerate("xyz"):
            mxyz[i][k[inside]] = mag_table[f"mag_{axis}"][inside]
        updated[k[inside]] += MAG_BITS
    return table("imu", {**data.times(us), "accel_x": accel[0], "accel_y": accel[1],
                         "accel_z": accel[2], "gyro_x": gyro[0], "gyro_y": gyro[1],
                         "gyro_z": gyro[2], "mag_x": mxyz[0], "mag_y": mxyz[1],
                         "mag_z": mxyz[2], "fields_updated": updated, "imu_id": 0.0,
                         "msg_id": float(schema.IMU_SOURCE_ULOG), "raw_counts": 0.0})


def baro(data: UlogData) -> Table | None:
    found = data.first("baro", "vehicle_air_data", "sensor_baro")
    if found is None:
        sc = data.get("sensor_combined")
        if sc is not None and "baro_alt_meter" in sc and np.any(sc["baro_alt_meter"] != 0):
            data.notes.append("baro: logged as an altitude only (sensor_combined."
                              "baro_alt_meter), no pressure: no baro topic")
        return None
    name, d = found
    order, us = data.ordered("baro", d)
    if name == "vehicle_air_data":
        p = col(d, "baro_pressure_pa", order)
        temp = col(d, "baro_temp_celcius", order)
    else:
        p = col(d, "pressure", order)
        temp = col(d, "temperature", order)
        if p is not None and p.size and np.nanmedian(p) < 2000.0:
            p = p * 100.0  # PX4 before 1.10 logged sensor_baro in mbar
            data.notes.append("baro: sensor_baro.pressure in mbar (PX4 < 1.10): converted "
                              "to Pa")
    if p is None:
        return None
    if not np.any(p > 0):
        data.notes.append(f"baro: {name} reads 0 (no barometer)")
    return table("baro", {**data.times(us), "pressure_pa": p, "temperature_c": temp})


def gps(data: UlogData) -> Table | None:
    found = data.first("gps", "vehicle_gps_position", "sensor_gps")
    if found is None:
        return None
    _, d = found
    order, us = data.ordered("gps", d)
    lat = col(d, "latitude_deg", order)
    lon = col(d, "longitude_deg", order)
    if lat is None and "lat" in d:
        lat, lon = col(d, "lat", order) * 1e-7, col(d, "lon", order) * 1e-7
    alt = col(d, "altitude_msl_m", order)
    if alt is None and "alt" in d:
        alt = col(d, "alt", order) * 1e-3
    utc = col(d, "time_utc_usec", order)
    if utc is not None:
        utc = np.where(utc > 0, utc * 1e-6, np.nan)
    return table("gps", {
        **data.times(us), "lat_deg": lat, "lon_deg": lon, "alt_m": alt,
        "vn": col(d, "vel_n_m_s", order), "ve": col(d, "vel_e_m_s", order),
        "vd": col(d, "vel_d_m_s", order), "vel_valid": col(d, "vel_ned_valid", order),
        "speed_accuracy_m_s": col(d, "s_variance_m_s", order), "eph_m": col(d, "eph", order),
        "epv_m": col(d, "epv", order), "fix_type": col(d, "fix_type", order),
        "satellites": col(d, "satellites_used", order), "time_utc_s": utc})


# --- estimates ---------------------------------------------------------------------------------
def attitude(data: UlogData) -> tuple[Table, Table] | None:
    found = data.first("attitude", "vehicle_attitude")
    if found is None:
        return None
    _, d = found
    order, us = data.ordered("attitude", d)
    q = cols(d, "q[{}]", 4, order)
    if q is None:
        return None
    data.sources["attitude_quaternion"] = "vehicle_attitude"
    e = _euler(q)
    rates = {"roll_rate": col(d, "rollspeed", order), "pitch_rate": col(d, "pitchspeed", order),
             "yaw_rate": col(d, "yawspeed", order)}
    times = data.times(us)
    att = table("attitude", {**times, "roll": e[:, 0], "pitch": e[:, 1], "yaw": e[:, 2],
                             **rates, "from_quaternion": 1.0,
                             "yaw_reset": _yaw_resets(d, order)})
    quat = table("attitude_quaternion", {**times, "q_w": q[0], "q_x": q[1], "q_y": q[2],
                                         "q_z": q[3], **rates})
    return att, quat


def _yaw_resets(d: dict[str, np.ndarray], order: np.ndarray) -> np.ndarray | float:
    """The yaw step of each of PX4's attitude resets at the sample where its
    ``quat_reset_counter`` changes (``delta_q_reset``: the rotation applied), else 0; NaN
    when the log does not say."""
    counter = col(d, "quat_reset_counter", order)
    dq = cols(d, "delta_q_reset[{}]", 4, order)
    if counter is None or dq is None:
        return math.nan
    steps = np.zeros(counter.size)
    at = np.flatnonzero(np.diff(counter) != 0) + 1
    w, x, y, z = (q[at] for q in dq)
    steps[at] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return steps


def local_position(data: UlogData) -> Table | None:
    found = data.first("local_position", "vehicle_local_position")
    if found is None:
        return None
    _, d = found
    order, us = data.ordered("local_position", d)
    names = {"x": "x", "y": "y", "z": "z", "vx": "vx", "vy": "vy", "vz": "vz",
             "xy_valid": "xy_valid", "z_valid": "z_valid", "v_xy_valid": "v_xy_valid",
             "v_z_valid": "v_z_valid", "eph_m": "eph", "epv_m": "epv", "evh_m_s": "evh",
             "evv_m_s": "evv"}
    return table("local_position", {**data.times(us),
                                    **{k: col(d, v, order) for k, v in names.items()}})


def truth(data: UlogData) -> Table | None:
    found = data.first("truth", "vehicle_attitude_groundtruth")
    if found is None:
        return None
    _, d = found
    order, us = data.ordered("truth", d)
    q = cols(d, "q[{}]", 4, order)
    if q is None:
        return None
    e = _euler(q)
    out: dict[str, Any] = {
        **data.times(us), "roll": e[:, 0], "pitch": e[:, 1], "yaw": e[:, 2],
        "roll_rate": col(d, "rollspeed", order), "pitch_rate": col(d, "pitchspeed", order),
        "yaw_rate": col(d, "yawspeed", order),
        "q_w": q[0], "q_x": q[1], "q_y": q[2], "q_z": q[3]}
    # position and velocity truth come at their own (lower) rates: interpolated onto the
    # attitude's times, NaN outside their span
    t = us.astype(np.float64)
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
    if _altitude_against_its_own_velocity(out):
        out["alt_m"] = -out["alt_m"]
        data.notes.append("truth: vehicle_global_position_groundtruth.alt falls as its own "
                          "vel_d says it climbs (PX4 1.7's simulator): its sign is flipped")
    return table("truth", out)


def _altitude_against_its_own_velocity(out: dict[str, Any]) -> bool:
    """The ground truth's altitude runs against its own vertical velocity: alt - alt_0
    follows +integral(vd) (down) rather than -integral(vd), over a climb of a metre or more.
    Old PX4 SITL logs (1.7) wrote the simulator's z with the wrong sign."""
    alt, vd = out.get("alt_m"), out.get("vd")
    if not isinstance(alt, np.ndarray) or not isinstance(vd, np.ndarray):
        return False
    t = out["t"] if isinstance(out.get("t"), np.ndarray) else None
    if t is None:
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
def attitude_setpoint(data: UlogData) -> Table | None:
    found = data.first("attitude_setpoint", "vehicle_attitude_setpoint")
    if found is None:
        return None
    _, d = found
    order, us = data.ordered("attitude_setpoint", d)
    if "roll_body" in d:
        euler = [col(d, k, order) for k in ("roll_body", "pitch_body", "yaw_body")]
    else:
        q = cols(d, "q_d[{}]", 4, order)
        if q is None:
            return None
        e = _euler(q)
        euler = [e[:, 0], e[:, 1], e[:, 2]]
    thrust = col(d, "thrust", order)
    body = cols(d, "thrust_body[{}]", 3, order)
    if thrust is None and body is not None:  # PX4 >= 1.11: a body-frame vector
        thrust = np.sqrt(body[0] ** 2 + body[1] ** 2 + body[2] ** 2)
    return table("attitude_setpoint", {**data.times(us), "roll": euler[0], "pitch": euler[1],
                                       "yaw": euler[2], "thrust": thrust})


def position_setpoint(data: UlogData) -> Table | None:
    found = data.first("position_setpoint", "vehicle_local_position_setpoint")
    if found is None:
        return None
    _, d = found
    order, us = data.ordered("position_setpoint", d)
    acc = cols(d, "acceleration[{}]", 3, order) or [col(d, k, order)
                                                    for k in ("acc_x", "acc_y", "acc_z")]
    return table("position_setpoint", {
        **data.times(us), **{k: col(d, k, order) for k in ("x", "y", "z", "vx", "vy", "vz")},
        "afx": acc[0], "afy": acc[1], "afz": acc[2], "yaw": col(d, "yaw", order),
        "yaw_rate": col(d, "yawspeed", order), "coordinate_frame": MAV_FRAME_LOCAL_NED})


def status(data: UlogData) -> Table | None:
    found = data.first("status", "vehicle_status")
    if found is None:
        return None
    _, d = found
    order, us = data.ordered("status", d)
    armed = (col(d, "arming_state", order) == ARMING_STATE_ARMED).astype(np.float64)
    nav = col(d, "nav_state", order)
    n = us.shape[0]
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
    mav_type = data.parameters.get("MAV_TYPE")
    return table("status", {
        **data.times(us), "armed": armed,
        "base_mode": MAV_MODE_FLAG_CUSTOM_MODE_ENABLED + armed * MAV_MODE_FLAG_SAFETY_ARMED,
        "custom_mode": custom, "mode": modes,
        "system_status": np.where(armed > 0, MAV_STATE_ACTIVE, MAV_STATE_STANDBY),
        "autopilot": MAV_AUTOPILOT_PX4,
        "vehicle_type": np.nan if mav_type is None else float(mav_type), "compid": 1.0,
        "nav_state": nav})


def sys_status(data: UlogData) -> Table | None:
    found = data.first("sys_status", "battery_status")
    if found is None:
        return None
    _, d = found
    order, us = data.ordered("sys_status", d)
    volts = first_col(d, order, "voltage_filtered_v", "voltage_v")
    amps = first_col(d, order, "current_filtered_a", "current_a")
    remaining = col(d, "remaining", order)
    if remaining is not None:
        remaining = np.where(remaining >= 0, remaining * 100.0, np.nan)
    if volts is not None:
        volts = np.where(volts > 0, volts, np.nan)
    if amps is not None:
        amps = np.where(amps >= 0, amps, np.nan)
    return table("sys_status", {**data.times(us), "battery_voltage_v": volts,
                                "battery_current_a": amps, "battery_remaining_pct": remaining})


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


def _normalised(data: UlogData, topic: str, source: str, prefix: str, count: int,
                extra: Callable[[dict[str, np.ndarray], np.ndarray], dict[str, Any]]
                ) -> Table | None:
    found = data.first(topic, source)
    if found is None:
        return None
    _, d = found
    order, us = data.ordered(topic, d)
    values = cols(d, "control[{}]", count, order)
    if values is None:
        return None
    return table(topic, {**data.times(us),
                         **{f"{prefix}{i + 1}": v for i, v in enumerate(values)},
                         **extra(d, order)})


def actuator_motors(data: UlogData) -> Table | None:
    return _normalised(data, "actuator_motors", "actuator_motors", "motor", schema.N_MOTORS,
                       lambda d, o: {"reversible_flags": col(d, "reversible_flags", o)})


def actuator_servos(data: UlogData) -> Table | None:
    return _normalised(data, "actuator_servos", "actuator_servos", "servo", schema.N_SERVOS,
                       lambda d, o: {})
