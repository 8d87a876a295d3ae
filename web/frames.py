"""The one fixed conversion between the flight's frames and viser's.

The flight data are NED (x north, y east, z down) and body FRD (x forward, y right, z down);
both are right-handed with z down. viser is right-handed with z up. Turning both frames 180
degrees about their x axis keeps them right-handed and puts z up:

* viser world = (north, -east, -down): x north, y west, z up;
* viser body = (forward, -right, -down): x forward, y left, z up (ROS's body convention).

This is the same choice as the recorder's Foxglove frames (``groundstation.recording.writer``), so
the
two 3D views agree. The turn is C = diag(1, -1, -1) (its own inverse): a vector v becomes C v,
a rotation R becomes C R C, and a quaternion (w, x, y, z) becomes (w, x, -y, -z).
"""

from __future__ import annotations

import numpy as np

from analysis.model.frames import euler_to_quaternion

#: The turn of 180 degrees about x that maps NED to viser's world and FRD to viser's body.
C = np.diag([1.0, -1.0, -1.0])


def ned_to_viser(v: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """A position or vector in NED (or FRD: the same map) as viser coordinates, (..., 3)."""
    out = np.array(v, dtype=float)
    out[..., 1:] *= -1.0
    return out


#: Body FRD to viser's body frame: the same turn as NED to viser's world.
frd_to_viser = ned_to_viser
#: The inverse maps (C is its own inverse).
viser_to_ned = ned_to_viser


def quaternion_to_viser(q_wxyz: np.ndarray | tuple[float, float, float, float]) -> np.ndarray:
    """A rotation between NED/FRD frames (w, x, y, z) as the rotation between viser's frames.

    C R C for R of q is the quaternion (w, x, -y, -z): the turn about x flips the y and z
    parts of the rotation axis and leaves the angle alone.
    """
    q = np.array(q_wxyz, dtype=float)
    q[..., 2:] *= -1.0
    return q


def attitude_wxyz(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body-to-world orientation in viser's frames from ZYX Euler angles (rad) of FRD to NED."""
    return quaternion_to_viser(euler_to_quaternion(roll, pitch, yaw))


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (w, x, y, z) quaternions (apply b, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def rotate(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The vector v rotated by the unit quaternion q (what viser does to a child node)."""
    return quaternion_to_matrix(q_wxyz) @ np.asarray(v, dtype=float)


def quaternion_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q_wxyz, dtype=float) / np.linalg.norm(q_wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
