"""A flight on the clock its samples were taken on (the vehicle's boot clock, where a recording's
clock ran at another rate)."""

from __future__ import annotations

import numpy as np

from analysis.estimators.aiding import monotonic as _sorted_unique
from flightdata.flight import FlightLike

#: the boot clock's rate against the flight's t beyond which the estimators read the boot clock
#: (a real vehicle's drifts by parts per million; a busy demo's simulator ran at 0.97)
CLOCK_RATE_TOLERANCE = 0.005


def boot_clock_rate(flight: FlightLike) -> float | None:
    """How fast the vehicle's boot clock ran against the flight's time base ``t``, on the IMU
    rows, when the two differ by more than :data:`CLOCK_RATE_TOLERANCE` (else None).

    A recording's ``t`` is the ground's clock; a simulator run faster than real time (``aliv
    sim --speed 4``) stamps its samples on its own, faster, boot clock, which the recording
    keeps in ``t_boot_s``. The estimators integrate the IMU over the time between samples, so
    they must read the clock the samples were taken on. A real vehicle's clock drifts by parts
    per million, and a reboot (the boot clock going back) leaves ``t`` in charge."""
    imu = flight.topics.get("imu")
    if imu is None or "t_boot_s" not in imu:
        return None
    t = np.asarray(imu["t"], dtype=np.float64)
    tb = np.asarray(imu["t_boot_s"], dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(tb)
    if np.count_nonzero(ok) < 2 or np.count_nonzero(ok) < 0.99 * ok.size:
        return None
    t, tb = t[ok], tb[ok]
    if np.any(np.diff(tb) < 0) or t[-1] <= t[0]:
        return None
    rate = float((tb[-1] - tb[0]) / (t[-1] - t[0]))
    return rate if abs(rate - 1.0) > CLOCK_RATE_TOLERANCE else None


class VehicleClockFlight:
    """A flight seen on the vehicle's boot clock (:func:`on_vehicle_clock`): every topic's
    ``t`` is its ``t_boot_s``, and for rows without one (messages with no stamp) ``t``
    carried onto the boot clock through the IMU's rows; everything else is the flight's own."""

    def __init__(self, flight: FlightLike, rate: float) -> None:
        self._flight = flight
        self.clock_rate = rate
        imu = flight.topics["imu"]
        ground = np.asarray(imu["t"], dtype=np.float64)
        boot = np.asarray(imu["t_boot_s"], dtype=np.float64)
        ok = np.isfinite(ground) & np.isfinite(boot)
        self._boot, self._ground = _sorted_unique(boot[ok], ground[ok])
        self.topics = {name: {**cols, "t": self._boot_times(cols)}
                       for name, cols in flight.topics.items() if "t" in cols}

    def _boot_times(self, cols: dict[str, np.ndarray]) -> np.ndarray:
        carried = np.interp(np.asarray(cols["t"], dtype=np.float64), self._ground, self._boot)
        tb = cols.get("t_boot_s")
        if tb is None:
            return carried
        tb = np.asarray(tb, dtype=np.float64)
        return np.where(np.isfinite(tb), tb, carried)

    def log_time(self, boot_t: float) -> float:
        """A boot-clock time on the flight's own time base."""
        return float(np.interp(boot_t, self._boot, self._ground))

    def has(self, topic: str, *columns: str) -> bool:
        cols = self.topics.get(topic)
        return cols is not None and all(c in cols for c in columns)

    def __getattr__(self, name: str) -> object:
        return getattr(self._flight, name)


def on_vehicle_clock(flight: FlightLike) -> FlightLike:
    """The flight on the clock its samples were taken on: itself, or where the recording's
    clock ran at another rate than the vehicle's (:func:`boot_clock_rate`) a view whose times
    are the boot clock's. Every analysis that integrates or differentiates over time reads
    the flight through it (the reruns' inputs and references, identification, vibration);
    a view is returned as it is."""
    if isinstance(flight, VehicleClockFlight):
        return flight
    rate = boot_clock_rate(flight)
    return flight if rate is None else VehicleClockFlight(flight, rate)


def topic_times(flight: FlightLike, topic: str) -> np.ndarray:
    """A topic's times on the clock :func:`on_vehicle_clock` chooses."""
    return np.asarray(on_vehicle_clock(flight).topics[topic]["t"], dtype=np.float64)
