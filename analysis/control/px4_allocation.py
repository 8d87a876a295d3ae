"""The ALIV3 on PX4's stock control allocator: the geometry PX4 is given, the matrix it builds
from it, and what that matrix does on the model.

PX4 (v1.14, the SITL in ``../shared/px4-sitl``) mixes through its control allocator
(``src/modules/control_allocator/``). For the ALIV3 the airframe is "Multirotor with Tilt"
(``CA_AIRFRAME`` 8, ``ActuatorEffectivenessMCTilt``): four fixed-upward rotors
(``ActuatorEffectivenessRotors``) and four tilt servos (``ActuatorEffectivenessTilts``). What
this module takes from PX4's source, function by function:

- ``ActuatorEffectivenessRotors::computeEffectivenessMatrix``: rotor i adds the column
  ``moment = ct * position x axis - ct * km * axis``, ``thrust = ct * axis``, with
  ``axis = (0, 0, -1)``; ``CA_ROTORn_KM`` is positive for a counter-clockwise rotor (seen from
  above). With a tilt that controls yaw, the rotors' yaw row is zeroed
  (``enableYawByDifferentialThrust(!_tilts.hasYawControl())`` in
  ``ActuatorEffectivenessMCTilt::getEffectivenessMatrix``).
- ``ActuatorEffectivenessTilts::updateTorqueSign``: a yaw tilt's column is a unit yaw torque,
  ``-1`` when the rotor it tilts lies at positive y after turning its position by minus the
  tilt direction (``CA_SV_TLn_TD``), ``+1`` at negative y. Tilts assigned to no rotor
  (``CA_ROTORn_TILT``) or with ``CA_SV_TLn_CT`` 0 have a zero column: PX4 holds them at
  their offset, ``-1 - 2 min / (max - min)``, which is 0 (centred) for a symmetric range.
- ``ControlAllocationPseudoInverse::updateControlAllocationMatrixScale`` and
  ``normalizeControlAllocationMatrix``: the mix is the pseudo-inverse, its roll and pitch
  columns divided by one scale, ``sqrt(|col|^2 / (nonzero / 2))`` (the larger of the two),
  its yaw column by its largest entry, its thrust columns by the mean norm of the actuators'
  thrust rows; entries below 1e-3 are zeroed. (Later PX4 divides by ``_num_actuators / 2``
  instead of the count of non-zero entries; v1.14 counts them, which a PX4 SITL flight
  confirms: ``tests/groundstation/test_px4_sitl.py`` fits the mix from PX4's own log.)
- ``FunctionMotors`` (``src/lib/mixer_module``): a motor's normalised thrust ``t`` becomes
  the output ``u`` of ``THR_MDL_FAC`` f's model ``t = f u^2 + (1 - f) u``.

The ALIV3's geometry in PX4's terms (SCIENCE.md's frames: FRD, rotor 1 front, 2 left, 3 back,
4 right; spins s = (+1, -1, -1, +1), s = +1 being a clockwise rotor, whose drag yaws the
body negative): rotor i is PX4's ``CA_ROTOR{i-1}``, at ``d`` times its unit position,
``KM = -s_i K_Q/K_T``. The servos are PX4's tilts 1-4 in the seed's order (21):
``s_phi2, s_phi4`` tilt about body x (direction 90, towards the right, which is the seed's
positive phi) and ``s_theta2, s_theta4`` about body y (direction 180, towards the back, the
seed's positive theta). Rotor 2 is tilt 3's and rotor 4 tilt 4's, both for yaw: PX4's
multicopter controllers ask for no sideways force, so the phi tilts have nothing PX4 could
allocate to them and stay centred.

The thrust model: aliv's motor is T = K_T PWM^2 with no offset (1), (3), and PX4's output u
maps PWM linearly from ``motor_pwm_min_us`` (u = 0) to ``motor_pwm_max_us`` (u = 1). With
``a = min / (max - min)``, T is proportional to ``(a + u)^2``, which is affine in ``t`` exactly
when ``f = 1 / (1 + 2 a)`` (1/3 for the ALIV3's 1000-2000 us): then
``T = T_idle + (T_max - T_idle) t``, with ``T_idle = K_T min^2`` the armed idle thrust.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from analysis.control.linear_model import linearize_hover
from analysis.model.airframe import ACTUATOR_NAMES, ALIV3, Airframe
from analysis.model.rotors import ROTOR_POSITIONS_PER_ARM, SPIN_DIRECTIONS

#: PX4 zeroes mix entries below this (``normalizeControlAllocationMatrix``)
SMALL_ENTRY = 1e-3
#: ``ActuatorEffectivenessTilts::updateTorqueSign``'s margin on the rotated position
TORQUE_SIGN_MARGIN_M = 0.01


class TiltControl(IntEnum):
    """``CA_SV_TLn_CT``: what a tilt servo is used for."""

    NONE = 0
    YAW = 1
    PITCH = 2
    YAW_AND_PITCH = 3


@dataclass(frozen=True)
class Px4Rotor:
    """One ``CA_ROTORn_*`` entry."""

    #: position relative to the centre of gravity, body FRD, m (``_PX``, ``_PY``, ``_PZ``)
    position_m: tuple[float, float, float]
    #: ``_KM``: drag torque per newton of thrust; positive for a counter-clockwise rotor
    moment_ratio_m: float
    #: ``_CT``: newtons per unit of PX4's normalised thrust
    thrust_coefficient_n: float
    #: ``_TILT``: 1-based index of the tilt servo that tilts this rotor, 0 for none
    tilt: int = 0


@dataclass(frozen=True)
class Px4Tilt:
    """One ``CA_SV_TLn_*`` entry, and the ALIV3 actuator it is."""

    actuator: str
    control: TiltControl
    #: ``_TD``: the direction the rotor tilts towards at the maximum angle, deg (0 front,
    #: 90 right)
    direction_deg: int
    #: ``_MINA``, ``_MAXA``: the tilt at servo command -1 and +1, deg
    min_angle_deg: float
    max_angle_deg: float

    @property
    def offset(self) -> float:
        """The command PX4 adds so that the rotor points up at zero control."""
        span = self.max_angle_deg - self.min_angle_deg
        return -1.0 - 2.0 * self.min_angle_deg / span if span > 0 else 0.0


@dataclass(frozen=True)
class Px4Geometry:
    """Everything PX4's allocator is told about the airframe."""

    rotors: tuple[Px4Rotor, ...]
    tilts: tuple[Px4Tilt, ...]
    #: ``THR_MDL_FAC``
    thrust_model_factor: float

    @property
    def actuator_names(self) -> tuple[str, ...]:
        """PX4's actuator order: motors (Motor1..) then servos (Servo1..)."""
        return ACTUATOR_NAMES[:len(self.rotors)] + tuple(t.actuator for t in self.tilts)

    @property
    def yaw_by_tilts(self) -> bool:
        return any(t.control in (TiltControl.YAW, TiltControl.YAW_AND_PITCH)
                   for t in self.tilts)


# --- the thrust model --------------------------------------------------------------------
def thrust_model_factor(airframe: Airframe = ALIV3) -> float:
    """``THR_MDL_FAC`` that makes the model's thrust affine in PX4's normalised thrust."""
    span = airframe.motor_pwm_max_us - airframe.motor_pwm_min_us
    return span / (span + 2.0 * airframe.motor_pwm_min_us)


def idle_thrust_n(airframe: Airframe = ALIV3) -> float:
    """One rotor's thrust at PX4's output 0 (armed, ``motor_pwm_min_us``)."""
    return airframe.thrust_per_pwm2_n_per_us2 * airframe.motor_pwm_min_us ** 2


def full_thrust_n(airframe: Airframe = ALIV3) -> float:
    """One rotor's thrust at PX4's output 1 (``motor_pwm_max_us``)."""
    return airframe.thrust_per_pwm2_n_per_us2 * airframe.motor_pwm_max_us ** 2


def hover_thrust_command(airframe: Airframe = ALIV3) -> float:
    """PX4's normalised thrust that hovers (``MPC_THR_HOVER``), from T = T_idle + (T_max -
    T_idle) t; below 0 the armed idle alone would lift the vehicle."""
    idle = idle_thrust_n(airframe)
    return (airframe.hover_thrust_per_rotor_n - idle) / (full_thrust_n(airframe) - idle)


def motor_output(thrust_command: float, factor: float) -> float:
    """PX4's output u for a normalised thrust t: the root of ``t = f u^2 + (1 - f) u``
    (``FunctionMotors::updateValues``)."""
    t = min(max(thrust_command, 0.0), 1.0)
    if factor <= 0.0:
        return t
    a = (1.0 - factor) / (2.0 * factor)
    return -a + float(np.sqrt(a * a + t / factor))


# --- the geometry ------------------------------------------------------------------------
def px4_geometry(airframe: Airframe = ALIV3) -> Px4Geometry:
    """The ALIV3's rotors and servos as PX4's ``CA_*`` parameters describe them."""
    factor = thrust_model_factor(airframe)
    ct = full_thrust_n(airframe) - idle_thrust_n(airframe)
    tilt_of_rotor = {1: 3, 3: 4}  # rotor 2 (index 1) tilts on tilt 3, rotor 4 on tilt 4
    rotors = tuple(
        Px4Rotor(position_m=tuple(float(v) for v in ROTOR_POSITIONS_PER_ARM[i] * airframe.arm_m),
                 moment_ratio_m=float(-SPIN_DIRECTIONS[i] * airframe.torque_per_thrust_m),
                 thrust_coefficient_n=ct, tilt=tilt_of_rotor.get(i, 0))
        for i in range(4))
    half_range_us = (airframe.servo_pwm_max_us - airframe.servo_pwm_min_us) / 2.0
    angle = float(np.degrees(airframe.servo_gain_rad_per_us * half_range_us))
    tilts = (
        Px4Tilt("s_phi2", TiltControl.NONE, 90, -angle, angle),
        Px4Tilt("s_phi4", TiltControl.NONE, 90, -angle, angle),
        Px4Tilt("s_theta2", TiltControl.YAW, 180, -angle, angle),
        Px4Tilt("s_theta4", TiltControl.YAW, 180, -angle, angle),
    )
    return Px4Geometry(rotors, tilts, factor)


def effectiveness_matrix(geometry: Px4Geometry) -> np.ndarray:
    """PX4's 6 x n effectiveness [torque; thrust] per actuator, in PX4's actuator order."""
    n_rotors = len(geometry.rotors)
    e = np.zeros((6, n_rotors + len(geometry.tilts)))
    axis = np.array([0.0, 0.0, -1.0])
    for i, rotor in enumerate(geometry.rotors):
        ct, km = rotor.thrust_coefficient_n, rotor.moment_ratio_m
        e[0:3, i] = ct * np.cross(rotor.position_m, axis) - ct * km * axis
        e[3:6, i] = ct * axis
        if geometry.yaw_by_tilts:
            e[2, i] = 0.0
    for rotor in geometry.rotors:
        if rotor.tilt == 0 or rotor.tilt > len(geometry.tilts):
            continue
        tilt = geometry.tilts[rotor.tilt - 1]
        column = n_rotors + rotor.tilt - 1
        if tilt.control in (TiltControl.YAW, TiltControl.YAW_AND_PITCH):
            turn = -np.radians(tilt.direction_deg)
            rotated_y = (np.sin(turn) * rotor.position_m[0] + np.cos(turn) * rotor.position_m[1])
            if rotated_y < -TORQUE_SIGN_MARGIN_M:
                e[2, column] = 1.0
            elif rotated_y > TORQUE_SIGN_MARGIN_M:
                e[2, column] = -1.0
        if tilt.control in (TiltControl.PITCH, TiltControl.YAW_AND_PITCH):
            forwards = tilt.direction_deg < 90 or tilt.direction_deg > 270
            e[1, column] = -1.0 if forwards else 1.0
    return e


def allocation_matrix(geometry: Px4Geometry) -> np.ndarray:
    """PX4's normalised mix (n x 6): actuator commands per unit of PX4's normalised torque
    (roll, pitch, yaw) and thrust (x, y, z)."""
    e = effectiveness_matrix(geometry)
    mix = np.linalg.pinv(e)
    scale = np.ones(6)
    roll_pitch = []
    for axis in (0, 1):
        column = mix[:, axis]
        nonzero = int(np.count_nonzero(np.abs(column) > SMALL_ENTRY))
        roll_pitch.append(np.sqrt(column @ column / (nonzero / 2.0)) if nonzero else 1.0)
    scale[0] = scale[1] = max(roll_pitch)
    scale[2] = mix[:, 2].max()
    thrust_norms = np.linalg.norm(mix[:, 3:6], axis=1)
    if np.any(thrust_norms > 0):
        scale[3:6] = thrust_norms.sum() / np.count_nonzero(thrust_norms > np.finfo(float).eps)
    mix = mix / np.where(scale > np.finfo(float).eps, scale, 1.0)
    mix[np.abs(mix) < SMALL_ENTRY] = 0.0
    return mix


# --- what PX4's commands do on the model ---------------------------------------------------
def pwm_per_command(airframe: Airframe = ALIV3, geometry: Px4Geometry | None = None
                    ) -> np.ndarray:
    """d(PWM)/d(command) at hover for each actuator in PX4's order: a motor's per unit of
    normalised thrust (through ``THR_MDL_FAC``), a servo's per unit of its -1..1 command."""
    geometry = geometry or px4_geometry(airframe)
    span = airframe.motor_pwm_max_us - airframe.motor_pwm_min_us
    f = geometry.thrust_model_factor
    u0 = motor_output(hover_thrust_command(airframe), f)
    motor = span / (2.0 * f * u0 + 1.0 - f)  # dPWM/du * du/dt, dt/du = 2 f u + 1 - f
    half_range = (airframe.servo_pwm_max_us - airframe.servo_pwm_min_us) / 2.0
    return np.array([motor] * len(geometry.rotors) + [half_range] * len(geometry.tilts))


def rate_response(airframe: Airframe = ALIV3) -> np.ndarray:
    """3 x 3: the body angular acceleration (rad/s^2, p q r) per unit of PX4's normalised
    roll, pitch and yaw torque, at hover on the model (steady-state actuators): the
    diagonal is each rate loop's plant gain, the rest the coupling PX4 does not know of."""
    geometry = px4_geometry(airframe)
    model = linearize_hover(airframe)
    order = [ACTUATOR_NAMES.index(name) for name in geometry.actuator_names]
    per_command = model.B[0:3][:, order] * pwm_per_command(airframe, geometry)
    return per_command @ allocation_matrix(geometry)[:, 0:3]
