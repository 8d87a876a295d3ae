"""What a scenario is and what running one gives: the types :mod:`.scenarios` (which runs
them) and :mod:`.flight_tests` (the figures of 4.2's flight test, from a run) both use, in a
module of their own so that neither of the two imports the other in a circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from analysis.control.lqr import ControllerGains
from analysis.model.airframe import Airframe
from analysis.model.state import PHI, PSI, R_RATE, THETA, X_POS, Y_POS, Z_POS
from analysis.simulation.closed_loop import ClosedLoopLog, SimulationConfig
from analysis.simulation.estimator_figures import OpenLoopEstimates
from analysis.simulation.step_metrics import SETTLING_BAND, StepMetrics

DEG = math.pi / 180.0
#: A scenario's own figures by name (None where a figure does not exist for the run, as a
#: terminal speed without drag).
Figures = dict[str, float | bool | None]

#: Reported signals: name -> (state index, scale from SI to the reported unit).
SIGNALS: dict[str, tuple[int, float]] = {
    "roll_deg": (PHI, 1 / DEG),
    "pitch_deg": (THETA, 1 / DEG),
    "yaw_deg": (PSI, 1 / DEG),
    "x_m": (X_POS, 1.0),
    "y_m": (Y_POS, 1.0),
    "z_m": (Z_POS, 1.0),
}


@dataclass(frozen=True)
class Step:
    """A step of ``size`` (reported units) on ``signal`` at ``time_s``."""

    signal: str
    time_s: float
    size: float


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    figure: str  # which of the seed's figures it reproduces
    duration_s: float
    steps: tuple[Step, ...]
    feedback: str = "truth"
    weights: str = "design"
    position_loop: bool = True
    #: how the commands reach the controller (:data:`SHAPINGS`): as steps, or shaped as PX4's
    #: attitude controller shapes them (:func:`px4_shaped`)
    shaping: str = "none"

    def reference(self, t: np.ndarray) -> np.ndarray:
        """The 12-state reference at times ``t`` (N x 12, SI units)."""
        ref = np.zeros((t.size, 12))
        ref[:, Z_POS] = -START_ALTITUDE_M
        for step in self.steps:
            index, scale = SIGNALS[step.signal]
            ref[:, index] += np.where(t >= step.time_s, step.size / scale, 0.0)
        return px4_shaped(t, ref) if self.shaping == "px4" else ref


START_ALTITUDE_M = 10.0

#: ``--shaping`` choices: the commands as steps, or as PX4 shapes them.
SHAPINGS = ("none", "px4")
#: PX4 v1.14's defaults (src/modules/mc_att_control/mc_att_control_params.c): the yaw
#: attitude gain, the limit of the rate setpoint, the tilt limit (mc_pos_control).
MC_YAW_P = 2.8
MC_YAWRATE_MAX_DEG_S = 200.0
MPC_TILTMAX_AIR_DEG = 45.0


def px4_shaped(t: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """The reference as PX4's attitude controller makes it from the commanded one: the yaw
    rate setpoint is ``MC_YAW_P`` times the yaw error, constrained to ``MC_YAWRATE_MAX``
    (AttitudeControl::update), and the yaw the LQR is asked to hold follows it, with that
    rate as its yaw-rate feed-forward (r); roll and pitch are limited to the tilt limit."""
    out = ref.copy()
    limit = math.radians(MC_YAWRATE_MAX_DEG_S)
    commanded = ref[:, PSI]
    psi = np.empty_like(commanded)
    rate = np.zeros_like(commanded)
    psi[0] = commanded[0]
    for k in range(1, t.size):
        dt = t[k] - t[k - 1]
        rate[k] = min(max(MC_YAW_P * (commanded[k] - psi[k - 1]), -limit), limit)
        psi[k] = psi[k - 1] + rate[k] * dt
    out[:, PSI] = psi
    out[:, R_RATE] = rate
    tilt = math.radians(MPC_TILTMAX_AIR_DEG)
    out[:, PHI] = np.clip(ref[:, PHI], -tilt, tilt)
    out[:, THETA] = np.clip(ref[:, THETA], -tilt, tilt)
    return out


@dataclass
class ScenarioResult:
    """A scenario's run: the log, the step figures of each signal, what it was flown with,
    the figures particular to it (``extra``) and, for est-*, the estimators rerun open loop."""

    scenario: Scenario
    seed: int
    log: ClosedLoopLog
    metrics: dict[str, StepMetrics]
    airframe: Airframe
    gains: ControllerGains
    config: SimulationConfig
    extra: Figures = field(default_factory=dict)
    open_loop: OpenLoopEstimates | None = None  # est-*: the estimators rerun open loop

    def signal(self, name: str, source: str = "truth") -> np.ndarray:
        index, scale = SIGNALS[name]
        data = {"truth": self.log.truth, "estimate": self.log.estimate,
                "reference": self.log.reference}[source]
        return data[:, index] * scale

    def as_dict(self) -> dict:
        out: dict = {
            "name": self.scenario.name,
            "duration_s": self.scenario.duration_s,
            "seed": self.seed,
            "feedback": self.scenario.feedback,
            "weights": self.scenario.weights,
            "settling_band_pct": SETTLING_BAND * 100,
            "signals": {name: m.as_dict() for name, m in self.metrics.items()},
        }
        out.update(self.extra)
        return out
