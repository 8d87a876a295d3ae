"""The estimator rerun (``aliv estimate``) as a section of the flight report: what
``aliv estimate --report`` showed as static pictures, on the report's shared time axis.

Its table: the rerun's figures against the reference (truth, else the vehicle's own
estimate): RMSE, maximum and mean error per angle, altitude, lag, NIS inside its 95 %
bounds, per group; its notes. Its plots: the estimated angles against the reference, their
errors (yaw wrapped), each innovation group's innovations with their +-2 sigma band (the
square root of the diagonal of S) and NIS against its 95 % chi-square bounds, and the
altitude (the altitude KF, the barometer, the reference). The rerun's times (seconds from the
first IMU sample, on the vehicle's clock) are put back on the log's
(:meth:`analysis.estimators.inputs.SensorInputs.log_time`).
"""

from __future__ import annotations

import html
import math

import numpy as np

from flightdata.flight import JsonValue
from replay.consistency import chi2_bounds
from replay.estimate import Estimate
from replay.flight_report.plots import (
    COLORS3,
    GRAY,
    Context,
    Section,
    add_line,
    finish,
    thin,
    time_figure,
)
from replay.metrics import ANGLES, reference_on

SUMMARY_KEYS = ("estimator", "samples", "reference", "attitude_rmse_deg", "attitude_max_deg",
                "attitude_mean_deg", "altitude_rmse_m", "altitude_max_m", "lag_ms",
                "nis_inside_95", "inputs_used", "elapsed_s")


def _fmt(v: JsonValue) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else "-"
    if isinstance(v, dict):
        return ", ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list | tuple):
        return ", ".join(_fmt(x) for x in v)
    return str(v)


def tables(summary: dict) -> str:
    """The rerun's figures and its NIS per group as HTML tables, its notes as a list."""
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(_fmt(summary.get(k)))}</td>"
                   "</tr>" for k in SUMMARY_KEYS)
    nis = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in (
            name, s.get("dof"), s.get("samples"), s.get("mean_nis"), s.get("bounds_95"),
            s.get("inside_95"), s.get("above"), s.get("below"))) + "</tr>"
        for name, s in (summary.get("nis") or {}).items())
    head = "".join(f"<th>{h}</th>" for h in ("group", "dof", "samples", "mean NIS",
                                             "95 % bounds", "inside", "above", "below"))
    return (f"<table class=\"data\">{rows}</table><h3>Innovation consistency (NIS)</h3>"
            f"<table class=\"data\"><tr>{head}</tr>{nis}</table>")


def _attitude(ctx: Context, est: Estimate, t: np.ndarray, sec: Section) -> None:
    res, ref = est.rerun, est.reference
    angles = np.degrees(res.angles)
    angles[:, 2] = (angles[:, 2] + 180.0) % 360.0 - 180.0
    ref_on = np.degrees(reference_on(res.t, ref)) if ref is not None else None
    for i, name in enumerate(ANGLES):
        p = time_figure(ctx, f"Rerun: {name}", "[deg]")
        add_line(p, t, angles[:, i], f"{res.estimator} EKF", COLORS3[2])
        if ref_on is not None:
            add_line(p, t, ref_on[:, i], ref.kind, COLORS3[0], dash="dashed")
        sec.plots.append(finish(p))
    if ref_on is not None and np.isfinite(ref_on).any():
        err = angles - ref_on
        err[:, 2] = (err[:, 2] + 180.0) % 360.0 - 180.0
        p = time_figure(ctx, "Rerun: error (estimate - reference, yaw wrapped)", "[deg]")
        for i, name in enumerate(ANGLES):
            add_line(p, t, err[:, i], name, COLORS3[i], width=1.0)
        sec.plots.append(finish(p))


def _innovations(ctx: Context, est: Estimate, sec: Section) -> None:
    from bokeh.models import Span

    for name, g in est.rerun.groups.items():
        if g.t.size == 0:
            continue
        t = est.inputs.log_time(g.t) - ctx.origin
        p = time_figure(ctx, f"Rerun innovations: {name} (+-2 sigma)", "innovation")
        for i in range(g.nu.shape[1]):
            sd = 2.0 * np.sqrt(g.s_diag[:, i])
            ts, hi = thin(t, sd, 2000)
            p.varea(ts, -hi, hi, fill_color=COLORS3[i % 3], fill_alpha=0.12)
            add_line(p, t, g.nu[:, i], g.labels[i], COLORS3[i % 3], width=1.0)
        sec.plots.append(finish(p))
        q = time_figure(ctx, f"Rerun NIS: {name} (95 % chi-square bounds)", "NIS",
                        y_axis_type="log")
        xs, ys = thin(t, np.maximum(g.nis, 1e-6))
        q.scatter(xs, ys, size=2, color=COLORS3[1])
        lo, hi = chi2_bounds(float(np.median(g.dof)) if g.dof.size else 1.0)
        for bound in (lo, hi):
            q.add_layout(Span(location=bound, dimension="width", line_color="black",
                              line_dash="dashed"))
        sec.plots.append(q)


def _altitude(ctx: Context, est: Estimate, sec: Section) -> None:
    res, ref = est.rerun, est.reference
    if res.z is None:
        return
    offset = est.summary.get("altitude_offset_m") or 0.0
    p = time_figure(ctx, "Rerun: altitude", "altitude [m]")
    add_line(p, est.inputs.log_time(res.z_t) - ctx.origin, -res.z, "altitude KF (-z)",
             COLORS3[2])
    if ref is not None and ref.z is not None:
        add_line(p, est.inputs.log_time(ref.z_t) - ctx.origin, -(ref.z + offset),
                 f"{ref.kind} (-z, shifted {offset:+.2f} m)", GRAY, dash="dashed")
    sec.plots.append(finish(p))


def rerun_section(ctx: Context, est: Estimate | None, why_not: str | None = None) -> Section:
    """The section of one rerun (module doc); ``why_not`` when it could not be done."""
    sec = Section("estimator_rerun", "Estimator rerun (aliv estimate)",
                  "aliv's attitude EKF and altitude KF rerun over the log's sensors, against "
                  "the truth (SITL) or the vehicle's own estimate.")
    if est is None:
        sec.notes.append(why_not or "no rerun")
        return sec
    summary = est.summary
    sec.title = f"Estimator rerun (aliv estimate, {summary['estimator']} EKF)"
    sec.html = tables(summary)
    sec.notes += [str(w) for w in summary.get("warnings", []) if w not in ctx.flight.warnings]
    t = est.inputs.log_time(est.rerun.t) - ctx.origin
    _attitude(ctx, est, t, sec)
    _innovations(ctx, est, sec)
    _altitude(ctx, est, sec)
    sec.facts = {k: summary.get(k) for k in SUMMARY_KEYS}
    return sec
