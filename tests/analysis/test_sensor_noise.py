"""The simulated sensors' noise beside the seed's R, and ``--sensor-noise seed``."""

from __future__ import annotations

import json
import math

import pytest

from aliv.main import main
from analysis.model.sensors import SensorConfig
from analysis.simulation.sensor_noise import noise_beside_r, seed_sensor_noise, sensors_for


def test_the_seeds_r_implies_noisier_sensors_than_the_defaults():
    default = SensorConfig()
    seed = seed_sensor_noise()
    assert seed.accel_noise_m_s2 == pytest.approx(math.sqrt((0.093 + 0.088) / 2))
    assert seed.baro_noise_pa == pytest.approx(20.0)  # (35b): 400 Pa^2
    table = noise_beside_r(default)
    assert table["mag_angle_deg"]["seed_r"] == pytest.approx(math.degrees(math.sqrt(0.054)))
    assert table["mag_angle_deg"]["simulated"] == pytest.approx(0.26, abs=0.01)
    for row in table.values():
        assert row["simulated"] < row["seed_r"] / 2.5  # 3x, 50x and 10x in sigma
    assert seed.gyro_noise_rad_s == default.gyro_noise_rad_s  # R's gyro rows say nothing
    assert sensors_for("default") == default and sensors_for("seed") == seed
    with pytest.raises(ValueError, match="sensor noise 'loud'"):
        sensors_for("loud")


def test_fig_9_with_the_seeds_noise_sees_a_barometer_ten_times_noisier(capsys):
    runs = {}
    for noise in ("default", "seed"):
        assert main(["scenario", "est-altitude", "--sensor-noise", noise, "--json"]) == 0
        runs[noise] = json.loads(capsys.readouterr().out)
    assert runs["seed"]["sensor_noise"]["name"] == "seed"
    assert runs["seed"]["sensor_noise"]["baro_pa"]["simulated"] == pytest.approx(20.0)
    ratio = runs["seed"]["z_measurement_rmse_m"] / runs["default"]["z_measurement_rmse_m"]
    assert ratio == pytest.approx(10.0, rel=0.05)
    assert runs["seed"]["z_rmse_m"] > runs["default"]["z_rmse_m"]  # the KF filters, not cures
    with pytest.raises(SystemExit) as exit_:
        main(["scenario", "est-altitude", "--sensor-noise", "loud"])
    assert exit_.value.code == 2
