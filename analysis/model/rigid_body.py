"""Rigid-body equations of motion (11)-(16), with (13) corrected.

    P' = S V                              (11)
    Phi' = T Omega                        (12)
    m V' = F + m S^T g - Omega x (m V)    (13)  (the seed's "Omega-dot x m V" is a slip)
    I Omega' = M - Omega x (I Omega)      (14)

Written with scalars: it is the innermost call of every simulation, four times per RK4 step.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from analysis.model.frames import dcm_entries, euler_rates
from analysis.model.state import (
    P_GRAVITY,
    P_INERTIA,
    P_INERTIA_INV,
    P_MASS,
    PHI,
    PSI,
    THETA,
    U_VEL,
    X_POS,
)


@njit(cache=True)
def rigid_body_derivative(state: np.ndarray, wrench: np.ndarray, params: np.ndarray,
                          out: np.ndarray) -> None:
    """Write d/dt of the 12 rigid-body states (seed order) into ``out[:12]``.

    ``wrench`` = [F M], the non-gravitational body-frame force and moment.
    """
    p, q, r = state[0], state[1], state[2]
    u, v, w = state[U_VEL], state[U_VEL + 1], state[U_VEL + 2]
    s00, s01, s02, s10, s11, s12, s20, s21, s22 = dcm_entries(
        state[PHI], state[THETA], state[PSI])
    mass = params[P_MASS]
    g = params[P_GRAVITY]
    inertia = params[P_INERTIA:P_INERTIA + 9]
    inv = params[P_INERTIA_INV:P_INERTIA_INV + 9]

    # (14): I Omega' = M - Omega x (I Omega)
    hx = inertia[0] * p + inertia[1] * q + inertia[2] * r
    hy = inertia[3] * p + inertia[4] * q + inertia[5] * r
    hz = inertia[6] * p + inertia[7] * q + inertia[8] * r
    tx = wrench[3] - (q * hz - r * hy)
    ty = wrench[4] - (r * hx - p * hz)
    tz = wrench[5] - (p * hy - q * hx)
    out[0] = inv[0] * tx + inv[1] * ty + inv[2] * tz
    out[1] = inv[3] * tx + inv[4] * ty + inv[5] * tz
    out[2] = inv[6] * tx + inv[7] * ty + inv[8] * tz
    # (13): V' = F/m + S^T g_I - Omega x V, with S^T (0, 0, g) = g (s20, s21, s22)
    out[U_VEL] = wrench[0] / mass + g * s20 - (q * w - r * v)
    out[U_VEL + 1] = wrench[1] / mass + g * s21 - (r * u - p * w)
    out[U_VEL + 2] = wrench[2] / mass + g * s22 - (p * v - q * u)
    # (12)
    out[PHI], out[THETA], out[PSI] = euler_rates(state[PHI], state[THETA], p, q, r)
    # (11)
    out[X_POS] = s00 * u + s01 * v + s02 * w
    out[X_POS + 1] = s10 * u + s11 * v + s12 * w
    out[X_POS + 2] = s20 * u + s21 * v + s22 * w
