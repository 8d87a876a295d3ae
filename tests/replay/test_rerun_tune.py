"""``aliv estimate`` / ``aliv tune``: reruns with innovations, figures, tuning, outputs.

Real logs come from ``../shared/flights/ulog``, read with the replay readers
(``replay.formats.reader.open_log``); the tests that read them are marked ``reallogs`` and skip
only when that folder is absent. The commands' ``load_flight`` is replaced by a dict of
in-memory flights where a test builds its own.
"""

from __future__ import annotations

import functools
import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from aliv.main import main
from analysis.control.flight_params import PARAM_SPECS
from analysis.estimators.aiding import linear_accel_from_velocity
from analysis.estimators.altitude_kf import AltitudeKfConfig
from analysis.estimators.full_ekf import AccelAiding, FullEkfConfig, full_ekf_run, run_full_ekf
from analysis.estimators.offline import rerun
from analysis.estimators.outputs import Innovations
from analysis.estimators.registry import Configs
from analysis.estimators.seed_ekf import SeedEkfConfig, run_seed_ekf, seed_ekf_run
from groundstation.parameters.client import read_param_file
from replay.config import load_configs
from replay.estimate import estimate
from replay.formats.reader import open_log
from replay.metrics import reference_on, summarize
from replay.references import preferred_reference, references
from replay.sensor_inputs import sensor_inputs
from replay.synthetic import SimpleFlight, synthetic_flight
from replay.tune import tune
from tests.helpers import flight_path

MATCHED = Configs(full=FullEkfConfig(inflate_scale=0.0, gate=0.0),
                  altitude=AltitudeKfConfig(q=(1e-4, 1e-6), r_pa2=9.0))


@functools.cache
def _flight(name: str):
    """A real ULog through the replay readers (tests marked ``reallogs`` only)."""
    return open_log(flight_path(f"ulog/{name}"))


@functools.cache
def _synthetic(duration: float = 60.0, seed: int = 0, matched: bool = False) -> SimpleFlight:
    return synthetic_flight(duration, seed=seed, matched=matched)


@pytest.fixture
def loader(monkeypatch):
    """The commands read flights from this dict (name -> flight) instead of files."""
    import aliv.commands.estimate as est_cmd
    import aliv.commands.tune as tune_cmd

    flights: dict[str, SimpleFlight] = {}

    def load(path: str):
        return flights[Path(path).name]

    monkeypatch.setattr(est_cmd, "load_flight", load)
    monkeypatch.setattr(tune_cmd, "load_flight", load)
    return flights


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------
def test_innovation_kernels_give_the_existing_estimates():
    fl = _synthetic(20.0)
    inp = sensor_inputs(fl)
    cfg = FullEkfConfig()
    ref = run_full_ekf(cfg, inp.t, inp.gyro, inp.accel, inp.mag, inp.mag_mask, store_cov=False,
                       velocity_t=inp.velocity_t, velocity_ned=inp.velocity_ned)
    ours = rerun(inp, "full", altitude=False)
    assert np.array_equal(ours.angles, ref.angles)
    assert ours.inputs_used == ref.inputs_used == ("gyro", "accel", "mag", "velocity")
    la = linear_accel_from_velocity(inp.velocity_t, inp.velocity_ned, inp.t)
    aiding = AccelAiding(la.a, la.mask, la.var, np.array(cfg.r_acc_aided), 0.0, 0.0)
    args = (ref.x0, np.diag(cfg.p0), inp.t, inp.gyro, inp.accel, inp.mag, inp.mag_mask,
            ref.n_I, cfg.g, np.array(cfg.q), np.array(cfg.r_acc), np.array(cfg.r_mag),
            cfg.inflate_scale, cfg.gate, False, aiding, cfg.max_gap_s)
    acc_innov, mag_innov = Innovations.empty(inp.samples, 3), Innovations.empty(inp.samples, 3)
    X, _, _, _, _ = full_ekf_run(*args, acc_innov, mag_innov)
    assert np.array_equal(X, ref.x)
    assert np.array_equal(X, full_ekf_run(*args)[0])  # the estimate without the innovations
    assert np.array_equal(ours.groups["accel"].nis, acc_innov.nis[acc_innov.fused()])
    # seed EKF, magnetometer on every sample: the same with and without the innovations
    pc = SeedEkfConfig()
    pr = run_seed_ekf(pc, inp.t, inp.gyro, inp.accel, inp.mag, store_cov=False)
    innov = Innovations.empty(inp.samples, 5)
    X, _, _ = seed_ekf_run(pr.x0, np.diag(pc.p0), inp.t, inp.gyro, pr.y, np.array(pc.q),
                            np.array(pc.r), pc.g, False, innov)
    nu, nis, ld, dof = innov.nu, innov.nis, innov.logdet, innov.dof
    X2, _, _ = seed_ekf_run(pr.x0, np.diag(pc.p0), inp.t, inp.gyro, pr.y, np.array(pc.q),
                             np.array(pc.r), pc.g, False)
    assert np.array_equal(X, X2) and np.all(dof == 5)
    # the sequential NIS is the batch nu^T S^-1 nu at the prior (k = 7)
    k = 7
    Xp, _, Pp = seed_ekf_run(pr.x0, np.diag(pc.p0), inp.t[:k], inp.gyro[:k], pr.y[:k],
                              np.array(pc.q), np.array(pc.r), pc.g, True)
    x = Xp[-1] + (inp.t[k] - inp.t[k - 1]) * inp.gyro[k - 1]
    P = Pp[-1] + np.diag(pc.q)
    C = np.zeros((5, 3))
    C[0, 1], C[1, 0], C[2, 0], C[3, 1], C[4, 2] = -pc.g, pc.g, 1.0, 1.0, -math.cos(x[2])
    h = np.array([-pc.g * x[1], pc.g * x[0], x[0], x[1], -math.sin(x[2])])
    r = pr.y[k, [0, 1, 5, 6, 7]] - h
    S = C @ P @ C.T + np.diag(np.array(pc.r)[[0, 1, 5, 6, 7]])
    assert np.allclose(nu[k], r, atol=1e-12)
    assert math.isclose(nis[k], r @ np.linalg.solve(S, r), rel_tol=1e-9)
    assert math.isclose(ld[k], math.log(np.linalg.det(S)), rel_tol=1e-9)


# --------------------------------------------------------------------------------------------
# Synthetic flights with truth
# --------------------------------------------------------------------------------------------
def test_synthetic_flight_small_errors_and_no_lag():
    est = estimate(_synthetic(), "full")
    s = est.summary
    assert s["reference"] == "truth" and s["samples"] == 15001
    assert s["inputs_used"] == ["gyro", "accel", "mag", "velocity", "baro"]
    assert s["attitude_rmse_deg"]["roll"] < 0.2 and s["attitude_rmse_deg"]["pitch"] < 0.2
    assert s["attitude_rmse_deg"]["yaw"] < 0.4, s["attitude_rmse_deg"]
    assert s["altitude_rmse_m"] < 0.5
    assert all(abs(s["lag_ms"][a]) < 10.0 for a in ("roll", "pitch", "yaw")), s["lag_ms"]
    # the onboard estimate is the truth delayed by 20 ms: the rerun leads it by ~20 ms
    onboard = summarize(est.rerun, est.references["onboard"]).as_json()
    assert all(-35.0 < onboard["lag_ms"][a] < -5.0 for a in ("roll", "pitch")), onboard
    json.dumps(s, allow_nan=False)
    seed = estimate(_synthetic(), "seed").summary
    assert seed["inputs_used"] == ["gyro", "accel", "mag", "baro"]
    assert seed["attitude_rmse_deg"]["roll"] > s["attitude_rmse_deg"]["roll"]


def test_nis_near_95_percent_when_the_noise_model_matches():
    """Sensors exactly as noisy as the filters assume (full EKF defaults without the |f|
    inflation; altitude KF random walk with its Q and R): the accelerometer and barometer NIS
    lie inside their 95 % bounds 95 % of the time, with mean NIS = dof."""
    est = estimate(_synthetic(120.0, 4, True), "full", MATCHED)
    nis = est.summary["nis"]
    for group, dof in (("accel", 3), ("baro", 1)):
        assert abs(nis[group]["inside_95"] - 0.95) < 0.015, (group, nis[group])
        assert abs(nis[group]["mean_nis"] - dof) < 0.1 * dof, (group, nis[group])
    # normalising the magnetometer removes its radial noise: mean near 2 of 3
    assert 1.8 < nis["mag"]["mean_nis"] < 2.4, nis["mag"]
    assert est.summary["attitude_rmse_deg"]["roll"] < 0.5


def test_works_less_well_without_inputs():
    fl = _synthetic()
    inp = sensor_inputs(fl)
    ref = preferred_reference(references(fl, inp.t0))
    full = summarize(rerun(inp, "full"), ref).as_json()
    bare = rerun(inp, "full", use_mag=False, use_velocity=False)
    assert bare.inputs_used == ("gyro", "accel", "baro")
    worse = summarize(bare, ref).as_json()
    assert worse["attitude_rmse_deg"]["roll"] > full["attitude_rmse_deg"]["roll"]
    assert worse["attitude_rmse_deg"]["yaw"] > 10 * full["attitude_rmse_deg"]["yaw"]
    seed = rerun(inp, "seed", use_mag=False, altitude=False)
    assert seed.inputs_used == ("gyro", "accel") and np.all(np.isfinite(seed.angles))


# --------------------------------------------------------------------------------------------
# Real logs: the full EKF within 1 deg of PX4's own estimate
# --------------------------------------------------------------------------------------------
# (roll, pitch) RMSE in deg against vehicle_attitude, full EKF with the shared defaults, and
# the seed EKF's (roll, pitch) on the same log (its magnetometer roll/pitch assume a vertical
# field, its Q (32a) is 0.02 rad^2 per step: it follows the accelerometer sample by sample).
REAL_LOGS = {
    "sample_log_small.ulg": ((0.07, 0.05), (0.19, 0.15)),
    "14_19_29.ulg": ((0.05, 0.08), (0.20, 0.23)),
    "sample.ulg": ((0.03, 0.07), (0.23, 0.28)),
    "sample_unordered.ulg": ((0.03, 0.07), (0.23, 0.28)),
    "sample_appended_multiple.ulg": ((0.03, 0.01), (0.59, 0.16)),
    "sample_px4_events.ulg": ((0.04, 0.03), (0.20, 0.20)),
    "corrupt_unregistered_msg_id.ulg": ((0.23, 0.55), (13.8, 13.5)),
    # in flight (rotor vibration) on 25 %: 0.19 / 0.74 (0.37 / 0.65 with r_acc throughout)
    "corrupt_actuator_armed_wrong_size.ulg": ((0.19, 0.74), (4.6, 3.2)),
}


@pytest.mark.reallogs
@pytest.mark.parametrize("name", list(REAL_LOGS))
def test_real_logs_within_one_degree_of_px4(name):
    fl = _flight(name)
    inp = sensor_inputs(fl, name)
    onboard = references(fl, inp.t0)["onboard"]
    (fr, fp), (pr_, pp) = REAL_LOGS[name]
    full = summarize(rerun(inp, "full", altitude=False), onboard).attitude
    assert full.roll <= 1.0 and full.pitch <= 1.0, (name, full.rmse)
    assert full.roll <= fr + 0.05 and full.pitch <= fp + 0.05, (name, full.rmse)
    seed = summarize(rerun(inp, "seed", altitude=False), onboard).attitude
    assert seed.roll <= pr_ * 1.1 + 0.05 and seed.pitch <= pp * 1.1 + 0.05, seed.rmse


@pytest.mark.reallogs
def test_quadrotor_local_default_and_tuned():
    """No valid velocity, PX4 dead-reckoning (see test_full_ekf_real_logs): the default full
    EKF, with the unaided accelerometer weighted as in flight (r_acc_flight) while the rotors
    spin, is 0.79 / 0.63 deg from PX4 (1.18 / 1.38 with r_acc throughout). Before that rule,
    tuning against PX4 on the first 60 % beat the default on the held-back 40 % (1.83 -> 1.13
    deg roll+pitch RMS, by weighting the accelerometer less); now the default does better
    there (0.97) than the tuned (1.05)."""
    name = "quadrotor_local.ulg"
    fl = _flight(name)
    inp = sensor_inputs(fl, name)
    ref = preferred_reference(references(fl, inp.t0))
    assert ref.kind == "onboard" and inp.velocity_ned is None
    s = summarize(rerun(inp, "full"), ref).as_json()
    assert s["attitude_rmse_deg"]["roll"] < 0.9, s["attitude_rmse_deg"]
    assert s["attitude_rmse_deg"]["pitch"] < 0.75, s["attitude_rmse_deg"]
    res = tune(inp, "full", ref, holdout=0.4, max_evaluations=80)
    before, after = res.before.roll_pitch_rmse_deg, res.after.roll_pitch_rmse_deg
    # with the in-flight weighting the default generalises better than the tuned: 0.97 vs 1.05
    # (the reference's relation to the sensors changes at the split: the next test)
    assert before < 1.0 and before < after + 0.05, (before, after)
    assert res.held_back_before == pytest.approx(before)  # what aliv tune judges by
    assert res.held_back_after == pytest.approx(after)
    assert res.objective == "reference" and res.evaluations == 80


@pytest.mark.reallogs
def test_quadrotor_local_reference_leaves_the_accelerometer_in_the_held_back_part():
    """Why tuning against PX4 on the first 60 % does not carry over to the last 40 %: in
    flight, PX4's tilt stays within 0.7 deg of the mean of the accelerometer's tilt through
    the tuning part (at rest, before take-off: 0.56 / 0.43 deg, its accelerometer bias) but
    leaves it by 1.6 / 1.8 deg (roll / pitch) through the held-back part, while that mean
    itself stays put. (Seen in the log, not checked here: PX4's own gravity-fusion innovation,
    estimator_aid_src_gravity, grows there too; its dead-reckoned velocity reaches 18 m/s.)
    The reference's relation to the sensors changes within the flight, so no weighting of
    the sensors matches it in both parts."""
    name = "quadrotor_local.ulg"
    fl = _flight(name)
    inp = sensor_inputs(fl, name)
    ref = preferred_reference(references(fl, inp.t0))
    t_rel = inp.t - inp.t[0]
    t_split = 0.6 * t_rel[-1]
    f = inp.accel
    accel_tilt = np.degrees(np.column_stack([np.arctan2(-f[:, 1], -f[:, 2]),
                                             np.arctan2(f[:, 0], np.hypot(f[:, 1], f[:, 2]))]))
    inside = (inp.t >= ref.t[0]) & (inp.t <= ref.t[-1])
    px4_tilt = np.full_like(accel_tilt, np.nan)
    px4_tilt[inside] = np.degrees(reference_on(inp.t[inside], ref)[:, :2])

    def offset(part: np.ndarray) -> np.ndarray:  # mean PX4 minus accelerometer tilt, deg
        return np.nanmean(px4_tilt[part & inside] - accel_tilt[part & inside], axis=0)

    at_rest = offset(t_rel < 4.0)
    tuning = offset((t_rel > 20.0) & (t_rel < t_split))  # airborne from ~6 s, climbing to 20
    held = offset(t_rel >= t_split)
    # this log's figures: at rest -0.56 / +0.43, tuning part -0.48 / -0.69, held -1.63 / -1.80
    assert np.all(np.abs(at_rest) < 0.7) and np.all(np.abs(tuning) < 0.9), (at_rest, tuning)
    assert np.all(held < -1.4), held
    accel_mean = [accel_tilt[p].mean(axis=0) for p in ((t_rel > 20.0) & (t_rel < t_split),
                                                       t_rel >= t_split)]
    assert np.all(np.abs(accel_mean[1] - accel_mean[0]) < 0.3), accel_mean


# --------------------------------------------------------------------------------------------
# Tuning
# --------------------------------------------------------------------------------------------
def test_tune_is_deterministic_and_improves():
    fl = synthetic_flight(40.0, seed=7, accel_sigma=0.8)
    inp = sensor_inputs(fl)
    ref = preferred_reference(references(fl, inp.t0))
    a = tune(inp, "full", ref, max_evaluations=40)
    b = tune(inp, "full", ref, max_evaluations=40)
    assert a.knobs == b.knobs and a.objective_after == b.objective_after
    assert a.objective_after < a.objective_before
    assert a.after.roll_pitch_rmse_deg < a.before.roll_pitch_rmse_deg
    assert a.improved and a.held_back_after == pytest.approx(a.after.roll_pitch_rmse_deg)
    nll = tune(inp, "seed", None, max_evaluations=30)
    assert nll.objective == "innovation" and nll.objective_after < nll.objective_before
    # judged on the held-back part by the same objective
    assert math.isfinite(nll.held_back_before) and math.isfinite(nll.held_back_after)
    assert nll.improved == (nll.held_back_after < nll.held_back_before)


def test_tune_stays_inside_a_physical_box_and_searches_only_what_the_flight_uses():
    from analysis.estimators.filters.full import FULL_KNOBS

    fl = synthetic_flight(40.0, seed=7, accel_sigma=0.8)
    inp = sensor_inputs(fl)
    res = tune(inp, "full", preferred_reference(references(fl, inp.t0)), max_evaluations=40)
    # the flight's velocity aids the accelerometer throughout: its unaided weightings are
    # never used, so they are not searched (a flat direction would wander into a bound)
    assert set(res.knobs) == {"q_angle", "q_bias", "r_acc_aided", "r_mag"}
    fl.topics.pop("local_position")
    plain = sensor_inputs(fl)
    assert plain.velocity_ned is None
    no_velocity = tune(plain, "full", preferred_reference(references(fl, plain.t0)),
                       max_evaluations=2)
    assert "r_acc_aided" not in no_velocity.knobs and "r_acc" in no_velocity.knobs
    assert res.regularisation > 0 and res.on_bound == ()
    box = {k.name: (k.lower, k.upper) for k in FULL_KNOBS}
    for name, (_, after) in res.knobs.items():
        lo, hi = box[name]
        assert res.bounds[name] == (lo, hi)
        assert lo * 10 ** 0.05 < after < hi / 10 ** 0.05, (name, after)


def test_tune_says_when_its_optimum_lies_on_a_bound(loader, capsys, monkeypatch, request):
    import replay.tune as tuning
    from analysis.estimators import registry

    # a box too tight for the data (q_angle may only go down by a hair): the search ends on it
    full = registry.estimator("full")
    tight = tuple(replace(k, lower=0.999e-5, upper=1.0e-5) if k.name == "q_angle" else k
                  for k in full.knobs)
    registry.register(replace(full, knobs=tight), replace_existing=True)
    request.addfinalizer(lambda: registry.register(full, replace_existing=True))
    monkeypatch.setattr(tuning, "REGULARISATION_PER_DECADE2", 0.0)
    loader["flight.ulg"] = synthetic_flight(40.0, seed=8, accel_sigma=0.8)
    assert main(["tune", "flight.ulg", "--max-evaluations", "30", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert "q_angle" in data["on_bound"] and data["parameters"]["q_angle"]["on_bound"]
    assert data["parameters"]["q_angle"]["bounds"] == [0.999e-5, 1.0e-5]
    assert main(["tune", "flight.ulg", "--max-evaluations", "30"]) == 0
    assert "on a bound of the search: q_angle" in capsys.readouterr().out


def test_tune_says_when_the_tuned_values_do_better_where_they_were_not_tuned(loader, capsys):
    loader["flight.ulg"] = synthetic_flight(40.0, seed=8, accel_sigma=0.8)
    assert main(["tune", "flight.ulg", "--max-evaluations", "30"]) == 0
    out = capsys.readouterr().out
    assert "held-back part: the tuned values do better (roll+pitch RMS " in out
    # one rerun: the default, nothing searched
    assert main(["tune", "flight.ulg", "--max-evaluations", "1", "--json"]) == 0
    one = json.loads(capsys.readouterr().out)
    assert one["improved"] is False and one["Q"] == list(FullEkfConfig().q)
    assert main(["tune", "flight.ulg", "--max-evaluations", "1"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        "the search found nothing better than the default on the tuning part")


@pytest.mark.reallogs
def test_tune_says_when_the_tuned_values_fit_the_tuning_part_only(capsys):
    path = flight_path("ulog/quadrotor_local.ulg")
    assert main(["tune", str(path), "--max-evaluations", "60"]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith("held-back part: the tuned values do not do better"), last
    assert last.endswith("they fit the tuning part only: keep the default")


def test_tune_toml_round_trip_and_params_file(loader, tmp_path, capsys):
    loader["flight.ulg"] = synthetic_flight(40.0, seed=8, accel_sigma=0.8)
    toml = tmp_path / "tuned.toml"
    assert main(["tune", "flight.ulg", "--max-evaluations", "30", "-o", str(toml),
                 "--json"]) == 0
    tuned = json.loads(capsys.readouterr().out)
    assert set(tuned) >= {"before", "after", "Q", "R", "evaluations", "elapsed_s", "improved",
                          "held_back_objective"}
    held = tuned["held_back_objective"]
    assert tuned["improved"] == (held["after"] < held["before"])
    assert held["before"] == pytest.approx(tuned["before"]["roll_pitch_rmse_deg"], abs=1e-4)
    assert tuned["evaluations"] == 30 and len(tuned["Q"]) == 6 and len(tuned["R"]) == 6
    cfg = load_configs(toml)
    full = cfg.of("full")
    assert list(full.q) == tuned["Q"] and list(full.r_acc + full.r_mag) == tuned["R"]
    entries = read_param_file(toml.with_suffix(".params"))
    names = [n for n, _ in entries]
    assert names[:4] == ["FEKF_Q_ANG", "FEKF_Q_BIAS", "FEKF_R_ACC", "FEKF_R_MAG"]
    assert all(n in PARAM_SPECS for n in names)
    for line in toml.with_suffix(".params").read_text().splitlines():
        assert line.startswith("#") or len(line.split("\t")) == 5  # QGroundControl's rows
    assert math.isclose(dict(entries)["FEKF_R_ACC"], cfg.of("full").r_acc[0], rel_tol=1e-8)
    # estimate --config reads it: same figures as the tuned run on the whole flight
    assert main(["estimate", "flight.ulg", "--config", str(toml), "--json"]) == 0
    with_cfg = json.loads(capsys.readouterr().out)
    direct = estimate(loader["flight.ulg"], "full", cfg).summary
    assert with_cfg["attitude_rmse_deg"] == direct["attitude_rmse_deg"]
    assert main(["estimate", "flight.ulg", "--json"]) == 0
    default = json.loads(capsys.readouterr().out)
    assert default["attitude_rmse_deg"] != with_cfg["attitude_rmse_deg"]


def test_config_file_errors(loader, tmp_path, capsys):
    loader["flight.ulg"] = _synthetic(20.0)
    bad = tmp_path / "bad.toml"
    for text, what in (("[full]\nq_angle = 1.0\n", "unknown key 'q_angle'"),
                       ("[full]\nr_acc = [1.0, 2.0]\n", "expected 3 values"),
                       ("[fast]\n", "unknown table [fast]"), ("[full\n", "not TOML")):
        bad.write_text(text)
        assert main(["estimate", "flight.ulg", "--config", str(bad)]) == 2
        err = capsys.readouterr().err
        assert what in err and err.count("\n") == 1, err
    bad.write_text("[seed]\nq = [0.01, 0.01, 1.0]\n[altitude]\nr_pa2 = 9.0\n")
    cfg = load_configs(bad)
    assert cfg.of("seed").q == (0.01, 0.01, 1.0) and cfg.altitude.r_pa2 == 9.0
    assert cfg.of("full") == FullEkfConfig()


# --------------------------------------------------------------------------------------------
# The command: outputs, report, missing sensors
# --------------------------------------------------------------------------------------------
def test_estimate_outputs_and_report(loader, tmp_path, capsys):
    loader["flight.ulg"] = _synthetic(20.0)
    html_path, csv_path, mcap_path = (tmp_path / n for n in ("r.html", "e.csv", "e.mcap"))
    assert main(["estimate", "flight.ulg", "--report", str(html_path), "-o", str(csv_path),
                 "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert set(s) >= {"estimator", "samples", "reference", "attitude_rmse_deg",
                      "altitude_rmse_m", "nis_inside_95", "elapsed_s"}
    assert s["reference"] == "truth" and 0.0 < s["nis_inside_95"] <= 1.0
    text = html_path.read_text()
    # the flight report of aliv report, its estimator section this rerun, all of it inline
    assert text.lstrip().startswith("<!DOCTYPE html>") and 'id="estimator_rerun"' in text
    assert "Rerun: roll" in text and "full EKF" in text
    low = text.lower()
    assert not re.search(r"<script[^>]*\bsrc=", low) and "<link" not in low
    rows = np.genfromtxt(csv_path, delimiter=",", names=True)
    assert rows.shape[0] == s["samples"] and "ref_roll_rad" in rows.dtype.names
    assert main(["estimate", "flight.ulg", "--estimator", "seed", "-o", str(mcap_path)]) == 0
    out = capsys.readouterr().out
    assert "seed EKF" in out and "NIS inside 95 %" in out
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {"/tf", "/pose", "/mavlink/ALIV_ESTIMATE", "/mavlink/ALIV_REFERENCE"} <= topics


def test_missing_sensors_one_line_exit_2(loader, capsys):
    full = _synthetic(20.0)
    loader["no_imu.ulg"] = SimpleFlight(topics={k: v for k, v in full.topics.items()
                                                if k != "imu"})
    for cmd in ("estimate", "tune"):
        assert main([cmd, "no_imu.ulg"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "missing topics: imu" in err, err
    # no barometer, no magnetometer, no reference: runs, says so
    loader["bare.ulg"] = SimpleFlight(topics={"imu": full.topics["imu"]})
    assert main(["estimate", "bare.ulg", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["reference"] is None and s["attitude_rmse_deg"] is None
    assert s["inputs_used"] == ["gyro", "accel"] and s["altitude_rmse_m"] is None
    assert any("no barometer" in w for w in s["warnings"])
    assert main(["tune", "bare.ulg", "--objective", "reference"]) == 2
    assert "no reference" in capsys.readouterr().err


@pytest.mark.reallogs
def test_estimate_reads_a_real_ulog(capsys):
    """``aliv estimate`` on a file: through the replay readers."""
    path = flight_path("ulog/sample.ulg")
    assert main(["estimate", str(path), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["attitude_rmse_deg"]["roll"] < 1.0 and s["attitude_rmse_deg"]["pitch"] < 1.0


def test_tuned_configs_replace_only_the_knobs():
    from replay.tune import knob_values, with_knobs

    c = with_knobs(Configs(), "seed", np.arange(1.0, 9.0))
    assert c.of("seed").q == (1.0, 2.0, 3.0)
    assert c.of("seed").r == (4.0, 5.0, SeedEkfConfig().r[2], SeedEkfConfig().r[3],
                         SeedEkfConfig().r[4], 6.0, 7.0, 8.0)
    assert list(knob_values(c, "seed")) == list(np.arange(1.0, 9.0))
    assert c.with_config("seed", SeedEkfConfig()) == Configs()


def test_the_seed_filter_keeps_its_old_name_paper(tmp_path):
    """``--estimator paper`` and a ``[paper]`` table, as written before the rename, still work."""
    toml = tmp_path / "old.toml"
    toml.write_text("[paper]\nq = [0.01, 0.01, 1.0]\n")
    assert load_configs(toml).of("seed").q == (0.01, 0.01, 1.0)
    inp = sensor_inputs(_synthetic())
    assert rerun(inp, "paper", altitude=False).estimator == "seed"
    assert estimate(_synthetic(), "paper").summary["estimator"] == "seed"
