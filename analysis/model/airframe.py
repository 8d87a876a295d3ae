"""Airframe parameters of a tilt-quadrotor, with the ALIV3 values as defaults.

Every physical constant the model needs lives in one frozen dataclass, :class:`Airframe`.
Units are in the field names. The defaults are the ALIV3 values of the seed (Table 1) and
those derived from its input matrix (23) in SCIENCE.md; the time constants are not in the seed
and are our assumptions (marked so below).

A user describes another airframe by a mapping (a TOML file, read by
``aliv.airframe_file``) whose keys are the field names. Every key of
:data:`REQUIRED_KEYS` must be given (silently inheriting ALIV3's mass for another vehicle
would be wrong); the products of inertia, gravity, the output mapping, the IMU's position and
the linear drag have defaults (:data:`OPTIONAL_KEYS`: the drag's is per unit mass, so it
scales with the vehicle it is given to). A missing or unknown key, a value of the wrong type
or a non-physical value is refused with :class:`AirframeError`, whose message names the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

GRAVITY_M_S2 = 9.81

#: Actuator names in the seed's input order (21): four motors, then the servos tilting rotor 2
#: and rotor 4 about body x (phi) and body y (theta).
ACTUATOR_NAMES: tuple[str, ...] = (
    "m1", "m2", "m3", "m4", "s_phi2", "s_phi4", "s_theta2", "s_theta4",
)
#: The modified PX4's output order (SCIENCE.md): servo1..servo8 carry these actuators.
DEFAULT_OUTPUT_MAPPING: tuple[str, ...] = ACTUATOR_NAMES


class AirframeError(ValueError):
    """An airframe description that cannot be used; the message names the offending key."""


@dataclass(frozen=True)
class Airframe:
    """Physical parameters of the tilt-quadrotor (ALIV3 by default).

    Rotor geometry (SCIENCE.md): rotor 1 front, 2 left, 3 back, 4 right, each at ``arm_m`` from
    the centre of gravity; rotors 1 and 4 spin one way, 2 and 3 the other; only rotors 2 and 4
    tilt, about body x (phi) and body y (theta).
    """

    mass_kg: float = 1.903  # Table 1 text: "weighs 1903 g"
    ixx_kg_m2: float = 0.0367  # Table 1
    iyy_kg_m2: float = 0.0262  # Table 1
    izz_kg_m2: float = 0.0504  # Table 1
    ixy_kg_m2: float = 0.0
    ixz_kg_m2: float = 0.0
    iyz_kg_m2: float = 0.0
    arm_m: float = 0.32  # d, from rows 1 and 3 of (23)
    #: K_T K^2 of (1) and (3): thrust T = K_T (K PWM)^2, PWM in microseconds, no offset.
    thrust_per_pwm2_n_per_us2: float = 3.10e-6
    #: K_Q / K_T of (3)-(4): rotor drag torque per newton of thrust.
    torque_per_thrust_m: float = 0.032
    #: K_s of (2): servo angle per microsecond of PWM away from the centre.
    servo_gain_rad_per_us: float = 2.04e-3
    servo_centre_us: float = 1500.0
    #: Assumption (the seed gives none): first-order motor time constant tau of (1).
    motor_time_constant_s: float = 0.03
    #: Assumption (the seed gives none): first-order servo time constant tau of (2).
    servo_time_constant_s: float = 0.06
    motor_pwm_min_us: float = 1000.0
    motor_pwm_max_us: float = 2000.0
    servo_pwm_min_us: float = 1000.0
    servo_pwm_max_us: float = 2000.0
    #: Which actuator each autopilot output (servo1, servo2, ...) drives.
    output_mapping: tuple[str, ...] = field(default=DEFAULT_OUTPUT_MAPPING)
    gravity_m_s2: float = GRAVITY_M_S2
    #: r of (17): the IMU's position from the centre of gravity, body FRD, m (named after
    #: PX4's EKF2_IMU_POS_X/Y/Z, which say the same). The seed gives no r although (17) has
    #: it; ALIV3's Pixhawk sits on the centre plate, at the centre of gravity, so 0.
    imu_position_x_m: float = 0.0
    imu_position_y_m: float = 0.0
    imu_position_z_m: float = 0.0
    #: Assumption (the seed has no drag): linear drag along body x and y, as a specific force
    #: per m/s of airspeed at hover, 1/s: F_xy = -m k v_xy (still air: v is the body
    #: velocity). It is the rotors' momentum (induced) drag, air crossing the discs losing its
    #: in-plane momentum: proportional to the airspeed and to the mass flow through the discs
    #: (the plant scales it with the rotors' speed, ``plant.plant_wrench``). 0.15 1/s is PX4's
    #: default EKF2_MCOEF (src/modules/ekf2/params_drag.yaml, range 0-1), the coefficient
    #: EKF2 predicts this drag with on a multirotor it is not told better of: on ALIV3 it is
    #: 0.29 N per m/s. The quadratic body drag is left out: at PX4's default ballistic
    #: coefficient (EKF2_BCOEF_X/Y, 100 kg/m^2) it is 0.006 m/s^2 at 1 m/s, 4 % of this.
    linear_drag_xy_per_s: float = 0.15
    #: Linear drag along body z (the rotor axis), 1/s. The momentum drag acts in the rotor
    #: plane only (PX4 models x and y alone); along the axis the thrust's change with the
    #: climb rate is a change of (3), which the seed writes without it: 0 by default.
    linear_drag_z_per_s: float = 0.0

    def __post_init__(self) -> None:
        validate_airframe(self)

    # --- derived quantities -------------------------------------------------------------
    @property
    def inertia_kg_m2(self) -> np.ndarray:
        """The 3x3 inertia tensor about the centre of gravity, body axes."""
        return np.array(
            [
                [self.ixx_kg_m2, -self.ixy_kg_m2, -self.ixz_kg_m2],
                [-self.ixy_kg_m2, self.iyy_kg_m2, -self.iyz_kg_m2],
                [-self.ixz_kg_m2, -self.iyz_kg_m2, self.izz_kg_m2],
            ]
        )

    @property
    def hover_thrust_per_rotor_n(self) -> float:
        """T0 = m g / 4."""
        return self.mass_kg * self.gravity_m_s2 / 4.0

    @property
    def hover_pwm_us(self) -> float:
        """Motor PWM that holds hover with untilted rotors: T0 = K_T K^2 PWM0^2."""
        return math.sqrt(self.hover_thrust_per_rotor_n / self.thrust_per_pwm2_n_per_us2)

    @property
    def trim_pwm_us(self) -> np.ndarray:
        """Hover trim in the seed's input order: motors at hover PWM, servos at their centre."""
        return np.array([self.hover_pwm_us] * 4 + [self.servo_centre_us] * 4)

    @property
    def pwm_min_us(self) -> np.ndarray:
        return np.array([self.motor_pwm_min_us] * 4 + [self.servo_pwm_min_us] * 4)

    @property
    def pwm_max_us(self) -> np.ndarray:
        return np.array([self.motor_pwm_max_us] * 4 + [self.servo_pwm_max_us] * 4)

    @property
    def imu_position_m(self) -> np.ndarray:
        """r of (17): the IMU from the centre of gravity, body FRD, m."""
        return np.array([self.imu_position_x_m, self.imu_position_y_m, self.imu_position_z_m])

    @property
    def drag_n_s_per_m(self) -> np.ndarray:
        """The linear drag coefficients along body x, y and z at hover, N per m/s (F = -c V)."""
        k = np.array([self.linear_drag_xy_per_s, self.linear_drag_xy_per_s,
                      self.linear_drag_z_per_s])
        return self.mass_kg * k

    @property
    def output_to_actuator(self) -> np.ndarray:
        """Index array: ``actuators = outputs[output_to_actuator]`` (seed order from outputs)."""
        return np.array([self.output_mapping.index(name) for name in ACTUATOR_NAMES])

    def as_array(self) -> np.ndarray:
        """The parameters packed for the numba kernels (indices in :mod:`analysis.model.state`)."""
        from analysis.model import state as layout

        packed = np.zeros(layout.N_PARAMS)
        packed[layout.P_MASS] = self.mass_kg
        packed[layout.P_INERTIA : layout.P_INERTIA + 9] = self.inertia_kg_m2.ravel()
        packed[layout.P_INERTIA_INV : layout.P_INERTIA_INV + 9] = np.linalg.inv(
            self.inertia_kg_m2
        ).ravel()
        packed[layout.P_ARM] = self.arm_m
        packed[layout.P_KT] = self.thrust_per_pwm2_n_per_us2
        packed[layout.P_KQ_KT] = self.torque_per_thrust_m
        packed[layout.P_KS] = self.servo_gain_rad_per_us
        packed[layout.P_SERVO_CENTRE] = self.servo_centre_us
        packed[layout.P_TAU_MOTOR] = self.motor_time_constant_s
        packed[layout.P_TAU_SERVO] = self.servo_time_constant_s
        packed[layout.P_PWM_MIN : layout.P_PWM_MIN + 8] = self.pwm_min_us
        packed[layout.P_PWM_MAX : layout.P_PWM_MAX + 8] = self.pwm_max_us
        packed[layout.P_GRAVITY] = self.gravity_m_s2
        packed[layout.P_IMU_POS : layout.P_IMU_POS + 3] = self.imu_position_m
        packed[layout.P_DRAG : layout.P_DRAG + 3] = self.drag_n_s_per_m
        return packed


_POSITIVE_KEYS = (
    "mass_kg", "arm_m", "thrust_per_pwm2_n_per_us2", "servo_gain_rad_per_us",
    "motor_time_constant_s", "servo_time_constant_s", "gravity_m_s2",
    "ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2",
)


def validate_airframe(frame: Airframe) -> None:
    """Raise :class:`AirframeError` naming the first key whose value is not usable."""
    for f in fields(frame):
        value = getattr(frame, f.name)
        if f.name == "output_mapping":
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise AirframeError(f"{f.name}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise AirframeError(f"{f.name}: must be finite, got {value!r}")
    for key in _POSITIVE_KEYS:
        if getattr(frame, key) <= 0:
            raise AirframeError(f"{key}: must be positive, got {getattr(frame, key)!r}")
    for key in ("linear_drag_xy_per_s", "linear_drag_z_per_s"):
        if getattr(frame, key) < 0:  # a negative drag would push the vehicle along
            raise AirframeError(f"{key}: must not be negative, got {getattr(frame, key)!r}")
    if frame.torque_per_thrust_m < 0:
        raise AirframeError(f"torque_per_thrust_m: must not be negative, got "
                            f"{frame.torque_per_thrust_m!r}")
    eig = np.linalg.eigvalsh(frame.inertia_kg_m2)
    if eig.min() <= 0:
        raise AirframeError(
            "ixx_kg_m2..iyz_kg_m2: the inertia tensor is not positive definite "
            f"(eigenvalues {', '.join(f'{e:.4g}' for e in eig)})"
        )
    for prefix in ("motor", "servo"):
        lo, hi = getattr(frame, f"{prefix}_pwm_min_us"), getattr(frame, f"{prefix}_pwm_max_us")
        if lo <= 0:
            raise AirframeError(f"{prefix}_pwm_min_us: must be positive, got {lo!r}")
        if lo >= hi:
            raise AirframeError(
                f"{prefix}_pwm_min_us: must be below {prefix}_pwm_max_us ({lo!r} >= {hi!r})"
            )
    if not frame.servo_pwm_min_us < frame.servo_centre_us < frame.servo_pwm_max_us:
        raise AirframeError(
            f"servo_centre_us: must lie between servo_pwm_min_us and servo_pwm_max_us, "
            f"got {frame.servo_centre_us!r}"
        )
    hover = frame.hover_pwm_us
    if not frame.motor_pwm_min_us < hover < frame.motor_pwm_max_us:
        raise AirframeError(
            f"thrust_per_pwm2_n_per_us2: hover needs {hover:.0f} us per motor, outside "
            f"motor_pwm_min_us..motor_pwm_max_us; the vehicle cannot hover"
        )
    mapping = frame.output_mapping
    if sorted(mapping) != sorted(ACTUATOR_NAMES):
        raise AirframeError(
            "output_mapping: must list each of " + ", ".join(ACTUATOR_NAMES) + " exactly once"
        )


ALIV3 = Airframe()

#: Keys an airframe description may leave out, taking ALIV3's value: zero products of inertia,
#: standard gravity, the seed's output order, the IMU at the centre of gravity and PX4's
#: default rotor drag per unit mass (mass-independent, so right for another vehicle too).
OPTIONAL_KEYS: tuple[str, ...] = (
    "ixy_kg_m2", "ixz_kg_m2", "iyz_kg_m2", "gravity_m_s2", "output_mapping",
    "imu_position_x_m", "imu_position_y_m", "imu_position_z_m",
    "linear_drag_xy_per_s", "linear_drag_z_per_s",
)
#: Keys an airframe description must give; the others have defaults.
REQUIRED_KEYS: tuple[str, ...] = tuple(
    f.name for f in fields(Airframe) if f.name not in OPTIONAL_KEYS
)


def airframe_from_mapping(table: dict[str, Any], source: str = "airframe") -> Airframe:
    """Build an :class:`Airframe` from a mapping of field names to values.

    ``source`` names the description in error messages (a file name, say).
    """
    known = {f.name for f in fields(Airframe)}
    for key in REQUIRED_KEYS:
        if key not in table:
            raise AirframeError(f"{source}: missing key {key!r}")
    changes: dict[str, Any] = {}
    for key, value in table.items():
        if key not in known:
            raise AirframeError(f"{source}: unknown key {key!r}")
        if key == "output_mapping":
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise AirframeError("output_mapping: expected a list of actuator names")
            value = tuple(value)
        elif isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        changes[key] = value
    try:
        return replace(ALIV3, **changes)
    except AirframeError as exc:
        raise AirframeError(f"{source}: {exc}") from None


def airframe_to_mapping(frame: Airframe) -> dict[str, Any]:
    """The inverse of :func:`airframe_from_mapping` (for writing a template file)."""
    return {f.name: (list(v) if isinstance(v := getattr(frame, f.name), tuple) else v)
            for f in fields(frame)}
