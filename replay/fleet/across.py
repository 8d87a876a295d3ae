"""One Q/R for a set of flights (``aliv tune --across PATTERN``), and how one flight's tuning
carries over to the others.

:func:`tune_across` splits the flights, in the order of their paths, into the tuning flights
and the held-back last ``holdout`` of them (at least one each). The objective of
:class:`replay.tune.Objective` (``reference``: the roll+pitch RMS against the log's reference;
``innovation``: the attitude filter's innovation NLL per sample) is taken over each whole
tuning flight and averaged; each evaluation runs the flights in parallel on the cluster
(:func:`flight_objective`: a worker reads a log once and keeps its inputs for the next
evaluations). The search is the one :func:`replay.tune.tune` does: Nelder-Mead in the
bounded log space of the estimator's knobs (``Estimator.knobs``), from the default, one decade
per axis, over the knobs any tuning flight uses (:func:`replay.tune.searched_knobs`), the
reference objective regularised as there (relative to the default, plus
:data:`replay.tune.REGULARISATION_PER_DECADE2` per squared decade), a value on its bound
named (``on_bound``). The tuned values are judged on the held-back flights: ``improved``
when their objective, summed, is lower than with the default. Only paths and the knob vector
cross the wire.

:func:`carry_over` takes each flight's own tuned values (the catalogue's ``tune`` rows) and
evaluates them on every other flight: the matrix the fleet report shows.
"""

from __future__ import annotations

import math
import time
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from replay.fleet.tasks import read_flight

if TYPE_CHECKING:
    from distributed import Client


@lru_cache(maxsize=64)
def _objective(path: str, estimator: str, objective: str) -> Any:
    """The flight's objective over the whole flight, kept per worker process."""
    from analysis.estimators.registry import Configs
    from replay.references import preferred_reference, references
    from replay.sensor_inputs import sensor_inputs
    from replay.tune import Objective

    flight = read_flight(path)
    inputs = sensor_inputs(flight, Path(path).name)
    ref = preferred_reference(references(flight, inputs.t0))
    return Objective(inputs, estimator, objective, ref, Configs())


def _knobs(estimator: str, names: tuple[str, ...] | None = None) -> tuple[Any, ...]:
    """The estimator's knobs (:attr:`analysis.estimators.entry.Estimator.knobs`), those named
    only, in its order."""
    from analysis.estimators.registry import estimator as registered

    return tuple(k for k in registered(estimator).knobs if names is None or k.name in names)


def flight_objective(path: str, estimator: str, objective: str,
                     log_values: list[float] | None,
                     knob_names: tuple[str, ...] | None = None) -> float | str:
    """The objective of one flight at ``log_values`` (log10 of the knobs ``knob_names``, all
    of the estimator's when None; None: the default), or the one-line reason the flight
    cannot give it."""
    from analysis.estimators.registry import Configs
    from replay.tune import with_knobs

    try:
        fn = _objective(path, estimator, objective)
        if log_values is None:
            return float(fn.value(Configs()))
        configs = with_knobs(Configs(), estimator, 10.0 ** np.asarray(log_values, dtype=float),
                             _knobs(estimator, knob_names))
        return float(fn.value(configs))
    except Exception as exc:  # a flight that cannot be judged says why, in one line
        return " ".join(str(exc).split()) or type(exc).__name__


def knobs_used(path: str, estimator: str, objective: str) -> tuple[str, ...]:
    """The knobs worth searching on this flight (:func:`replay.tune.searched_knobs`: the
    accelerometer weightings it uses)."""
    from analysis.estimators.registry import Configs
    from replay.tune import searched_knobs

    try:
        fn = _objective(path, estimator, objective)
    except Exception:  # the flight's objective says why; it is left out there
        return ()
    return tuple(k.name for k in searched_knobs(fn.inputs, estimator, Configs()))


def _bounds(knobs: tuple[Any, ...]) -> tuple[np.ndarray, np.ndarray]:
    return np.log10([k.lower for k in knobs]), np.log10([k.upper for k in knobs])


def _start(estimator: str, knobs: tuple[Any, ...]) -> np.ndarray:
    from analysis.estimators.registry import Configs
    from replay.tune import knob_values

    lo, hi = _bounds(knobs)
    return np.clip(np.log10(knob_values(Configs(), estimator, knobs)), lo, hi)


def _on_all(client: Client, paths: list[str], estimator: str, objective: str,
            log_values: list[float] | None,
            knob_names: tuple[str, ...] | None = None) -> list[float | str]:
    n = len(paths)
    futures = client.map(flight_objective, paths, [estimator] * n, [objective] * n,
                         [log_values] * n, [knob_names] * n, pure=False, retries=2)
    return client.gather(futures)


def tune_across(client: Client, paths: list[str], estimator: str = "full",
                objective: str = "reference", holdout: float = 0.4,
                max_evaluations: int = 150) -> dict[str, Any]:
    """Tune one Q/R over the tuning flights, judge on the held-back ones (module doc)."""
    from scipy.optimize import minimize

    from analysis.estimators.registry import Configs
    from replay.tune import ON_BOUND_DECADES, REGULARISATION_PER_DECADE2, qr_lists, with_knobs

    started = time.perf_counter()
    defaults = _on_all(client, list(paths), estimator, objective, None)
    usable = [p for p, v in zip(paths, defaults, strict=True) if isinstance(v, float)]
    left_out = {Path(p).name: v for p, v in zip(paths, defaults, strict=True)
                if isinstance(v, str)}
    if len(usable) < 2:
        raise ValueError(f"--across: {len(usable)} of {len(paths)} flights can be judged by "
                         f"the {objective} objective; at least 2 are needed (one to tune on, "
                         "one to judge on)" + (f": {next(iter(left_out.values()))}"
                                               if left_out else ""))
    held_n = min(len(usable) - 1, max(1, round(holdout * len(usable))))
    tuning, held = usable[:-held_n], usable[-held_n:]
    # the knobs any tuning flight uses, as aliv tune searches them on one flight
    used = set().union(*client.gather(client.map(
        knobs_used, tuning, [estimator] * len(tuning), [objective] * len(tuning),
        pure=False, retries=2)))
    knobs = _knobs(estimator, tuple(used)) or _knobs(estimator)
    names = tuple(k.name for k in knobs)
    lo, hi = _bounds(knobs)
    x0 = _start(estimator, knobs)
    evaluations = [0]
    raw: dict[bytes, float] = {}  # the mean objective itself at each point searched
    regularise = objective == "reference"

    def mean_objective(x: np.ndarray) -> float:
        x = np.clip(x, lo, hi)
        v = raw.get(x.tobytes())
        if v is None:
            values = _on_all(client, tuning, estimator, objective, [float(u) for u in x],
                             names)
            evaluations[0] += 1
            nums = [u for u in values if isinstance(u, float)]
            v = raw[x.tobytes()] = float(np.mean(nums)) if len(nums) == len(values) else 1e6
        if regularise and v < 1e6 and x0_raw:  # as replay.tune regularises one flight
            v = v / max(x0_raw[0], 1e-12) + REGULARISATION_PER_DECADE2 * float(
                np.sum((x - x0) ** 2))
        return v

    simplex = [x0]
    for i in range(x0.size):
        step = np.zeros(x0.size)
        step[i] = 1.0 if x0[i] + 1.0 <= hi[i] else -1.0
        simplex.append(np.clip(x0 + step, lo, hi))
    x0_raw: list[float] = []
    x0_raw.append(mean_objective(x0))
    s0 = mean_objective(x0) if regularise else x0_raw[0]
    f0 = x0_raw[0]
    opt = minimize(mean_objective, x0, method="Nelder-Mead", bounds=list(zip(lo, hi,
                                                                              strict=True)),
                   options={"maxfev": max(1, max_evaluations - 1),
                            "initial_simplex": np.array(simplex), "xatol": 1e-4,
                            "fatol": 1e-7})
    found = float(opt.fun) < s0
    x_best = np.clip(opt.x, lo, hi) if found else x0
    f_best = raw.get(x_best.tobytes(), f0) if found else f0
    tuned = with_knobs(Configs(), estimator, 10.0 ** x_best, knobs) if found else Configs()
    on_bound = [k.name for k, x, a, b in zip(knobs, x_best, lo, hi, strict=True)
                if found and min(x - a, b - x) < ON_BOUND_DECADES]
    judged_before = dict(zip(held, _on_all(client, held, estimator, objective,
                                           [float(v) for v in x0], names), strict=True))
    judged_after = dict(zip(held, _on_all(client, held, estimator, objective,
                                          [float(v) for v in x_best], names), strict=True))
    before = [judged_before[p] for p in held if isinstance(judged_before[p], float)]
    after = [judged_after[p] for p in held if isinstance(judged_after[p], float)]
    Q, R = qr_lists(tuned, estimator)
    return {
        "estimator": estimator, "objective": objective,
        "tuned_on": [Path(p).name for p in tuning], "held_back": [Path(p).name for p in held],
        "left_out": left_out, "objective_before": f0,
        "objective_after": f_best,
        "held_back_objective": {
            Path(p).name: {"before": judged_before[p], "after": judged_after[p]}
            for p in held},
        "held_back_mean": {"before": float(np.mean(before)) if before else None,
                           "after": float(np.mean(after)) if after else None},
        "improved": (bool(np.mean(after) < np.mean(before))
                     if before and len(after) == len(before) else None),
        "Q": Q, "R": R,
        "parameters": {k.name: {"before": float(10.0 ** b), "after": float(10.0 ** a),
                                "bounds": [k.lower, k.upper], "on_bound": k.name in on_bound}
                       for k, b, a in zip(knobs, x0, x_best, strict=True)},
        "on_bound": on_bound,
        "regularisation_per_decade2": REGULARISATION_PER_DECADE2 if regularise else 0.0,
        "configs": tuned,
        "evaluations": evaluations[0], "elapsed_s": round(time.perf_counter() - started, 3),
    }


def carry_over(client: Client, tuned: dict[str, dict[str, float]], paths: dict[str, str],
               estimator: str = "full", objective: str = "reference") -> dict[str, Any]:
    """``matrix[i][j]``: flight i's tuned knobs (``tuned``: name -> knob -> value) on flight
    j (``paths``: name -> path); ``default[j]``: flight j with the default."""
    names = [n for n in tuned if n in paths]
    knobs = _knobs(estimator)
    lo, hi = _bounds(knobs)
    default = _on_all(client, [paths[n] for n in names], estimator, objective, None)
    matrix = []
    for name in names:
        x = [math.log10(tuned[name][k.name]) if tuned[name].get(k.name) else float(s)
             for k, s in zip(knobs, _start(estimator, knobs), strict=True)]
        x = [float(v) for v in np.clip(x, lo, hi)]
        matrix.append(_on_all(client, [paths[n] for n in names], estimator, objective, x))
    num = [[v if isinstance(v, float) else None for v in row] for row in matrix]
    return {"flights": names, "estimator": estimator, "objective": objective,
            "matrix": num, "default": [v if isinstance(v, float) else None
                                          for v in default]}
