"""Attitude estimates compared with a reference attitude (e.g. PX4's own, from a log).

* Quaternions [w, x, y, z] (body FRD -> NED, PX4's ``vehicle_attitude.q``) to ZYX Euler
  angles [phi, theta, psi] (15), and angle wrapping: :mod:`analysis.model.frames`
  (:func:`~analysis.model.frames.quaternion_to_euler`, :func:`~analysis.model.frames.wrap_angle`).
* :func:`interp_quaternions`: the reference on other times, by normalised linear
  interpolation of the quaternions (their signs made continuous first; hemisphere flips
  would otherwise interpolate through zero).
* :func:`attitude_rmse`: per-axis RMSE and mean error (deg) of an estimate against a
  reference interpolated onto the estimate's times, yaw wrapped to [-180, 180) deg, after an
  initial convergence window.

Convergence window (:data:`CONVERGE_S`, :data:`CONVERGE_FRACTION`): the first
``min(5 s, 20 % of the compared span)`` of the span where both exist is left out, the time
the full EKF's P takes to settle on the real logs (docs/lab-notes.md gives the figures).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.model.frames import quaternion_to_euler, wrap_angle

CONVERGE_S = 5.0
CONVERGE_FRACTION = 0.2


def interp_quaternions(t_q: np.ndarray, q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Quaternions (M, 4) at increasing times t_q, on times t (N,) (held at the ends)."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    if q.shape[0] > 1:  # continuous signs: flip where the dot product with the previous < 0
        flips = np.concatenate([[False], np.sum(q[1:] * q[:-1], axis=1) < 0.0])
        q = q * np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)[:, None]
    out = np.column_stack([np.interp(t, t_q, q[:, j]) for j in range(4)])
    return out / np.linalg.norm(out, axis=1, keepdims=True)


@dataclass(frozen=True)
class AttitudeErrors:
    """RMSE and mean error (deg) of [roll, pitch, yaw] (yaw wrapped), over ``n`` samples from
    ``t_from`` to ``t_to`` (s)."""

    rmse_deg: np.ndarray
    mean_deg: np.ndarray
    n: int
    t_from: float
    t_to: float

    @property
    def roll(self) -> float:
        return float(self.rmse_deg[0])

    @property
    def pitch(self) -> float:
        return float(self.rmse_deg[1])

    @property
    def yaw(self) -> float:
        return float(self.rmse_deg[2])


def attitude_rmse(
    t: np.ndarray, angles: np.ndarray, t_ref: np.ndarray, q_ref: np.ndarray,
    converge_s: float = CONVERGE_S, converge_fraction: float = CONVERGE_FRACTION,
) -> AttitudeErrors:
    """Errors of ``angles`` (N, 3) rad at times ``t`` against the reference quaternions
    ``q_ref`` at ``t_ref`` (interpolated onto ``t``), on the overlap of the two time spans
    minus the convergence window ``min(converge_s, converge_fraction * overlap)``."""
    t = np.asarray(t, dtype=np.float64)
    t_ref = np.asarray(t_ref, dtype=np.float64)
    t0, t1 = max(t[0], t_ref[0]), min(t[-1], t_ref[-1])
    start = t0 + min(converge_s, converge_fraction * max(0.0, t1 - t0))
    sel = (t >= start) & (t <= t1)
    if not sel.any():
        raise ValueError("no overlap between the estimate and the reference")
    ref = quaternion_to_euler(interp_quaternions(t_ref, q_ref, t[sel]))
    err = wrap_angle(np.degrees(np.asarray(angles, dtype=np.float64)[sel] - ref), 180.0)
    return AttitudeErrors(rmse_deg=np.sqrt(np.mean(err**2, axis=0)), mean_deg=err.mean(axis=0),
                          n=int(sel.sum()), t_from=float(start), t_to=float(t1))
