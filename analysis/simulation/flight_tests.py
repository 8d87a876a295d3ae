"""The flight test of seed section 4.2 as figures: the drift to the left and the roll that holds
position (``trim-fault``), the yaw manoeuvres' rates and the theta servos' symmetry
(``yaw-90``, ``yaw-360``).

The real ALIV3 flew on its attitude (and altitude) controller with the pilot correcting
position by attitude commands, so these scenarios fly without the position loop, and the
"small positive tilt required to maintain position" is found as the roll reference that
stops the lateral drift: a secant search on the lateral velocity over the last seconds.

The drift settles: the plant's linear drag (``Airframe.linear_drag_xy_per_s``, k) stops the
trim error's side force F accelerating the vehicle, m y'' = F - m k y', so the drift speed
approaches F / (m k) with the time constant 1/k (6.7 s at PX4's default k). Its terminal value
is estimated from the last window's speed and acceleration, v + a / k (which is F / (m k)
whether or not the run was long enough to reach it), and the drift counts as settled when the
speed changes by less than ``SETTLED_FRACTION`` of itself over the window.
"""

from __future__ import annotations

import numpy as np

from analysis.model.state import PHI, PSI, R_RATE, Y_POS
from analysis.simulation.closed_loop import ClosedLoopLog, run_closed_loop
from analysis.simulation.scenario_types import Figures, ScenarioResult

DEG = np.pi / 180.0
#: A hobby servo's datasheet speed, 0.10 s per 60 degrees (e.g. a standard digital servo at
#: 6 V): what the tilt servos' motion is judged against.
SERVO_DATASHEET_DEG_S = 600.0
DRIFT_WINDOW_S = 4.0  # the lateral velocity is judged over the run's last seconds
#: The drift has settled when its speed changes by less than this fraction over the window.
SETTLED_FRACTION = 0.02
SEARCH_ITERATIONS = 4
S_THETA2, S_THETA4 = 6, 7  # servos 3 and 4 of the seed (the theta tilts), input order

#: trim-fault's default servo trim error, us, and the servo it is on (seed input order)
TRIM_ERROR_US = -30.0
TRIM_FAULT_SERVO = 4  # s_phi2: a lower PWM tilts rotor 2 to push the vehicle left (-y)


def trim_offset(trim_error_us: float) -> np.ndarray:
    """The PWM the actuators add for trim-fault's servo trim error."""
    offset = np.zeros(8)
    offset[TRIM_FAULT_SERVO] = trim_error_us
    return offset


def _lateral_velocity(t: np.ndarray, y: np.ndarray) -> float:
    last = t >= t[-1] - DRIFT_WINDOW_S
    return float(np.polyfit(t[last], y[last], 1)[0])


def _lateral_acceleration(t: np.ndarray, y: np.ndarray) -> float:
    """y'' over the last window: twice the quadratic term of a parabola fitted to y."""
    last = t >= t[-1] - DRIFT_WINDOW_S
    t_mid = 0.5 * (t[last][0] + t[-1])  # centred, for a well-conditioned fit
    return float(2.0 * np.polyfit(t[last] - t_mid, y[last], 2)[0])


def drift_figures(t: np.ndarray, y: np.ndarray, drag_per_s: float) -> Figures:
    """The drift over the last window: its speed (the slope of y, as the drift was always
    measured), its acceleration, whether it has settled, its terminal speed v + a / k and
    time constant 1/k (None without drag: then it accelerates for ever)."""
    v = _lateral_velocity(t, y)
    a = _lateral_acceleration(t, y)
    return {
        "drift_velocity_level_m_s": v,  # negative: to the left (-y, body y is right)
        "drift_acceleration_level_m_s2": a,
        "drift_settled": bool(abs(a) * DRIFT_WINDOW_S <= SETTLED_FRACTION * abs(v)),
        "drift_terminal_velocity_m_s": v + a / drag_per_s if drag_per_s > 0 else None,
        "drift_time_constant_s": 1.0 / drag_per_s if drag_per_s > 0 else None,
    }


def trim_fault_figures(result: ScenarioResult, trim_error_us: float) -> Figures:
    """Drift with a level reference (its speed, settled or not), and the roll (reference and
    flown) that holds y: the secant search drives the drift's terminal speed to zero (the
    roll whose side force cancels the trim error's, whatever is left of the drift flown
    before it), or without drag the speed over the last window."""
    log = result.log
    t = log.time_s
    k = result.airframe.linear_drag_xy_per_s
    drift = drift_figures(t, log.truth[:, Y_POS], k)
    base_ref = log.reference[0].copy()

    def target(figures: Figures) -> float:
        terminal = figures["drift_terminal_velocity_m_s"]
        return float(figures["drift_velocity_level_m_s"] if terminal is None else terminal)

    def fly(roll_ref_rad: float) -> tuple[ClosedLoopLog, Figures]:
        def reference(times: np.ndarray) -> np.ndarray:
            ref = np.tile(base_ref, (times.size, 1))
            ref[:, PHI] = np.where(times >= 1.0, roll_ref_rad, 0.0)
            return ref
        flown = run_closed_loop(
            airframe=result.airframe, gains=result.gains, reference=reference,
            duration_s=result.scenario.duration_s, start_altitude_m=-base_ref[11],
            feedback=result.scenario.feedback, seed=result.seed, config=result.config,
            position_loop=False, pwm_offset_us=trim_offset(trim_error_us))
        return flown, drift_figures(flown.time_s, flown.truth[:, Y_POS], k)

    # secant on the lateral speed: it is close to linear in the roll reference
    r0, v0 = 0.0, target(drift)
    r1 = 1.0 * DEG if v0 <= 0 else -1.0 * DEG
    flown, held = fly(r1)
    v1 = target(held)
    for _ in range(SEARCH_ITERATIONS):
        if v1 == v0:
            break
        r0, v0, r1 = r1, v1, r1 - v1 * (r1 - r0) / (v1 - v0)
        flown, held = fly(r1)
        v1 = target(held)
    last = flown.time_s >= flown.time_s[-1] - DRIFT_WINDOW_S
    return {
        "trim_error_us": float(trim_error_us),
        **drift,
        "drift_y_level_m": float(log.truth[-1, Y_POS] - log.truth[0, Y_POS]),
        "drifts_left": bool(drift["drift_velocity_level_m_s"] < 0),
        "hold_roll_reference_deg": float(r1 / DEG),
        "hold_roll_deg": float(np.mean(flown.truth[last, PHI]) / DEG),
        "hold_drift_velocity_m_s": held["drift_velocity_level_m_s"],
        "hold_drift_terminal_velocity_m_s": held["drift_terminal_velocity_m_s"],
    }


def yaw_figures(result: ScenarioResult) -> dict[str, float]:
    """Peak yaw rate, and how servos 3 and 4 (the theta tilts) follow the yaw rate."""
    log = result.log
    r = log.truth[:, R_RATE]
    trim = np.asarray(result.gains.trim_pwm_us, dtype=float)
    s3 = log.pwm_us[:, S_THETA2] - trim[S_THETA2]
    s4 = log.pwm_us[:, S_THETA4] - trim[S_THETA4]
    psi = log.truth[:, PSI]
    yaw_error = psi - log.reference[:, PSI]
    angle, rate = servo_motion(result)
    return {
        # fig 12: the motors' yaw pair (2 and 3 against 1 and 4, the signs of (23)'s r' row)
        # beside the yaw rate, and the tilt servos'
        "motor_yaw_pair_yaw_rate_correlation": _corr(
            log.pwm_us[:, 1] + log.pwm_us[:, 2] - log.pwm_us[:, 0] - log.pwm_us[:, 3], r),
        "peak_servo_angle_deg": float(np.max(np.abs(angle))),
        "peak_servo_rate_deg_s": float(np.max(np.abs(rate))),
        "servo_datasheet_deg_s": SERVO_DATASHEET_DEG_S,
        "servos_follow_a_datasheet_servo": bool(np.max(np.abs(rate)) <= SERVO_DATASHEET_DEG_S),
        "peak_yaw_rate_deg_s": float(np.max(np.abs(r)) / DEG),
        "yaw_turned_deg": float((psi[-1] - psi[0]) / DEG),
        "peak_yaw_excursion_deg": float(np.max(np.abs(psi - psi[0])) / DEG),
        "servo3_yaw_rate_correlation": _corr(s3, r),
        "servo4_yaw_rate_correlation": _corr(s4, r),
        # the seed saw the servo signals follow the yaw angle (fig 11c, 12c-d): the LQR
        # commands them from the yaw error, so that is where the correlation is
        "servo3_yaw_error_correlation": _corr(s3, yaw_error),
        "servo4_yaw_error_correlation": _corr(s4, yaw_error),
        "servo3_servo4_correlation": _corr(s3, s4),
        "servo3_servo4_amplitude_ratio": float(np.std(s3) / np.std(s4)) if np.std(s4) else
        float("nan"),
    }


def servo_motion(result: ScenarioResult) -> tuple[np.ndarray, np.ndarray]:
    """The four servos' angles from their trims (deg, N x 4) as the plant's first-order servo
    (2) moves them after the commands, and their rates (deg/s)."""
    log, airframe = result.log, result.airframe
    trim = np.asarray(result.gains.trim_pwm_us, dtype=float)[4:]
    commanded = (log.pwm_us[:, 4:] - trim) * airframe.servo_gain_rad_per_us / DEG
    angle = np.empty_like(commanded)
    angle[0] = commanded[0]
    t = log.time_s
    for k in range(1, t.size):  # the exact step of the lag over each sample
        alpha = 1.0 - np.exp(-(t[k] - t[k - 1]) / airframe.servo_time_constant_s)
        angle[k] = angle[k - 1] + alpha * (commanded[k] - angle[k - 1])
    rate = np.gradient(angle, t, axis=0)
    return angle, rate


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    if np.std(a) == 0 or np.std(b) == 0:
        return 0.0
    return float(np.corrcoef(a, b)[0, 1])
