"""What a rerun of an estimator gives: its estimates and its innovations per measurement group.

Every registered estimator's offline rerun returns a :class:`Rerun`
(:mod:`analysis.estimators.registry`); the metrics, the consistency statistics, the tuner and
the reports read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from analysis.estimators.outputs import Innovations


@dataclass(frozen=True)
class InnovationGroup:
    """Innovations of one measurement group: times t (K,), nu (K, m), the diagonal of S
    (K, m), NIS (K,), log det S (K,) and the degrees of freedom per sample (K,)."""

    name: str
    t: np.ndarray
    nu: np.ndarray
    s_diag: np.ndarray
    nis: np.ndarray
    logdet: np.ndarray
    dof: np.ndarray
    labels: tuple[str, ...]

    @classmethod
    def fused(cls, name: str, t: np.ndarray, innovations: Innovations,
              labels: tuple[str, ...]) -> InnovationGroup:
        """The group at the steps (times t) where a run kernel fused it."""
        k = innovations.fused()
        return cls(name, t[k], innovations.nu[k], innovations.s_diag[k], innovations.nis[k],
                   innovations.logdet[k], innovations.dof[k], labels)


@dataclass(frozen=True)
class Rerun:
    """The estimates: attitude at the IMU times t (N,) [phi, theta, psi] rad (psi unwrapped),
    gyro_bias (N, 3) or None, altitude z, z_dot at z_t (the barometer times) or None; the
    innovation groups by name; the inputs that entered the filters."""

    estimator: str
    t: np.ndarray
    angles: np.ndarray
    gyro_bias: np.ndarray | None
    z_t: np.ndarray | None
    z: np.ndarray | None
    z_dot: np.ndarray | None
    groups: dict[str, InnovationGroup]
    inputs_used: tuple[str, ...]
    notes: tuple[str, ...] = ()
    #: full EKF: the fraction of IMU samples whose accelerometer was weighted by each of its
    #: noise settings (``r_acc``: unaided on the ground, ``r_acc_aided``: with the velocity
    #: aiding, ``r_acc_flight``: unaided in flight); empty for the other filters.
    accel_weighting: dict[str, float] = field(default_factory=dict)


#: A height filter's rerun: (t, z, z_dot, its innovation groups by name).
AltitudeRun = tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, InnovationGroup]]
