"""What the offline run kernels record at each step: the posterior and, optionally, the
innovations.

Innovation of a measurement group ``z`` (m rows) at step k, against the prior of that update:

    nu_k = z_k - h(x_k^-),   S_k = H_k P_k^- H_k^T + R_k,   NIS_k = nu_k^T S_k^-1 nu_k

For a consistent filter NIS_k is chi-square with m degrees of freedom. The negative
log-likelihood of the innovations (prediction-error decomposition) is
``NLL = 1/2 sum_k (NIS_k + log det S_k + m log 2 pi)`` (:mod:`replay.consistency`).

Use: the run kernels (:func:`.full_ekf.full_ekf_run`, :func:`.seed_ekf.seed_ekf_run`,
:func:`.altitude_kf.alt_kf_run`) and their update kernels take ``innovations=None`` (record
nothing) or an :class:`Innovations` from :meth:`Innovations.empty`, which they fill in place.
numba compiles the two cases as two variants of the same loop (it prunes the ``innovations is
not None`` branches by the argument's type), so a run without innovations does no work for
them. What each filter records is in its module's docstring.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit


class Innovations(NamedTuple):
    """One measurement group's innovations per step (N steps, m rows), filled by a run kernel.

    nu (N, m): the innovations against the prior, NaN for a row not fused; s_diag (N, m): the
    diagonal of S (for +-2 sigma bands); nis (N,), logdet (N,): NIS and log det S; dof (N,):
    the rows fused (0 where nothing was; NIS and log det NaN there)."""

    nu: np.ndarray
    s_diag: np.ndarray
    nis: np.ndarray
    logdet: np.ndarray
    dof: np.ndarray

    @classmethod
    def empty(cls, n: int, m: int) -> Innovations:
        """Arrays for n steps of an m-row group: NaN (nothing fused yet), dof 0."""
        return cls(np.full((n, m), np.nan), np.full((n, m), np.nan), np.full(n, np.nan),
                   np.full(n, np.nan), np.zeros(n))

    def fused(self) -> np.ndarray:
        """The steps where the group was fused (indices)."""
        return np.flatnonzero(np.isfinite(self.nis))


@njit(cache=True)
def store_posterior(k: int, x: np.ndarray, P: np.ndarray, X: np.ndarray, PD: np.ndarray,
                    PP: np.ndarray, store_cov: bool) -> None:
    """Record step k of an offline run: the state, the variances and (if asked) P."""
    n = x.shape[0]
    for i in range(n):
        X[k, i] = x[i]
        PD[k, i] = P[i, i]
    if store_cov:
        for i in range(n):
            for j in range(n):
                PP[k, i, j] = P[i, j]


@njit(cache=True)
def record_scalar(innovations: Innovations, k: int, nu: float, s: float) -> None:
    """Record step k's innovation of a one-row update: nu, S (a scalar), NIS nu^2 / S."""
    innovations.nu[k, 0] = nu
    innovations.s_diag[k, 0] = s
    innovations.nis[k] = nu * nu / s
    innovations.logdet[k] = math.log(s)
    innovations.dof[k] = 1.0
