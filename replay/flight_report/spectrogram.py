"""The IMU's spectrogram with PX4's filter frequencies drawn in (Flight Review's
"Acceleration Power Spectral Density" and "Angular velocity Power Spectral Density" plots:
``plotting.py``, ``DataPlotSpec``; its FFT plots mark ``IMU_GYRO_CUTOFF`` and the notch).

As Flight Review makes it: ``scipy.signal.spectrogram`` of each axis (Hann windows of 256
samples, half overlapping, density scaling), the three axes' densities summed and shown in
decibels against time (on the report's shared time axis) and frequency. The raw IMU
(``imu``: PX4's sensor_combined) is what the filters are fed: the lines are where they cut,
the gyro's low-pass ``IMU_GYRO_CUTOFF``, its notch filters (``IMU_GYRO_NF0_FRQ`` and
``IMU_GYRO_NF1_FRQ``, or ``IMU_GYRO_NF_FREQ`` before PX4 1.13; with their bandwidths), the
D-term's ``IMU_DGYRO_CUTOFF`` and the accelerometer's ``IMU_ACCEL_CUTOFF``. A filter set above
the log's Nyquist frequency (the IMU is logged slower than it is sampled) cannot be drawn,
and the notes say so. PX4's dynamic notches (``IMU_GYRO_DNF_EN``) follow the rotors and have
no fixed line.
"""

from __future__ import annotations

import math

import numpy as np

from flightdata.flight import JsonValue
from replay.flight_report.plots import Context, Section, round_or_none, time_figure

WINDOW = 256  # samples: Flight Review's DataPlotSpec window_length
OVERLAP = 128
#: what each sensor's lines are: (parameter, label)
FILTERS = {
    "gyro": (("IMU_GYRO_CUTOFF", "gyro low-pass"), ("IMU_GYRO_NF0_FRQ", "notch 0"),
             ("IMU_GYRO_NF1_FRQ", "notch 1"), ("IMU_GYRO_NF_FREQ", "notch"),
             ("IMU_DGYRO_CUTOFF", "D-term low-pass")),
    "accel": (("IMU_ACCEL_CUTOFF", "accel low-pass"),),
}
BANDWIDTHS = {"IMU_GYRO_NF0_FRQ": "IMU_GYRO_NF0_BW", "IMU_GYRO_NF1_FRQ": "IMU_GYRO_NF1_BW",
              "IMU_GYRO_NF_FREQ": "IMU_GYRO_NF_BW"}
SENSORS = {"gyro": ("gyro_x", "gyro_y", "gyro_z", "(rad/s)^2/Hz"),
           "accel": ("accel_x", "accel_y", "accel_z", "(m/s^2)^2/Hz")}


def filter_lines(parameters: dict[str, float], sensor: str) -> list[tuple[str, str, float,
                                                                           float | None]]:
    """(parameter, label, frequency Hz, bandwidth Hz or None) of each filter set (> 0)."""
    out = []
    for name, label in FILTERS[sensor]:
        value = parameters.get(name)
        if value is not None and value > 0:
            bw = parameters.get(BANDWIDTHS.get(name, ""))
            out.append((name, label, float(value), float(bw) if bw else None))
    return out


def _figure(ctx: Context, sensor: str, t: np.ndarray, rows: np.ndarray, rate: float,
            sec: Section) -> None:
    from bokeh.models import ColorBar, Label, LinearColorMapper, Range1d, Span
    from bokeh.palettes import Viridis256
    from scipy.signal import spectrogram

    total = None
    for axis in range(3):
        freq, seg_t, psd = spectrogram(rows[:, axis], fs=rate, window="hann", nperseg=WINDOW,
                                       noverlap=OVERLAP, scaling="density")
        total = psd if total is None else total + psd
    db = 10.0 * np.log10(np.maximum(total, 1e-20))
    lo, hi = (float(v) for v in np.percentile(db, [5, 99.5]))
    mapper = LinearColorMapper(palette=Viridis256, low=lo, high=hi)
    nyquist = rate / 2.0
    p = time_figure(ctx, f"{'Gyro' if sensor == 'gyro' else 'Accelerometer'} power spectral "
                    f"density (raw IMU, x + y + z)", "frequency [Hz]", height=280)
    p.y_range = Range1d(0, nyquist, bounds=(0, nyquist))
    x0 = float(t[0] + seg_t[0])
    p.image(image=[db.astype(np.float32)], x=x0, y=float(freq[0]),
            dw=float(seg_t[-1] - seg_t[0]) or 1.0, dh=float(freq[-1] - freq[0]),
            color_mapper=mapper, level="image")
    p.add_layout(ColorBar(color_mapper=mapper, title=f"dB {SENSORS[sensor][3]}"), "right")
    drawn: dict[str, JsonValue] = {}
    for name, label, f_hz, bw in filter_lines(ctx.flight.parameters, sensor):
        if f_hz >= nyquist:
            sec.notes.append(f"{name} = {f_hz:g} Hz is above the log's Nyquist frequency "
                             f"({nyquist:.0f} Hz, the IMU logged at {rate:.0f} Hz): not drawn")
            drawn[name] = {"hz": round_or_none(f_hz), "drawn": False}
            continue
        p.add_layout(Span(location=f_hz, dimension="width", line_color="white",
                          line_dash="dashed", line_width=2))
        p.add_layout(Label(x=x0, y=f_hz, text=f"{name} {f_hz:g} Hz"
                           + (f" (bw {bw:g})" if bw else ""), text_color="white",
                           text_font_size="8pt", y_offset=2))
        drawn[name] = {"hz": round_or_none(f_hz), "bandwidth_hz": round_or_none(bw),
                       "drawn": True, "what": label}
    sec.plots.append(p)
    sec.facts[f"{sensor}_filters"] = drawn


def spectrogram_section(ctx: Context) -> Section:
    sec = Section("spectrogram", "IMU spectrogram and filter frequencies",
                  "The raw gyro's and accelerometer's power spectral density over the flight "
                  "(x, y and z summed, in dB), with PX4's filter frequencies drawn in: the "
                  "low-pass cutoffs and the notches that the rate controller's gyro goes "
                  "through.")
    if not ctx.has("imu", "gyro_x"):
        sec.notes.append("the log has no IMU")
        return sec
    t = ctx.times("imu")
    dt = np.diff(t)
    dt = dt[dt > 0]
    rate = 1.0 / float(np.median(dt)) if dt.size else math.nan
    sec.facts["imu_rate_hz"] = round_or_none(rate)
    if not (rate >= 20.0 and t.size >= 2 * WINDOW):
        sec.notes.append(f"the IMU is logged at {rate:.1f} Hz over {t.size} samples: too "
                         "little for a spectrogram")
        return sec
    for sensor, (x, y, z, _unit) in SENSORS.items():
        rows = np.column_stack([ctx.column("imu", c) for c in (x, y, z)])
        ok = np.isfinite(rows).all(axis=1)
        if ok.sum() < 2 * WINDOW:
            sec.notes.append(f"too few {sensor} samples for a spectrogram")
            continue
        # the samples as if evenly spaced, as Flight Review takes them (gaps are short)
        _figure(ctx, sensor, t[ok], rows[ok], rate, sec)
    if ctx.flight.parameters.get("IMU_GYRO_DNF_EN"):
        sec.notes.append("PX4's dynamic notch filters are on (IMU_GYRO_DNF_EN): they follow "
                         "the rotors and have no fixed line")
    if "IMU_GYRO_CUTOFF" not in ctx.flight.parameters:
        sec.notes.append("the log has no IMU_GYRO_CUTOFF (an older PX4, or not a PX4 log): "
                         "no filter lines")
    return sec
