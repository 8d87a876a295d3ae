"""Tune the attitude EKF's diagonal Q and R on a flight (``aliv tune``).

Search space: log10 of grouped diagonal entries, bounded: each registered estimator's knobs
(:attr:`analysis.estimators.entry.Estimator.knobs`, in ``analysis/estimators/filters/``):

* full EKF: ``q_angle`` (the three angle densities, rad^2/s), ``q_bias`` (the three gyro-bias
  densities, (rad/s)^2/s), ``r_acc`` ((m/s^2)^2, three axes), ``r_mag`` (unit field, three
  axes): 4 numbers, the groups of the vehicle parameters FEKF_Q_ANG, FEKF_Q_BIAS,
  FEKF_R_ACC, FEKF_R_MAG;
* seed EKF: its 3 Q entries (32a) and the 5 informative R entries (32b) (a_x, a_y, phi_mag,
  theta_mag, N_z; the gyro rows of (31) are zero, their R changes nothing): 8 numbers.

Objectives, on the first ``1 - holdout`` of the flight (the filter run over that part only),
after the convergence window (``min(5 s, 20 %)``):

* ``reference``: ``sqrt((RMSE_roll^2 + RMSE_pitch^2) / 2)`` in degrees against the reference
  (truth if the log has it, else the vehicle's own estimate);
* ``innovation``: the negative log-likelihood of the attitude filter's innovations per
  sample, ``1/(K) sum_k 1/2 (NIS_k + log det S_k + m_k log 2 pi)`` over all its groups
  (:mod:`replay.consistency`), for logs without a reference, and the default for the INS
  EKF: its innovations are consistent, and on a demo recording the likelihood recovers the
  simulator's known noise (docs/lab-notes.md), where the reference objective trades the
  consistency away for hundredths of a degree.

INS EKF: its knobs are PX4's EKF2 parameters within PX4's ranges (``INS_KNOBS``), the
search starts from the log's own values, and the tuned values are written as EKF2_*
parameters for a PX4 to take (:func:`replay.config.params_lines`).

Optimiser: Nelder-Mead (scipy) in the bounded log space, from the current configuration, with an
initial simplex one decade along each axis (towards the inside of the bounds); deterministic
(no random start). Judged on the held-back last ``holdout`` of the flight: the whole flight is
rerun with the default and with the tuned configuration, and the figures of
:func:`replay.metrics.summarize` are taken on the held-back part, as is the objective
(:attr:`TuneResult.improved`: the tuned does better there; when it does not, it fits the
tuning part only, and ``aliv tune`` says so).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import minimize

from analysis.estimators.entry import Estimator, Knob, RerunOptions
from analysis.estimators.inputs import SensorInputs
from analysis.estimators.offline import rerun
from analysis.estimators.registry import Configs, estimator
from analysis.estimators.results import Rerun
from replay.consistency import nll_per_sample
from replay.metrics import Summary, compared_window, reference_on, summarize
from replay.references import Reference

HOLDOUT = 0.4
MAX_EVALUATIONS = 150
OBJECTIVES = ("reference", "innovation")
BAD = 1e6  # objective of a diverged run
HEIGHT_GROUPS = ("baro", "gps_height")


#: Regularisation of the "reference" objective: a knob moves one decade from where the
#: search starts (the defaults or the user's --config) only when that buys this fraction of
#: the objective. Without it the reference objective, a few hundredths of a degree on a
#: simulated flight, is minimised on the corners of any box (a noiseless gyro is best when
#: the simulator's gyro has no bias drift): the tuned values would fit the flight, not the
#: vehicle. With it they move as far as the data pays for.
REGULARISATION_PER_DECADE2 = 0.01
#: A knob is reported on a bound when its tuned log10 value is this close to it.
ON_BOUND_DECADES = 0.05


def raised_to_floors(x: np.ndarray, knobs: tuple[Knob, ...], floors: dict[str, float]
                      ) -> tuple[np.ndarray, tuple[str, ...]]:
    """``x`` (log10) with each knob found below its floor (:attr:`Estimator.knob_floors`)
    raised to it, which changes no innovation of the flight, so that the result is the one
    value the data supports rather than wherever a flat search stopped; and a note for
    each."""
    x = x.copy()
    notes = []
    for i, k in enumerate(knobs):
        floor = floors.get(k.name)
        if floor is not None and 10.0 ** x[i] < floor:
            notes.append(f"{k.name}: the search stopped at {10.0 ** x[i]:.3g}, below the "
                         f"smallest accuracy the receiver reported ({floor:.3g}); EKF2 "
                         f"fuses the larger of the two, so every value below it fuses the "
                         f"same: set to {floor:.3g}")
            x[i] = math.log10(floor)
    return x, tuple(notes)


def default_objective(name: str, has_reference: bool = True) -> str:
    """The objective ``aliv tune`` uses when none is asked for: the reference's roll and pitch
    where the log has a reference attitude (``has_reference``), else the innovations'
    likelihood; always the likelihood for an estimator that says so (the INS EKF: module
    docstring)."""
    return "reference" if estimator(name).reference_objective and has_reference else "innovation"


def knob_values(configs: Configs, name: str,
                knobs: tuple[Knob, ...] | None = None) -> np.ndarray:
    """The knobs' values (default: all the estimator's) in ``configs`` (linear)."""
    cfg = configs.of(name)
    return np.array([getattr(cfg, k.field)[k.indices[0]] if k.indices
                     else getattr(cfg, k.field) for k in (knobs or estimator(name).knobs)])


def with_knobs(configs: Configs, name: str, values: np.ndarray,
               knobs: tuple[Knob, ...] | None = None) -> Configs:
    """The configurations with the knobs (default: all the estimator's) set to ``values``
    (linear); a searched value is the search's (:attr:`Estimator.owned_by_user`: a log's
    EKF2_* does not replace it)."""
    entry = estimator(name)
    knobs = knobs or entry.knobs
    cfg = configs.of(name)
    fields: dict[str, float | tuple[float, ...]] = {}
    for k, v in zip(knobs, values, strict=True):
        if not k.indices:  # a scalar setting
            fields[k.field] = float(v)
            continue
        arr = list(fields.get(k.field, getattr(cfg, k.field)))
        for i in k.indices:
            arr[i] = float(v)
        fields[k.field] = tuple(arr)
    cfg = entry.owned_by_user(replace(cfg, **fields), [k.field for k in knobs])
    return configs.with_config(name, cfg)


def qr_lists(configs: Configs, name: str) -> tuple[list[float], list[float]]:
    """Diagonal Q and R of the estimator (:attr:`Estimator.qr`: full: q (6); r_acc then r_mag
    (6); ins: the standard deviations PX4 names)."""
    return estimator(name).qr(configs.of(name))


@dataclass(frozen=True)
class TuneResult:
    estimator: str
    objective: str
    holdout: float
    t_split: float
    configs: Configs
    before: Summary
    after: Summary
    objective_before: float
    objective_after: float
    evaluations: int
    elapsed_s: float
    knobs: dict[str, tuple[float, float]]  # name -> (before, after)
    #: The objective on the held-back part, default and tuned (NaN: not computable there).
    held_back_before: float
    held_back_after: float
    #: The search box of each knob searched (linear), and the knobs whose tuned value lies
    #: on its box (within :data:`ON_BOUND_DECADES`): the data would take them further.
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    on_bound: tuple[str, ...] = ()
    #: :data:`REGULARISATION_PER_DECADE2` when the search was regularised (reference), else 0.
    regularisation: float = 0.0
    #: What the tuner did to the values found, in a line each (:attr:`Estimator.knob_floors`).
    notes: tuple[str, ...] = ()

    @property
    def unchanged(self) -> bool:
        """The search found nothing better than where it started."""
        return all(math.isclose(b, a, rel_tol=1e-9) for b, a in self.knobs.values())

    @property
    def improved(self) -> bool | None:
        """The tuned configuration does better than the default where it was not tuned;
        None when the held-back part has no objective to judge by."""
        if not (math.isfinite(self.held_back_before) and math.isfinite(self.held_back_after)):
            return None
        return self.held_back_after < self.held_back_before


def attitude_nll(run: Rerun, t_from: float) -> float:
    """The attitude filter's innovation NLL per sample from ``t_from`` on (the innovation
    objective; the height filter's barometer and GNSS height groups are not the attitude
    filter's, except in an estimator with its own height, which fuses them itself)."""
    own_height = estimator(run.estimator).height == "own"
    return nll_per_sample([g for name, g in run.groups.items()
                           if own_height or name not in HEIGHT_GROUPS], t_from)


def searched_knobs(inputs: SensorInputs, name: str, base: Configs) -> tuple[Knob, ...]:
    """The knobs worth searching on this flight (:attr:`Estimator.searched_knobs`: the full
    EKF's accelerometer settings only where the flight uses them, the INS EKF's only for the
    sensors it has)."""
    entry = estimator(name)
    return entry.searched_knobs(inputs, base.of(name), base.heights, entry.knobs)


class Objective:
    """The objective on the tuning part (module docstring), one rerun per call."""

    def __init__(self, inputs: SensorInputs, name: str, objective: str,
                 reference: Reference | None, base: Configs,
                 knobs: tuple[Knob, ...] | None = None) -> None:
        self.inputs, self.estimator, self.objective, self.base = inputs, name, objective, base
        self.entry: Estimator = estimator(name)
        self.knobs = knobs or self.entry.knobs
        self.evaluations = 0
        if objective == "reference":
            if reference is None or reference.angles is None:
                raise ValueError("--objective reference: the log has no reference attitude "
                                 "(truth or the vehicle's own); use --objective innovation")
            t0, t1 = compared_window(inputs.t, reference.t)
            self.sel = np.flatnonzero((inputs.t >= t0) & (inputs.t <= t1))
            if self.sel.size < 10:
                raise ValueError("--objective reference: the reference does not overlap the "
                                 "tuning part of the flight")
            self.ref = reference_on(inputs.t[self.sel], reference)[:, :2]
        else:
            t0 = inputs.t[0]
            self.t_from = t0 + min(5.0, 0.2 * (inputs.t[-1] - t0))

    def configs(self, log_values: np.ndarray) -> Configs:
        return with_knobs(self.base, self.estimator, 10.0 ** np.asarray(log_values),
                          self.knobs)

    def value(self, configs: Configs) -> float:
        self.evaluations += 1
        res = self.entry.rerun(self.inputs, configs.of(self.estimator), configs.heights,
                               RerunOptions())
        if self.objective == "reference":
            err = res.angles[self.sel, :2] - self.ref
            v = math.degrees(math.sqrt(float(np.mean(err * err))))
        else:
            v = attitude_nll(res, self.t_from)
        return v if math.isfinite(v) else BAD

    def __call__(self, log_values: np.ndarray) -> float:
        return self.value(self.configs(log_values))


def tune(inputs: SensorInputs, name: str, reference: Reference | None,
         objective: str | None = None, holdout: float = HOLDOUT,
         base: Configs | None = None, max_evaluations: int = MAX_EVALUATIONS,
         progress: Callable[[int, float], None] | None = None) -> TuneResult:
    """Tune estimator ``name`` on the first ``1 - holdout`` of the flight, judge on the rest.
    ``objective`` None: "reference" when there is one, else "innovation". ``progress(n,
    best)`` is called after each evaluation."""
    started = time.perf_counter()
    entry = estimator(name)
    name = entry.name
    if not 0.0 < holdout < 1.0:
        raise ValueError(f"--holdout {holdout}: expected a fraction between 0 and 1")
    base = base or Configs()
    # where the search starts (the INS EKF: the log's own EKF2 values, which it then owns)
    base = base.with_config(name, entry.tuning_start(inputs, base.of(name)))
    if objective is None:
        objective = default_objective(
            name, reference is not None and reference.angles is not None)
    if objective not in OBJECTIVES:
        raise ValueError(f"objective {objective!r}: expected one of {', '.join(OBJECTIVES)}")
    t = inputs.t
    t_split = float(t[0] + (1.0 - holdout) * (t[-1] - t[0]))
    part = inputs.window(t_split)
    if part.samples < 100:
        raise ValueError(f"the tuning part ({part.samples} IMU samples) is too short")
    knobs = searched_knobs(part, name, base)
    fn = Objective(part, name, objective, reference, base, knobs)
    lo = np.log10([k.lower for k in knobs])
    hi = np.log10([k.upper for k in knobs])
    x0 = np.clip(np.log10(knob_values(base, name, knobs)), lo, hi)
    simplex = [x0]
    for i in range(x0.size):
        step = np.zeros(x0.size)
        step[i] = 1.0 if x0[i] + 1.0 <= hi[i] else -1.0
        simplex.append(np.clip(x0 + step, lo, hi))
    best = [math.inf]
    raw: dict[bytes, float] = {}  # the objective itself at each point searched
    regularise = objective == "reference"

    def searched(x: np.ndarray) -> float:
        x = np.clip(x, lo, hi)
        v = raw.get(x.tobytes())
        if v is None:
            v = raw[x.tobytes()] = fn(x)
        if regularise and v < BAD:  # relative to the start, plus the prior (module docs)
            v = v / max(f0_raw[0], 1e-12) + REGULARISATION_PER_DECADE2 * float(
                np.sum((x - x0) ** 2))
        best[0] = min(best[0], v)
        if progress is not None:
            progress(fn.evaluations, best[0])
        return v

    f0_raw = [fn(x0)]
    raw[x0.tobytes()] = f0_raw[0]
    s0 = searched(x0)
    opt = minimize(searched, x0, method="Nelder-Mead", bounds=list(zip(lo, hi, strict=True)),
                   options={"maxfev": max(1, max_evaluations),
                            "initial_simplex": np.array(simplex), "xatol": 1e-4,
                            "fatol": 1e-7})
    x_best = np.clip(opt.x, lo, hi)
    found = float(opt.fun) < s0
    if not found:  # never worse than where it started
        x_best = x0
    f0 = f0_raw[0]
    f_best = raw.get(x_best.tobytes(), math.nan) if found else f0
    if not math.isfinite(f_best):
        f_best = fn(x_best)
    notes: tuple[str, ...] = ()
    if found:  # the floors of the whole flight: the held-back part fuses the same too
        x_best, notes = raised_to_floors(x_best, knobs, entry.knob_floors(inputs))
    tuned = fn.configs(x_best) if found else base  # nothing better: the start, exactly
    full_before = rerun(inputs, name, base)
    full_after = rerun(inputs, name, tuned) if found else full_before
    window = (t_split, float(t[-1]))
    before = summarize(full_before, reference, window, align_from=None)
    after = summarize(full_after, reference, window, align_from=None) if found else before
    held = [_held_back_objective(objective, s, r, t_split)
            for s, r in ((before, full_before), (after, full_after))]
    values_before = knob_values(base, name, knobs)
    values_after = knob_values(tuned, name, knobs)
    x_after = np.log10(values_after)
    on_bound = tuple(k.name for k, x, a, b in zip(knobs, x_after, lo, hi, strict=True)
                     if found and min(x - a, b - x) < ON_BOUND_DECADES)
    return TuneResult(
        estimator=name, objective=objective, holdout=holdout, t_split=t_split,
        configs=tuned, before=before, after=after, objective_before=f0,
        objective_after=f_best, evaluations=fn.evaluations,
        elapsed_s=time.perf_counter() - started,
        knobs={k.name: (float(b), float(a))
               for k, b, a in zip(knobs, values_before, values_after, strict=True)},
        held_back_before=held[0], held_back_after=held[1],
        bounds={k.name: (k.lower, k.upper) for k in knobs}, on_bound=on_bound,
        regularisation=REGULARISATION_PER_DECADE2 if regularise else 0.0, notes=notes)


def _held_back_objective(objective: str, summary: Summary, run: Rerun, t_split: float
                         ) -> float:
    """The tuning objective on the held-back part: the roll+pitch RMS against the reference,
    or the attitude filter's innovation NLL per sample from ``t_split`` on."""
    if objective == "reference":
        v = summary.roll_pitch_rmse_deg
        return math.nan if v is None else v
    return attitude_nll(run, t_split)
