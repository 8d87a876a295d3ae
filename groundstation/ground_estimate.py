"""The ground station's own estimate, beside the vehicle's: the seed's filters run live.

One live block per registered estimator asked for (:mod:`analysis.estimators.registry`; by
default "seed": the seed's attitude EKF (27)-(32) with the altitude KF (33)-(35), and "full":
the full-model EKF with the same KF; each writes topic ``ground_estimate_<name>``) steps
on each streamed IMU sample (HIGHRES_IMU, or HIL_SENSOR on a HIL link): accelerometer and
gyroscope every sample, the magnetometer and the barometer when ``fields_updated`` says they
are new. The barometer is SCALED_PRESSURE when the vehicle streams it (each new one is used
once, at the next IMU sample), else HIGHRES_IMU's ``abs_pressure``. Sample times are the
vehicle's ``time_usec`` in seconds, so link jitter does not enter the filters.

Velocity aiding: when the vehicle streams LOCAL_POSITION_NED, the full EKF (an estimator whose
entry says ``live_aided``) takes the linear
acceleration out of the accelerometer, as the offline full EKF does from a log's velocities
(:mod:`analysis.estimators.aiding`) and as PX4's estimator does: a multirotor's accelerometer
reads thrust, not gravity, while it accelerates, and an unaided tilt is off by about
``|a_horizontal| / g`` rad (3-4 degrees in the demo's x-step). Live, the derivative must be
causal: the least-squares slope of the velocities of the last ``velocity_window_s`` (the
offline one is centred, zero phase), used while the newest velocity is fresh.

A sample with a NaN or infinite accelerometer or gyroscope value is skipped (counted in
``skipped``); a bad magnetometer or pressure value is treated as "not updated". A vehicle
reboot restarts the filters (they initialise again on the next ``init_samples`` samples).

Batches (issue 27): stepped one sample at a time the two estimators cost about 80 us a sample
in Python around their small kernels, a third of the receive path's budget at 250 Hz. So
:meth:`GroundEstimate.imu` only stages a sample (its values as one row of a preallocated
array, :mod:`analysis.estimators.live_batch`), and the staged samples are stepped together,
one kernel call per estimator (:meth:`~analysis.estimators.live.LiveEstimator.update_batch`),
when :meth:`GroundEstimate.flush` is called (the station does at the end of every poll, so
at a vehicle's pace each poll's few samples are stepped at once and nothing is held back, and
before a reboot's restart and at its close), or once they span ``batch_s`` of vehicle time
(0.1 s by default): the bound within one long poll, when a backlog is read. A batch's fixed
cost (two kernel calls, two blocks into the ring buffers, about 25 us) is then spread over 25
samples. Each sample's row keeps
its own times, and the rows are those of stepping each sample at once (the tests compare them).
An estimator without a batch step (a registered live block of another kind) still steps as
each sample comes.

Blocks of events: the staging itself (the checks, the latched readings, the velocity window's
slope) is one numba kernel, :func:`analysis.estimators.live_staging.stage_events`, over the
state it keeps in two small arrays. :meth:`GroundEstimate.take_block` hands it a poll's
backlog as the station decodes it, numpy columns of events in arrival order (:data:`IMU`,
:data:`PRESSURE`, :data:`VELOCITY`), which it stages in one call between the batches it steps;
:meth:`~GroundEstimate.imu`, :meth:`~GroundEstimate.pressure` and
:meth:`~GroundEstimate.velocity` are that kernel on a block of one event (a call of about a
microsecond), so both ways give the same rows.
"""

from __future__ import annotations

import struct
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from analysis.estimators import live_staging as staging
from analysis.estimators.entry import BatchedLiveFilter, LiveAttitudeFilter, LiveSettings
from analysis.estimators.live_batch import (
    STAGED_COLUMNS,
    T_GROUND,
    T,
    staged_linear_accel,
    staged_readings,
)
from analysis.estimators.live_staging import (  # the events of take_block, re-exported
    ABS_PRESSURE,
    ABS_PRESSURE_BIT,
    BARO_STALE_S,
    EVENT_COLUMNS,
    FIELDS_UPDATED,
    IMU,
    NO_PRESSURE_PA,
    PRESSURE,
    PRESSURE_PA,
    TEMPERATURE,
    VD,
    VE,
    VELOCITY,
    VN,
    XACC,
    XGYRO,
    XMAG,
    YACC,
    YGYRO,
    YMAG,
    ZACC,
    ZGYRO,
    ZMAG,
    stage_events,
)
from analysis.estimators.registry import live_estimator
from flightdata.columns import Columned
from flightdata.schema import ground_estimate_topic

__all__ = [
    "ABS_PRESSURE", "ABS_PRESSURE_BIT", "BARO_STALE_S", "BATCH_CAPACITY", "EVENT_COLUMNS",
    "FIELDS_UPDATED", "IMU", "NO_PRESSURE_PA", "PRESSURE", "PRESSURE_PA", "TEMPERATURE", "VD",
    "VE", "VELOCITY", "VN", "XACC", "XGYRO", "XMAG", "YACC", "YGYRO", "YMAG", "ZACC", "ZGYRO",
    "ZMAG", "GroundEstimate", "GroundEstimateConfig",
]

#: The most samples staged at once: a batch is stepped when full, whatever its span (a
#: vehicle clock that stands still or runs back must not grow it).
BATCH_CAPACITY = 256
#: A row of topic ``ground_estimate_<kind>``: t, t_boot_s, sysid, then the estimate as the
#: batch kernels write it (roll, pitch, yaw, z, z_dot: analysis.estimators.live_batch's out).
ROW_COLUMNS = 8
ESTIMATE = 3
Rows = list[tuple[str, np.ndarray]]


@dataclass(frozen=True)
class GroundEstimateConfig:
    kinds: tuple[str, ...] = ("seed", "full")
    init_samples: int = 50
    #: velocity aiding: the velocities the slope is fitted over (s), at least this many of
    #: them, and how old the newest may be (s); None turns the aiding off
    velocity_window_s: float | None = 0.3
    velocity_min_samples: int = 3
    velocity_stale_s: float = 0.2
    #: the staged samples are stepped once they span this much vehicle time (s), if no
    #: flush came first (the station's poll flushes); 0 steps each sample as it comes
    batch_s: float = 0.1

    def __post_init__(self) -> None:
        for kind in self.kinds:
            live_estimator(kind)  # a registered estimator with a live block
        if not self.batch_s >= 0.0:
            raise ValueError(f"batch_s must be >= 0 s, got {self.batch_s}")


class GroundEstimate:
    """The live filters of one vehicle. ``imu``, ``take_block`` and ``flush`` return the rows
    for ``ground_estimate_<kind>`` of the samples stepped (module docstring)."""

    def __init__(self, sysid: int, config: GroundEstimateConfig | None = None) -> None:
        self.sysid = sysid
        self.config = config or GroundEstimateConfig()
        cfg = self.config
        entries = {kind: live_estimator(kind) for kind in cfg.kinds}
        settings = LiveSettings(init_samples=cfg.init_samples)
        self.estimators: dict[str, LiveAttitudeFilter] = {
            kind: entry.live(settings) for kind, entry in entries.items()}
        self.aided = {kind for kind, entry in entries.items() if entry.live_aided}
        self.topics = {kind: ground_estimate_topic(kind, entry.title).name
                       for kind, entry in entries.items()}
        # (estimator, its topic, aided) of those with a batch step, and of the others
        self._batched: list[tuple[BatchedLiveFilter, str, bool]] = []
        self._each: list[tuple[LiveAttitudeFilter, str, bool]] = []
        for kind, est in self.estimators.items():
            if isinstance(est, BatchedLiveFilter):
                self._batched.append((est, self.topics[kind], kind in self.aided))
            else:
                self._each.append((est, self.topics[kind], kind in self.aided))
        self._staged = np.zeros((BATCH_CAPACITY, STAGED_COLUMNS))
        # the staging's state (readings, counters, the velocity window), which the kernel
        # updates in place, a message at a time or a block at a time
        self._state, self._window = staging.new_state()
        self._settings = staging.settings(
            cfg.velocity_window_s, cfg.velocity_min_samples, cfg.velocity_stale_s, cfg.batch_s,
            bool(self.aided), bool(self._each))
        # one event, a message at a time: its times and values written with struct into one
        # array's memory (t_ground, t_boot, the values: views of it), then one kernel call
        self._event = np.zeros(2 + EVENT_COLUMNS)
        self._event_memory = memoryview(self._event).cast("B")
        self._one_tg, self._one_tb = self._event[0:1], self._event[1:2]
        self._one_values = self._event[2:].reshape(1, EVENT_COLUMNS)
        self._pack_imu = struct.Struct(f"{2 + EVENT_COLUMNS}d").pack_into
        self._pack_three = struct.Struct("3d").pack_into
        self._pack_five = struct.Struct("5d").pack_into
        self._kind = {kind: np.array([kind], dtype=np.int8)
                      for kind in (IMU, PRESSURE, VELOCITY)}
        # the batch's rows: its times, the sysid, and the estimate the kernels write (into
        # the view of those columns), so a row is one tolist away
        self._rows = np.zeros((BATCH_CAPACITY, ROW_COLUMNS))
        self._rows[:, 2] = sysid
        self._estimates = self._rows[:, ESTIMATE:]
        self.reset()

    def reset(self) -> None:
        """Restart the filters (a reboot); samples still staged are dropped (:meth:`flush`
        first to keep their rows)."""
        for est in self.estimators.values():
            est.reset()
        staging.restart(self._state)

    @property
    def samples(self) -> int:
        """IMU samples taken since the start."""
        return int(self._state[staging.SAMPLES])

    @property
    def aided_samples(self) -> int:
        """IMU samples the aided filters took with a linear acceleration, since the start."""
        return int(self._state[staging.AIDED_SAMPLES])

    @property
    def skipped(self) -> int:
        """IMU samples skipped (a NaN or infinite value), over every start."""
        return int(self._state[staging.SKIPPED])

    def _linear_accel(self, t_boot: float) -> np.ndarray | None:
        """dv/dt (NED m/s^2) at ``t_boot`` from the velocities just before it, or None: what
        an IMU sample at ``t_boot`` would take (the window's older velocities leave it)."""
        if not staging.linear_accel(self._state, self._window, t_boot, self._settings):
            return None
        return self._state[staging.SLOPE:staging.SLOPE + 3].copy()

    # --- the events, a message at a time --------------------------------------------------
    def velocity(self, t_boot: float, v_ned: tuple[float, float, float]) -> None:
        """A LOCAL_POSITION_NED velocity (m/s) stamped with the vehicle's boot time (s)."""
        self._pack_five(self._event_memory, 0, 0.0, t_boot, *v_ned)
        self._take_one(VELOCITY)

    def pressure(self, pressure_pa: float, t_ground: float) -> None:
        """A SCALED_PRESSURE reading (Pa)."""
        self._pack_three(self._event_memory, 0, t_ground, 0.0, pressure_pa)
        self._take_one(PRESSURE)

    def imu(self, m, t_ground: float, t_boot: float) -> Rows:
        """Take one HIGHRES_IMU / HIL_SENSOR message; the rows to store (those of a batch
        stepped now, and of the estimators that step each sample)."""
        self._pack_imu(self._event_memory, 0, t_ground, t_boot, m.xacc, m.yacc, m.zacc,
                       m.xgyro, m.ygyro, m.zgyro, m.xmag, m.ymag, m.zmag, m.abs_pressure,
                       m.temperature, m.fields_updated or 0)  # the columns of live_staging
        return self._take_one(IMU)

    def _take_one(self, kind: int) -> Rows:
        """The event just written into ``self._event``, through the block's kernel."""
        _, stop = stage_events(self._kind[kind], self._one_tg, self._one_tb, self._one_values,
                               0, self._staged, self._state, self._window, self._settings)
        return self._act(stop) if stop else []

    # --- the events, a block at a time ----------------------------------------------------
    def take_block(self, kinds: np.ndarray, t_ground: np.ndarray, t_boot: np.ndarray,
                   values: np.ndarray) -> Rows:
        """Take a block of events in arrival order, as :meth:`imu`, :meth:`pressure` and
        :meth:`velocity` would one by one (the same rows, counters and state after), with
        the staging in one kernel call between the batches it steps. ``kinds`` (n,) int8:
        :data:`IMU`, :data:`PRESSURE`, :data:`VELOCITY`; ``t_ground``, ``t_boot`` (n,) s (a
        pressure reads t_ground, a velocity t_boot); ``values`` (n, :data:`EVENT_COLUMNS`):
        an IMU event's columns :data:`XACC` .. :data:`FIELDS_UPDATED` (abs_pressure in hPa),
        a pressure's :data:`PRESSURE_PA` (Pa), a velocity's :data:`VN`, :data:`VE`,
        :data:`VD`. Returns the rows stepped, one block per topic, in time order; samples
        may stay staged for the next flush."""
        # one signature for the kernel (the warm-up's: contiguous and writeable, as the
        # station's columns are already, so no copy)
        kinds = np.require(kinds, np.int8, "CW")
        t_ground = np.require(t_ground, np.float64, "CW")
        t_boot = np.require(t_boot, np.float64, "CW")
        values = np.require(values, np.float64, "CW")
        if values.ndim != 2 or values.shape[1] != EVENT_COLUMNS or not (
                len(kinds) == len(t_ground) == len(t_boot) == len(values)):
            raise ValueError(f"a block of events: kinds, t_ground, t_boot (n,) and values "
                             f"(n, {EVENT_COLUMNS}); got {kinds.shape}, {t_ground.shape}, "
                             f"{t_boot.shape}, {values.shape}")
        n = len(kinds)
        i = 0
        rows: Rows = []
        while i < n:
            i, stop = stage_events(kinds, t_ground, t_boot, values, i, self._staged,
                                   self._state, self._window, self._settings)
            if stop:
                rows += self._act(stop)
        return _by_topic(rows)

    # --- stepping -------------------------------------------------------------------------
    def _act(self, stop: int) -> Rows:
        """What the staging kernel stopped for: the per-sample estimators on the sample just
        staged, the batch to step."""
        rows = (self._step_each(int(self._state[staging.PENDING]) - 1)
                if stop & staging.STAGED_ONE else [])
        if stop & staging.STEP_BATCH:
            rows += self.flush()
        return rows

    def flush(self) -> Rows:
        """Step the staged samples now; their rows, a block (rows x columns) per topic."""
        n = int(self._state[staging.PENDING])
        self._state[staging.PENDING] = 0.0
        if n == 0 or not self._batched:
            return []
        staged, block = self._staged, self._rows
        block[:n, 0] = staged[:n, T_GROUND]
        block[:n, 1] = staged[:n, T]
        rows: Rows = []
        for est, topic, aided in self._batched:
            first = est.update_batch(staged, n, self._estimates, aided)
            if first < n:
                rows.append((topic, block[first:n].copy()))  # the block is the next batch's
        return rows

    def _step_each(self, i: int) -> Rows:
        """The estimators without a batch step, on staged sample i."""
        s = self._staged[i]
        readings = staged_readings(s)
        a_lin = staged_linear_accel(s)
        rows = []
        for est, topic, aided in self._each:
            est.update(readings, a_lin if aided else None)
            if est.ready:
                a, z = est.attitude, est.altitude
                rows.append((topic, np.array([[s[T_GROUND], s[T], self.sysid, a[0], a[1],
                                                a[2], z[1], z[0]]], dtype=float)))
        return rows

    @property
    def ready(self) -> bool:
        return any(est.ready for est in self.estimators.values())


def _by_topic(rows: Rows) -> Rows:
    """The rows as one block per topic (in the order of their first block), rows in order."""
    if len(rows) <= 1:
        return rows
    blocks: dict[str, list[np.ndarray]] = defaultdict(list)
    for topic, block in rows:
        blocks[topic].append(block)
    return [(topic, parts[0] if len(parts) == 1 else np.concatenate(parts))
            for topic, parts in blocks.items()]


# --- the events of a columned batch (the station's) ----------------------------------------
#: The columned messages the ground estimate takes (columned_now's events)
ESTIMATE_EVENTS = frozenset({"HIGHRES_IMU", "HIL_SENSOR", "SCALED_PRESSURE",
                             "LOCAL_POSITION_NED"})
#: An IMU event's values: the fields, in the columns of GroundEstimate.take_block
_IMU_FIELDS = {XACC: "xacc", YACC: "yacc", ZACC: "zacc", XGYRO: "xgyro", YGYRO: "ygyro",
               ZGYRO: "zgyro", XMAG: "xmag", YMAG: "ymag", ZMAG: "zmag",
               ABS_PRESSURE: "abs_pressure", TEMPERATURE: "temperature",
               FIELDS_UPDATED: "fields_updated"}


def estimate_events(columns: Columned, frames: np.ndarray, ids: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(kinds, values) of :meth:`.GroundEstimate.take_block` for the columned ``frames``
    (indices in arrival order, of message ids ``ids``) of :data:`ESTIMATE_EVENTS`: their
    fields as the one-by-one handlers read them (float32 widened; SCALED_PRESSURE's hPa
    times 100)."""
    kinds = np.zeros(len(frames), dtype=np.int8)
    values = np.zeros((len(frames), EVENT_COLUMNS))
    for msg_id, where in columns.by_id.items():
        name = columns.plan[msg_id][0].name
        if name not in ESTIMATE_EVENTS:
            continue
        at = np.flatnonzero(ids == msg_id)
        if not at.size:
            continue
        records = columns.records[msg_id][np.searchsorted(where, frames[at])]
        with np.errstate(invalid="ignore"):  # a signalling NaN quietened, as struct does
            if name == "SCALED_PRESSURE":
                kinds[at] = PRESSURE
                values[at, PRESSURE_PA] = records["press_abs"].astype(np.float64) * 100.0
            elif name == "LOCAL_POSITION_NED":
                kinds[at] = VELOCITY
                for column, field_name in ((VN, "vx"), (VE, "vy"), (VD, "vz")):
                    values[at, column] = records[field_name]
            else:
                kinds[at] = IMU
                for column, field_name in _IMU_FIELDS.items():
                    values[at, column] = records[field_name]
    return kinds, values
