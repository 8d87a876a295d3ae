"""``aliv vibration``: spectra per phase, peaks and their levels, rotors, PX4's metric."""

from __future__ import annotations

import base64
import json
import math

import numpy as np
import pytest

from aliv.main import main
from flightdata.flight import Flight
from replay.vibration import (
    VibrationConfig,
    format_text,
    html_section,
    plot,
    vibration_report,
)
from tests.helpers import flight_path

RATE = 400.0
G = 9.80665


def _flight(tmp_path, freq_of_command, amplitude=0.8, seconds=60.0, seed=3):
    """A seeded IMU at 400 Hz: 10 s disarmed on the ground, then armed and flying with the
    motor command stepping every 4 s; in flight the z accelerometer and the x gyro carry a
    sine whose frequency is ``freq_of_command(u)`` (Hz) at command u."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0 / RATE)
    flying = t >= 10.0
    steps = np.floor((t - 10.0) / 4.0)
    u = np.where(flying, 0.45 + 0.05 * (steps % 5), 0.0)
    freq = np.where(flying, freq_of_command(u), 0.0)
    phase = 2 * np.pi * np.cumsum(freq) / RATE
    sine = np.where(flying, np.sin(phase), 0.0)
    noise = lambda s: s * rng.standard_normal(t.size)  # noqa: E731
    imu = {"t": t, "accel_x": noise(0.02), "accel_y": noise(0.02),
           "accel_z": -G + amplitude * sine + noise(0.02),
           "gyro_x": 0.05 * sine + noise(0.001), "gyro_y": noise(0.001),
           "gyro_z": noise(0.001)}
    status = {"t": np.array([0.0, 10.0]), "armed": np.array([0.0, 1.0])}
    tm = t[::8]
    motors = {"t": tm, **{f"motor{i}": u[::8].copy() for i in range(1, 5)}}
    return Flight(format="ulog", path=tmp_path / "made.ulg",
                  topics={"imu": imu, "status": status, "actuator_motors": motors})


def test_a_sine_is_found_with_its_level_in_flight_only(tmp_path):
    report = vibration_report(_flight(tmp_path, lambda u: np.full_like(u, 80.0)))
    assert set(report["phases"]) == {"ground", "flight"}
    ground, flight = report["phases"]["ground"], report["phases"]["flight"]
    assert ground["duration_s"] == pytest.approx(10.0, abs=0.1)
    assert flight["duration_s"] == pytest.approx(50.0, abs=0.1)
    top = flight["accel"]["peaks"][0]
    assert top["frequency_hz"] == pytest.approx(80.0, abs=1.0) and top["axis"] == "z"
    assert top["level_rms"] == pytest.approx(0.8 / math.sqrt(2), rel=0.1)  # a sine's RMS
    assert flight["gyro"]["peaks"][0]["frequency_hz"] == pytest.approx(80.0, abs=1.0)
    assert flight["accel"]["level_rms"]["z"] > 10 * flight["accel"]["level_rms"]["x"]
    assert ground["accel"]["level_rms"]["z"] < 0.1  # noise only
    assert report["dominant"][0]["phase"] == "flight"
    # a constant frequency against a changing command: not the rotors
    tracking = report["rotor"]["tracking"]
    assert tracking["follows_command"] is False and tracking["estimated_frequency_hz"] is None
    # no logged metric: PX4's formula on the samples, in Flight Review's bands
    metric = flight["metric"]["accel_vibration_estimate"]
    assert metric["verdict"] == "good" and 0 < metric["mean"] < ACCEL_GOOD
    json.dumps(report, allow_nan=False)  # what --json prints


ACCEL_GOOD = 4.905


def test_a_peak_that_follows_the_command_is_the_rotor_and_its_harmonics_are_named(tmp_path):
    report = vibration_report(_flight(tmp_path, lambda u: 150.0 * u))
    tracking = report["rotor"]["tracking"]
    assert tracking["follows_command"] is True and tracking["correlation"] > 0.9
    assert tracking["slope_hz_per_command"] == pytest.approx(150.0, rel=0.1)
    assert tracking["estimated_frequency_hz"] == pytest.approx(150.0 * 0.55, rel=0.05)
    top = report["phases"]["flight"]["accel"]["peaks"][0]
    assert top["rotor_harmonic"] == 1 and "estimated from the motor command" in top["relation"]


def test_strong_vibration_is_too_high_and_text_and_plot_say_it(tmp_path):
    report = vibration_report(_flight(tmp_path, lambda u: np.full_like(u, 60.0),
                                      amplitude=40.0))
    metric = report["phases"]["flight"]["metric"]["accel_vibration_estimate"]
    assert metric["verdict"] == "too high" and metric["p95"] > 9.81
    text = format_text(report)
    assert "60.0 Hz" in text and "too high" in text
    section = html_section(report)  # the section of aliv estimate --report, with plot()'s PNG
    assert section.startswith("<h2>Vibration</h2>") and "too high" in section
    assert "<td>60.0</td>" in section
    png = base64.b64decode(section.split("data:image/png;base64,")[1].split('"')[0])
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_slow_imu_gives_levels_but_no_spectrum(tmp_path):
    f = _flight(tmp_path, lambda u: np.full_like(u, 80.0))
    imu = f.topics["imu"]
    f.topics["imu"] = {k: v[::40] for k, v in imu.items()}  # 10 Hz, as a tlog's RAW_IMU
    report = vibration_report(f, VibrationConfig())
    assert "too slow" in report["notes"][0]
    assert "accel" not in report["phases"]["flight"] and report["dominant"] == []
    with pytest.raises(ValueError, match="no spectrum"):
        plot(report, str(tmp_path / "x.png"))


def test_no_imu_is_one_line_and_exit_2(tmp_path, capsys):
    f = Flight(format="ulog", path=tmp_path / "x.ulg", topics={})
    with pytest.raises(ValueError, match="no IMU"):
        vibration_report(f)
    assert main(["vibration", str(tmp_path / "missing.ulg")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.reallogs
def test_quadrotor_local_names_its_peaks_and_levels(tmp_path, capsys):
    path = flight_path("ulog/quadrotor_local.ulg")
    assert main(["vibration", "--json", str(path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["phase_source"].startswith("vehicle_land_detected")
    flight = report["phases"]["flight"]
    assert flight["duration_s"] > 60
    logged = flight["metric"]["accel_vibration_metric"]
    assert set(logged) == {"0", "1"} and all(m["verdict"] == "good" for m in logged.values())
    assert logged["0"]["mean"] == pytest.approx(1.5, abs=0.1)
    peaks = [p["frequency_hz"] for p in report["dominant"]]
    assert len(peaks) == 3 and all(40 < f < 100 for f in peaks)
    assert all(p["level_rms"] > 0.1 for p in report["dominant"])
    # PX4's formula on the logged IMU samples agrees with the metric PX4 logged
    estimate = flight["metric"]["accel_vibration_estimate"]
    assert estimate["mean"] == pytest.approx(logged["0"]["mean"], rel=0.05)
    assert estimate["p95"] == pytest.approx(logged["0"]["p95"], rel=0.05)
    assert main(["vibration", str(path)]) == 0
    text = capsys.readouterr().out
    assert "dominant peaks (flight accelerometer)" in text and "m/s^2 RMS" in text
