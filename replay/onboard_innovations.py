"""PX4's own innovations and test ratios beside the rerun's, per aid source.

PX4's EKF2 logs, for every aid source it handles (topics ``aid_<name>``, from
``estimator_aid_src_<name>``), the innovation, its variance and the test ratio
``innovation^2 / (gate^2 innovation_variance)`` that its gate compares with 1. A rerun that
fuses the same measurement records its own innovations (:class:`InnovationGroup`); set side by
side they say whether the rerun sees the sensor as PX4 did: the same size of innovation, the
same share inside the gate. Per source, over the whole flight:

* ``px4``: samples, fused and rejected fractions, the innovation's RMS per axis, the mean of
  ``innovation^2 / innovation_variance`` per axis (1 for a consistent filter), the test
  ratio's mean and maximum (over the axes), and the gate those imply (sigmas);
* ``rerun`` (where the rerun has the group, ``rerun_group``): its samples, innovation RMS, mean
  ``nu^2 / S`` per axis, and the test ratio its innovations would have under PX4's gate.

The signs differ (PX4: predicted minus observed; aliv: observed minus predicted); nothing here
depends on them.
"""

from __future__ import annotations

import numpy as np

from analysis.estimators.results import InnovationGroup, Rerun
from flightdata import schema
from flightdata.flight import FlightLike, JsonValue
from replay.columns import column

#: The rerun's group that fuses each PX4 aid source's measurement (the velocity group fuses
#: the GNSS's or the vision's velocity: whichever the rerun's inputs name).
RERUN_GROUP = {"ev_pos": "ev_pos", "ev_hgt": "ev_hgt", "ev_yaw": "ev_yaw", "rng_hgt": "rng_hgt",
               "gnss_yaw": "gnss_yaw", "baro_hgt": "baro", "gnss_hgt": "gps_height",
               "mag": "mag"}


def _round(values: np.ndarray | float, digits: int = 4) -> JsonValue:
    array = np.atleast_1d(np.asarray(values, dtype=np.float64))
    out = [round(float(v), digits) if np.isfinite(v) else None for v in array]
    return out if np.ndim(values) else out[0]


def _px4_side(flight: FlightLike, name: str, dim: int) -> dict[str, JsonValue] | None:
    topic = f"{schema.AID_TOPIC_PREFIX}{name}"
    axes = schema.aid_columns(dim)
    if not flight.has(topic, *(f"innovation{a}" for a in axes)):
        return None
    innov = np.column_stack([column(flight, topic, f"innovation{a}") for a in axes])
    var = np.column_stack([column(flight, topic, f"innovation_variance{a}") for a in axes])
    ratio = np.column_stack([column(flight, topic, f"test_ratio{a}") for a in axes])
    ok = np.all(np.isfinite(innov), axis=1) & np.all(var > 0, axis=1)
    if not ok.any():
        return None
    innov, var, ratio = innov[ok], var[ok], ratio[ok]
    fused = column(flight, topic, "fused")[ok] if flight.has(topic, "fused") else None
    rejected = column(flight, topic, "rejected")[ok] if flight.has(topic, "rejected") else None
    finite_ratio = np.where(np.isfinite(ratio), ratio, np.nan)
    # the gate PX4 used: test_ratio = innovation^2 / (gate^2 innovation_variance)
    positive = np.isfinite(ratio) & (ratio > 0)
    gate2 = (innov[positive] ** 2 / (var[positive] * ratio[positive]))
    gate = float(np.sqrt(np.median(gate2))) if gate2.size else None
    max_ratio = np.nanmax(finite_ratio, axis=1) if np.isfinite(finite_ratio).any() else None
    return {
        "samples": int(innov.shape[0]),
        "fused_fraction": None if fused is None else _round(np.mean(fused > 0.5), 3),
        "rejected_fraction": None if rejected is None else _round(np.mean(rejected > 0.5), 3),
        "innovation_rms": _round(np.sqrt(np.mean(innov ** 2, axis=0))),
        "normalised_sq_mean": _round(np.mean(innov ** 2 / var, axis=0)),
        "test_ratio_mean": None if max_ratio is None else _round(np.nanmean(max_ratio)),
        "test_ratio_max": None if max_ratio is None else _round(np.nanmax(max_ratio)),
        "gate_sigmas": None if gate is None else round(gate, 3),
    }


def _rerun_side(group: InnovationGroup, gate: float | None) -> dict[str, JsonValue]:
    nu, s = np.asarray(group.nu, dtype=np.float64), np.asarray(group.s_diag, dtype=np.float64)
    s = np.where(s > 0, s, np.nan)
    ok = np.any(np.isfinite(nu) & np.isfinite(s), axis=1)  # a row not fused is NaN
    nu, s = nu[ok], s[ok]
    out: dict[str, JsonValue] = {
        "samples": int(nu.shape[0]),
        "innovation_rms": _round(np.sqrt(np.nanmean(nu ** 2, axis=0))) if nu.size else None,
        "normalised_sq_mean": _round(np.nanmean(nu ** 2 / s, axis=0)) if nu.size else None}
    if gate is not None and nu.size:
        ratio = np.nanmax(nu ** 2 / (gate * gate * s), axis=1)
        out.update(test_ratio_mean=_round(np.mean(ratio)), test_ratio_max=_round(np.max(ratio)),
                   over_gate_fraction=_round(np.mean(ratio > 1.0), 3))
    return out


def onboard_innovations(flight: FlightLike, rerun: Rerun) -> dict[str, JsonValue] | None:
    """PX4's innovations and test ratios per aid source, with the rerun's beside (module
    doc); None where the log has no aid source topics."""
    groups = dict(RERUN_GROUP)
    velocity = "ev_vel" if "ev_vel" in rerun.inputs_used else "gnss_vel"
    groups[velocity] = "velocity"
    out: dict[str, JsonValue] = {}
    for name, dim, _, _ in schema.AID_SOURCES:
        px4 = _px4_side(flight, name, dim)
        if px4 is None:
            continue
        group = rerun.groups.get(groups.get(name, ""))
        gate = px4["gate_sigmas"]
        out[name] = {"px4": px4, "rerun_group": None if group is None else group.name,
                     "rerun": None if group is None else _rerun_side(
                         group, gate if isinstance(gate, float) else None)}
    return out or None
