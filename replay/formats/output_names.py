"""When actuator_outputs' named columns (m1 .. s_theta4) are filled from the raw channels.

The ALIV3's modified PX4 puts the four motors on outputs 1-4 and the four tilt servos on
5-8 (the airframe's ``output_mapping`` says which is which). A log names its outputs that way
only if it can be an ALIV3's; otherwise the named columns stay NaN and servo1..16 carry the
channels (a warning says so), because "m1" on a hexacopter's or a plane's output is wrong:

* PX4 ULog: outputs 1-4 are motors (``PWM_MAIN_FUNC1..4`` in 101..108) and 5-8 servos
  (``PWM_MAIN_FUNC5..8`` in 201..208). Logs without output functions (PX4 before 1.13) are
  not the ALIV3's.
* MAVLink (tlog, MCAP): the HEARTBEAT is PX4's and a quadrotor's (what the ALIV3 and our
  simulated vehicle send), or there is none (then as the live ground station does: named).

``ReadOptions.name_outputs`` = "always" / "never" overrides the rule.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from analysis.model.airframe import ACTUATOR_NAMES
from flightdata.mavlink.dialect import mavlink

_MOTOR_FUNCTIONS = range(101, 109)
_SERVO_FUNCTIONS = range(201, 209)


def ulog_can_be_aliv3(parameters: Mapping[str, float]) -> tuple[bool, str]:
    """(could be, why) from PX4's output function parameters."""
    funcs = [parameters.get(f"PWM_MAIN_FUNC{i}") for i in range(1, 9)]
    if any(f is None for f in funcs):
        return False, "the log has no PWM_MAIN_FUNC1..8 (output functions unknown)"
    motors = all(int(f) in _MOTOR_FUNCTIONS for f in funcs[:4])
    servos = all(int(f) in _SERVO_FUNCTIONS for f in funcs[4:])
    if motors and servos:
        return True, "outputs 1-4 are motors and 5-8 servos, as on the ALIV3"
    text = ", ".join(str(int(f)) for f in funcs)
    return False, f"PWM_MAIN_FUNC1..8 = {text}: not the ALIV3's 4 motors + 4 servos"


def mavlink_can_be_aliv3(autopilot: int | None, vehicle_type: int | None) -> tuple[bool, str]:
    """(could be, why) from the vehicle's HEARTBEAT (None: no heartbeat heard)."""
    if autopilot is None:
        return True, "no vehicle heartbeat: named as the live ground station does"
    if autopilot == mavlink.MAV_AUTOPILOT_PX4 and vehicle_type == mavlink.MAV_TYPE_QUADROTOR:
        return True, "a PX4 quadrotor, as the ALIV3 reports itself"
    return False, (f"the vehicle is {enum_name('MAV_AUTOPILOT', autopilot)} "
                   f"{enum_name('MAV_TYPE', vehicle_type)}, not an ALIV3")


def decide(option: str, could_be: bool) -> bool:
    return option == "always" or (option == "auto" and could_be)


def apply_names(tab: dict[str, np.ndarray], mapping: tuple[str, ...], named: bool) -> None:
    """Fill (or blank) the named columns of an actuator_outputs table in place, from the
    channels of port / instance 0 (as the live decoder does)."""
    port0 = tab["port"] == 0
    for name in ACTUATOR_NAMES:
        values = np.full(len(port0), np.nan)
        if named:
            channel = tab[f"servo{mapping.index(name) + 1}"]
            values[port0] = channel[port0]
        tab[name] = values


def enum_name(enum: str, value: int | None) -> str:
    """A MAVLink enum value's name without its prefix (``MAV_TYPE`` 2 -> ``QUADROTOR``)."""
    if value is None:
        return "unknown"
    entry = mavlink.enums.get(enum, {}).get(int(value))
    if entry is None or entry.name.endswith("_ENUM_END"):
        return str(int(value))
    return entry.name.removeprefix(enum + "_")
