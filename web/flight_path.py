"""The flight path seen from above: north up, east right, metres, with home and the vehicle
at the cursor (live: now).

Where the path comes from, the first that has it: ``local_position`` x and y (the vehicle's
own NED estimate), else the simulator's ``truth`` latitude and longitude, else the GNSS
receiver's (``gps``, rows with a 2D fix or better: a receiver without one reports 0, 0),
the two latter turned into metres north and east of the first fix (a flat earth there: a
local tangent plane, as PX4's map projection is; a few kilometres of flight are off by far
less than a GNSS fix's own error).

Home is the path's first point: the flight schema has no home position (PX4's HOME_POSITION
is not decoded) and no mission topic, so mission items are not drawn.

It is drawn as SVG in a viser HTML element, not a uPlot chart: uPlot's aligned mode needs its
x values in order, which a path's east coordinate is not, and viser 1.1.1 cannot send the
data of uPlot's scatter mode. The path (thinned to ``max_points``) is drawn once per path;
the element is sent again only when the cursor's point has moved (by 0.1 m: its stamp), at
the rate the view moves the plots' cursor.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import viser

from web.plots import nice_step

PATH_ELEMENT_ID = "aliv-path"
CURSOR_ELEMENT_ID = "aliv-path-cursor"
HOME_ELEMENT_ID = "aliv-path-home"
EARTH_RADIUS_M = 6_371_000.0
PATH_COLOR = "#823cc8"  # the 3D trail's
HOME_COLOR = "#2f9e44"
CURSOR_COLOR = "#e03131"


@dataclass(frozen=True)
class FlightPath:
    t: np.ndarray
    """Ground time of each point, s."""
    north: np.ndarray
    east: np.ndarray
    source: str
    """Where the points come from ("local_position", "gps (from latitude and longitude)")."""
    home: tuple[float, float]
    """(north, east) of home, m."""
    origin: tuple[float, float] | None = None
    """(latitude, longitude) that the metres are about (GNSS sources), degrees."""

    def at(self, t: float) -> tuple[float, float] | None:
        """(north, east) at time ``t``: the point at or before it (None before the first)."""
        i = int(np.searchsorted(self.t, t, "right")) - 1
        return None if i < 0 else (float(self.north[i]), float(self.east[i]))


def to_metres(lat_deg: np.ndarray, lon_deg: np.ndarray,
              origin: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """North and east of ``origin`` (lat, lon in degrees), m, on the tangent plane there."""
    lat0, lon0 = origin
    north = np.radians(np.asarray(lat_deg, dtype=float) - lat0) * EARTH_RADIUS_M
    east = (np.radians(np.asarray(lon_deg, dtype=float) - lon0) * EARTH_RADIUS_M
            * math.cos(math.radians(lat0)))
    return north, east


def flight_path(topics: Mapping[str, Mapping[str, np.ndarray]],
                origin: tuple[float, float] | None = None) -> FlightPath | None:
    """The path from the first source that has one (module doc); None when none has.
    ``origin``: the latitude and longitude to measure GNSS metres about (live: the first fix
    the view saw, so that the path does not shift as the window moves); by default the
    first fix."""
    local = topics.get("local_position")
    if local is not None and {"x", "y"} <= set(local):
        t, x, y = (np.asarray(local[c], dtype=float) for c in ("t", "x", "y"))
        ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(y)
        if ok.any():
            return FlightPath(t[ok], x[ok], y[ok], "local_position",
                              (float(x[ok][0]), float(y[ok][0])))
    for name in ("truth", "gps"):
        cols = topics.get(name)
        if cols is None or not {"lat_deg", "lon_deg"} <= set(cols):
            continue
        t, lat, lon = (np.asarray(cols[c], dtype=float) for c in ("t", "lat_deg", "lon_deg"))
        ok = np.isfinite(t) & np.isfinite(lat) & np.isfinite(lon) & ((lat != 0) | (lon != 0))
        if "fix_type" in cols:
            ok &= np.asarray(cols["fix_type"], dtype=float) >= 2
        if not ok.any():
            continue
        at = origin or (float(lat[ok][0]), float(lon[ok][0]))
        north, east = to_metres(lat[ok], lon[ok], at)
        home = to_metres(np.array([lat[ok][0]]), np.array([lon[ok][0]]), at)
        return FlightPath(t[ok], north, east, f"{name} (from latitude and longitude)",
                          (float(home[0][0]), float(home[1][0])), at)
    return None


@dataclass(frozen=True)
class PathFrame:
    """North/east metres to SVG pixels: north up, one scale for both (a circle stays one)."""

    north_c: float
    east_c: float
    px_per_m: float
    size: int

    def xy(self, north: float, east: float) -> tuple[float, float]:
        half = self.size / 2
        return (half + (east - self.east_c) * self.px_per_m,
                half - (north - self.north_c) * self.px_per_m)


def _frame(path: FlightPath, size: int, pad: int) -> tuple[PathFrame, float]:
    n = np.r_[path.north, path.home[0]]
    e = np.r_[path.east, path.home[1]]
    span = max(float(n.max() - n.min()), float(e.max() - e.min()), 2.0) * 1.1
    frame = PathFrame(float(n.max() + n.min()) / 2, float(e.max() + e.min()) / 2,
                   (size - 2 * pad) / span, size)
    return frame, span


def render_static(path: FlightPath, size: int = 270,
                  max_points: int = 500) -> tuple[str, PathFrame]:
    """The grid, the path and home, as SVG elements; and the frame that placed them."""
    frame, span = _frame(path, size, pad=14)
    step = nice_step(span)
    parts = []
    half_m = size / 2 / frame.px_per_m
    for k in range(-int(half_m / step) - 1, int(half_m / step) + 2):
        x, _ = frame.xy(0.0, math.floor(frame.east_c / step) * step + k * step)
        _, y = frame.xy(math.floor(frame.north_c / step) * step + k * step, 0.0)
        parts.append(f'<line x1="{x:.1f}" y1="0" x2="{x:.1f}" y2="{size}" stroke="#e9ecef"/>'
                     f'<line x1="0" y1="{y:.1f}" x2="{size}" y2="{y:.1f}" stroke="#e9ecef"/>')
    keep = np.arange(len(path.t))
    if len(keep) > max_points:  # evenly thinned, the last point kept
        keep = np.linspace(0, len(keep) - 1, max_points).round().astype(int)
    points = " ".join("{:.1f},{:.1f}".format(*frame.xy(path.north[i], path.east[i]))
                      for i in keep)
    parts.append(f'<polyline points="{points}" fill="none" stroke="{PATH_COLOR}" '
                 'stroke-width="1.5"/>')
    hx, hy = frame.xy(*path.home)
    parts.append(f'<g id="{HOME_ELEMENT_ID}"><rect x="{hx - 5:.1f}" y="{hy - 5:.1f}" '
                 f'width="10" height="10" fill="{HOME_COLOR}"/><text x="{hx + 7:.1f}" '
                 f'y="{hy + 4:.1f}" font-size="11" fill="{HOME_COLOR}">home</text></g>')
    parts.append(f'<text x="4" y="12" font-size="11" fill="#495057">N &#8593;  E &#8594;  '
                 f'grid {step:g} m</text>')
    return "".join(parts), frame


def render(static: str, frame: PathFrame, path: FlightPath,
           cursor: tuple[float, float] | None) -> str:
    """The whole element: the SVG (``static``, and the cursor's point) and a caption."""
    marker = ""
    if cursor is not None:
        cx, cy = frame.xy(*cursor)
        marker = (f'<circle id="{CURSOR_ELEMENT_ID}" data-north="{cursor[0]:.1f}" '
                  f'data-east="{cursor[1]:.1f}" cx="{cx:.0f}" cy="{cy:.0f}" r="5" '
                  f'fill="{CURSOR_COLOR}" stroke="white" stroke-width="1.5"/>')
    size = frame.size
    return (f'<div id="{PATH_ELEMENT_ID}" style="font-size:0.75em;color:#495057">'
            f'<svg width="{size}" height="{size}" viewBox="0 0 {size} {size}" '
            f'style="background:#f8f9fa;border-radius:4px">{static}{marker}</svg>'
            f"<div>from {html.escape(path.source)}; home: its first point</div></div>")


def render_empty(why: str) -> str:
    return (f'<div id="{PATH_ELEMENT_ID}" style="font-size:0.75em;color:#868e96">'
            f"{html.escape(why)}</div>")


class FlightPathPanel:
    """The top-down path in the current GUI container."""

    def __init__(self, server: viser.ViserServer,
                 empty: str = "no position in the log (local_position, truth or gps)") -> None:
        self.handle = server.gui.add_html(render_empty(empty))
        self.path: FlightPath | None = None
        self._static: tuple[str, PathFrame] | None = None
        self._shown = ""

    def show(self, path: FlightPath | None, t: float) -> None:
        """Draw ``path`` with the vehicle at time ``t`` (ground s) on it; an unchanged
        picture is not sent again."""
        if path is None:
            return
        if path is not self.path:
            self.path = path
            self._static = render_static(path)
        assert self._static is not None
        static, frame = self._static
        content = render(static, frame, path, path.at(t))
        if content != self._shown:
            self._shown = content
            self.handle.content = content
