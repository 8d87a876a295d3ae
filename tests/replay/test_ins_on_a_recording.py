"""The inertial EKF on an aliv recording: the whole live chain (the simulated vehicle's
telemetry over UDP, the ground station, the MCAP recorder, the reader), then
``aliv estimate --estimator ins``. The simulator's sensor noise is known, and the vehicle
says it as PX4's EKF2 parameters (EKF2_GYR_NOISE..), so the filter's innovations must be
consistent: each sensor's NIS inside its 95 % bounds about 95 % of the time.

Four times faster than real time: a recording's time base is the ground's clock, and the
reruns read the vehicle's boot clock (t_boot_s) when the two ran at different rates
(replay.rerun.boot_clock_rate); on the ground's clock the IMU samples would be integrated over
a quarter of the time they span."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from aliv.main import main
from analysis.control.flight_params import sensor_noise_params
from analysis.model.sensors import SensorConfig
from flightdata.recording.writer import Recorder
from groundstation.autopilot.endpoint import EndpointConfig, SimSettings, build_simulation
from groundstation.link.connection import RATE_PROFILES, LinkConfig
from groundstation.link.protocol import free_udp_port
from groundstation.station import GroundStation, StationConfig
from replay.estimate import estimate
from replay.formats.reader import open_log
from replay.vehicle_clock import CLOCK_RATE_TOLERANCE
from tests.helpers import flying, wait_for

FLIGHT_S = 40.0  # simulated: the demo's takeoff, steps and turns
SPEED = 4.0  # simulated seconds per wall-clock second
IMU_PERIOD_S = 0.004  # HIGHRES_IMU at 250 Hz


def _last_imu_s(station: GroundStation) -> float:
    """The boot time of the last IMU sample the station has (-inf: none yet)."""
    row = station.latest(1, "imu")
    return -math.inf if row is None else float(row["t_boot_s"])


def _params_fetched(station: GroundStation) -> bool:
    vehicle = station.vehicles.get(1)
    return vehicle is not None and vehicle.params is not None and vehicle.params.table.complete


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, float]]:
    """The recording, and the simulated vehicle's EKF2_* parameters."""
    folder = tmp_path_factory.mktemp("ins_recording")
    port = free_udp_port()
    endpoint = build_simulation(SimSettings(connect=f"udpout:127.0.0.1:{port}",
                                            scenario="demo", seed=3,
                                            endpoint=EndpointConfig(truth=True)))
    recorder = Recorder(folder)
    station = GroundStation(StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{port}",
                                                          rates_hz=RATE_PROFILES["usb"])),
                            recorder=recorder)
    with flying(endpoint, station, SPEED, duration_s=FLIGHT_S):
        # the parameters while the vehicle still answers (a fetch takes a second or two of
        # the flight's ten); then the vehicle stops at FLIGHT_S, and the recording ends when
        # its last IMU sample is in: the same flight however fast the machine flew it
        wait_for(lambda: f"the parameters (vehicle at {endpoint.source.time_s:.1f} s)",
                 lambda: _params_fetched(station), FLIGHT_S / SPEED * 20,
                 step=lambda: station.poll(0.05))
        wait_for(lambda: f"the IMU sample of {FLIGHT_S:g} s (vehicle at "
                 f"{endpoint.source.time_s:.3f} s, station at {_last_imu_s(station):.3f} s)",
                 lambda: _last_imu_s(station) >= FLIGHT_S - 1.5 * IMU_PERIOD_S,
                 FLIGHT_S / SPEED * 20, step=lambda: station.poll(0.05))
    assert station.recorder_error is None
    params = endpoint.source.controller.params
    return recorder.path, {k: params[k] for k in sensor_noise_params(SensorConfig())}


@pytest.mark.realtime
def test_the_inertial_ekf_is_consistent_on_an_aliv_recording(
        recording: tuple[Path, dict[str, float]]) -> None:
    path, noise = recording
    flight = open_log(path)
    assert {k: flight.parameters[k] for k in noise} == pytest.approx(noise, rel=1e-6)
    # per step of EKF2's 10 ms: the 250 Hz gyro's 0.005 rad/s per sample is 0.0032
    assert noise["EKF2_GYR_NOISE"] == pytest.approx(SensorConfig().gyro_noise_rad_s * 0.4**0.5)
    e = estimate(flight, "ins")
    s = e.summary
    assert s["reference"] == "truth"
    assert set(s["inputs_used"]) >= {"velocity", "baro", "gps_height", "mag"}
    assert any("the log's own noise parameters EKF2_GYR_NOISE" in w for w in s["warnings"])
    # the vehicle's clock against the ground's, as fast as the machine let the simulator run
    # (SPEED, or less on a loaded one): the rerun reads the boot clock either way
    imu = flight.topics["imu"]
    # every sample the vehicle sent arrived (a lost one would show here, not as a NIS miss),
    # once the station's stream rates (the usb profile's 250 Hz) had reached it
    t_boot = imu["t_boot_s"]
    assert np.diff(t_boot[t_boot > 1.0]).max() < 1.05 * IMU_PERIOD_S
    rate = (imu["t_boot_s"][-1] - imu["t_boot_s"][0]) / (imu["t"][-1] - imu["t"][0])
    assert abs(rate - 1.0) > 10 * CLOCK_RATE_TOLERANCE
    assert any(f"boot clock ran {rate:.2f} times the recording's" in w for w in s["warnings"])
    for group in ("velocity", "baro", "gps_height", "mag"):
        stats = s["nis"][group]
        assert 0.88 <= stats["inside_95"] <= 0.99, (group, stats)
    assert 0.9 <= s["nis_inside_95"] <= 0.99
    # the receiver gives ground speed and course: two rows
    assert s["nis"]["velocity"]["dof"] == 2
    att = s["attitude_rmse_deg"]
    assert att["roll"] < 0.5 and att["pitch"] < 0.5 and att["yaw"] < 1.0
    assert s["altitude_rmse_m"] < 0.5


@pytest.mark.realtime
def test_the_likelihood_finds_the_sensors_noise_from_px4s_defaults(
        recording: tuple[Path, dict[str, float]], tmp_path: Path, capsys) -> None:
    """``aliv tune --estimator ins`` started from PX4's defaults (a config file, which wins
    over the recording's own EKF2_* values): the innovations' likelihood finds the simulator's
    magnetometer, barometer and GNSS velocity noise, and the innovations become consistent.
    On this 40 s flight at 4x speed: magnetometer 0.00199 G for 0.002, barometer 0.165 m for
    0.168; the gyro's and the accelerometer's are weakly observable here (0.0014 for 0.0032,
    0.081 for 0.063): the velocity's R dominates what they do to the innovations.

    EKF2_GPS_V_NOISE is a floor under the receiver's reported accuracy (0.1 m/s on every
    simulated fix): below 0.1 the likelihood is flat, and the search stops wherever the simplex
    does (0.066 here, 0.052 on a slower machine's recording); the tuner then sets it to the
    receiver's accuracy, which fuses the same, and says so."""
    path, noise = recording
    start = tmp_path / "px4_defaults.toml"
    start.write_text("[ins]\ngyro_noise = 0.015\naccel_noise = 0.35\nmag_noise_gauss = 0.05\n"
                     "baro_noise_m = 3.5\ngps_vel_noise = 0.3\n", encoding="utf-8")
    assert main(["tune", str(path), "--estimator", "ins", "--config", str(start),
                 "--json"]) == 0
    tuned = json.loads(capsys.readouterr().out)
    assert tuned["objective"] == "innovation" and tuned["improved"] is True
    after = {k: v["after"] for k, v in tuned["parameters"].items()}
    assert after["mag_noise_gauss"] == pytest.approx(noise["EKF2_MAG_NOISE"], rel=0.1)
    assert after["baro_noise_m"] == pytest.approx(noise["EKF2_BARO_NOISE"], rel=0.15)
    receiver = noise["EKF2_GPS_V_NOISE"]  # the simulator's receiver states its accuracy
    assert after["gps_vel_noise"] == pytest.approx(receiver, rel=0.2)
    assert after["gps_vel_noise"] >= receiver * (1 - 1e-9)
    assert all("below the smallest accuracy the receiver reported" in n
               for n in tuned["notes"])
    assert tuned["before"]["nis_inside_95"] < 0.5 < 0.9 < tuned["after"]["nis_inside_95"]
