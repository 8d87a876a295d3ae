"""The ground's full EKF, velocity-aided from LOCAL_POSITION_NED: the causal derivative on its
own, and the x-step of the seed's fig 6 flown by the simulated vehicle (a real ``aliv sim``
process), where an unaided ground estimate tilts 3-4 degrees away from the vehicle's."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from groundstation.ground_estimate import GroundEstimate, GroundEstimateConfig
from groundstation.link.connection import RATE_PROFILES, LinkConfig
from groundstation.link.protocol import free_udp_port
from groundstation.station import GroundStation, StationConfig
from tests.helpers import wait_for

ALIV = str(Path(sys.executable).with_name("aliv"))


def test_the_live_derivative_is_the_slope_of_the_last_window_and_only_while_fresh():
    est = GroundEstimate(1, GroundEstimateConfig(velocity_window_s=0.3))
    a = np.array([0.5, -1.0, 0.2])
    for k in range(30):  # 30 Hz velocities, a constant acceleration
        t = k / 30
        est.velocity(t, tuple(a * t + [1.0, 2.0, 0.0]))
    np.testing.assert_allclose(est._linear_accel(29 / 30 + 0.004), a, atol=1e-9)
    assert est._linear_accel(29 / 30 + 0.25) is None  # the newest velocity is stale
    est.velocity(0.5, (9.0, 9.0, 9.0))  # older than the newest: a causal slope ignores it
    np.testing.assert_allclose(est._linear_accel(29 / 30 + 0.004), a, atol=1e-9)
    off = GroundEstimate(1, GroundEstimateConfig(velocity_window_s=None))
    off.velocity(0.0, (0.0, 0.0, 0.0))
    assert off._linear_accel(0.0) is None


@pytest.mark.realtime
def test_in_the_x_step_the_ground_estimate_stays_within_a_degree_of_the_vehicles():
    port = free_udp_port()
    station = GroundStation(StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{port}",
                                                          rates_hz=RATE_PROFILES["usb"])))
    sim = subprocess.Popen([ALIV, "sim", "--scenario", "x-step", "--connect",
                            f"udpout:127.0.0.1:{port}", "--duration", "25", "--speed", "2",
                            "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           text=True)
    try:
        wait_for("the simulated flight to end", lambda: sim.poll() is not None, 300.0,
                 step=lambda: station.poll(0.02))
        for _ in range(10):
            station.poll(0.02)  # what is still queued
        assert sim.returncode == 0, sim.stderr.read()
        att = station.buffer(1, "attitude").all()
        ground = station.buffer(1, "ground_estimate_full").all()
        pos = station.buffer(1, "local_position").all()
    finally:
        station.close()
    t = ground["t_boot_s"]
    x = np.interp(t, pos["t_boot_s"], pos["x"])
    assert x.max() - x.min() > 1.5  # the step was flown
    airborne = t > 6.0  # after the take-off
    for angle in ("roll", "pitch"):
        vehicle = np.interp(t, att["t_boot_s"], att[angle])
        error = np.degrees(np.abs(ground[angle] - vehicle))[airborne]
        assert error.max() < 1.0, (angle, error.max())
    assert station.vehicles[1].estimate.aided_samples > 1000
