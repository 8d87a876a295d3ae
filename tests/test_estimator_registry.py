"""A new estimator is its own module plus one registration (docs/architecture.md).

A toy complementary filter, registered here through :func:`analysis.estimators.registry.
register` alone, is accepted by ``aliv estimate`` (and its ``--config`` table), ``aliv tune``
(its knobs, the TOML it writes), the ground station's own estimate (``aliv monitor
--ground-estimators``, topic ``ground_estimate_toy``) and the simulated vehicle's controller
(``aliv sim --estimator``). Nothing else in the product names it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from aliv.main import build_parser, main
from analysis.estimators import registry
from analysis.estimators.entry import (
    Estimator,
    HeightConfigs,
    Knob,
    LiveAttitudeFilter,
    LiveSettings,
    RerunOptions,
)
from analysis.estimators.inputs import SensorInputs
from analysis.estimators.results import InnovationGroup, Rerun
from analysis.model.simulated_airframe import SensorReadings
from replay.config import load_configs
from replay.synthetic import SimpleFlight, synthetic_flight
from tests.helpers import FakeClock, encoder, frame, heartbeat, offline_station

TOY = "toy"


@dataclass(frozen=True)
class ToyConfig:
    #: s: how slowly the accelerometer's tilt corrects the integrated gyro
    tau_s: float = 1.0
    #: rad^2: the accelerometer tilt's noise, for the innovations' NIS
    r_tilt: float = 0.01


def _tilt(f: np.ndarray) -> np.ndarray:
    """Roll and pitch of a specific force (N, 3) at rest."""
    return np.column_stack([np.arctan2(-f[:, 1], -f[:, 2]),
                            np.arctan2(f[:, 0], np.hypot(f[:, 1], f[:, 2]))])


def toy_rerun(inputs: SensorInputs, config: ToyConfig, heights: HeightConfigs,
              options: RerunOptions) -> Rerun:
    """The gyro integrated (small angles), its roll and pitch pulled to the accelerometer's
    tilt with time constant tau_s; the pull is the innovation."""
    t, gyro = inputs.t, inputs.gyro
    tilt = _tilt(inputs.accel)
    angles = np.zeros((t.size, 3))
    angles[0, :2] = tilt[0]
    nu = np.zeros((t.size, 2))
    for k in range(1, t.size):
        dt = t[k] - t[k - 1]
        predicted = angles[k - 1] + gyro[k - 1] * dt
        nu[k] = tilt[k] - predicted[:2]
        angles[k] = predicted
        angles[k, :2] += dt / (config.tau_s + dt) * nu[k]
    s_diag = np.full((t.size, 2), config.r_tilt)
    nis = np.sum(nu * nu / s_diag, axis=1)
    group = InnovationGroup(TOY, t, nu, s_diag, nis, np.sum(np.log(s_diag), axis=1),
                            np.full(t.size, 2.0), ("roll", "pitch"))
    return Rerun(TOY, t, angles, None, None, None, None, {TOY: group}, ("gyro", "accel"))


class ToyLive:
    """The same filter, one IMU sample at a time (its altitude stays at the start)."""

    def __init__(self, settings: LiveSettings) -> None:
        self.settings = settings
        self.reset()

    def reset(self) -> None:
        self.ready = False
        self.attitude = np.zeros(3)
        self.gyro_bias = np.zeros(3)
        self.altitude = np.zeros(2)
        self._last: SensorReadings | None = None

    def update(self, r: SensorReadings, linear_accel_ned: np.ndarray | None = None) -> None:
        tilt = _tilt(np.asarray(r.accel_m_s2, dtype=float)[None, :])[0]
        if self._last is None:
            self.attitude[:2] = tilt
        else:
            dt = r.time_s - self._last.time_s
            self.attitude += np.asarray(self._last.gyro_rad_s) * dt
            self.attitude[:2] += dt / (ToyConfig().tau_s + dt) * (tilt - self.attitude[:2])
        self._last = r
        self.ready = True


def _live(settings: LiveSettings) -> LiveAttitudeFilter:
    return ToyLive(settings)


TOY_ENTRY = Estimator(
    name=TOY, title="a toy complementary filter (a test's)", config_type=ToyConfig,
    rerun=toy_rerun, height="altitude_kf",
    knobs=(Knob("tau", "tau_s", (), 0.05, 20.0), Knob("r_tilt", "r_tilt", (), 1e-5, 1.0)),
    qr=lambda c: ([], [c.r_tilt]), parameters=lambda c: [],
    nis_note="NIS groups: the accelerometer's roll and pitch (2 dof)", live=_live)


@pytest.fixture
def toy():
    entry = registry.register(TOY_ENTRY)
    yield entry
    registry.unregister(TOY)


@pytest.fixture
def loader(monkeypatch):
    """``aliv estimate`` and ``aliv tune`` read flights from this dict (name -> flight)."""
    import aliv.commands.estimate as estimate_command
    import aliv.commands.tune as tune_command

    flights: dict[str, SimpleFlight] = {}

    def load(path: str) -> SimpleFlight:
        return flights[Path(path).name]

    monkeypatch.setattr(estimate_command, "load_flight", load)
    monkeypatch.setattr(tune_command, "load_flight", load)
    return flights


def test_aliv_estimate_reruns_a_registered_estimator_with_its_config_table(
        toy, loader, capsys, tmp_path):
    loader["flight.ulg"] = synthetic_flight(20.0, seed=3)
    assert main(["estimate", "flight.ulg", "--estimator", TOY, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["estimator"] == TOY and data["nis_groups"] == TOY_ENTRY.nis_note
    assert data["reference"] == "truth"
    # a toy, but it tracks: a few degrees (the full EKF's is a tenth of one)
    assert data["attitude_rmse_deg"]["roll"] < 8.0 and data["attitude_rmse_deg"]["pitch"] < 8.0
    assert "baro" in data["inputs_used"]  # the altitude KF its entry asks for
    # a [toy] table: a slower pull lets the (bias-free) gyro carry the tilt
    config = tmp_path / "toy.toml"
    config.write_text("[toy]\ntau_s = 5.0\n")
    assert load_configs(config).of(TOY) == ToyConfig(tau_s=5.0)
    assert main(["estimate", "flight.ulg", "--estimator", TOY, "--config", str(config),
                 "--json"]) == 0
    slower = json.loads(capsys.readouterr().out)
    assert slower["attitude_rmse_deg"]["roll"] != data["attitude_rmse_deg"]["roll"]


def test_aliv_tune_searches_a_registered_estimators_knobs(toy, loader, capsys, tmp_path):
    loader["flight.ulg"] = synthetic_flight(30.0, seed=4)
    out = tmp_path / "tuned.toml"
    assert main(["tune", "flight.ulg", "--estimator", TOY, "--max-evaluations", "12",
                 "-o", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["estimator"] == TOY and data["evaluations"] == 12
    assert set(data["parameters"]) == {"tau", "r_tilt"}
    tuned = load_configs(out).of(TOY)
    assert tuned.tau_s == pytest.approx(data["parameters"]["tau"]["after"], rel=1e-9)
    assert "[toy]" in out.read_text()
    # the params file carries the altitude KF's weights, as for any estimator without its own
    assert "KF_ALT_R" in out.with_suffix(".params").read_text()


def test_the_live_station_runs_a_registered_estimator_beside_the_full_ekf(toy):
    from flightdata.mavlink.dialect import mavlink
    from groundstation.ground_estimate import GroundEstimateConfig

    clock = FakeClock()
    station, _ = offline_station(
        clock, ground_estimate=GroundEstimateConfig(kinds=("full", TOY), init_samples=10))
    mav = encoder()
    station.ingest(frame(mav, heartbeat()), clock())
    for i in range(60):  # level and still, rolling 0.1 rad/s
        clock.advance(0.004)
        station.ingest(frame(mav, mavlink.MAVLink_highres_imu_message(
            4000 * (i + 1), 0.0, 0.0, -9.81, 0.1, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.25, 0.0, 0.0,
            20.0, 0x3F | 0x1C0 | 0x200, 0)), clock())
    roll = 0.0  # what the toy makes of 59 steps of 4 ms at 0.1 rad/s, level accelerometer
    rate = float(np.float32(0.1))  # as HIGHRES_IMU carries it
    for _ in range(59):
        roll += rate * 0.004
        roll -= 0.004 / (ToyConfig().tau_s + 0.004) * roll
    row = station.latest(1, "ground_estimate_toy")
    assert row is not None and math.isclose(row["roll"], roll, rel_tol=1e-9)
    assert station.latest(1, "ground_estimate_full") is not None
    ground = station.status()["vehicles"][1]["ground_attitude"]
    assert list(ground) == ["full", TOY] and ground[TOY] is not None


def test_the_command_line_offers_a_registered_estimator_live_and_offline(toy):
    from aliv.commands.monitor import ground_estimators
    from analysis.control.flight_controller import FlightController, FlightControllerConfig

    assert ground_estimators("full,toy") == ("full", TOY)
    assert build_parser(["sim"]).parse_args(["sim", "--estimator", TOY]).estimator == TOY
    for command in ("estimate", "tune", "batch"):
        argv = [command, "x.ulg", "--estimator", TOY]
        assert build_parser(argv).parse_args(argv).estimator == TOY
    controller = FlightController(config=FlightControllerConfig(estimator=TOY))
    assert isinstance(controller.estimator, ToyLive)


def test_an_unregistered_name_is_refused_in_one_line(capsys):
    assert TOY not in registry.names()
    with pytest.raises(SystemExit) as exit_:
        main(["estimate", "flight.ulg", "--estimator", TOY])
    assert exit_.value.code == 2
    assert "invalid choice: 'toy'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="estimator 'toy': expected one of full, seed, ins"):
        registry.estimator(TOY)


def test_the_listing_says_what_the_registry_says():
    """``--help`` reads :mod:`analysis.estimators.listing` (no kernel imported): its built-in
    estimators are the registry's, with the same titles, knobs, live blocks and old names, and
    once the registry is loaded the listing is the registry's own (a toy filter included)."""
    from analysis.estimators import listing

    assert registry.listed() == listing.BUILT_IN, (
        "analysis/estimators/listing.py BUILT_IN must list the registry's estimators as "
        "registry.listed() does")
    assert listing.listed() == registry.listed()


def test_the_help_lists_a_registered_estimator(toy, capsys):
    with pytest.raises(SystemExit):
        main(["tune", "--help"])
    assert "toy: tau, r_tilt" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["monitor", "--help"])
    assert "(full, seed, toy)" in " ".join(capsys.readouterr().out.split())
