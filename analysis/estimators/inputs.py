"""The estimators' inputs from one flight, and the heights every height filter reads.

:class:`SensorInputs` is what a log reader's flight becomes
(:func:`replay.sensor_inputs.sensor_inputs`) and what every registered estimator reruns on
(:mod:`analysis.estimators.registry`): the IMU, the magnetometer held on the IMU times, the
barometer, the velocities, the GNSS heights, the earth field, the log's own EKF2
parameters, and what the vehicle's own EKF logged it fused from other sources (external vision,
a GNSS heading, a range finder: :class:`LoggedAid`), times in seconds from the first IMU sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from analysis.estimators.aiding import EarthField
from analysis.estimators.altitude_kf import AltitudeKfConfig, baro_to_z

#: The velocity of ``local_position`` (the vehicle's own estimate): its sigma per sample (m/s,
#: :mod:`analysis.estimators.aiding`).
SIGMA_LOCAL_POSITION = 0.02
#: The GNSS heights are put in the barometer's frame over their first this many seconds.
GNSS_HEIGHT_ORIGIN_S = 5.0

#: The sources of PX4's EKF2 for each quantity, most trusted first (its own order of
#: preference: estimator_status_flags ``cs_<name>``).
YAW_SOURCES = ("ev_yaw", "gps_yaw", "mag_3d", "mag_hdg")
HEIGHT_SOURCES = ("ev_hgt", "rng_hgt", "gps_hgt", "baro_hgt")
VELOCITY_SOURCES = ("gps", "ev_vel", "opt_flow")
#: Logged observations by the EKF2 source they belong to: the aid source topic's name
#: (``estimator_aid_src_<name>``) for each ``cs_<flag>``.
LOGGED_AID_OF_SOURCE = {"ev_yaw": "ev_yaw", "gps_yaw": "gnss_yaw", "ev_hgt": "ev_hgt",
                        "rng_hgt": "rng_hgt", "ev_pos": "ev_pos", "ev_vel": "ev_vel"}


@dataclass(frozen=True)
class LoggedAid:
    """One source's observations as the vehicle's EKF logged them (PX4's
    ``estimator_aid_src_<name>``): at their sample times t (M,) (s, from the first IMU sample),
    the observation (M, d) in the EKF's frame (NED; heights NED down, yaw in rad) and its
    variance (M, d) as the EKF fused it, and whether it was fused (M,)."""

    t: np.ndarray
    observation: np.ndarray
    variance: np.ndarray
    fused: np.ndarray

    def until(self, t_to: float) -> LoggedAid:
        j = int(np.searchsorted(self.t, t_to, side="right"))
        return LoggedAid(self.t[:j], self.observation[:j], self.variance[:j], self.fused[:j])


def onboard_source(fused: frozenset[str] | None, order: tuple[str, ...]) -> str | None:
    """The first of ``order`` the vehicle's EKF relied on (None: none, or not known)."""
    if fused is None:
        return None
    return next((name for name in order if name in fused), None)


@dataclass(frozen=True)
class SensorInputs:
    """The estimators' inputs, times in s from the first IMU sample (``t0`` in the flight's
    time base). mag (N, 3) held on the IMU times with mag_mask its fresh samples, or None;
    baro_t, pressure_pa or None; velocity_t, velocity_ned, velocity_valid or None."""

    t0: float
    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    mag: np.ndarray | None
    mag_mask: np.ndarray | None
    mag_source: str | None
    baro_t: np.ndarray | None
    pressure_pa: np.ndarray | None
    velocity_t: np.ndarray | None
    velocity_ned: np.ndarray | None
    velocity_valid: np.ndarray | None
    velocity_sigma: float
    gyro_interval_mean: bool
    declination_rad: float
    notes: tuple[str, ...] = ()
    declination_source: str = "none"
    earth_field: EarthField | None = None
    position: tuple[float, float, float] | None = None
    mag_bias0_gauss: tuple[float, float, float] | None = None
    gps_height_t: np.ndarray | None = None
    gps_height_z: np.ndarray | None = None
    gps_height_sigma: np.ndarray | None = None
    #: The receiver's own velocity (the INS EKF's measurement): times, NED (M, 3) with vd NaN
    #: where the receiver gives only ground speed and course (GPS_RAW_INT), and the accuracy
    #: it reports (M,) (NaN: none). None without a 3D fix with a velocity.
    gnss_velocity_t: np.ndarray | None = None
    gnss_velocity_ned: np.ndarray | None = None
    gnss_velocity_sigma: np.ndarray | None = None
    #: The log's PX4 EKF2 noise parameters (``EKF2_*``), which the INS EKF starts from.
    ekf2_params: dict[str, float] = field(default_factory=dict)
    #: The first IMU sample on the log's own time base, and how fast the clock the inputs are
    #: on (the vehicle's) ran against it: ``t_log = t0_log + t / clock_rate``.
    t0_log: float | None = None
    clock_rate: float = 1.0
    #: What the vehicle's EKF logged it fused from sources other than the sensors above, by
    #: aid source name (``ev_pos``, ``ev_hgt``, ``ev_yaw``, ``ev_vel``, ``gnss_yaw``,
    #: ``rng_hgt``), and the EKF2 sources (``cs_*`` names) it relied on in flight (None: the
    #: log does not say).
    logged_aid: dict[str, LoggedAid] = field(default_factory=dict)
    onboard_fused: frozenset[str] | None = None

    def log_time(self, t: np.ndarray) -> np.ndarray:
        """Times relative to the first IMU sample (s) on the log's own time base."""
        t0 = self.t0 if self.t0_log is None else self.t0_log
        return t0 + np.asarray(t, dtype=np.float64) / self.clock_rate

    @property
    def samples(self) -> int:
        return int(self.t.shape[0])

    def window(self, t_to: float) -> SensorInputs:
        """The inputs up to ``t_to`` (s, relative): the tuning part of a flight."""
        k = int(np.searchsorted(self.t, t_to, side="right"))

        def cut(tt: np.ndarray | None, *arrays: np.ndarray | None) -> list:
            if tt is None:
                return [None] * (1 + len(arrays))
            j = int(np.searchsorted(tt, t_to, side="right"))
            return [tt[:j], *(None if a is None else a[:j] for a in arrays)]

        bt, bp = cut(self.baro_t, self.pressure_pa)
        vt, vv, vok = cut(self.velocity_t, self.velocity_ned, self.velocity_valid)
        gt, gz, gs = cut(self.gps_height_t, self.gps_height_z, self.gps_height_sigma)
        gvt, gv, gvs = cut(self.gnss_velocity_t, self.gnss_velocity_ned,
                           self.gnss_velocity_sigma)
        return replace(self, t=self.t[:k], gyro=self.gyro[:k], accel=self.accel[:k],
                       mag=None if self.mag is None else self.mag[:k],
                       mag_mask=None if self.mag_mask is None else self.mag_mask[:k],
                       baro_t=bt, pressure_pa=bp, velocity_t=vt, velocity_ned=vv,
                       velocity_valid=vok, gps_height_t=gt, gps_height_z=gz,
                       gps_height_sigma=gs, gnss_velocity_t=gvt, gnss_velocity_ned=gv,
                       gnss_velocity_sigma=gvs,
                       logged_aid={k: a.until(t_to) for k, a in self.logged_aid.items()})


def baro_heights(inputs: SensorInputs, altitude: AltitudeKfConfig
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    """The barometric heights (20) as NED z about the mean of the first
    ``altitude.init_samples`` readings, at the barometer's times; None without a barometer."""
    if inputs.pressure_pa is None or inputs.pressure_pa.size < 2:
        return None
    p = inputs.pressure_pa
    h_ref = -float(np.mean(baro_to_z(p[:max(1, altitude.init_samples)], altitude.p_sea)))
    return inputs.baro_t, baro_to_z(p, altitude.p_sea, h_ref)


def gnss_heights_on_baro(inputs: SensorInputs, baro: tuple[np.ndarray, np.ndarray] | None
                         ) -> np.ndarray | None:
    """The GNSS heights shifted into the barometer's frame: by the median of their difference
    over the first :data:`GNSS_HEIGHT_ORIGIN_S` of fixes (None without GNSS heights).

    Both are relative heights and the filters take them as one frame at the start. About the
    first fix alone, that fix's own error (about a metre vertically, on a 0.8 m epv) would put
    the frames that far apart, which the barometer's bias state then takes seconds to absorb
    (and the start of a comparison with a reference with it). The difference, not the heights,
    is averaged, so that a vehicle already climbing does not shift them. PX4 sets its GNSS
    height origin from its current height for the same reason."""
    if inputs.gps_height_t is None or inputs.gps_height_t.size < 2:
        return None
    z = inputs.gps_height_z
    if baro is None:
        return z
    bt, bz = baro
    tg = inputs.gps_height_t
    first = (tg <= tg[0] + GNSS_HEIGHT_ORIGIN_S) & (tg >= bt[0]) & (tg <= bt[-1])
    if not first.any():
        return z
    return z - float(np.median(z[first] - np.interp(tg[first], bt, bz)))
