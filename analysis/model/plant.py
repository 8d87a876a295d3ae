"""The tilt-quadrotor plant: actuators (1)-(4), rotor forces (5)-(10), rigid body (11)-(16),
and a linear drag that the seed does not have (``Airframe.linear_drag_xy_per_s``: without it
a constant side force accelerates the vehicle for ever).

The plant is a block with an explicit state (:mod:`analysis.model.state`: 12 rigid-body states in
the seed's order, then 4 lagged motor PWMs and 4 servo angles) and one input, the eight PWM
commands in the seed's input order. :func:`plant_step` advances it with classical RK4 and
the input held constant over the step (zero-order hold, as an autopilot's outputs are).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from analysis.model.actuators import actuator_derivative, rotor_thrust, rotor_torque, saturate_pwm
from analysis.model.airframe import ALIV3, Airframe
from analysis.model.rigid_body import rigid_body_derivative
from analysis.model.rotors import add_rotor_wrench
from analysis.model.state import (
    MOTOR0,
    N_STATE,
    P_ARM,
    P_DRAG,
    P_GRAVITY,
    P_KT,
    P_MASS,
    SERVO0,
    U_VEL,
    Z_POS,
)


@njit(cache=True)
def rotor_wrench(state: np.ndarray, params: np.ndarray, wrench: np.ndarray) -> None:
    """Write the rotor force and moment [F M] (body FRD) of the actuator states."""
    wrench[:] = 0.0
    arm = params[P_ARM]
    for i in range(4):
        thrust = rotor_thrust(state[MOTOR0 + i], params)
        # servo order (21): s_phi2, s_phi4, s_theta2, s_theta4; rotors 2 and 4 tilt
        tilt_phi = tilt_theta = 0.0
        if i == 1:
            tilt_phi, tilt_theta = state[SERVO0 + 0], state[SERVO0 + 2]
        elif i == 3:
            tilt_phi, tilt_theta = state[SERVO0 + 1], state[SERVO0 + 3]
        add_rotor_wrench(i, thrust, rotor_torque(thrust, params), tilt_phi, tilt_theta, arm,
                         wrench)


@njit(cache=True)
def plant_wrench(state: np.ndarray, params: np.ndarray, wrench: np.ndarray) -> None:
    """Write the non-gravitational force and moment [F M] (body FRD): the rotors' (5)-(10)
    and the linear drag -c V, per body axis, on the velocity relative to the air (still air:
    the body velocity). The drag acts at the centre of gravity (no moment); F is what (13)
    moves the body with and what the accelerometer (17) reads.

    c is the airframe's at hover, scaled by the rotors' mean speed over hover's: the rotors'
    momentum drag goes with the air they move, whose mass flow goes as sqrt(T), as the
    rotor speed omega = K m_i of (1) does. So it is c near hover and none with the motors
    stopped (a free fall)."""
    rotor_wrench(state, params, wrench)
    hover_pwm = math.sqrt(params[P_MASS] * params[P_GRAVITY] / (4.0 * params[P_KT]))
    spin = 0.0
    for i in range(4):
        spin += state[MOTOR0 + i]
    spin /= 4.0 * hover_pwm
    for a in range(3):
        wrench[a] -= spin * params[P_DRAG + a] * state[U_VEL + a]


@njit(cache=True)
def plant_derivative(state: np.ndarray, pwm: np.ndarray, params: np.ndarray,
                     out: np.ndarray, wrench: np.ndarray) -> None:
    """Write d(state)/dt into ``out`` for saturated ``pwm``; ``wrench`` receives [F M]."""
    plant_wrench(state, params, wrench)
    rigid_body_derivative(state, wrench, params, out)
    actuator_derivative(state, pwm, params, out)


@njit(cache=True)
def plant_step(state: np.ndarray, pwm_command: np.ndarray, params: np.ndarray, dt: float,
               substeps: int) -> None:
    """Advance ``state`` in place by ``substeps`` RK4 steps of ``dt`` seconds each."""
    pwm = saturate_pwm(pwm_command, params)
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    tmp = np.empty(N_STATE)
    wrench = np.empty(6)
    for _ in range(substeps):
        plant_derivative(state, pwm, params, k1, wrench)
        for i in range(N_STATE):
            tmp[i] = state[i] + 0.5 * dt * k1[i]
        plant_derivative(tmp, pwm, params, k2, wrench)
        for i in range(N_STATE):
            tmp[i] = state[i] + 0.5 * dt * k2[i]
        plant_derivative(tmp, pwm, params, k3, wrench)
        for i in range(N_STATE):
            tmp[i] = state[i] + dt * k3[i]
        plant_derivative(tmp, pwm, params, k4, wrench)
        for i in range(N_STATE):
            state[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


def hover_state(airframe: Airframe = ALIV3, altitude_m: float = 0.0) -> np.ndarray:
    """Plant state at rest in hover: level, actuators at trim, ``altitude_m`` above origin."""
    state = np.zeros(N_STATE)
    state[Z_POS] = -altitude_m
    state[MOTOR0:MOTOR0 + 4] = airframe.hover_pwm_us
    return state


@dataclass
class Plant:
    """The plant as a block: explicit state, PWM input, fixed-step RK4 at ``rate_hz``."""

    airframe: Airframe = ALIV3
    rate_hz: float = 500.0
    state: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.params = self.airframe.as_array()
        if self.state is None:
            self.state = hover_state(self.airframe)

    def step(self, pwm_command: np.ndarray, duration_s: float) -> None:
        """Hold ``pwm_command`` for ``duration_s`` (a whole number of plant steps)."""
        substeps = max(1, round(duration_s * self.rate_hz))
        plant_step(self.state, np.asarray(pwm_command, dtype=float), self.params,
                   duration_s / substeps, substeps)

    def derivative(self, pwm_command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(d state/dt, non-gravitational force: the rotors' and the drag) at the current
        state for a PWM command."""
        out = np.empty(N_STATE)
        wrench = np.empty(6)
        pwm = saturate_pwm(np.asarray(pwm_command, dtype=float), self.params)
        plant_derivative(self.state, pwm, self.params, out, wrench)
        return out, wrench[:3]
