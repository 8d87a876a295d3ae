"""Straight-line moves between two points, as the controller's reference schedule.

PX4's multicopter auto modes (mission, RTL, the reposition of Hold) fly from setpoint to
setpoint with a jerk-limited trajectory held within ``MPC_XY_CRUISE``, ``MPC_Z_V_AUTO_UP`` /
``MPC_Z_V_AUTO_DN`` and ``MPC_ACC_HOR`` (``FlightTaskAuto``). Here a move is a straight line
with a trapezoidal speed profile (acceleration-limited), given to
:meth:`~analysis.control.flight_controller.FlightController.start_manoeuvre` as 12-state offsets
from the point the controller holds when it starts: position, the matching velocity as a
feed-forward (body u, v and w, for the LQR's velocity states) and the heading, turned at a
limited rate. At the end the reference stays at the target for as long as the manoeuvre runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.model.state import PSI, U_VEL, V_VEL, W_VEL, X_POS, Z_POS


@dataclass(frozen=True)
class MoveLimits:
    """Speed and acceleration limits of a move (PX4's defaults scaled to the ALIV3: its
    position loop pushes with the tilting rotors, with the core level)."""

    cruise_m_s: float = 3.0  # horizontal (PX4 MPC_XY_CRUISE: 5; 3 tracks within 1 m here)
    up_m_s: float = 1.0  # climb (MPC_Z_V_AUTO_UP)
    down_m_s: float = 1.0  # descent (MPC_Z_V_AUTO_DN)
    accel_m_s2: float = 1.0  # horizontal and vertical (MPC_ACC_HOR, MPC_ACC_UP_MAX)
    yaw_rate_rad_s: float = math.radians(30.0)  # MPC_YAWRAUTO_MAX


class Move:
    """A straight move from ``start`` to ``end`` (NED metres) and a heading change."""

    def __init__(self, start: np.ndarray, end: np.ndarray, yaw_start: float, yaw_end: float,
                 limits: MoveLimits) -> None:
        self.start = np.asarray(start, dtype=float).copy()
        self.end = np.asarray(end, dtype=float).copy()
        delta = self.end - self.start
        self.length = float(np.linalg.norm(delta))
        self.direction = delta / self.length if self.length > 1e-9 else np.zeros(3)
        d = self.direction
        horizontal = math.hypot(d[0], d[1])
        vertical_limit = limits.down_m_s if d[2] > 0 else limits.up_m_s
        # the fastest speed along the line that keeps both components within their limits
        caps = [limits.cruise_m_s / horizontal if horizontal > 1e-9 else math.inf,
                vertical_limit / abs(d[2]) if abs(d[2]) > 1e-9 else math.inf]
        self.speed = min(caps) if self.length > 1e-9 else 0.0
        self.accel = limits.accel_m_s2
        self.yaw_start = float(yaw_start)
        turn = (float(yaw_end) - self.yaw_start + math.pi) % (2 * math.pi) - math.pi
        self.turn = turn
        self.turn_s = abs(turn) / limits.yaw_rate_rad_s
        # trapezoid (or triangle, for a short move)
        if self.length <= 1e-9:
            self.ramp_s = self.cruise_s = 0.0
        elif self.speed ** 2 / self.accel >= self.length:  # never reaches the cruise speed
            self.speed = math.sqrt(self.length * self.accel)
            self.ramp_s = self.speed / self.accel
            self.cruise_s = 0.0
        else:
            self.ramp_s = self.speed / self.accel
            self.cruise_s = (self.length - self.speed * self.ramp_s) / self.speed
        self.duration_s = max(2 * self.ramp_s + self.cruise_s, self.turn_s)

    def along(self, t: float) -> tuple[float, float]:
        """Distance covered and speed along the line at ``t`` seconds."""
        a, v, ramp, cruise = self.accel, self.speed, self.ramp_s, self.cruise_s
        if self.length <= 1e-9 or t <= 0.0:
            return 0.0, 0.0
        if t < ramp:
            return 0.5 * a * t * t, a * t
        if t < ramp + cruise:
            return 0.5 * v * ramp + v * (t - ramp), v
        left = 2 * ramp + cruise - t
        if left <= 0.0:
            return self.length, 0.0
        return self.length - 0.5 * a * left * left, a * left

    def yaw(self, t: float) -> float:
        if self.turn_s <= 0.0 or t >= self.turn_s:
            return self.yaw_start + self.turn
        return self.yaw_start + self.turn * max(t, 0.0) / self.turn_s

    def reference(self, t: float) -> np.ndarray:
        """12-state reference at ``t``: position, body velocity feed-forward and heading."""
        s, speed = self.along(t)
        ref = np.zeros(12)
        ref[X_POS:Z_POS + 1] = self.start + self.direction * s
        vn, ve, vd = self.direction * speed
        psi = self.yaw(t)
        c, si = math.cos(psi), math.sin(psi)
        ref[U_VEL] = c * vn + si * ve
        ref[V_VEL] = -si * vn + c * ve
        ref[W_VEL] = vd
        ref[PSI] = psi
        return ref

    def offsets(self, origin: np.ndarray):
        """``reference(t) - origin`` (the controller's manoeuvre adds its hold point back)."""
        base = np.zeros(12)
        base[X_POS:Z_POS + 1] = origin[X_POS:Z_POS + 1]
        base[PSI] = origin[PSI]

        def offsets(t: float) -> np.ndarray:
            return self.reference(t) - base

        return offsets
