"""What the vehicle's own estimate rested on, so that a rerun is compared with it fairly.

PX4's EKF2 logs what it fuses (topic ``estimator_sources``: estimator_status_flags, or the
older control_mode_flags). Its heading may come from the magnetometer, external vision or a
dual-antenna GNSS, its height from the barometer, the GNSS, a range finder or external vision.
aliv's reruns use the magnetometer and the barometer (and the GNSS height), and the INS EKF
also the observations PX4 logged it fused (``estimator_aid_src_*``): where PX4's yaw or height
came from a source the rerun does not have, its estimate is no reference for them, and
:func:`reference_sources` says so (``comparable``).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from analysis.estimators.inputs import (
    HEIGHT_SOURCES,
    LOGGED_AID_OF_SOURCE,
    YAW_SOURCES,
    onboard_source,
)
from flightdata.flight import FlightLike

#: The sources a rerun fuses whatever the log (YAW_SOURCES and HEIGHT_SOURCES: each quantity's,
#: most trusted first).
RERUN_HAS = {"mag_3d", "mag_hdg", "gps_hgt", "baro_hgt"}
#: A source counts as the one used when fused on at least this fraction of the samples.
USED_FRACTION = 0.5


def _fractions(flight: FlightLike) -> dict[str, float] | None:
    table = flight.topics.get("estimator_sources")
    if table is None or "t" not in table or len(table["t"]) == 0:
        return None
    rows = np.ones(len(table["t"]), dtype=bool)
    in_air = np.asarray(table.get("in_air", np.full(rows.size, np.nan)), dtype=float)
    if np.any(in_air == 1.0):
        rows = in_air == 1.0  # what it fused in flight
    out = {}
    for name, values in table.items():
        if name in ("t", "t_boot_s", "sysid", "in_air"):
            continue
        v = np.asarray(values, dtype=float)[rows]
        v = v[np.isfinite(v)]
        if v.size:
            out[name] = round(float(np.mean(v > 0.5)), 3)
    return out


def onboard_fused(flight: FlightLike) -> frozenset[str] | None:
    """The sources the vehicle's EKF fused on at least :data:`USED_FRACTION` of its samples in
    flight (None: the log does not say)."""
    fractions = _fractions(flight)
    if fractions is None:
        return None
    return frozenset(name for name, f in fractions.items() if f >= USED_FRACTION)


def reference_sources(flight: FlightLike, rerun_fused: Iterable[str] = ()
                      ) -> dict[str, object] | None:
    """``{"fused": {source: fraction in flight}, "yaw": source, "height": source,
    "comparable": {"yaw": bool, "height": bool}}``, or None where the log does not say. A
    source is comparable when the rerun fuses it too: the magnetometer, the barometer and the
    GNSS height always, the others where the log has the observations the vehicle fused and
    the rerun took them (``rerun_fused``: its inputs, named as the logged aid sources)."""
    fractions = _fractions(flight)
    if fractions is None:
        return None
    used = frozenset(name for name, f in fractions.items() if f >= USED_FRACTION)
    yaw, height = onboard_source(used, YAW_SOURCES), onboard_source(used, HEIGHT_SOURCES)
    taken = set(rerun_fused)

    def comparable(source: str | None) -> bool:
        return (source is None or source in RERUN_HAS
                or LOGGED_AID_OF_SOURCE.get(source) in taken)

    return {"fused": fractions, "yaw": yaw, "height": height,
            "comparable": {"yaw": comparable(yaw), "height": comparable(height)}}
