"""analysis.model.frames, the one home of the rotation formulas, against the copies it replaced.

The ``_old_*`` functions are the formulas as they were written before (verbatim, renamed):
in analysis.model.frames, flightdata.telemetry, flightdata.recording.flight_writer and
.writer, replay.metrics, analysis.estimators.attitude_compare and .geometry,
analysis.control.feedback and web.frames. Each caller now goes through analysis.model.frames on
the same library as before (``math`` for the live scalars, numpy elsewhere), so the results
must be bit for bit the same; scalar and vectorised forms must agree to rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from analysis.model.frames import (
    FLU_TURN,
    body_to_ned,
    body_to_ned_many,
    euler_to_quaternion,
    euler_to_quaternion_scalar,
    ned_to_flu,
    ned_to_flu_scalar,
    quaternion_ned_to_flu,
    quaternion_ned_to_flu_scalar,
    quaternion_to_euler,
    quaternion_to_euler_scalar,
    quaternion_to_matrix,
    wrap_angle,
)

RNG = np.random.default_rng(20240611)
N = 3000
#: Scalar (math) against vectorised (numpy) forms: equal on glibc x86-64 today; a few ulp
#: allowed so that a numpy with its own SIMD trig does not fail the test.
ULP_ATOL = 1e-15


# --- the formulas as they were ----------------------------------------------------------------
def _old_frames_euler_to_quaternion(phi, theta, psi):
    cf, sf = np.cos(phi / 2), np.sin(phi / 2)
    ct, st = np.cos(theta / 2), np.sin(theta / 2)
    cp, sp = np.cos(psi / 2), np.sin(psi / 2)
    return np.array([cf * ct * cp + sf * st * sp, sf * ct * cp - cf * st * sp,
                     cf * st * cp + sf * ct * sp, cf * ct * sp - sf * st * cp])


def _old_telemetry_euler_to_quaternion(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def _old_flight_writer_euler_to_quaternion(roll, pitch, yaw):
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def _old_metrics_euler_to_quat(angles):
    a = np.asarray(angles, dtype=np.float64) * 0.5
    cr, sr = np.cos(a[..., 0]), np.sin(a[..., 0])
    cp, sp = np.cos(a[..., 1]), np.sin(a[..., 1])
    cy, sy = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=-1)


def _old_telemetry_quaternion_to_euler(w, x, y, z):
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else -1.0 if s < -1.0 else s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def _old_quat_to_euler_zyx(q):
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    phi = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    psi = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([phi, theta, psi], axis=-1)


def _old_wrap_pi(angle):  # analysis.model.frames.wrap_angle and .estimators.geometry.wrap_pi
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def _old_wrap_deg(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


@njit
def _old_feedback_wrap(angle):
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


@njit
def _wrap_in_numba(angles):
    """wrap_angle as the controller's kernel calls it (from numba, scalar by scalar)."""
    out = np.empty_like(angles)
    for i in range(angles.shape[0]):
        out[i] = wrap_angle(angles[i])
    return out


@njit
def _old_wrap_in_numba(angles):
    out = np.empty_like(angles)
    for i in range(angles.shape[0]):
        out[i] = _old_feedback_wrap(angles[i])
    return out


def _old_ned_to_world(position_ned):
    n, e, d = position_ned
    return n, -e, -d


def _old_frd_ned_to_flu_world(q_wxyz):
    w, x, y, z = q_wxyz
    return w, x, -y, -z


def _old_ned_to_viser(v):
    out = np.array(v, dtype=float)
    out[..., 1:] *= -1.0
    return out


def _old_quaternion_to_viser(q_wxyz):
    q = np.array(q_wxyz, dtype=float)
    q[..., 2:] *= -1.0
    return q


# --- test angles ------------------------------------------------------------------------------
def _angles() -> np.ndarray:
    """(M, 3) [phi, theta, psi]: random attitudes, pitch next to and at +-90 degrees, and
    angles beyond +-pi (up to several turns), so that the half angles wrap too."""
    random = np.column_stack([RNG.uniform(-np.pi, np.pi, N), RNG.uniform(-np.pi / 2, np.pi / 2, N),
                              RNG.uniform(-np.pi, np.pi, N)])
    offsets = np.array([0.0, 1e-15, 1e-12, 1e-9, 1e-6, 1e-3])
    pitch = np.concatenate([np.pi / 2 - offsets, -np.pi / 2 + offsets,
                            [np.nextafter(np.pi / 2, 2.0), np.nextafter(-np.pi / 2, -2.0)]])
    k = pitch.size
    gimbal = np.column_stack([RNG.uniform(-np.pi, np.pi, k), pitch, RNG.uniform(-np.pi, np.pi, k)])
    beyond = RNG.uniform(-20.0, 20.0, (N // 3, 3))
    edges = np.array([[0.0, 0.0, 0.0], [-0.0, -0.0, -0.0], [np.pi, 0.0, -np.pi],
                      [-np.pi, np.pi / 2, np.pi], [2 * np.pi, -np.pi / 2, 4 * np.pi]])
    return np.vstack([random, gimbal, beyond, edges])


ANGLES = _angles()


def _quaternions() -> np.ndarray:
    """(M, 4): random unit quaternions, the quaternions of the test angles (gimbal lock
    included), and slightly unnormalised ones that push 2 (w y - z x) past +-1 (the clamp)."""
    unit = RNG.normal(size=(N, 4))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    lock = np.array([[1.0, 0.0, 1.0, 0.0], [1.0, 0.0, -1.0, 0.0], [1.0, 0.3, 1.0, -0.3]])
    lock = lock / np.linalg.norm(lock, axis=1, keepdims=True) * (1.0 + 1e-12)
    return np.vstack([unit, _old_metrics_euler_to_quat(ANGLES), lock, -lock])


QUATERNIONS = _quaternions()


# --- Euler -> quaternion ----------------------------------------------------------------------
def test_euler_to_quaternion_is_the_old_numpy_formulas_bit_for_bit():
    phi, theta, psi = ANGLES.T
    q = euler_to_quaternion(phi, theta, psi)
    assert q.shape == (ANGLES.shape[0], 4)
    np.testing.assert_array_equal(q, _old_flight_writer_euler_to_quaternion(phi, theta, psi))
    np.testing.assert_array_equal(q, _old_metrics_euler_to_quat(ANGLES))
    np.testing.assert_array_equal(q, _old_frames_euler_to_quaternion(phi, theta, psi).T)
    for a in ANGLES[::50]:  # scalars: the web view, the HIL and autopilot streams
        s = euler_to_quaternion(*a)
        assert s.shape == (4,)
        np.testing.assert_array_equal(s, _old_frames_euler_to_quaternion(*a))
        np.testing.assert_array_equal(s, _old_metrics_euler_to_quat(a))
        np.testing.assert_array_equal(euler_to_quaternion(*(float(v) for v in a)),
                                      _old_frames_euler_to_quaternion(*a))


def test_euler_to_quaternion_scalar_is_the_old_live_formula_bit_for_bit():
    for a in ANGLES:
        args = tuple(float(v) for v in a)
        q = euler_to_quaternion_scalar(*args)
        assert type(q) is tuple and all(type(v) is float for v in q)
        assert q == _old_telemetry_euler_to_quaternion(*args)


def test_euler_to_quaternion_scalar_and_vectorised_agree():
    vec = euler_to_quaternion(*ANGLES.T)
    sca = np.array([euler_to_quaternion_scalar(*(float(v) for v in a)) for a in ANGLES])
    np.testing.assert_allclose(sca, vec, rtol=0.0, atol=ULP_ATOL)


def test_euler_to_quaternion_broadcasts():
    phi = RNG.uniform(-1, 1, (5, 1))
    theta = RNG.uniform(-1, 1, (1, 7))
    q = euler_to_quaternion(phi, theta, 0.3)
    assert q.shape == (5, 7, 4)
    np.testing.assert_array_equal(q[2, 3], euler_to_quaternion(phi[2, 0], theta[0, 3], 0.3))
    assert euler_to_quaternion(np.zeros(0), np.zeros(0), np.zeros(0)).shape == (0, 4)


def test_euler_to_quaternion_is_the_rotation_of_the_dcm():
    for a in ANGLES[::97]:
        np.testing.assert_allclose(quaternion_to_matrix(euler_to_quaternion(*a)), body_to_ned(*a),
                                   rtol=0.0, atol=1e-14)


def test_non_finite_angle_as_before():
    """The live path raises as the old telemetry formula did (math.cos(inf)); numpy gives NaN."""
    with pytest.raises(ValueError, match="math domain error"):
        _old_telemetry_euler_to_quaternion(0.0, 0.0, math.inf)
    with pytest.raises(ValueError, match="math domain error"):
        euler_to_quaternion_scalar(0.0, 0.0, math.inf)
    assert all(math.isnan(v) for v in euler_to_quaternion_scalar(0.0, 0.0, math.nan))
    with np.errstate(invalid="ignore"):
        assert np.isnan(euler_to_quaternion(0.0, 0.0, math.inf)).all()
        assert np.isnan(euler_to_quaternion(np.zeros(2), np.zeros(2), np.array([0.0, np.inf]))[1]
                        ).all()


# --- quaternion -> Euler ----------------------------------------------------------------------
def test_quaternion_to_euler_is_the_old_formulas_bit_for_bit():
    e = quaternion_to_euler(QUATERNIONS)
    np.testing.assert_array_equal(e, _old_quat_to_euler_zyx(QUATERNIONS))
    np.testing.assert_array_equal(quaternion_to_euler(QUATERNIONS[7]),
                                  _old_quat_to_euler_zyx(QUATERNIONS[7]))
    np.testing.assert_array_equal(quaternion_to_euler(QUATERNIONS[:N].reshape(-1, 2, 4)),
                                  e[:N].reshape(-1, 2, 3))
    for q in QUATERNIONS:
        args = tuple(float(v) for v in q)
        s = quaternion_to_euler_scalar(*args)
        assert type(s) is tuple and all(type(v) is float for v in s)
        assert s == _old_telemetry_quaternion_to_euler(*args)


def test_quaternion_to_euler_scalar_and_vectorised_agree():
    sca = np.array([quaternion_to_euler_scalar(*(float(v) for v in q)) for q in QUATERNIONS])
    np.testing.assert_allclose(sca, quaternion_to_euler(QUATERNIONS), rtol=0.0, atol=ULP_ATOL)


def test_quaternion_to_euler_clamps_at_gimbal_lock_and_keeps_nan():
    lock = np.array([1.0, 0.0, 1.0, 0.0]) / math.sqrt(2.0) * (1.0 + 1e-12)  # 2(wy - zx) > 1
    assert quaternion_to_euler_scalar(*lock)[1] == math.pi / 2
    assert quaternion_to_euler(lock)[1] == np.pi / 2
    assert quaternion_to_euler_scalar(*-lock)[1] == math.pi / 2
    assert math.isnan(quaternion_to_euler_scalar(math.nan, 0.0, 0.0, 0.0)[1])
    assert np.isnan(quaternion_to_euler(np.array([np.nan, 0.0, 0.0, 0.0]))[1])


def test_round_trip_away_from_gimbal_lock():
    sel = np.abs(ANGLES[:N, 1]) < np.radians(89.0)
    a = ANGLES[:N][sel]
    np.testing.assert_allclose(quaternion_to_euler(euler_to_quaternion(*a.T)), a, atol=1e-9)


# --- wrapping ---------------------------------------------------------------------------------
WRAP = np.concatenate([RNG.uniform(-1e3, 1e3, N), RNG.uniform(-4 * np.pi, 4 * np.pi, N),
                       np.arange(-8, 9) * np.pi, [0.0, -0.0, 1e300, -1e300, 5e-324, -5e-324],
                       np.nextafter(np.arange(-4, 5) * np.pi, np.inf),
                       np.nextafter(np.arange(-4, 5) * np.pi, -np.inf)])


def test_wrap_angle_is_the_old_formulas_bit_for_bit():
    w = wrap_angle(WRAP)
    np.testing.assert_array_equal(w, _old_wrap_pi(WRAP))
    np.testing.assert_array_equal(_wrap_in_numba(WRAP), _old_wrap_in_numba(WRAP))
    np.testing.assert_array_equal(_wrap_in_numba(WRAP), w)
    for a in WRAP[::37]:
        assert wrap_angle(float(a)) == _old_wrap_pi(float(a)) == _old_feedback_wrap(float(a))
    deg = np.degrees(WRAP)
    np.testing.assert_array_equal(wrap_angle(deg, 180.0), _old_wrap_deg(deg))
    assert np.all((w >= -np.pi) & (w <= np.pi))


def test_wrap_angle_of_non_finite_is_nan():
    with np.errstate(invalid="ignore"):
        assert np.isnan(wrap_angle(np.array([np.inf, -np.inf, np.nan]))).all()
    assert math.isnan(wrap_angle(math.inf))


# --- NED/FRD -> FLU ---------------------------------------------------------------------------
def test_flu_turn_is_the_old_recorder_and_viser_turn():
    v = RNG.normal(size=(50, 3))
    q = QUATERNIONS[:50]
    np.testing.assert_array_equal(ned_to_flu(v), _old_ned_to_viser(v))
    np.testing.assert_array_equal(ned_to_flu(v[0]), _old_ned_to_viser(v[0]))
    np.testing.assert_array_equal(ned_to_flu((1, 2, 3)), _old_ned_to_viser((1, 2, 3)))
    np.testing.assert_array_equal(quaternion_ned_to_flu(q), _old_quaternion_to_viser(q))
    np.testing.assert_array_equal(quaternion_ned_to_flu(tuple(q[0])),
                                  _old_quaternion_to_viser(tuple(q[0])))
    for a, b in zip(v, q, strict=True):
        p = tuple(float(x) for x in a)
        r = tuple(float(x) for x in b)
        assert ned_to_flu_scalar(*p) == _old_ned_to_world(p)
        assert quaternion_ned_to_flu_scalar(*r) == _old_frd_ned_to_flu_world(r)
    np.testing.assert_array_equal(ned_to_flu(v), v @ FLU_TURN)
    for b in q[:5]:  # C R C, as a quaternion
        np.testing.assert_allclose(quaternion_to_matrix(quaternion_ned_to_flu(b)),
                                   FLU_TURN @ quaternion_to_matrix(b) @ FLU_TURN, atol=1e-14)


def test_flu_turn_returns_a_copy():
    v = np.array([1.0, 2.0, 3.0])
    out = ned_to_flu(v)
    out[0] = 9.0
    assert v.tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(ValueError):
        FLU_TURN[0, 0] = 2.0


def test_body_to_ned_many_is_body_to_ned_on_each_row():
    angles = np.random.default_rng(3).uniform(-4.0, 4.0, (3, 200))
    many = body_to_ned_many(*angles)
    assert many.shape == (200, 3, 3)
    for i in range(200):
        assert np.array_equal(many[i], body_to_ned(*angles[:, i]))
