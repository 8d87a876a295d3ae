"""The attitude loop's closed-loop modes with the actuators' lags and a loop delay as states.

The LQR of (24) is designed on (22)-(23), which has no actuator dynamics: there its closed loop
has only real poles. The plant's motors and servos answer as first-order lags, (1) and (2)
(``Airframe.motor_time_constant_s``, ``servo_time_constant_s``), and a real loop adds a delay
(sampling, estimation, the ESC's and servo's own update). Both are states here:

* the actuators ``a`` (8): ``a' = (y - a) / tau`` (tau of the motor or the servo; none when
  the lags are scaled to 0, the ideal actuators of the design model);
* the delay of the command ``u = -K x`` (8), by its first-order Pade approximant
  ``e^{-sT} ~ (1 - sT/2) / (1 + sT/2)``: ``w' = (2/T)(u - w)``, ``y = 2 w - u``; none at T = 0.

:func:`attitude_modes` gives the eigenvalues of the whole closed loop on the attitude states,
as oscillation frequency and damping, each with the attitude state it moves most.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.control.linear_model import LinearModel
from analysis.control.lqr import LoopGain
from analysis.model.airframe import Airframe

#: The axis of each attitude state.
AXES = {"p": "roll", "phi": "roll", "q": "pitch", "theta": "pitch", "r": "yaw", "psi": "yaw"}


@dataclass(frozen=True)
class Mode:
    """One closed-loop eigenvalue (rad/s), its frequency (Hz, 0 for a real one), its damping
    ratio (1 for a stable real one, negative when unstable), the attitude state its
    eigenvector moves most and that state's axis."""

    eigenvalue: complex
    frequency_hz: float
    damping: float
    state: str

    @property
    def axis(self) -> str:
        return AXES.get(self.state, self.state)

    def as_dict(self) -> dict[str, float | str]:
        return {"real": round(self.eigenvalue.real, 4), "imag": round(self.eigenvalue.imag, 4),
                "frequency_hz": round(self.frequency_hz, 3), "damping": round(self.damping, 3),
                "state": self.state, "axis": self.axis}


def closed_loop_matrix(model: LinearModel, loop: LoopGain, tau: np.ndarray,
                       delay_s: float = 0.0) -> np.ndarray:
    """The closed loop's A on [x (the loop's states), w (the delay's, if any), a (the
    actuators', if any)] (module doc); ``tau`` (8,) the actuators' time constants (s), all 0
    for ideal actuators."""
    idx = np.asarray(loop.states)
    a_x = model.A[np.ix_(idx, idx)]
    b_x = model.B[idx, :]
    k = loop.K
    n, m = idx.size, k.shape[0]
    tau = np.asarray(tau, dtype=float)
    ideal = bool(np.all(tau == 0.0))
    if not ideal and np.any(tau <= 0.0):
        raise ValueError("actuator time constants must all be positive, or all 0 (ideal)")
    if delay_s < 0.0:
        raise ValueError(f"delay {delay_s:g} s: must be 0 or more")
    d = 2.0 / delay_s if delay_s > 0.0 else 0.0
    if ideal and delay_s == 0.0:  # the design's own loop, (24) on (22)-(23): A - B K
        return a_x - b_x @ k
    if ideal:  # x' = A x + B (2 w + K x), w' = (2/T)(-K x - w)
        return np.block([[a_x + b_x @ k, 2.0 * b_x], [-d * k, -d * np.eye(m)]])
    lag = np.diag(1.0 / tau)
    if delay_s == 0.0:  # x' = A x + B a, a' = (-K x - a) / tau
        return np.block([[a_x, b_x], [-lag @ k, -lag]])
    return np.block([
        [a_x, np.zeros((n, m)), b_x],
        [-d * k, -d * np.eye(m), np.zeros((m, m))],  # w' = (2/T)(u - w), u = -K x
        [lag @ k, 2.0 * lag, -lag],                  # a' = (2 w - u - a) / tau
    ])


def attitude_modes(model: LinearModel, loop: LoopGain, airframe: Airframe,
                   lag_scale: float = 1.0, delay_s: float = 0.0) -> list[Mode]:
    """The closed loop's modes with the airframe's actuator lags times ``lag_scale`` and a
    delay of ``delay_s``, least damped first (one of each complex pair)."""
    tau = np.array([airframe.motor_time_constant_s] * 4 + [airframe.servo_time_constant_s] * 4)
    a_cl = closed_loop_matrix(model, loop, lag_scale * tau, delay_s)
    values, vectors = np.linalg.eig(a_cl)
    names = loop.state_names
    modes = []
    for lam, vec in zip(values, vectors.T, strict=True):
        if lam.imag < -1e-9:
            continue  # the pair's other half
        size = abs(lam)
        damping = 1.0 if size == 0.0 else -lam.real / size
        if abs(lam.imag) <= 1e-9:
            damping = 1.0 if lam.real < 0 else -1.0
        x_part = np.abs(vec[:len(names)])
        modes.append(Mode(complex(lam), abs(lam.imag) / (2.0 * math.pi), float(damping),
                          names[int(np.argmax(x_part))]))
    return sorted(modes, key=lambda md: (md.damping, -md.frequency_hz))


def least_damped(modes: list[Mode], axis: str | None = None) -> Mode | None:
    """The least damped oscillatory mode (of that axis, when given), or None."""
    found = [m for m in modes if m.frequency_hz > 0.0 and (axis is None or m.axis == axis)]
    return found[0] if found else None
