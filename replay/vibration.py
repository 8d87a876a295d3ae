"""Vibration of a flight: accelerometer and gyro spectra per flight phase, their peaks, the
rotors behind them and Flight Review's vibration levels (``aliv vibration``).

What is computed, per phase ("ground": disarmed or landed; "flight": armed and not landed,
from vehicle_land_detected where the ULog has it, else from the arming state and the motor
command):

* power spectral densities per axis of the IMU's accelerometer ((m/s^2)^2/Hz) and gyro
  ((rad/s)^2/Hz), Welch's method (``scipy.signal.welch``, 1 s Hann segments, half overlap,
  each segment's mean removed) over each stretch of the phase that is at least a segment long;
* the vibration level per axis: the RMS above ``VibrationConfig.min_peak_hz`` (below it is
  the vehicle's own motion), the square root of the PSD's integral;
* the dominant peaks of the summed spectrum (x + y + z), each with its frequency, the RMS of
  its band (the peak's bins +-1 Hz) per axis, and what it is a harmonic of;
* the rotors: with RPM in the log (PX4 ``esc_status``), the rotor frequency (rpm / 60) and the
  harmonic each peak is; without, from the motor command: the dominant peak of 2 s windows
  fitted against the mean motor command (a rotor's frequency follows its command, a frame
  resonance does not), which estimates the rotor frequency at the hover command;
* PX4's own metric, as Flight Review plots it (PX4/flight_review
  ``app/plot_app/configured_plots.py``, "Vibration Metrics": ``vehicle_imu_status``'s
  ``accel_vibration_metric`` on green / orange / red bands split at 4.905 and 9.81 m/s^2,
  ``add_horizontal_background_boxes(['green', 'orange', 'red'], [4.905, 9.81])``; for logs
  before PX4 v1.13, which have no vehicle_imu_status, the same plot showed
  ``estimator_status.vibe[2]``, the delta velocity vibration in m/s, split at 0.02 and 0.04).
  Where the log has neither (an old ULog, a tlog, MCAP) the metric is estimated from the IMU
  samples as PX4's VehicleIMU computes it: the norm of the change of the acceleration from one
  sample to the next, averaged (at the logged rate, not the sensor's: an estimate).

:func:`vibration_report` returns exactly what ``aliv vibration --json`` prints.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, BinaryIO

import numpy as np

from flightdata.flight import Flight
from replay.columns import held
from replay.vehicle_clock import on_vehicle_clock

#: Flight Review's bands for vehicle_imu_status.accel_vibration_metric, m/s^2 (see the doc).
ACCEL_METRIC_BANDS = (4.905, 9.81)
#: ... and for estimator_status.vibe[2] (delta velocity vibration, m/s) in logs before v1.13.
DELTA_VELOCITY_BANDS = (0.02, 0.04)
VERDICTS = ("good", "borderline", "too high")  # Flight Review's green, orange, red
AXES = ("x", "y", "z")
SENSORS = {"accel": ("accel_x", "accel_y", "accel_z"), "gyro": ("gyro_x", "gyro_y", "gyro_z")}
UNITS = {"accel": "m/s^2", "gyro": "rad/s"}
EXTRA_TOPICS = ["vehicle_imu_status", "estimator_status", "esc_status", "vehicle_land_detected"]


@dataclass(frozen=True)
class VibrationConfig:
    """How the spectra are made and read."""

    segment_s: float = 1.0  # Welch segment: 1 Hz resolution
    min_peak_hz: float = 5.0  # below: the vehicle's own motion, not vibration
    peaks: int = 3  # dominant peaks named per sensor and phase
    peak_band_hz: float = 2.0  # a peak's level: the RMS of its bins +- this (Hann's main lobe)
    min_rate_hz: float = 40.0  # an IMU logged slower than this gives no useful spectrum
    flying_command: float = 0.15  # mean normalised motor command above which motors lift
    track_window_s: float = 2.0  # windows of the peak-against-command fit
    harmonic_tolerance: float = 0.05  # slack on the rotor's frequency range for harmonic n
    spectrum_points: int = 256  # at most this many frequencies in the JSON spectra


def _num(x: float, digits: int = 4) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(f"{x:.{digits}g}")


def vibration_report(flight: Flight, config: VibrationConfig | None = None) -> dict[str, Any]:
    """The vibration of ``flight`` (see the module doc) as a JSON-ready dict;
    ValueError when the flight has no IMU."""
    config = config or VibrationConfig()
    if not flight.has("imu", "accel_x"):
        raise ValueError(f"{flight.path.name}: no IMU in the log: no vibration to show")
    flight = on_vehicle_clock(flight)  # frequencies on the clock the samples were taken on
    imu = flight.topics["imu"]
    t = np.asarray(imu["t"], dtype=np.float64)
    rate = _rate(t)
    extra = _extra_topics(flight)
    phases, phase_source = _phases(flight, t, extra, config)
    out: dict[str, Any] = {
        "file": str(flight.path), "format": flight.format,
        "imu_rate_hz": _num(rate), "nyquist_hz": _num(rate / 2),
        "phase_source": phase_source, "notes": [],
        "thresholds": {"accel_vibration_metric_m_s2": list(ACCEL_METRIC_BANDS),
                       "delta_velocity_vibe_m_s": list(DELTA_VELOCITY_BANDS),
                       "verdicts": list(VERDICTS),
                       "source": "Flight Review (PX4/flight_review configured_plots.py, "
                                 "Vibration Metrics)"},
        "phases": {},
    }
    rotor = _rotor(flight, extra, phases.get("flight"), t, config)
    out["rotor"] = rotor
    if not rate >= config.min_rate_hz:
        out["notes"].append(f"the IMU is logged at {rate:.1f} Hz: too slow for vibration "
                            f"spectra (at least {config.min_rate_hz:.0f} Hz)")
    for name, mask in phases.items():
        out["phases"][name] = _phase(flight, imu, t, mask, rate, extra, rotor, config)
    if rotor.get("tracking") is None and rotor["source"] == "motor command" and rate >= \
            config.min_rate_hz and "flight" in phases:
        tracking = _tracking(imu, t, phases["flight"], rate, flight, config)
        rotor["tracking"] = tracking
        _label_tracked(out["phases"], tracking, config)
    out["dominant"] = _dominant(out["phases"])
    return out


# --------------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------------
def _rate(t: np.ndarray) -> float:
    dt = np.diff(t)
    dt = dt[dt > 0]
    return 1.0 / float(np.median(dt)) if dt.size else math.nan


def _extra_topics(flight: Flight) -> dict[tuple[str, int], dict[str, np.ndarray]]:
    if flight.format != "ulog" or not flight.path.is_file():
        return {}
    from replay.formats.inventory import ulog_datasets

    return ulog_datasets(flight.path, EXTRA_TOPICS)


def _motor_command(flight: Flight) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, mean normalised command 0..1 of the motors) from actuator_motors, or from the PWM
    of actuator_outputs' first four channels (1000-2000 us)."""
    if flight.has("actuator_motors", "motor1"):
        tab = flight.topics["actuator_motors"]
        cols = [np.asarray(tab[f"motor{i}"], dtype=np.float64) for i in range(1, 5)
                if f"motor{i}" in tab and np.isfinite(tab[f"motor{i}"]).any()]
        stacked = np.column_stack(cols)
        with np.errstate(all="ignore"):  # rows of NaN only (motors not yet published)
            mean = np.nansum(stacked, axis=1) / np.maximum(np.isfinite(stacked).sum(axis=1), 1)
        return np.asarray(tab["t"], dtype=np.float64), mean
    if flight.has("actuator_outputs", "servo1"):
        tab = flight.topics["actuator_outputs"]
        keep = np.ones(len(tab["t"]), bool)
        if "port" in tab:
            keep = np.asarray(tab["port"]) == np.nanmin(tab["port"])
        names = ("m1", "m2", "m3", "m4") if flight.has("actuator_outputs", "m1") else (
            "servo1", "servo2", "servo3", "servo4")
        pwm = np.column_stack([np.asarray(tab[c], dtype=np.float64)[keep] for c in names])
        if not np.nanmax(pwm) >= 800:  # not PWM microseconds (a disarmed ESC sees 900)
            return None
        return (np.asarray(tab["t"], dtype=np.float64)[keep],
                np.clip((np.nanmean(pwm, axis=1) - 1000.0) / 1000.0, 0.0, 1.0))
    return None


def _phases(flight: Flight, t: np.ndarray, extra: dict, config: VibrationConfig
            ) -> tuple[dict[str, np.ndarray], str]:
    """Boolean masks over the IMU samples: "ground" and "flight" (or "whole")."""
    land = extra.get(("vehicle_land_detected", 0))
    armed = None
    if flight.has("status", "armed"):
        st = flight.topics["status"]
        armed = held(np.asarray(st["t"], dtype=np.float64),
                     np.nan_to_num(np.asarray(st["armed"], dtype=np.float64)) > 0.5, t)
    if land is not None and "landed" in land and len(land["t"]):
        landed = held(land["t"], np.asarray(land["landed"]) > 0, t)
        flying = ~landed if armed is None else (armed & ~landed)
        source = "vehicle_land_detected.landed" + (" and the arming state" if armed is not None
                                                    else "")
    elif armed is not None:
        command = _motor_command(flight)
        if command is not None:
            lifting = held(command[0], np.nan_to_num(command[1]) > config.flying_command, t)
            flying, source = armed & lifting, ("the arming state and the motor command "
                                               f"(above {config.flying_command:.2f})")
        else:
            flying, source = armed, "the arming state"
    else:
        return {"whole": np.ones(t.size, bool)}, "none (no arming or landed state): the whole log"
    out = {"ground": ~flying, "flight": flying}
    return {k: v for k, v in out.items() if v.any()}, source


# --------------------------------------------------------------------------------------------
# spectra
# --------------------------------------------------------------------------------------------
def _runs(mask: np.ndarray, min_len: int) -> list[tuple[int, int]]:
    """[start, end) of the stretches of ``mask`` at least ``min_len`` samples long."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)
            if b - a >= min_len]


def _welch(x: np.ndarray, runs: list[tuple[int, int]], rate: float, nperseg: int
           ) -> tuple[np.ndarray, np.ndarray, int]:
    """(f, PSD, segments): Welch's PSD averaged over the runs, weighted by their segments."""
    from scipy.signal import welch

    total, weight = None, 0
    f = np.zeros(0)
    for a, b in runs:
        seg = x[a:b]
        seg = seg[np.isfinite(seg)]
        if seg.size < nperseg:
            continue
        f, p = welch(seg, fs=rate, nperseg=nperseg, detrend="constant")
        n = 1 + (seg.size - nperseg) // (nperseg // 2)
        total = p * n if total is None else total + p * n
        weight += n
    if total is None:
        return f, np.zeros(0), 0
    return f, total / weight, weight


def _band_rms(f: np.ndarray, psd: np.ndarray, lo: float, hi: float) -> float:
    if f.size < 2:
        return math.nan
    df = f[1] - f[0]
    sel = (f >= lo) & (f <= hi)
    return math.sqrt(float(np.sum(psd[sel]) * df)) if sel.any() else math.nan


def _phase(flight: Flight, imu: dict, t: np.ndarray, mask: np.ndarray, rate: float,
           extra: dict, rotor: dict[str, Any], config: VibrationConfig) -> dict[str, Any]:
    nperseg = max(8, int(round(config.segment_s * rate))) if math.isfinite(rate) else 8
    runs = _runs(mask, nperseg)
    t_in = t[mask]
    out: dict[str, Any] = {"duration_s": _num(_duration(t, mask), 5), "segments": 0,
                           "metric": _metric(extra, imu, t, mask,
                                             estimate=rate >= config.min_rate_hz)}
    if not rate >= config.min_rate_hz or not runs:
        out["note"] = ("no stretch of this phase is a Welch segment long" if rate >=
                       config.min_rate_hz else "IMU too slow for a spectrum")
        return out
    del t_in
    f_rotor = rotor.get("frequency_range_hz") if rotor.get("source") == "esc_status rpm" \
        else None
    nyquist = rate / 2
    for sensor, cols in SENSORS.items():
        if not all(flight.has("imu", c) for c in cols):
            continue
        spectra = {}
        for axis, col in zip(AXES, cols, strict=True):
            f, psd, segments = _welch(np.asarray(imu[col], dtype=np.float64), runs, rate,
                                      nperseg)
            spectra[axis] = psd
        if not segments:
            continue
        out["segments"] = segments
        total = sum(spectra.values())
        levels = {axis: _num(_band_rms(f, spectra[axis], config.min_peak_hz, nyquist))
                  for axis in AXES}
        peaks = _peaks(f, total, spectra, config, f_rotor)
        out[sensor] = {"unit": UNITS[sensor], "level_rms": levels,
                       "level_rms_total": _num(_band_rms(f, total, config.min_peak_hz,
                                                          nyquist)),
                       "peaks": peaks, "spectrum": _spectrum(f, spectra, config)}
    return out


def _duration(t: np.ndarray, mask: np.ndarray) -> float:
    if t.size < 2:
        return 0.0
    dt = np.diff(t, append=t[-1])
    dt = np.where((dt > 0) & (dt < 1.0), dt, 0.0)
    return float(np.sum(dt[mask]))


def _peaks(f: np.ndarray, total: np.ndarray, spectra: dict[str, np.ndarray],
           config: VibrationConfig, f_rotor: list[float] | None) -> list[dict[str, Any]]:
    """The strongest local maxima of the summed PSD above ``min_peak_hz``, by band power."""
    from scipy.signal import find_peaks

    if f.size < 3:
        return []
    sel = f >= config.min_peak_hz
    floor = float(np.median(total[sel])) if sel.any() else 0.0
    idx, _ = find_peaks(total, prominence=floor)
    idx = [i for i in idx if f[i] >= config.min_peak_hz]
    found = []
    for i in idx:
        lo, hi = f[i] - config.peak_band_hz, f[i] + config.peak_band_hz
        band = {axis: _band_rms(f, spectra[axis], lo, hi) for axis in AXES}
        found.append((_band_rms(f, total, lo, hi), i, band))
    found.sort(key=lambda x: -x[0])
    out = []
    for level, i, band in found[:config.peaks]:
        peak: dict[str, Any] = {
            "frequency_hz": _num(float(f[i])), "psd": _num(float(total[i])),
            "level_rms": _num(level), "level_rms_axis": {a: _num(v) for a, v in band.items()},
            "axis": max(band, key=lambda a: band[a]),
            "prominence_over_floor": _num(float(total[i]) / floor if floor > 0 else math.nan, 3)}
        if f_rotor:
            peak.update(_harmonic(float(f[i]), f_rotor, config))
        out.append(peak)
    return out


def _harmonic(freq: float, f_rotor: list[float], config: VibrationConfig) -> dict[str, Any]:
    """Harmonic k of the rotors when ``freq`` lies within k times the range (5th to 95th
    percentile) their frequency took in flight, give or take ``harmonic_tolerance``."""
    slack = config.harmonic_tolerance
    lo, hi = f_rotor[0] * (1 - slack), f_rotor[1] * (1 + slack)
    for k in range(1, int(freq // max(lo, 1e-9)) + 1):
        if k * lo <= freq <= k * hi:
            what = "rotor speed" if k == 1 else f"{k}x rotor speed" + (
                " (blade pass of 2-blade props)" if k == 2 else "")
            return {"rotor_harmonic": k, "relation": what}
    mid = 0.5 * (f_rotor[0] + f_rotor[1])
    return {"rotor_harmonic": None,
            "relation": f"{freq / mid:.2f}x the rotors' mean frequency: not a harmonic"}


def _spectrum(f: np.ndarray, spectra: dict[str, np.ndarray], config: VibrationConfig
              ) -> dict[str, list[float | None]]:
    step = max(1, int(math.ceil(f.size / config.spectrum_points)))
    out: dict[str, list[float | None]] = {"frequency_hz": [_num(float(x)) for x in f[::step]]}
    for axis, psd in spectra.items():
        out[axis] = [_num(float(x)) for x in psd[::step]]
    return out


# --------------------------------------------------------------------------------------------
# PX4's metric and the rotors
# --------------------------------------------------------------------------------------------
def _verdict(value: float, bands: tuple[float, float]) -> str | None:
    if not math.isfinite(value):
        return None
    return VERDICTS[int(np.searchsorted(bands, value, side="right"))]


def _stats(values: np.ndarray, bands: tuple[float, float], source: str, unit: str
           ) -> dict[str, Any]:
    v = values[np.isfinite(values)]
    if not v.size:
        return {"source": source, "unit": unit, "mean": None, "max": None, "verdict": None}
    p95 = float(np.percentile(v, 95))
    return {"source": source, "unit": unit, "mean": _num(float(v.mean())),
            "p95": _num(p95), "max": _num(float(v.max())), "verdict": _verdict(p95, bands),
            "bands": list(bands)}


def _metric(extra: dict, imu: dict, t: np.ndarray, mask: np.ndarray, estimate: bool
            ) -> dict[str, Any]:
    """PX4's accelerometer vibration metric over the phase (its 95th percentile decides the
    verdict, so that one bump at touchdown does not): as logged per IMU instance, or (older
    logs) estimator_status.vibe[2] unless all zero (firmware that did not compute it); and,
    with ``estimate`` (an IMU logged fast enough), as estimated from the IMU samples."""
    if not t.size or not mask.any():
        return {}
    t0, t1 = float(t[mask][0]), float(t[mask][-1])
    logged = {}
    for (name, multi), d in sorted(extra.items()):
        if name != "vehicle_imu_status" or "accel_vibration_metric" not in d:
            continue
        inside = held(t, mask, d["t"]) & (d["t"] >= t0) & (d["t"] <= t1)
        logged[str(multi)] = _stats(np.asarray(d["accel_vibration_metric"], float)[inside],
                                    ACCEL_METRIC_BANDS,
                                    f"vehicle_imu_status[{multi}].accel_vibration_metric",
                                    "m/s^2")
    out: dict[str, Any] = {"accel_vibration_metric": logged} if logged else {}
    est = extra.get(("estimator_status", 0))
    if not logged and est is not None and np.any(est.get("vibe[2]", 0)):
        inside = held(t, mask, est["t"]) & (est["t"] >= t0) & (est["t"] <= t1)
        out["delta_velocity_vibe"] = _stats(np.asarray(est["vibe[2]"], float)[inside],
                                            DELTA_VELOCITY_BANDS, "estimator_status.vibe[2]",
                                            "m/s")
    if not estimate:
        return out
    out["accel_vibration_estimate"] = _stats(
        _estimated_metric(imu)[mask], ACCEL_METRIC_BANDS,
        "estimated from the IMU samples as PX4 computes accel_vibration_metric (norm of the "
        "sample-to-sample change of the acceleration, low-passed 0.99/0.01; at the logged "
        "rate)", "m/s^2")
    return out


def _estimated_metric(imu: dict) -> np.ndarray:
    """PX4's accel_vibration_metric from the logged samples: metric = 0.99 metric +
    0.01 |a_k - a_k-1| (PX4-Autopilot src/modules/sensors/vehicle_imu/VehicleIMU.cpp,
    ``UpdateAccelVibrationMetrics``, on the acceleration since v1.13, on the delta velocity
    before, whence the m/s units and lower bands of older logs). On quadrotor_local.ulg it
    gives 1.52 m/s^2 in flight where the logged metric is 1.50 (the logged rate, 222 Hz, is
    close to the sensor's there)."""
    from scipy.signal import lfilter

    acc = np.column_stack([np.asarray(imu[c], dtype=np.float64) for c in SENSORS["accel"]])
    change = np.linalg.norm(np.diff(acc, axis=0), axis=1)
    change = np.nan_to_num(np.concatenate((change[:1], change)), nan=0.0)
    if not change.size:
        return change
    smoothed, _ = lfilter([0.01], [1.0, -0.99], change, zi=[0.99 * change[0]])
    return smoothed


def _rotor(flight: Flight, extra: dict, flying: np.ndarray | None, t: np.ndarray,
           config: VibrationConfig) -> dict[str, Any]:
    """The rotor frequency in flight: from esc_status RPM, else what the motor command says."""
    esc = extra.get(("esc_status", 0))
    if esc is not None and flying is not None and flying.any():
        t0, t1 = float(t[flying][0]), float(t[flying][-1])
        inside = (esc["t"] >= t0) & (esc["t"] <= t1)
        rpms = [np.asarray(esc[k], dtype=np.float64)[inside] for k in sorted(esc)
                if k.startswith("esc[") and k.endswith("].esc_rpm")]
        rpm = np.concatenate(rpms) if rpms else np.zeros(0)
        rpm = rpm[np.isfinite(rpm) & (rpm > 0)]
        if rpm.size:
            mean = float(np.mean(np.abs(rpm)))
            return {"source": "esc_status rpm", "rpm_mean": _num(mean),
                    "rpm_p5_p95": [_num(float(np.percentile(rpm, 5))),
                                   _num(float(np.percentile(rpm, 95)))],
                    "frequency_hz": _num(mean / 60.0),
                    "frequency_range_hz": [_num(float(np.percentile(rpm, 5)) / 60.0),
                                           _num(float(np.percentile(rpm, 95)) / 60.0)],
                    "blade_pass_2_blades_hz":
                    _num(2 * mean / 60.0)}
    command = _motor_command(flight)
    if command is None:
        return {"source": "none", "note": "the log has neither RPM nor motor commands"}
    out: dict[str, Any] = {"source": "motor command", "tracking": None}
    if flying is not None and flying.any():
        t0, t1 = float(t[flying][0]), float(t[flying][-1])
        inside = (command[0] >= t0) & (command[0] <= t1)
        u = command[1][inside]
        out["command_mean_in_flight"] = _num(float(np.nanmean(u))) if u.size else None
    return out


def _tracking(imu: dict, t: np.ndarray, flying: np.ndarray, rate: float, flight: Flight,
              config: VibrationConfig) -> dict[str, Any] | None:
    """Fit the dominant accelerometer peak of 2 s windows in flight against the mean motor
    command: a rotor's frequency follows it (f = a + b u, a near 0), a resonance does not."""
    command = _motor_command(flight)
    if command is None:
        return None
    window = int(round(config.track_window_s * rate))
    nperseg = max(8, int(round(config.segment_s * rate)))
    freqs, cmds = [], []
    acc = [np.asarray(imu[c], dtype=np.float64) for c in SENSORS["accel"]]
    for a, b in _runs(flying, window):
        for start in range(a, b - window + 1, window):
            runs = [(start, start + window)]
            parts = [_welch(x, runs, rate, nperseg) for x in acc]
            f = parts[0][0]
            if not parts[0][2]:
                continue
            total = sum(p[1] for p in parts)
            sel = f >= config.min_peak_hz
            if not sel.any():
                continue
            freqs.append(float(f[sel][np.argmax(total[sel])]))
            tw = t[start:start + window]
            inside = (command[0] >= tw[0]) & (command[0] <= tw[-1])
            cmds.append(float(np.nanmean(command[1][inside])) if inside.any() else math.nan)
    f_arr, u_arr = np.asarray(freqs), np.asarray(cmds)
    ok = np.isfinite(f_arr) & np.isfinite(u_arr)
    if ok.sum() < 5 or np.ptp(u_arr[ok]) < 0.02:
        return {"windows": int(ok.sum()), "note": "too few windows or too steady a command "
                "to tell a rotor peak from a resonance"}
    slope, intercept = np.polyfit(u_arr[ok], f_arr[ok], 1)
    r = float(np.corrcoef(u_arr[ok], f_arr[ok])[0, 1]) if np.ptp(f_arr[ok]) > 0 else 0.0
    hover = float(np.median(u_arr[ok]))
    follows = r > 0.6 and slope > 0
    return {"windows": int(ok.sum()), "slope_hz_per_command": _num(float(slope)),
            "intercept_hz": _num(float(intercept)), "correlation": _num(r, 3),
            "follows_command": bool(follows),
            "estimated_frequency_hz": _num(float(intercept + slope * hover)) if follows
            else None, "at_command": _num(hover),
            "frequency_range_hz": [_num(float(intercept + slope * np.percentile(u_arr[ok], q)))
                                   for q in (5, 95)] if follows else None,
            "note": ("the dominant peak follows the motor command: a rotor frequency, "
                     "estimated at the median command" if follows else
                     "the dominant peak does not follow the motor command: a frame resonance "
                     "or noise rather than the rotors")}


def _label_tracked(phases: dict[str, Any], tracking: dict[str, Any] | None,
                   config: VibrationConfig) -> None:
    """With an estimated rotor frequency, say which flight peaks are its harmonics."""
    f_rotor = (tracking or {}).get("frequency_range_hz")
    if not f_rotor or "flight" not in phases:
        return
    for sensor in SENSORS:
        for peak in phases["flight"].get(sensor, {}).get("peaks", []):
            peak.update(_harmonic(peak["frequency_hz"], f_rotor, config))
            peak["relation"] += " (estimated from the motor command)"


def _dominant(phases: dict[str, Any]) -> list[dict[str, Any]]:
    """The headline: the strongest accelerometer peaks in flight (else of any phase)."""
    for name in ("flight", "whole", "ground"):
        peaks = phases.get(name, {}).get("accel", {}).get("peaks")
        if peaks:
            return [{"phase": name, **{k: p[k] for k in ("frequency_hz", "level_rms", "axis")},
                     **({"relation": p["relation"]} if "relation" in p else {})}
                    for p in peaks]
    return []


# --------------------------------------------------------------------------------------------
# text and figure
# --------------------------------------------------------------------------------------------
def format_text(report: dict[str, Any]) -> str:
    """The text of ``aliv vibration``: the headline peaks, then each phase."""
    lines = [f"{report['file']}: IMU at {report['imu_rate_hz']} Hz (spectra up to "
             f"{report['nyquist_hz']} Hz); phases from {report['phase_source']}"]
    rotor = report["rotor"]
    if rotor["source"] == "esc_status rpm":
        lines.append(f"rotors: {rotor['rpm_mean']:.0f} rpm mean in flight = "
                     f"{rotor['frequency_hz']} Hz (blade pass of 2-blade props "
                     f"{rotor['blade_pass_2_blades_hz']} Hz), from esc_status")
    elif rotor.get("tracking"):
        tr = rotor["tracking"]
        est = (f": rotor frequency ~{tr['estimated_frequency_hz']} Hz at command "
               f"{tr['at_command']}" if tr.get("estimated_frequency_hz") else "")
        lines.append(f"rotors: no RPM in the log; {tr['note']}{est}")
    elif rotor["source"] == "none":
        lines.append(f"rotors: {rotor['note']}")
    if report["dominant"]:
        lines.append("dominant peaks ({} accelerometer):".format(report["dominant"][0]["phase"]))
        for p in report["dominant"]:
            rel = f", {p['relation']}" if p.get("relation") else ""
            lines.append(f"  {p['frequency_hz']:>7.1f} Hz  {p['level_rms']:.3g} m/s^2 RMS, "
                         f"mostly {p['axis']}{rel}")
    elif any(ph.get("accel") for ph in report["phases"].values()):
        lines.append("dominant peaks: none, the accelerometer spectra are flat (no peak above "
                     "their median)")
    for name, ph in report["phases"].items():
        lines.append(f"{name} ({ph['duration_s']:.1f} s):")
        lines += [f"  PX4 metric: {line}" for line in _metric_lines(ph.get("metric", {}))]
        for sensor in SENSORS:
            s = ph.get(sensor)
            if not s:
                continue
            lv = s["level_rms"]
            lines.append(f"  {sensor} vibration RMS above the motion band: x {lv['x']:.3g}, "
                         f"y {lv['y']:.3g}, z {lv['z']:.3g} {s['unit']}")
            if s["peaks"]:
                lines.append("    peaks: " + "; ".join(
                    f"{p['frequency_hz']:.1f} Hz {p['level_rms']:.3g} ({p['axis']})"
                    for p in s["peaks"]))
        if ph.get("note"):
            lines.append(f"  {ph['note']}")
    lines += [f"note: {n}" for n in report["notes"]]
    return "\n".join(lines)


def _metric_lines(metric: dict[str, Any]) -> list[str]:
    if "accel_vibration_metric" in metric:
        stats = list(metric["accel_vibration_metric"].values())
    elif "delta_velocity_vibe" in metric:
        stats = [metric["delta_velocity_vibe"]]
    else:
        stats = [metric["accel_vibration_estimate"]] if metric.get(
            "accel_vibration_estimate") else []
    out = []
    for s in stats:
        if s.get("mean") is None:
            continue
        lo, hi = s["bands"]
        out.append(f"{s['source'].split(' (')[0]}: mean {s['mean']:.3g}, 95 % {s['p95']:.3g}, "
                   f"max {s['max']:.3g} {s['unit']} -> {s['verdict']} (Flight Review: good "
                   f"below {lo}, too high above {hi})")
    return out


def plot(report: dict[str, Any], path: str | os.PathLike[str] | BinaryIO) -> None:
    """The spectra (accelerometer and gyro, one panel per phase and sensor, an axis a line)
    with the peaks marked and the rotor frequency's harmonics where known, as a PNG
    (``path``: a file name or a binary file object)."""
    phases = [(n, ph) for n, ph in report["phases"].items() if any(s in ph for s in SENSORS)]
    if not phases:
        raise ValueError(f"{report['file']}: no spectrum to plot (the IMU is logged too slowly "
                         "or no phase is long enough)")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(phases), 2, figsize=(12, 3.6 * len(phases)), squeeze=False)
    rotor_hz = report["rotor"].get("frequency_hz") or (
        report["rotor"].get("tracking") or {}).get("estimated_frequency_hz")
    for row, (name, ph) in zip(axes, phases, strict=True):
        for ax, sensor in zip(row, SENSORS, strict=True):
            s = ph.get(sensor)
            if not s:
                ax.set_visible(False)
                continue
            f = np.asarray(s["spectrum"]["frequency_hz"], dtype=float)
            for axis in AXES:
                ax.semilogy(f, np.asarray(s["spectrum"][axis], dtype=float), lw=0.8,
                            label=axis)
            for p in s["peaks"]:
                ax.axvline(p["frequency_hz"], color="k", lw=0.6, ls=":")
                ax.annotate(f"{p['frequency_hz']:.0f} Hz", (p["frequency_hz"], p["psd"]),
                            fontsize=7, xytext=(2, 2), textcoords="offset points")
            if rotor_hz and name == "flight":
                nyq = report["nyquist_hz"] or 0
                for k in range(1, int(nyq // rotor_hz) + 1):
                    ax.axvline(k * rotor_hz, color="r", lw=0.5, alpha=0.5)
            ax.set_title(f"{name}: {sensor} PSD ({s['unit']})^2/Hz", fontsize=9)
            ax.set_xlabel("Hz")
            ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=90, format="png")
    plt.close(fig)


def html_section(report: dict[str, Any]) -> str:
    """The vibration section of ``aliv estimate --report``: the dominant peaks, each phase's
    levels and PX4 metric, and the spectra as an embedded PNG."""
    import base64
    import html
    import io

    rows = "".join(
        f"<tr><td>{html.escape(p['phase'])}</td><td>{p['frequency_hz']}</td>"
        f"<td>{p['level_rms']}</td><td>{p['axis']}</td>"
        f"<td>{html.escape(p.get('relation', ''))}</td></tr>" for p in report["dominant"])
    phases = "".join(
        f"<li>{html.escape(name)} ({ph['duration_s']} s): "
        f"{html.escape('; '.join(_metric_lines(ph.get('metric', {}))) or 'no metric')}</li>"
        for name, ph in report["phases"].items())
    try:
        buf = io.BytesIO()
        plot(report, buf)
        img = ("<img alt=\"vibration spectra\" src=\"data:image/png;base64,"
               f"{base64.b64encode(buf.getvalue()).decode('ascii')}\">")
    except ValueError as exc:  # no spectrum: say why instead
        img = f"<p>{html.escape(str(exc))}</p>"
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in report["notes"])
    return ("<h2>Vibration</h2><table><tr><th>phase</th><th>peak (Hz)</th>"
            "<th>level (m/s^2 RMS)</th><th>axis</th><th>rotors</th></tr>"
            f"{rows}</table><ul>{phases}{notes}</ul>{img}")
