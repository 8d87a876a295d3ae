"""Rotations of the seed's Euler angles (15)-(16), as numba kernels."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def dcm_entries(phi: float, theta: float, psi: float) -> tuple:
    """The nine entries (row-major) of S = Sz(psi) Sy(theta) Sx(phi) (15), body to NED.

    Scalars rather than an array so that the hot plant loop allocates nothing.
    """
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return (
        cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf,
        sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf,
        -st, ct * sf, ct * cf,
    )


@njit(cache=True)
def body_to_ned(phi: float, theta: float, psi: float) -> np.ndarray:
    """S of (15) as a 3x3 array: maps a body-frame vector into NED."""
    e = dcm_entries(phi, theta, psi)
    s = np.empty((3, 3))
    for i in range(9):
        s[i // 3, i % 3] = e[i]
    return s


@njit(cache=True)
def euler_rates(phi: float, theta: float, p: float, q: float, r: float) -> tuple:
    """Phi' = T Omega with T of (16)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, tt = np.cos(theta), np.tan(theta)
    return (p + (sf * q + cf * r) * tt, cf * q - sf * r, (sf * q + cf * r) / ct)


def euler_to_quaternion(phi: float, theta: float, psi: float) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of the ZYX Euler angles (body to NED)."""
    cf, sf = np.cos(phi / 2), np.sin(phi / 2)
    ct, st = np.cos(theta / 2), np.sin(theta / 2)
    cp, sp = np.cos(psi / 2), np.sin(psi / 2)
    return np.array(
        [
            cf * ct * cp + sf * st * sp,
            sf * ct * cp - cf * st * sp,
            cf * st * cp + sf * ct * sp,
            cf * ct * sp - sf * st * cp,
        ]
    )


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap radians into [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi
