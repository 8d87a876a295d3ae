"""The JSON of ``aliv tune --json`` for one flight, built from a :class:`replay.tune.TuneResult`.

One home for it, so that ``aliv tune`` and ``aliv batch --do tune`` (:mod:`replay.fleet`)
print and store the same figures.
"""

from __future__ import annotations

from typing import Any

from analysis.estimators.inputs import SensorInputs
from replay.consistency import rounded
from replay.references import Reference
from replay.tune import TuneResult, qr_lists


def tune_json(result: TuneResult, inputs: SensorInputs, reference: Reference | None,
              name: str) -> dict[str, Any]:
    """``{"estimator", "log", "objective", ..., "Q", "R", "parameters", "improved"}``."""
    Q, R = qr_lists(result.configs, result.estimator)
    return {
        "estimator": result.estimator, "log": name, "objective": result.objective,
        "objective_definition": (
            "sqrt((RMSE_roll^2 + RMSE_pitch^2) / 2) in deg against the "
            f"{reference.kind if reference else '-'} reference"
            if result.objective == "reference"
            else "negative log-likelihood of the attitude filter's innovations per sample"),
        "holdout": result.holdout, "held_back_s": [round(result.t_split, 3),
                                                   round(float(inputs.t[-1]), 3)],
        "objective_before": result.objective_before, "objective_after": result.objective_after,
        "before": result.before.as_json(), "after": result.after.as_json(), "Q": Q, "R": R,
        "parameters": {k: {"before": b, "after": a,
                           "bounds": list(result.bounds.get(k, (None, None))),
                           "on_bound": k in result.on_bound}
                       for k, (b, a) in result.knobs.items()},
        "on_bound": list(result.on_bound),
        "notes": list(result.notes),
        "regularisation_per_decade2": result.regularisation,
        "evaluations": result.evaluations, "elapsed_s": round(result.elapsed_s, 3),
        "held_back_objective": {"before": rounded(result.held_back_before, 6),
                                "after": rounded(result.held_back_after, 6)},
        "improved": result.improved,
    }
