"""State estimators of the ALIV3 (seed section 3.2) and a full-model attitude EKF.

* :mod:`.seed_ekf`: the seed's attitude EKF (27)-(32).
* :mod:`.altitude_kf`: the seed's barometric altitude KF (33)-(35).
* :mod:`.full_ekf`: attitude + gyro-bias EKF on the full kinematics (16) and field models;
  :mod:`.full_ekf_updates`: its measurement updates.
* :mod:`.outputs`: what the offline runs record (:class:`Innovations`).
* :mod:`.reference`: filterpy implementations used to check the numba kernels.
* :mod:`.registry`: every estimator as one :class:`~.entry.Estimator` (:mod:`.filters`: the
  built-in ones), which the commands, the tuner and the live side read; :mod:`.offline`
  reruns one over a flight's :class:`~.inputs.SensorInputs` into a :class:`~.results.Rerun`.

The ``*_predict`` / ``*_update*`` / ``*_run`` functions are ``@njit(cache=True)`` kernels,
callable from other numba code; each filter has one ``*_run`` loop, which records the
innovations when given an :class:`Innovations` to fill. The ``run_*`` functions and
``*Config`` dataclasses are the typed Python API for offline reruns (``innovations=True``
records them there).

The names below are loaded when first used (PEP 562's module ``__getattr__``): importing
one light module of this package (:mod:`.listing`, which the command line's ``--help``
reads) does not import numba and every kernel with it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .altitude_kf import (
        AltitudeKfConfig,
        AltitudeKfResult,
        alt_kf_predict,
        alt_kf_run,
        alt_kf_update,
        baro_r_to_m2,
        baro_slope,
        baro_to_z,
        pressure_altitude,
        run_altitude_kf,
    )
    from .full_ekf import (
        AccelAiding,
        FullEkfConfig,
        FullEkfResult,
        estimate_earth_field,
        full_ekf_predict,
        full_ekf_run,
        full_ekf_workspace,
        full_initial_state,
        run_full_ekf,
    )
    from .full_ekf_updates import (
        accel_r_scale,
        full_ekf_update_accel,
        full_ekf_update_accel_aided,
        full_ekf_update_mag,
    )
    from .outputs import Innovations
    from .seed_ekf import (
        SeedEkfConfig,
        SeedEkfResult,
        mag_level_alignment,
        run_seed_ekf,
        seed_ekf_predict,
        seed_ekf_run,
        seed_ekf_update,
        seed_initial_state,
        seed_measurement,
        seed_measurement_into,
        seed_measurements,
    )

#: each name above -> the module it comes from
_EXPORTS: dict[str, str] = {
    "AltitudeKfConfig": "altitude_kf",
    "AltitudeKfResult": "altitude_kf",
    "alt_kf_predict": "altitude_kf",
    "alt_kf_run": "altitude_kf",
    "alt_kf_update": "altitude_kf",
    "baro_r_to_m2": "altitude_kf",
    "baro_slope": "altitude_kf",
    "baro_to_z": "altitude_kf",
    "pressure_altitude": "altitude_kf",
    "run_altitude_kf": "altitude_kf",
    "AccelAiding": "full_ekf",
    "FullEkfConfig": "full_ekf",
    "FullEkfResult": "full_ekf",
    "estimate_earth_field": "full_ekf",
    "full_ekf_predict": "full_ekf",
    "full_ekf_run": "full_ekf",
    "full_ekf_workspace": "full_ekf",
    "full_initial_state": "full_ekf",
    "run_full_ekf": "full_ekf",
    "accel_r_scale": "full_ekf_updates",
    "full_ekf_update_accel": "full_ekf_updates",
    "full_ekf_update_accel_aided": "full_ekf_updates",
    "full_ekf_update_mag": "full_ekf_updates",
    "Innovations": "outputs",
    "SeedEkfConfig": "seed_ekf",
    "SeedEkfResult": "seed_ekf",
    "mag_level_alignment": "seed_ekf",
    "run_seed_ekf": "seed_ekf",
    "seed_ekf_predict": "seed_ekf",
    "seed_ekf_run": "seed_ekf",
    "seed_ekf_update": "seed_ekf",
    "seed_initial_state": "seed_ekf",
    "seed_measurement": "seed_ekf",
    "seed_measurement_into": "seed_ekf",
    "seed_measurements": "seed_ekf",
}


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # once: later lookups are plain attributes
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


__all__ = [
    "AccelAiding",
    "AltitudeKfConfig",
    "AltitudeKfResult",
    "FullEkfConfig",
    "FullEkfResult",
    "Innovations",
    "SeedEkfConfig",
    "SeedEkfResult",
    "accel_r_scale",
    "alt_kf_predict",
    "alt_kf_run",
    "alt_kf_update",
    "baro_r_to_m2",
    "baro_slope",
    "baro_to_z",
    "estimate_earth_field",
    "full_ekf_predict",
    "full_ekf_run",
    "full_ekf_update_accel",
    "full_ekf_update_accel_aided",
    "full_ekf_update_mag",
    "full_ekf_workspace",
    "full_initial_state",
    "mag_level_alignment",
    "seed_ekf_predict",
    "seed_ekf_run",
    "seed_ekf_update",
    "seed_initial_state",
    "seed_measurement",
    "seed_measurement_into",
    "seed_measurements",
    "pressure_altitude",
    "run_altitude_kf",
    "run_full_ekf",
    "run_seed_ekf",
]
