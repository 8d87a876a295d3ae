"""The INS EKF rerun (``aliv estimate --estimator ins``, :mod:`replay.rerun_ins`): which
velocity it fuses and what its notes say of it, the flight without a velocity or without a
height, whose noise parameters win (a config file's ``[ins]`` keys over the log's ``EKF2_*``,
the log's over PX4's defaults), and the command line.

The flights are built in memory (:func:`replay.synthetic.synthetic_flight`, plus a GNSS
receiver's ``gps`` topic made here from its truth); one test reads a real log (reallogs).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from aliv.main import main
from analysis.estimators.filters.ins import INS_KNOBS, ins_config, knob_floors
from analysis.estimators.ins_ekf import InsEkfConfig
from analysis.estimators.offline import rerun
from analysis.estimators.registry import Configs, estimator
from analysis.estimators.results import Rerun
from replay.config import load_configs
from replay.estimate import estimate
from replay.formats.reader import open_log
from replay.sensor_inputs import sensor_inputs
from replay.synthetic import SimpleFlight, synthetic_flight
from replay.tune import raised_to_floors
from tests import helpers

DURATION_S = 20.0
GPS_HZ = 5.0  # half local_position's 10 Hz: the velocity group's size says which was fused
SITE = (38.7369, -9.1395)
EARTH_RADIUS_M = 6_371_000.0


def _flight(seed: int = 1) -> SimpleFlight:
    return synthetic_flight(DURATION_S, seed=seed)


def with_gps(flight: SimpleFlight, vertical: bool = True, seed: int = 0) -> SimpleFlight:
    """``flight`` with a receiver's gps topic at GPS_HZ: the truth with the noise it reports
    (0.1 m/s, 0.5 m, 0.8 m); ``vertical`` False: ground speed and course only (no vd, as in
    GPS_RAW_INT)."""
    rng = np.random.default_rng(seed)
    truth, lp = flight.topics["truth"], flight.topics["local_position"]
    every = round(len(truth["t"]) / (DURATION_S * GPS_HZ))
    k = np.arange(0, len(truth["t"]), every)
    t, n = truth["t"][k], k.size
    x, y = (np.interp(t, lp["t"], lp[c]) + 0.5 * rng.standard_normal(n) for c in ("x", "y"))
    vel = {c: truth[c][k] + 0.1 * rng.standard_normal(n) for c in ("vn", "ve", "vd")}
    if not vertical:
        vel["vd"] = np.full(n, np.nan)
    gps = {"t": t, "t_boot_s": truth["t_boot_s"][k], "sysid": np.ones(n),
           "lat_deg": SITE[0] + np.degrees(x / EARTH_RADIUS_M),
           "lon_deg": SITE[1] + np.degrees(y / (EARTH_RADIUS_M * math.cos(math.radians(SITE[0])))),
           "alt_m": truth["alt_m"][k] + 0.8 * rng.standard_normal(n), **vel,
           "vel_valid": np.full(n, 1.0 if vertical else 0.0),
           "speed_accuracy_m_s": np.full(n, 0.1), "eph_m": np.full(n, 0.5),
           "epv_m": np.full(n, 0.8), "fix_type": np.full(n, 3.0), "satellites": np.full(n, 12.0),
           "time_utc_s": np.full(n, np.nan)}
    return replace(flight, topics={**flight.topics, "gps": gps})


def without(flight: SimpleFlight, topic: str, *columns: str) -> SimpleFlight:
    """``flight`` less ``topic`` (all of it, or only ``columns`` of it)."""
    topics = dict(flight.topics)
    if columns:
        topics[topic] = {k: v for k, v in topics[topic].items() if k not in columns}
    else:
        del topics[topic]
    return replace(flight, topics=topics)


def ins(flight: SimpleFlight, configs: Configs | None = None) -> Rerun:
    return rerun(sensor_inputs(flight), "ins", configs)


def notes_about(res: Rerun, text: str) -> list[str]:
    return [n for n in res.notes if text in n]


# --- which velocity ------------------------------------------------------------------------
def test_the_receivers_velocity_is_preferred_over_local_position():
    flight = with_gps(_flight())  # local_position has its velocity too (10 Hz)
    res = ins(flight)
    assert "velocity" in res.inputs_used
    assert not notes_about(res, "local_position")
    vel = res.groups["velocity"]
    fixes = len(flight.topics["gps"]["t"])
    assert fixes - 2 <= vel.t.size <= fixes  # the receiver's fixes, not local_position's
    assert np.all(vel.dof == 3)  # its down velocity too


def test_a_note_names_the_receivers_velocity_when_it_is_fused():
    res = ins(with_gps(_flight()))
    assert notes_about(res, "GNSS") or notes_about(res, "receiver"), res.notes


def test_a_receiver_with_ground_speed_only_fuses_two_rows_and_says_so():
    flight = with_gps(_flight(), vertical=False)
    res = ins(flight)
    assert notes_about(res, "ground speed and course only")
    assert not notes_about(res, "local_position")
    vel = res.groups["velocity"]
    assert vel.t.size <= len(flight.topics["gps"]["t"]) and np.all(vel.dof == 2)


def test_only_local_position_says_it_is_the_vehicles_own_estimate():
    res = ins(_flight())  # synthetic flights have no gps topic
    (note,) = notes_about(res, "velocity from local_position")
    assert "the vehicle's own estimate" in note
    vel = res.groups["velocity"]
    assert vel.t.size >= 0.9 * DURATION_S * 10  # local_position's 10 Hz
    assert "velocity" in res.inputs_used


def test_no_velocity_says_so_and_holds_a_fake_position():
    res = ins(without(_flight(), "local_position", "vx", "vy", "vz"))
    (note,) = notes_about(res, "no velocity")
    assert "fake position" in note
    assert "velocity" not in res.inputs_used and "velocity" not in res.groups
    assert np.all(np.isfinite(res.angles))
    assert res.z is not None  # the barometer still gives the height


def test_no_barometer_and_no_gnss_height_gives_no_altitude():
    flight = without(_flight(), "baro")
    res = ins(flight)
    assert res.z is None and res.z_t is None and res.z_dot is None
    assert notes_about(res, "no barometer or GNSS height: no altitude estimate")
    assert not {"baro", "gps_height"} & set(res.inputs_used)
    summary = estimate(flight, "ins").summary
    assert summary["altitude_rmse_m"] is None  # the truth has an altitude: none to compare
    assert summary["attitude_rmse_deg"]["roll"] is not None
    assert json.loads(json.dumps(summary))["altitude_rmse_m"] is None  # null in the JSON


def test_a_gnss_height_alone_gives_an_altitude():
    res = ins(without(with_gps(_flight()), "baro"))
    assert res.z is not None and "gps_height" in res.inputs_used
    assert "gps_height" in res.groups and "baro" not in res.groups
    assert not notes_about(res, "no altitude estimate")


# --- whose noise parameters --------------------------------------------------------------
LOG_PARAMS = {"EKF2_GYR_NOISE": 0.03, "EKF2_ACC_NOISE": 0.5, "EKF2_GBIAS_INIT": 0.2}


def test_a_config_files_ins_keys_win_over_the_logs_and_the_logs_over_the_defaults(tmp_path):
    toml = tmp_path / "ins.toml"
    toml.write_text("[ins]\ngyro_noise = 0.02\n")
    configs = load_configs(toml)
    assert configs.of("ins").fixed == ("gyro_noise",)
    flight = replace(_flight(), parameters=dict(LOG_PARAMS))
    inputs = sensor_inputs(flight)
    config, taken = ins_config(inputs, configs.of("ins"))
    defaults = InsEkfConfig()
    assert config.gyro_noise == 0.02  # the file's
    assert config.accel_noise == 0.5 != defaults.accel_noise  # the log's
    assert config.p0[4] == 0.2 != defaults.p0[4]  # the log's EKF2_GBIAS_INIT
    assert config.baro_noise_m == defaults.baro_noise_m  # neither names it: PX4's default
    assert set(taken) == {"EKF2_ACC_NOISE", "EKF2_GBIAS_INIT"}
    res = ins(flight, configs)
    (note,) = notes_about(res, "the log's own noise parameters")
    assert "EKF2_ACC_NOISE" in note and "EKF2_GYR_NOISE" not in note
    # the rerun is the one of a log that never had the parameter the file overrides
    params = {k: v for k, v in LOG_PARAMS.items() if k != "EKF2_GYR_NOISE"}
    same = ins(replace(flight, parameters=params), configs)
    assert np.array_equal(res.angles, same.angles) and np.array_equal(res.z, same.z)


def test_without_a_config_file_the_logs_parameters_change_the_rerun():
    flight = _flight()
    plain = ins(flight)
    logged = ins(replace(flight, parameters=dict(LOG_PARAMS)))
    assert not notes_about(plain, "the log's own noise parameters")
    assert notes_about(logged, "EKF2_GYR_NOISE")
    assert not np.array_equal(plain.angles, logged.angles)


# --- the command line ----------------------------------------------------------------------
@pytest.mark.reallogs
def test_estimate_ins_on_a_real_log_gives_the_nis_per_sensor(capsys):
    log = helpers.flight_path("ulog/sample_px4_events.ulg")
    assert main(["estimate", str(log), "--estimator", "ins", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["estimator"] == "ins"
    assert set(summary["nis"]) == {"velocity", "baro", "gps_height", "mag"}
    assert all(group["samples"] > 0 for group in summary["nis"].values())
    assert summary["nis"]["velocity"]["dof"] == 3  # PX4 logs the receiver's NED velocity
    assert not [w for w in summary["warnings"] if "local_position" in w]
    assert summary["altitude_rmse_m"] is not None


@pytest.mark.reallogs
def test_tune_ins_writes_px4s_own_parameters_that_estimate_then_uses(tmp_path, capsys):
    """``aliv tune --estimator ins``: PX4's EKF2 noise parameters, searched within PX4's ranges
    from the log's own values by the innovations' likelihood, written as a TOML and as
    EKF2_* parameters a PX4 takes; ``aliv estimate --config`` then runs with them, not with
    the log's."""
    log = str(helpers.flight_path("ulog/sample_px4_events.ulg"))
    out = tmp_path / "tuned.toml"
    assert main(["tune", log, "--estimator", "ins", "--max-evaluations", "30", "-o", str(out),
                 "--json"]) == 0
    tuned = json.loads(capsys.readouterr().out)
    assert tuned["estimator"] == "ins" and tuned["objective"] == "innovation"
    params = tuned["parameters"]
    assert set(params) == {"gyro_noise", "accel_noise", "mag_noise_gauss", "baro_noise_m",
                           "gps_vel_noise"}
    for knob in params.values():
        low, high = knob["bounds"]
        assert low <= knob["after"] <= high
    assert params["gyro_noise"]["before"] == pytest.approx(
        sensor_inputs(open_log(Path(log))).ekf2_params["EKF2_GYR_NOISE"])  # the log's own
    rows = [line.split("\t") for line in out.with_suffix(".params").read_text().splitlines()
            if line and not line.startswith("#")]
    written = {name: float(value) for _, _, name, value, _ in rows}
    assert written == pytest.approx({"EKF2_GYR_NOISE": params["gyro_noise"]["after"],
                                     "EKF2_ACC_NOISE": params["accel_noise"]["after"],
                                     "EKF2_MAG_NOISE": params["mag_noise_gauss"]["after"],
                                     "EKF2_BARO_NOISE": params["baro_noise_m"]["after"],
                                     "EKF2_GPS_V_NOISE": params["gps_vel_noise"]["after"]})
    assert main(["estimate", log, "--estimator", "ins", "--config", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    taken = " ".join(w for w in summary["warnings"] if "noise parameters" in w)
    assert "EKF2_GYR_NOISE" not in taken and "EKF2_GYR_B_NOISE" in taken



def test_a_gnss_velocity_noise_below_the_receivers_accuracy_fuses_the_same_and_is_raised():
    """EKF2 fuses the receiver's velocity with max(sacc, EKF2_GPS_V_NOISE): below the
    accuracy the receiver reports (0.1 m/s here) the knob changes no innovation, so the tuner
    raises a value found there to that accuracy, and says so."""
    flight = with_gps(_flight(), vertical=False)
    inputs = sensor_inputs(flight)
    floors = knob_floors(inputs)
    assert floors == {"gps_vel_noise": pytest.approx(0.1)}
    assert estimator("full").knob_floors(inputs) == {}

    def velocity_nis(noise: float) -> np.ndarray:
        config = replace(InsEkfConfig(), gps_vel_noise=noise, fixed=("gps_vel_noise",))
        return ins(flight, Configs(ins=config)).groups["velocity"].nis

    assert np.array_equal(velocity_nis(0.02), velocity_nis(0.1))
    assert not np.allclose(velocity_nis(0.3), velocity_nis(0.1))
    knobs = tuple(k for k in INS_KNOBS if k.name in ("mag_noise_gauss", "gps_vel_noise"))
    raised, notes = raised_to_floors(np.log10([0.02, 0.02]), knobs, floors)
    assert 10.0 ** raised == pytest.approx([0.02, 0.1])
    assert len(notes) == 1 and notes[0].startswith("gps_vel_noise: the search stopped at 0.02")
    kept, none = raised_to_floors(np.log10([0.02, 0.3]), knobs, floors)
    assert 10.0 ** kept == pytest.approx([0.02, 0.3]) and none == ()


def test_a_fix_without_an_accuracy_leaves_the_gnss_velocity_noise_without_a_floor():
    """A fix that reports no accuracy is fused with the knob itself: no floor then."""
    flight = with_gps(_flight(), vertical=False)
    flight.topics["gps"]["speed_accuracy_m_s"][3] = np.nan
    assert knob_floors(sensor_inputs(flight)) == {}
