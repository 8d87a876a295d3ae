"""``aliv estimate``'s earth field and height inputs, as PX4 gets them (replay/rerun.py):
WMM declination at the first 3D fix unless EKF2_DECL_TYPE clears bit 0, else the log's
EKF2_MAG_DECL; PX4's saved hard iron; the GNSS height as NED down on WGS-84. A small flight
made here (a vehicle at rest at the simulator's home, heading 30 deg true) stands in for a
recording with a GNSS fix."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from analysis.estimators.aiding import earth_field_wmm
from analysis.model.sensors import LISBON_FIELD_NED_GAUSS
from replay.estimate import estimate
from replay.sensor_inputs import sensor_inputs
from tests.helpers import flight_path

HOME = (38.7369, -9.1395, 100.0)
UTC_2026 = 1767225600.0  # 2026-01-01


@dataclass
class StubFlight:
    """What :class:`replay.rerun.FlightLike` asks for."""

    topics: dict[str, dict[str, np.ndarray]]
    parameters: dict[str, float] = field(default_factory=dict)
    format: str = "mcap"
    warnings: list[str] = field(default_factory=list)

    def has(self, topic: str, *columns: str) -> bool:
        return topic in self.topics and all(c in self.topics[topic] for c in columns)


def _flight(params: dict[str, float] | None = None, fix: bool = True,
            climb_m: float = 0.0) -> StubFlight:
    rng = np.random.default_rng(1)
    n = 2500  # 10 s at 250 Hz
    t = np.arange(n) * 0.004
    psi = math.radians(30.0)
    c, s = math.cos(psi), math.sin(psi)
    m = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.asarray(
        LISBON_FIELD_NED_GAUSS)  # S^T n_I, level at heading psi
    imu = {"t": t, "accel_x": 0.05 * rng.standard_normal(n),
           "accel_y": 0.05 * rng.standard_normal(n),
           "accel_z": -9.81 + 0.05 * rng.standard_normal(n),
           **{f"gyro_{a}": 0.002 * rng.standard_normal(n) for a in "xyz"}}
    mag = {"t": t[::5], **{f"mag_{a}": m[i] + 0.001 * rng.standard_normal(t[::5].size)
                           for i, a in enumerate("xyz")}}
    tb = t[::12]
    h = climb_m * tb / t[-1]
    baro = {"t": tb, "pressure_pa": 101325.0 * (1 - (HOME[2] + h) / 44330.0) ** 5.255}
    tg = t[::50]
    gps = {"t": tg, "lat_deg": np.full(tg.size, HOME[0]), "lon_deg": np.full(tg.size, HOME[1]),
           "alt_m": HOME[2] + climb_m * tg / t[-1], "fix_type": np.full(tg.size, 3.0 if fix
                                                                       else 1.0),
           "time_utc_s": UTC_2026 + tg, "epv_m": np.full(tg.size, 0.8)}
    truth = {"t": t, "roll": np.zeros(n), "pitch": np.zeros(n), "yaw": np.full(n, psi)}
    return StubFlight({"imu": imu, "mag": mag, "baro": baro, "gps": gps, "truth": truth},
                      dict(params or {}))


def test_wmm_declination_at_the_fix_gives_true_heading():
    e = estimate(_flight(), "full")
    wmm = earth_field_wmm(*HOME, 2026.0)
    assert e.inputs.declination_source == "wmm"
    assert abs(e.inputs.declination_rad - wmm.declination_rad) < 1e-6
    assert e.inputs.earth_field.model == "WMM_2025.COF"
    assert e.summary["attitude_rmse_deg"]["yaw"] < 0.2  # true heading, not magnetic
    # without the lookup the heading is magnetic (true minus the declination): 1.0 deg off
    off = estimate(_flight(fix=False), "full")
    assert off.inputs.declination_source == "none"
    assert abs(off.summary["attitude_mean_deg"]["yaw"] + math.degrees(wmm.declination_rad)
               ) < 0.2


def test_declination_rule_follows_px4_parameters():
    # EKF2_DECL_TYPE without bit 0: PX4 uses its EKF2_MAG_DECL, not the lookup
    inp = sensor_inputs(_flight({"EKF2_DECL_TYPE": 2, "EKF2_MAG_DECL": 5.0}))
    assert inp.declination_source == "EKF2_MAG_DECL"
    assert abs(math.degrees(inp.declination_rad) - 5.0) < 1e-9
    inp = sensor_inputs(_flight({"EKF2_DECL_TYPE": 7, "EKF2_MAG_DECL": 5.0}))
    assert inp.declination_source == "wmm"
    inp = sensor_inputs(_flight({"EKF2_MAG_DECL": 5.0}, fix=False))
    assert inp.declination_source == "EKF2_MAG_DECL"
    # PX4 1.11's saved hard iron, for the sensor it names
    inp = sensor_inputs(_flight({"EKF2_MAGBIAS_ID": 592905, "EKF2_MAGBIAS_X": 0.01,
                                 "EKF2_MAGBIAS_Y": -0.02, "EKF2_MAGBIAS_Z": 0.03}))
    assert inp.mag_bias0_gauss == (0.01, -0.02, 0.03)
    assert sensor_inputs(_flight()).mag_bias0_gauss is None


def test_gnss_height_on_wgs84_and_the_height_filter():
    e = estimate(_flight(climb_m=3.0), "full")
    inp = e.inputs
    assert inp.gps_height_t is not None
    climb = 3.0 * inp.gps_height_t / 9.996  # the fixes' heights above the first (m)
    assert np.max(np.abs(inp.gps_height_z + climb)) < 1e-3
    assert "gps_height" in e.rerun.inputs_used and "gps_height" in e.rerun.groups
    assert abs(e.rerun.z[-1] + 3.0) < 0.3


@pytest.mark.reallogs
def test_the_vehicles_own_yaw_resets_are_named():
    """PX4 resets its yaw when it aligns the heading in flight (quadrotor_local: -6.3 deg at
    20.6 s, vehicle_attitude's quat_reset_counter and delta_q_reset); the figures against
    its estimate include the jump, and aliv estimate says so."""
    from aliv.commands.common import load_flight

    est = estimate(load_flight(flight_path("ulog/quadrotor_local.ulg")), "full")
    resets = est.summary["onboard_yaw_resets"]
    assert len(resets) == 1
    assert resets[0]["t"] == pytest.approx(20.6, abs=0.1)
    assert resets[0]["yaw_deg"] == pytest.approx(-6.3, abs=0.1)
    assert any("reset its yaw once in the compared window (-6.3 deg)" in w
               for w in est.summary["warnings"])
