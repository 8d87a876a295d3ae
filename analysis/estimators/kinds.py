"""The names of the attitude estimators, one spelling each.

``"seed"`` is the seed's attitude EKF (27)-(32) with its altitude KF (33)-(35); ``"full"`` is
the full-model EKF with gyro biases (and, offline, velocity aiding); ``"ins"`` the inertial
EKF (offline), whose input is the IMU and whose measurements are the GNSS velocity, the
heights and the magnetometer, as PX4's EKF2. Earlier versions called
the seed's filter ``"paper"``; :func:`canonical_estimator` still takes that spelling, so
command lines and configuration files written then keep working.
"""

from __future__ import annotations

SEED = "seed"
FULL = "full"
INS = "ins"
#: Every attitude estimator ``aliv estimate`` reruns and ``aliv tune`` tunes.
ESTIMATORS = (FULL, SEED, INS)
#: Old spellings a user may have typed, and the name they mean now.
FORMER_NAMES = {"paper": SEED}


def canonical_estimator(name: str) -> str:
    """``name`` in today's spelling (``"paper"`` -> ``"seed"``); other names unchanged."""
    return FORMER_NAMES.get(name, name)
