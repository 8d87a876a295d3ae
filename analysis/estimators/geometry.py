"""Attitude geometry shared by the estimators (numba kernels, scalar code).

Conventions: body frame FRD, inertial frame NED, Euler angles ZYX ``[phi, theta, psi]``,
``S = Rz(psi) Ry(theta) Rx(phi)`` maps body to NED (15); ``T(phi, theta)`` maps body rates to
Euler-angle rates (16). Accelerometer values are specific force in body FRD (PX4: level and at
rest it reads ``(0, 0, -g)``).

The rotation S itself and angle wrapping are :mod:`analysis.model.frames`' (``dcm_entries``,
``body_to_ned``, ``wrap_angle``); here are the estimators' measurement models built on (15),
written out with their Jacobians so that the update kernels allocate nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def body_vector_and_jacobian(
    phi: float, theta: float, psi: float, n0: float, n1: float, n2: float,
    h: np.ndarray, H: np.ndarray,
) -> None:
    """Predicted body-frame reading ``h = S^T n`` of a fixed NED vector n (19), and its
    3x3 Jacobian ``H = d h / d [phi, theta, psi]`` (written into ``h`` (3,) and ``H`` (3, >=3)).

    With ``n = (0, 0, -g)`` this is the accelerometer model (specific force at rest); with
    ``n = n_I`` (unit earth field) it is the magnetometer model.
    """
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    # Columns of S (15): h_j = sum_i S[i, j] n_i.
    h[0] = cp * ct * n0 + sp * ct * n1 - st * n2
    h[1] = (cp * st * sf - sp * cf) * n0 + (sp * st * sf + cp * cf) * n1 + ct * sf * n2
    h[2] = (cp * st * cf + sp * sf) * n0 + (sp * st * cf - cp * sf) * n1 + ct * cf * n2
    # d/dphi
    H[0, 0] = 0.0
    H[1, 0] = (cp * st * cf + sp * sf) * n0 + (sp * st * cf - cp * sf) * n1 + ct * cf * n2
    H[2, 0] = (-cp * st * sf + sp * cf) * n0 + (-sp * st * sf - cp * cf) * n1 - ct * sf * n2
    # d/dtheta
    H[0, 1] = -cp * st * n0 - sp * st * n1 - ct * n2
    H[1, 1] = cp * ct * sf * n0 + sp * ct * sf * n1 - st * sf * n2
    H[2, 1] = cp * ct * cf * n0 + sp * ct * cf * n1 - st * cf * n2
    # d/dpsi
    H[0, 2] = -sp * ct * n0 + cp * ct * n1
    H[1, 2] = (-sp * st * sf - cp * cf) * n0 + (cp * st * sf - sp * cf) * n1
    H[2, 2] = (-sp * st * cf + cp * sf) * n0 + (cp * st * cf + sp * sf) * n1


@njit(cache=True)
def accel_roll_pitch(fx: float, fy: float, fz: float) -> tuple[float, float]:
    """Roll and pitch from a specific-force reading (vehicle not accelerating).

    roll = atan2(-f_y, -f_z), pitch = atan2(f_x, sqrt(f_y^2 + f_z^2)).
    """
    return math.atan2(-fy, -fz), math.atan2(fx, math.sqrt(fy * fy + fz * fz))


@njit(cache=True)
def level_field(
    phi: float, theta: float, mx: float, my: float, mz: float
) -> tuple[float, float, float]:
    """Rotate a body-frame vector into the heading (yaw-only) frame: Ry(theta) Rx(phi) m."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    myz = sf * my + cf * mz
    return ct * mx + st * myz, cf * my - sf * mz, -st * mx + ct * myz


@njit(cache=True)
def tilt_compensated_heading(
    phi: float, theta: float, mx: float, my: float, mz: float, declination: float
) -> float:
    """Heading psi from a body-frame magnetometer reading and a known roll/pitch.

    psi = atan2(-m_y_level, m_x_level) + declination (declination positive east: true
    heading = magnetic heading + declination, as WMM and PX4 use it).
    """
    lx, ly, _ = level_field(phi, theta, mx, my, mz)
    return math.atan2(-ly, lx) + declination
