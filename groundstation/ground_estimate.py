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
"""

from __future__ import annotations

import math
import struct
from collections import deque
from dataclasses import dataclass

import numpy as np

from analysis.estimators.entry import BatchedLiveFilter, LiveAttitudeFilter, LiveSettings
from analysis.estimators.live_batch import (
    STAGED_COLUMNS,
    T_GROUND,
    T,
    staged_linear_accel,
    staged_readings,
)
from analysis.estimators.registry import live_estimator
from analysis.model.simulated_airframe import IMU_UPDATED, MAG_UPDATED, PRESSURE_UPDATED
from flightdata.schema import ground_estimate_topic

ABS_PRESSURE_BIT = 1 << 9  # HIGHRES_IMU / HIL_SENSOR fields_updated
#: A stream of SCALED_PRESSURE is "current" when one came within this time.
BARO_STALE_S = 2.0
#: The most samples staged at once: a batch is stepped when full, whatever its span (a
#: vehicle clock that stands still or runs back must not grow it).
BATCH_CAPACITY = 256
#: The standard atmosphere's pressure (Pa): what the filters are given before any reading
#: (they do not fuse it: no reading is marked new).
NO_PRESSURE_PA = 101325.0
#: A row of topic ``ground_estimate_<kind>``: t, t_boot_s, sysid, then the estimate as the
#: batch kernels write it (roll, pitch, yaw, z, z_dot: analysis.estimators.live_batch's out).
ROW_COLUMNS = 8
ESTIMATE = 3
#: One velocity: (t_boot s, v_north, v_east, v_down m/s).
Velocity = tuple[float, float, float, float]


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
    """The live filters of one vehicle. ``imu`` and ``flush`` return the rows for
    ``ground_estimate_<kind>`` of the samples stepped (module docstring)."""

    def __init__(self, sysid: int, config: GroundEstimateConfig | None = None) -> None:
        self.sysid = sysid
        self.config = config or GroundEstimateConfig()
        entries = {kind: live_estimator(kind) for kind in self.config.kinds}
        settings = LiveSettings(init_samples=self.config.init_samples)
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
        # a sample is written with struct into the array's own memory: less than half the
        # time of numpy's row assignment from a tuple, on every IMU sample
        self._staged_memory = memoryview(self._staged).cast("B")
        self._stage = struct.Struct(f"{STAGED_COLUMNS}d").pack_into
        self._staged_bytes = self._staged.strides[0]  # of one sample
        # the batch's rows: its times, the sysid, and the estimate the kernels write (into
        # the view of those columns), so a row is one tolist away
        self._rows = np.zeros((BATCH_CAPACITY, ROW_COLUMNS))
        self._rows[:, 2] = sysid
        self._estimates = self._rows[:, ESTIMATE:]
        self._batch_s = self.config.batch_s
        self.skipped = 0
        self.reset()

    def reset(self) -> None:
        """Restart the filters (a reboot); samples still staged are dropped (:meth:`flush`
        first to keep their rows)."""
        for est in self.estimators.values():
            est.reset()
        self._mag = (0.0, 0.0, 0.0)
        self._pressure_pa = math.nan
        self._baro_t = -math.inf
        self._new_baro = False
        self.samples = 0
        window = self.config.velocity_window_s
        self._velocities = VelocityWindow(rebase_s=max(1.0, 3.0 * (window or 0.0)))
        self._slope: tuple[float, float, float] | None = None  # of the velocities' window
        self._fitted = False  # is _slope that of the window as it is?
        self.aided_samples = 0  # IMU samples the aided filters took with a linear acceleration
        self._pending = 0  # samples staged, not stepped yet
        self._pending_t0 = 0.0  # the vehicle time of the first of them

    # --- the velocity aiding --------------------------------------------------------------
    def velocity(self, t_boot: float, v_ned: tuple[float, float, float]) -> None:
        """A LOCAL_POSITION_NED velocity (m/s) stamped with the vehicle's boot time (s)."""
        vn, ve, vd = v_ned
        if self.config.velocity_window_s is not None and math.isfinite(t_boot + vn + ve + vd):
            vel = self._velocities
            if vel.samples and t_boot <= vel.samples[-1][0]:
                return  # an older or repeated sample adds nothing to a causal slope
            vel.append((t_boot, vn, ve, vd))
            self._fitted = False

    def _linear_accel(self, t_boot: float) -> tuple[float, float, float] | None:
        """dv/dt (NED m/s^2) at ``t_boot`` from the velocities just before it, or None."""
        cfg = self.config
        window = cfg.velocity_window_s
        vel = self._velocities
        samples = vel.samples
        if window is None or not samples or t_boot - samples[-1][0] > cfg.velocity_stale_s:
            return None
        if samples[0][0] < t_boot - window:
            vel.drop_older(t_boot - window)
            self._fitted = False
        if len(samples) < cfg.velocity_min_samples:
            return None
        if not self._fitted:  # the window changed (~60 times a second)
            self._slope = vel.slope()
            self._fitted = True
        return self._slope

    # --- the sensors ----------------------------------------------------------------------
    def pressure(self, pressure_pa: float, t_ground: float) -> None:
        """A SCALED_PRESSURE reading (Pa)."""
        if math.isfinite(pressure_pa) and pressure_pa > 0:
            self._pressure_pa = pressure_pa
            self._baro_t = t_ground
            self._new_baro = True

    def imu(self, m, t_ground: float, t_boot: float) -> list[tuple[str, np.ndarray]]:
        """Take one HIGHRES_IMU / HIL_SENSOR message; the rows to store (those of a batch
        stepped now, and of the estimators that step each sample)."""
        ax, ay, az = m.xacc, m.yacc, m.zacc
        gx, gy, gz = m.xgyro, m.ygyro, m.zgyro
        # one sum is NaN or infinite when any term is (or when values are absurd: skip too)
        if not math.isfinite(ax + ay + az + gx + gy + gz + t_boot):
            self.skipped += 1
            return []
        fields = m.fields_updated or 0xFFFF  # 0: an old sender that never sets the bits
        updated = IMU_UPDATED
        if fields & MAG_UPDATED:
            mag = (m.xmag, m.ymag, m.zmag)
            if math.isfinite(mag[0] + mag[1] + mag[2]):
                self._mag = mag
                updated |= MAG_UPDATED
        if t_ground - self._baro_t < BARO_STALE_S:
            if self._new_baro:
                updated |= PRESSURE_UPDATED
                self._new_baro = False
        elif fields & ABS_PRESSURE_BIT:
            p = m.abs_pressure * 100.0
            if math.isfinite(p) and p > 0:
                self._pressure_pa = p
                updated |= PRESSURE_UPDATED
        pressure = self._pressure_pa
        if not math.isfinite(pressure):
            updated &= ~PRESSURE_UPDATED
            pressure = NO_PRESSURE_PA
        self.samples += 1
        a_lin = self._linear_accel(t_boot) if self.aided else None
        if a_lin is None:
            aided, a_lin = 0.0, (0.0, 0.0, 0.0)
        else:
            aided = 1.0
            self.aided_samples += 1
        i = self._pending
        mx, my, mz = self._mag
        self._stage(self._staged_memory, i * self._staged_bytes, t_boot, ax, ay, az, gx, gy,
                    gz, mx, my, mz, pressure, m.temperature, updated, aided, a_lin[0],
                    a_lin[1], a_lin[2], t_ground)  # the columns of live_batch
        rows = self._step_each(i) if self._each else []
        if i == 0:
            self._pending_t0 = t_boot
        self._pending = i + 1
        if t_boot - self._pending_t0 >= self._batch_s or i + 1 == BATCH_CAPACITY:
            rows += self.flush()
        return rows

    # --- stepping -------------------------------------------------------------------------
    def flush(self) -> list[tuple[str, np.ndarray]]:
        """Step the staged samples now; their rows, a block (rows x columns) per topic."""
        n = self._pending
        if n == 0 or not self._batched:
            self._pending = 0
            return []
        self._pending = 0
        staged, block = self._staged, self._rows
        block[:n, 0] = staged[:n, T_GROUND]
        block[:n, 1] = staged[:n, T]
        rows: list[tuple[str, np.ndarray]] = []
        for est, topic, aided in self._batched:
            first = est.update_batch(staged, n, self._estimates, aided)
            if first < n:
                rows.append((topic, block[first:n].copy()))  # the block is the next batch's
        return rows

    def _step_each(self, i: int) -> list[tuple[str, np.ndarray]]:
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


class VelocityWindow:
    """The velocities of the aiding's window, oldest first (at most ``maxlen``), with the
    sums of their least-squares slope dv/dt = S_tv / S_tt (S_tt = sum t^2 - (sum t)^2 / n,
    S_tv = sum t v - sum t sum v / n), kept as velocities come and go: one in or out adds or
    takes its own terms, a few float operations, where a fit over the window would go
    through all of them, about 60 times a second.

    The times in the sums are taken from a reference time, moved to the oldest velocity (the
    sums built again from the window) once that is ``rebase_s`` past it, and to the first
    velocity into an empty window: so the terms stay of the window's size, and the slope
    keeps its digits on a boot time of hours."""

    def __init__(self, rebase_s: float = 1.0, maxlen: int = 256) -> None:
        self.samples: deque[Velocity] = deque()
        self.rebase_s = rebase_s
        self.maxlen = maxlen
        self._rebuild()

    def append(self, sample: Velocity) -> None:
        """A velocity newer than the window's."""
        samples = self.samples
        if len(samples) == self.maxlen:
            self._add(samples.popleft(), -1.0)
        samples.append(sample)
        if len(samples) == 1 or samples[0][0] - self._t_ref > self.rebase_s:
            self._rebuild()
        else:
            self._add(sample, 1.0)

    def drop_older(self, start: float) -> None:
        """The velocities before ``start`` leave the window."""
        samples = self.samples
        while samples and samples[0][0] < start:
            self._add(samples.popleft(), -1.0)
        if samples and samples[0][0] - self._t_ref > self.rebase_s:
            self._rebuild()

    def slope(self) -> tuple[float, float, float] | None:
        """dv/dt (NED m/s^2) of the window, or None when its times do not spread."""
        n = len(self.samples)
        if n == 0:
            return None
        mean_t = self._st / n
        sxx = self._stt - self._st * mean_t
        if sxx <= 1e-12:
            return None
        return ((self._stn - mean_t * self._sn) / sxx, (self._ste - mean_t * self._se) / sxx,
                (self._std - mean_t * self._sd) / sxx)

    def _add(self, sample: Velocity, sign: float) -> None:
        """One velocity's terms into the sums (sign 1) or out of them (-1: the same terms
        negated, exactly)."""
        t, vn, ve, vd = sample
        t -= self._t_ref
        w = sign * t
        self._st += w
        self._stt += w * t
        self._sn += sign * vn
        self._se += sign * ve
        self._sd += sign * vd
        self._stn += w * vn
        self._ste += w * ve
        self._std += w * vd

    def _rebuild(self) -> None:
        samples = self.samples
        self._t_ref = samples[0][0] if samples else 0.0
        self._st = self._stt = self._sn = self._se = self._sd = 0.0
        self._stn = self._ste = self._std = 0.0
        for sample in samples:
            self._add(sample, 1.0)
