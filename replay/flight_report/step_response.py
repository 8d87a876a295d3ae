"""The step response of each rate loop, as Flight Review's PID analysis estimates it.

Flight Review (PX4/flight_review, ``app/plot_app/pid_analysis.py``, class ``Trace``, after
Florian Melsheimer's PID-Analyzer, github.com/Plasmatree/PID-Analyzer) estimates the closed
loop's response from the rate setpoint (vehicle_rates_setpoint) to the measured rate
(vehicle_angular_velocity) by deconvolution, with no test signal:

1. both put on one evenly spaced time grid (the setpoint held between its updates, as the
   controller holds it);
2. cut into windows of ``window_s`` (1 s) that overlap 15 in 16, each weighted by a Hann
   window;
3. in each window, the impulse response by Wiener deconvolution, ``G conj(H) / (|H|^2 +
   1/SNR)`` with H and G the spectra of the setpoint and the rate, zero-padded to a multiple
   of 1024 samples, and a signal-to-noise ratio of 10 below ``cutoff_hz`` (25 Hz) falling to
   nothing above it along a Gaussian edge: what the setpoint does not excite is not
   believed; its running sum over the first ``response_s`` (0.5 s) is that window's step
   response;
4. windows whose setpoint stays under ``min_input_deg_s`` (20 deg/s: hovering, nothing to
   learn from) are dropped, and so are those over ``high_input_deg_s`` (500 deg/s, which
   Flight Review shows apart as the "high rates" response);
5. the step responses of the windows that are left are made into a 2-D histogram (time
   against response, 1000 bins over -1.5..3.5), smoothed along the response axis, each time
   column scaled to its peak; the estimate is the mean response weighted by the squared
   histogram: the most common trace, robust to a few bad windows.

Read off it, as Flight Review's newer ``rate_response.py`` (``ClosedLoopResponse.metrics``)
defines them: ``final`` the mean over the last 40 % of the response (1 is a loop that holds
its setpoint), ``delay_s`` the time to 50 % of it, ``rise_time_s`` from 10 % to 90 % of it,
``overshoot_pct`` how far the peak goes beyond it. A rate logged slowly (a 30-50 Hz
vehicle_angular_velocity) gives a coarse estimate: the figures are then good to a sample
period, and ``sample_rate_hz`` says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: the axes, as the schema's rate columns name them
AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class StepConfig:
    """PID-Analyzer's settings, as Flight Review runs them (``Trace``'s class attributes)."""

    window_s: float = 1.0  # framelen: the window each deconvolution sees
    response_s: float = 0.5  # resplen: how much of the response is kept
    cutoff_hz: float = 25.0  # cutfreq: above it the setpoint is not believed
    superposition: int = 16  # superpos: windows per window length (15/16 overlap)
    min_input_deg_s: float = 20.0  # a window whose setpoint stays below is left out
    high_input_deg_s: float = 500.0  # ... and one whose setpoint goes beyond (high rates)
    bins: int = 1000  # response bins of the histogram over -1.5..3.5
    smoothing_bins: float = 7.0  # its Gaussian smoothing along the response axis
    snr: float = 10.0  # the Wiener filter's signal-to-noise ratio below the cutoff
    min_rate_hz: float = 20.0  # a rate logged slower than this gives no estimate
    max_gap_factor: float = 3.0  # a gap over this many sample periods splits the data
    min_excited_s: float = 5.0  # less excited flight than this: the estimate is rough
    coarse_rate_hz: float = 100.0  # a rate logged slower: the times are coarse


RESPONSE_RANGE = (-1.5, 3.5)


@dataclass(frozen=True)
class StepResponse:
    """One axis's estimate: the response (``t`` s from the step, ``response`` in units of the
    step) or None with ``note`` saying why not, and the figures read off it."""

    axis: str
    t: np.ndarray | None
    response: np.ndarray | None
    windows: int
    sample_rate_hz: float
    max_setpoint_deg_s: float
    note: str | None = None

    def figures(self) -> dict[str, float | int | str | None]:
        """``rise_time_s``, ``overshoot_pct``, ``delay_s``, ``final``, ``peak``,
        ``peak_time_s``, ``windows``, ``sample_rate_hz``, ``max_setpoint_deg_s``, ``note``."""
        out: dict[str, float | int | str | None] = {
            "rise_time_s": None, "overshoot_pct": None, "delay_s": None, "final": None,
            "peak": None, "peak_time_s": None, "windows": self.windows,
            "sample_rate_hz": _round(self.sample_rate_hz, 4),
            "max_setpoint_deg_s": _round(self.max_setpoint_deg_s, 4), "note": self.note}
        if self.t is None or self.response is None:
            return out
        out.update(step_figures(self.t, self.response))
        return out


def _round(x: float | None, digits: int) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(f"{x:.{digits}g}")


def step_figures(t: np.ndarray, response: np.ndarray) -> dict[str, float | None]:
    """Rise time (10-90 %), delay (50 %), overshoot, final value and peak of a step response
    (the definitions of Flight Review's ``ClosedLoopResponse.metrics``; module doc)."""
    final = float(np.mean(response[t >= 0.6 * t[-1]]))
    peak_at = int(np.argmax(response))
    out: dict[str, float | None] = {"final": _round(final, 4),
                                    "peak": _round(float(response[peak_at]), 4),
                                    "peak_time_s": _round(float(t[peak_at]), 4),
                                    "rise_time_s": None, "delay_s": None,
                                    "overshoot_pct": None}
    if not final > 0.1:  # no response to speak of: nothing to time
        return out

    def crossing(level: float) -> float:
        """The time the response first reaches ``level`` of its final value, between the
        samples either side (linear)."""
        above = np.flatnonzero(response >= level * final)
        if above.size == 0:
            return math.nan
        k = int(above[0])
        if k == 0:
            return float(t[0])
        y0, y1 = response[k - 1], response[k]
        frac = (level * final - y0) / (y1 - y0) if y1 != y0 else 1.0
        return float(t[k - 1] + frac * (t[k] - t[k - 1]))

    out["rise_time_s"] = _round(crossing(0.9) - crossing(0.1), 4)
    out["delay_s"] = _round(crossing(0.5), 4)
    out["overshoot_pct"] = _round(max(0.0, (float(response[peak_at]) - final) / final * 100.0), 4)
    return out


def _segments(t: np.ndarray, keep: np.ndarray, max_gap: float) -> list[tuple[int, int]]:
    """(start, end) index ranges of kept samples with no gap over ``max_gap`` seconds."""
    out: list[tuple[int, int]] = []
    start = None
    for i in range(t.size):
        if keep[i] and start is not None and t[i] - t[i - 1] > max_gap:
            out.append((start, i))
            start = i
        elif keep[i] and start is None:
            start = i
        elif not keep[i] and start is not None:
            out.append((start, i))
            start = None
    if start is not None:
        out.append((start, t.size))
    return out


def _windows(t: np.ndarray, setpoint: np.ndarray, measured: np.ndarray, rate: float,
             n_win: int, shift: int) -> tuple[np.ndarray, np.ndarray]:
    """The setpoint and measured windows of one gap-free segment, on an even time grid
    (PID-Analyzer's ``equalize_data`` and ``winstacker``)."""
    grid = np.arange(t[0], t[-1], 1.0 / rate)
    if grid.size < n_win:
        return np.empty((0, n_win)), np.empty((0, n_win))
    u = np.interp(grid, t, setpoint)
    y = np.interp(grid, t, measured)
    starts = np.arange(0, grid.size - n_win + 1, shift)
    index = starts[:, None] + np.arange(n_win)[None, :]
    return u[index], y[index]


def wiener_step_responses(u: np.ndarray, y: np.ndarray, rate: float, n_resp: int,
                          config: StepConfig) -> np.ndarray:
    """Each window's step response (rows): the Wiener deconvolution of the windowed rate
    ``y`` by the windowed setpoint ``u`` (module doc, step 3), summed."""
    n = u.shape[1]
    size = n + (1024 - n % 1024)  # as PID-Analyzer pads: to the next multiple of 1024
    spectrum_u = np.fft.fft(u, size, axis=-1)
    spectrum_y = np.fft.fft(y, size, axis=-1)
    freq = np.abs(np.fft.fftfreq(size, 1.0 / rate))
    from scipy.ndimage import gaussian_filter1d

    above = (freq >= config.cutoff_hz).astype(np.float64)  # 0 below the cutoff, 1 above
    below_bins = float(np.sum(1.0 - above))
    edge = gaussian_filter1d(above, max(below_bins / 6.0, 1e-9))
    edge = (edge - edge.min()) / max(float(edge.max() - edge.min()), 1e-12)
    snr = config.snr * (1.0 - edge + 1e-9)
    impulse = np.real(np.fft.ifft(spectrum_y * np.conj(spectrum_u)
                                  / (np.abs(spectrum_u) ** 2 + 1.0 / snr), axis=-1))
    return np.cumsum(impulse[:, :n_resp], axis=1)


def most_common_response(steps: np.ndarray, t_resp: np.ndarray, config: StepConfig
                         ) -> np.ndarray:
    """The mean response weighted by the squared, smoothed histogram of the windows'
    responses (module doc, step 5; PID-Analyzer's ``weighted_mode_avr``)."""
    from scipy.ndimage import gaussian_filter1d

    lo, hi = RESPONSE_RANGE
    levels = np.linspace(lo, hi, config.bins)
    n_resp = t_resp.size
    hist, _, _ = np.histogram2d(np.tile(t_resp, steps.shape[0]), steps.ravel(),
                                bins=[n_resp, config.bins],
                                range=[[t_resp[0], t_resp[-1]], [lo, hi]])
    hist = hist.T  # response levels down, time across
    if not hist.sum():
        return np.zeros(n_resp)
    smooth = gaussian_filter1d(hist, config.smoothing_bins, axis=0, mode="constant")
    peak = smooth.max(axis=0)
    smooth = smooth / np.where(peak > 0, peak, 1.0)
    weights = smooth * smooth
    total = weights.sum(axis=0)
    return np.where(total > 0, (levels[:, None] * weights).sum(axis=0)
                    / np.where(total > 0, total, 1.0), 0.0)


def step_response(axis: str, t: np.ndarray, setpoint: np.ndarray, measured: np.ndarray,
                  keep: np.ndarray | None = None, config: StepConfig | None = None
                  ) -> StepResponse:
    """The step response of one rate loop from its setpoint and measured rate (rad/s, both at
    the times ``t``, the setpoint already held onto them); ``keep``: the samples to use
    (in flight). Module doc."""
    config = config or StepConfig()
    t = np.asarray(t, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(setpoint) & np.isfinite(measured)
    if keep is not None:
        ok &= keep
    dt = np.diff(t[ok])
    dt = dt[dt > 0]
    rate = 1.0 / float(np.median(dt)) if dt.size else math.nan
    sp_deg = np.degrees(np.asarray(setpoint, dtype=np.float64))
    y_deg = np.degrees(np.asarray(measured, dtype=np.float64))
    max_sp = float(np.nanmax(np.abs(sp_deg[ok]))) if ok.any() else math.nan

    def none(note: str, windows: int = 0) -> StepResponse:
        return StepResponse(axis, None, None, windows, rate, max_sp, note)

    if not rate >= config.min_rate_hz:
        return none(f"the rates are logged at {rate:.1f} Hz: too slow for a step response "
                    f"(at least {config.min_rate_hz:g} Hz)" if math.isfinite(rate)
                    else "no rate samples while armed")
    n_win = int(config.window_s * rate)
    n_resp = int(config.response_s * rate)
    shift = max(1, n_win // config.superposition)
    parts_u, parts_y = [], []
    for a, b in _segments(t, ok, config.max_gap_factor / rate):
        u, y = _windows(t[a:b], sp_deg[a:b], y_deg[a:b], rate, n_win, shift)
        parts_u.append(u)
        parts_y.append(y)
    if not parts_u or sum(p.shape[0] for p in parts_u) == 0:
        return none(f"no stretch of {config.window_s:g} s in flight with both the setpoint "
                    "and the rate")
    hann = np.hanning(n_win)
    u = np.concatenate(parts_u) * hann
    y = np.concatenate(parts_y) * hann
    top = np.max(np.abs(u), axis=1)
    use = (top > config.min_input_deg_s) & (top <= config.high_input_deg_s)
    if not use.any():
        return none(f"the setpoint never goes beyond {config.min_input_deg_s:g} deg/s in a "
                    f"{config.window_s:g} s window (no stick or manoeuvre on this axis): "
                    "nothing to estimate from")
    steps = wiener_step_responses(u[use], y[use], rate, n_resp, config)
    t_resp = np.arange(n_resp) / rate
    response = most_common_response(steps, t_resp, config)
    windows = int(use.sum())
    return StepResponse(axis, t_resp, response, windows, rate, max_sp,
                        _caution(response, t_resp, windows * shift / rate, rate, config))


def _caution(response: np.ndarray, t_resp: np.ndarray, excited_s: float, rate: float,
             config: StepConfig) -> str | None:
    """What makes an estimate rough: little excitation, a slow log, no settled response."""
    notes = []
    if excited_s < config.min_excited_s:
        notes.append(f"only about {excited_s:.1f} s of the flight moves the setpoint beyond "
                     f"{config.min_input_deg_s:g} deg/s on this axis: a rough estimate")
    if rate < config.coarse_rate_hz:
        notes.append(f"the rates are logged at {rate:.0f} Hz: the times are good to a sample "
                     f"({1e3 / rate:.0f} ms)")
    final = float(np.mean(response[t_resp >= 0.6 * t_resp[-1]]))
    if not final > 0.1:
        notes.append(f"the response settles at {final:.2f} of the step: no loop response "
                     "could be told from the data")
    elif final < 0.5:  # a loop that holds its setpoint settles near 1
        notes.append(f"the response settles at {final:.2f} of the step: the rate follows "
                     "little of the setpoint in these windows, so its times mean little")
    return "; ".join(notes) or None
