"""The inertial EKF's external aiding: what the vehicle's own EKF logged it fused from sources
other than the IMU, magnetometer, barometer and GNSS receiver, fused again in the rerun.

PX4's EKF2 logs each aid source's observation as it fused it (``estimator_aid_src_<name>``:
the observation in its NED frame, its variance, the innovation, the test ratio). Where PX4's
heading or height rested on external vision, a dual-antenna GNSS or a range finder, a rerun
without them has no heading or height that can be compared with PX4's; with them it does. Three
groups, each on the IMU time base with a mask of its fresh samples:

* horizontal position (external vision, ``ev_pos``): ``h = (p_n, p_e)``, R the logged
  variance; its first sample resets the position to it (the vision's origin is the frame, as
  EKF2 resets its position when vision position fusion starts without GNSS);
* height (``ev_hgt`` or ``rng_hgt``, the one PX4 took as its height reference), NED down:
  ``h = p_z``; its first sample resets the height (the reference's frame is the filter's; the
  barometer's bias state then takes up the difference);
* heading (``ev_yaw`` or ``gnss_yaw``): ``h = psi`` (:func:`.ins_kernels.ins_yaw_h`); its first
  sample resets the yaw to it (EKF2's ``resetQuatStateYaw`` when such a source starts).

Each is gated as EKF2 gates it (``EKF2_EVP_GATE``, ``EKF2_RNG_GATE``, ``EKF2_HDG_GATE``), and a
group rejected for longer than the run's ``reset_after_s`` resets its states to the
measurement, as the other groups do (:class:`.ins_ekf.InsSettings`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from analysis.estimators.ins_kernels import (
    N_ERROR,
    POS,
    ins_update,
    ins_yaw_h,
    reset_state,
    reset_yaw,
)
from analysis.estimators.outputs import Innovations

#: EKF2's gates of the three groups, in sigmas (EKF2_EVP_GATE, EKF2_RNG_GATE, EKF2_HDG_GATE)
EV_POSITION_GATE = 5.0
HEIGHT_GATE = 5.0
HEADING_GATE = 2.6
#: the groups, in the order of :attr:`InsExternal.gates` and of the state arrays
EXT_POS, EXT_HEIGHT, EXT_YAW = 0, 1, 2


class InsExternal(NamedTuple):
    """The logged observations on the IMU time base (N steps), each group with the mask of
    its fresh samples and its variance: pos (N, 2) NED north and east (m), height (N,) NED
    down (m), yaw (N,) (rad); gates (3,) in sigmas."""

    pos: np.ndarray
    pos_mask: np.ndarray
    r_pos: np.ndarray
    height: np.ndarray
    height_mask: np.ndarray
    r_height: np.ndarray
    yaw: np.ndarray
    yaw_mask: np.ndarray
    r_yaw: np.ndarray
    gates: np.ndarray

    @classmethod
    def none(cls, n: int) -> InsExternal:
        """No external aiding over n steps."""
        off = np.zeros(n, dtype=np.bool_)
        return cls(np.zeros((n, 2)), off, np.ones((n, 2)), np.zeros(n), off.copy(),
                   np.ones(n), np.zeros(n), off.copy(), np.ones(n),
                   np.array([EV_POSITION_GATE, HEIGHT_GATE, HEADING_GATE]))


class ExternalInnovations(NamedTuple):
    """What the run records per external group (None: nothing)."""

    pos: Innovations | None
    height: Innovations | None
    yaw: Innovations | None


@njit(cache=True)
def fuse_external(x: np.ndarray, P: np.ndarray, k: int, t_k: float, ext: InsExternal,
                  passed: np.ndarray, started: np.ndarray, reset_after_s: float,
                  innovations: ExternalInnovations) -> tuple[int, int]:
    """Fuse step k's fresh external observations (module docstring); ``passed`` (3,) the time
    each group last passed its gate, ``started`` (3,) whether it has started (both updated in
    place). Returns (rejected, resets) of this step."""
    rejected = 0
    resets = 0
    if ext.pos_mask[k]:
        if not started[EXT_POS]:
            for i in range(2):
                reset_state(x, P, POS + i, ext.pos[k, i], ext.r_pos[k, i])
            started[EXT_POS], passed[EXT_POS] = True, t_k
        else:
            H = np.zeros((2, N_ERROR))
            nu = np.empty(2)
            for i in range(2):
                H[i, POS + i] = 1.0
                nu[i] = ext.pos[k, i] - x[7 + i]
            if ins_update(x, P, nu, H, ext.r_pos[k].copy(), ext.gates[EXT_POS],
                          innovations.pos, k):
                passed[EXT_POS] = t_k
            else:
                rejected += 1
                if reset_after_s > 0.0 and t_k - passed[EXT_POS] > reset_after_s:
                    for i in range(2):
                        reset_state(x, P, POS + i, ext.pos[k, i], ext.r_pos[k, i])
                    passed[EXT_POS] = t_k
                    resets += 1
    if ext.height_mask[k]:
        z, r = ext.height[k], ext.r_height[k]
        if not started[EXT_HEIGHT]:
            reset_state(x, P, POS + 2, z, r)
            started[EXT_HEIGHT], passed[EXT_HEIGHT] = True, t_k
        else:
            H = np.zeros((1, N_ERROR))
            H[0, POS + 2] = 1.0
            nu = np.array([z - x[9]])
            if ins_update(x, P, nu, H, np.array([r]), ext.gates[EXT_HEIGHT],
                          innovations.height, k):
                passed[EXT_HEIGHT] = t_k
            else:
                rejected += 1
                if reset_after_s > 0.0 and t_k - passed[EXT_HEIGHT] > reset_after_s:
                    reset_state(x, P, POS + 2, z, r)
                    passed[EXT_HEIGHT] = t_k
                    resets += 1
    if ext.yaw_mask[k]:
        yaw, r = ext.yaw[k], ext.r_yaw[k]
        if not started[EXT_YAW]:
            reset_yaw(x, P, yaw, r)
            started[EXT_YAW], passed[EXT_YAW] = True, t_k
        else:
            H = np.zeros((1, N_ERROR))
            nu = np.empty(1)
            ins_yaw_h(x, yaw, nu, H)
            if ins_update(x, P, nu, H, np.array([r]), ext.gates[EXT_YAW], innovations.yaw,
                          k):
                passed[EXT_YAW] = t_k
            else:
                rejected += 1
                if reset_after_s > 0.0 and t_k - passed[EXT_YAW] > reset_after_s:
                    reset_yaw(x, P, yaw, r)
                    passed[EXT_YAW] = t_k
                    resets += 1
    return rejected, resets
