"""Figures of a scenario run, laid out like the seed's figs 4-7 and 10 (no file I/O here)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # figures are rendered to files; never open a window

import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.model.airframe import ACTUATOR_NAMES  # noqa: E402
from analysis.simulation.scenarios import SIGNALS, ScenarioResult  # noqa: E402

_LABELS = {
    "roll_deg": "roll φ [deg]", "pitch_deg": "pitch θ [deg]", "yaw_deg": "yaw ψ [deg]",
    "x_m": "x (north) [m]", "y_m": "y (east) [m]", "z_m": "z (down) [m]",
}


def scenario_figure(result: ScenarioResult) -> Figure:
    """Responses against references (estimates too when they fed the controller), and PWM;
    for est-attitude and est-altitude, the open-loop estimates against the truth."""
    if result.open_loop is not None:
        return estimator_figure(result)
    scenario = result.scenario
    t = result.log.time_s
    stepped = {s.signal for s in scenario.steps}
    fig, axes = plt.subplots(4, 2, figsize=(11, 10), sharex=True, constrained_layout=True)
    for ax, name in zip(axes[:3].ravel(), SIGNALS, strict=True):
        if scenario.feedback != "truth" and name in ("roll_deg", "pitch_deg", "yaw_deg", "z_m"):
            ax.plot(t, result.signal(name, "estimate"), color="C1", lw=0.5, alpha=0.5,
                    label="estimate fed back")
        ax.plot(t, result.signal(name), color="C0", lw=1.4, label="response")
        ax.plot(t, result.signal(name, "reference"), color="k", ls="--", lw=1.0,
                label="reference")
        ax.set_ylabel(_LABELS[name])
        ax.grid(True, alpha=0.3)
        if name in stepped:
            m = result.metrics[name]
            ax.set_title(
                f"rise {m.rise_time_s:.2f} s, settle {_fmt(m.settling_time_s)} s, "
                f"overshoot {m.overshoot_pct:.1f}%", fontsize=9)
    axes[0, 0].legend(fontsize=8, loc="best")
    pwm = result.log.pwm_us
    for i in range(4):
        axes[3, 0].plot(t, pwm[:, i], lw=0.9, label=ACTUATOR_NAMES[i])
        axes[3, 1].plot(t, pwm[:, 4 + i], lw=0.9, label=ACTUATOR_NAMES[4 + i])
    axes[3, 0].set_ylabel("motor PWM [µs]")
    axes[3, 1].set_ylabel("servo PWM [µs]")
    for ax in axes[3]:
        ax.legend(fontsize=8, ncol=2, loc="best")
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("time [s]")
    fig.suptitle(f"aliv scenario {scenario.name} (the seed's {scenario.figure}): "
                 f"{scenario.description}; noise seed {result.seed}", fontsize=11)
    return fig


def _fmt(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def estimator_figure(result: ScenarioResult) -> Figure:
    """Figs 8-9: each estimate against the truth and the unfiltered measurement, with the
    RMSE, noise and lag of the JSON in the titles."""
    ol = result.open_loop
    assert ol is not None
    e = result.extra
    if result.scenario.name == "est-attitude":
        deg = 180.0 / 3.141592653589793
        rows = [(f"{n} [deg]", ol.t, ol.attitude[:, i] * deg, ol.attitude_truth[:, i] * deg,
                 ol.attitude_measured[:, i] * deg, n)
                for i, n in enumerate(("roll", "pitch", "yaw"))]
        units = "deg"
    else:
        rows = [("z (down) [m]", ol.t_baro, ol.z, ol.z_truth, ol.z_measured, "z"),
                ("z' (down) [m/s]", ol.t_baro, ol.z_dot, ol.z_dot_truth, None, "w")]
        units = "m"
    fig, axes = plt.subplots(len(rows), 1, figsize=(11, 3.0 * len(rows)), sharex=True,
                             constrained_layout=True)
    for ax, (label, t, est, truth, meas, key) in zip(axes, rows, strict=True):
        if meas is not None:
            ax.plot(t, meas, color="0.6", lw=0.5, label="measurement (unfiltered)")
        ax.plot(t, truth, color="k", lw=1.2, label="truth")
        ax.plot(t, est, color="C1", lw=1.0, label="estimate")
        unit = "m_s" if key == "w" else units
        ax.set_title(f"RMSE {e[f'{key}_rmse_{unit}']:.3g}, noise {e[f'{key}_noise_{unit}']:.3g}"
                     f", lag {e[f'{key}_lag_s'] * 1000:.0f} ms; measurement RMSE "
                     f"{e[f'{key}_measurement_rmse_{unit}']:.3g}", fontsize=9)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"aliv scenario {result.scenario.name} (the seed's {result.scenario.figure}), "
                 f"open loop on a flown trajectory; noise seed {result.seed}", fontsize=11)
    return fig
