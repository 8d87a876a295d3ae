"""``aliv sim --scenario``: an onboard pilot that flies the seed's scenarios by itself.

Once the estimator is ready it arms and takes off; at the hold point it flies each named
scenario's reference as offsets from the hold point (``reference(t) - reference(0)``; the
scenarios are written about a hover at 10 m) through
:meth:`~analysis.control.flight_controller.FlightController.start_manoeuvre`, holding for a while
between them so that each starts from rest. ``demo`` loops through the figure-4..7 scenarios
until stopped. If a ground station takes over (lands, switches to offboard, disarms), the
pilot stops and leaves the vehicle to it: the endpoint calls :meth:`ScenarioPilot.take_over`
for any flight command an operator sends (a mode change, Hold, a reposition, Return, land),
so the operator's command wins, and a Hold is not read as the end of a manoeuvre.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from analysis.control.flight_controller import FlightController
from analysis.model.state import PSI, X_POS, Y_POS, Z_POS
from analysis.simulation.scenarios import SCENARIOS

DEMO = "demo"
DEMO_SEQUENCE = ("att-step-roll", "att-step-pitch", "att-step-yaw", "alt-step", "x-step",
                 "pitch-hold")
_POINT = [X_POS, Y_POS, Z_POS, PSI]
HOME_TOLERANCE_M = 0.02
FINAL_RETURN_FACTOR = 3.0  # the last return may take longer: it ends once at the point


@dataclass(frozen=True)
class PilotConfig:
    scenarios: tuple[str, ...]
    loop: bool = False
    settle_s: float = 3.0  # hold between manoeuvres: each starts from rest at the hold point

    @classmethod
    def named(cls, name: str) -> PilotConfig:
        if name == DEMO:
            return cls(DEMO_SEQUENCE, loop=True)
        if name not in SCENARIOS:
            raise ValueError(f"--scenario: unknown {name!r}; one of: {DEMO}, "
                             + ", ".join(SCENARIOS))
        return cls((name,))


def scenario_offsets(name: str) -> Callable[[float], np.ndarray]:
    """The scenario's reference as 12-state offsets from its first sample."""
    scenario = SCENARIOS[name]
    first = scenario.reference(np.zeros(1))[0]

    def offsets(t: float) -> np.ndarray:
        return scenario.reference(np.array([t]))[0] - first

    return offsets


class ScenarioPilot:
    """Call :meth:`update` once per step; it returns a line worth announcing, or None.

    Between scenarios it flies back to the hold point reached after take-off (a "return"
    manoeuvre of ``settle_s``) rather than holding where the last one ended: the controller's
    hold takes the current position as its point, and without integral action a small
    steady offset would otherwise add up from one manoeuvre to the next.
    """

    def __init__(self, controller: FlightController, config: PilotConfig) -> None:
        self.controller = controller
        self.config = config
        self.state = "boot"  # boot, climbing, returning, flying, done, handed-over
        self.index = 0
        self.flown = 0
        self._anchor: np.ndarray | None = None  # the hold point after take-off
        self._return_start = 0.0

    @property
    def active(self) -> bool:
        return self.state not in ("done", "handed-over")

    def update(self, now_s: float) -> str | None:
        c = self.controller
        if self.state == "boot":
            if not c.estimator.ready:
                return None
            ok, why = c.arm()
            if ok:
                ok, why = c.takeoff(None)
            if not ok:
                return self._hand_over(f"scenario pilot: cannot take off ({why})")
            self.state = "climbing"
            return "scenario pilot: armed, taking off"
        finished = self.index >= len(self.config.scenarios)
        if self.state == "returning" and finished and c.mode == "manoeuvre" and self._home():
            return self._done()
        busy = {"climbing": "takeoff", "returning": "manoeuvre", "flying": "manoeuvre"}
        if c.mode == busy.get(self.state):
            return None
        if c.mode != "hold":  # landing, offboard, disarmed: not the pilot's doing
            return self._hand_over()
        if self.state == "climbing":
            self._anchor = c.reference.copy()
            return self._fly("return", _zero_offsets, self.config.settle_s)
        if self.state == "flying":
            self.flown += 1
            self.index += 1
            if self.index >= len(self.config.scenarios) and self.config.loop:
                self.index = 0
            last = self.index >= len(self.config.scenarios)
            length = self.config.settle_s * (FINAL_RETURN_FACTOR if last else 1.0)
            return self._fly("return", _zero_offsets, length)
        # back at the hold point
        if finished:
            return self._done()
        name = self.config.scenarios[self.index]
        return self._fly(name, scenario_offsets(name), SCENARIOS[name].duration_s)

    def _home(self) -> bool:
        """At the hold point by the estimate: the controller's hold takes the estimate at the
        moment it is asked, and the barometric altitude wanders by tenths of a metre."""
        c = self.controller
        if c.time_s - self._return_start < self.config.settle_s / 2:  # not on the way back
            return False
        error = c.estimate[_POINT[:3]] - self._anchor[_POINT[:3]]
        return bool(np.all(np.abs(error) < HOME_TOLERANCE_M))

    def _done(self) -> str:
        self.controller.hold()
        self.state = "done"
        return "scenario pilot: done, holding"

    def _fly(self, name: str, offsets: Callable[[float], np.ndarray],
             length_s: float) -> str | None:
        # start_manoeuvre takes the current position as its origin: aim at the hold point
        correction = np.zeros(12)
        correction[_POINT] = self._anchor[_POINT] - self.controller.estimate[_POINT]

        def reference(t: float) -> np.ndarray:
            return offsets(t) + correction

        ok, why = self.controller.start_manoeuvre(reference, length_s, name)
        if not ok:
            return self._hand_over(f"scenario pilot: cannot fly {name} ({why})")
        if name == "return":
            self.state = "returning"
            self._return_start = self.controller.time_s
            return None
        self.state = "flying"
        return f"scenario pilot: {name}"

    def take_over(self) -> str | None:
        """An operator's command: the pilot stops flying (a line to announce, or None if it
        had already stopped)."""
        if not self.active:
            return None
        return self._hand_over()

    def _hand_over(self, why: str = "scenario pilot: ground station took over") -> str:
        self.state = "handed-over"
        return why


def _zero_offsets(_t: float) -> np.ndarray:
    return np.zeros(12)
