"""External vision for the board: what a motion-capture system or a visual-inertial odometry
camera gives PX4, as the simulator sends it.

PX4's simulator interface takes ODOMETRY from the simulator (``SimulatorMavlink.cpp``,
``handle_message_odometry``) and publishes it as ``vehicle_visual_odometry`` for EKF2, which
fuses its position, velocity, yaw and height as ``EKF2_EV_CTRL`` says (bits 0-3: horizontal
position, vertical position, velocity, yaw) and takes its height as the reference with
``EKF2_HGT_REF`` 3. The message here is a VIO's: pose in the local NED frame (origin at the
start, north-aligned, as a motion-capture room aligned with the earth), velocity in NED, the
variances of the noise that was added in ``pose_covariance`` and ``velocity_covariance`` (PX4
takes them per axis, :data:`POSE_VARIANCE_INDEX`), ``estimator_type`` VISION. The noise is
white and drawn from a generator of its own, so that turning vision on does not change the
other sensors' noise of a seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.model.frames import euler_to_quaternion
from analysis.model.state import PHI, PSI, THETA, X_POS, Z_POS
from flightdata.mavlink.dialect import mavlink

#: where PX4 reads the variances in ODOMETRY's upper-triangle 6x6 covariance (x, y, z, roll,
#: pitch, yaw): the diagonal's entries
POSE_VARIANCE_INDEX = (0, 6, 11, 15, 18, 20)
VELOCITY_VARIANCE_INDEX = (0, 6, 11)
#: the vision noise's generator is seeded apart from the sensors' (the seed plus this)
SEED_OFFSET = 7919


@dataclass(frozen=True)
class VisionConfig:
    """Rate and white noise of the simulated external vision (0 Hz: none).

    The defaults are a VIO camera's order of magnitude, below PX4's own EV noise floors
    (``EKF2_EVP_NOISE``, ``EKF2_EVV_NOISE`` 0.1, ``EKF2_EVA_NOISE`` 0.1 rad) so that PX4 weighs
    it by its parameters, as on a real vehicle."""

    rate_hz: float = 0.0
    position_noise_m: float = 0.02
    velocity_noise_m_s: float = 0.05
    attitude_noise_rad: float = 0.01

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 0.0 <= self.rate_hz <= 500.0):
            raise ValueError(f"vision rate must be 0..500 Hz, got {self.rate_hz!r}")
        for name in ("position_noise_m", "velocity_noise_m_s", "attitude_noise_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"vision {name}: must not be negative, got {value!r}")

    @property
    def enabled(self) -> bool:
        return self.rate_hz > 0.0


class VisionSource:
    """ODOMETRY at :attr:`VisionConfig.rate_hz` on a grid of simulated time from 0."""

    def __init__(self, config: VisionConfig, seed: int) -> None:
        self.config = config
        self._rng = np.random.default_rng(seed + SEED_OFFSET)
        self._next_s = 0.0
        self.sent = 0

    def due(self, time_s: float) -> bool:
        return self.config.enabled and time_s + 1e-9 >= self._next_s

    def message(self, truth: np.ndarray, velocity_ned: np.ndarray,
                time_usec: int) -> mavlink.MAVLink_odometry_message:
        """The vision sample of the truth now (the plant's 12 states, its NED velocity)."""
        cfg = self.config
        self._next_s += 1.0 / cfg.rate_hz
        self.sent += 1
        position = truth[X_POS:Z_POS + 1] + self._rng.normal(0.0, cfg.position_noise_m, 3)
        velocity = velocity_ned + self._rng.normal(0.0, cfg.velocity_noise_m_s, 3)
        roll, pitch, yaw = (truth[i] + self._rng.normal(0.0, cfg.attitude_noise_rad)
                            for i in (PHI, THETA, PSI))
        q = euler_to_quaternion(roll, pitch, yaw)
        pose = [math.nan] * 21
        for i, index in enumerate(POSE_VARIANCE_INDEX):
            sigma = cfg.position_noise_m if i < 3 else cfg.attitude_noise_rad
            pose[index] = sigma * sigma
        twist = [math.nan] * 21
        for index in VELOCITY_VARIANCE_INDEX:
            twist[index] = cfg.velocity_noise_m_s ** 2
        return mavlink.MAVLink_odometry_message(
            time_usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED,
            *(float(v) for v in position), [float(v) for v in q],
            *(float(v) for v in velocity), math.nan, math.nan, math.nan, pose, twist,
            reset_counter=0, estimator_type=mavlink.MAV_ESTIMATOR_TYPE_VISION, quality=100)
