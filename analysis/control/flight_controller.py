"""The flight controller block: estimators, the LQR control law and flight modes.

What runs on the vehicle (the modified PX4 of the seed): it takes the sensor readings and the
horizontal position and velocity that the seed assumes known (3.1; from GPS or motion
capture), and gives the eight PWM outputs. The simulated vehicle feeds it the simulated
sensors and the true horizontal state; the board half of HIL feeds it HIL_SENSOR and HIL_GPS.

Modes, named after what PX4 does:
- ``ready``: on the ground. Disarmed, the motors are stopped (PWM below the minimum, as PX4's
  900 us); armed, they idle at the minimum PWM.
- ``takeoff``: climbs at ``MPC_Z_VEL_MAX_UP`` to ``MIS_TAKEOFF_ALT`` above the take-off
  point, then ``hold``.
- ``hold``: holds position, altitude and heading (PX4's loiter).
- ``land``: descends at ``MPC_LAND_SPEED``; once on the ground (low altitude, motors at
  their minimum for a second) it disarms and returns to ``ready``.
- ``offboard``: follows position or attitude targets (MAVLink offboard setpoints).
- ``manoeuvre``: flies a reference schedule (the seed's scenarios) about the hold point,
  then ``hold``.
Parameters (:mod:`analysis.control.flight_params`) take effect in flight: new LQR weights redesign
the gains at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from analysis.control.feedback import Controller
from analysis.control.flight_params import (
    altitude_kf_config,
    check_param,
    default_params,
    full_ekf_config,
    lqr_weights,
    seed_ekf_config,
    servo_trims_us,
)
from analysis.control.linear_model import linearize_hover, seed_model
from analysis.control.lqr import design_controller
from analysis.estimators.entry import LiveAttitudeFilter, LiveSettings
from analysis.estimators.live import ESTIMATOR_KINDS, LiveEstimator, LiveEstimatorConfig
from analysis.estimators.registry import live_estimator, live_names
from analysis.model.airframe import ALIV3, Airframe
from analysis.model.simulated_airframe import SensorReadings
from analysis.model.state import PHI, PSI, THETA, U_VEL, V_VEL, W_VEL, X_POS, Y_POS, Z_POS

MODES = ("ready", "takeoff", "hold", "land", "offboard", "manoeuvre")
#: The controller fed the simulator's truth rather than an estimate.
TRUTH = "truth"
DISARMED_PWM_US = 900.0  # PX4's PWM_MAIN_DISARM: ESCs stop the motors


@dataclass(frozen=True)
class FlightControllerConfig:
    #: a registered live estimator ("full", robust at any heading; "seed", the seed's) or
    #: "truth" (the simulator's state, with the full EKF's gyro bias)
    estimator: str = "full"
    gains_from: str = "seed"  # design on (22)-(23) ("seed") or on our linearisation ("model")
    control_rate_hz: float = 250.0
    estimators: LiveEstimatorConfig = field(default_factory=LiveEstimatorConfig)


@dataclass
class HorizontalState:
    """What the seed assumes known: NED x, y and their rates (GPS or motion capture)."""

    x_m: float = 0.0
    y_m: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0


class FlightController:
    """Estimators + LQR + modes. Call :meth:`update` once per IMU sample."""

    def __init__(self, airframe: Airframe = ALIV3,
                 config: FlightControllerConfig | None = None,
                 params: dict[str, float] | None = None) -> None:
        self.airframe = airframe
        self.config = config or FlightControllerConfig()
        if self.config.estimator not in (TRUTH, *live_names()):
            raise ValueError(f"estimator: {', '.join((*live_names(), TRUTH))}, got "
                             f"{self.config.estimator!r}")
        self.params = default_params()
        for name, value in (params or {}).items():
            self.params[name] = check_param(name, value)
        kind = "full" if self.config.estimator == TRUTH else self.config.estimator
        est = self.config.estimators
        g = airframe.gravity_m_s2  # the filters' gravity model is the airframe's
        self.estimator: LiveAttitudeFilter
        if kind in ESTIMATOR_KINDS:  # the seed's and the full EKF, with their parameters
            self.estimator = LiveEstimator(replace(est, kind=kind, seed=replace(est.seed, g=g),
                                                   full=replace(est.full, g=g)))
        else:
            self.estimator = live_estimator(kind).live(
                LiveSettings(init_samples=est.init_samples, gravity_m_s2=g))
        self._apply_estimator_params()
        self._design()
        self.armed = False
        self.mode = "ready"
        self.time_s = 0.0
        self.estimate = np.zeros(12)  # what the controller is fed, seed state order
        self.reference = np.zeros(12)
        self.pwm_us = self._stopped_pwm()
        self._hold = np.zeros(12)
        self._offboard_target: np.ndarray | None = None
        self._manoeuvre: Callable[[float], np.ndarray] | None = None
        self._manoeuvre_start = 0.0
        self._manoeuvre_length = 0.0
        self._landed_since: float | None = None
        self._last_velocity: tuple[float, tuple[float, float]] | None = None
        self._accel_ned = np.zeros(3)
        self._accel_known = False
        self.events: list[str] = []  # human-readable log of what the controller decided

    # --- parameters --------------------------------------------------------------------
    def set_param(self, name: str, value: float) -> float:
        """Set a parameter (ValueError if unknown or out of range); returns the stored value."""
        stored = check_param(name, value)
        self.params[name] = stored
        if name.startswith(("LQR_", "TRIM_")):
            self._design()
        elif name.startswith(("EKF_", "KF_", "FEKF_")):
            self._apply_estimator_params()
        return stored

    def _design(self) -> None:
        model = (seed_model(self.airframe) if self.config.gains_from == "seed"
                 else linearize_hover(self.airframe))
        gains = design_controller(model, lqr_weights(self.params))
        trim = gains.trim_pwm_us.copy()
        trim[4:] += np.array(servo_trims_us(self.params))
        gains = replace(gains, trim_pwm_us=trim)
        if hasattr(self, "controller"):
            self.controller.set_gains(gains)
        else:
            self.controller = Controller(gains, self.airframe)

    def _apply_estimator_params(self) -> None:
        """EKF_*, FEKF_* and KF_ALT_* into the seed's and the full EKF (another registered
        estimator keeps its own configuration)."""
        if not isinstance(self.estimator, LiveEstimator):
            return
        cfg = self.estimator.config
        self.estimator.set_config(replace(
            cfg,
            seed=seed_ekf_config(self.params, cfg.seed),
            full=full_ekf_config(self.params, cfg.full),
            altitude=altitude_kf_config(self.params, cfg.altitude),
        ))

    # --- commands (what MAVLink commands map to) ------------------------------------------
    def arm(self) -> tuple[bool, str]:
        if self.armed:
            return True, "already armed"
        if not self.estimator.ready:
            return False, "estimator not ready"
        if self.mode != "ready":
            return False, f"cannot arm in {self.mode}"
        self.armed = True
        self._log("armed")
        return True, "armed"

    def disarm(self, force: bool = False) -> tuple[bool, str]:
        if not self.armed:
            return True, "already disarmed"
        if self.mode != "ready" and not force:
            return False, "in flight: land first (or force)"
        self.armed = False
        self._enter("ready", "disarmed")
        return True, "disarmed"

    def takeoff(self, altitude_m: float | None = None) -> tuple[bool, str]:
        if not self.armed:
            return False, "not armed"
        # the command's altitude is for this take-off only (PX4); else MIS_TAKEOFF_ALT
        valid = altitude_m is not None and math.isfinite(altitude_m) and altitude_m > 0
        self._takeoff_altitude_m = altitude_m if valid else self.params["MIS_TAKEOFF_ALT"]
        self._hold = self._current_point()
        self._hold[Z_POS] = self.estimate[Z_POS]
        self._enter("takeoff", f"takeoff to {self._takeoff_altitude_m:.1f} m")
        return True, "taking off"

    def land(self) -> tuple[bool, str]:
        if not self.armed or self.mode == "ready":
            return False, "not flying"
        self._hold = self._current_point()
        self._landed_since = None
        self._thrust_avg = float(np.mean(self.pwm_us[:4]))
        self._enter("land", "landing")
        return True, "landing"

    def hold(self) -> tuple[bool, str]:
        if not self.armed or self.mode == "ready":
            return False, "not flying"
        self._hold = self._current_point()
        self._enter("hold", "holding")
        return True, "holding"

    def set_position_target(self, x: float, y: float, z: float, yaw: float) -> None:
        """Offboard position setpoint (NED, m; yaw rad); NaN keeps the current value."""
        target = self._current_point()
        for index, value in ((X_POS, x), (Y_POS, y), (Z_POS, z), (PSI, yaw)):
            if math.isfinite(value):
                target[index] = value
        self._offboard_target = target

    def set_attitude_target(self, roll: float, pitch: float, yaw: float) -> None:
        """Offboard attitude setpoint (rad), position and altitude held where they are."""
        target = self._hold.copy() if self.mode == "offboard" else self._current_point()
        target[PHI], target[THETA] = roll, pitch
        if math.isfinite(yaw):
            target[PSI] = yaw
        self._offboard_target = target

    def start_offboard(self) -> tuple[bool, str]:
        if not self.armed or self.mode in ("ready", "land"):
            return False, "not flying"
        if self._offboard_target is None:
            return False, "no setpoint yet"
        self._enter("offboard", "offboard")
        return True, "offboard"

    def start_manoeuvre(self, reference: Callable[[float], np.ndarray], length_s: float,
                        name: str = "manoeuvre") -> tuple[bool, str]:
        """Fly ``reference(t)`` (12-state offsets from the hold point) for ``length_s``."""
        if not self.armed or self.mode in ("ready", "land", "takeoff"):
            return False, "not flying"
        self._hold = self._current_point()
        self._manoeuvre = reference
        self._manoeuvre_start = self.time_s
        self._manoeuvre_length = length_s
        self._enter("manoeuvre", f"manoeuvre {name}")
        return True, name

    # --- the loop ------------------------------------------------------------------------
    def update(self, readings: SensorReadings, horizontal: HorizontalState,
               truth: np.ndarray | None = None) -> np.ndarray:
        """One control step: estimate, choose the reference, compute PWM (seed order)."""
        self.time_s = readings.time_s
        self.estimator.update(readings, self._horizontal_acceleration(readings.time_s,
                                                                       horizontal))
        self._feedback(readings, horizontal, truth)
        if not self.armed:
            self.pwm_us = self._stopped_pwm()
            return self.pwm_us
        if self.mode == "ready":
            self.pwm_us = self._idle_pwm()
            return self.pwm_us
        self.reference = self._reference()
        self.pwm_us = self.controller.update(self.estimate, self.reference)
        if self.mode == "land":
            self._detect_landing()
        return self.pwm_us

    def _horizontal_acceleration(self, t: float, h: HorizontalState) -> np.ndarray | None:
        """d/dt of the known horizontal velocity, low-passed (tau 50 ms), for the attitude
        EKF; None until two distinct velocity samples are in (GPS may be slower than the
        IMU: the derivative is taken between changes)."""
        v = (h.vx_m_s, h.vy_m_s)
        last = self._last_velocity
        if last is None:
            self._last_velocity = (t, v)
            return None
        t0, v0 = last
        if v != v0 and t > t0:
            raw = np.array([(v[0] - v0[0]) / (t - t0), (v[1] - v0[1]) / (t - t0), 0.0])
            alpha = min(1.0, (t - t0) / 0.05)
            self._accel_ned += alpha * (raw - self._accel_ned)
            self._last_velocity = (t, v)
            self._accel_known = True
        elif t - t0 > 0.5:  # the velocity stopped coming: do not trust an old derivative
            self._accel_known = False
        return self._accel_ned if self._accel_known else None

    def _feedback(self, r: SensorReadings, h: HorizontalState, truth: np.ndarray | None) -> None:
        est = self.estimator
        x = self.estimate
        x[0:3] = np.asarray(r.gyro_rad_s) - est.gyro_bias
        if self.config.estimator == TRUTH and truth is not None:
            x[PHI:PSI + 1] = truth[PHI:PSI + 1]
            x[W_VEL] = truth[W_VEL]
            x[Z_POS] = truth[Z_POS]
        else:
            x[PHI:PSI + 1] = est.attitude
            x[W_VEL] = est.altitude[0]
            x[Z_POS] = est.altitude[1]
        c, s = math.cos(x[PSI]), math.sin(x[PSI])
        x[U_VEL] = c * h.vx_m_s + s * h.vy_m_s
        x[V_VEL] = -s * h.vx_m_s + c * h.vy_m_s
        x[X_POS], x[Y_POS] = h.x_m, h.y_m

    def _reference(self) -> np.ndarray:
        ref = self._hold.copy()
        t = self.time_s
        if self.mode == "takeoff":
            target = -self._takeoff_altitude_m
            climbed = self.params["MPC_Z_VEL_MAX_UP"] * (t - self._mode_started_s)
            ref[Z_POS] = max(target, self._hold[Z_POS] - climbed)
            if ref[Z_POS] == target and abs(self.estimate[Z_POS] - target) < 0.15:
                self._hold[Z_POS] = target
                self._enter("hold", "takeoff done, holding")
        elif self.mode == "land":
            descended = self.params["MPC_LAND_SPEED"] * (t - self._mode_started_s)
            # keep aiming lower once down, so that the thrust winds down to idle (as PX4 does)
            ref[Z_POS] = min(self._hold[Z_POS] + descended, 3.0)
        elif self.mode == "offboard" and self._offboard_target is not None:
            ref = self._offboard_target.copy()
        elif self.mode == "manoeuvre" and self._manoeuvre is not None:
            elapsed = t - self._manoeuvre_start
            if elapsed >= self._manoeuvre_length:
                self._enter("hold", "manoeuvre done, holding")
            else:
                ref = ref + self._manoeuvre(elapsed)
        return ref

    def _detect_landing(self) -> None:
        """Landed: low, and asking for clearly less thrust than hover for a second (the
        ground carries the rest), as PX4's land detector judges it."""
        alpha = 1.0 / (0.5 * self.config.control_rate_hz)  # ~0.5 s average
        self._thrust_avg += alpha * (float(np.mean(self.pwm_us[:4])) - self._thrust_avg)
        low = self.estimate[Z_POS] > -0.3
        light = self._thrust_avg < 0.97 * self.airframe.hover_pwm_us
        if low and light:
            if self._landed_since is None:
                self._landed_since = self.time_s
            elif self.time_s - self._landed_since > 1.0:
                self.armed = False
                self._enter("ready", "landed, disarmed")
        else:
            self._landed_since = None

    # --- helpers -----------------------------------------------------------------------
    def _current_point(self) -> np.ndarray:
        """Where to hold: in flight the point being held or flown to (the reference: the
        estimate wanders, and holding wherever it happens to be ratchets offsets); on the
        ground where the vehicle is."""
        point = np.zeros(12)
        flying = self.armed and self.mode in ("hold", "offboard", "manoeuvre")
        source = self.reference if flying else self.estimate
        point[X_POS:Z_POS + 1] = source[X_POS:Z_POS + 1]
        point[PSI] = source[PSI]
        return point

    def _stopped_pwm(self) -> np.ndarray:
        pwm = np.full(8, DISARMED_PWM_US)
        pwm[4:] = self.airframe.servo_centre_us + np.array(servo_trims_us(self.params))
        return pwm

    def _idle_pwm(self) -> np.ndarray:
        pwm = self._stopped_pwm()
        pwm[:4] = self.airframe.motor_pwm_min_us
        return pwm

    def _enter(self, mode: str, what: str) -> None:
        self.mode = mode
        self._mode_started_s = self.time_s
        self._log(what)

    def _log(self, what: str) -> None:
        self.events.append(f"{self.time_s:.2f}s {what}")

    _mode_started_s = 0.0
    _takeoff_altitude_m = 2.5
