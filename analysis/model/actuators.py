"""Actuator models (1)-(4): PWM saturation, first-order motor and servo lags, rotor thrust.

The motor state is the lagged PWM, m_i' = (PWM_i - m_i) / tau_m, so that omega_i = K m_i (1)
and T_i = K_T omega_i^2 = (K_T K^2) m_i^2 (3), Q_i = K_Q omega_i^2 = (K_Q / K_T) T_i (4).
The servo state is its angle, a_j' = (K_s (PWM_j - centre) - a_j) / tau_s (2).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from analysis.model.state import (
    MOTOR0,
    P_KQ_KT,
    P_KS,
    P_KT,
    P_PWM_MAX,
    P_PWM_MIN,
    P_SERVO_CENTRE,
    P_TAU_MOTOR,
    P_TAU_SERVO,
    SERVO0,
)


@njit(cache=True)
def saturate_pwm(pwm: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Clip the eight commands (seed input order) to the airframe's PWM limits.

    A motor command below the minimum stops the motor (0), as an ESC does with PX4's
    disarmed output (900 us); the controllers never command below the minimum.
    """
    out = np.empty(8)
    for i in range(8):
        if i < 4 and pwm[i] < params[P_PWM_MIN + i]:
            out[i] = 0.0
        else:
            out[i] = min(max(pwm[i], params[P_PWM_MIN + i]), params[P_PWM_MAX + i])
    return out


@njit(cache=True)
def servo_angle_command(pwm_servo: float, params: np.ndarray) -> float:
    """Steady-state servo angle (2) for a PWM command, rad."""
    return params[P_KS] * (pwm_servo - params[P_SERVO_CENTRE])


@njit(cache=True)
def actuator_derivative(state: np.ndarray, pwm: np.ndarray, params: np.ndarray,
                        out: np.ndarray) -> None:
    """Write the motor (1) and servo (2) lag derivatives into ``out`` (plant state layout).

    ``pwm`` must already be saturated.
    """
    for i in range(4):
        out[MOTOR0 + i] = (pwm[i] - state[MOTOR0 + i]) / params[P_TAU_MOTOR]
    for j in range(4):
        target = servo_angle_command(pwm[4 + j], params)
        out[SERVO0 + j] = (target - state[SERVO0 + j]) / params[P_TAU_SERVO]


@njit(cache=True)
def rotor_thrust(motor_pwm: float, params: np.ndarray) -> float:
    """T = K_T (K PWM)^2 (1), (3), N; a stopped motor (PWM <= 0) gives none."""
    m = max(motor_pwm, 0.0)
    return params[P_KT] * m * m


@njit(cache=True)
def rotor_torque(thrust: float, params: np.ndarray) -> float:
    """Q = K_Q omega^2 = (K_Q / K_T) T (4), N m."""
    return params[P_KQ_KT] * thrust
