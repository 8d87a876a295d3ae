"""The linear hover model (21): the seed's (22)-(23), and our own numerical linearisation.

State order x = [p q r u v w phi theta psi x y z], input order u = [m1 m2 m3 m4 s_phi2 s_phi4
s_theta2 s_theta4] (PWM, us), as in (21).

How our A differs from (22): the seed's A has only the kinematic identities (Phi' = Omega,
P' = V). Linearising (13) at hover also gives the gravity coupling u' = -g theta and
v' = g phi (from m S^T g), which (22) leaves out, part of the "loss of information" the seed
admits in 3.1. It is what makes x drift while the core pitches (fig 7). Everything else of A
is zero at hover, as in (22). B agrees with (23) to a few percent except row 2 (q'), which
(23) appears to have computed with Ixx instead of Iyy (the ratio is Ixx/Iyy = 1.40 exactly).
The actuators are taken at steady state (their lags are fast next to the rigid body), so B is
the static gain from PWM to accelerations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.model.airframe import ACTUATOR_NAMES, ALIV3, Airframe
from analysis.model.plant import plant_derivative
from analysis.model.state import MOTOR0, N_RIGID, N_STATE, SERVO0, STATE_NAMES

#: (22): only the kinematic identities Phi' = Omega and P' = V.
SEED_A = np.block(
    [
        [np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))],
        [np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))],
        [np.eye(3), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))],
        [np.zeros((3, 3)), np.eye(3), np.zeros((3, 3)), np.zeros((3, 3))],
    ]
)

#: (23), rows in state order, columns in input order.
SEED_B = np.zeros((12, 8))
SEED_B[0] = [0, 0.067, 0, -0.067, 0, 0, 0.008, -0.008]
SEED_B[1] = [0.067, 0, -0.067, 0, -0.008, 0.008, 0, 0]
SEED_B[2] = [-0.005, 0.005, 0.005, -0.005, 0, 0, -0.06, 0.06]
SEED_B[3] = [0, 0, 0, 0, 0, 0, -0.005, -0.005]
SEED_B[4] = [0, 0, 0, 0, 0.005, 0.005, 0, 0]
SEED_B[5] = [-0.004, -0.004, -0.004, -0.004, 0, 0, 0, 0]


@dataclass(frozen=True)
class LinearModel:
    """x' = A (x - x_trim) + B (u - u_trim), in the seed's state and input order."""

    A: np.ndarray
    B: np.ndarray
    trim_pwm_us: np.ndarray
    state_names: tuple[str, ...] = STATE_NAMES
    input_names: tuple[str, ...] = ACTUATOR_NAMES

    @property
    def controllability_rank(self) -> int:
        return controllability_rank(self.A, self.B)


class SeedModelError(ValueError):
    """(22)-(23) asked for an airframe they do not describe."""


#: How far (relative to the largest entry of B) an airframe's hover B may be from ALIV3's and
#: still count as ALIV3: far above finite-difference noise (1e-9), far below any physical
#: change (a 1 % heavier vehicle moves the w' row by 1 %).
SEED_AIRFRAME_TOLERANCE = 1e-6


def seed_describes(airframe: Airframe) -> bool:
    """Whether (22)-(23) describe ``airframe``: its hover linearisation is ALIV3's.

    Compared through B (the one place the physical parameters enter (23)), so a change
    that (23) cannot see (time constants, PWM limits, output mapping) is still ALIV3.
    """
    if airframe == ALIV3:
        return True
    b, b_aliv3 = linearize_hover(airframe).B, linearize_hover(ALIV3).B
    return bool(np.max(np.abs(b - b_aliv3)) <= SEED_AIRFRAME_TOLERANCE * np.max(np.abs(b_aliv3)))


def seed_model(airframe: Airframe = ALIV3, strict: bool = False) -> LinearModel:
    """The seed's (22)-(23), with the airframe's hover trim.

    (23) is ALIV3's B: with ``strict`` another airframe is refused (:class:`SeedModelError`)
    rather than given ALIV3's matrices. Not strict, the caller takes (23) as an
    approximation on purpose (e.g. the same gains on a g = 11 airframe in the tests).
    """
    if strict and not seed_describes(airframe):
        raise SeedModelError("the seed's (22)-(23) describe ALIV3 only; for this airframe "
                             "design on its own linearisation (--from model)")
    return LinearModel(A=SEED_A.copy(), B=SEED_B.copy(), trim_pwm_us=airframe.trim_pwm_us)


def _rigid_body_rates(airframe_params: np.ndarray, airframe: Airframe, x: np.ndarray,
                      pwm: np.ndarray) -> np.ndarray:
    """x' of the 12 rigid-body states with the actuators at steady state for ``pwm``."""
    state = np.zeros(N_STATE)
    state[:N_RIGID] = x
    state[MOTOR0:MOTOR0 + 4] = pwm[:4]
    state[SERVO0:SERVO0 + 4] = airframe.servo_gain_rad_per_us * (pwm[4:] - airframe.servo_centre_us)
    out = np.empty(N_STATE)
    plant_derivative(state, pwm, airframe_params, out, np.empty(6))
    return out[:N_RIGID]


def linearize_hover(airframe: Airframe = ALIV3, state_step: float = 1e-6,
                    pwm_step_us: float = 1e-3) -> LinearModel:
    """Numerical (central-difference) Jacobians of the nonlinear model at hover."""
    params = airframe.as_array()
    x0 = np.zeros(N_RIGID)
    u0 = airframe.trim_pwm_us
    a = np.empty((N_RIGID, N_RIGID))
    b = np.empty((N_RIGID, 8))
    for j in range(N_RIGID):
        dx = np.zeros(N_RIGID)
        dx[j] = state_step
        a[:, j] = (_rigid_body_rates(params, airframe, x0 + dx, u0)
                   - _rigid_body_rates(params, airframe, x0 - dx, u0)) / (2 * state_step)
    for j in range(8):
        du = np.zeros(8)
        du[j] = pwm_step_us
        b[:, j] = (_rigid_body_rates(params, airframe, x0, u0 + du)
                   - _rigid_body_rates(params, airframe, x0, u0 - du)) / (2 * pwm_step_us)
    # Round off the finite-difference noise (~1e-10) so that exact zeros print as zeros.
    a[np.abs(a) < 1e-9] = 0.0
    b[np.abs(b) < 1e-9] = 0.0
    return LinearModel(A=a, B=b, trim_pwm_us=u0)


def controllability_rank(a: np.ndarray, b: np.ndarray) -> int:
    """Rank of [B, AB, ..., A^(n-1) B]."""
    n = a.shape[0]
    blocks = [b]
    for _ in range(n - 1):
        blocks.append(a @ blocks[-1])
    return int(np.linalg.matrix_rank(np.hstack(blocks)))
