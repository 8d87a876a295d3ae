"""What a rerun is compared with: the simulator's truth, or the vehicle's own estimate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightdata.flight import FlightLike
from replay.columns import column, monotonic, stacked
from replay.vehicle_clock import on_vehicle_clock


@dataclass(frozen=True)
class Reference:
    """A reference: ``kind`` "truth" (simulator) or "onboard" (the vehicle's own estimate);
    attitude t (M,) and angles (M, 3) rad, or None; altitude z_t, z (NED down, m) or None."""

    kind: str
    t: np.ndarray | None
    angles: np.ndarray | None
    z_t: np.ndarray | None = None
    z: np.ndarray | None = None


def _euler_reference(flight: FlightLike, topic: str, t0: float
                     ) -> tuple[np.ndarray, np.ndarray] | None:
    if not flight.has(topic, "roll", "pitch", "yaw"):
        return None
    t = column(flight, topic, "t")
    a = stacked(flight, topic, ("roll", "pitch", "yaw"))
    ok = np.all(np.isfinite(a), axis=1) & np.isfinite(t)
    if np.count_nonzero(ok) < 2:
        return None
    tt, a = monotonic(t[ok], a[ok])
    return tt - t0, a


def _z_reference(flight: FlightLike, topic: str, name: str, sign: float, t0: float
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    if not flight.has(topic, name):
        return None
    t, z = column(flight, topic, "t"), sign * column(flight, topic, name)
    ok = np.isfinite(z) & np.isfinite(t)
    if np.count_nonzero(ok) < 2:
        return None
    tt, z = monotonic(t[ok], z[ok])
    return tt - t0, z


def references(flight: FlightLike, t0: float) -> dict[str, Reference]:
    """The references the flight has: "truth" (simulator: truth roll/pitch/yaw, z from
    -alt_m) and "onboard" (the vehicle's attitude, local_position z), by kind, on the clock
    :func:`on_vehicle_clock` chooses (as the inputs)."""
    flight = on_vehicle_clock(flight)
    out: dict[str, Reference] = {}
    for kind, att_topic, z_spec in (("truth", "truth", ("truth", "alt_m", -1.0)),
                                    ("onboard", "attitude", ("local_position", "z", 1.0))):
        att = _euler_reference(flight, att_topic, t0)
        zr = _z_reference(flight, *z_spec, t0)
        if att is None and zr is None:
            continue
        out[kind] = Reference(kind, *(att if att is not None else (None, None)),
                              *(zr if zr is not None else (None, None)))
    return out


def preferred_reference(refs: dict[str, Reference]) -> Reference | None:
    """Truth when the flight has it, else the vehicle's own estimate, else None."""
    for kind in ("truth", "onboard"):
        ref = refs.get(kind)
        if ref is not None and ref.angles is not None:
            return ref
    return refs.get("truth") or refs.get("onboard")
