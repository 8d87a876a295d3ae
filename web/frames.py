"""The one fixed conversion between the flight's frames and viser's.

The flight data are NED (x north, y east, z down) and body FRD (x forward, y right, z down);
both are right-handed with z down. viser is right-handed with z up. Turning both frames 180
degrees about their x axis keeps them right-handed and puts z up:

* viser world = (north, -east, -down): x north, y west, z up;
* viser body = (forward, -right, -down): x forward, y left, z up (ROS's body convention).

This is the same choice as the recorder's Foxglove frames (``flightdata.recording.writer``), so
the two 3D views agree, and the same functions: the turn C = diag(1, -1, -1) (its own inverse,
v -> C v, R -> C R C, (w, x, y, z) -> (w, x, -y, -z)) and every other rotation formula live in
:mod:`analysis.model.frames`; this module only names them for viser.
"""

from __future__ import annotations

import numpy as np

from analysis.model.frames import (
    FLU_TURN,
    euler_to_quaternion,
    ned_to_flu,
    quaternion_ned_to_flu,
    quaternion_to_matrix,
)

#: The turn of 180 degrees about x that maps NED to viser's world and FRD to viser's body.
C = FLU_TURN


def ned_to_viser(v: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """A position or vector in NED (or FRD: the same map) as viser coordinates, (..., 3)."""
    return ned_to_flu(v)


#: Body FRD to viser's body frame: the same turn as NED to viser's world.
frd_to_viser = ned_to_viser
#: The inverse maps (C is its own inverse).
viser_to_ned = ned_to_viser


def quaternion_to_viser(q_wxyz: np.ndarray | tuple[float, float, float, float]) -> np.ndarray:
    """A rotation between NED/FRD frames (w, x, y, z) as the rotation between viser's frames
    (C R C: :func:`analysis.model.frames.quaternion_ned_to_flu`), (..., 4)."""
    return quaternion_ned_to_flu(q_wxyz)


def attitude_wxyz(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body-to-world orientation in viser's frames from ZYX Euler angles (rad) of FRD to NED."""
    return quaternion_to_viser(euler_to_quaternion(roll, pitch, yaw))


def rotate(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The vector v rotated by the unit quaternion q (what viser does to a child node)."""
    return quaternion_to_matrix(q_wxyz) @ np.asarray(v, dtype=float)
