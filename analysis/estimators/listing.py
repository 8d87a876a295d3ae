"""What the command line says of the estimators before it loads one: names, titles, knobs.

The registry (:mod:`analysis.estimators.registry`) imports every filter's kernels, and numba
with them: half a second before ``aliv estimate --help`` could print a word. This module
imports nothing of aliv's. :data:`BUILT_IN` names the registry's built-in estimators as the
command line shows them (``tests/test_estimator_registry.py`` checks that it says what the
registry says); :func:`listed` is the registry's own list once the registry is loaded, so that
an estimator registered at run time (the test's toy filter) is offered too: it can only have
been registered through the registry, which is then loaded.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass


@dataclass(frozen=True)
class Listed:
    """One estimator as ``--estimator``, ``--ground-estimators`` and ``--config`` list it."""

    name: str
    #: its :attr:`~analysis.estimators.entry.Estimator.title`
    title: str
    #: the names of the knobs ``aliv tune`` searches
    knobs: tuple[str, ...]
    #: it has a live block (``aliv monitor --ground-estimators``, ``aliv sim --estimator``)
    live: bool
    #: spellings a user may have typed before
    former_names: tuple[str, ...] = ()


#: The built-in estimators, in the order the registry registers them.
BUILT_IN: tuple[Listed, ...] = (
    Listed("full", "the full-model attitude EKF with gyro biases and velocity aiding",
           ("q_angle", "q_bias", "r_acc", "r_acc_aided", "r_acc_flight", "r_mag"), live=True),
    Listed("seed", "the seed's attitude EKF (27)-(32) with the altitude KF (33)-(35)",
           ("q_phi", "q_theta", "q_psi", "r_ax", "r_ay", "r_phi_mag", "r_theta_mag", "r_nz"),
           live=True, former_names=("paper",)),
    Listed("ins", "the inertial EKF (IMU in; GNSS velocity, heights and magnetometer fused, as "
           "PX4's EKF2; offline)",
           ("gyro_noise", "accel_noise", "mag_noise_gauss", "baro_noise_m", "gps_vel_noise"),
           live=False),
)

_REGISTRY_MODULE = "analysis.estimators.registry"


def listed() -> tuple[Listed, ...]:
    """Every estimator offered: the registry's, once it is loaded (registrations made at run
    time included), else the built-in ones."""
    registry = sys.modules.get(_REGISTRY_MODULE)
    if registry is None or not hasattr(registry, "listed"):  # not loaded, or loading
        return BUILT_IN
    return registry.listed()


def names() -> tuple[str, ...]:
    return tuple(e.name for e in listed())


def live_names() -> tuple[str, ...]:
    return tuple(e.name for e in listed() if e.live)


def canonical_estimator(name: str) -> str:
    """``name`` in today's spelling (``"paper"`` -> ``"seed"``); other names unchanged."""
    for entry in listed():
        if name in entry.former_names:
            return entry.name
    return name


def entry(name: str) -> Listed | None:
    """The listed estimator of that name (today's spelling), None if there is none."""
    return next((e for e in listed() if e.name == name), None)
