"""The flight schema: one set of topics, columns, units and time base for every data source.

The live ground station fills these topics from MAVLink; the log readers of the replay (ULog,
tlog, MCAP) are to produce the same topics with the same column names and units, so that a
plot, an estimator rerun or a comparison works on any of them unchanged.

Time base (every topic starts with these three columns):

* ``t``: ground time, seconds since the Unix epoch (float64). For a message that carries the
  vehicle's boot time it is that boot time mapped to the ground clock by
  :mod:`flightdata.timesync` (free of link jitter); otherwise the time of reception.
* ``t_boot_s``: the vehicle's own time stamp (seconds since its boot, as sent); NaN when the
  message carries none (HEARTBEAT, SYS_STATUS).
* ``sysid``: the MAVLink system id of the sender; everything is kept per vehicle.

Conventions: SI units (rad, rad/s, m, m/s, m/s^2, Pa, degC, gauss, V, A); NED world frame and
FRD body frame; Euler angles ZYX (roll phi, pitch theta, yaw psi); quaternions w, x, y, z;
actuator outputs in microseconds of PWM. A column whose unit is ``""`` is a count, flag, id or
bit mask (stored as float64, exact up to 2**53); ``"text"`` columns hold Python strings.
Missing values are NaN. Column names are ``snake_case`` and unique within a topic.

Logs (:mod:`replay`). The log readers fill the same topics and columns; a replayed flight
says its time base (``flightdata.flight.Flight.time_base``): a PX4 ULog's ``t`` is the vehicle's
boot time (``t == t_boot_s``) unless its stamps are already Unix time. Some topics exist only
in logs (``mag``, ``gps``, ``actuator_motors``, ``actuator_servos``: the live ground station
does not fill them), and a topic's ``log_columns`` are columns that logs carry beyond what the
live decoders write (``local_position``'s validity flags, ``status.nav_state``): the readers
always produce them (NaN where a log lacks them); the live ring buffers hold ``columns`` only.

Magnetometer. Live (HIGHRES_IMU, HIL_SENSOR, SCALED_IMU) the field is in ``imu``
(``fields_updated`` bits 6-8 mark a fresh reading). A PX4 ULog logs it at its own rate
(vehicle_magnetometer, sensor_mag: 2-100 Hz against an IMU at 200-250 Hz), so the readers give
it the topic ``mag`` on its own time stamps (from a tlog or MCAP: the imu rows that carry a
fresh SI reading) and, for a ULog, also put each reading on the first ``imu`` row at or after
it, with NaN on the other rows and bits 6-8 of ``fields_updated`` set where it is fresh.
"""

from __future__ import annotations

from dataclasses import dataclass

from analysis.model.airframe import ACTUATOR_NAMES, GRAVITY_M_S2

TEXT = "text"


@dataclass(frozen=True)
class Column:
    """One column of a topic: its name, unit (SI, ``""`` for counts/flags, ``"text"``)."""

    name: str
    unit: str
    description: str
    #: Largest plausible magnitude (same unit): a value beyond it, or NaN, is counted as an
    #: invalid value by the ground station and stored as NaN. None: not checked.
    limit: float | None = None

    @property
    def is_text(self) -> bool:
        return self.unit == TEXT


@dataclass(frozen=True)
class Topic:
    """A stream of rows with fixed columns (the time columns first)."""

    name: str
    description: str
    columns: tuple[Column, ...]
    #: MAVLink messages the live ground station fills it from (documentation).
    sources: tuple[str, ...] = ()
    #: Columns only logs carry (after ``columns``; not in the live ring buffers).
    log_columns: tuple[Column, ...] = ()

    def __post_init__(self) -> None:
        names = self.all_column_names
        if len(set(names)) != len(names):
            raise ValueError(f"topic {self.name}: duplicate column names")
        if names[:3] != ("t", "t_boot_s", "sysid"):
            raise ValueError(f"topic {self.name}: must start with t, t_boot_s, sysid")

    @property
    def column_names(self) -> tuple[str, ...]:
        """The live columns (what the ground station's ring buffers hold)."""
        return tuple(c.name for c in self.columns)

    @property
    def all_columns(self) -> tuple[Column, ...]:
        """``columns`` then ``log_columns``: what a replayed flight's topic holds."""
        return self.columns + self.log_columns

    @property
    def all_column_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.all_columns)

    def index(self, name: str) -> int:
        return self.column_names.index(name)

    def column(self, name: str) -> Column:
        """A column by name, live or log-only (KeyError if the topic has none)."""
        for c in self.all_columns:
            if c.name == name:
                return c
        raise KeyError(f"topic {self.name} has no column {name!r}")


TIME_COLUMNS: tuple[Column, ...] = (
    Column("t", "s", "ground time, seconds since the Unix epoch"),
    Column("t_boot_s", "s", "vehicle time stamp, seconds since its boot (NaN if none)"),
    Column("sysid", "", "MAVLink system id of the sender"),
)

TWO_PI = 6.283185307179586
_ANGLE = TWO_PI  # a roll/pitch/yaw beyond 2 pi is not an angle any autopilot sends
_RATE = 50.0  # rad/s: ~2900 deg/s, far beyond any gyro range of a small vehicle
_ACCEL = 50.0 * GRAVITY_M_S2  # 50 g
_MAG = 20.0  # gauss: the earth's field is ~0.5


def _topic(name: str, description: str, sources: tuple[str, ...],
           *columns: Column, log_columns: tuple[Column, ...] = ()) -> Topic:
    return Topic(name, description, TIME_COLUMNS + columns, sources, log_columns)


def _euler(prefix: str = "", what: str = "") -> tuple[Column, ...]:
    return (
        Column(f"{prefix}roll", "rad", f"roll angle phi{what}", _ANGLE),
        Column(f"{prefix}pitch", "rad", f"pitch angle theta{what}", _ANGLE),
        Column(f"{prefix}yaw", "rad", f"yaw angle psi{what}", _ANGLE),
    )


def _rates(what: str = "body rate") -> tuple[Column, ...]:
    return (
        Column("roll_rate", "rad/s", f"{what} about body x (p)", _RATE),
        Column("pitch_rate", "rad/s", f"{what} about body y (q)", _RATE),
        Column("yaw_rate", "rad/s", f"{what} about body z (r)", _RATE),
    )


def _quaternion(what: str) -> tuple[Column, ...]:
    return tuple(Column(f"q_{c}", "", f"{what} quaternion {c} (body to NED)", 1.01)
                 for c in "wxyz")


def _xyz(prefix: str, unit: str, what: str, limit: float | None = None) -> tuple[Column, ...]:
    return tuple(Column(f"{prefix}_{axis}", unit, f"{what} {axis}", limit) for axis in "xyz")


#: Number of raw output channels kept (SERVO_OUTPUT_RAW has 16 in MAVLink 2).
N_RAW_OUTPUTS = 16
N_ACTUATOR_STATUS = 32
N_HIL_CONTROLS = 16

# Where each IMU row came from (imu.msg_id): lets readers tell SI from raw counts.
IMU_SOURCE_HIGHRES = 105
IMU_SOURCE_SCALED = 26
IMU_SOURCE_RAW = 27
IMU_SOURCE_HIL_SENSOR = 107
IMU_SOURCE_ULOG = -1  # not MAVLink: a PX4 ULog's sensor_combined

#: Channels of PX4's actuator_motors (normalised motor commands) and actuator_servos.
N_MOTORS = 12
N_SERVOS = 8

#: The aiding sources of PX4's EKF2 (estimator_status_flags ``cs_<name>``; the bit of the older
#: control_mode_flags in :data:`ESTIMATOR_SOURCE_BITS`), as topic ``estimator_sources`` keeps them.
ESTIMATOR_SOURCES = (
    ("in_air", "1: the estimator thinks it is airborne"),
    ("gps", "GNSS position fused"), ("gps_hgt", "GNSS height fused"),
    ("gps_yaw", "GNSS (dual antenna) yaw fused"),
    ("mag_hdg", "magnetometer heading fused"), ("mag_3d", "3-axis magnetometer fused"),
    ("baro_hgt", "barometric height fused"), ("rng_hgt", "range finder height fused"),
    ("ev_pos", "external vision position fused"), ("ev_yaw", "external vision yaw fused"),
    ("ev_hgt", "external vision height fused"), ("ev_vel", "external vision velocity fused"),
    ("opt_flow", "optical flow fused"),
)
#: Their bits in estimator_status.control_mode_flags (PX4's msg/EstimatorStatus.msg, CS_*).
ESTIMATOR_SOURCE_BITS = {"gps": 2, "opt_flow": 3, "mag_hdg": 4, "mag_3d": 5, "in_air": 7,
                         "baro_hgt": 9, "rng_hgt": 10, "gps_hgt": 11, "ev_pos": 12, "ev_yaw": 13,
                         "ev_hgt": 14, "gps_yaw": 22, "ev_vel": 24}

#: The aid sources of PX4's EKF2 whose logged observations, innovations and test ratios the log
#: readers keep (``estimator_aid_src_<name>``, PX4 1.14 on), each as topic ``aid_<name>``: its
#: dimension, unit and what it is.
AID_SOURCES = (
    ("ev_pos", 2, "m", "external vision horizontal position, NED north and east"),
    ("ev_hgt", 1, "m", "external vision height, NED down"),
    ("ev_yaw", 1, "rad", "external vision heading"),
    ("ev_vel", 3, "m/s", "external vision velocity, NED"),
    ("gnss_yaw", 1, "rad", "dual-antenna GNSS heading"),
    ("rng_hgt", 1, "m", "range finder height, NED down"),
    ("baro_hgt", 1, "m", "barometric height, NED down"),
    ("gnss_hgt", 1, "m", "GNSS height, NED down"),
    ("gnss_pos", 2, "m", "GNSS horizontal position, NED north and east"),
    ("gnss_vel", 3, "m/s", "GNSS velocity, NED"),
    ("mag", 3, "gauss", "magnetometer, body FRD"),
)
AID_TOPIC_PREFIX = "aid_"

#: PX4's EKF2 innovation test ratios in estimator_status (``<name>_test_ratio``; ``hdg`` was
#: ``mag`` before PX4 1.11), as topic ``estimator_checks`` keeps them.
ESTIMATOR_TEST_RATIOS = (
    ("hdg", "heading (magnetometer, GNSS or vision yaw)"), ("vel", "velocity"),
    ("pos", "horizontal position"), ("hgt", "height"), ("tas", "true airspeed"),
    ("hagl", "height above ground (range finder)"), ("beta", "synthetic sideslip"))
#: ... and its status bit masks (PX4 msg/EstimatorStatus.msg)
ESTIMATOR_FLAGS = (
    ("innovation_check_flags", "bit mask: the innovation checks that failed"),
    ("filter_fault_flags", "bit mask: numerical faults of the filter"),
    ("gps_check_fail_flags", "bit mask: the GNSS quality checks that failed"),
    ("solution_status_flags", "bit mask: ESTIMATOR_STATUS_FLAGS, what the solution is good for"))


def aid_columns(dim: int) -> tuple[str, ...]:
    """The suffixes of an aid source's per-axis columns: ``""`` for one axis, else ``_0``..."""
    return ("",) if dim == 1 else tuple(f"_{i}" for i in range(dim))


def _aid_topic(name: str, dim: int, unit: str, what: str) -> Topic:
    columns: list[Column] = []
    for axis in aid_columns(dim):
        columns += [
            Column(f"observation{axis}", unit, f"{what}: the observation as the EKF fused it"),
            Column(f"observation_variance{axis}", f"{unit}^2", "its variance"),
            Column(f"innovation{axis}", unit, "the EKF's innovation (predicted minus observed, "
                   "PX4's sign)"),
            Column(f"innovation_variance{axis}", f"{unit}^2", "the innovation's variance"),
            Column(f"test_ratio{axis}", "", "innovation^2 / (gate^2 innovation variance): "
                   "over 1 is rejected")]
    return _topic(f"{AID_TOPIC_PREFIX}{name}", f"PX4's EKF2 aid source {name}: {what} (logs; "
                  f"estimator_aid_src_{name})", (), *columns,
                  Column("fused", "", "1: fused at this sample"),
                  Column("rejected", "", "1: its innovation gate rejected it"))


#: The ground station's own estimate by one estimator is topic ``ground_estimate_<name>``.
GROUND_ESTIMATE_PREFIX = "ground_estimate_"


def _ground_estimate(kind: str, what: str) -> Topic:
    return _topic(f"{GROUND_ESTIMATE_PREFIX}{kind}", f"the ground station's own estimate ({what})",
                  ("HIGHRES_IMU", "SCALED_PRESSURE"),
                  *_euler(), Column("z", "m", "altitude KF: NED down, relative to the start"),
                  Column("z_dot", "m/s", "altitude KF: down velocity"))


TOPICS: tuple[Topic, ...] = (
    _topic("attitude", "the vehicle's attitude estimate", ("ATTITUDE", "ATTITUDE_QUATERNION"),
           *_euler(), *_rates(),
           Column("from_quaternion", "", "1 if derived from ATTITUDE_QUATERNION (no ATTITUDE)"),
           log_columns=(Column("yaw_reset", "rad", "the yaw step of the estimator's reset at "
                               "this sample (PX4 vehicle_attitude quat_reset_counter and "
                               "delta_q_reset, ULog), else 0"),)),
    _topic("attitude_quaternion", "the vehicle's attitude estimate as a quaternion",
           ("ATTITUDE_QUATERNION",), *_quaternion("attitude"), *_rates()),
    _topic("imu", "inertial sensors: specific force (FRD), body rates, magnetic field",
           ("HIGHRES_IMU", "SCALED_IMU", "RAW_IMU", "HIL_SENSOR"),
           *_xyz("accel", "m/s^2", "specific force (accelerometer), body FRD", _ACCEL),
           *_xyz("gyro", "rad/s", "body rate (gyroscope)", _RATE),
           *_xyz("mag", "gauss", "magnetic field, body FRD", _MAG),
           Column("temperature_c", "degC", "sensor temperature", 200.0),
           Column("pressure_pa", "Pa", "absolute pressure, when the IMU message carries it"),
           Column("fields_updated", "", "HIGHRES_IMU/HIL_SENSOR bit mask of new fields"),
           Column("imu_id", "", "sensor instance"),
           Column("msg_id", "", "source message: 105 HIGHRES_IMU, 26 SCALED_IMU, "
                  "27 RAW_IMU, 107 HIL_SENSOR, -1 PX4 ULog sensor_combined"),
           Column("raw_counts", "", "1: RAW_IMU counts in accel/gyro/mag (not SI, unscaled)")),
    _topic("baro", "barometer", ("SCALED_PRESSURE",),
           Column("pressure_pa", "Pa", "absolute pressure", 2.0e5),
           Column("diff_pressure_pa", "Pa", "differential pressure"),
           Column("temperature_c", "degC", "barometer temperature", 200.0)),
    _topic("actuator_outputs", "PWM outputs, named by the airframe's output mapping",
           ("SERVO_OUTPUT_RAW",),
           *(Column(name, "us", f"PWM of {name}") for name in ACTUATOR_NAMES),
           *(Column(f"servo{i}", "us", f"raw output channel {i}")
             for i in range(1, N_RAW_OUTPUTS + 1)),
           Column("port", "", "output port (servo1 is channel 8 * port + 1); in a PX4 ULog "
                  "the actuator_outputs instance (servo1..16 are its channels)")),
    _topic("actuator_output_status", "actuator outputs as the autopilot reports them",
           ("ACTUATOR_OUTPUT_STATUS",),
           Column("active", "", "bit mask of active outputs"),
           *(Column(f"actuator{i}", "", f"output {i} (autopilot units)")
             for i in range(1, N_ACTUATOR_STATUS + 1))),
    _topic("local_position", "position and velocity, local NED", ("LOCAL_POSITION_NED",),
           Column("x", "m", "north"), Column("y", "m", "east"), Column("z", "m", "down"),
           Column("vx", "m/s", "north velocity"), Column("vy", "m/s", "east velocity"),
           Column("vz", "m/s", "down velocity"),
           log_columns=(
               Column("xy_valid", "", "1: x, y valid (PX4 vehicle_local_position)"),
               Column("z_valid", "", "1: z valid"),
               Column("v_xy_valid", "", "1: vx, vy valid"),
               Column("v_z_valid", "", "1: vz valid"),
               Column("eph_m", "m", "horizontal position accuracy (1 sigma)"),
               Column("epv_m", "m", "vertical position accuracy (1 sigma)"),
               Column("evh_m_s", "m/s", "horizontal velocity accuracy (1 sigma)"),
               Column("evv_m_s", "m/s", "vertical velocity accuracy (1 sigma)"))),
    _topic("attitude_setpoint", "the attitude controller's setpoint", ("ATTITUDE_TARGET",),
           *_euler(what=" setpoint"), *_rates("body rate setpoint"),
           Column("thrust", "", "collective thrust, normalised 0..1 (-1..1 for 3D)"),
           Column("type_mask", "", "ATTITUDE_TARGET_TYPEMASK bits (ignored fields)")),
    _topic("position_setpoint", "the position controller's setpoint",
           ("POSITION_TARGET_LOCAL_NED",),
           Column("x", "m", "north"), Column("y", "m", "east"), Column("z", "m", "down"),
           Column("vx", "m/s", "north velocity"), Column("vy", "m/s", "east velocity"),
           Column("vz", "m/s", "down velocity"),
           Column("afx", "m/s^2", "north acceleration"), Column("afy", "m/s^2", "east accel."),
           Column("afz", "m/s^2", "down acceleration"),
           Column("yaw", "rad", "yaw setpoint"), Column("yaw_rate", "rad/s", "yaw rate setpoint"),
           Column("type_mask", "", "POSITION_TARGET_TYPEMASK bits (ignored fields)"),
           Column("coordinate_frame", "", "MAV_FRAME")),
    _topic("status", "heartbeat: armed state, mode, autopilot", ("HEARTBEAT",),
           Column("armed", "", "1 when armed (base_mode SAFETY_ARMED)"),
           Column("base_mode", "", "MAV_MODE_FLAG bits"),
           Column("custom_mode", "", "autopilot-specific mode number"),
           Column("mode", TEXT, "mode name: PX4's names; other autopilots: the number"),
           Column("system_status", "", "MAV_STATE"),
           Column("autopilot", "", "MAV_AUTOPILOT"),
           Column("vehicle_type", "", "MAV_TYPE"),
           Column("compid", "", "component that sent the heartbeat"),
           log_columns=(Column("nav_state", "", "PX4 vehicle_status.nav_state (ULog)"),)),
    _topic("sys_status", "battery, load, onboard link errors, sensor health", ("SYS_STATUS",),
           Column("battery_voltage_v", "V", "battery voltage (NaN: not sent)"),
           Column("battery_current_a", "A", "battery current (NaN: not sent)"),
           Column("battery_remaining_pct", "%", "remaining energy (NaN: not sent)"),
           Column("load_pct", "%", "main loop load"),
           Column("drop_rate_comm_pct", "%", "packets dropped on the vehicle's links"),
           Column("errors_comm", "", "communication errors on the vehicle"),
           Column("sensors_present", "", "MAV_SYS_STATUS_SENSOR bits"),
           Column("sensors_enabled", "", "MAV_SYS_STATUS_SENSOR bits"),
           Column("sensors_health", "", "MAV_SYS_STATUS_SENSOR bits (1: healthy)")),
    _topic("hil_actuator_controls", "PX4's actuator controls in HIL", ("HIL_ACTUATOR_CONTROLS",),
           *(Column(f"control{i}", "", f"control {i}, normalised -1..1 (motors 0..1)")
             for i in range(1, N_HIL_CONTROLS + 1)),
           Column("mode", "", "MAV_MODE_FLAG bits"),
           Column("flags", "", "bit 0: lockstep")),
    _topic("truth", "ground truth from the simulator", ("HIL_STATE_QUATERNION",),
           *_euler(), *_rates(), *_quaternion("true attitude"),
           Column("lat_deg", "deg", "latitude"), Column("lon_deg", "deg", "longitude"),
           Column("alt_m", "m", "altitude above mean sea level"),
           Column("vn", "m/s", "north velocity"), Column("ve", "m/s", "east velocity"),
           Column("vd", "m/s", "down velocity"),
           *_xyz("accel", "m/s^2", "acceleration", _ACCEL)),
    *(_ground_estimate(kind, what)
      for kind, what in (("seed", "the seed's EKF (27)-(32) and altitude KF (33)-(35)"),
                         ("full", "full-model attitude EKF and the altitude KF"))),
    _topic("link", "link health, one row per component and second", (),
           Column("compid", "", "component"),
           Column("msgs_per_s", "1/s", "messages received per second (last interval)"),
           Column("bytes_per_s", "B/s", "frame bytes per second (last interval)"),
           Column("loss_pct", "%", "packet loss from sequence numbers, since the start"),
           Column("recent_loss_pct", "%", "packet loss in the last interval"),
           Column("since_message_s", "s", "time since the last message"),
           Column("since_heartbeat_s", "s", "time since the last heartbeat (NaN: none yet)"),
           Column("lost", "", "1 while the link is lost (3 s of silence)"),
           Column("bad_frames", "", "bad frames on the link so far (all senders)")),
    # --- topics only the log readers fill (see the module doc) ---------------------------
    _topic("mag", "magnetometer on its own time stamps (logs; from MAVLink: the imu rows "
           "with a fresh SI reading)", (),
           *_xyz("mag", "gauss", "magnetic field, body FRD", _MAG),
           Column("mag_id", "", "sensor instance"),
           Column("calibrated", "", "1: calibrated (PX4 vehicle_magnetometer), 0: raw "
                  "sensor output (sensor_mag), NaN: not known (MAVLink)")),
    _topic("gps", "GNSS receiver: position, NED velocity and their accuracy", ("GPS_RAW_INT",),
           Column("lat_deg", "deg", "latitude"), Column("lon_deg", "deg", "longitude"),
           Column("alt_m", "m", "altitude above mean sea level"),
           Column("vn", "m/s", "north velocity"), Column("ve", "m/s", "east velocity"),
           Column("vd", "m/s", "down velocity"),
           Column("vel_valid", "", "1: the NED velocity is valid"),
           Column("speed_accuracy_m_s", "m/s", "speed accuracy the receiver reports"),
           Column("eph_m", "m", "horizontal position accuracy"),
           Column("epv_m", "m", "vertical position accuracy"),
           Column("fix_type", "", "0-1 no fix, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed"),
           Column("satellites", "", "satellites used"),
           Column("time_utc_s", "s", "the receiver's UTC time, s since the Unix epoch"),
           log_columns=(
               Column("noise_per_ms", "", "the receiver's noise level (PX4 "
                      "vehicle_gps_position.noise_per_ms, u-blox MON-HW noisePerMS)"),
               Column("jamming_indicator", "", "the receiver's jamming indicator, 0 (none) to "
                      "255 (strong) (u-blox MON-HW jamInd)"))),
    _topic("actuator_motors", "motor commands, normalised 0..1 (-1..1 reversible); PX4 "
           "actuator_motors (logs)", (),
           *(Column(f"motor{i}", "", f"motor {i} command (NaN: unused)")
             for i in range(1, N_MOTORS + 1)),
           Column("reversible_flags", "", "bit i: motor i+1 is reversible")),
    _topic("estimator_sources", "what the vehicle's own estimator (PX4's EKF2) fused, 1 or 0 "
           "per sample; PX4 estimator_status_flags, or the older "
           "estimator_status.control_mode_flags (logs)", (),
           *(Column(name, "", what) for name, what in ESTIMATOR_SOURCES)),
    _topic("actuator_servos", "servo commands, normalised -1..1; PX4 actuator_servos (logs)", (),
           *(Column(f"servo{i}", "", f"servo {i} command (NaN: unused)")
             for i in range(1, N_SERVOS + 1))),
    *(_aid_topic(*source) for source in AID_SOURCES),
    _topic("rates_setpoint", "the rate controller's setpoint (logs; PX4 vehicle_rates_setpoint, "
           "at the controller's rate: ATTITUDE_TARGET's rates are in attitude_setpoint)", (),
           *_rates("body rate setpoint"),
           Column("thrust", "", "collective thrust setpoint, normalised 0..1 (the norm of "
                  "PX4's thrust_body, or its thrust before 1.11)")),
    _topic("angular_velocity", "the body rates the rate controller flies on (logs; PX4 "
           "vehicle_angular_velocity: the gyro filtered by IMU_GYRO_CUTOFF and the notches)",
           (), *_rates("filtered body rate")),
    _topic("hover_thrust", "PX4's hover thrust estimate (logs; hover_thrust_estimate)", (),
           Column("hover_thrust", "", "the thrust that holds the vehicle, normalised 0..1"),
           Column("hover_thrust_var", "", "its variance"),
           Column("valid", "", "1: PX4 uses the estimate")),
    _topic("estimator_checks", "PX4's EKF2 innovation test ratios and status flags (logs; "
           "estimator_status): a test ratio over 1 is a rejected measurement", (),
           *(Column(f"{name}_test_ratio", "", what) for name, what in ESTIMATOR_TEST_RATIOS),
           *(Column(name, "", what) for name, what in ESTIMATOR_FLAGS)),
)

TOPICS_BY_NAME: dict[str, Topic] = {t.name: t for t in TOPICS}


def ground_estimate_topic(kind: str, what: str) -> Topic:
    """The topic of the ground station's own estimate by estimator ``kind``: the seed's and the
    full EKF's are in :data:`TOPICS`; another registered estimator's is added to
    :data:`TOPICS_BY_NAME` when the live side first runs it."""
    name = f"{GROUND_ESTIMATE_PREFIX}{kind}"
    found = TOPICS_BY_NAME.get(name)
    if found is None:
        found = TOPICS_BY_NAME[name] = _ground_estimate(kind, what)
    return found


def topic(name: str) -> Topic:
    """The topic called ``name`` (KeyError names the known ones)."""
    try:
        return TOPICS_BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown topic {name!r}; known: {', '.join(TOPICS_BY_NAME)}") from None


def describe() -> str:
    """The schema as text (one line per column), for docs and ``--help``-style listings."""
    lines = []
    for tp in TOPICS:
        lines.append(f"{tp.name}: {tp.description}"
                     + (f" [{', '.join(tp.sources)}]" if tp.sources else ""))
        for c in tp.columns:
            lines.append(f"  {c.name} [{c.unit or '-'}] {c.description}")
        for c in tp.log_columns:
            lines.append(f"  {c.name} [{c.unit or '-'}] (logs) {c.description}")
    return "\n".join(lines)
