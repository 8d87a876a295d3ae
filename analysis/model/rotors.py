"""Forces and moments of the four rotors, in the vector form that reproduces (5)-(10).

    F = sum_i T_i n_i
    M = sum_i ( r_i x (T_i n_i) + s_i Q_i n_i )
    n_i = (-sin(theta_i) cos(phi_i), sin(phi_i) cos(theta_i), -cos(phi_i) cos(theta_i))

with r_1 = (d,0,0), r_2 = (0,-d,0), r_3 = (-d,0,0), r_4 = (0,d,0), spins s = (+1,-1,-1,+1),
and only rotors 2 and 4 tilting (SCIENCE.md). This form holds at any tilt; (5)-(10) are its
hover-configuration expansion, and (6) there lacks rotor 4's term T4 sin(phi4) cos(theta4).
Gravity is not included: the rigid body adds m S^T g.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from analysis.model.state import P_ARM

#: r_i / d for rotors 1-4 (front, left, back, right), body FRD.
ROTOR_POSITIONS_PER_ARM = np.array(
    [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
)
SPIN_DIRECTIONS = np.array([1.0, -1.0, -1.0, 1.0])


@njit(cache=True)
def rotor_axis(tilt_phi: float, tilt_theta: float) -> tuple:
    """Unit thrust direction n_i (x, y, z) of a rotor tilted by (phi_i, theta_i), body FRD."""
    return (-np.sin(tilt_theta) * np.cos(tilt_phi),
            np.sin(tilt_phi) * np.cos(tilt_theta),
            -np.cos(tilt_phi) * np.cos(tilt_theta))


@njit(cache=True)
def add_rotor_wrench(i: int, thrust: float, torque: float, tilt_phi: float, tilt_theta: float,
                     arm: float, wrench: np.ndarray) -> None:
    """Add rotor i's force and moment to ``wrench`` = [Fx Fy Fz Mx My Mz] (body FRD)."""
    nx, ny, nz = rotor_axis(tilt_phi, tilt_theta)
    rx = ROTOR_POSITIONS_PER_ARM[i, 0] * arm
    ry = ROTOR_POSITIONS_PER_ARM[i, 1] * arm
    fx, fy, fz = thrust * nx, thrust * ny, thrust * nz
    spin_torque = SPIN_DIRECTIONS[i] * torque
    wrench[0] += fx
    wrench[1] += fy
    wrench[2] += fz
    # r_i x F_i with r_i in the body x-y plane (r_z = 0), plus the drag torque along n_i
    wrench[3] += ry * fz + spin_torque * nx
    wrench[4] += -rx * fz + spin_torque * ny
    wrench[5] += rx * fy - ry * fx + spin_torque * nz


@njit(cache=True)
def forces_and_moments(thrust: np.ndarray, torque: np.ndarray, tilt_phi: np.ndarray,
                       tilt_theta: np.ndarray, params: np.ndarray) -> tuple:
    """Total rotor force F (N) and moment M (N m) about the centre of gravity, body FRD.

    ``thrust`` and ``torque`` hold T_i and Q_i of the four rotors; ``tilt_phi`` and
    ``tilt_theta`` the four rotors' tilts (zero for rotors 1 and 3).
    """
    wrench = np.zeros(6)
    for i in range(4):
        add_rotor_wrench(i, thrust[i], torque[i], tilt_phi[i], tilt_theta[i], params[P_ARM],
                         wrench)
    return wrench[0:3], wrench[3:6]
