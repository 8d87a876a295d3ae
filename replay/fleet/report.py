"""The fleet's self-contained HTML page (``aliv batch --report fleet.html``).

From the catalogue alone (no log is read again): the flights on a time line (UTC where the log
has wall-clock time, else by duration on a separate panel), the estimator figures across
flights (attitude RMSE per angle, NIS inside its 95 % bounds), the tuned values across flights
with whether each did better on its held-back part, and, when ``aliv tune --across`` wrote
one, the carry-over table (one flight's tuned Q/R judged on the others), the identified servo
trims over time with their 95 % intervals, and a table of every log and task with its errors.
Figures are matplotlib PNGs inlined as base64 ``data:`` URIs: the file opens offline.
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from replay.fleet.catalogue import read_rows
from replay.fleet.tasks import ANGLES, SERVOS, TUNE_KNOBS

STYLE = ("body{font-family:sans-serif;margin:2em;max-width:1100px}table{border-collapse:"
         "collapse;font-size:13px}td,th{border:1px solid #ccc;padding:2px 6px;text-align:left}"
         ".error{color:#a00}img{max-width:100%}")


def _png(fig: Any) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _order_key(row: dict[str, Any]) -> tuple:
    start = row.get("start_time")
    return (start is None, start.timestamp() if start is not None else 0.0, row["name"])


def _timeline(plt: Any, logs: list[dict[str, Any]]) -> Any | None:
    dated = [r for r in logs if r.get("start_time") is not None and _finite(r.get("duration_s"))]
    undated = [r for r in logs if r.get("start_time") is None and _finite(r.get("duration_s"))]
    if not dated and not undated:
        return None
    panels = [p for p in (dated, undated) if p]
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 0.3 * len(logs) + 1.8),
                             squeeze=False)
    for ax, group in zip(axes[:, 0], panels, strict=True):
        names = [r["name"] for r in group]
        if group is dated:
            import matplotlib.dates as mdates

            starts = [mdates.date2num(r["start_time"]) for r in group]
            widths = [r["duration_s"] / 86400.0 for r in group]
            ax.barh(names, widths, left=starts, height=0.6, color="tab:blue")
            ax.xaxis_date()
            ax.set_title("flights with a wall-clock start (UTC)")
        else:
            ax.barh(names, [r["duration_s"] for r in group], height=0.6, color="tab:gray")
            ax.set_xlabel("duration (s)")
            ax.set_title("flights with boot time only (no wall-clock start): duration")
        ax.invert_yaxis()
    fig.tight_layout()
    return fig


def _bars(plt: Any, rows: list[dict[str, Any]], series: list[tuple[str, str]], ylabel: str,
          title: str, log: bool = False) -> Any | None:
    rows = [r for r in rows if any(_finite(r.get(c)) for c, _ in series)]
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(10, 3.6))
    width = 0.8 / len(series)
    for i, (column, label) in enumerate(series):
        xs = [k + (i - (len(series) - 1) / 2) * width for k in range(len(rows))]
        ys = [r.get(column) if _finite(r.get(column)) else math.nan for r in rows]
        ax.bar(xs, ys, width=width, label=label)
    ax.set_xticks(range(len(rows)), [r["name"] for r in rows], rotation=30, ha="right",
                  fontsize=8)
    if log:
        ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _trims(plt: Any, rows: list[dict[str, Any]]) -> Any | None:
    rows = [r for r in rows if any(_finite(r.get(f"trim_{s}_us")) for s in SERVOS)]
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(10, 3.6))
    for i, servo in enumerate(SERVOS):
        xs, ys, lo, hi = [], [], [], []
        for k, r in enumerate(rows):
            v = r.get(f"trim_{servo}_us")
            if _finite(v):
                xs.append(k + (i - 1.5) * 0.15)
                ys.append(v)
                lo.append(v - r[f"trim_{servo}_us_lo"] if _finite(r.get(f"trim_{servo}_us_lo"))
                          else 0.0)
                hi.append(r[f"trim_{servo}_us_hi"] - v if _finite(r.get(f"trim_{servo}_us_hi"))
                          else 0.0)
        ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", capsize=3, label=servo)
    ax.set_xticks(range(len(rows)), [r["name"] for r in rows], rotation=30, ha="right",
                  fontsize=8)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel("trim (us from the model's centre)")
    ax.set_title("identified servo trims over time (95 % intervals), flights in time order")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _table(rows: list[dict[str, Any]], columns: list[str]) -> str:
    def cell(v: object) -> str:
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.4g}" if math.isfinite(v) else "-"
        return html.escape(str(v))

    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join(
        "<tr" + (' class="error"' if r.get("status") == "error" else "") + ">"
        + "".join(f"<td>{cell(r.get(c))}</td>" for c in columns) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def report_html(rows: list[dict[str, Any]], title: str = "aliv fleet",
                carry_over: dict[str, Any] | None = None) -> str:
    """The page (module doc) for the catalogue's rows; ``carry_over`` is the JSON of
    :func:`replay.fleet.across.carry_over` when there is one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(rows, key=_order_key)
    by_task: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_task.setdefault(r["task"], []).append(r)
    logs = list({r["path"]: r for r in rows if r.get("status") == "ok"}.values())
    logs.sort(key=_order_key)
    estimate = [r for r in by_task.get("estimate", []) if r["status"] == "ok"]
    tune = [r for r in by_task.get("tune", []) if r["status"] == "ok"]
    identify = [r for r in by_task.get("identify", []) if r["status"] == "ok"]
    knobs = [k for k in TUNE_KNOBS if any(_finite(r.get(f"tuned_{k}")) for r in tune)]
    figures: list[tuple[str, Callable[[], Any | None]]] = [
        ("The flights on a time line", lambda: _timeline(plt, logs)),
        ("Estimator: attitude RMSE across flights", lambda: _bars(
            plt, estimate, [(f"attitude_rmse_{a}", a) for a in ANGLES], "RMSE (deg)",
            "attitude RMSE against the log's reference, per flight")),
        ("Estimator: NIS inside the 95 % bounds", lambda: _bars(
            plt, estimate, [("nis_inside_95", "pooled")], "fraction inside",
            "NIS inside its 95 % chi-square bounds (0.95 for a consistent filter)")),
        ("Tuned values across flights", lambda: _bars(
            plt, tune, [(f"tuned_{k}", k) for k in knobs], "tuned value (log scale)",
            "tuned Q and R per flight (each tuned on its own first part)", log=True)),
        ("Identified servo trims over time", lambda: _trims(plt, identify)),
    ]
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
             f"</title><style>{STYLE}</style></head><body><h1>{html.escape(title)}</h1>",
             f"<p>{len({r['path'] for r in rows})} logs, {len(rows)} rows; "
             f"{sum(r['status'] == 'error' for r in rows)} rows in error.</p>"]
    for caption, make in figures:
        fig = make()
        if fig is not None:
            parts.append(f"<h2>{html.escape(caption)}</h2><img alt='{html.escape(caption)}' "
                         f"src=\"data:image/png;base64,{_png(fig)}\">")
    if tune:
        parts.append("<h2>Does each flight's tuning do better where it was not tuned?</h2>")
        parts.append(_table(tune, ["name", "estimator", "tune_objective",
                                   "tune_held_back_before", "tune_held_back_after",
                                   "improved"]))
    if carry_over:
        parts.append("<h2>Carry-over: Q/R tuned on one flight, judged on the others</h2>")
        parts.append(carry_over_table(carry_over))
    parts.append("<h2>Every log and task</h2>")
    parts.append(_table(rows, ["name", "task", "status", "format", "vehicle", "firmware",
                               "duration_s", "error"]))
    parts.append("</body></html>")
    return "\n".join(parts)


def carry_over_table(data: dict[str, Any]) -> str:
    """The carry-over matrix as an HTML table: rows tuned on, columns judged on."""
    names = data["flights"]
    head = "<tr><th>tuned on \\ judged on</th>" + "".join(
        f"<th>{html.escape(n)}</th>" for n in names) + "</tr>"
    body = []
    for i, name in enumerate(names):
        cells = []
        for j in range(len(names)):
            v = data["matrix"][i][j]
            base = data["default"][j]
            better = _finite(v) and _finite(base) and v < base
            text = "-" if not _finite(v) else f"{v:.3g}"
            cells.append(f"<td style='background:{'#dfd' if better else '#fdd'}'>{text}</td>")
        body.append(f"<tr><th>{html.escape(name)}</th>{''.join(cells)}</tr>")
    default = "<tr><th>default</th>" + "".join(
        f"<td>{'-' if not _finite(v) else f'{v:.3g}'}</td>" for v in data["default"]) + "</tr>"
    return f"<table>{head}{''.join(body)}{default}</table>"


def write_report(path: str | Path, catalogue_path: str | Path,
                 carry_over: dict[str, Any] | None = None) -> None:
    """Write the page for the catalogue in ``catalogue_path``."""
    text = report_html(read_rows(catalogue_path), f"aliv fleet: {Path(catalogue_path).name}",
                       carry_over)
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"--report {path}: cannot write ({exc.strerror or exc})") from None
