"""One self-contained HTML report of a rerun (``aliv estimate --report``).

Plots are matplotlib figures embedded as base64 PNG (``data:`` URIs); no scripts, styles or
images are fetched, so the file opens offline. Long flights are thinned for plotting only
(at most ``MAX_POINTS`` points a line, evenly spaced). Contents: the summary table, the
estimated angles against the reference, their errors, the innovations of each group with
their +-2 sigma bands (sqrt of the diagonal of S) and NIS against its 95 % chi-square bounds,
and the altitude (estimate, barometer, reference) with its innovation.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from analysis.estimators.results import Rerun
from replay.consistency import chi2_bounds
from replay.metrics import ANGLES, reference_on
from replay.references import Reference

MAX_POINTS = 4000


def _thin(n: int) -> np.ndarray:
    return np.linspace(0, n - 1, min(n, MAX_POINTS)).astype(np.int64) if n else np.zeros(0, int)


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _figures(res: Rerun, ref: Reference | None, z_offset: float) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out: list[tuple[str, str]] = []
    k = _thin(res.t.size)
    t = res.t[k]
    est = np.degrees(res.angles[k])
    est[:, 2] = (est[:, 2] + 180.0) % 360.0 - 180.0
    ref_on = np.degrees(reference_on(t, ref)) if ref is not None else None
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t, est[:, i], lw=0.8, label=f"{res.estimator} EKF")
        if ref_on is not None:
            ax.plot(t, ref_on[:, i], lw=0.8, ls="--", label=ref.kind)
        ax.set_ylabel(f"{ANGLES[i]} (deg)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("time (s)")
    out.append(("Attitude against the reference", _png(fig)))
    if ref_on is not None and np.any(np.isfinite(ref_on)):
        err = est - ref_on
        err[:, 2] = (err[:, 2] + 180.0) % 360.0 - 180.0
        fig, axes = plt.subplots(3, 1, figsize=(10, 6), sharex=True)
        for i, ax in enumerate(axes):
            ax.plot(t, err[:, i], lw=0.7, color="C3")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(f"{ANGLES[i]} error (deg)")
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("time (s)")
        out.append(("Attitude error (estimate - reference, yaw wrapped)", _png(fig)))
    for name, g in res.groups.items():
        m = g.nu.shape[1]
        j = _thin(g.t.size)
        fig, axes = plt.subplots(m + 1, 1, figsize=(10, 1.6 * (m + 1) + 1), sharex=True)
        for i in range(m):
            ax = axes[i]
            sd = 2.0 * np.sqrt(g.s_diag[j, i])
            ax.fill_between(g.t[j], -sd, sd, color="C0", alpha=0.2, lw=0, label="+-2 sigma")
            ax.plot(g.t[j], g.nu[j, i], lw=0.6, color="C0")
            ax.set_ylabel(g.labels[i])
            ax.grid(alpha=0.3)
        ax = axes[-1]
        ax.semilogy(g.t[j], np.maximum(g.nis[j], 1e-6), ".", ms=1.5, color="C2")
        lo, hi = chi2_bounds(float(np.median(g.dof)) if g.dof.size else 1.0)
        ax.axhline(lo, color="k", ls="--", lw=0.7)
        ax.axhline(hi, color="k", ls="--", lw=0.7)
        ax.set_ylabel("NIS")
        ax.grid(alpha=0.3)
        axes[-1].set_xlabel("time (s)")
        out.append((f"Innovations: {name} (with the 95 % chi-square bounds of NIS)",
                    _png(fig)))
    if res.z is not None:
        fig, ax = plt.subplots(1, 1, figsize=(10, 3.5))
        j = _thin(res.z_t.size)
        ax.plot(res.z_t[j], -res.z[j], lw=0.8, label="altitude KF (-z)")
        if ref is not None and ref.z is not None:
            jj = _thin(ref.z_t.size)
            ax.plot(ref.z_t[jj], -(ref.z[jj] + z_offset), lw=0.8, ls="--",
                    label=f"{ref.kind} (-z, shifted {z_offset:+.2f} m)")
        ax.set_ylabel("altitude (m)")
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right")
        out.append(("Altitude", _png(fig)))
    return out


def _table(rows: list[tuple[str, str]]) -> str:
    body = "".join(f"<tr><th>{html.escape(a)}</th><td>{html.escape(b)}</td></tr>"
                   for a, b in rows)
    return f"<table>{body}</table>"


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else "-"
    if isinstance(v, dict):
        return ", ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list | tuple):
        return ", ".join(_fmt(x) for x in v)
    return str(v)


def render(summary: dict, res: Rerun, ref: Reference | None, title: str,
           vibration: dict | None = None) -> str:
    """The report as HTML text; ``vibration``: a :func:`replay.vibration.vibration_report`
    to add its section."""
    rows = [(k, _fmt(summary.get(k))) for k in (
        "estimator", "samples", "reference", "attitude_rmse_deg", "attitude_max_deg",
        "attitude_mean_deg", "altitude_rmse_m", "altitude_max_m", "lag_ms", "nis_inside_95",
        "inputs_used", "elapsed_s")]
    nis_rows = "".join(
        f"<tr><td>{html.escape(name)}</td><td>{_fmt(s.get('dof'))}</td>"
        f"<td>{_fmt(s.get('samples'))}</td><td>{_fmt(s.get('mean_nis'))}</td>"
        f"<td>{_fmt(s.get('bounds_95'))}</td><td>{_fmt(s.get('inside_95'))}</td>"
        f"<td>{_fmt(s.get('above'))}</td><td>{_fmt(s.get('below'))}</td></tr>"
        for name, s in (summary.get("nis") or {}).items())
    notes = "".join(f"<li>{html.escape(str(w))}</li>" for w in summary.get("warnings", []))
    figs = "".join(f"<h2>{html.escape(cap)}</h2><img alt=\"{html.escape(cap)}\" "
                   f"src=\"data:image/png;base64,{data}\">" for cap, data in _figures(
                       res, ref, summary.get("altitude_offset_m") or 0.0))
    raw = html.escape(json.dumps(summary, indent=1, allow_nan=False))
    style = ("body{font-family:sans-serif;max-width:1100px;margin:1em auto;color:#222}"
             "table{border-collapse:collapse;margin:0.5em 0}th,td{border:1px solid #ccc;"
             "padding:2px 8px;text-align:left;font-size:90%}img{max-width:100%}"
             "pre{background:#f6f6f6;padding:0.5em;font-size:80%;overflow:auto}")
    return (f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{style}</style></head><body>"
            f"<h1>{html.escape(title)}</h1>{_table(rows)}"
            "<h2>Innovation consistency (NIS)</h2><table><tr><th>group</th><th>dof</th>"
            "<th>samples</th><th>mean NIS</th><th>95 % bounds</th><th>inside</th>"
            f"<th>above</th><th>below</th></tr>{nis_rows}</table>"
            + (f"<h2>Notes</h2><ul>{notes}</ul>" if notes else "")
            + f"{figs}{_vibration_section(vibration)}<h2>Figures as JSON</h2><pre>{raw}</pre>"
            "</body></html>")


def _vibration_section(vibration: dict | None) -> str:
    if vibration is None:
        return ""
    from replay.vibration import html_section

    return html_section(vibration)


def write_report(path: str | Path, summary: dict, res: Rerun, ref: Reference | None,
                 title: str, vibration: dict | None = None) -> Path:
    path = Path(path)
    path.write_text(render(summary, res, ref, title, vibration), encoding="utf-8")
    return path
