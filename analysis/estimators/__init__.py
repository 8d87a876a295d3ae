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
"""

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
