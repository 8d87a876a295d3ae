"""Step-response figures: rise time (10-90%), settling time, overshoot, steady-state error.

The response is judged against the reference it was asked to follow: normalised as
(y - r_before) / (r_after - r_before), so 0 before the step and 1 on target, and a step down
reads like a step up. Settling means staying within ``band`` (default 5%) of the step around
the new reference; the steady-state error is |mean(y) - r_after| over the last ``tail_s``
seconds, in the signal's units.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

SETTLING_BAND = 0.05
#: Overshoots (of the step) smaller than this are not ringing: noise or a slow creep.
RINGING_MIN = 0.02
#: The response is averaged over this window before its extrema are found (the estimators'
#: noise would make every sample an extremum).
RINGING_SMOOTH_S = 0.02


@dataclass(frozen=True)
class StepMetrics:
    step: float | None
    rise_time_s: float | None
    settling_time_s: float | None
    overshoot_pct: float | None
    steady_state_error: float | None
    peak_abs: float
    #: the ringing after the step, where it overshoots by more than :data:`RINGING_MIN`: the
    #: damping ratio from the logarithmic decrement of the first two overshoots of one sign
    #: (of the first overshoot and undershoot, over half a period, when only those two), and
    #: the ringing's frequency (Hz) from their spacing; None without ringing
    damping_ratio: float | None = None
    ringing_hz: float | None = None

    def as_dict(self) -> dict[str, float | None]:
        return asdict(self)


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float | None:
    idx = np.flatnonzero(y >= level)
    if idx.size == 0:
        return None
    i = idx[0]
    if i == 0:
        return float(t[0])
    frac = (level - y[i - 1]) / (y[i] - y[i - 1])  # interpolate between the two samples
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def step_metrics(t: np.ndarray, y: np.ndarray, step_time_s: float | None = None,
                 r_before: float = 0.0, r_after: float | None = None,
                 band: float = SETTLING_BAND, tail_s: float = 1.0) -> StepMetrics:
    """Figures of ``y(t)`` for a reference stepping from ``r_before`` to ``r_after``.

    Without a step (``r_after`` None) only ``peak_abs`` is meaningful: the largest
    |y - y(start)|, the drift of a signal that should hold still.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    peak_abs = float(np.max(np.abs(y - y[0])))
    if r_after is None or step_time_s is None or r_after == r_before:
        return StepMetrics(None, None, None, None, None, peak_abs)
    step = r_after - r_before
    after = t >= step_time_s
    t_after = t[after] - step_time_s
    response = (y[after] - r_before) / step

    t10 = _first_crossing(t_after, response, 0.1)
    t90 = _first_crossing(t_after, response, 0.9)
    rise = None if t10 is None or t90 is None else t90 - t10
    overshoot = max(0.0, float(np.max(response)) - 1.0) * 100.0

    outside = np.flatnonzero(np.abs(response - 1.0) > band)
    if outside.size == 0:
        settling: float | None = 0.0
    elif outside[-1] == response.size - 1:
        settling = None  # still outside the band at the end
    else:
        settling = float(t_after[outside[-1] + 1])
    tail = t_after >= t_after[-1] - tail_s
    sse = float(abs(np.mean(y[after][tail]) - r_after))
    damping, ringing_hz = ringing(t_after, response)
    return StepMetrics(float(step), rise, settling, overshoot, sse, peak_abs, damping,
                       ringing_hz)


def ringing(t: np.ndarray, response: np.ndarray) -> tuple[float | None, float | None]:
    """(damping ratio, frequency in Hz) of a normalised step response's ringing about 1, or
    (None, None) (:class:`StepMetrics`). The overshoots (the largest deviation of each
    half-wave above 1, at least :data:`RINGING_MIN`) decay as ``exp(-sigma t)``: sigma is the
    least-squares slope of their logarithm, the period their mean spacing ``T``, and with the
    decrement ``d = sigma T``, ``zeta = d / sqrt(4 pi^2 + d^2)`` as for a second-order system
    (negative when the ringing grows). With one overshoot and an undershoot after it, the
    two give half a period."""
    if t.size < 3:
        return None, None
    dt = float(np.median(np.diff(t)))
    n = max(1, int(round(RINGING_SMOOTH_S / dt))) if dt > 0 else 1
    e = np.convolve(response - 1.0, np.ones(n) / n, mode="same")
    crossed = np.flatnonzero(e >= 0.0)
    if crossed.size == 0:
        return None, None
    e, t = e[crossed[0]:], t[crossed[0]:]
    edges = np.flatnonzero(np.diff(np.sign(e)) != 0) + 1  # half-waves between sign changes
    over, under = [], []
    for a, b in zip([0, *edges.tolist()], [*edges.tolist(), e.size], strict=True):
        k = a + int(np.argmax(np.abs(e[a:b])))
        if abs(e[k]) >= RINGING_MIN:
            (over if e[k] > 0 else under).append((float(t[k]), abs(float(e[k]))))
    if len(over) >= 2:
        times = np.array([p[0] for p in over])
        logs = np.log([p[1] for p in over])
        sigma = -float(np.polyfit(times, logs, 1)[0])
        period = float(np.mean(np.diff(times)))
    elif len(over) == 1 and under and under[0][0] > over[0][0]:
        period = 2.0 * (under[0][0] - over[0][0])
        sigma = 2.0 * math.log(over[0][1] / under[0][1]) / period
    else:
        return None, None
    if period <= 0.0:
        return None, None
    decrement = sigma * period
    return decrement / math.sqrt(4.0 * math.pi ** 2 + decrement ** 2), 1.0 / period
