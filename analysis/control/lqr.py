"""LQR design (3.1): attitude, altitude and position regulators on the linear hover model.

Each loop is designed on its sub-block of (A, B) with all eight PWM inputs, from the
continuous-time algebraic Riccati equation; the control law is u = u_trim - K (x - x_ref).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_continuous_are

from analysis.control.linear_model import LinearModel
from analysis.model.state import (
    PHI,
    PSI,
    STATE_NAMES,
    THETA,
    U_VEL,
    V_VEL,
    W_VEL,
    X_POS,
    Y_POS,
    Z_POS,
)

ATTITUDE_STATES = (0, 1, 2, PHI, THETA, PSI)  # [p q r phi theta psi]
ALTITUDE_STATES = (W_VEL, Z_POS)  # [w z]
POSITION_STATES = (U_VEL, V_VEL, X_POS, Y_POS)  # [u v x y]
LOOPS: dict[str, tuple[int, ...]] = {
    "attitude": ATTITUDE_STATES,
    "altitude": ALTITUDE_STATES,
    "position": POSITION_STATES,
}


@dataclass(frozen=True)
class LoopWeights:
    """Diagonal LQR weights of one loop: Q over its states, R over the eight inputs."""

    q: tuple[float, ...]
    r: tuple[float, ...]


@dataclass(frozen=True)
class LqrWeights:
    attitude: LoopWeights
    altitude: LoopWeights
    position: LoopWeights

    def loop(self, name: str) -> LoopWeights:
        return getattr(self, name)


#: (24)-(26): the design weights of 3.1.
DESIGN_WEIGHTS = LqrWeights(
    attitude=LoopWeights(q=(750, 1000, 450, 7000, 10500, 800),  # (24a)
                         r=(0.01, 0.01, 0.01, 0.01, 0.05, 0.05, 0.05, 0.05)),  # (24b)
    altitude=LoopWeights(q=(2500, 10000), r=(0.01,) * 8),  # (25)
    position=LoopWeights(q=(2500, 2500, 3500, 3500), r=(0.01,) * 8),  # (26)
)

#: (36): the weights retuned for the estimators in the loop (4.1), one R for all three.
SIMULATION_WEIGHTS = LqrWeights(
    attitude=LoopWeights(q=(750, 3000, 450, 4000, 10500, 800), r=(0.1,) * 8),  # (36a), (36d)
    altitude=LoopWeights(q=(50, 100), r=(0.1,) * 8),  # (36b)
    position=LoopWeights(q=(2500, 2500, 3500, 3500), r=(0.1,) * 8),  # (36c)
)

WEIGHT_SETS = {"design": DESIGN_WEIGHTS, "simulation": SIMULATION_WEIGHTS}


@dataclass(frozen=True)
class LoopGain:
    """u = u_trim - K (x[states] - x_ref[states]); ``poles`` of A - B K on the sub-block."""

    name: str
    states: tuple[int, ...]
    K: np.ndarray  # 8 x len(states)
    poles: np.ndarray  # complex

    @property
    def state_names(self) -> list[str]:
        return [STATE_NAMES[i] for i in self.states]


@dataclass(frozen=True)
class ControllerGains:
    attitude: LoopGain
    altitude: LoopGain
    position: LoopGain
    trim_pwm_us: np.ndarray

    def loops(self) -> tuple[LoopGain, LoopGain, LoopGain]:
        return (self.attitude, self.altitude, self.position)


def lqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Continuous-time LQR gain K = R^-1 B^T P, with P from the Riccati equation."""
    p = solve_continuous_are(a, b, q, r)
    return np.linalg.solve(r, b.T @ p)


def design_loop(model: LinearModel, name: str, weights: LoopWeights) -> LoopGain:
    idx = np.array(LOOPS[name])
    if len(weights.q) != len(idx) or len(weights.r) != 8:
        raise ValueError(f"{name}: weights need {len(idx)} Q and 8 R entries")
    a = model.A[np.ix_(idx, idx)]
    b = model.B[idx, :]
    k = lqr(a, b, np.diag(weights.q).astype(float), np.diag(weights.r).astype(float))
    return LoopGain(name=name, states=tuple(int(i) for i in idx), K=k,
                    poles=np.linalg.eigvals(a - b @ k))


def design_controller(model: LinearModel, weights: LqrWeights = DESIGN_WEIGHTS) -> ControllerGains:
    """The three LQR loops of 3.1 on ``model`` with ``weights``."""
    return ControllerGains(
        attitude=design_loop(model, "attitude", weights.attitude),
        altitude=design_loop(model, "altitude", weights.altitude),
        position=design_loop(model, "position", weights.position),
        trim_pwm_us=np.asarray(model.trim_pwm_us, dtype=float),
    )
