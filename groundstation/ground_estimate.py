"""The ground station's own estimate, beside the vehicle's: the seed's filters run live.

One :class:`analysis.estimators.live.LiveEstimator` per kind ("seed": the seed's attitude EKF
(27)-(32) with the altitude KF (33)-(35); "full": the full-model EKF with the same KF) steps
on each streamed IMU sample (HIGHRES_IMU, or HIL_SENSOR on a HIL link): accelerometer and
gyroscope every sample, the magnetometer and the barometer when ``fields_updated`` says they
are new. The barometer is SCALED_PRESSURE when the vehicle streams it (each new one is used
once, at the next IMU sample), else HIGHRES_IMU's ``abs_pressure``. Sample times are the
vehicle's ``time_usec`` in seconds, so link jitter does not enter the filters.

A sample with a NaN or infinite accelerometer or gyroscope value is skipped (counted in
``skipped``); a bad magnetometer or pressure value is treated as "not updated". A vehicle
reboot restarts the filters (they initialise again on the next ``init_samples`` samples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.estimators.live import LiveEstimator, LiveEstimatorConfig
from analysis.model.simulated_airframe import (
    IMU_UPDATED,
    MAG_UPDATED,
    PRESSURE_UPDATED,
    SensorReadings,
)

ABS_PRESSURE_BIT = 1 << 9  # HIGHRES_IMU / HIL_SENSOR fields_updated
#: A stream of SCALED_PRESSURE is "current" when one came within this time.
BARO_STALE_S = 2.0


@dataclass(frozen=True)
class GroundEstimateConfig:
    kinds: tuple[str, ...] = ("seed", "full")
    init_samples: int = 50

    def __post_init__(self) -> None:
        for kind in self.kinds:
            LiveEstimatorConfig(kind=kind)  # validates the name


class GroundEstimate:
    """The live filters of one vehicle. ``imu`` returns rows for ``ground_estimate_<kind>``."""

    def __init__(self, sysid: int, config: GroundEstimateConfig | None = None) -> None:
        self.sysid = sysid
        self.config = config or GroundEstimateConfig()
        self.estimators = {kind: LiveEstimator(LiveEstimatorConfig(
            kind=kind, init_samples=self.config.init_samples)) for kind in self.config.kinds}
        self.topics = {kind: f"ground_estimate_{kind}" for kind in self.config.kinds}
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
        for kind, est in self.estimators.items():
            est.update(readings)
            if est.ready:
                a, z = est.attitude, est.altitude
                rows.append((self.topics[kind], (t_ground, t_boot, self.sysid, float(a[0]),
                                                 float(a[1]), float(a[2]), float(z[1]),
                                                 float(z[0]))))
        return rows

    @property
    def ready(self) -> bool:
        return any(est.ready for est in self.estimators.values())
