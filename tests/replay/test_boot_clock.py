"""The clock the reruns read: a recording's ground time, or the vehicle's boot clock where the
two ran at different rates (a simulator faster than real time)."""

from __future__ import annotations

import numpy as np
import pytest

from replay.estimate import estimate
from replay.synthetic import synthetic_flight
from replay.vehicle_clock import boot_clock_rate, topic_times

SPEED = 4.0  # simulated seconds per ground second


def _as_recorded(speed: float, reboot: bool = False):
    """The synthetic flight as a ground station would have stamped it: its own times become
    ``t_boot_s`` and ``t`` runs ``speed`` times slower (the station's clock), from 1.8e9 s."""
    flight = synthetic_flight(20.0)
    for name, cols in flight.topics.items():
        boot = np.asarray(cols["t"], dtype=np.float64) - 1.7e9
        cols["t_boot_s"] = boot.copy()
        if reboot and name == "imu":
            cols["t_boot_s"][boot.size // 2:] -= boot[boot.size // 2]  # back to 0
        cols["t"] = 1.8e9 + boot / speed
    return flight


def test_a_faster_simulator_is_read_on_its_boot_clock() -> None:
    flight = _as_recorded(SPEED)
    assert boot_clock_rate(flight) == pytest.approx(SPEED, rel=1e-6)
    imu = flight.topics["imu"]
    assert np.array_equal(topic_times(flight, "imu"), imu["t_boot_s"])
    # a row without a boot stamp is carried onto the boot clock through the IMU's rows
    flight.topics["baro"]["t_boot_s"][3] = np.nan
    baro = topic_times(flight, "baro")
    assert baro[3] == pytest.approx((flight.topics["baro"]["t"][3] - 1.8e9) * SPEED, abs=1e-5)
    fast = estimate(flight, "full").summary
    real = estimate(synthetic_flight(20.0), "full").summary
    assert fast["attitude_rmse_deg"] == pytest.approx(real["attitude_rmse_deg"], abs=1e-3)
    assert any("boot clock ran 4.00 times" in w for w in fast["warnings"])


def test_real_time_and_reboots_keep_the_flights_own_time() -> None:
    assert boot_clock_rate(_as_recorded(1.0)) is None
    assert boot_clock_rate(_as_recorded(1.0005)) is None  # a real clock's drift
    rebooted = _as_recorded(SPEED, reboot=True)
    assert boot_clock_rate(rebooted) is None
    assert np.array_equal(topic_times(rebooted, "imu"), rebooted.topics["imu"]["t"])
    assert boot_clock_rate(synthetic_flight(5.0)) is None  # no t_boot_s at all
