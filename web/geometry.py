"""Poses of the 3D model's nodes from a flight sample: the geometry the scene draws.

Pure functions of the airframe and one sample (no viser here), so the tests can check every
pose the browser receives:

* the body: position and attitude (NED/FRD, converted by :mod:`web.frames`);
* the rotors: at r_i (rotor 1 front, 2 left, 3 back, 4 right, SCIENCE.md), rotors 2 and 4 tilted
  by the servo angles of their PWM through the servo model, angle = K_s (PWM - centre) (2);
* the thrust arrows: T_i n_i, with T = k PWM^2 for a running motor and 0 below the minimum
  PWM (stopped), n_i the rotor axis of (5) from :func:`analysis.model.rotors.rotor_axis`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from analysis.model.airframe import ALIV3, Airframe
from analysis.model.frames import quaternion_multiply, quaternion_ned_to_flu
from analysis.model.rotors import ROTOR_POSITIONS_PER_ARM, rotor_axis
from web.frames import attitude_wxyz, frd_to_viser, ned_to_viser

MOTORS = ("m1", "m2", "m3", "m4")
SERVOS = ("s_phi2", "s_phi4", "s_theta2", "s_theta4")
#: A generic quadrotor in PX4's "quadrotor x" order (r_i / d, body FRD): motor 1 front
#: right, 2 back left, 3 front left, 4 back right.
QUAD_X_POSITIONS_PER_ARM = np.array(
    [[1.0, 1.0, 0.0], [-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]]) / math.sqrt(2.0)
#: Spin of each rotor (+1 one way, -1 the other): the ALIV3's (SCIENCE.md) and PX4's quad x.
ALIV3_SPINS = (1, -1, -1, 1)
QUAD_X_SPINS = (1, 1, -1, -1)


@dataclass(frozen=True)
class VehicleModel:
    """What the drawing needs of the airframe, plus the sizes of things that are only drawn."""

    arm_m: float = ALIV3.arm_m
    servo_gain_rad_per_us: float = ALIV3.servo_gain_rad_per_us
    servo_centre_us: float = ALIV3.servo_centre_us
    thrust_per_pwm2_n_per_us2: float = ALIV3.thrust_per_pwm2_n_per_us2
    motor_pwm_min_us: float = ALIV3.motor_pwm_min_us
    motor_pwm_max_us: float = ALIV3.motor_pwm_max_us
    servo_pwm_min_us: float = ALIV3.servo_pwm_min_us
    servo_pwm_max_us: float = ALIV3.servo_pwm_max_us
    rotor_radius_m: float = 0.12  # drawn only (a 9.5 inch propeller)
    #: Drawn arrow length per newton: hover thrust (4.7 N) is a 0.28 m arrow, about one arm.
    arrow_m_per_n: float = 0.06
    #: What the title and the panel call it.
    name: str = "ALIV3"
    #: "plus": the ALIV3's rotors front, left, back, right, 2 and 4 tilting on their servos;
    #: "x": a generic quadrotor (PX4's quad x order), no servos.
    layout: str = "plus"
    #: The actuator_outputs columns of motors 1..4.
    motor_columns: tuple[str, str, str, str] = MOTORS

    @classmethod
    def generic_quad(cls, motor_columns: tuple[str, ...] | None = None,
                     name: str = "quadrotor") -> VehicleModel:
        """A quadrotor that is not an ALIV3: the ALIV3's sizes and motor curve (only drawn),
        quad x layout, no tilting rotors."""
        columns = tuple(motor_columns) if motor_columns else MOTORS
        if len(columns) != 4:
            raise ValueError(f"a quadrotor has 4 motors, got columns {columns!r}")
        return cls(name=name, layout="x", motor_columns=columns)  # type: ignore[arg-type]

    @property
    def tilting(self) -> bool:
        """Rotors 2 and 4 tilt on the servos (the ALIV3)."""
        return self.layout == "plus"

    @property
    def spins(self) -> tuple[int, ...]:
        return ALIV3_SPINS if self.tilting else QUAD_X_SPINS

    @classmethod
    def from_airframe(cls, airframe: Airframe, **drawing: float) -> VehicleModel:
        return cls(arm_m=airframe.arm_m, servo_gain_rad_per_us=airframe.servo_gain_rad_per_us,
                   servo_centre_us=airframe.servo_centre_us,
                   thrust_per_pwm2_n_per_us2=airframe.thrust_per_pwm2_n_per_us2,
                   motor_pwm_min_us=airframe.motor_pwm_min_us,
                   motor_pwm_max_us=airframe.motor_pwm_max_us,
                   servo_pwm_min_us=airframe.servo_pwm_min_us,
                   servo_pwm_max_us=airframe.servo_pwm_max_us, **drawing)

    @property
    def rotor_positions_frd(self) -> np.ndarray:
        """r_1..r_4 (4 x 3), body FRD, m."""
        per_arm = ROTOR_POSITIONS_PER_ARM if self.tilting else QUAD_X_POSITIONS_PER_ARM
        return per_arm * self.arm_m


@dataclass(frozen=True)
class RotorState:
    """Thrust (N) and tilts (rad) of the four rotors; rotors 1 and 3 never tilt."""

    thrust_n: tuple[float, float, float, float]
    tilt_phi: tuple[float, float, float, float]
    tilt_theta: tuple[float, float, float, float]

    def axes_frd(self) -> np.ndarray:
        """n_1..n_4 of (5) (4 x 3), body FRD: the direction of each rotor's thrust."""
        return np.array([rotor_axis(p, t) for p, t in zip(self.tilt_phi, self.tilt_theta,
                                                          strict=True)])

    def forces_frd(self) -> np.ndarray:
        """T_i n_i (4 x 3), body FRD, N."""
        return np.asarray(self.thrust_n)[:, None] * self.axes_frd()


IDLE = RotorState((0.0,) * 4, (0.0,) * 4, (0.0,) * 4)


def motor_thrust(model: VehicleModel, pwm_us: float) -> float:
    """T = k PWM^2 (1), (3); a PWM below the minimum (or missing) is a stopped motor (as
    ``analysis.model.actuators.saturate_pwm``), a PWM above the maximum is clipped."""
    if not math.isfinite(pwm_us) or pwm_us < model.motor_pwm_min_us:
        return 0.0
    pwm = min(pwm_us, model.motor_pwm_max_us)
    return model.thrust_per_pwm2_n_per_us2 * pwm * pwm


def servo_angle(model: VehicleModel, pwm_us: float) -> float:
    """K_s (PWM - centre) (2), the PWM clipped to the servo's range; a missing PWM draws the
    rotor untilted (the servo's centre)."""
    if not math.isfinite(pwm_us):
        return 0.0
    pwm = min(max(pwm_us, model.servo_pwm_min_us), model.servo_pwm_max_us)
    return model.servo_gain_rad_per_us * (pwm - model.servo_centre_us)


def rotor_state(model: VehicleModel, outputs: Mapping[str, float] | None) -> RotorState:
    """The rotors drawn for one actuator_outputs row ({m1..m4, s_phi2..s_theta4: us})."""
    if outputs is None:
        return IDLE
    nan = math.nan
    t1, t2, t3, t4 = (motor_thrust(model, float(outputs.get(m, nan)))
                      for m in model.motor_columns)
    if not model.tilting:
        return RotorState((t1, t2, t3, t4), (0.0,) * 4, (0.0,) * 4)
    phi2, phi4, theta2, theta4 = (servo_angle(model, float(outputs.get(s, nan)))
                                  for s in SERVOS)
    return RotorState((t1, t2, t3, t4), (0.0, phi2, 0.0, phi4), (0.0, theta2, 0.0, theta4))


def servo_angles_deg(state: RotorState) -> dict[str, float]:
    """The four servo angles of an ALIV3 frame, degrees, by servo name."""
    return {"phi2": math.degrees(state.tilt_phi[1]), "theta2": math.degrees(state.tilt_theta[1]),
            "phi4": math.degrees(state.tilt_phi[3]), "theta4": math.degrees(state.tilt_theta[3])}


@dataclass(frozen=True)
class NodePose:
    """A node's pose in its parent, in viser's frames: p_parent = R(wxyz) p_local + position."""

    position: np.ndarray
    wxyz: np.ndarray


def body_pose(roll: float, pitch: float, yaw: float,
              position_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> NodePose:
    """The body node in the world: NED position and FRD-to-NED attitude, converted."""
    return NodePose(ned_to_viser(position_ned), attitude_wxyz(roll, pitch, yaw))


def tilt_wxyz(tilt_phi: float, tilt_theta: float) -> np.ndarray:
    """Orientation of a rotor disc in the body, viser frames: its local +z is the thrust axis.

    n_i of (5) is R (0, 0, -1) with R = Ry(theta_i) Rx(phi_i) in FRD (tilt about body x by phi,
    then about body y by theta), so the FRD rotation is q_y(theta) q_x(phi); viser's body frame
    sees C R C, whose +z is C n_i.
    """
    qx = np.array([math.cos(tilt_phi / 2), math.sin(tilt_phi / 2), 0.0, 0.0])
    qy = np.array([math.cos(tilt_theta / 2), 0.0, math.sin(tilt_theta / 2), 0.0])
    return quaternion_ned_to_flu(quaternion_multiply(qy, qx))  # C R C


def rotor_poses(model: VehicleModel, state: RotorState) -> tuple[NodePose, ...]:
    """The four rotor nodes in the body node: at r_i, tilted so that local +z is the thrust."""
    positions = frd_to_viser(model.rotor_positions_frd)
    return tuple(NodePose(positions[i], tilt_wxyz(state.tilt_phi[i], state.tilt_theta[i]))
                 for i in range(4))


def thrust_arrows(model: VehicleModel, state: RotorState) -> np.ndarray:
    """Arrow segments (4 x 2 x 3) in the body node, viser frames: from r_i along T_i n_i,
    ``arrow_m_per_n`` metres per newton (a stopped rotor has a zero-length arrow)."""
    start = model.rotor_positions_frd
    end = start + model.arrow_m_per_n * state.forces_frd()
    return frd_to_viser(np.stack([start, end], axis=1))
