"""What an estimator is to the rest of aliv: one :class:`Estimator`, registered once.

An attitude estimator's kernels live in their own module (``seed_ekf``, ``full_ekf``,
``ins_ekf``); its entry (``analysis/estimators/filters/<name>.py``) says everything the
commands, the tuner and the live side need of it: its configuration (the ``[name]`` table of a
configuration file), the offline rerun over a flight's :class:`SensorInputs`, which height
filter goes with it, its tuning knobs and their bounds, its vehicle parameter names, what its
NIS groups are, its live block (one sample at a time, for the ground station and the simulated
vehicle) and the kernels the warm-up compiles. :mod:`analysis.estimators.registry` holds the
entries; registering one there is all it takes for ``aliv estimate``, ``aliv tune``, ``aliv
batch``, the configuration files, ``aliv monitor --ground-estimators`` and ``aliv sim
--estimator`` to accept it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from analysis.estimators.altitude_kf import AltitudeKfConfig
from analysis.estimators.height_kf import HeightKfConfig
from analysis.estimators.inputs import SensorInputs
from analysis.estimators.results import Rerun
from analysis.model.simulated_airframe import SensorReadings

#: Which height estimate goes with an attitude estimator's rerun: the seed's altitude KF
#: (33)-(35) on the barometer; the height filter (barometer with its bias on the GNSS height,
#: else the altitude KF); or its own (an inertial filter estimates the height itself).
HEIGHTS = ("altitude_kf", "height_kf", "own")


@dataclass(frozen=True)
class Knob:
    """One searched number of a configuration: its name, the field and indices it sets (none:
    a scalar field), its bounds (linear), and where the bounds come from."""

    name: str
    field: str
    indices: tuple[int, ...]
    lower: float
    upper: float
    why: str = ""


@dataclass(frozen=True)
class HeightConfigs:
    """The height filters' configurations, which every attitude estimator's rerun may use."""

    altitude: AltitudeKfConfig
    height: HeightKfConfig


@dataclass(frozen=True)
class RerunOptions:
    """What a user leaves out of a rerun (``aliv estimate --no-mag``, ``--no-velocity``)."""

    use_mag: bool = True
    use_velocity: bool = True


@dataclass(frozen=True)
class LiveSettings:
    """How a live block starts: the samples it initialises on, and the gravity its model uses
    (None: its configuration's)."""

    init_samples: int = 50
    gravity_m_s2: float | None = None


class LiveAttitudeFilter(Protocol):
    """An estimator stepped one IMU sample at a time (:class:`analysis.estimators.live.
    LiveEstimator` is the seed's and the full EKF's)."""

    ready: bool
    #: [phi, theta, psi] rad, psi wrapped
    attitude: np.ndarray
    #: rad/s
    gyro_bias: np.ndarray
    #: [z_dot, z], NED down (m/s, m), relative to the start
    altitude: np.ndarray

    def reset(self) -> None: ...

    def update(self, r: SensorReadings, linear_accel_ned: np.ndarray | None = None) -> None: ...


@runtime_checkable
class BatchedLiveFilter(LiveAttitudeFilter, Protocol):
    """A live filter that also steps many staged IMU samples in one call (the ground station's
    batches, :mod:`analysis.estimators.live_batch`; :meth:`analysis.estimators.live.
    LiveEstimator.update_batch` says what it does)."""

    def update_batch(self, staged: np.ndarray, n: int, out: np.ndarray,
                     aided: bool = True) -> int: ...


#: The offline rerun: the inputs, the estimator's configuration, the height filters' and the
#: options, into the attitude estimate (and, for an estimator with its own height, the height).
RerunFunction = Callable[[SensorInputs, object, HeightConfigs, RerunOptions], Rerun]


def all_knobs(inputs: SensorInputs, config: object, heights: HeightConfigs,
              knobs: tuple[Knob, ...]) -> tuple[Knob, ...]:
    """Search every knob (an entry's default :attr:`Estimator.searched_knobs`)."""
    return knobs


def no_floors(inputs: SensorInputs) -> dict[str, float]:
    """No knob has a floor (an entry's default :attr:`Estimator.knob_floors`)."""
    return {}


def unchanged(config: object, names: Iterable[str]) -> object:
    """The configuration as it is (an entry's default :attr:`Estimator.owned_by_user`)."""
    return config


def as_configured(inputs: SensorInputs, config: object) -> object:
    """The configuration as it is (an entry's default :attr:`Estimator.tuning_start`)."""
    return config


@dataclass(frozen=True)
class Estimator:
    """One attitude estimator, as every command and the live side see it (module doc)."""

    #: its name on the command line, in configuration tables and in JSON (``--estimator``)
    name: str
    #: one line for ``--help`` and the docs
    title: str
    #: the frozen dataclass of its configuration (the ``[name]`` table; built with no
    #: arguments for the defaults)
    config_type: type
    rerun: RerunFunction
    #: the height estimate that goes with it (:data:`HEIGHTS`)
    height: str
    #: the numbers ``aliv tune`` searches, bounded by what the sensors or the autopilot allow
    knobs: tuple[Knob, ...]
    #: the configuration's Q and R diagonals for the tuning JSON (``aliv tune --json``)
    qr: Callable[[object], tuple[list[float], list[float]]]
    #: the configuration as vehicle parameters (``NAME``, value), unchecked; the altitude KF's
    #: ``KF_ALT_*`` are added for an estimator without its own height
    parameters: Callable[[object], list[tuple[str, float]]]
    #: what its NIS groups are (``aliv estimate --json``: ``nis_groups``)
    nis_note: str
    #: spellings a user may have typed before (the seed's filter was "paper")
    former_names: tuple[str, ...] = ()
    #: the knobs worth searching on this flight, from the inputs, the starting configuration
    #: and the height filters' (a sensor the flight lacks, a weighting it never uses)
    searched_knobs: Callable[[SensorInputs, object, HeightConfigs, tuple[Knob, ...]],
                             tuple[Knob, ...]] = all_knobs
    #: knobs that the filter takes only as a floor under what the sensor reports, with the
    #: smallest report on this flight
    knob_floors: Callable[[SensorInputs], dict[str, float]] = no_floors
    #: the configuration with the named fields marked as the user's (or the search's), so that
    #: what the log says does not replace them
    owned_by_user: Callable[[object, Iterable[str]], object] = unchanged
    #: where ``aliv tune`` starts on this flight (an estimator that reads the log's own noise
    #: parameters starts from them)
    tuning_start: Callable[[SensorInputs, object], object] = as_configured
    #: ``aliv tune``'s default objective may be the reference attitude (False: always the
    #: innovations' likelihood)
    reference_objective: bool = True
    #: the live block, or None for an offline-only estimator
    live: Callable[[LiveSettings], LiveAttitudeFilter] | None = None
    #: the live block takes the linear acceleration from a streamed velocity
    live_aided: bool = False
    #: compiles the kernels no rerun reaches (``aliv warmup``), on a short flight's inputs
    warm_up: Callable[[SensorInputs], None] | None = None

    def __post_init__(self) -> None:
        if self.height not in HEIGHTS:
            raise ValueError(f"estimator {self.name!r}: height must be one of "
                             f"{', '.join(HEIGHTS)}, got {self.height!r}")

    def default_config(self) -> object:
        return self.config_type()
