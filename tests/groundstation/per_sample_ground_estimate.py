"""The ground estimate as it was before its batches (issue 27), kept as the tests' reference:
:class:`groundstation.ground_estimate.GroundEstimate` must give the rows this one gives, one
sample at a time, with the least-squares slope of the velocities in numpy."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from analysis.estimators.entry import LiveSettings
from analysis.estimators.registry import live_estimator
from analysis.model.simulated_airframe import (
    IMU_UPDATED,
    MAG_UPDATED,
    PRESSURE_UPDATED,
    SensorReadings,
)
from flightdata.schema import ground_estimate_topic
from groundstation.ground_estimate import ABS_PRESSURE_BIT, BARO_STALE_S, GroundEstimateConfig


class PerSampleGroundEstimate:
    """Every estimator's ``update`` on every sample, as it came (the rows of each sample
    returned at once)."""

    def __init__(self, sysid: int, config: GroundEstimateConfig) -> None:
        self.sysid = sysid
        self.config = config
        entries = {kind: live_estimator(kind) for kind in self.config.kinds}
        settings = LiveSettings(init_samples=self.config.init_samples)
        self.estimators = {kind: entry.live(settings) for kind, entry in entries.items()}
        self.aided = {kind for kind, entry in entries.items() if entry.live_aided}
        self.topics = {kind: ground_estimate_topic(kind, entry.title).name
                       for kind, entry in entries.items()}
        self.skipped = 0
        self.reset()

    def reset(self) -> None:
        for est in self.estimators.values():
            est.reset()
        self._mag = np.zeros(3)
        self._pressure_pa = math.nan
        self._baro_t = -math.inf
        self._new_baro = False
        self.samples = 0
        self._velocities: deque[tuple[float, np.ndarray]] = deque(maxlen=256)
        self.aided_samples = 0  # IMU samples the aided filters took with a linear acceleration

    def velocity(self, t_boot: float, v_ned: tuple[float, float, float]) -> None:
        """A LOCAL_POSITION_NED velocity (m/s) stamped with the vehicle's boot time (s)."""
        if math.isfinite(t_boot + v_ned[0] + v_ned[1] + v_ned[2]):
            if self._velocities and t_boot <= self._velocities[-1][0]:
                return  # an older or repeated sample adds nothing to a causal slope
            self._velocities.append((t_boot, np.array(v_ned, dtype=float)))

    def _linear_accel(self, t_boot: float) -> np.ndarray | None:
        """dv/dt (NED m/s^2) at ``t_boot`` from the velocities just before it, or None."""
        cfg = self.config
        window = cfg.velocity_window_s
        vel = self._velocities
        if window is None or not vel or t_boot - vel[-1][0] > cfg.velocity_stale_s:
            return None
        while vel and vel[0][0] < t_boot - window:
            vel.popleft()
        if len(vel) < cfg.velocity_min_samples:
            return None
        t = np.fromiter((s[0] for s in vel), dtype=float, count=len(vel))
        v = np.stack([s[1] for s in vel])
        tc = t - t.mean()
        sxx = float(tc @ tc)
        if sxx <= 1e-12:
            return None
        return tc @ (v - v.mean(axis=0)) / sxx  # the least-squares slope

    def pressure(self, pressure_pa: float, t_ground: float) -> None:
        """A SCALED_PRESSURE reading (Pa)."""
        if math.isfinite(pressure_pa) and pressure_pa > 0:
            self._pressure_pa = pressure_pa
            self._baro_t = t_ground
            self._new_baro = True

    def imu(self, m, t_ground: float, t_boot: float) -> list[tuple[str, tuple]]:
        """Step on one HIGHRES_IMU / HIL_SENSOR message; the rows to store."""
        accel = (m.xacc, m.yacc, m.zacc)
        gyro = (m.xgyro, m.ygyro, m.zgyro)
        # one sum is NaN or infinite when any term is (or when values are absurd: skip too)
        if not math.isfinite(accel[0] + accel[1] + accel[2] + gyro[0] + gyro[1] + gyro[2]
                             + t_boot):
            self.skipped += 1
            return []
        fields = m.fields_updated or 0xFFFF  # 0: an old sender that never sets the bits
        updated = IMU_UPDATED
        if fields & MAG_UPDATED and math.isfinite(m.xmag + m.ymag + m.zmag):
            self._mag = np.array((m.xmag, m.ymag, m.zmag))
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
        if not math.isfinite(self._pressure_pa):
            updated &= ~PRESSURE_UPDATED
        readings = SensorReadings(t_boot, np.array(accel), np.array(gyro), self._mag,
                                  self._pressure_pa if math.isfinite(self._pressure_pa)
                                  else 101325.0, m.temperature, updated)
        self.samples += 1
        rows = []
        accel_ned = self._linear_accel(t_boot) if self.aided else None
        if accel_ned is not None:
            self.aided_samples += 1
        for kind, est in self.estimators.items():
            est.update(readings, accel_ned if kind in self.aided else None)
            if est.ready:
                a, z = est.attitude, est.altitude
                rows.append((self.topics[kind], (t_ground, t_boot, self.sysid, float(a[0]),
                                                 float(a[1]), float(a[2]), float(z[1]),
                                                 float(z[0]))))
        return rows

    @property
    def ready(self) -> bool:
        return any(est.ready for est in self.estimators.values())
