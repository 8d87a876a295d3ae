"""The HIL bridge: the ground station is the plant for a board running with SYS_HITL=1.

It receives HIL_ACTUATOR_CONTROLS, steps the tilt-quadrotor model
(:class:`~analysis.model.simulated_airframe.SimulatedAirframe`: plant, sensors, ground) one IMU
period per control message, and sends HIL_SENSOR (every period, with ``fields_updated``),
HIL_GPS (10 Hz) and HIL_STATE_QUATERNION (the truth).

Lockstep (PX4's, asked for by bit 0 of the controls' ``flags``): the simulation waits for the
board's controls before each step, so simulated time runs only as fast as the pair can go,
and two runs with one seed give the same trajectory. Without the flag it runs in real time
with the latest controls. Until the first controls arrive it re-sends its first sensor
message, so the board may start after the bridge.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field

import numpy as np

from analysis.model.airframe import ALIV3, Airframe
from analysis.model.sensors import SensorConfig
from analysis.model.simulated_airframe import SimulatedAirframe
from analysis.model.state import PHI, THETA, X_POS, Y_POS, Z_POS
from groundstation.link.hil_messages import (
    ARMED_FLAG,
    LOCKSTEP_FLAG,
    Home,
    controls_to_pwm,
    hil_gps_message,
    hil_sensor_message,
    hil_state_message,
)
from groundstation.link.protocol import LinkError, mavlink, open_connection

SIMULATOR_SYSID = 1
SIMULATOR_COMPID = mavlink.MAV_COMP_ID_USER1  # not the autopilot (compid 1)


@dataclass(frozen=True)
class HilConfig:
    seed: int = 0
    duration_s: float | None = None
    gps_rate_hz: float = 10.0
    state_rate_hz: float = 50.0
    #: how long to wait for the board's controls before giving up, wall seconds
    board_timeout_s: float = 10.0
    #: keep the truth of every step in :attr:`HilBridge.trajectory` (for analysis, tests)
    keep_trajectory: bool = False
    home: Home = field(default_factory=Home)
    sensors: SensorConfig = field(default_factory=SensorConfig)


@dataclass
class HilReport:
    sim_time_s: float = 0.0
    steps: int = 0
    lockstep: bool = False
    max_abs_roll_deg: float = 0.0
    max_abs_pitch_deg: float = 0.0
    position_drift_m: float = 0.0
    max_altitude_m: float = 0.0
    armed_s: float = 0.0
    trajectory_sha256: str = ""
    stopped_because: str = ""

    def as_dict(self) -> dict:
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in vars(self).items()}


class HilBridge:
    """The plant side of HIL over one MAVLink connection."""

    def __init__(self, connection: str, config: HilConfig | None = None,
                 airframe: Airframe = ALIV3, signing_key: bytes | None = None) -> None:
        self.config = config or HilConfig()
        self.airframe = airframe
        self.link = open_connection(connection, SIMULATOR_SYSID, SIMULATOR_COMPID, signing_key)
        self.body = SimulatedAirframe(airframe, self.config.sensors, self.config.seed)
        self.report = HilReport()
        self._digest = hashlib.sha256()
        self._next_gps_s = 0.0
        self._next_state_s = 0.0
        self._stop = False
        self.trajectory: list[np.ndarray] = []  # [t, 12 truth states] per step, if kept

    def stop(self) -> None:
        self._stop = True

    def run(self) -> HilReport:
        """Step until the duration is reached, the board goes silent, or :meth:`stop`."""
        cfg = self.config
        controls = self._first_controls()
        self.report.lockstep = bool(controls.flags & LOCKSTEP_FLAG)
        wall_start = time.monotonic()
        try:
            while not self._stop:
                if cfg.duration_s is not None and self.body.time_s >= cfg.duration_s - 1e-9:
                    self.report.stopped_because = "duration"
                    break
                armed = bool(controls.mode & ARMED_FLAG)
                self._step(controls_to_pwm(controls.controls, armed, self.airframe), armed)
                self._send_sensors()
                if self.report.lockstep:
                    controls = self._wait_controls(controls)
                    if controls is None:
                        self.report.stopped_because = "board silent"
                        break
                else:
                    controls = self._latest_controls(controls)
                    lag = self.body.time_s - (time.monotonic() - wall_start)
                    if lag > 0:
                        time.sleep(lag)
        finally:
            self.report.trajectory_sha256 = self._digest.hexdigest()
            self.link.close()
        return self.report

    # --- one step --------------------------------------------------------------------------
    def _step(self, pwm: np.ndarray, armed: bool) -> None:
        self.body.advance(pwm)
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

    def _send_sensors(self) -> None:
        t = self.body.time_s
        t_us = round(t * 1e6)
        cfg = self.config
        if t + 1e-9 >= self._next_gps_s:
            self.link.mav.send(hil_gps_message(cfg.home, self.body.state[X_POS:Z_POS + 1],
                                               self.body.ned_velocity, t_us))
            self._next_gps_s += 1.0 / cfg.gps_rate_hz
        if t + 1e-9 >= self._next_state_s:
            self.link.mav.send(hil_state_message(cfg.home, self.body.truth,
                                                 self.body.ned_velocity,
                                                 self.body.readings.accel_m_s2, t_us))
            self._next_state_s += 1.0 / cfg.state_rate_hz
        self.link.mav.send(hil_sensor_message(self.body.readings, t_us))

    # --- receiving -------------------------------------------------------------------------
    def _first_controls(self) -> mavlink.MAVLink_hil_actuator_controls_message:
        """Offer the first sensor sample until the board answers."""
        deadline = time.monotonic() + self.config.board_timeout_s
        while time.monotonic() < deadline and not self._stop:
            self._send_sensors_again()
            msg = self.link.recv_match(type="HIL_ACTUATOR_CONTROLS", blocking=True, timeout=0.5)
            if msg is not None:
                return msg
        raise LinkError(f"no HIL_ACTUATOR_CONTROLS from the board within "
                        f"{self.config.board_timeout_s:g} s (is it running with SYS_HITL=1?)")

    def _send_sensors_again(self) -> None:
        self._next_gps_s = self._next_state_s = self.body.time_s
        self._send_sensors()

    def _wait_controls(self, previous):
        """The controls that answer the sensor sample just sent (older answers are stale:
        the board stamps its controls with the time of the sample it acted on)."""
        sent_us = round(self.body.time_s * 1e6)
        deadline = time.monotonic() + self.config.board_timeout_s
        while time.monotonic() < deadline and not self._stop:
            msg = self.link.recv_match(type="HIL_ACTUATOR_CONTROLS", blocking=True, timeout=0.2)
            if msg is not None and msg.time_usec >= sent_us:
                return msg
        return None

    def _latest_controls(self, previous):
        latest = previous
        while (msg := self.link.recv_match(type="HIL_ACTUATOR_CONTROLS", blocking=False)):
            latest = msg
        return latest
