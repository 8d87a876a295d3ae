"""Starting and stopping the viser server of the view, and telling the user where it is.

The view binds 127.0.0.1 unless told otherwise (``--host``): it shows a vehicle's telemetry,
which is nobody else's business. viser's own console banner is swallowed (our commands print
one URL line where their output goes, and ``--json`` output must stay JSON), and its share
button is hidden and disabled: nothing is sent off the machine.
"""

from __future__ import annotations

import contextlib
import io
import os
import socket
import sys
import webbrowser
from dataclasses import dataclass
from typing import TextIO

import viser

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080


@dataclass(frozen=True)
class ServerConfig:
    host: str = DEFAULT_HOST
    #: viser takes the next free port when this one is taken; 0: any free port.
    port: int = DEFAULT_PORT
    open_browser: bool = True
    label: str = "aliv"


def start_server(config: ServerConfig) -> viser.ViserServer:
    if not 0 <= config.port <= 65535:
        raise ValueError(f"--port {config.port}: expected 0 to 65535")
    check_host(config.host)
    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host=config.host, port=config.port, label=config.label,
                                   verbose=False)
    # The share button asks viser's public relay for a tunnel: never from a ground station.
    server.request_share_url = lambda *args, **kwargs: None  # type: ignore[method-assign]
    server.gui.configure_theme(show_share_button=False, control_width="medium")
    return server


def check_host(host: str) -> None:
    """ValueError unless ``host`` is an address of this machine. viser itself would retry a
    host it cannot bind on the next thousand ports and then wait forever."""
    try:
        infos = socket.getaddrinfo(host or None, 0, type=socket.SOCK_STREAM,
                                   flags=socket.AI_PASSIVE)
        family, kind, proto, _, address = infos[0]
        with socket.socket(family, kind, proto) as probe:
            probe.bind(address)
    except OSError as exc:
        raise ValueError(f"--host {host}: cannot serve there ({exc.strerror or exc})"
                         ) from None


def stop_server(server: viser.ViserServer) -> None:
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints "Server stopped"
        server.stop()


def server_url(server: viser.ViserServer, host: str) -> str:
    shown = "localhost" if host in ("0.0.0.0", "::", "") else host
    if ":" in shown:
        shown = f"[{shown}]"
    return f"http://{shown}:{server.get_port()}"


def announce(url: str, stream: TextIO, what: str) -> None:
    stream.write(f"{what}: open {url}\n")
    stream.flush()


def can_open_browser() -> bool:
    """A graphical browser can show up: macOS, Windows, or a display on Linux. Without one,
    webbrowser would fall back to a text browser in this very terminal (or nothing)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_in_browser(url: str) -> bool:
    """Open ``url`` in the default browser; False (and nothing else) if that fails."""
    if not can_open_browser():
        return False
    try:
        return bool(webbrowser.open(url, new=2))
    except Exception:  # no browser, a broken one: the URL is printed anyway
        return False
