"""The INS EKF's external aiding (:mod:`analysis.estimators.ins_external`): the heading model
against a numerical derivative, and a vehicle whose heading and height only the logged
observations give."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.estimators.ins_ekf import InsEkfConfig, run_ins_ekf
from analysis.estimators.ins_external import InsExternal
from analysis.estimators.ins_kernels import N_ERROR, N_NOMINAL, inject, ins_yaw_h, reset_yaw
from analysis.model.airframe import GRAVITY_M_S2 as G
from analysis.model.frames import euler_to_quaternion, quaternion_to_euler


def _state(roll: float, pitch: float, yaw: float) -> np.ndarray:
    x = np.zeros(N_NOMINAL)
    x[0:4] = euler_to_quaternion(roll, pitch, yaw)
    return x


@pytest.mark.parametrize("roll,pitch,yaw", [(0.0, 0.0, 1.0), (0.4, -0.3, 2.5),
                                            (-0.2, 0.5, -3.0)])
def test_the_heading_model_is_its_numerical_derivative(roll, pitch, yaw):
    x = _state(roll, pitch, yaw)
    nu, H = np.empty(1), np.empty((1, N_ERROR))
    ins_yaw_h(x, yaw + 0.01, nu, H)
    assert nu[0] == pytest.approx(0.01, abs=1e-9)
    eps = 1e-6
    for j in range(3):  # NED-frame attitude errors, as inject applies them
        dx = np.zeros(N_ERROR)
        dx[j] = eps
        moved = x.copy()
        inject(moved, dx)
        d_yaw = quaternion_to_euler(moved[0:4])[2] - yaw
        assert H[0, j] == pytest.approx(math.remainder(d_yaw, 2 * math.pi) / eps, abs=1e-5)


def test_a_yaw_reset_keeps_roll_and_pitch_and_sets_the_variance():
    x = _state(0.3, -0.2, 0.1)
    P = np.eye(N_ERROR) * 0.01
    reset_yaw(x, P, 2.0, 0.0004)
    roll, pitch, yaw = quaternion_to_euler(x[0:4])
    assert (roll, pitch, yaw) == pytest.approx((0.3, -0.2, 2.0), abs=1e-9)
    assert P[2, 2] == 0.0004 and not P[2, :2].any() and not P[2, 3:].any()


def _resting(seconds: float, rate_hz: float = 200.0) -> tuple[np.ndarray, ...]:
    t = np.arange(0.0, seconds, 1.0 / rate_hz)
    gyro = np.zeros((t.size, 3))
    accel = np.tile([0.0, 0.0, -G], (t.size, 1))
    return t, gyro, accel


def _external(t: np.ndarray, yaw: float, z: float, rng: np.random.Generator) -> InsExternal:
    """Vision at 30 Hz: heading ``yaw`` and height ``z`` (NED down) with their noise."""
    ext = InsExternal.none(t.size)
    mask = np.zeros(t.size, dtype=bool)
    mask[np.searchsorted(t, np.arange(0.0, t[-1], 1.0 / 30.0))] = True
    yaw_obs = yaw + rng.normal(0.0, 0.01, t.size)
    z_obs = z + rng.normal(0.0, 0.02, t.size)
    return ext._replace(yaw=yaw_obs, yaw_mask=mask, r_yaw=np.full(t.size, 0.01 ** 2),
                        height=z_obs, height_mask=mask.copy(), r_height=np.full(t.size, 4e-4),
                        pos=np.tile([3.0, -1.0], (t.size, 1)), pos_mask=mask.copy(),
                        r_pos=np.full((t.size, 2), 4e-4))


def test_the_logged_heading_and_height_are_what_the_filter_follows():
    """No magnetometer, no velocity: the heading (60 deg) and the height (2 m up) come from
    the external observations alone; without them the yaw stays where it starts (0) and the
    height at the barometer's."""
    t, gyro, accel = _resting(10.0)
    rng = np.random.default_rng(3)
    n_I = np.array([0.6, 0.0, 0.8])
    none = dict(vel=np.zeros((t.size, 3)), vel_mask=np.zeros(t.size, dtype=bool),
                vel_sigma=np.full(t.size, np.nan), baro_z=np.zeros(t.size),
                baro_mask=np.ones(t.size, dtype=bool))
    aided = run_ins_ekf(InsEkfConfig(), t, gyro, accel, n_I, **none,
                        external=_external(t, math.radians(60.0), -2.0, rng))
    alone = run_ins_ekf(InsEkfConfig(), t, gyro, accel, n_I, **none)
    assert math.degrees(aided.angles[-1, 2]) == pytest.approx(60.0, abs=1.0)
    assert abs(math.degrees(alone.angles[-1, 2])) < 1.0
    assert aided.z[-1] == pytest.approx(-2.0, abs=0.05)  # the baro's bias takes the rest
    assert abs(aided.baro_bias[-1] - 2.0) < 0.1 and abs(alone.z[-1]) < 0.1
    assert aided.innovations["ext_yaw"].fused().size > 250
    assert aided.innovations["ext_height"].fused().size > 250
    assert aided.innovations["ext_pos"].fused().size > 250 and aided.rejected == 0
