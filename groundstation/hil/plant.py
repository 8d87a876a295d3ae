"""One HIL run's plant: the simulated ALIV3 stepped one IMU period at a time, the messages it
owes the board at each step, and the figures of the run.

The block knows nothing of links or clocks: :class:`~groundstation.hil.bridge.HilBridge` decides
when it steps (at real time while freewheeling, or once per answer in lockstep) and sends what
:meth:`HilPlant.messages` returns. Simulated time starts at 0 and the first sample is taken
after the first step, so PX4, which takes its clock from HIL_SENSOR ``time_usec`` in lockstep,
never sees a clock at 0 (it sends no controls while its clock reads 0). A run that follows
another on the same link starts its clock where the last one stopped (``clock_offset_us``):
a board that restarted may already have set its clock from the old run's samples, and PX4
takes whatever time it is given, backwards too.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace

import numpy as np

from analysis.model.airframe import Airframe
from analysis.model.sensors import SensorConfig
from analysis.model.simulated_airframe import SimulatedAirframe
from analysis.model.state import PHI, THETA, X_POS, Y_POS, Z_POS
from flightdata.mavlink.dialect import mavlink
from groundstation.hil.messages import (
    ARMED_FLAG,
    Home,
    controls_to_pwm,
    hil_gps_message,
    hil_sensor_message,
    hil_state_message,
)
from groundstation.hil.vision import VisionConfig, VisionSource

NO_CONTROLS = [0.0] * 16  # what PX4 SITL sends while disarmed, and all there is before it


@dataclass
class HilReport:
    """The figures of one run (``aliv hil --json``)."""

    sim_time_s: float = 0.0
    steps: int = 0
    lockstep: bool = False
    lockstep_reason: str = ""
    max_abs_roll_deg: float = 0.0
    max_abs_pitch_deg: float = 0.0
    position_drift_m: float = 0.0
    max_altitude_m: float = 0.0
    armed_s: float = 0.0
    trajectory_sha256: str = ""
    stopped_because: str = ""
    #: steps taken at real time before the board's first controls
    freewheel_steps: int = 0
    #: wall seconds from having a peer to the first HIL_SENSOR sent, and to the first controls
    first_sensor_after_s: float | None = None
    first_controls_after_s: float | None = None
    #: the rate HIL_STATE_QUATERNION went at (0: not sent), and how many went
    state_rate_hz: float = 0.0
    state_messages: int = 0
    #: external vision (ODOMETRY) messages sent
    vision_messages: int = 0
    #: lockstep: samples sent again because no answer came (a lost datagram), and steps
    #: taken without an answer even then
    resent_samples: int = 0
    unanswered_steps: int = 0
    #: lockstep: wall seconds spent on the steps whose answer was late or lost, the smoothed
    #: round trip of a sample and its answer, and the wait for an answer it gave at the end
    recovery_wait_s: float = 0.0
    round_trip_ms: float = 0.0
    resend_after_ms: float = 0.0

    def as_dict(self) -> dict:
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in vars(self).items()}


@dataclass(frozen=True)
class PlantConfig:
    seed: int = 0
    gps_rate_hz: float = 10.0
    home: Home = field(default_factory=Home)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    #: keep the truth of every step in :attr:`HilPlant.trajectory` (for analysis, tests)
    keep_trajectory: bool = False
    #: external vision (ODOMETRY) for the board; none by default
    vision: VisionConfig = field(default_factory=VisionConfig)
    #: a hard-iron disturbance added to every magnetometer reading, body FRD, gauss (a compass
    #: beside steel or a power lead, as indoors, where a vehicle flies on vision)
    mag_offset_gauss: tuple[float, float, float] = (0.0, 0.0, 0.0)


class HilPlant:
    """The vehicle of one run."""

    def __init__(self, airframe: Airframe, config: PlantConfig, state_rate_hz: float = 0.0,
                 clock_offset_us: int = 0) -> None:
        self.airframe = airframe
        self.config = config
        self.clock_offset_us = clock_offset_us
        self.body = SimulatedAirframe(airframe, config.sensors, config.seed)
        self.report = HilReport()
        self.trajectory: list[np.ndarray] = []  # [t, 12 truth states] per step, if kept
        self._digest = hashlib.sha256()
        self._next_gps_s = 0.0
        self._next_state_s = 0.0
        self.vision = VisionSource(config.vision, config.seed)
        self.set_state_rate(state_rate_hz)

    @property
    def time_s(self) -> float:
        return self.body.time_s

    @property
    def time_usec(self) -> int:
        """The clock the board is sent: simulated time, after the runs before on this link."""
        return self.clock_offset_us + round(self.body.time_s * 1e6)

    @property
    def period_s(self) -> float:
        return self.body.imu_period_s

    def set_state_rate(self, hz: float) -> None:
        """HIL_STATE_QUATERNION from now on at ``hz`` (0: none), on a grid of simulated time
        from 0: the request comes at a wall-clock moment, and a schedule started then would
        put the samples at other steps in each run."""
        hz = max(0.0, float(hz))
        self.report.state_rate_hz = hz
        if hz > 0:
            self._next_state_s = math.ceil(self.body.time_s * hz - 1e-9) / hz

    # --- stepping ----------------------------------------------------------------------
    def step(self, controls: mavlink.MAVLink_hil_actuator_controls_message | None) -> None:
        """One IMU period with the board's controls (None: none yet, all outputs at rest)."""
        if controls is None:
            values, armed = NO_CONTROLS, False
        else:
            values, armed = controls.controls, bool(controls.mode & ARMED_FLAG)
        self.body.advance(controls_to_pwm(values, armed, self.airframe))
        truth = self.body.truth
        self._digest.update(truth.tobytes())
        if self.config.keep_trajectory:
            self.trajectory.append(np.concatenate(([self.body.time_s], truth)))
        r = self.report
        r.steps += 1
        r.sim_time_s = self.body.time_s
        r.max_altitude_m = max(r.max_altitude_m, float(-truth[Z_POS]))
        if armed:
            r.armed_s += self.body.imu_period_s
        if not self.body.on_ground:
            r.max_abs_roll_deg = max(r.max_abs_roll_deg, abs(math.degrees(truth[PHI])))
            r.max_abs_pitch_deg = max(r.max_abs_pitch_deg, abs(math.degrees(truth[THETA])))
        r.position_drift_m = max(r.position_drift_m,
                                 float(math.hypot(truth[X_POS], truth[Y_POS])))

    def messages(self) -> list[mavlink.MAVLink_message]:
        """What the board is owed at the present step: HIL_GPS, HIL_STATE_QUATERNION and the
        vision's ODOMETRY when due, then HIL_SENSOR (last, so a board stepping on HIL_SENSOR
        has the rest first)."""
        t, t_us, cfg = self.body.time_s, self.time_usec, self.config
        out: list[mavlink.MAVLink_message] = []
        if t + 1e-9 >= self._next_gps_s:
            out.append(hil_gps_message(cfg.home, self.body.state[X_POS:Z_POS + 1],
                                       self.body.ned_velocity, t_us))
            self._next_gps_s += 1.0 / cfg.gps_rate_hz
        rate = self.report.state_rate_hz
        if rate > 0 and t + 1e-9 >= self._next_state_s:
            out.append(hil_state_message(cfg.home, self.body.truth, self.body.ned_velocity,
                                         self.body.readings.accel_m_s2, t_us))
            self._next_state_s += 1.0 / rate
            self.report.state_messages += 1
        if self.vision.due(t):
            out.append(self.vision.message(self.body.truth, self.body.ned_velocity, t_us))
            self.report.vision_messages = self.vision.sent
        out.append(self.sensor_message())
        return out

    def sensor_message(self) -> mavlink.MAVLink_hil_sensor_message:
        """HIL_SENSOR of the present step (sent again as it is when an answer is lost)."""
        readings = self.body.readings
        if any(self.config.mag_offset_gauss):
            readings = replace(readings, mag_gauss=readings.mag_gauss
                               + np.asarray(self.config.mag_offset_gauss))
        return hil_sensor_message(readings, self.time_usec)

    def finish(self, stopped_because: str) -> HilReport:
        self.report.stopped_because = stopped_because
        self.report.trajectory_sha256 = self._digest.hexdigest()
        return self.report
