"""Speed of the browser view, live, with three browsers watching.

Set-up: the simulated ALIV3 (``aliv sim --scenario demo --rate HIGHRES_IMU=250``, its own
process) sends to the ground station over loopback UDP; the station (with its ground estimate,
as in ``aliv monitor``; not recording) runs in a thread of this process with the
:class:`~web.view.LiveView` as its ``on_tick``; three headless Chromium pages (Debian's
chromium through playwright, :mod:`web.headless`) have the view open. After a warm-up, one
window is measured:

* ``web_server_cpu_pct``: CPU time of the view's own work, as a share of one core: the
  thread CPU time spent in ``LiveView.update`` (reading the buffers, geometry, resampling the
  plots, queueing messages) plus the CPU time of viser's threads (its event loop, which
  serializes, compresses and sends to each client, and its thread pool). The station's own
  decoding and estimation is not the view's and is given apart (``web_station_cpu_pct``).
* ``web_fps``: 3D frames per second that reach a page (the slowest of the three). viser's
  client receives the WebSocket in a worker and posts each decoded batch to the page; a probe
  hooked there counts the batches that carry a 3D frame (each frame rewrites the sample
  element, :mod:`web.live_panel`). The rate the page then paints at is given apart
  (``web_paint_fps``): viser applies messages in its render loop, which in a software-rendered
  browser (no GPU here) is what limits it.
* ``web_latency_p95_ms``: age of the telemetry sample when its frame arrives in the browser:
  ``Date.now()`` when the WebSocket message reaches the page's worker minus the sample's
  ground time stamp (``data-t``: the ATTITUDE sample's time, mapped to the ground clock), over
  all frames of the three pages. After arrival viser's worker paces the batches for a smooth
  display (a batch that arrives bunched with others is held until the interval the server
  sent them at has passed, up to 100 ms behind): that hold is ``web_pacing_p95_ms``, and the
  age up to the DOM showing the frame is ``web_display_latency_p95_ms``.

The pages use an 800 x 600 viewport, where the panel and the plots leave the 3D view 120 px
wide, rendered at a quarter of that resolution (viser's ``fixedDpr`` URL option: a canvas of
30 x 150 pixels), and the scene has no shadows: these browsers render WebGL in software
(SwiftShader) on the same two cores as everything else, and viser's client applies messages in
its render loop, so a page that renders slowly also receives late. Much of a frame's cost there
is fixed: with the vehicle and the grid hidden a frame still costs about half as much, and a
tenth of the resolution changed nothing measurable. A browser with a
GPU renders the full view at 60 frames per second.
The same is measured first with one browser alone (``web_one_client_*``): with three, the
browsers' own rendering takes most of the two cores, and what they receive is late because
their receiving threads wait for a core, not because the view sends late (the share of the
latency up to the view's send is ``web_latency_to_server_p95_ms``).

Without chromium or playwright every key is null and ``web_skipped`` says why.
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

KEYS = ("web_server_cpu_pct", "web_fps", "web_latency_p95_ms")
PAGES = 3
VIEWPORT = (800, 600)
#: viser's own URL option: the 3D canvas at a quarter of the resolution (a sixteenth of the
#: pixels to render in software)
DPR = 0.25
#: The browsers run at this lower priority: they are the harness, and their software
#: rendering would otherwise take the cores from the ground station being measured.
NICE = 10


def _thread_cpu(thread: threading.Thread) -> float:
    """CPU seconds a live thread has used (0 for one that is gone)."""
    if thread.ident is None:
        return 0.0
    try:
        return time.clock_gettime(time.pthread_getcpuclockid(thread.ident))
    except (OSError, ValueError, AttributeError):  # the thread has gone
        return 0.0


def _viser_threads(known: set[int]) -> list[threading.Thread]:
    """Threads started by viser: all but ours (main, station) and those there before."""
    return [t for t in threading.enumerate() if t.ident not in known]


def _nice_children(name: str, nice: int) -> list[int]:
    """Lower the priority of this process's children called ``name`` (Linux /proc)."""
    me, done = os.getpid(), []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            comm = (entry / "comm").read_text().strip()
        except OSError:
            continue
        if int(fields[1]) == me and comm.startswith(name):
            try:
                os.setpriority(os.PRIO_PROCESS, int(entry.name), nice)
                done.append(int(entry.name))
            except OSError:
                pass
    return done


def run(quick: bool) -> dict:
    from web import headless

    why = headless.missing()
    if why:
        return {**dict.fromkeys(KEYS), "web_skipped": why}
    from playwright.sync_api import sync_playwright

    from groundstation.link.connection import LinkConfig
    from groundstation.link.protocol import free_udp_port
    from groundstation.station import GroundStation, StationConfig
    from web.headless import PROBE_JS
    from web.scene import SceneConfig
    from web.server import ServerConfig
    from web.view import LiveView, ViewConfig

    warmup_s, window_s = (8.0, 6.0) if quick else (10.0, 15.0)
    port = free_udp_port()
    root = Path(__file__).resolve().parents[1]
    sim = subprocess.Popen(
        [sys.executable, "-m", "aliv.main", "sim", "--scenario", "demo", "--quiet",
         "--connect", f"udpout:127.0.0.1:{port}", "--rate", "HIGHRES_IMU=250"],
        cwd=root, stdin=subprocess.DEVNULL)
    try:
        with sync_playwright() as pw, tempfile.TemporaryDirectory() as profiles:
            # playwright's driver (node) relays every WebSocket frame of the three pages
            # (the DevTools protocol reports them): harness work, at the browsers' priority
            _nice_children("node", NICE)
            # one browser per client: tabs of one window would be hidden but one, and a
            # hidden page does not render (viser applies messages as it renders)
            contexts = [headless.launch(pw, Path(profiles) / str(i), *VIEWPORT, nice=NICE)
                        for i in range(PAGES)]
            # every thread started from here on, but the station's, is viser's
            before = {t.ident for t in threading.enumerate()}
            station = GroundStation(StationConfig(link=LinkConfig(f"udpin:127.0.0.1:{port}")))
            view = LiveView(station, ViewConfig(server=ServerConfig(port=0, open_browser=False),
                                                scene=SceneConfig(shadows=False)),
                            stream=io.StringIO())
            runner = threading.Thread(target=station.run, kwargs={"on_tick": view.update},
                                      name="station", daemon=True)
            runner.start()
            try:
                pages = []

                def connect(context) -> None:
                    page = context.pages[0] if context.pages else context.new_page()
                    page.add_init_script(PROBE_JS)
                    page.goto(f"{view.url}/?fixedDpr={DPR}")
                    page.wait_for_function("window.__alivProbe && window.__alivProbe.frames > 0",
                                           timeout=60_000)
                    pages.append(page)

                # one client first, for scale: what a single browser gets
                connect(contexts[0])
                time.sleep(warmup_s)  # the vehicle takes off; the browser compiles shaders
                one = _measure(pages, view, runner, _viser_threads(before | {runner.ident}),
                               window_s)
                for context in contexts[1:]:
                    connect(context)
                time.sleep(warmup_s / 2)
                result = _measure(pages, view, runner,
                                  _viser_threads(before | {runner.ident}), window_s)
                for key in ("web_server_cpu_pct", "web_fps", "web_latency_p95_ms",
                            "web_latency_p50_ms", "web_paint_fps"):
                    result[key.replace("web_", "web_one_client_", 1)] = one[key]
                return result
            finally:
                for context in contexts:
                    context.close()
                station.stop()
                runner.join(10)
                view.close()
                station.close()
    finally:
        sim.terminate()
        try:
            sim.wait(10)
        except subprocess.TimeoutExpired:
            sim.kill()


_FRAMES_JS = """() => {
  const p = window.__alivProbe;
  return {arrived: p.frameTimes, posted: p.framePosted, sent: p.frameSent,
          sample: p.frameSample, shown: p.shown, shownAges: p.shownAges.length};
}"""
#: Frames sent in the window may arrive a little after it: they count if they do within this.
GRACE_S = 1.0


def _measure(pages, view, runner, viser_threads, window_s: float) -> dict:
    def cpu() -> tuple[float, float, float]:
        return (view.update_cpu_s, sum(_thread_cpu(t) for t in viser_threads),
                _thread_cpu(runner))

    station = view.station
    shown0 = [page.evaluate(_FRAMES_JS) for page in pages]
    wall0, (update0, viser0, station0), frames0 = time.monotonic(), cpu(), view.frames
    epoch0, msgs0, process0 = time.time(), station.health.counters.frames, time.process_time()
    time.sleep(window_s)
    wall = time.monotonic() - wall0
    epoch1 = time.time()
    update1, viser1, station1 = cpu()
    process = time.process_time() - process0
    sent_fps = (view.frames - frames0) / wall
    msgs_per_s = (station.health.counters.frames - msgs0) / wall
    time.sleep(GRACE_S)
    fps, paint, ages, p95s, shown_ages, server_ages, transport, pacing = ([], [], [], [], [],
                                                                         [], [], [])
    for page, before in zip(pages, shown0, strict=True):
        now = page.evaluate(_FRAMES_JS)
        shown_ages.extend(page.evaluate(
            f"window.__alivProbe.shownAges.slice({before['shownAges']})"))
        sent = np.asarray(now["sent"], dtype=float)
        arrived = np.asarray(now["arrived"], dtype=float)
        sample = np.asarray(now["sample"], dtype=float)
        # the frames the server sent during the window, as this page received them
        mine = (sent >= 1000 * epoch0) & (sent < 1000 * epoch1)
        fps.append(mine.sum() / (epoch1 - epoch0))
        age = (arrived - sample)[mine & np.isfinite(sample)]
        ages.extend(age.tolist())
        ok = mine & np.isfinite(sample)
        server_ages.extend((sent - sample)[ok].tolist())  # sample -> queued by the view
        transport.extend((arrived - sent)[ok].tolist())  # queued -> in the browser
        posted = np.asarray(now["posted"], dtype=float)
        pacing.extend((posted - arrived)[ok].tolist())  # held by viser's worker
        p95s.append(round(float(np.percentile(age, 95)), 1) if len(age) else None)
        paint.append((now["shown"] - before["shown"]) / (wall + GRACE_S))
    view_cpu = (update1 - update0) + (viser1 - viser0)
    station_cpu = (station1 - station0) - (update1 - update0)

    def p(values: list[float], q: float) -> float | None:
        return round(float(np.percentile(values, q)), 1) if values else None

    return {
        "web_server_cpu_pct": round(100.0 * view_cpu / wall, 1),
        "web_fps": round(min(fps), 1),
        "web_latency_p95_ms": p(ages, 95),
        "web_latency_p50_ms": p(ages, 50),
        "web_display_latency_p95_ms": p(shown_ages, 95),
        "web_latency_to_server_p95_ms": p(server_ages, 95),
        "web_latency_server_to_page_p95_ms": p(transport, 95),
        "web_pacing_p95_ms": p(pacing, 95),
        "web_fps_per_page": [round(f, 1) for f in fps],
        "web_latency_p95_ms_per_page": p95s,
        "web_paint_fps": round(min(paint), 1),
        "web_paint_fps_per_page": [round(f, 1) for f in paint],
        "web_frames_sent_per_s": round(sent_fps, 1),
        "web_update_cpu_pct": round(100.0 * (update1 - update0) / wall, 1),
        "web_viser_cpu_pct": round(100.0 * (viser1 - viser0) / wall, 1),
        "web_station_cpu_pct": round(100.0 * station_cpu / wall, 1),
        "web_process_cpu_pct": round(100.0 * process / wall, 1),
        "web_telemetry_msgs_per_s": round(msgs_per_s, 1),
        "web_load_average": round(os.getloadavg()[0], 2),
        "web_pages": len(pages),
        "web_window_s": round(wall, 1),
    }


if __name__ == "__main__":
    import json

    json.dump(run("--quick" in sys.argv), sys.stdout, indent=2)
    sys.stdout.write("\n")
