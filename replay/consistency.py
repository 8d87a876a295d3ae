"""Innovation statistics: NIS against its chi-square bounds, and the likelihood.

For a consistent filter the normalised innovation squared of a group with m rows,
``NIS_k = nu_k^T S_k^-1 nu_k``, is chi-square with m degrees of freedom: a sample lies inside
the two-sided 95 % bounds ``[chi2_m(0.025), chi2_m(0.975)]`` with probability 0.95 and the
mean NIS is m. Too many samples above the bounds: the filter trusts itself too much (R or Q
too small, or a model error); too many below: R or Q too large.

``NLL = 1/2 sum_k (NIS_k + log det S_k + m_k log 2 pi)`` is the negative log-likelihood of the
innovations (prediction-error decomposition), the objective of ``aliv tune --objective
innovation``; :func:`nll_per_sample` divides it by the number of samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from analysis.estimators.results import InnovationGroup

LOWER, UPPER = 0.025, 0.975
LOG_2PI = math.log(2.0 * math.pi)


def chi2_bounds(dof: float) -> tuple[float, float]:
    """Two-sided 95 % bounds of a chi-square variable with ``dof`` degrees of freedom."""
    return float(chi2.ppf(LOWER, dof)), float(chi2.ppf(UPPER, dof))


def bounds_per_sample(dof: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds per sample (dof may vary, e.g. the seed EKF without a fresh
    magnetometer reading fuses 2 rows instead of 5)."""
    lo = np.empty(dof.shape)
    hi = np.empty(dof.shape)
    for m in np.unique(dof):
        sel = dof == m
        lo[sel], hi[sel] = chi2_bounds(float(m))
    return lo, hi


@dataclass(frozen=True)
class NisStats:
    """NIS of one group over a window: samples, dof (the most common), mean NIS, the 95 %
    bounds for that dof, the fractions inside, above and below."""

    group: str
    samples: int
    dof: float
    mean: float
    lower: float
    upper: float
    inside: float
    above: float
    below: float

    def as_dict(self) -> dict:
        return {"samples": self.samples, "dof": self.dof, "mean_nis": rounded(self.mean),
                "bounds_95": [rounded(self.lower), rounded(self.upper)],
                "inside_95": rounded(self.inside), "above": rounded(self.above),
                "below": rounded(self.below)}


def rounded(v: float | None, digits: int = 4) -> float | None:
    """``v`` rounded for JSON; None when it is missing or not finite."""
    return None if v is None or not math.isfinite(v) else round(float(v), digits)


def _select(group: InnovationGroup, t_from: float, t_to: float) -> np.ndarray:
    return (group.t >= t_from) & (group.t <= t_to)


def nis_stats(group: InnovationGroup, t_from: float = -math.inf,
              t_to: float = math.inf) -> NisStats:
    """NIS statistics of ``group`` on [t_from, t_to]."""
    sel = _select(group, t_from, t_to)
    nis, dof = group.nis[sel], group.dof[sel]
    if nis.size == 0:
        return NisStats(group.name, 0, math.nan, math.nan, math.nan, math.nan, math.nan,
                        math.nan, math.nan)
    lo, hi = bounds_per_sample(dof)
    vals, counts = np.unique(dof, return_counts=True)
    m = float(vals[np.argmax(counts)])
    lo_m, hi_m = chi2_bounds(m)
    return NisStats(group.name, int(nis.size), m, float(nis.mean()), lo_m, hi_m,
                    float(np.mean((nis >= lo) & (nis <= hi))), float(np.mean(nis > hi)),
                    float(np.mean(nis < lo)))


def pooled_inside(stats: list[NisStats]) -> float | None:
    """Fraction of all NIS samples (every group, weighted by its samples) inside their
    group's 95 % bounds."""
    n = sum(s.samples for s in stats)
    if n == 0:
        return None
    return float(sum(s.inside * s.samples for s in stats if s.samples) / n)


def nll(group: InnovationGroup, t_from: float = -math.inf, t_to: float = math.inf
        ) -> tuple[float, int]:
    """(NLL, samples) of the group's innovations on [t_from, t_to]."""
    sel = _select(group, t_from, t_to)
    val = 0.5 * float(np.sum(group.nis[sel] + group.logdet[sel] + group.dof[sel] * LOG_2PI))
    return val, int(np.count_nonzero(sel))


def nll_per_sample(groups: list[InnovationGroup], t_from: float = -math.inf,
                   t_to: float = math.inf) -> float:
    """Total NLL of the groups divided by the number of innovation samples."""
    total, count = 0.0, 0
    for g in groups:
        v, n = nll(g, t_from, t_to)
        total += v
        count += n
    return total / count if count else math.nan
