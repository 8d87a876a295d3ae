"""``aliv identify``: servo trims and actuator effectiveness from a log (replay.identify).

The validation flights are aliv's own: the offline closed loop (the simulator's kernels)
flies a seeded 60 s sequence of attitude, position and altitude steps with servo trim errors
and a servo-gain change injected into the plant, and is written as an aliv MCAP recording
(the layout of ``aliv convert``) with the IMU at 250 Hz and the outputs at the rate
``aliv monitor --rates usb`` asks for (50 Hz). A plant servo whose zero is at 1500 + delta
under a controller trimmed at 1500 is flown as the equivalent plant at 1500 under a controller
trimmed at 1500 - delta, with delta added back to the logged PWM: the plant sees the same
PWM - zero either way.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from aliv.airframe_file import load_airframe
from aliv.main import main
from analysis.control.linear_model import seed_model
from analysis.control.lqr import WEIGHT_SETS, design_controller
from analysis.model.airframe import ACTUATOR_NAMES, ALIV3
from analysis.model.plant import rotor_wrench
from analysis.model.state import PHI, PSI, THETA, X_POS, Y_POS, Z_POS
from analysis.simulation.closed_loop import run_closed_loop
from flightdata.flight import Flight
from flightdata.recording.flight_writer import recorder_for, write_flight
from flightdata.schema import TOPICS_BY_NAME
from replay.convert import metadata_of
from replay.identify import SERVO_NAMES, identify
from tests.helpers import flight_path

EPOCH = 1.7e9
TRIMS_US = (30.0, 0.0, -20.0, 10.0)  # plant servo zeros from the model's centre, seed order
SERVO_GAIN = 0.85  # the plant's servo effectiveness relative to the model's
DURATION_S = 60.0


def excitation(t: np.ndarray, seed: int = 3) -> np.ndarray:
    """A step every 2 s on a random one of roll, pitch (5 deg), yaw (15 deg), x, y (1 m) and
    z (0.5 m) about hover 10 m up: enough motion to tell the columns of B apart."""
    rng = np.random.default_rng(seed)
    ref = np.zeros((t.size, 12))
    ref[:, Z_POS] = -10.0
    n = int(t[-1] / 2.0) + 2
    which, amp = rng.integers(0, 6, n), rng.uniform(-1.0, 1.0, n)
    axes = ((PHI, math.radians(5)), (THETA, math.radians(5)), (PSI, math.radians(15)),
            (X_POS, 1.0), (Y_POS, 1.0), (Z_POS, 0.5))
    k = np.minimum((t // 2.0).astype(int), n - 1)
    for i in range(1, n):
        index, size = axes[which[i]]
        ref[k == i, index] += amp[i] * size
    return ref


def _topic(name: str, t: np.ndarray, **cols: np.ndarray) -> dict[str, np.ndarray]:
    out = {c: np.full(len(t), np.nan) for c in TOPICS_BY_NAME[name].all_column_names}
    out.update(t=EPOCH + t, t_boot_s=t.copy(), sysid=np.ones(len(t)))
    out.update({k: np.asarray(v, dtype=float) for k, v in cols.items()})
    return out


def fly(trims_us=TRIMS_US, servo_gain=SERVO_GAIN, output_rate_hz=50.0, seed=1) -> Flight:
    plant = replace(ALIV3, servo_gain_rad_per_us=ALIV3.servo_gain_rad_per_us * servo_gain)
    gains = design_controller(seed_model(ALIV3), WEIGHT_SETS["design"])
    trim = np.asarray(gains.trim_pwm_us, dtype=float).copy()
    trim[4:] -= np.asarray(trims_us)
    log = run_closed_loop(plant, replace(gains, trim_pwm_us=trim), excitation, DURATION_S,
                          seed=seed)
    pwm = log.pwm_us.copy()
    pwm[:, 4:] += np.asarray(trims_us)
    # the accelerometer (17) at the control instants: the plant's rotor force, noise 0.1 m/s^2
    params, wrench = plant.as_array(), np.empty(6)
    force = np.empty((len(log.time_s), 3))
    for i, state in enumerate(log.truth):
        rotor_wrench(state, params, wrench)
        force[i] = wrench[:3] / plant.mass_kg
    force += 0.1 * np.random.default_rng(seed + 100).standard_normal(force.shape)
    t, gyro = log.time_s, log.estimate[:, 0:3]  # the controller's gyro readings
    imu = _topic("imu", t, accel_x=force[:, 0], accel_y=force[:, 1], accel_z=force[:, 2],
                 gyro_x=gyro[:, 0], gyro_y=gyro[:, 1], gyro_z=gyro[:, 2],
                 msg_id=np.full(len(t), 105.0), imu_id=np.zeros(len(t)))
    io = np.arange(0, len(t), max(1, round(250.0 / output_rate_hz)))
    outs = {name: pwm[io, j] for j, name in enumerate(ACTUATOR_NAMES)}
    outs.update({f"servo{j + 1}": pwm[io, j] for j in range(8)})
    ia = np.arange(0, len(t), 5)
    topics = {
        "imu": imu,
        "actuator_outputs": _topic("actuator_outputs", t[io], port=np.zeros(len(io)), **outs),
        "attitude": _topic("attitude", t[ia], roll=log.truth[ia, PHI],
                           pitch=log.truth[ia, THETA], yaw=log.truth[ia, PSI]),
    }
    return Flight(format="mcap", path=Path("sim.mcap"), topics=topics, time_base="unix",
                  vehicle={"output_names": "m1..s_theta4"})


def write_recording(flight: Flight, out: Path) -> Path:
    rec = recorder_for(out.parent, metadata_of(flight))
    with rec:
        write_flight(rec, flight)
    os.replace(rec.path, out)
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    return write_recording(fly(), tmp_path_factory.mktemp("identify") / "trim30.mcap")


@pytest.fixture(scope="module")
def at_imu_rate():
    return identify(fly(output_rate_hz=250.0)).as_dict()


def test_a_30_us_trim_error_is_recovered_from_a_recording(recording, tmp_path, capsys):
    toml = tmp_path / "identified.toml"
    assert main(["identify", str(recording), "--json", "-o", str(toml)]) == 0
    data = json.loads(capsys.readouterr().out)
    trims = data["servo_trim_us"]
    for name, true in zip(SERVO_NAMES, TRIMS_US, strict=True):
        assert trims[name]["supported"], trims[name]
        assert abs(trims[name]["value"] - true) < 10.0, (name, trims[name])
    # measured (outputs at 50 Hz): s_phi2 +30.0 [+28.4, +31.5], s_phi4 +0.1 [-1.3, +1.5],
    # s_theta2 -20.2 [-20.5, -20.0], s_theta4 +9.8 [+9.5, +10.0]; the phi pair's difference
    # is the weakest (only the pitch row sees it, through the rotors' drag torque)
    assert abs(trims["s_phi2"]["value"] - 30.0) < 4.0
    assert abs(trims["s_theta2"]["value"] + 20.0) < 1.0
    for name in SERVO_NAMES:
        eff = data["effectiveness"][name]
        # measured 0.823-0.832 for 0.85: outputs at 50 Hz lose the controller's 250 Hz
        # motion between samples, which biases the effectiveness a few per cent low
        assert eff["supported"] and abs(eff["value"] - SERVO_GAIN) < 0.06, (name, eff)
    assert data["supported"] and data["why_not"] == []
    assert data["airframe_written"] == str(toml)
    frame = load_airframe(toml)  # the simulator reads it back
    assert frame.servo_centre_us == pytest.approx(1500.0 + np.mean(TRIMS_US), abs=3.0)
    assert frame.servo_gain_rad_per_us == pytest.approx(
        ALIV3.servo_gain_rad_per_us * SERVO_GAIN, rel=0.06)
    assert "TRIM_PHI2" in toml.read_text()


def test_with_outputs_at_the_imu_rate_the_truth_lies_in_the_intervals(at_imu_rate):
    for name, true in zip(SERVO_NAMES, TRIMS_US, strict=True):
        est = at_imu_rate["servo_trim_us"][name]
        lo, hi = est["ci95"]
        # the theta servos' intervals are +-0.3 us and sit 0.3-0.4 us off the truth: the
        # fit's own systematic error at that scale (measured), well below a microsecond
        assert lo - 0.5 <= true <= hi + 0.5, (name, est)
        assert hi - lo < 2.0
    for name in ACTUATOR_NAMES:
        est = at_imu_rate["effectiveness"][name]
        true = SERVO_GAIN if name.startswith("s_") else 1.0
        lo, hi = est["ci95"]
        assert lo - 0.01 <= true <= hi + 0.01, (name, est)
    assert at_imu_rate["fit"]["r_dot"]["r2"] > 0.9


def test_without_a_trim_error_it_finds_none():
    data = identify(fly(trims_us=(0.0, 0.0, 0.0, 0.0), servo_gain=1.0)).as_dict()
    for name in SERVO_NAMES:
        assert abs(data["servo_trim_us"][name]["value"]) < 4.0, data["servo_trim_us"][name]


def _without(flight: Flight, topic: str) -> Flight:
    return replace(flight, topics={k: v for k, v in flight.topics.items() if k != topic})


def test_a_log_that_cannot_support_it_says_why_per_quantity():
    flight = fly(output_rate_hz=50.0)
    no_outputs = identify(_without(flight, "actuator_outputs")).as_dict()
    assert not no_outputs["supported"]
    assert "no actuator outputs" in no_outputs["why_not"][0]
    for group in ("servo_trim_us", "effectiveness"):
        for est in no_outputs[group].values():
            assert est["value"] is None and est["ci95"] is None and not est["supported"]
            assert "no actuator outputs" in est["why_not"]
    assert "no IMU" in identify(_without(flight, "imu")).as_dict()["why_not"][0]

    # a generic quadrotor's outputs: the reader leaves m1..s_theta4 empty
    outs = dict(flight.topics["actuator_outputs"])
    for name in ACTUATOR_NAMES:
        outs[name] = np.full(len(outs["t"]), np.nan)
    for i in range(5, 9):
        outs[f"servo{i}"] = np.full(len(outs["t"]), 1000.0)
    quad = replace(flight, topics={**flight.topics, "actuator_outputs": outs},
                   vehicle={"output_names": "raw channels servo1..16 only (PWM_MAIN_FUNC1..8 = "
                            "101, 102, 103, 104, 0, 0, 0, 0)"})
    data = identify(quad).as_dict()
    assert not data["supported"]
    assert "not the ALIV3's 8 channels" in data["why_not"][0]
    assert "no servos" in data["why_not"][0]

    # a hover too short for the fit
    short = {k: {c: v[v_t < EPOCH + 8.0] for c, v in tab.items()}
             for k, tab in flight.topics.items() for v_t in [tab["t"]]}
    data = identify(replace(flight, topics=short)).as_dict()
    assert not data["supported"] and "at least 10 s" in " ".join(data["why_not"])


def test_a_servo_that_does_not_move_is_held_at_the_model():
    flight = fly(output_rate_hz=50.0)
    outs = dict(flight.topics["actuator_outputs"])
    outs["s_phi4"] = np.full(len(outs["t"]), 1500.0)  # logged frozen: no excitation
    data = identify(replace(flight, topics={**flight.topics, "actuator_outputs": outs})
                    ).as_dict()
    est = data["effectiveness"]["s_phi4"]
    assert not est["supported"] and est["value"] is None and "hardly moves" in est["why_not"]


def test_nothing_identified_writes_no_airframe(tmp_path, capsys):
    flight = fly(output_rate_hz=50.0)
    path = write_recording(_without(flight, "actuator_outputs"), tmp_path / "no_outputs.mcap")
    out = tmp_path / "a.toml"
    assert main(["identify", str(path), "-o", str(out)]) == 1
    text = capsys.readouterr().out
    assert "no actuator outputs" in text and "not written" in text and not out.exists()


def test_an_unreadable_log_is_one_line_exit_2(tmp_path, capsys):
    assert main(["identify", str(tmp_path / "missing.ulg")]) == 2
    assert "no such file" in capsys.readouterr().err


@pytest.mark.reallogs
@pytest.mark.parametrize("name", ["quadrotor_local.ulg", "sample_log_small.ulg",
                                  "sample_px4_events.ulg", "14_19_29.ulg", "motor_failure.ulg",
                                  "6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg"])
def test_real_px4_logs_are_not_the_aliv3s_and_it_says_so(name, capsys):
    assert main(["identify", str(flight_path(f"ulog/{name}")), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert not data["supported"] and data["why_not"]
    assert any("not the ALIV3's 8 channels" in w or "no actuator outputs" in w
               for w in data["why_not"])
    for group in ("servo_trim_us", "effectiveness"):
        assert all(e["value"] is None and e["why_not"] for e in data[group].values())
