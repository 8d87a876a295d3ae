"""Step-response figures: rise time (10-90%), settling time, overshoot, steady-state error.

The response is judged against the reference it was asked to follow: normalised as
(y - r_before) / (r_after - r_before), so 0 before the step and 1 on target, and a step down
reads like a step up. Settling means staying within ``band`` (default 5%) of the step around
the new reference; the steady-state error is |mean(y) - r_after| over the last ``tail_s``
seconds, in the signal's units.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

SETTLING_BAND = 0.05


@dataclass(frozen=True)
class StepMetrics:
    step: float | None
    rise_time_s: float | None
    settling_time_s: float | None
    overshoot_pct: float | None
    steady_state_error: float | None
    peak_abs: float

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
    return StepMetrics(float(step), rise, settling, overshoot, sse, peak_abs)
