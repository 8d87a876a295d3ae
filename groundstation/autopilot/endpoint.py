"""A simulated ALIV3 that speaks MAVLink like PX4: the endpoint of ``aliv sim``.

:class:`SimVehicleEndpoint` puts a :class:`~groundstation.autopilot.sources.VehicleSource` (the
flight controller and whatever feeds it) behind its MAVLink links, as system 1 component 1,
MAV_AUTOPILOT_PX4. Like PX4 SITL (``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``) it
serves two links at once, each with its own streams and protocol state (PX4 runs one
MAVLink instance per link): the ground-station link (``--connect``, UDP 14550 by default,
PX4's "normal" streams) and the API/offboard link (``--api``, UDP 14540, PX4's "onboard"
streams) where MAVSDK and offboard programs connect. On each:

- HEARTBEAT every wall-clock second (liveness is a matter of the link, whatever the speed);
  the telemetry streams of :mod:`groundstation.autopilot.streams` on simulated time;
- the parameter protocol (:mod:`groundstation.parameters.server`), commands with COMMAND_ACK
  (:mod:`groundstation.autopilot.commands`), offboard setpoints with PX4's loss failsafe
  (:mod:`groundstation.autopilot.offboard`), the mission protocol
  (:mod:`groundstation.autopilot.mission`, the vehicle's one mission store shared by both
  links) flown by :mod:`groundstation.autopilot.navigator`, MAVLink FTP answered as PX4 does
  for files it has not (:mod:`groundstation.autopilot.ftp`), the controller's and the
  navigator's events as STATUSTEXT (on every link, as PX4's);
- an operator's flight command (a mode change, Hold, a reposition, Return, land, take-off,
  arm or disarm) stops the scenario pilot: the operator's command wins;
- MAVLink 2 signing: ``signing_key`` signs everything sent; ``require_signing`` drops
  unsigned or wrongly signed commands, parameter requests and setpoints, counts them and says
  so (a STATUSTEXT at most once a second).

The endpoint never trusts the link: bytes that do not parse, bad CRCs, unknown ids, fields
that make no sense are counted and dropped. It only sends to the link it was given.

:func:`build_simulation` wires the SITL case (the nonlinear plant of ``analysis/``, an
optional :class:`~groundstation.autopilot.scenario_pilot.ScenarioPilot`); the HIL bridge will hand
the
same endpoint a source fed by HIL_SENSOR instead.
"""

from __future__ import annotations

import math
import select
import struct
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from analysis.control.flight_controller import FlightController, FlightControllerConfig
from analysis.estimators.live import LiveEstimatorConfig
from analysis.model.airframe import ALIV3, Airframe
from analysis.model.battery import BatteryConfig, SimulatedBattery
from analysis.model.sensors import SensorConfig
from analysis.model.state import PHI, PSI, THETA, Z_POS
from analysis.simulation.vehicle import SimulatedVehicle
from flightdata.mavlink.dialect import mavlink, px4_mode_name
from flightdata.mavlink.px4_events import DEFINITIONS_PATH
from groundstation.autopilot.commands import Command, CommandHandler, CommandOutcome
from groundstation.autopilot.defaults import (  # noqa: F401  (DEFAULT_API_CONNECTION: here too)
    DEFAULT_API_CONNECTION,
    DEFAULT_CONNECTION,
)
from groundstation.autopilot.events import (
    ARMED_BY,
    DISARMED_BY,
    LANDING_DETECTED,
    TAKEOFF_DETECTED,
    EventKind,
    EventSender,
    definitions_file,
)
from groundstation.autopilot.ftp import FtpServer
from groundstation.autopilot.mission import TYPE_NAMES, MissionManager, MissionStore
from groundstation.autopilot.modes import custom_mode_of_nav, landed_state_of
from groundstation.autopilot.navigator import Navigator
from groundstation.autopilot.offboard import OffboardConfig, OffboardSetpoints
from groundstation.autopilot.scenario_pilot import PilotConfig, ScenarioPilot
from groundstation.autopilot.sources import SimulatedSource, VehicleSource
from groundstation.autopilot.streams import (
    HEARTBEAT_PERIOD_S,
    TRUTH_RATE_HZ,
    AutopilotIdentity,
    StreamSchedule,
    TelemetryBuilder,
)
from groundstation.autopilot.trajectory import MoveLimits
from groundstation.hil.messages import Home
from groundstation.hil.source import HilSource
from groundstation.link.protocol import open_connection, require_signing
from groundstation.parameters.server import ParamServer

if TYPE_CHECKING:  # pymavlink must be imported through mavlink_io (MAVLink 2 first)
    from pymavlink.mavutil import mavfile

#: Messages that change or read the vehicle's configuration or flight: with
#: ``require_signing`` they must be signed with the key. Everything else (HEARTBEAT,
#: TIMESYNC, ...) is accepted unsigned, so that a ground station still sees the vehicle.
_PROTECTED_NAMES = ("COMMAND_LONG", "COMMAND_INT", "PARAM_SET", "PARAM_EXT_SET",
                    "FILE_TRANSFER_PROTOCOL")
PROTECTED_IDS = frozenset(
    msg_id for msg_id, cls in mavlink.mavlink_map.items()
    if cls.msgname in _PROTECTED_NAMES or cls.msgname.startswith(
        ("SET_", "PARAM_REQUEST_", "PARAM_EXT_REQUEST_", "MISSION_")))
ALL_IDS = frozenset(mavlink.mavlink_map)

_STATUSTEXT_LEN = 50
_MAX_MESSAGES_PER_SERVICE = 200  # a flood on the link cannot starve the simulation
_MISSION_MESSAGES = frozenset(("MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST",
                               "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
                               "MISSION_ACK", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT"))


@dataclass(frozen=True)
class EndpointConfig:
    rates_hz: tuple[tuple[str, float], ...] = ()  # ground-station stream rates (not default)
    api_rates_hz: tuple[tuple[str, float], ...] = ()  # the same on the API link
    site: Home = field(default_factory=Home)  # the NED origin: Lisbon, 100 m AMSL
    signing_key: bytes | None = None
    require_signing: bool = False
    system_id: int = 1
    component_id: int = 1  # MAV_COMP_ID_AUTOPILOT1: MAVSDK ignores autopilots on component 0
    offboard: OffboardConfig = field(default_factory=OffboardConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    identity: AutopilotIdentity = field(default_factory=AutopilotIdentity)
    rejection_notice_s: float = 1.0  # at most one "rejected unsigned" STATUSTEXT this often
    #: the simulator's truth (HIL_STATE_QUATERNION) to the ground station, TRUTH_RATE_HZ;
    #: PX4 sends none unless asked, so neither does the simulated vehicle by default
    truth: bool = False
    moves: MoveLimits = field(default_factory=MoveLimits)


@dataclass(frozen=True)
class SimSettings:
    """Everything ``aliv sim`` needs to build a simulated vehicle and its links."""

    connect: str = DEFAULT_CONNECTION
    #: the API/offboard link (``aliv sim`` opens DEFAULT_API_CONNECTION unless ``--api
    #: none``); None: the ground-station link only
    api: str | None = None
    seed: int = 0
    estimator: str = "full"  # full, seed (the seed's EKF) or truth
    airframe: Airframe = ALIV3
    scenario: str | None = None  # a seed scenario, or "demo"; None: wait for commands
    endpoint: EndpointConfig = field(default_factory=EndpointConfig)
    #: HIL: run only the flight controller, fed by HIL_SENSOR from the simulator on this
    #: connection (``aliv hil`` at its other end); None: simulate the plant here (SITL)
    hil: str | None = None


class VehicleLink:
    """One of the vehicle's MAVLink links: its connection, streams and protocol state."""

    def __init__(self, name: str, index: int, conn: mavfile, schedule: StreamSchedule,
                 connection: str = "") -> None:
        self.name = name
        self.index = index
        self.conn = conn
        self.mav: mavlink.MAVLink = conn.mav
        self.schedule = schedule
        self.connection = connection
        self.messages_sent: Counter[str] = Counter()
        self.messages_received: Counter[str] = Counter()
        self.mission: MissionManager | None = None
        self.ftp: FtpServer | None = None

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.mav.send(msg)
        self.messages_sent[msg.get_type()] += 1


class SimVehicleEndpoint:
    """One vehicle on its links. :meth:`step` advances it; :meth:`run` paces the steps."""

    def __init__(self, conn: mavfile, source: VehicleSource,
                 config: EndpointConfig | None = None,
                 pilot: ScenarioPilot | None = None,
                 api_conn: mavfile | None = None,
                 connections: tuple[str, str] = ("", "")) -> None:
        self.source = source
        self.config = config or EndpointConfig()
        self.pilot = pilot
        cfg = self.config
        rates = dict(cfg.rates_hz)
        if cfg.truth:
            rates.setdefault("HIL_STATE_QUATERNION", TRUTH_RATE_HZ)
        self.links = [VehicleLink("gcs", 0, conn, StreamSchedule(rates), connections[0])]
        if api_conn is not None:
            self.links.append(VehicleLink("api", 1, api_conn,
                                          StreamSchedule(dict(cfg.api_rates_hz), "onboard"),
                                          connections[1]))
        self.conn = conn  # the ground-station link's, as before there were two
        self.mav: mavlink.MAVLink = conn.mav
        self.schedule = self.links[0].schedule
        self.battery = SimulatedBattery(cfg.battery)
        self.telemetry = TelemetryBuilder(self.mav, source, cfg.site, self.battery,
                                          cfg.identity)
        self.store = MissionStore()
        self.navigator = Navigator(source, self.telemetry, self.store, cfg.moves, self.say)
        self.telemetry.nav_state = self.navigator.nav_state
        self.telemetry.armable = self.navigator.armable
        self.offboard = OffboardSetpoints(source.controller, cfg.offboard)
        self.commands = CommandHandler(source, self.telemetry, self.schedule, self.offboard,
                                       self.navigator)
        self._current = self.links[0]  # the link whose message is being handled
        self.params = ParamServer(self.mav, source.controller, self.send, self.say,
                                  broadcast=self.broadcast)
        # PX4's events: what it tells the pilot, with the definitions served over FTP
        self.events = EventSender(self.broadcast, lambda: int(self.source.time_s * 1000.0))
        definitions = definitions_file()
        self._was_armed = False
        self._was_on_ground = True
        self._landed_since_armed = False
        self._disarm_commanded = False
        for link in self.links:
            link.mission = MissionManager(self.store, link.mav, link.send, self.say,
                                          cfg.system_id, cfg.component_id)
            link.ftp = FtpServer(link.mav, link.send, cfg.system_id, cfg.component_id,
                                 files={DEFINITIONS_PATH: definitions})
        self.steps = 0
        self.messages_received: Counter[str] = Counter()
        self.commands_received: Counter[str] = Counter()
        self.command_results: Counter[str] = Counter()
        self.rejected_unsigned = 0
        self.rejected_ids: Counter[str] = Counter()
        self.bad_data = 0  # bytes that did not parse (bad CRC, garbage, unknown ids)
        self.bad_messages = 0  # messages that parsed but made no sense
        self.not_for_us = 0
        self.overruns = 0  # times the loop fell more than half a second behind
        self.step_time_s = 0.0  # wall time spent in step()
        self.run_wall_s = 0.0
        self.run_cpu_s = 0.0
        self._events_sent = 0
        self._texts_sent = 0
        self._last_heartbeat = -math.inf
        self._rejected_noticed = 0
        self._last_notice = -math.inf
        self._setup_signing()
        self._handlers: dict[str, Callable[[mavlink.MAVLink_message], None]] = {
            "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command,
            "PARAM_REQUEST_LIST": self.params.on_request_list,
            "PARAM_REQUEST_READ": self.params.on_request_read,
            "PARAM_SET": self.params.on_set,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target,
            "SET_ATTITUDE_TARGET": self._on_attitude_target,
            "SET_MODE": self._on_set_mode,
            "PING": self._on_ping,
            "TIMESYNC": self._on_timesync,
            "REQUEST_EVENT": lambda msg: self.events.answer(msg, self.send),
        }

    @property
    def messages_sent(self) -> Counter[str]:
        """What went out on the ground-station link (per link: ``links[i].messages_sent``)."""
        return self.links[0].messages_sent

    @property
    def api(self) -> VehicleLink | None:
        return self.links[1] if len(self.links) > 1 else None

    # --- signing -------------------------------------------------------------------------
    def _setup_signing(self) -> None:
        key = self.config.signing_key
        if key is None:
            return
        for link in self.links:
            if self.config.require_signing:
                require_signing(link.conn, key, ALL_IDS - PROTECTED_IDS, self._on_rejected)
            else:  # sign what we send, take everything (a key alone must not lock a GCS out)
                require_signing(link.conn, key, ALL_IDS)

    def _on_rejected(self, msg_id: int) -> None:
        self.rejected_unsigned += 1
        cls = mavlink.mavlink_map.get(msg_id)
        self.rejected_ids[cls.msgname if cls else str(msg_id)] += 1

    # --- sending -------------------------------------------------------------------------
    def send(self, msg: mavlink.MAVLink_message) -> None:
        """To the link whose message is being answered (the ground station's otherwise)."""
        self._current.send(msg)

    def broadcast(self, msg: mavlink.MAVLink_message) -> None:
        """To every link."""
        for link in self.links:
            link.send(msg)

    def say(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link; a long text goes in 50-character chunks sharing an id
        (MAVLink 2)."""
        data = text.encode("ascii", errors="replace")
        self._texts_sent += 1
        if len(data) <= _STATUSTEXT_LEN:
            self.broadcast(self.mav.statustext_encode(severity, data))
            return
        text_id = (self._texts_sent % 65535) + 1
        chunks = [data[i:i + _STATUSTEXT_LEN] for i in range(0, len(data), _STATUSTEXT_LEN)]
        for seq, chunk in enumerate(chunks):
            self.broadcast(self.mav.statustext_encode(severity, chunk, text_id, seq))

    def send_heartbeat(self) -> None:
        self.broadcast(self.telemetry.heartbeat())
        self._last_heartbeat = time.monotonic()

    # --- stepping ------------------------------------------------------------------------
    def step(self) -> bool:
        """One control period: pilot, vehicle, navigator, links in, telemetry out. False if
        the source had no input for a step yet (HIL)."""
        started = time.perf_counter()
        source = self.source
        if self.pilot is not None and self.pilot.active:
            announce = self.pilot.update(source.time_s)
            if announce:
                self.say(mavlink.MAV_SEVERITY_INFO, announce)
        if not source.step():  # HIL: no sensor sample yet; the link and heartbeat go on
            self.service_link()
            self._housekeeping()
            return False
        self.steps += 1
        now = source.time_s
        self.telemetry.note_step()
        self.battery.update(self.telemetry.thrust_ratio(), source.period_s)
        lost = self.offboard.check_stream(now)
        if lost:
            self.say(mavlink.MAV_SEVERITY_WARNING, lost)
        self.navigator.update(now)
        self._forward_events()
        self._announce(now)
        self.service_link()
        built: dict[str, mavlink.MAVLink_message | None] = {}
        for link in self.links:
            for name in link.schedule.due(now):
                if name == "HIGHRES_IMU":  # its fields_updated are per link
                    msg = self.telemetry.build(name, link.index)
                else:
                    if name not in built:
                        built[name] = self.telemetry.build(name, link.index)
                    msg = built[name]
                if msg is not None:
                    link.send(msg)
            link.mission.tick(now, self.navigator.progress)
        self._housekeeping()
        spent = time.perf_counter() - started
        self.step_time_s += spent
        # SYS_STATUS load: the share of each control period spent working, smoothed over ~1 s
        self.telemetry.load += (spent / source.period_s - self.telemetry.load) * (
            source.period_s / 1.0)
        return True

    def _housekeeping(self) -> None:
        wall = time.monotonic()
        if wall - self._last_heartbeat >= HEARTBEAT_PERIOD_S:
            self.send_heartbeat()
        fresh = self.rejected_unsigned - self._rejected_noticed
        if fresh and wall - self._last_notice >= self.config.rejection_notice_s:
            self.say(mavlink.MAV_SEVERITY_WARNING,
                     f"Rejected {fresh} unsigned or badly signed message(s)")
            self._rejected_noticed = self.rejected_unsigned
            self._last_notice = wall

    def _announce(self, now: float) -> None:
        """PX4's events for what a pilot is told: armed, takeoff and landing detected (its land
        detector's view, here the landed state the vehicle reports), disarmed; each also as
        the STATUSTEXT PX4 sends beside it (ending in a tab), and CURRENT_EVENT_SEQUENCE."""
        c = self.source.controller
        on_ground = landed_state_of(c.mode, c.armed) == mavlink.MAV_LANDED_STATE_ON_GROUND
        if c.armed and not self._was_armed:
            internal = self.pilot is not None and self.pilot.active
            self._event(ARMED_BY, "command_internal" if internal else "command_external")
            self._landed_since_armed = self._disarm_commanded = False
        if self._was_on_ground and not on_ground:
            self._event(TAKEOFF_DETECTED)
        elif on_ground and not self._was_on_ground:
            self._event(LANDING_DETECTED)
            self._landed_since_armed = True
        if self._was_armed and not c.armed:
            landed = self._landed_since_armed and not self._disarm_commanded
            self._event(DISARMED_BY, "auto_disarm_land" if landed else "command_external")
        self._was_armed, self._was_on_ground = c.armed, on_ground
        self.events.tick(now)

    def _event(self, kind: EventKind, *reasons: str) -> None:
        self.say(mavlink.MAV_SEVERITY_INFO, self.events.send(kind, *reasons) + "\t")

    def _forward_events(self) -> None:
        events = self.source.controller.events
        while self._events_sent < len(events):
            text = events[self._events_sent].split(" ", 1)[-1]  # drop the "12.34s" stamp
            self.say(mavlink.MAV_SEVERITY_INFO, text)
            self._events_sent += 1

    # --- receiving -----------------------------------------------------------------------
    def service_link(self, wait_s: float = 0.0) -> int:
        """Handle what has arrived on the links (waiting up to ``wait_s`` for something);
        how many."""
        if wait_s > 0 and not self._readable(wait_s):
            return 0
        handled = 0
        for link in self.links:
            for _ in range(_MAX_MESSAGES_PER_SERVICE):
                try:
                    msg = link.conn.recv_msg()
                except (OSError, mavlink.MAVError, struct.error, ValueError, IndexError):
                    self.bad_data += 1  # whatever the parser chokes on is bad data
                    continue
                if msg is None:
                    break
                handled += 1
                self._current = link
                try:
                    self._dispatch(msg, link)
                finally:
                    self._current = self.links[0]
        return handled

    def _readable(self, timeout_s: float) -> bool:
        fds = [getattr(link.conn, "fd", None) for link in self.links]
        if any(fd is None for fd in fds):
            time.sleep(timeout_s)
            return True
        try:
            return bool(select.select(fds, [], [], timeout_s)[0])
        except (OSError, ValueError):
            return False

    def _dispatch(self, msg: mavlink.MAVLink_message, link: VehicleLink) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if "signature" not in str(getattr(msg, "reason", "")):  # counted when rejected
                self.bad_data += 1
            return
        self.messages_received[kind] += 1
        link.messages_received[kind] += 1
        try:
            if kind in _MISSION_MESSAGES:
                link.mission.handle(msg)  # its own addressing rules (PX4's)
                return
            if kind == "FILE_TRANSFER_PROTOCOL":
                link.ftp.handle(msg)
                return
            handler = self._handlers.get(kind)
            if handler is None:
                return
            if not self._for_us(msg):
                self.not_for_us += 1
                return
            handler(msg)
        except (ValueError, TypeError, OverflowError, struct.error):
            self.bad_messages += 1  # a field that makes no sense (NaN index, say)

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        system = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        if system not in (0, self.config.system_id):
            return False
        # setpoints and SET_MODE are for the system; the rest for the autopilot component
        return (msg.get_type().startswith("SET_")
                or component in (0, self.config.component_id))

    def _on_command(self, msg: mavlink.MAVLink_message) -> None:
        command = Command.from_message(msg)
        self.commands_received[command.name] += 1
        if command.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and command.params[0] == 0:
            self._disarm_commanded = True
        try:
            outcome = self.commands.handle(command, self._current.schedule, self._current.index)
        except (ValueError, OverflowError):  # NaN where an integer was wanted, say
            outcome = CommandOutcome(mavlink.MAV_RESULT_DENIED, f"{command.name}: bad params")
        result_name = mavlink.enums["MAV_RESULT"][outcome.result].name
        self.command_results[result_name] += 1
        if outcome.text:
            severity = (mavlink.MAV_SEVERITY_INFO if outcome.result == mavlink.MAV_RESULT_ACCEPTED
                        else mavlink.MAV_SEVERITY_WARNING)
            self.say(severity, outcome.text)
        self.send(self.mav.command_ack_encode(command.command, outcome.result, 0, 0,
                                              msg.get_srcSystem(), msg.get_srcComponent()))
        for reply in outcome.follow_up:
            self.send(reply)
        self._operator(outcome)

    def _operator(self, outcome: CommandOutcome) -> None:
        """An operator's flight command: the scenario pilot stops."""
        if outcome.operator and outcome.result == mavlink.MAV_RESULT_ACCEPTED \
                and self.pilot is not None:
            announce = self.pilot.take_over()
            if announce:
                self.say(mavlink.MAV_SEVERITY_INFO, announce)

    def _on_set_mode(self, msg: mavlink.MAVLink_message) -> None:
        """The old SET_MODE message, as DO_SET_MODE (no ACK is defined for it)."""
        custom = msg.custom_mode
        command = Command(mavlink.MAV_CMD_DO_SET_MODE,
                          (float(msg.base_mode), float((custom >> 16) & 0xFF),
                           float((custom >> 24) & 0xFF), 0.0, 0.0, 0.0, 0.0))
        outcome = self.commands.handle(command, self._current.schedule, self._current.index)
        if outcome.text:
            self.say(mavlink.MAV_SEVERITY_WARNING, outcome.text)
        self._operator(outcome)

    def _on_ping(self, msg: mavlink.MAVLink_message) -> None:
        """Answer a ping request (target 0) as PX4 does; MAVSDK measures latency with it."""
        if msg.target_system == 0 and msg.target_component == 0:
            self.send(self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                           msg.get_srcComponent()))

    def _on_timesync(self, msg: mavlink.MAVLink_message) -> None:
        """Answer a time-sync request (tc1 = 0) with our clock: simulated time, in ns."""
        if msg.tc1 == 0:
            self.send(self.mav.timesync_encode(max(1, round(self.source.time_s * 1e9)), msg.ts1))

    def _on_position_target(self, msg: mavlink.MAVLink_message) -> None:
        self.offboard.on_position_target(msg, self.source.time_s)

    def _on_attitude_target(self, msg: mavlink.MAVLink_message) -> None:
        self.offboard.on_attitude_target(msg, self.source.time_s)

    # --- running -------------------------------------------------------------------------
    def run(self, speed: float = 1.0, duration_s: float | None = None,
            stop: threading.Event | None = None,
            status: Callable[[str], None] | None = None) -> None:
        """Step until ``duration_s`` of simulated time, ``stop`` or Ctrl-C.

        ``speed``: simulated seconds per wall-clock second; ``math.inf`` steps as fast as
        the machine goes. Falling behind by more than half a second (a slow machine, a
        suspended process) drops the lost time instead of catching up in a burst.
        """
        if not speed > 0:
            raise ValueError(f"speed must be positive, got {speed!r}")
        source = self.source
        paced = math.isfinite(speed) and not source.externally_paced
        wall0 = time.monotonic()
        cpu0 = time.process_time()
        sim0 = source.time_s
        next_status = wall0 + 1.0
        if self._last_heartbeat == -math.inf:
            self.send_heartbeat()
        try:
            while not (stop is not None and stop.is_set()):
                if duration_s is not None and source.time_s >= duration_s - 1e-9:
                    break
                now = time.monotonic()
                if paced:
                    due = wall0 + (source.time_s + source.period_s - sim0) / speed
                    if now < due:
                        self.service_link(wait_s=min(due - now, 0.01))
                        continue
                    if now - due > 0.5:
                        wall0 += now - due
                        self.overruns += 1
                if not self.step() and not source.externally_paced:
                    self.service_link(wait_s=0.002)  # nothing to step on yet: do not spin
                # (an HIL source has already waited on its own link: a sample sent again
                # for a lost one must be answered at once, not after a wait on the others)
                if status is not None and now >= next_status:
                    next_status = now + 1.0
                    status(self.status_line())
        finally:
            self.run_wall_s += time.monotonic() - wall0
            self.run_cpu_s += time.process_time() - cpu0

    # --- reporting -----------------------------------------------------------------------
    def px4_mode(self) -> str:
        return px4_mode_name(custom_mode_of_nav(self.navigator.nav_state()))

    def status_line(self) -> str:
        c = self.source.controller
        x = c.estimate
        deg = 180.0 / math.pi
        line = (f"t={self.source.time_s:7.2f}s {self.px4_mode():13s} "
                f"{'ARMED' if c.armed else 'disarmed':8s} alt {-x[Z_POS]:6.2f} m  "
                f"roll {x[PHI] * deg:6.1f} pitch {x[THETA] * deg:6.1f} "
                f"yaw {x[PSI] * deg:6.1f} deg  batt {self.battery.voltage_v:4.1f} V")
        if self.store.count(0):
            line += f"  wp {self.navigator.progress.current}/{self.store.count(0)}"
        if self.rejected_unsigned:
            line += f"  rejected unsigned {self.rejected_unsigned}"
        return line

    def summary(self) -> dict:
        c = self.source.controller
        wall = self.run_wall_s
        sim = self.source.time_s
        nav = self.navigator
        return {
            "sim_time_s": round(sim, 6),
            "steps": self.steps,
            "armed": bool(c.armed),
            "mode": c.mode,
            "px4_mode": self.px4_mode(),
            "estimator_ready": bool(c.estimator.ready),
            "altitude_m": round(float(-c.estimate[Z_POS]), 4),
            "messages_sent": dict(sorted(self.messages_sent.items())),
            "messages_received": dict(sorted(self.messages_received.items())),
            "links": {link.name: {
                "connection": link.connection,
                "messages_sent": dict(sorted(link.messages_sent.items())),
                "messages_received": dict(sorted(link.messages_received.items())),
            } for link in self.links},
            "commands": dict(sorted(self.commands_received.items())),
            "command_results": dict(sorted(self.command_results.items())),
            "rejected_unsigned": self.rejected_unsigned,
            "rejected_by_type": dict(sorted(self.rejected_ids.items())),
            "bad_data": self.bad_data,
            "bad_messages": self.bad_messages,
            "param_sets": {"accepted": self.params.sets_accepted,
                           "refused": self.params.sets_refused},
            "setpoints": {"accepted": self.offboard.accepted, "ignored": self.offboard.ignored},
            "mission": {
                **{TYPE_NAMES[kind]: len(items) for kind, items in self.store.lists.items()},
                "uploads": sum(link.mission.uploads for link in self.links),
                "downloads": sum(link.mission.downloads for link in self.links),
                "current": nav.progress.current,
                "reached": nav.progress.reached,
            },
            "ftp": {"requests": sum(link.ftp.requests for link in self.links),
                    "naks": sum(link.ftp.naks for link in self.links)},
            "battery": {"voltage_v": round(self.battery.voltage_v, 3),
                        "remaining": round(self.battery.remaining, 4)},
            "events": list(c.events),
            "scenario_pilot": None if self.pilot is None else {
                "state": self.pilot.state, "manoeuvres_flown": self.pilot.flown},
            "wall_time_s": round(wall, 3),
            "realtime_factor": round(sim / wall, 3) if wall > 0 else None,
            "step_cost_ms": round(1e3 * self.step_time_s / self.steps, 4) if self.steps else None,
            "cpu_percent": round(100 * self.run_cpu_s / wall, 1) if wall > 0 else None,
            "overruns": self.overruns,
        }

    def close(self) -> None:
        self.source.close()
        for link in self.links:
            link.conn.close()


def controller_config(estimator: str, sensors: SensorConfig) -> FlightControllerConfig:
    """The controller of the simulated vehicle, told the site's magnetic declination.

    PX4 takes the declination from its world magnetic model at the GPS position; without it
    the heading estimate is magnetic, off true north (the simulator's yaw) by the declination
    (1 degree at Lisbon, WMM-2025).
    """
    field_ned = sensors.field_ned
    declination = math.atan2(field_ned[1], field_ned[0])
    base = LiveEstimatorConfig()
    estimators = replace(base, full=replace(base.full, declination_rad=declination),
                         seed=replace(base.seed, declination_rad=declination))
    return FlightControllerConfig(estimator=estimator, estimators=estimators)


def _warm_up(vehicle: SimulatedVehicle) -> None:
    """Fly a throwaway vehicle for half a simulated second, so that the numba kernels the
    estimators and controller need are loaded before the real one runs against the clock
    (the first estimator update otherwise takes about a second, and a paced run would start
    behind)."""
    vehicle.run(0.3)
    vehicle.controller.arm()
    vehicle.controller.takeoff()
    vehicle.run(0.2)


def build_simulation(settings: SimSettings) -> SimVehicleEndpoint:
    """The SITL vehicle of ``aliv sim`` on its link (raises LinkError, ValueError)."""
    pilot_config = PilotConfig.named(settings.scenario) if settings.scenario else None
    site = settings.endpoint.site
    # the barometer reads the pressure of the site's altitude, as HOME_POSITION says
    sensors = SensorConfig(site_altitude_m=site.alt_m)
    config = controller_config(settings.estimator, sensors)
    _warm_up(SimulatedVehicle(settings.airframe, sensors, settings.seed, config))
    if settings.hil is not None:
        source: VehicleSource = HilSource(
            settings.hil, FlightController(settings.airframe, config), settings.airframe,
            site, signing_key=settings.endpoint.signing_key)
    else:
        source = SimulatedSource(SimulatedVehicle(settings.airframe, sensors, settings.seed,
                                                  config))
    conns = []
    try:
        for connection in (settings.connect, settings.api):
            if connection is not None:
                conns.append(open_connection(connection, settings.endpoint.system_id,
                                             settings.endpoint.component_id))
    except Exception:
        for conn in conns:
            conn.close()
        source.close()
        raise
    pilot = (ScenarioPilot(source.controller, pilot_config) if pilot_config is not None
             else None)
    try:
        return SimVehicleEndpoint(conns[0], source, settings.endpoint, pilot,
                                  conns[1] if len(conns) > 1 else None,
                                  (settings.connect, settings.api or ""))
    except Exception:
        for conn in conns:
            conn.close()
        source.close()
        raise
