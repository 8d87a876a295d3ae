"""What each flight test flies: the seed's manoeuvres, as a real PX4 can be asked to fly them.

Every test starts from a hover at the test altitude above the take-off point and measures a
window of ``duration_s`` from the manoeuvre's start, with the references of the matching
``aliv scenario`` (:data:`analysis.simulation.scenarios.SCENARIOS`: the same steps at the
same times), so that both print the same figures.

How PX4 is asked (its offboard interface, ``mavlink_receiver.cpp``):

- ``position``: SET_POSITION_TARGET_LOCAL_NED, position and yaw. PX4's position controller
  flies to it, as it would for any multicopter: a step in x tilts the core (PX4 has no
  setpoint for the ALIV3's sideways force).
- ``attitude``: SET_ATTITUDE_TARGET, an attitude and a collective thrust. The altitude is
  then held by the test itself (``offboard.AltitudeHold``), as the seed's pilot held it in
  4.2; the position drifts while the core is tilted, so an attitude step is held for a
  shorter window than the scenario's 6 s (a 5 deg roll accelerates the vehicle sideways at
  0.86 m/s^2) and the vehicle is levelled and stopped after it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from analysis.simulation.scenarios import SCENARIOS, SIGNALS, Step


class Guidance(StrEnum):
    POSITION = "position"
    ATTITUDE = "attitude"


@dataclass(frozen=True)
class Manoeuvre:
    name: str
    description: str
    guidance: Guidance
    #: the measured window, from the manoeuvre's start, s (vehicle time)
    duration_s: float
    steps: tuple[Step, ...] = ()
    #: the ``aliv scenario`` it is the flight test of (None: none, as for the hover)
    scenario: str | None = None

    def reference(self, t_s: float) -> dict[str, float]:
        """The reference at ``t_s`` into the manoeuvre, as offsets from the start, in SI
        (roll, pitch, yaw in rad; x, y, z in m, NED): only the signals that step."""
        out: dict[str, float] = {}
        for step in self.steps:
            if t_s >= step.time_s:
                _, scale = SIGNALS[step.signal]
                out[step.signal] = out.get(step.signal, 0.0) + step.size / scale
        return out

    @property
    def moves(self) -> bool:
        """Whether the manoeuvre moves the position reference, or tilts the core (which
        moves the vehicle)."""
        return any(step.signal in POSITION_SIGNALS + TILT_SIGNALS for step in self.steps)

    @property
    def tilts(self) -> bool:
        """Whether the manoeuvre tilts the core (a roll or pitch step)."""
        return any(step.signal in TILT_SIGNALS for step in self.steps)

    def stop_reference(self, t_s: float) -> dict[str, float]:
        """After an attitude manoeuvre, ``t_s`` into the stop: the tilt mirrored in sign and
        time, ``-tilt(duration - t)``, which takes back the sideways speed the tilt gave (an
        equal and opposite impulse), then level; the yaw stays where the manoeuvre left it."""
        out = {name: value for name, value in self.reference(self.duration_s).items()
               if name not in TILT_SIGNALS}
        if t_s < self.duration_s:
            for name, value in self.reference(self.duration_s - t_s).items():
                if name in TILT_SIGNALS:
                    out[name] = -value
        return out

    def reference_series(self, t_s: np.ndarray, signal: str) -> np.ndarray:
        """The reference of ``signal`` over ``t_s``, in the signal's reported unit."""
        r = np.zeros_like(t_s, dtype=float)
        for step in self.steps:
            if step.signal == signal:
                r += np.where(t_s >= step.time_s, step.size, 0.0)
        return r


TILT_SIGNALS = ("roll_deg", "pitch_deg")
POSITION_SIGNALS = ("x_m", "y_m", "z_m")


def _from_scenario(name: str, guidance: Guidance, duration_s: float | None = None,
                   description: str | None = None) -> Manoeuvre:
    s = SCENARIOS[name]
    return Manoeuvre(name, description or s.description, guidance,
                     duration_s if duration_s is not None else s.duration_s, s.steps, name)


#: the attitude steps are held this long on PX4 (see the module doc): the seed's figures
#: settle in about a second, and the done-when of the PX4 issue asks for 3 s
ATTITUDE_STEP_WINDOW_S = 4.0
HOVER_S = 60.0

MANOEUVRES: dict[str, Manoeuvre] = {
    m.name: m
    for m in (
        Manoeuvre("hover", f"hold {HOVER_S:g} s at the test altitude in position control",
                  Guidance.POSITION, HOVER_S),
        _from_scenario("att-step-roll", Guidance.ATTITUDE, ATTITUDE_STEP_WINDOW_S,
                       "5 degree roll step (offboard attitude, altitude held by the test)"),
        _from_scenario("att-step-pitch", Guidance.ATTITUDE, ATTITUDE_STEP_WINDOW_S,
                       "5 degree pitch step (offboard attitude, altitude held by the test)"),
        _from_scenario("yaw-90", Guidance.ATTITUDE),
        _from_scenario("yaw-360", Guidance.ATTITUDE),
        _from_scenario("alt-step", Guidance.POSITION),
        _from_scenario("x-step", Guidance.POSITION,
                       description="1 m step in x (offboard position: PX4 tilts the core)"),
    )
}


def manoeuvre(name: str) -> Manoeuvre:
    """The manoeuvre called ``name``, or ValueError naming the known ones."""
    try:
        return MANOEUVRES[name]
    except KeyError:
        raise ValueError(f"--scenario {name!r}: one of {', '.join(MANOEUVRES)}") from None

