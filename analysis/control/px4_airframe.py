"""The PX4 parameters that fly an airframe on PX4's stock multicopter controllers.

:func:`px4_airframe_parameters` gathers, from the airframe model, every value an ALIV3 PX4
airframe sets: the control allocator's geometry and tilt servos
(:mod:`analysis.control.px4_allocation`), the output functions in the airframe's output order,
the thrust model and hover thrust, and the rate and attitude gains
(:mod:`analysis.control.px4_gains`). A PX4 airframe script, a QGroundControl parameter file
or a test reads the same list; ``aliv.px4_airframe_file`` writes the script.

Output functions (``src/lib/mixer_module/output_functions.yaml``): Motor1..12 are 101..112 and
Servo1..15 are 201..215; PX4's Motor n is ``CA_ROTOR{n-1}``, its Servo n the n-th servo the
allocator adds, here tilt n (``CA_SV_TL{n-1}``). PX4 SITL's ``pwm_out_sim`` reads the
functions from ``PWM_MAIN_FUNCn``, a HITL board from ``HIL_ACT_FUNCn`` (``PWMSim.hpp``).
HITL also needs what PX4's own HITL quadrotor (``1001_rc_quad_x.hil``) sets: ``SYS_HITL`` 1
and the circuit breakers for a board without a battery or a safety switch.
"""

from __future__ import annotations

from dataclasses import dataclass

from analysis.control.px4_allocation import (
    Px4Geometry,
    hover_thrust_command,
    idle_thrust_n,
    px4_geometry,
)
from analysis.control.px4_gains import AXES, RateAxisDesign, design_px4_gains
from analysis.model.airframe import ACTUATOR_NAMES, ALIV3, Airframe

MOTOR_FUNCTION_1 = 101
SERVO_FUNCTION_1 = 201
#: MPC_THR_HOVER's range (mc_pos_control's module.yaml)
HOVER_THRUST_RANGE = (0.1, 0.8)
#: PX4's circuit breakers for a HITL board on a bench: no battery, no safety switch
HITL_BREAKERS = {"CBRK_SUPPLY_CHK": 894281, "CBRK_IO_SAFETY": 22027}


@dataclass(frozen=True)
class Px4Parameter:
    name: str
    value: float | int
    #: why it has this value (a comment in the script)
    why: str = ""
    #: ``param set`` rather than ``param set-default`` (what PX4 must hold at every boot)
    forced: bool = False

    @property
    def text(self) -> str:
        if isinstance(self.value, int):
            return str(self.value)
        return f"{self.value:.6g}"


@dataclass(frozen=True)
class Px4Airframe:
    """Everything a PX4 airframe for ``airframe`` says, in the order a script says it."""

    airframe: Airframe
    hitl: bool
    geometry: Px4Geometry
    gains: dict[str, RateAxisDesign]
    sections: tuple[tuple[str, tuple[Px4Parameter, ...]], ...]

    @property
    def parameters(self) -> tuple[Px4Parameter, ...]:
        return tuple(p for _, params in self.sections for p in params)

    def values(self) -> dict[str, float | int]:
        return {p.name: p.value for p in self.parameters}

    def output_functions(self) -> list[tuple[int, str, int]]:
        """(output number, actuator, function) in the airframe's output order."""
        return [(n + 1, actuator, output_function(actuator))
                for n, actuator in enumerate(self.airframe.output_mapping)]


def output_function(actuator: str) -> int:
    """PX4's output function of an ALIV3 actuator: m1..m4 are Motor1..4, the servos
    Servo1..4 in the seed's order (21)."""
    index = ACTUATOR_NAMES.index(actuator)
    return MOTOR_FUNCTION_1 + index if index < 4 else SERVO_FUNCTION_1 + index - 4


def px4_airframe(airframe: Airframe = ALIV3, hitl: bool = False) -> Px4Airframe:
    """The PX4 airframe of ``airframe``; ``hitl`` for a board with ``SYS_HITL`` 1 (its outputs
    through ``HIL_ACT_FUNCn``), otherwise for PX4 SITL (``PWM_MAIN_FUNCn``).

    Raises ValueError naming the airframe key when PX4 could not fly it (a hover thrust outside
    ``MPC_THR_HOVER``'s range, a rate loop without margins)."""
    geometry = px4_geometry(airframe)
    hover = hover_thrust_command(airframe)
    low, high = HOVER_THRUST_RANGE
    if not low <= hover <= high:
        raise ValueError(
            f"thrust_per_pwm2_n_per_us2: hover needs PX4 thrust {hover:.3f} (idle "
            f"{idle_thrust_n(airframe):.2f} N of {airframe.hover_thrust_per_rotor_n:.2f} N per "
            f"rotor), outside MPC_THR_HOVER's {low}..{high}")
    gains = design_px4_gains(airframe)
    sections = (
        ("Control allocation: Multirotor with Tilt (ActuatorEffectivenessMCTilt)",
         (Px4Parameter("CA_AIRFRAME", 8, "Multirotor with Tilt"),) + _rotor_parameters(geometry)),
        ("Tilt servos: PX4 tilts 1-4 are s_phi2, s_phi4, s_theta2, s_theta4; the theta tilts "
         "yaw the vehicle, the phi tilts have no PX4 setpoint and stay centred",
         _tilt_parameters(geometry)),
        ("Thrust: T = K_T PWM^2 is affine in PX4's thrust with this THR_MDL_FAC",
         (Px4Parameter("THR_MDL_FAC", round(geometry.thrust_model_factor, 4),
                       "1 / (1 + 2 min / (max - min)) of the motor PWM range"),
          Px4Parameter("MPC_THR_HOVER", round(hover, 4),
                       f"(m g / 4 - idle {idle_thrust_n(airframe):.2f} N) / (full - idle)"))),
        ("Rate and attitude gains from the model's inertia and actuator lags "
         "(analysis/control/px4_gains.py)", _gain_parameters(gains)),
        ("Outputs in the airframe's order (output_mapping)", _output_parameters(airframe, hitl)),
    )
    if hitl:
        sections += (("HITL: the board takes its sensors from aliv hil (PX4's 1001_rc_quad_x.hil)",
                      (Px4Parameter("SYS_HITL", 1, "HITL on the next boot", forced=True),)
                      + tuple(Px4Parameter(name, value, "no battery or safety switch on a bench")
                              for name, value in HITL_BREAKERS.items())),)
    return Px4Airframe(airframe, hitl, geometry, gains, sections)


def _rotor_parameters(geometry: Px4Geometry) -> tuple[Px4Parameter, ...]:
    out = [Px4Parameter("CA_ROTOR_COUNT", len(geometry.rotors))]
    names = ("front", "left", "back", "right")
    for n, rotor in enumerate(geometry.rotors):
        spin = "counter-clockwise" if rotor.moment_ratio_m > 0 else "clockwise"
        out += [Px4Parameter(f"CA_ROTOR{n}_PX", round(rotor.position_m[0], 4),
                             f"rotor {n + 1}, {names[n] if n < 4 else ''}"),
                Px4Parameter(f"CA_ROTOR{n}_PY", round(rotor.position_m[1], 4)),
                Px4Parameter(f"CA_ROTOR{n}_KM", round(rotor.moment_ratio_m, 4), spin),
                Px4Parameter(f"CA_ROTOR{n}_CT", round(rotor.thrust_coefficient_n, 4),
                             "N per unit of PX4's thrust (full - idle)")]
        if rotor.tilt:
            out.append(Px4Parameter(f"CA_ROTOR{n}_TILT", rotor.tilt, f"tilted by tilt "
                                    f"{rotor.tilt} ({geometry.tilts[rotor.tilt - 1].actuator})"))
    return tuple(out)


def _tilt_parameters(geometry: Px4Geometry) -> tuple[Px4Parameter, ...]:
    out = [Px4Parameter("CA_SV_TL_COUNT", len(geometry.tilts))]
    for n, tilt in enumerate(geometry.tilts):
        out += [Px4Parameter(f"CA_SV_TL{n}_CT", int(tilt.control),
                             f"{tilt.actuator}: {tilt.control.name.lower().replace('_', ' ')}"),
                Px4Parameter(f"CA_SV_TL{n}_TD", tilt.direction_deg,
                             "towards the right" if tilt.direction_deg == 90 else
                             "towards the back"),
                Px4Parameter(f"CA_SV_TL{n}_MINA", round(tilt.min_angle_deg, 2)),
                Px4Parameter(f"CA_SV_TL{n}_MAXA", round(tilt.max_angle_deg, 2),
                             "servo_gain_rad_per_us x half the servo PWM range")]
    return tuple(out)


def _gain_parameters(gains: dict[str, RateAxisDesign]) -> tuple[Px4Parameter, ...]:
    out = []
    for axis in AXES:
        design = gains[axis]
        why = (f"crossover {design.crossover_rad_s:.1f} rad/s, phase margin "
               f"{design.phase_margin_deg:.0f} deg")
        for k, (name, value) in enumerate(design.parameters().items()):
            out.append(Px4Parameter(name, round(float(value), 4), why if k == 0 else ""))
    return tuple(out)


def _output_parameters(airframe: Airframe, hitl: bool) -> tuple[Px4Parameter, ...]:
    prefix = "HIL_ACT_FUNC" if hitl else "PWM_MAIN_FUNC"
    return tuple(Px4Parameter(f"{prefix}{n + 1}", output_function(actuator), actuator)
                 for n, actuator in enumerate(airframe.output_mapping))
