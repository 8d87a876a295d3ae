"""What the vehicle's own estimate rested on, so that a rerun is compared with it fairly.

PX4's EKF2 logs what it fuses (topic ``estimator_sources``: estimator_status_flags, or the
older control_mode_flags). Its heading may come from the magnetometer, external vision or a
dual-antenna GNSS, its height from the barometer, the GNSS, a range finder or external vision.
aliv's reruns use the magnetometer and the barometer (and the GNSS height): where PX4's yaw or
height came from a source the rerun does not have, its estimate is no reference for them, and
:func:`reference_sources` says so (``comparable``).
"""

from __future__ import annotations

import numpy as np

from flightdata.flight import FlightLike

#: The sources of each quantity, most trusted first (PX4's own order of preference), and those
#: a rerun fuses too.
YAW_SOURCES = ("ev_yaw", "gps_yaw", "mag_3d", "mag_hdg")
HEIGHT_SOURCES = ("ev_hgt", "rng_hgt", "gps_hgt", "baro_hgt")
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


def _used(fractions: dict[str, float], order: tuple[str, ...]) -> str | None:
    for name in order:
        if fractions.get(name, 0.0) >= USED_FRACTION:
            return name
    return None


def reference_sources(flight: FlightLike) -> dict[str, object] | None:
    """``{"fused": {source: fraction in flight}, "yaw": source, "height": source,
    "comparable": {"yaw": bool, "height": bool}}``, or None where the log does not say."""
    fractions = _fractions(flight)
    if fractions is None:
        return None
    yaw, height = _used(fractions, YAW_SOURCES), _used(fractions, HEIGHT_SOURCES)
    return {"fused": fractions, "yaw": yaw, "height": height,
            "comparable": {"yaw": yaw is None or yaw in RERUN_HAS,
                           "height": height is None or height in RERUN_HAS}}
