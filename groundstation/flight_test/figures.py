"""The figures of a flight test, from the vehicle's own telemetry: the step metrics of
``aliv scenario`` (:func:`analysis.simulation.step_metrics.step_metrics`, per signal, against
the manoeuvre's references), and what each manoeuvre is for (the hover's altitude and drift,
the yaw manoeuvres' peak rate and the theta servos).

Times are the vehicle's (``t_boot_s``) from the manoeuvre's start. Angles are the vehicle's
estimate (ATTITUDE), positions its local position (LOCAL_POSITION_NED), both relative to the
start: x, y, z and yaw as offsets from where the manoeuvre began, roll and pitch as they are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.simulation.scenarios import SIGNALS
from analysis.simulation.step_metrics import SETTLING_BAND, StepMetrics, step_metrics
from groundstation.flight_test.manoeuvres import Manoeuvre

DEG = math.pi / 180.0
#: |roll| or |pitch| beyond this anywhere in the window: not a stable flight
UNSTABLE_TILT_DEG = 60.0


@dataclass(frozen=True)
class Start:
    """Where and when the manoeuvre began (local NED, m; yaw rad; vehicle time s)."""

    t_boot_s: float
    x: float
    y: float
    z: float
    yaw: float


@dataclass(frozen=True)
class Telemetry:
    """The columns the figures read, each a (time, values...) pair of arrays."""

    attitude_t: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    position_t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    #: the theta servos' PWM (SERVO_OUTPUT_RAW, named by the output mapping)
    outputs_t: np.ndarray
    s_theta2: np.ndarray
    s_theta4: np.ndarray

    @classmethod
    def from_topics(cls, attitude: dict[str, np.ndarray], position: dict[str, np.ndarray],
                    outputs: dict[str, np.ndarray] | None) -> Telemetry:
        empty = np.zeros(0)
        outputs = outputs or {}
        return cls(attitude["t_boot_s"], attitude["roll"], attitude["pitch"], attitude["yaw"],
                   attitude["yaw_rate"], position["t_boot_s"], position["x"], position["y"],
                   position["z"], outputs.get("t_boot_s", empty), outputs.get("s_theta2", empty),
                   outputs.get("s_theta4", empty))


def _window(t: np.ndarray, start: float, end: float) -> np.ndarray:
    return (t >= start) & (t <= end) & np.isfinite(t)


def signals(manoeuvre: Manoeuvre, tel: Telemetry, start: Start) -> dict[str, np.ndarray]:
    """Each reported signal over the window, in its reported unit, with its time."""
    end = start.t_boot_s + manoeuvre.duration_s
    a = _window(tel.attitude_t, start.t_boot_s, end)
    p = _window(tel.position_t, start.t_boot_s, end)
    ta, tp = tel.attitude_t[a] - start.t_boot_s, tel.position_t[p] - start.t_boot_s
    yaw = np.unwrap(tel.yaw[a]) if a.any() else tel.yaw[a]
    if yaw.size:
        yaw = yaw - 2 * math.pi * round((yaw[0] - start.yaw) / (2 * math.pi)) - start.yaw
    return {
        "t_attitude": ta, "t_position": tp,
        "roll_deg": tel.roll[a] / DEG, "pitch_deg": tel.pitch[a] / DEG, "yaw_deg": yaw / DEG,
        "x_m": tel.x[p] - start.x, "y_m": tel.y[p] - start.y, "z_m": tel.z[p] - start.z,
    }


def step_figures(manoeuvre: Manoeuvre, tel: Telemetry, start: Start
                 ) -> dict[str, StepMetrics]:
    """``aliv scenario``'s step metrics per signal: against the reference where the signal
    steps, otherwise its largest excursion (``peak_abs``)."""
    series = signals(manoeuvre, tel, start)
    stepped = {s.signal: s for s in manoeuvre.steps}
    out: dict[str, StepMetrics] = {}
    for name in SIGNALS:
        t = series["t_attitude" if name.endswith("_deg") else "t_position"]
        y = series[name]
        if y.size < 2:
            continue
        step = stepped.get(name)
        if step is None:
            out[name] = step_metrics(t, y)
            continue
        r = manoeuvre.reference_series(t, name)
        before = r[t < step.time_s]
        out[name] = step_metrics(t, y, step.time_s, float(before[-1]) if before.size else 0.0,
                                 float(r[-1]))
    return out


def hold_figures(manoeuvre: Manoeuvre, tel: Telemetry, start: Start,
                 target_z: float) -> dict[str, float]:
    """How still the vehicle held: altitude against the target, drift from the start point,
    the largest tilt."""
    series = signals(manoeuvre, tel, start)
    z = series["z_m"] + start.z
    horizontal = np.hypot(series["x_m"], series["y_m"])
    tilt = np.concatenate([np.abs(series["roll_deg"]), np.abs(series["pitch_deg"])])
    return {
        "altitude_target_m": -target_z,
        "altitude_mean_m": float(-np.mean(z)) if z.size else math.nan,
        "altitude_error_max_m": float(np.max(np.abs(z - target_z))) if z.size else math.nan,
        "horizontal_drift_max_m": float(np.max(horizontal)) if horizontal.size else math.nan,
        "max_abs_roll_deg": float(np.max(np.abs(series["roll_deg"]))) if tilt.size else
        math.nan,
        "max_abs_pitch_deg": float(np.max(np.abs(series["pitch_deg"]))) if tilt.size else
        math.nan,
        "stable": bool(tilt.size and np.max(tilt) < UNSTABLE_TILT_DEG),
    }


def yaw_figures(manoeuvre: Manoeuvre, tel: Telemetry, start: Start) -> dict[str, float]:
    """The yaw manoeuvres' figures, as ``aliv scenario yaw-90`` names them: the peak yaw
    rate, the turn, and how the theta servos (3 and 4) follow the yaw rate."""
    end = start.t_boot_s + manoeuvre.duration_s
    a = _window(tel.attitude_t, start.t_boot_s, end)
    r = tel.yaw_rate[a]
    yaw = signals(manoeuvre, tel, start)["yaw_deg"]
    out: dict[str, float] = {
        "peak_yaw_rate_deg_s": float(np.max(np.abs(r)) / DEG) if r.size else math.nan,
        "yaw_turned_deg": float(yaw[-1] - yaw[0]) if yaw.size else math.nan,
        "peak_yaw_excursion_deg": float(np.max(np.abs(yaw - yaw[0]))) if yaw.size else math.nan,
    }
    o = _window(tel.outputs_t, start.t_boot_s, end)
    if np.count_nonzero(o) >= 3 and a.any():
        rate_at = np.interp(tel.outputs_t[o], tel.attitude_t[a], r)
        s3, s4 = tel.s_theta2[o], tel.s_theta4[o]
        out.update({
            "servo_samples": int(np.count_nonzero(o)),
            "servo3_yaw_rate_correlation": _correlation(s3, rate_at),
            "servo4_yaw_rate_correlation": _correlation(s4, rate_at),
            "servo3_servo4_correlation": _correlation(s3, s4),
            "servo3_peak_us": float(np.max(np.abs(s3 - np.median(s3)))),
            "servo4_peak_us": float(np.max(np.abs(s4 - np.median(s4)))),
        })
    return out


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    if a.size < 2 or np.std(a) == 0 or np.std(b) == 0:
        return 0.0
    return float(np.corrcoef(a, b)[0, 1])


__all__ = ["SETTLING_BAND", "Start", "Telemetry", "hold_figures", "signals", "step_figures",
           "yaw_figures"]
