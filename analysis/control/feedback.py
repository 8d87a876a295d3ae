"""The control law of 3.1 on the nonlinear plant: three LQR loops with attitude priority.

    u = u_trim - K_att (x_att - r_att) - K_alt (x_alt - r_alt) - K_pos (x_pos - r_pos)

"The attitude controller has a higher priority on actuation" (3.1.2): the attitude command is
applied first (clipped to the PWM limits); the altitude and then the position increments are
each scaled down uniformly, keeping their direction, into the headroom the loops before them
leave. So a saturating position loop can never take authority from attitude.

Two choices the seed leaves open: the yaw error is wrapped to [-pi, pi); and the horizontal
position error is rotated from NED into the heading frame before K_pos sees it, because the
servos push along body axes (at psi = 0, the seed's linearisation point, this is the identity).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from analysis.control.lqr import ALTITUDE_STATES, ATTITUDE_STATES, POSITION_STATES, ControllerGains
from analysis.model.airframe import ALIV3, Airframe
from analysis.model.frames import wrap_angle
from analysis.model.state import PSI, X_POS, Y_POS

_ATT = np.array(ATTITUDE_STATES)
_ALT = np.array(ALTITUDE_STATES)
_POS = np.array(POSITION_STATES)


@njit(cache=True)
def headroom_fraction(u: np.ndarray, delta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Largest a in [0, 1] with lo <= u + a delta <= hi on every channel (u within limits)."""
    a = 1.0
    for i in range(u.shape[0]):
        if delta[i] > 0.0:
            a = min(a, (hi[i] - u[i]) / delta[i])
        elif delta[i] < 0.0:
            a = min(a, (lo[i] - u[i]) / delta[i])
    return max(a, 0.0)


@njit(cache=True)
def lqr_control(x: np.ndarray, ref: np.ndarray, k_att: np.ndarray, k_alt: np.ndarray,
                k_pos: np.ndarray, trim: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                enable_position: bool) -> np.ndarray:
    """PWM command (seed input order) for state estimate ``x`` and reference ``ref`` (12 each)."""
    err = x - ref
    err[PSI] = wrap_angle(err[PSI])
    # NED position error into the heading frame (identity at psi = 0)
    c, s = np.cos(x[PSI]), np.sin(x[PSI])
    ex, ey = err[X_POS], err[Y_POS]
    err[X_POS] = c * ex + s * ey
    err[Y_POS] = -s * ex + c * ey

    u = trim - k_att @ err[_ATT]
    for i in range(8):
        u[i] = min(max(u[i], lo[i]), hi[i])
    d_alt = -(k_alt @ err[_ALT])
    u += headroom_fraction(u, d_alt, lo, hi) * d_alt
    if enable_position:
        d_pos = -(k_pos @ err[_POS])
        u += headroom_fraction(u, d_pos, lo, hi) * d_pos
    for i in range(8):  # guard against round-off at the limits
        u[i] = min(max(u[i], lo[i]), hi[i])
    return u


@dataclass
class Controller:
    """The LQR controller as a block: gains are its parameters, it has no state."""

    gains: ControllerGains
    airframe: Airframe = ALIV3
    enable_position: bool = True

    def __post_init__(self) -> None:
        self.set_gains(self.gains)

    def set_gains(self, gains: ControllerGains) -> None:
        """Swap in new gains (takes effect at the next update)."""
        self.gains = gains
        self._k = (np.ascontiguousarray(gains.attitude.K), np.ascontiguousarray(gains.altitude.K),
                   np.ascontiguousarray(gains.position.K))
        self._trim = np.asarray(gains.trim_pwm_us, dtype=float)
        self._lo = self.airframe.pwm_min_us
        self._hi = self.airframe.pwm_max_us

    def update(self, state_estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """PWM command for a 12-state estimate (seed order) and a 12-state reference."""
        return lqr_control(np.asarray(state_estimate, dtype=float),
                           np.asarray(reference, dtype=float), *self._k, self._trim, self._lo,
                           self._hi, self.enable_position)
