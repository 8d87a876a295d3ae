"""``aliv estimate`` as a function: a flight in, the rerun and its figures out.

:func:`estimate` = :func:`replay.rerun.sensor_inputs` + :func:`replay.rerun.rerun` +
:func:`replay.metrics.summarize` against the preferred reference (truth, else the vehicle's
own estimate, else none). Its ``summary`` is the JSON of the command:
``{"estimator", "samples", "reference", "attitude_rmse_deg": {"roll", "pitch", "yaw"},
"altitude_rmse_m", "nis_inside_95", "elapsed_s", ...}`` with the maximum and mean errors,
``lag_ms``, per-group NIS, ``inputs_used``, what the log offered and the notes.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from analysis.estimators.inputs import SensorInputs
from analysis.estimators.offline import rerun
from analysis.estimators.registry import Configs
from analysis.estimators.registry import estimator as registered
from analysis.estimators.results import Rerun
from flightdata.flight import FlightLike
from replay.metrics import summarize
from replay.onboard_innovations import onboard_innovations
from replay.reference_sources import reference_sources
from replay.references import Reference, preferred_reference, references
from replay.sensor_inputs import describe_inputs, sensor_inputs
from replay.vehicle_clock import topic_times


@dataclass(frozen=True)
class Estimate:
    inputs: SensorInputs
    rerun: Rerun
    reference: Reference | None
    references: dict[str, Reference]
    summary: dict


def onboard_yaw_resets(flight: FlightLike, t0: float) -> list[dict[str, float]]:
    """The vehicle's own yaw resets (``attitude.yaw_reset``, ULogs): ``{"t": s from t0,
    "yaw_deg"}`` each."""
    if not flight.has("attitude", "yaw_reset"):
        return []
    att = flight.topics["attitude"]
    step = np.asarray(att["yaw_reset"], dtype=np.float64)
    at = np.flatnonzero(np.isfinite(step) & (step != 0.0))
    t = topic_times(flight, "attitude")
    return [{"t": round(float(t[i] - t0), 3), "yaw_deg": round(math.degrees(step[i]), 2)}
            for i in at]


def estimate(flight: FlightLike, estimator: str = "full", configs: Configs | None = None,
             name: str = "", use_mag: bool = True, use_velocity: bool = True) -> Estimate:
    """Rerun ``estimator`` and the altitude KF over the flight and compare (module doc)."""
    started = time.perf_counter()
    entry = registered(estimator)
    estimator = entry.name
    inputs = sensor_inputs(flight, name)
    refs = references(flight, inputs.t0)
    ref = preferred_reference(refs)
    res = rerun(inputs, estimator, configs, use_mag=use_mag, use_velocity=use_velocity)
    summ = summarize(res, ref)
    data = {"estimator": estimator, **summ.as_json()}
    others = {kind: summarize(res, r, lags=False).as_json() for kind, r in refs.items()
              if ref is not None and kind != ref.kind}
    warnings = [*flight.warnings, *inputs.notes, *res.notes]
    resets = onboard_yaw_resets(flight, inputs.t0)
    if resets:
        inside = [r for r in resets if summ.attitude is None
                  or summ.attitude.t_from <= r["t"] <= summ.attitude.t_to]
        if inside and ref is not None and ref.kind == "onboard":
            sizes = ", ".join(f"{r['yaw_deg']:+.1f}" for r in inside[:6])
            times = "once" if len(inside) == 1 else f"{len(inside)} times"
            warnings.append(f"the vehicle's estimate reset its yaw {times} in the compared "
                            f"window ({sizes} deg): it jumps there, and the yaw figures "
                            "against it include the jumps")
    if ref is None:
        warnings.append("no reference (neither truth nor the vehicle's own attitude): errors "
                        "are null")
    sources = reference_sources(flight, res.inputs_used)
    if sources is not None and ref is not None and ref.kind == "onboard":
        _not_comparable(data, sources, warnings)
    data.update(
        elapsed_s=round(time.perf_counter() - started, 3),
        log=name or None, duration_s=round(float(inputs.t[-1] - inputs.t[0]), 3),
        inputs_used=list(res.inputs_used), inputs=describe_inputs(inputs),
        nis_groups=entry.nis_note, onboard_yaw_resets=resets, reference_sources=sources,
        onboard_innovations=onboard_innovations(flight, res),
        other_references={k: {key: v[key] for key in (
            "attitude_rmse_deg", "attitude_max_deg", "altitude_rmse_m")}
            for k, v in others.items()},
        warnings=warnings)
    return Estimate(inputs, res, ref, refs, data)


def _not_comparable(data: dict, sources: dict, warnings: list[str]) -> None:
    """Where the vehicle's yaw or height rested on a source the rerun lacks (external vision, a
    GNSS heading, a range finder), its figures against the rerun are moved to
    ``not_comparable`` (null in their usual places) and a warning names the source."""
    moved: dict[str, object] = {}
    comparable = sources["comparable"]
    if not comparable["yaw"]:
        for key in ("attitude_rmse_deg", "attitude_max_deg", "attitude_mean_deg"):
            if isinstance(data.get(key), dict) and "yaw" in data[key]:
                moved[f"{key}.yaw"] = data[key]["yaw"]
                data[key]["yaw"] = None
        warnings.append(f"the vehicle's yaw rests on {sources['yaw']}, which the rerun does not "
                        "fuse: the yaw figures against it are not comparable (not_comparable)")
    if not comparable["height"]:
        for key in ("altitude_rmse_m", "altitude_max_m", "altitude_offset_m"):
            if key in data:
                moved[key] = data[key]
                data[key] = None
        warnings.append(f"the vehicle's height rests on {sources['height']}, which the rerun "
                        "does not fuse: the height figures against it are not comparable "
                        "(not_comparable)")
    if moved:
        data["not_comparable"] = moved
