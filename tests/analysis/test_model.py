"""The vehicle model: airframe checks, rotor geometry against (5)-(10), rigid body, sensors,
linearisation against (22)-(23), and the LQR design."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from analysis.control.linear_model import SEED_B, linearize_hover, seed_model
from analysis.control.lqr import DESIGN_WEIGHTS, SIMULATION_WEIGHTS, design_controller
from analysis.model.airframe import (
    ALIV3,
    REQUIRED_KEYS,
    AirframeError,
    airframe_from_mapping,
    airframe_to_mapping,
)
from analysis.model.frames import body_to_ned
from analysis.model.plant import Plant, hover_state, plant_derivative
from analysis.model.rotors import forces_and_moments
from analysis.model.sensors import SensorConfig, accelerometer, barometer, magnetometer
from analysis.model.simulated_airframe import SimulatedAirframe
from analysis.model.state import MOTOR0, N_STATE, PHI, PSI, SERVO0, THETA, U_VEL, X_POS, Z_POS

PARAMS = ALIV3.as_array()


def seed_equations(t: np.ndarray, q: np.ndarray, phi2: float, phi4: float, th2: float,
                   th4: float, d: float) -> tuple[np.ndarray, np.ndarray]:
    """(5)-(10) as printed, with (6) given rotor 4's term (SCIENCE.md), gravity left out."""
    t1, t2, t3, t4 = t
    q1, q2, q3, q4 = q
    fx = -t2 * math.sin(th2) * math.cos(phi2) - t4 * math.sin(th4) * math.cos(phi4)  # (5)
    fy = t2 * math.sin(phi2) * math.cos(th2) + t4 * math.sin(phi4) * math.cos(th4)  # (6)
    fz = -(t1 + t2 * math.cos(th2) * math.cos(phi2) + t3
           + t4 * math.cos(th4) * math.cos(phi4))  # (7) without + m g
    mx = (t2 * math.cos(phi2) * math.cos(th2) * d - t4 * math.cos(phi4) * math.cos(th4) * d
          + q2 * math.sin(th2) * math.cos(phi2) - q4 * math.sin(th4) * math.cos(phi4))  # (8)
    my = ((t1 - t3) * d - q2 * math.sin(phi2) * math.cos(th2)
          + q4 * math.sin(phi4) * math.cos(th4))  # (9)
    mz = (-q1 + q2 * math.cos(phi2) * math.cos(th2) + q3 - q4 * math.cos(phi4) * math.cos(th4)
          - t2 * math.cos(phi2) * math.sin(th2) * d
          + t4 * math.cos(phi4) * math.sin(th4) * d)  # (10)
    return np.array([fx, fy, fz]), np.array([mx, my, mz])


def test_rotor_forces_match_seed_equations_on_random_tilts():
    rng = np.random.default_rng(1)
    for _ in range(500):
        thrust = rng.uniform(0, 12, 4)
        torque = rng.uniform(0, 0.4, 4)
        phi2, phi4, th2, th4 = rng.uniform(-1.0, 1.0, 4)
        force, moment = forces_and_moments(thrust, torque, np.array([0, phi2, 0, phi4]),
                                           np.array([0, th2, 0, th4]), PARAMS)
        f_ref, m_ref = seed_equations(thrust, torque, phi2, phi4, th2, th4, ALIV3.arm_m)
        np.testing.assert_allclose(force, f_ref, atol=1e-12)
        np.testing.assert_allclose(moment, m_ref, atol=1e-12)


def test_hover_is_an_equilibrium():
    out = np.empty(N_STATE)
    plant_derivative(hover_state(ALIV3, 5.0), ALIV3.trim_pwm_us, PARAMS, out, np.empty(6))
    np.testing.assert_allclose(out, 0.0, atol=1e-12)
    assert ALIV3.hover_pwm_us == pytest.approx(1227, abs=2)  # SCIENCE.md: PWM0 ~ 1226 us


def test_free_fall_and_gravity_in_body_frame():
    """Motors stopped: the vehicle falls at g whatever its attitude, (13) with S^T g."""
    plant = Plant(state=hover_state(ALIV3, 100.0))
    plant.state[PHI] = 0.3
    plant.state[THETA] = -0.2
    plant.state[MOTOR0:MOTOR0 + 4] = 0.0
    plant.step(np.zeros(8), 1.0)
    ned_velocity = body_to_ned(*plant.state[PHI:PSI + 1]) @ plant.state[U_VEL:U_VEL + 3]
    np.testing.assert_allclose(ned_velocity, [0, 0, 9.81], atol=0.05)


def test_actuator_lags_and_saturation():
    plant = Plant(state=hover_state(ALIV3, 50.0))
    pwm = ALIV3.trim_pwm_us.copy()
    pwm[4] = 5000.0  # beyond the servo limit
    plant.step(pwm, ALIV3.servo_time_constant_s)
    limit_angle = ALIV3.servo_gain_rad_per_us * (ALIV3.servo_pwm_max_us - ALIV3.servo_centre_us)
    # one time constant of a first-order lag: 63.2% of the (saturated) step
    assert plant.state[SERVO0] == pytest.approx((1 - math.exp(-1)) * limit_angle, rel=2e-3)


def test_torque_free_rotation_conserves_angular_momentum():
    frame = airframe_from_mapping({**airframe_to_mapping(ALIV3), "ixy_kg_m2": 0.002,
                                   "output_mapping": list(ALIV3.output_mapping)})
    plant = Plant(airframe=frame, state=hover_state(frame, 0.0))
    plant.state[0:3] = [2.0, -1.0, 3.0]
    plant.state[MOTOR0:MOTOR0 + 4] = 0.0
    inertia = frame.inertia_kg_m2

    def momentum_ned() -> np.ndarray:
        return body_to_ned(*plant.state[PHI:PSI + 1]) @ (inertia @ plant.state[0:3])

    before = momentum_ned()
    plant.step(np.zeros(8), 0.5)
    np.testing.assert_allclose(momentum_ned(), before, rtol=1e-6)


def test_sensors_at_rest_and_in_pitch():
    config = SensorConfig()
    state = hover_state(ALIV3, 0.0)
    state[THETA] = math.radians(10)
    out, wrench = np.empty(N_STATE), np.empty(6)
    plant_derivative(state, ALIV3.trim_pwm_us, PARAMS, out, wrench)
    accel = accelerometer(state, out[0:3], wrench[0:3], PARAMS)
    # hovering thrust only: specific force is -T/m along body z (PX4 convention)
    np.testing.assert_allclose(accel, [0, 0, -9.81], atol=1e-9)
    mag = magnetometer(state, config.field_ned)
    np.testing.assert_allclose(np.linalg.norm(mag), np.linalg.norm(config.field_ned))
    assert config.field_ned[2] > 0.5 * np.linalg.norm(config.field_ned)  # inclined, dipping
    state[Z_POS] = -100.0
    assert barometer(state, 101325.0, 0.0) == pytest.approx(101325 - 1200, abs=20)


def test_lever_arm_adds_centripetal_acceleration():
    """r of (17) is the airframe's IMU position: in a yaw spin the IMU reads the centripetal
    Omega x (Omega x r) = -r^2 (r_x, r_y, 0), and the simulated sensors read it too."""
    frame = replace(ALIV3, imu_position_x_m=0.1, imu_position_y_m=-0.05, imu_position_z_m=0.03)
    params = frame.as_array()
    state = hover_state(frame, 10.0)
    state[2] = 2.0  # yaw rate
    out, wrench = np.empty(N_STATE), np.empty(6)
    plant_derivative(state, frame.trim_pwm_us, params, out, wrench)
    assert np.max(np.abs(out[0:3])) < 1e-9  # a steady spin: no angular acceleration
    accel = accelerometer(state, out[0:3], wrench[0:3], params)
    np.testing.assert_allclose(accel, [-0.1 * 2.0**2, 0.05 * 2.0**2, -9.81], atol=1e-9)
    centre = accelerometer(state, out[0:3], wrench[0:3], PARAMS)  # ALIV3: r = 0
    np.testing.assert_allclose(centre, [0.0, 0.0, -9.81], atol=1e-9)
    body = SimulatedAirframe(airframe=frame, sensors=SensorConfig(), start_altitude_m=10.0)
    body.state[2] = 2.0
    np.testing.assert_allclose(body.specific_force(), accel, atol=1e-9)


def test_lever_arm_adds_angular_acceleration_term():
    """Omega' x r of (17): a roll acceleration read by an IMU below the centre of gravity."""
    frame = replace(ALIV3, imu_position_z_m=0.1)
    params = frame.as_array()
    state = hover_state(frame, 10.0)
    state[MOTOR0 + 1] += 20.0  # rotor 2 (left) harder: rolls right
    out, wrench = np.empty(N_STATE), np.empty(6)
    plant_derivative(state, frame.trim_pwm_us, params, out, wrench)
    p_dot = out[0]
    assert p_dot > 1.0
    accel = accelerometer(state, out[0:3], wrench[0:3], params)
    at_centre = accelerometer(state, out[0:3], wrench[0:3], PARAMS)
    # (p', 0, 0) x (0, 0, r_z) = (0, -p' r_z, 0)
    np.testing.assert_allclose(accel - at_centre, [0.0, -0.1 * p_dot, 0.0], atol=1e-9)


def test_linear_drag_slows_the_body_and_the_accelerometer_reads_it():
    """Drag -c V along body x and y (c = m k, k PX4's EKF2_MCOEF): a level hover coasting at
    u decays as exp(-k t), and the accelerometer reads the drag's -k u."""
    k = ALIV3.linear_drag_xy_per_s
    assert k == 0.15 and ALIV3.linear_drag_z_per_s == 0.0
    np.testing.assert_allclose(ALIV3.drag_n_s_per_m, [1.903 * 0.15, 1.903 * 0.15, 0.0])
    state = hover_state(ALIV3, 50.0)
    state[U_VEL:U_VEL + 3] = [2.0, -1.0, 0.5]
    out, wrench = np.empty(N_STATE), np.empty(6)
    plant_derivative(state, ALIV3.trim_pwm_us, PARAMS, out, wrench)
    np.testing.assert_allclose(out[U_VEL:U_VEL + 3], [-2.0 * k, 1.0 * k, 0.0], atol=1e-9)
    accel = accelerometer(state, out[0:3], wrench[0:3], PARAMS)
    np.testing.assert_allclose(accel, [-2.0 * k, 1.0 * k, -9.81], atol=1e-9)
    plant = Plant(state=state.copy())
    plant.step(ALIV3.trim_pwm_us, 2.0)
    assert plant.state[U_VEL] == pytest.approx(2.0 * math.exp(-2.0 * k), rel=1e-6)
    assert plant.state[U_VEL + 2] == pytest.approx(0.5, rel=1e-9)  # no drag along z
    drag_free = replace(ALIV3, linear_drag_xy_per_s=0.0)
    coasting = Plant(airframe=drag_free, state=state.copy())
    coasting.step(drag_free.trim_pwm_us, 2.0)
    assert coasting.state[U_VEL] == pytest.approx(2.0, rel=1e-9)


def test_linearisation_matches_seed_b():
    model = linearize_hover(ALIV3)
    nonzero = SEED_B != 0
    for row in range(12):
        for col in range(8):
            if not nonzero[row, col]:
                largest = np.max(np.abs(model.B[row])) or 1.0
                assert abs(model.B[row, col]) < 0.05 * largest
            elif row != 1:
                assert model.B[row, col] == pytest.approx(SEED_B[row, col], rel=0.05)
    # row 2 (q-dot): the seed used Ixx where Iyy belongs (SCIENCE.md)
    ratio = model.B[1, nonzero[1]] / SEED_B[1, nonzero[1]]
    np.testing.assert_allclose(ratio, ALIV3.ixx_kg_m2 / ALIV3.iyy_kg_m2, rtol=0.05)
    assert model.controllability_rank == 12


def test_linearisation_has_gravity_coupling_and_drag_that_seed_a_lacks():
    model = linearize_hover(ALIV3)
    assert model.A[U_VEL, THETA] == pytest.approx(-9.81)
    assert model.A[U_VEL + 1, PHI] == pytest.approx(9.81)
    # the linear drag: u' = -k u, v' = -k v (none along z)
    k = ALIV3.linear_drag_xy_per_s
    assert model.A[U_VEL, U_VEL] == pytest.approx(-k)
    assert model.A[U_VEL + 1, U_VEL + 1] == pytest.approx(-k)
    assert model.A[U_VEL + 2, U_VEL + 2] == 0
    seed = seed_model().A
    assert seed[U_VEL, THETA] == 0 and seed[U_VEL, U_VEL] == 0
    diff = model.A - seed
    diff[U_VEL, THETA] = diff[U_VEL + 1, PHI] = 0
    diff[U_VEL, U_VEL] = diff[U_VEL + 1, U_VEL + 1] = 0
    np.testing.assert_allclose(diff, 0, atol=1e-9)
    np.testing.assert_allclose(model.A[X_POS:, U_VEL:U_VEL + 3], np.eye(3), atol=1e-9)


@pytest.mark.parametrize("weights", [DESIGN_WEIGHTS, SIMULATION_WEIGHTS])
@pytest.mark.parametrize("source", ["seed", "model"])
def test_lqr_loops_are_stable(weights, source):
    model = seed_model() if source == "seed" else linearize_hover()
    gains = design_controller(model, weights)
    for loop in gains.loops():
        assert loop.K.shape == (8, len(loop.states))
        assert np.all(loop.poles.real < 0)


def test_yaw_is_nearly_as_fast_as_roll_on_the_seed_model():
    """The seed's prediction (3.1): servo authority makes yaw nearly as fast as roll."""
    gains = design_controller(seed_model(), DESIGN_WEIGHTS)
    k = gains.attitude.K
    # yaw is driven mostly by the theta servos, differentially (s_theta2 = -s_theta4)
    psi_col = gains.attitude.states.index(PSI)
    assert abs(k[6, psi_col]) > 5 * abs(k[0, psi_col])
    assert k[6, psi_col] == pytest.approx(-k[7, psi_col])


def test_airframe_rejects_bad_values_naming_the_key():
    base = airframe_to_mapping(ALIV3)
    cases = {
        "mass_kg": -1.0,
        "ixx_kg_m2": 0.0,
        "motor_pwm_min_us": 2500.0,
        "servo_time_constant_s": "fast",
        "linear_drag_xy_per_s": -0.1,
        "imu_position_x_m": float("nan"),
    }
    for key, value in cases.items():
        with pytest.raises(AirframeError, match=key):
            airframe_from_mapping({**base, key: value})
    with pytest.raises(AirframeError, match="ixx_kg_m2"):  # not positive definite
        airframe_from_mapping({**base, "ixy_kg_m2": 0.05})
    with pytest.raises(AirframeError, match="wingspan"):
        airframe_from_mapping({**base, "wingspan_m": 1.0})
    for key in REQUIRED_KEYS:
        partial = dict(base)
        del partial[key]
        with pytest.raises(AirframeError, match=key):
            airframe_from_mapping(partial)


def test_imu_position_and_drag_are_optional_keys_with_their_defaults():
    """A description that leaves them out has its IMU at the centre of gravity and PX4's
    default rotor drag per unit mass, so a heavier vehicle gets a proportionally larger c."""
    required = {k: v for k, v in airframe_to_mapping(ALIV3).items() if k in REQUIRED_KEYS}
    for key in ("imu_position_x_m", "imu_position_y_m", "imu_position_z_m",
                "linear_drag_xy_per_s", "linear_drag_z_per_s"):
        assert key not in REQUIRED_KEYS
    frame = airframe_from_mapping(required)
    assert frame == ALIV3
    np.testing.assert_allclose(frame.imu_position_m, 0.0)
    heavy = airframe_from_mapping({**required, "mass_kg": 3.806,
                                   "thrust_per_pwm2_n_per_us2": 6.2e-6})
    np.testing.assert_allclose(heavy.drag_n_s_per_m, 2.0 * ALIV3.drag_n_s_per_m)
    placed = airframe_from_mapping({**required, "imu_position_x_m": 0.05,
                                    "linear_drag_z_per_s": 0.3})
    np.testing.assert_allclose(placed.imu_position_m, [0.05, 0.0, 0.0])
    np.testing.assert_allclose(placed.drag_n_s_per_m[2], 0.3 * placed.mass_kg)


def test_airframe_round_trip_and_heavier_frame_hovers_higher_pwm():
    heavy = airframe_from_mapping({**airframe_to_mapping(ALIV3), "mass_kg": 2.5})
    assert heavy.hover_pwm_us > ALIV3.hover_pwm_us
    assert airframe_from_mapping(airframe_to_mapping(ALIV3)) == ALIV3
