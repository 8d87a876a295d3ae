"""Headless Chromium for the browser tests and the benchmark (not used by the commands).

Debian's ``chromium`` (``apt-get install chromium``) driven by playwright's Python API; no
browser is downloaded (``playwright install`` is never run): playwright is pointed at the
system binary. The persistent context is how playwright takes a profile directory (it refuses
``--user-data-dir`` in the arguments); the networking flags stop Chromium calling home on a
machine without internet.

:data:`PROBE_JS` is put in every page before it loads. viser's client receives its WebSocket in
a worker, which decodes each message batch and posts it to the page: the probe listens there
and counts the batches, and the 3D frames among them (each frame carries the view's sample
element, :mod:`web.live_panel`), with ``Date.now() - data-t``, the age of the telemetry sample
on arrival (ground and browser share this machine's clock). Arrival is when the WebSocket
message reaches the worker. The worker then decodes it and, to smooth the display, holds a
batch that comes in bunched with others until the interval the server sent them at has passed
(viser's pacing, which lets the display fall up to 100 ms behind), so the time it posts the
batch to the page is kept apart. The probe also watches the element in the DOM: the client
applies messages in its render loop, so that is when the page shows them.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from web.live_panel import SAMPLE_ELEMENT_ID

if TYPE_CHECKING:  # playwright is the tests' and the benchmark's, not the view's
    from playwright.sync_api import BrowserContext, Playwright

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ("--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync")


def missing() -> str | None:
    """Why the browser cannot run here, or None."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install playwright; never `playwright install`)"
    if not (os.path.exists(CHROMIUM) or shutil.which("chromium")):
        return f"{CHROMIUM} is missing (apt-get install -y chromium)"
    return None


def chromium_path() -> str:
    return CHROMIUM if os.path.exists(CHROMIUM) else (shutil.which("chromium") or CHROMIUM)


def launch(playwright: Playwright, profile_dir: Path, width: int = 1400, height: int = 900,
           nice: int = 0) -> BrowserContext:
    """A persistent headless context of the system's Chromium. ``nice`` > 0 runs the browser
    (every process and thread of it) at that lower priority, through a wrapper script: the
    benchmark's browsers are its harness, not what it measures."""
    executable = chromium_path()
    if nice > 0:
        profile_dir.mkdir(parents=True, exist_ok=True)
        wrapper = profile_dir.parent / f"{profile_dir.name}-chromium.sh"
        # playwright starts the browser in a session of its own, and with the kernel's
        # autogroup scheduling a session shares the CPU equally with ours whatever the
        # threads' nice: so the session's group is niced too (where the kernel has it).
        # Chromium raises the priority of some of its threads (nice -8) where it may (as
        # root); without CAP_SYS_NICE (setpriv, util-linux) it cannot, as for a desktop
        # user, and every thread of the browser stays at the harness's priority.
        keep_nice = ("setpriv --bounding-set -sys_nice --inh-caps -sys_nice "
                     if shutil.which("setpriv") else "")
        wrapper.write_text("#!/bin/sh\n"
                           f"echo {int(nice)} > /proc/self/autogroup 2>/dev/null\n"
                           f'exec {keep_nice}nice -n {int(nice)} "{executable}" "$@"\n')
        wrapper.chmod(0o755)
        executable = str(wrapper)
    return playwright.chromium.launch_persistent_context(
        str(profile_dir), executable_path=executable, headless=True,
        args=list(CHROMIUM_ARGS), viewport={"width": width, "height": height})


PROBE_JS = """
(() => {
  // viser's client reads its WebSocket in a worker and posts each decoded batch to the page;
  // a listener added here, at the worker's creation, runs before the client's own handler.
  const probe = window.__alivProbe = {batches: 0, batchTimes: [], frames: 0, frameTimes: [],
                                       ages: [], shown: 0, shownAges: [], lastShown: null,
                                       workers: 0, seen: new Set(), stamped: false,
                                       frameSent: [], frameSample: [], framePosted: []};
  const stampOf = (html) => {
    const m = /id="__SAMPLE_ID__" data-t="([^"]*)" data-sent="([^"]*)"/.exec(html);
    return m ? {t: parseFloat(m[1]), sent: m[2]} : null;
  };
  // The worker is rebuilt from its source with a prelude that stamps each decoded batch with
  // the worker's Date.now() when its WebSocket message arrived (whatever the page's main
  // thread, which renders the 3D, is busy with) and when the worker posts it to the page
  // (after viser's pacing). The batch is posted with its message's own ArrayBuffer (decoded
  // arrays are views into it), which keys the arrival time.
  const PRELUDE = `(() => {
    const arrivals = new WeakMap();
    const NativeSocket = self.WebSocket;
    const Socket = function (url, protocols) {
      const ws = protocols === undefined ? new NativeSocket(url)
                                         : new NativeSocket(url, protocols);
      ws.addEventListener("message", (event) => arrivals.set(event.data, Date.now()));
      return ws;
    };
    Socket.prototype = NativeSocket.prototype;
    for (const name of ["CONNECTING", "OPEN", "CLOSING", "CLOSED"]) {
      Socket[name] = NativeSocket[name];
    }
    self.WebSocket = Socket;
    const post = self.postMessage.bind(self);
    self.postMessage = (data, transfer) => {
      if (data && data.type === "message_batch") {
        const now = Date.now();
        const buffer = transfer && transfer[0];
        data.__alivArrival = (buffer && arrivals.get(buffer)) || now;
        data.__alivPosted = now;
      }
      return transfer === undefined ? post(data) : post(data, transfer);
    };
  })();
`;
  const NativeWorker = window.Worker;
  window.Worker = function (url, options) {
    let source = url;
    try {
      const xhr = new XMLHttpRequest();
      xhr.open("GET", String(url), false);
      xhr.send();
      if (xhr.responseText) {
        source = URL.createObjectURL(new Blob([PRELUDE + xhr.responseText],
                                              {type: "text/javascript"}));
        probe.stamped = true;
      }
    } catch (e) { probe.stampError = String(e); }
    const worker = new NativeWorker(source, options);
    probe.workers++;
    worker.addEventListener("message", (event) => {
      const data = event.data;
      if (!data || data.type !== "message_batch") return;
      const now = data.__alivArrival || Date.now();
      const posted = data.__alivPosted || now;
      probe.batches++;
      probe.batchTimes.push(now);
      for (const msg of data.messages) {
        const content = msg.type === "GuiUpdateMessage" && msg.updates && msg.updates.content;
        if (typeof content !== "string") continue;
        const stamp = stampOf(content);
        // one 3D frame (the sample element goes with every one, stamped when sent): counted
        // once, should a reconnect leave two workers delivering
        if (stamp === null || probe.seen.has(stamp.sent)) continue;
        probe.seen.add(stamp.sent);
        probe.frames++;
        probe.frameTimes.push(now);
        probe.framePosted.push(posted);
        probe.frameSent.push(1000 * parseFloat(stamp.sent));
        probe.frameSample.push(1000 * stamp.t);  // NaN: no sample yet
        if (isFinite(stamp.t)) probe.ages.push(now - 1000 * stamp.t);
      }
    });
    return worker;
  };
  window.Worker.prototype = NativeWorker.prototype;
  // ... and when the page shows it (viser applies messages in its render loop)
  const look = () => {
    const el = document.getElementById("__SAMPLE_ID__");
    if (!el) return;
    const t = el.getAttribute("data-t");
    if (t === probe.lastShown) return;
    probe.lastShown = t;
    probe.shown++;
    const stamp = parseFloat(t);
    if (isFinite(stamp)) probe.shownAges.push(Date.now() - 1000 * stamp);
  };
  new MutationObserver(look).observe(document, {subtree: true, childList: true});
})();
""".replace("__SAMPLE_ID__", SAMPLE_ELEMENT_ID)

#: A page function: the uPlot charts by title, each with its latest finite value per series.
UPLOT_STATE_JS = """
() => {
  const out = {};
  const reg = (window.__viserTestpoints || {}).uplots || {};
  for (const {chart, createCount} of Object.values(reg)) {
    const title = (chart.root.querySelector('.u-title') || {}).innerText || '';
    const last = chart.data.slice(1).map(s => {
      for (let i = s.length - 1; i >= 0; i--) if (Number.isFinite(s[i])) return s[i];
      return null;
    });
    out[title] = {last, points: chart.data[0].length, width: chart.width, createCount};
  }
  return out;
}
"""
