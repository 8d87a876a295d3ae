"""Frames and rotations: the one home of every conversion, for the live and the offline side.

Conventions, throughout the project:

* world NED (x north, y east, z down), body FRD (x forward, y right, z down);
* ZYX Euler angles [phi, theta, psi] (roll, pitch, yaw), S = Rz(psi) Ry(theta) Rx(phi) maps
  body to NED (15), Phi' = T Omega (16);
* quaternions [w, x, y, z] (Hamilton, scalar first), body to NED;
* the 3D views' frames (Foxglove via the recorder, viser via ``web.frames``) are NED and FRD
  turned 180 degrees about x: world x north, y west, z up; body FLU (x forward, y left, z up).
  The turn is C = diag(1, -1, -1) (:data:`FLU_TURN`, its own inverse): a vector v becomes C v,
  a rotation R becomes C R C, a quaternion (w, x, y, z) becomes (w, x, -y, -z).

Scalars and arrays. Each conversion's formula is written once, on components, in plain
arithmetic that works on Python floats and numpy arrays alike; where it needs trigonometry,
the trig functions are its arguments. Two entry points call it:

* ``name(...)``: numpy (``np.cos`` ...), scalars or arrays of any broadcastable shape, the
  result stacked on the last axis as an ndarray (the offline side, the web view, the sims);
* ``name_scalar(...)``: the ``math`` module, floats in, a tuple of floats out. This is the live
  decoder's path (every ATTITUDE frame): a numpy call per frame costs several microseconds and
  allocates, a ``math`` call does neither. Non-finite input raises as ``math`` does
  (``math.cos(inf)``: ValueError "math domain error"), where the numpy form returns NaN with
  a RuntimeWarning.

The DCM and Euler-rate kernels and :func:`wrap_angle` are also callable from numba code.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit
from numba.extending import register_jitable

#: C: the turn of 180 degrees about x that maps NED to the FLU world and FRD to FLU.
FLU_TURN = np.diag([1.0, -1.0, -1.0])
FLU_TURN.flags.writeable = False  # shared by every importer: nobody may change it in place

#: A float, or an ndarray of them: the component formulas below take either.
Real = np.ndarray | float


# --- Euler angles -> DCM, Euler rates ----------------------------------------------------------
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


def body_to_ned_many(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """S of (15) for arrays of angles, shape (..., 3, 3): the same formula as
    :func:`body_to_ned` (its Python form, which numpy broadcasts)."""
    e = dcm_entries.py_func(np.asarray(phi, dtype=float), np.asarray(theta, dtype=float),
                            np.asarray(psi, dtype=float))
    shape = np.broadcast_shapes(*(np.shape(v) for v in e))
    return np.stack([np.broadcast_to(v, shape) for v in e], axis=-1).reshape(*shape, 3, 3)


@njit(cache=True)
def euler_rates(phi: float, theta: float, p: float, q: float, r: float) -> tuple:
    """Phi' = T Omega with T of (16)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, tt = np.cos(theta), np.tan(theta)
    return (p + (sf * q + cf * r) * tt, cf * q - sf * r, (sf * q + cf * r) / ct)


# --- Euler angles <-> quaternion ---------------------------------------------------------------
def _euler_to_quaternion(phi: Real, theta: Real, psi: Real, cos: Callable[[Real], Real],
                         sin: Callable[[Real], Real]) -> tuple[Real, Real, Real, Real]:
    """The formula: [w, x, y, z] of S = Rz(psi) Ry(theta) Rx(phi), from the half angles."""
    cf, sf = cos(phi / 2), sin(phi / 2)
    ct, st = cos(theta / 2), sin(theta / 2)
    cp, sp = cos(psi / 2), sin(psi / 2)
    return (cf * ct * cp + sf * st * sp, sf * ct * cp - cf * st * sp,
            cf * st * cp + sf * ct * sp, cf * ct * sp - sf * st * cp)


def euler_to_quaternion(phi: Real, theta: Real, psi: Real) -> np.ndarray:
    """Unit quaternions [w, x, y, z] (..., 4) of ZYX Euler angles (rad, broadcast), body to NED.

    Scalars give shape (4,). Non-finite angles give NaN (numpy's RuntimeWarning).
    """
    q = _euler_to_quaternion(phi, theta, psi, np.cos, np.sin)
    if np.ndim(q[0]) == 0:
        return np.array(q)  # np.stack costs several times as much on scalars
    return np.stack(q, axis=-1)  # every component has every angle in it: already broadcast


def euler_to_quaternion_scalar(phi: float, theta: float, psi: float
                               ) -> tuple[float, float, float, float]:
    """:func:`euler_to_quaternion` of floats with ``math``: a tuple, no numpy object made.

    A non-finite angle raises ValueError ("math domain error"), as ``math.cos`` does.
    """
    return _euler_to_quaternion(phi, theta, psi, math.cos, math.sin)


def _asin_unit(s: float) -> float:
    """asin of s clamped to [-1, 1] (rounding can take |s| a hair past 1); NaN stays NaN."""
    return math.asin(1.0 if s > 1.0 else -1.0 if s < -1.0 else s)


def _arcsin_unit(s: np.ndarray) -> np.ndarray:
    """:func:`_asin_unit` for arrays (np.clip keeps NaN, as the comparisons above do)."""
    return np.arcsin(np.clip(s, -1.0, 1.0))


def _quaternion_to_euler(w: Real, x: Real, y: Real, z: Real,
                         atan2: Callable[[Real, Real], Real],
                         asin_unit: Callable[[Real], Real]) -> tuple[Real, Real, Real]:
    """The formula: ZYX Euler angles [phi, theta, psi] of a unit quaternion [w, x, y, z].

    At theta = +-90 degrees (gimbal lock) only phi - psi (or phi + psi) is defined; atan2
    returns whatever split rounding gives. Rounding can take 2 (w y - z x) a hair past +-1:
    clamped, theta is then exactly +-pi/2 instead of NaN.
    """
    return (atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
            asin_unit(2.0 * (w * y - z * x)),
            atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def quaternion_to_euler(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles [phi, theta, psi] (..., 3) rad of unit quaternions [w, x, y, z] (..., 4),
    body to NED (PX4's ``vehicle_attitude.q``). Not normalised here."""
    q = np.asarray(q, dtype=np.float64)
    e = _quaternion_to_euler(q[..., 0], q[..., 1], q[..., 2], q[..., 3], np.arctan2,
                             _arcsin_unit)
    if np.ndim(e[0]) == 0:
        return np.array(e)  # one quaternion: as in euler_to_quaternion
    return np.stack(e, axis=-1)


def quaternion_to_euler_scalar(w: float, x: float, y: float, z: float
                               ) -> tuple[float, float, float]:
    """:func:`quaternion_to_euler` of one quaternion's floats with ``math``: (roll, pitch, yaw)."""
    return _quaternion_to_euler(w, x, y, z, math.atan2, _asin_unit)


# --- quaternion algebra ------------------------------------------------------------------------
def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (w, x, y, z) quaternions (apply b, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def quaternion_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """The 3x3 rotation matrix of a (w, x, y, z) quaternion (normalised first)."""
    w, x, y, z = np.asarray(q_wxyz, dtype=float) / np.linalg.norm(q_wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


# --- NED/FRD <-> the FLU frames of the 3D views ------------------------------------------------
def ned_to_flu_scalar(x: float, y: float, z: float) -> tuple[float, float, float]:
    """C v: a NED vector (north, east, down) as (north, west, up); equally FRD -> FLU.

    Plain arithmetic, so it is also the formula :func:`ned_to_flu` applies to arrays. C is its
    own inverse: the same call maps back.
    """
    return x, -y, -z


def ned_to_flu(v: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """C v of NED (or FRD) vectors (..., 3): a new float array."""
    v = np.asarray(v, dtype=float)
    return np.stack(ned_to_flu_scalar(v[..., 0], v[..., 1], v[..., 2]), axis=-1)


def quaternion_ned_to_flu_scalar(w: float, x: float, y: float, z: float
                                 ) -> tuple[float, float, float, float]:
    """A body FRD -> NED rotation (w, x, y, z) as the body FLU -> FLU world one, C R C.

    The turn about x flips the y and z parts of the rotation axis and leaves the angle alone.
    Plain arithmetic, so it is also the formula :func:`quaternion_ned_to_flu` applies to arrays.
    """
    return w, x, -y, -z


def quaternion_ned_to_flu(q_wxyz: np.ndarray | tuple[float, float, float, float]
                          ) -> np.ndarray:
    """C R C of (..., 4) quaternions (w, x, y, z): a new float array."""
    q = np.asarray(q_wxyz, dtype=float)
    return np.stack(quaternion_ned_to_flu_scalar(q[..., 0], q[..., 1], q[..., 2], q[..., 3]),
                    axis=-1)


# --- angles ------------------------------------------------------------------------------------
@register_jitable
def wrap_angle(angle: Real, half_turn: float = math.pi) -> Real:
    """Wrap angles into [-half_turn, half_turn): radians by default, ``half_turn=180.0`` for
    degrees. A float or an ndarray (not a list: convert first), and callable from numba
    kernels (``analysis.control.feedback``).

    Python's and numpy's ``%`` (and numba's) take the sign of the divisor, so negative angles
    wrap as positive ones do. An angle a rounding error below a multiple of the full turn can
    come out as +half_turn. A non-finite angle gives NaN.
    """
    return (angle + half_turn) % (2.0 * half_turn) - half_turn
