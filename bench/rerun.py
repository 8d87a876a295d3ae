"""Speed of ``aliv estimate`` and ``aliv tune`` on synthetic flights (compile time excluded).

* ``estimate_1h_s``: :func:`replay.estimate.estimate` (the work of ``aliv estimate`` after the
  log is read: sensor extraction, full EKF with velocity aiding and innovations, altitude KF,
  errors, lags and NIS against the truth) over a 1-hour flight with a 250 Hz IMU (900k
  samples), 50 Hz magnetometer, barometer and truth, 10 Hz local position. Target: <= 2 s.
* ``tune_10min_s`` and ``tune_evaluations``: :func:`replay.tune.tune` of the full EKF against
  the truth on a 10-minute flight of the same kind (150 evaluations at most). Targets:
  <= 30 s with >= 100 evaluations.
* ``estimate_seed_1h_s`` (also as ``estimate_paper_1h_s``, its first name): the same
  estimate with the seed EKF.

``--quick``: 6-minute and 2-minute flights, the times scaled to 1 h and 10 min (linear in
the samples); ``*_measured_s`` give what was measured.
Run: ``python -m bench.rerun [--quick]``.
"""

from __future__ import annotations

import json
import sys
import time

from replay.estimate import estimate
from replay.references import preferred_reference, references
from replay.sensor_inputs import sensor_inputs
from replay.synthetic import synthetic_flight
from replay.tune import tune


def run(quick: bool = False) -> dict:
    est_s = 360.0 if quick else 3600.0
    tune_s = 120.0 if quick else 600.0
    warm = synthetic_flight(20.0, seed=1)
    for kind in ("full", "seed"):
        estimate(warm, kind)  # compile / load the numba caches
    inputs = sensor_inputs(warm)
    tune(inputs, "full", preferred_reference(references(warm, inputs.t0)),
         max_evaluations=3)
    flight = synthetic_flight(est_s, seed=2)
    out: dict = {}
    for kind, key in (("full", "estimate_1h_s"), ("seed", "estimate_paper_1h_s")):
        t0 = time.perf_counter()
        e = estimate(flight, kind)
        dt = time.perf_counter() - t0
        out[key] = round(dt * 3600.0 / est_s, 3)
        out[key.replace("_1h_s", "_measured_s")] = round(dt, 3)
        if kind == "seed":  # the key's old spelling stays, for scripts written against it
            out["estimate_seed_1h_s"] = out[key]
        if kind == "full":
            out["estimate_samples"] = e.summary["samples"]
            out["estimate_roll_rmse_deg"] = e.summary["attitude_rmse_deg"]["roll"]
    del flight
    flight = synthetic_flight(tune_s, seed=3)
    inputs = sensor_inputs(flight)
    ref = preferred_reference(references(flight, inputs.t0))
    t0 = time.perf_counter()
    result = tune(inputs, "full", ref, "reference", max_evaluations=150)
    dt = time.perf_counter() - t0
    out["tune_10min_s"] = round(dt * 600.0 / tune_s, 2)
    out["tune_measured_s"] = round(dt, 2)
    out["tune_evaluations"] = result.evaluations
    out["tune_objective_before_after"] = [round(result.objective_before, 4),
                                          round(result.objective_after, 4)]
    return out


if __name__ == "__main__":
    print(json.dumps(run("--quick" in sys.argv[1:]), indent=2))
