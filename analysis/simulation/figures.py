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
    """Responses against references (estimates too when they fed the controller), and PWM."""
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
