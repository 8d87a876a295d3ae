"""The status panel: vehicle, armed, mode, a "link lost" banner, battery, GPS and altitude,
message rates; and the time of the sample the 3D view shows.

Until there is a vehicle to show, the panel's first line says what the view is waiting for
(``Status.waiting``: a vehicle on a link; ``aliv demo``: its simulated vehicle compiling its
model, which takes a while on a first run), in a box that stands out: the 3D scene is empty
meanwhile and a newcomer should not take it for a hang.

Two HTML elements. ``status`` is redrawn a few times a second from a :class:`Status`.
``sample`` is rewritten with every 3D frame: it carries the displayed sample's time stamp
(``data-t``, ground seconds since the epoch) and the time the server sent it (``data-sent``),
so a page can tell how old each frame is when it arrives (the benchmark's latency probe).
"""

from __future__ import annotations

import html
import math
import time
from dataclasses import dataclass, field

import viser

SAMPLE_ELEMENT_ID = "aliv-sample"
STATUS_ELEMENT_ID = "aliv-status"
LINK_LOST_ELEMENT_ID = "aliv-link-lost"
WAITING_ELEMENT_ID = "aliv-waiting"
PILOT_ELEMENT_ID = "aliv-pilot"


@dataclass(frozen=True)
class Status:
    """What the panel shows; every field optional (a log may not say)."""

    title: str = "ALIV3"
    vehicle: str | None = None
    armed: bool | None = None
    mode: str | None = None
    link_lost: bool = False
    waiting: str | None = None  # e.g. "waiting for a vehicle on udpin:...": shown first
    #: What a pilot looks at: battery, GPS, altitude (:func:`web.pilot.pilot_figures`).
    pilot: tuple[str, ...] = ()
    rates_hz: tuple[tuple[str, float], ...] = ()
    lines: tuple[str, ...] = ()  # anything else, one line each (loss, recording, log...)
    warnings: tuple[str, ...] = field(default=())


def render_status(status: Status) -> str:
    e = html.escape
    parts = [f'<div id="{STATUS_ELEMENT_ID}" style="font-size:0.85em;line-height:1.45">']
    if status.link_lost:
        parts.append(f'<div id="{LINK_LOST_ELEMENT_ID}" style="background:#c92a2a;color:white;'
                     'font-weight:bold;padding:4px 8px;border-radius:4px;margin-bottom:4px">'
                     'LINK LOST</div>')
    if status.waiting:
        parts.append(f'<div id="{WAITING_ELEMENT_ID}" style="background:#e7f5ff;color:#1864ab;'
                     'padding:4px 8px;border-radius:4px;margin-bottom:4px">'
                     f'{e(status.waiting)}</div>')
    if status.vehicle is not None:
        armed = ("-" if status.armed is None else
                 '<b style="color:#c92a2a">ARMED</b>' if status.armed else "disarmed")
        parts.append(f"<div><b>{e(status.title)}</b> {e(status.vehicle)} &middot; {armed}"
                     f" &middot; {e(status.mode or '-')}</div>")
    if status.pilot:
        parts.append(f'<div id="{PILOT_ELEMENT_ID}" style="font-weight:600">'
                     + " &middot; ".join(e(p) for p in status.pilot) + "</div>")
    if status.rates_hz:
        rates = ", ".join(f"{e(name)} {hz:.0f}" for name, hz in status.rates_hz)
        parts.append(f'<div style="color:#495057">Hz: {rates}</div>')
    parts.extend(f"<div>{e(line)}</div>" for line in status.lines)
    parts.extend(f'<div style="color:#e8590c">{e(w)}</div>' for w in status.warnings)
    parts.append("</div>")
    return "".join(parts)


def render_sample(t_sample: float, t_origin: float, sent: float | None = None,
                  servos_deg: dict[str, float] | None = None) -> str:
    """The displayed sample's time: shown as seconds since ``t_origin``, stamped exactly;
    and the servo angles drawn (an ALIV3), degrees."""
    sent = time.time() if sent is None else sent
    shown = "-" if not math.isfinite(t_sample) else f"{t_sample - t_origin:8.2f} s"
    stamp = f"{t_sample:.6f}" if math.isfinite(t_sample) else "nan"
    servos = ""
    if servos_deg:
        names = {"phi2": "&phi;2", "theta2": "&theta;2", "phi4": "&phi;4", "theta4": "&theta;4"}
        servos = ('<div id="aliv-servos">servos '
                  + " ".join(f"{names.get(k, html.escape(k))} {v:+5.1f}&deg;"
                             for k, v in servos_deg.items()) + "</div>")
    return (f'<div id="{SAMPLE_ELEMENT_ID}" data-t="{stamp}" data-sent="{sent:.6f}" '
            f'style="font-family:monospace;font-size:0.8em;color:#495057">3D at t = {shown}'
            f"{servos}</div>")


class LivePanel:
    """The two HTML elements, in the current GUI container."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.status_html = server.gui.add_html(render_status(Status(waiting="starting")))
        self.sample_html = server.gui.add_html(render_sample(math.nan, 0.0))
        self._last_status = ""

    def show(self, status: Status) -> None:
        content = render_status(status)
        if content != self._last_status:  # unchanged: nothing sent
            self._last_status = content
            self.status_html.content = content

    def show_sample(self, t_sample: float, t_origin: float,
                    servos_deg: dict[str, float] | None = None) -> None:
        self.sample_html.content = render_sample(t_sample, t_origin, servos_deg=servos_deg)
