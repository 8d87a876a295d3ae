"""``aliv monitor``: the live ground station on a MAVLink connection.

Records to ``./recordings`` by default (MCAP, files named by UTC start time, rotated by
size: the recorder's business); ``--no-record`` records nothing. The status display is text
(a refreshing table on a terminal, one line per second otherwise: mode, battery, GPS,
altitude, link), with what the vehicles say as it comes; without ``--headless`` the browser
view (:mod:`web.view`) runs beside it (:func:`browser_view`), with ``--headless`` what the
vehicles say also goes to stderr with its time (:class:`VehicleWords`). Ctrl-C or SIGTERM stop
cleanly: the recording is closed, nothing already recorded is lost. Exit code 1 when no vehicle
was heard in the run, or the recording stopped (one line on stderr each).
"""

from __future__ import annotations

import argparse
import io
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TextIO

from aliv.commands import choices
from aliv.commands.common import (
    add_airframe_option,
    add_view_options,
    airframe_from_args,
    finite,
    print_json,
)
from analysis.estimators import listing

if TYPE_CHECKING:  # imported where used: --help waits for none of the station's modules
    from analysis.model.airframe import Airframe
    from flightdata.recording.process import RecorderProcess
    from flightdata.recording.writer import Recorder
    from groundstation.station import GroundStation, StationConfig, VehicleMessage
    from groundstation.vehicle_events import EventsConfig
    from web.view import ViewConfig


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("monitor")
    p.add_argument("connection", help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                   "tcpin:HOST:PORT, HOST:PORT (udpin: listen there, as pymavlink and "
                   "MAVProxy's --master read it) or a serial device DEVICE,BAUD")
    rec = p.add_mutually_exclusive_group()
    rec.add_argument("--record", metavar="DIR", default="recordings",
                     help="recording folder (default: ./recordings)")
    rec.add_argument("--no-record", action="store_true", help="record nothing")
    p.add_argument("--record-writer", choices=("inline", "process"), default="inline",
                   help="where the recording is written: inline (default: the raw bytes "
                        "and Foxglove's channels, from the receiving process) or process (a "
                        "writer process on a second core, which also decodes the raw bytes "
                        "into the JSON channels /mavlink/<MSG>)")
    p.add_argument("--record-messages", action="store_true",
                   help="also record each decoded message as JSON (/mavlink/<MSG>, for "
                        "Foxglove's plots) from the receiving process, at about 5 us a "
                        "message; --record-writer process writes them without that cost, and "
                        "aliv convert makes them from any recording later")
    # a watching command's --duration is wall time (aliv replay's too); the simulating ones
    # (sim, hil, demo) count simulated time: README, "Durations"
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after S seconds of wall-clock time, from the start (waiting for "
                        "a vehicle included)")
    p.add_argument("--vehicle-duration", type=float, metavar="S",
                   help="stop once the vehicle's own clock (its boot time, ATTITUDE's "
                        "time_boot_ms) has run S seconds since it was first heard, as `aliv "
                        "demo --duration` counts: a slow start or a busy machine does not "
                        "shorten the recording; with --duration too, whichever comes first")
    p.add_argument("--headless", action="store_true", help="text status only (no browser)")
    add_view_options(p)
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing passphrase file: sign everything sent, accept "
                        "only correctly signed messages")
    p.add_argument("--rates", choices=choices.RATE_PROFILES, metavar="PROFILE",
                   help="ask the vehicle for a set of telemetry rates: usb (everything the "
                        "live view and the ground EKF use, HIGHRES_IMU at 250 Hz) or radio "
                        "(a few hertz, about 1 kB/s). By default none is asked: the vehicle "
                        "keeps its rates (PX4 keeps an asked rate until it reboots)")
    p.add_argument("--rate", action="append", metavar="MSG=HZ",
                   help="a telemetry rate to ask for, e.g. HIGHRES_IMU=100 (0 stops it); "
                        "repeatable, over --rates")
    p.add_argument("--out", action="append", default=[], metavar="CONN",
                   help="forward everything both ways to CONN, as MAVProxy's --out, so that "
                        "QGroundControl or MAVSDK can share the vehicle, e.g. "
                        "udpout:127.0.0.1:14551 (a bare HOST:PORT is udpout here, as "
                        "MAVProxy's --out reads it); repeatable")
    p.add_argument("--no-params", action="store_true",
                   help="do not fetch the vehicle's parameters (fetched by default, as "
                        "QGroundControl does, and so recorded)")
    p.add_argument("--ground-estimators", type=ground_estimators, default=("full", "seed"),
                   metavar="NAMES",
                   help="the ground's own estimate: the live estimators to run on the streamed "
                        f"IMU, comma-separated ({', '.join(listing.live_names())}), or none "
                        "(default: full,seed; the status line shows the first)")
    p.add_argument("--events", metavar="FILE",
                   help="PX4's event definitions (all_events.json[.xz], PX4's "
                        "etc/extras/); by default they are read from a PX4 vehicle over "
                        "MAVLink FTP, as QGroundControl does")
    p.add_argument("--no-events", action="store_true",
                   help="neither read PX4's event definitions from the vehicle nor ask it "
                        "again for events missed (PX4's events then show as numbers)")
    add_airframe_option(p)
    p.add_argument("--json", action="store_true",
                   help="print a JSON summary at the end (the status goes to stderr)")
    p.set_defaults(run=run)


class View(Protocol):
    def update(self, station: GroundStation) -> None: ...
    def close(self) -> None: ...


def view_config(args: argparse.Namespace, airframe: Airframe) -> ViewConfig:
    """The browser view's configuration from ``--host``, ``--port``, ``--no-browser`` and the
    airframe (its geometry)."""
    from web.geometry import VehicleModel
    from web.server import ServerConfig
    from web.view import ViewConfig

    return ViewConfig(
        server=ServerConfig(host=args.host, port=args.port, open_browser=not args.no_browser),
        model=VehicleModel.from_airframe(airframe))


def browser_view(args: argparse.Namespace, station: GroundStation) -> View | None:
    """The browser view (:class:`web.view.LiveView`) beside the text status, used when
    ``--headless`` is not given, on ``--host``:``--port`` (127.0.0.1:8080 by default, the
    next free port if taken), opening the default browser unless ``--no-browser``. Its URL
    goes where the status goes (stderr with ``--json``)."""
    stream = sys.stderr if args.json else sys.stdout
    airframe = airframe_from_args(args)
    try:
        from web.view import LiveView

        live = LiveView(station, view_config(args, airframe), stream=stream,
                        what="aliv monitor")
    except KeyboardInterrupt:  # Ctrl-C while the view starts: stop as Ctrl-C does later
        return _StopAtOnce(text_view(stream))
    return _Both(live, text_view(stream))


class _StopAtOnce:
    """The text status, stopping the station at its first tick (the run then closes the
    recording as after any Ctrl-C)."""

    def __init__(self, view: View) -> None:
        self.view = view

    def update(self, station: GroundStation) -> None:
        station.stop()

    def close(self) -> None:
        self.view.close()


class UntilVehicleTime:
    """A view that also stops the station once the vehicle's clock has run ``seconds``
    (``--vehicle-duration``): the forward steps of :func:`vehicle_time` add up, so a reboot
    (a clock that starts again) neither ends it nor starts the count again."""

    def __init__(self, view: View, seconds: float) -> None:
        self.view = view
        self.seconds = seconds
        self.elapsed = 0.0
        self._last: float | None = None

    def update(self, station: GroundStation) -> None:
        self.view.update(station)
        now = vehicle_time(station)
        if now is None:
            return
        if self._last is not None and now > self._last:
            self.elapsed += now - self._last
        self._last = now
        if self.elapsed >= self.seconds:
            station.stop()

    def close(self) -> None:
        self.view.close()


def vehicle_time(station: GroundStation) -> float | None:
    """The vehicle's own clock: its newest ATTITUDE's boot time (s), None before one came."""
    for sysid in station.vehicle_ids():
        row = station.latest(sysid, "attitude")
        if row is not None and math.isfinite(row["t_boot_s"]):
            return float(row["t_boot_s"])
    return None


class _Both:
    """The browser view and the text status together."""

    def __init__(self, *views: View) -> None:
        self.views = views

    def update(self, station: GroundStation) -> None:
        for view in self.views:
            view.update(station)

    def close(self) -> None:
        for view in self.views:
            view.close()


def _positive_seconds(option: str, value: float | None) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ValueError(f"{option} {value}: expected a positive number of seconds")


def run(args: argparse.Namespace) -> int:
    from flightdata.telemetry import TelemetryConfig
    from groundstation.ground_estimate import GroundEstimateConfig
    from groundstation.link.connection import LinkConfig, parse_rate_options
    from groundstation.link.protocol import load_signing_key
    from groundstation.parameters.fetch import ParamFetchConfig
    from groundstation.station import StationConfig

    _positive_seconds("--duration", args.duration)
    _positive_seconds("--vehicle-duration", args.vehicle_duration)
    rates = parse_rate_options(args.rate, args.rates)
    airframe = airframe_from_args(args)
    key = load_signing_key(args.signing_key) if args.signing_key else None
    config = StationConfig(link=LinkConfig(args.connection, signing_key=key, rates_hz=rates),
                           telemetry=TelemetryConfig(output_mapping=airframe.output_mapping),
                           params=ParamFetchConfig(enabled=not args.no_params),
                           outs=tuple(args.out), events=events_config(args),
                           record_messages=True if args.record_messages else None,
                           ground_estimate=(GroundEstimateConfig(kinds=args.ground_estimators)
                                            if args.ground_estimators else None))
    station = open_station(config, args)
    stream = sys.stderr if args.json else sys.stdout
    # headless, nothing else shows what the vehicle says: on stderr too, with its time
    view = ((None if args.headless else browser_view(args, station))
            or text_view(stream, stamped=sys.stderr if args.headless else None))
    if args.vehicle_duration is not None:
        view = UntilVehicleTime(view, args.vehicle_duration)
    previous = signal.signal(signal.SIGTERM, lambda *_: station.stop())
    started = time.monotonic()
    try:
        station.run(args.duration, on_tick=view.update)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        try:
            station.close()
        finally:
            view.close()
    if args.json:
        print_json(finite(station.summary()))
    failed = False
    if station.recorder_error:  # monitoring went on; what was recorded before is kept
        print(f"aliv monitor: the recording stopped: {station.recorder_error}",
              file=sys.stderr)
        failed = True
    if not station.vehicle_ids():  # a script's wrong port or a vehicle that is off: say so
        print(f"aliv monitor: no vehicle heard on {station.link_name} in "
              f"{time.monotonic() - started:.1f} s", file=sys.stderr)
        failed = True
    return 1 if failed else 0


def events_config(args: argparse.Namespace) -> EventsConfig:
    """``--events FILE`` and ``--no-events`` (a file that cannot be read: one line, exit 2)."""
    from flightdata.mavlink.px4_events import EventDefinitions
    from groundstation.vehicle_events import EventsConfig

    definitions = EventDefinitions.from_file(args.events) if args.events else None
    return EventsConfig(fetch=not args.no_events, request_missed=not args.no_events,
                        definitions=definitions)


def open_station(config: StationConfig, args: argparse.Namespace) -> GroundStation:
    """The link (LinkError: one line, exit 2), the recording (``--record``/``--no-record``)
    and the ground station on them; the link is closed again if the recording cannot open."""
    from groundstation.link.connection import Link
    from groundstation.station import GroundStation

    link = Link(config.link)
    try:
        recorder = None if args.no_record else open_recorder(
            Path(args.record),
            in_process=getattr(args, "record_writer", "inline") == "inline")  # demo: inline
    except BaseException:
        link.close()
        raise
    return GroundStation(config, recorder=recorder, link=link)


def open_recorder(folder: Path, in_process: bool = True) -> Recorder | RecorderProcess:
    """The recorder for ``--record``: a :class:`Recorder` in this process, or a
    :class:`RecorderProcess` (``--record-writer process``)."""
    try:
        from flightdata.recording.process import RecorderProcess
        from flightdata.recording.writer import Recorder, RecordingError
    except ImportError as exc:
        raise ValueError(f"recording needs flightdata.recording.writer ({exc}); use --no-record"
                         ) from None
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"--record {folder}: not a folder (it names the folder the "
                         "recordings go in)")
    try:
        return Recorder(folder) if in_process else RecorderProcess(folder)
    except (OSError, RecordingError) as exc:
        why = getattr(exc, "strerror", None) or str(exc).splitlines()[0]
        raise ValueError(f"--record {folder}: cannot record there ({why})") from None


# --- text status ----------------------------------------------------------------------
def ground_estimators(text: str) -> tuple[str, ...]:
    """``--ground-estimators``: registered live estimators, comma-separated, or ``none``
    (checked against the listing; the registry, with its kernels, only says what is wrong)."""
    if text.strip().lower() == "none":
        return ()
    out = tuple(dict.fromkeys(listing.canonical_estimator(n.strip()) for n in text.split(",")
                              if n.strip()))
    live = listing.live_names()
    for name in out:
        if name in live:
            continue
        from analysis.estimators.registry import live_estimator

        try:
            live_estimator(name)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return out


def _ground(v: dict) -> str:
    """The status line's ground estimate: the first estimator's attitude."""
    first = next(iter(v["ground_attitude"].values()), None)
    return _deg(first)


def _deg(angles: dict[str, float | None] | None) -> str:
    if not angles:
        return "-"
    return "/".join("nan" if angles[k] is None else f"{math.degrees(angles[k]):.1f}"
                    for k in ("roll", "pitch", "yaw"))


def _params(fetch: dict[str, Any] | None) -> str:
    """`` params 42/42`` while and once fetched (`` params 12/42?`` when given up)."""
    if not fetch:
        return ""
    count = "?" if fetch["count"] is None else fetch["count"]
    return f" params {fetch['received']}/{count}{'?' if fetch['gave_up'] else ''}"


def _pilot(v: dict[str, Any]) -> str:
    """Battery, GPS and altitude, as the browser's panel words them (web.pilot: plain
    Python, no browser packages)."""
    from web.pilot import pilot_figures

    return ", ".join(pilot_figures(v))


def status_lines(status: dict[str, Any]) -> list[str]:
    """One line per vehicle and one for the link: what the text views print."""
    lines = []
    for sysid, v in status["vehicles"].items():
        hb = v["since_heartbeat_s"]
        top = sorted(v["rates_hz"].items(), key=lambda kv: -kv[1])[:4]
        lines.append(
            f"sys {sysid} {'ARMED' if v['armed'] else 'disarmed'} {v['mode'] or '-'}"
            f"{' LINK LOST' if v['link_lost'] else ''} | {_pilot(v)} | {v['msgs_per_s']:.0f} msg/s "
            f"{v['bytes_per_s'] / 1000:.1f} kB/s loss {v['loss_pct']:.1f}% "
            f"(now {v['recent_loss_pct']:.1f}%) hb {'-' if hb is None else f'{hb:.1f}s'}"
            f" reboots {v['reboots']}{_params(v['parameters'])} | att {_deg(v['attitude'])} ground "
            f"{_ground(v)} deg | "
            + " ".join(f"{k} {r:.0f}" for k, r in top))
    link = status["link"]
    lines.append(f"link: {link['frames']} frames, {link['bad_frames']} bad (crc "
                 f"{link['crc_errors']}, garbage {link['garbage_bytes']} B, sig "
                 f"{link['signature_rejects']}, cut {link['truncated_frames']}), unknown ids "
                 f"{sum(link['unknown_ids'].values()) + link['unknown_ids_other']}"
                 + (f" | recording {status['recording'][-1]}" if status["recording"] else "")
                 + (f" | RECORDING FAILED: {status['recorder_error']}"
                    if status["recorder_error"] else ""))
    return lines


class VehicleWords:
    """The lines of what the vehicles said since the last look: STATUSTEXT and PX4's events
    (its arming checks and health among them), as they come.

    ``stamped`` (``--headless``: stderr) also gets each one as it comes, with the time it
    was said, ``[12:04:31] WARNING text``, as a pilot reads a ground station's messages: the
    status stream's lines (``sys 1 WARNING: text``) are kept, unless both streams go to the
    same place (``--json`` puts the status on stderr, a terminal shows both), where each
    message would come twice: there the stamped line alone."""

    def __init__(self, status_stream: TextIO | None = None,
                 stamped: TextIO | None = None) -> None:
        self._seen = 0
        self._definitions: tuple[str | None, str | None] = (None, None)
        self.stamped = stamped
        self.unstamped = stamped is None or not same_place(status_stream, stamped)

    def new_lines(self, station: GroundStation) -> list[str]:
        lines = []
        definitions = (station.event_definitions_source, station.event_definitions_problem)
        if definitions != self._definitions:
            self._definitions = definitions
            source, problem = definitions
            lines.append(f"PX4 event definitions: {source}" if source else
                         f"PX4 event definitions unavailable ({problem}): events show as "
                         "numbers")
        count = station.vehicle_message_count
        fresh = min(count - self._seen, len(station.vehicle_messages))
        self._seen = count
        said = list(station.vehicle_messages)[-fresh:] if fresh > 0 else []
        if self.stamped is not None and said:
            for m in said:
                self.stamped.write(stamped_line(m) + "\n")
            self.stamped.flush()
        if self.unstamped:
            lines += [_said(m) for m in said]
        return lines


def same_place(a: TextIO | None, b: TextIO | None) -> bool:
    """Whether two streams end up in one place: one object, or one open file (a terminal,
    ``2>&1``)."""
    if a is None or b is None:
        return False
    if a is b:
        return True
    try:
        return os.path.samestat(os.fstat(a.fileno()), os.fstat(b.fileno()))
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        return False


def stamped_line(message: VehicleMessage) -> str:
    """``[12:04:31] ERROR Vehicle is in safety configuration [arming check]``: the local time
    it was said (ground time), the severity, the text, a PX4 event's group."""
    clock = time.strftime("%H:%M:%S", time.localtime(message.t))
    return f"[{clock}] {message.severity} {message.text}{_group(message)}"


def _said(message: VehicleMessage) -> str:
    """``sys 1 ERROR: Vehicle is in safety configuration [arming check]``: the group of a
    PX4 event (an arming check, health) after its text, as QGroundControl lists them apart."""
    return f"sys {message.sysid} {message.severity}: {message.text}{_group(message)}"


def _group(message: VehicleMessage) -> str:
    group = message.event.group if message.event is not None else ""
    return f" [{group.replace('_', ' ')}]" if group not in ("", "default") else ""


class LineView:
    """One status line per second (stdout not a terminal: logs, pipes, CI)."""

    def __init__(self, stream: TextIO, period_s: float = 1.0,
                 stamped: TextIO | None = None) -> None:
        self.stream = stream
        self.period_s = period_s
        self._next = time.monotonic() + period_s
        self._said = VehicleWords(stream, stamped)

    def update(self, station: GroundStation) -> None:
        for line in self._said.new_lines(station):
            self.stream.write(line + "\n")
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.period_s
        status = station.status()
        if not status["vehicles"]:
            self.stream.write(f"waiting for a vehicle on {station.link_name}\n")
        for line in status_lines(status):
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        self.stream.flush()


class RichView:
    """A refreshing table on a terminal (rich)."""

    def __init__(self, stream: TextIO, period_s: float = 0.25,
                 stamped: TextIO | None = None) -> None:
        from rich.console import Console
        from rich.live import Live

        self._live = Live(console=Console(file=stream), auto_refresh=False, transient=False)
        self._live.start()
        self.period_s = period_s
        self._next = 0.0
        self._said = VehicleWords(stream, stamped)

    def update(self, station: GroundStation) -> None:
        for line in self._said.new_lines(station):
            self._live.console.print(line, markup=False, highlight=False)
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.period_s
        self._live.update(self._render(station.status()), refresh=True)

    def _render(self, status: dict[str, Any]):
        from rich.table import Table

        table = Table(title="aliv monitor", expand=False)
        for col in ("sys", "armed", "mode", "battery, GPS, alt", "msg/s", "loss %", "hb s",
                    "reboots", "onboard r/p/y deg", "ground r/p/y deg", "top rates Hz"):
            table.add_column(col)
        for sysid, v in status["vehicles"].items():
            hb = v["since_heartbeat_s"]
            top = sorted(v["rates_hz"].items(), key=lambda kv: -kv[1])[:4]
            table.add_row(
                str(sysid), "[red]ARMED[/]" if v["armed"] else "disarmed",
                (v["mode"] or "-") + (" [red]LINK LOST[/]" if v["link_lost"] else ""),
                _pilot(v),
                f"{v['msgs_per_s']:.0f}", f"{v['loss_pct']:.1f} ({v['recent_loss_pct']:.1f})",
                "-" if hb is None else f"{hb:.1f}", str(v["reboots"]), _deg(v["attitude"]),
                _ground(v),
                " ".join(f"{k}={r:.0f}" for k, r in top))
        table.caption = status_lines(status)[-1]
        return table

    def close(self) -> None:
        self._live.stop()


def text_view(stream: TextIO, stamped: TextIO | None = None) -> View:
    """The text status on ``stream``; ``stamped`` also gets the vehicles' messages with
    their times (``--headless``: stderr)."""
    if stream.isatty():
        try:
            return RichView(stream, stamped=stamped)
        except ImportError:
            pass
    return LineView(stream, stamped=stamped)
