"""A PX4 conformance peer for ``aliv hil``: PX4's side of the simulator interface, in Python.

It does what PX4's own code does at its end of the simulator link, so that a test can drive
``aliv hil`` as PX4 SITL (or a HITL board) would, without PX4. Everything below follows
``PX4/PX4-Autopilot``, read for this module:

- SITL, ``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp`` and ``.hpp`` (commit
  002cb24e474f), the module PX4 SITL talks to a simulator through;
- HITL, ``src/modules/mavlink/streams/HIL_ACTUATOR_CONTROLS.hpp`` (commit 171b2508c5c2), the
  stream a real board sends its outputs on, and ``streams/HEARTBEAT.hpp`` (commit 086c93d4e0ce).

What PX4 does, and what the peer does after it (details on :class:`PX4Peer`):

Connecting (``SimulatorMavlink::run()``)
    TCP: PX4 is the *client*: ``PX4_INFO("Waiting for simulator to accept connection on TCP
    port %u", _port);`` then a loop of ``socket``, ``setsockopt(... TCP_NODELAY ...)``,
    ``ret = connect(_fd, ...)``; on failure ``::close(_fd); system_usleep(500);``. The peer
    retries every 0.5 ms the same way (``transport="tcp"``).
    UDP (``simulator_mavlink start -u PORT``): PX4 *binds* the port, ``PX4_INFO("Waiting for
    simulator to connect on UDP port %u", _port);`` and loops on ``recvfrom`` until ``len > 0``
    ("Once we receive something, we're most probably good and can carry on."). That first
    datagram is read into ``_buf`` and never parsed: the main loop reads the next one. Replies
    go to the last sender, ``sendto(_fd, ..., (struct sockaddr *)&_srcaddr, ...)`` in
    ``send_mavlink_message()``, and ``_srcaddr`` is rewritten by every ``recvfrom``. The peer
    does the same, dropping the first datagram too (``transport="udp-bind"``).
    ``transport="udp-out"`` is not in PX4: the peer sends first to a simulator that listens
    (``aliv hil udpin:``). A datagram sent before the simulator has its socket is lost, so
    in this mode the peer repeats its HEARTBEAT (and the request below) every
    ``heartbeat_repeat_s`` until the first HIL_SENSOR arrives, where PX4 sends it once.

On connect
    The sender thread: "Before starting, we ought to send a heartbeat to initiate the SITL
    simulator to start sending sensor data" then ``send_heartbeat()``: ``hb.autopilot = 12;``
    and ``hb.base_mode |= ... ? 128 : 0``, sent once (no periodic heartbeat in the module).
    The receive thread: ``request_hil_state_quaternion()``: ``cmd_long.command =
    MAV_CMD_SET_MESSAGE_INTERVAL; cmd_long.param1 = MAVLINK_MSG_ID_HIL_STATE_QUATERNION;
    cmd_long.param2 = 5e3;``. The peer sends the same two messages, as system 1 component 1
    (``_param_mav_sys_id``, ``_param_mav_comp_id`` at their defaults).

The clock (``handle_message_hil_sensor()``)
    "Assume imu with id 0 is the primary imu an base lockstep based on this." For ``imu.id ==
    0``: ``abstime_to_ts(&ts, imu.time_usec); px4_clock_settime(CLOCK_MONOTONIC, &ts);``. So
    PX4's whole clock is the simulator's ``time_usec``, with no check that it increases. The
    peer takes its clock the same way, and records the wall time from connecting to the
    first HIL_SENSOR, that sample's ``time_usec``, every repeat and every step back.

Controls (``send()``, ``send_controls()``, ``actuator_controls_from_outputs()``)
    The sender waits for its modules ("Wait for other modules, such as logger or ekf2",
    ``px4_lockstep_wait_for_components();``) and sends only ``if (_actuator_outputs.timestamp
    > 0)``: outputs stamped at clock 0 are never sent. The message is ``memset`` to 0;
    ``msg->time_usec = hrt_absolute_time();`` (the last HIL_SENSOR time in lockstep);
    ``if (armed) { ... msg->controls[i] = _actuator_outputs.output[i]; }``; ``msg->mode =
    mode_flag_custom; msg->mode |= (armed) ? mode_flag_armed : 0;`` (1, 128); ``msg->flags =
    0;`` and ``#if defined(ENABLE_LOCKSTEP_SCHEDULER) msg->flags |= 1;``. The peer sends none
    while its clock is 0 and none during ``init_s`` of simulated time from its first sample
    (the modules starting: the simulator must freewheel through it), then one per HIL_SENSOR
    (id 0), stamped with its clock, zeroed while disarmed, flags 1 (``lockstep_build=False``:
    0). A repeated sample moves no clock, so nothing new is computed and nothing is sent
    (PX4 publishes outputs only when its control chain ran).

HITL (``hitl=True``, a real board, ``MavlinkStreamHILActuatorControls::send()``)
    ``msg.time_usec = act.timestamp;`` (the board's own boot clock; the board stamps
    simulated sensors with ``hrt_absolute_time()`` and ignores their ``time_usec``);
    ``msg.mode = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;`` plus ``MAV_MODE_FLAG_STABILIZE_ENABLED``
    and the like from ``vehicle_control_mode``, ``MAV_MODE_FLAG_SAFETY_ARMED`` when armed and
    ``if (status.hil_state == vehicle_status_s::HIL_STATE_ON) { msg.mode |=
    MAV_MODE_FLAG_HIL_ENABLED; }``; ``flags`` is "[custom use of flag] depending on
    OutputFunction, if output function is motor type, set bit in bitfield" (``flags |= (1ULL
    << i)`` for a motor on output i+1: bits 0-3 for ALIV3, so bit 0 is set on a board that
    has no lockstep). The stream runs at 200 Hz (``configure_stream("HIL_ACTUATOR_CONTROLS",
    200.0f)`` in ``Mavlink::set_hil_enabled()``), so the peer sends at its own wall-clock pace,
    at most 200 Hz, whatever the simulator does. A board's mavlink module also sends HEARTBEAT
    at 1 Hz (``MavlinkStreamHeartbeat::send()``: ``MAV_AUTOPILOT_PX4``, base mode with
    ``MAV_MODE_FLAG_HIL_ENABLED``), and so does the peer. It asks for no HIL_STATE_QUATERNION
    (that request is SimulatorMavlink's, SITL only).

The brain
    PX4 on the ALIV3 runs the team's LQR. The peer runs aliv's own
    :class:`~analysis.control.flight_controller.FlightController`, fed from HIL_SENSOR
    (:func:`~groundstation.hil.messages.readings_from_hil_sensor`) and HIL_GPS
    (:func:`~groundstation.hil.messages.horizontal_from_hil_gps`), with the
    :class:`~groundstation.autopilot.scenario_pilot.ScenarioPilot` that ``aliv sim --hil``
    uses: after ``arm_after_s`` of its own clock it arms, takes off to 2.5 m, holds, and flies
    the scenario (``att-step-roll``: a 5 degree roll step 1 s in). On the simulated clock and
    fed every sample, it is deterministic.

The truth
    Every HIL_STATE_QUATERNION (what ``request_hil_state_quaternion()`` asks for, the ground
    truth ``handle_message_hil_state_quaternion()`` publishes) is kept with its ``time_usec``,
    so that a test judges the flight from the simulator's truth and counts the rate.

It runs in a thread (:meth:`PX4Peer.start`, :meth:`PX4Peer.stop`, :meth:`PX4Peer.join`).
Every wait has a timeout, and a timeout is an error (:class:`PeerError`, kept in
``record.error`` and raised by :meth:`PX4Peer.join`), never a measurement.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np

from analysis.control.flight_controller import FlightController, HorizontalState
from analysis.model.airframe import ALIV3, Airframe
from analysis.model.frames import quaternion_to_euler
from analysis.model.sensors import SensorConfig
from analysis.model.simulated_airframe import SensorReadings, SimulatedAirframe
from analysis.simulation.scenarios import SCENARIOS
from flightdata.mavlink.dialect import mavlink
from groundstation.autopilot.endpoint import controller_config
from groundstation.autopilot.scenario_pilot import PilotConfig, ScenarioPilot
from groundstation.hil.messages import (
    Home,
    horizontal_from_hil_gps,
    pwm_to_controls,
    readings_from_hil_sensor,
)

MODE_FLAG_CUSTOM = 1  # SimulatorMavlink.cpp: const unsigned mode_flag_custom = 1;
MODE_FLAG_ARMED = 128  # const unsigned mode_flag_armed = 128;
MODE_FLAG_HIL = mavlink.MAV_MODE_FLAG_HIL_ENABLED  # 32, HITL only
LOCKSTEP_FLAG = 1  # msg->flags |= 1 with ENABLE_LOCKSTEP_SCHEDULER
PX4_AUTOPILOT = 12  # hb.autopilot = 12 (MAV_AUTOPILOT_PX4)
STATE_MESSAGE_ID = 115  # MAVLINK_MSG_ID_HIL_STATE_QUATERNION
STATE_INTERVAL_US = 5000.0  # cmd_long.param2 = 5e3
TCP_RETRY_S = 500e-6  # system_usleep(500) between connect() tries
HITL_CONTROLS_HZ = 200.0  # configure_stream("HIL_ACTUATOR_CONTROLS", 200.0f)
HITL_HEARTBEAT_S = 1.0
PX4_SYSID = 1  # MAV_SYS_ID default
PX4_COMPID = 1  # MAV_COMP_ID default
TRANSPORTS = ("tcp", "udp-bind", "udp-out")
_POLL_S = 0.05  # how long one receive waits before the loop looks at its clocks again


class PeerError(Exception):
    """The peer could not do what PX4 would (a timeout, a link error): the test fails."""


class _PlantClosed(Exception):
    """The simulator hung up the TCP connection (not an error of the peer's)."""


@dataclass(frozen=True)
class PeerConfig:
    port: int
    transport: str = "tcp"  # "tcp" (PX4 SITL's -c), "udp-bind" (PX4's -u), "udp-out"
    host: str = "127.0.0.1"
    hitl: bool = False  # a real board (HIL_ACTUATOR_CONTROLS stream), not SITL
    lockstep_build: bool = True  # SITL built with ENABLE_LOCKSTEP_SCHEDULER: flags = 1
    #: simulated seconds from the first HIL_SENSOR before PX4's modules are up and the
    #: sender starts (px4_lockstep_wait_for_components): the simulator freewheels meanwhile
    init_s: float = 0.5
    #: seconds of the brain's clock before the pilot may arm: PX4's pre-arm wait is not in
    #: the files read (docs/px4-simulator-interface.md, open question 5), so it is a
    #: parameter; in lockstep it also keeps arming clear of the freewheel-to-lockstep switch
    arm_after_s: float = 1.0
    scenario: str | None = "att-step-roll"  # what the pilot flies; None: stay disarmed
    #: hang up (close the link) once the clock reaches this many seconds: a board restart
    hang_up_at_s: float | None = None
    connect_timeout_s: float = 60.0  # TCP accepted, or (udp-bind) the first datagram
    first_sensor_timeout_s: float = 60.0  # from connecting to the first HIL_SENSOR
    silence_timeout_s: float = 20.0  # nothing received this long: the simulator is stuck
    tcp_retry_s: float = TCP_RETRY_S
    heartbeat_repeat_s: float = 0.5  # udp-out only, until the first HIL_SENSOR
    airframe: Airframe = ALIV3
    home: Home = field(default_factory=Home)

    def __post_init__(self) -> None:
        if self.transport not in TRANSPORTS:
            raise ValueError(f"transport: one of {TRANSPORTS}, got {self.transport!r}")


@dataclass
class Truth:
    """The simulator's HIL_STATE_QUATERNION as arrays: attitude in degrees, position in
    metres from the first state received (altitude up)."""

    t_s: np.ndarray
    roll_deg: np.ndarray
    pitch_deg: np.ndarray
    yaw_deg: np.ndarray
    altitude_m: np.ndarray
    north_m: np.ndarray
    east_m: np.ndarray


@dataclass
class PeerRecord:
    """What the peer saw and did, for the tests to judge."""

    connected_at: float | None = None  # wall (monotonic) when the link was up
    startup_s: float | None = None  # wall s from connecting to the first HIL_SENSOR
    first_sensor_usec: int | None = None
    clock_usec: int = 0
    sensors: int = 0  # HIL_SENSOR id 0
    other_ids: int = 0  # HIL_SENSOR of other instances (no clock)
    zero_clock: int = 0  # HIL_SENSOR (id 0) at time_usec 0: the clock stays 0, nothing is sent
    repeats: list[int] = field(default_factory=list)  # time_usec sent again
    backwards: list[tuple[int, int]] = field(default_factory=list)  # (before, after)
    deltas: Counter[int] = field(default_factory=Counter)  # clock increments, us
    #: (time_usec, clock_usec when sent, mode, flags) of every HIL_ACTUATOR_CONTROLS
    controls: list[tuple[int, int, int, int]] = field(default_factory=list)
    controls_before_first_sensor: int = 0
    #: (time_usec, w, x, y, z, lat, lon, alt, vx, vy, vz) of every HIL_STATE_QUATERNION
    states: list[tuple[float, ...]] = field(default_factory=list)
    acks: list[tuple[int, int]] = field(default_factory=list)  # COMMAND_ACK (command, result)
    heartbeats: Counter[tuple[int, int]] = field(default_factory=Counter)  # (type, autopilot)
    heartbeats_sent: int = 0
    gps: int = 0
    received: Counter[str] = field(default_factory=Counter)
    #: (brain clock s, what the pilot or the controller said)
    announcements: list[tuple[float, str]] = field(default_factory=list)
    armed_at_s: float | None = None
    ended_because: str = ""
    error: str | None = None

    def truth(self) -> Truth:
        if not self.states:
            raise PeerError("no HIL_STATE_QUATERNION was received")
        s = np.array(self.states, dtype=float)
        euler = np.degrees(quaternion_to_euler(s[:, 1:5]))
        home = Home(s[0, 5] / 1e7, s[0, 6] / 1e7, s[0, 7] / 1e3)
        north, east, down = np.array([home.to_ned(int(a), int(b), int(c))
                                      for a, b, c in s[:, 5:8]]).T
        return Truth(s[:, 0] * 1e-6, euler[:, 0], euler[:, 1], euler[:, 2], -down, north, east)

    def state_rate_hz(self) -> float:
        """HIL_STATE_QUATERNION per simulated second (of their own time stamps)."""
        if len(self.states) < 2:
            return 0.0
        span_s = (self.states[-1][0] - self.states[0][0]) * 1e-6
        return (len(self.states) - 1) / span_s if span_s > 0 else math.inf

    def manoeuvre_started_s(self, name: str) -> float | None:
        """The brain's clock when the pilot began ``name`` (its reference starts there)."""
        said = f"scenario pilot: {name}"
        return next((t for t, text in self.announcements if text == said), None)

    def first_step_s(self, name: str) -> float | None:
        """When the first step of scenario ``name`` came into the brain's reference."""
        started = self.manoeuvre_started_s(name)
        return None if started is None else started + SCENARIOS[name].steps[0].time_s


class _Wire:
    """The file pymavlink's encoder writes to: the peer's socket (TCP, or UDP to the
    address replies go to)."""

    def __init__(self, peer: PX4Peer) -> None:
        self.peer = peer

    def write(self, data: bytes) -> None:
        self.peer._write(data)


class Brain:
    """aliv's flight controller and scenario pilot, stepped once per IMU sample."""

    def __init__(self, airframe: Airframe, home: Home, scenario: str | None,
                 arm_after_s: float) -> None:
        # as ``aliv sim --hil`` builds it: the site's barometer altitude and declination
        config = controller_config("full", SensorConfig(site_altitude_m=home.alt_m))
        self.controller = FlightController(airframe, config)
        self.pilot = (ScenarioPilot(self.controller, PilotConfig.named(scenario))
                      if scenario is not None else None)
        self.home = home
        self.arm_after_s = arm_after_s
        self.horizontal = HorizontalState()
        self.started_s: float | None = None
        self.said: list[tuple[float, str]] = []

    def on_gps(self, msg: mavlink.MAVLink_hil_gps_message) -> None:
        self.horizontal = horizontal_from_hil_gps(msg, self.home)

    def step(self, readings: SensorReadings) -> np.ndarray:
        if self.started_s is None:
            self.started_s = readings.time_s
        c = self.controller
        # the pilot acts before the step, on the last sample's time, as the endpoint does
        if (self.pilot is not None and self.pilot.active
                and readings.time_s - self.started_s >= self.arm_after_s):
            said = self.pilot.update(c.time_s)
            if said:
                self.said.append((c.time_s, said))
        return c.update(readings, self.horizontal)


_warmed = threading.Event()  # once per process: the kernels are the same for any airframe


def warm_up(airframe: Airframe = ALIV3) -> None:
    """Fly a throwaway brain on a simulated plant once per process, so that the numba
    kernels are loaded before a run: the first estimator update otherwise takes about a
    second, which a simulator would see as a board that stalls."""
    if _warmed.is_set():
        return
    body = SimulatedAirframe(airframe, SensorConfig(), seed=0)
    brain = Brain(airframe, Home(), "att-step-roll", arm_after_s=0.0)
    pwm = brain.controller.pwm_us
    for _ in range(200):
        pwm = brain.step(body.advance(pwm))
    _warmed.set()


def motor_bitmap(airframe: Airframe) -> int:
    """HITL ``flags``: bit i set when output i+1's function is a motor (HIL_ACT_FUNCn in
    Motor1..MotorMax): ALIV3's outputs 1-4 are its motors."""
    return sum(1 << i for i, name in enumerate(airframe.output_mapping) if name.startswith("m"))


class PX4Peer:
    """PX4's end of the simulator link (SITL, or a HITL board with ``hitl=True``).

    SITL follows ``SimulatorMavlink::run()`` (connect), ``send()`` and ``send_heartbeat()``,
    ``request_hil_state_quaternion()``, ``handle_message_hil_sensor()`` (the clock:
    ``px4_clock_settime(CLOCK_MONOTONIC, &ts)`` from ``imu.time_usec``, id 0 only),
    ``send_controls()`` (``if (_actuator_outputs.timestamp > 0)``) and
    ``actuator_controls_from_outputs()`` (``memset``, controls copied only ``if (armed)``,
    ``mode = 1 | 128``, ``flags |= 1`` with the lockstep scheduler). HITL follows
    ``MavlinkStreamHILActuatorControls::send()``: ``time_usec = act.timestamp`` (the board's
    clock), ``MAV_MODE_FLAG_HIL_ENABLED`` in ``mode``, the motor bitmap in ``flags``, at most
    200 Hz of wall time; and ``MavlinkStreamHeartbeat`` at 1 Hz.

    ``record`` is filled as it goes; read it after :meth:`join`.
    """

    def __init__(self, config: PeerConfig) -> None:
        self.config = config
        self.record = PeerRecord()
        warm_up(config.airframe)
        self.brain = Brain(config.airframe, config.home, config.scenario,
                           config.arm_after_s)
        self._mav = mavlink.MAVLink(_Wire(self), srcSystem=PX4_SYSID, srcComponent=PX4_COMPID)
        self._mav.robust_parsing = True
        self._sock: socket.socket | None = None
        self._reply_to: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._boot = time.monotonic()  # the board's hrt clock starts here (HITL)
        self._last_heartbeat = -math.inf
        self._next_controls = 0.0
        self._outputs_new = False  # HITL: the brain stepped since the last controls

    # --- running ---------------------------------------------------------------------
    def start(self) -> PX4Peer:
        name = f"px4-peer-{self.config.transport}-{self.config.port}"
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def join(self, timeout_s: float = 30.0) -> PeerRecord:
        """Wait for the thread to end (after :meth:`stop`, a hang-up, or an error); raise
        :class:`PeerError` if it does not end in time or ended on an error."""
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                self.stop()
                raise PeerError(f"the peer did not stop within {timeout_s:g} s")
        if self.record.error is not None:
            raise PeerError(self.record.error)
        return self.record

    def _run(self) -> None:
        try:
            self._connect()
            self._announce()
            self._loop()
        except _PlantClosed:
            self.record.ended_because = "the simulator closed the connection"
        except Exception as exc:  # kept for join(): a thread's exception is otherwise lost
            self.record.error = f"{type(exc).__name__}: {exc}"
            self.record.ended_because = "error"
        finally:
            self._close()

    # --- the link ----------------------------------------------------------------------
    def _connect(self) -> None:
        cfg = self.config
        deadline = time.monotonic() + cfg.connect_timeout_s
        if cfg.transport == "tcp":
            self._sock = self._tcp_connect(deadline)
        elif cfg.transport == "udp-bind":
            self._sock = self._udp_bind(deadline)
        else:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._reply_to = (cfg.host, cfg.port)
            self._sock = sock
        self.record.connected_at = time.monotonic()

    def _tcp_connect(self, deadline: float) -> socket.socket:
        """``while (true) { _fd = socket(...); setsockopt(... TCP_NODELAY ...); ret =
        connect(...); if (ret == 0) break; else { ::close(_fd); system_usleep(500); } }``"""
        cfg = self.config
        while True:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                sock.connect((cfg.host, cfg.port))
                return sock
            except OSError:
                sock.close()
            if self._stop.is_set():
                raise PeerError("stopped before the simulator accepted the connection")
            if time.monotonic() > deadline:
                raise PeerError(f"the simulator did not accept a TCP connection on "
                                f"{cfg.host}:{cfg.port} within {cfg.connect_timeout_s:g} s")
            time.sleep(cfg.tcp_retry_s)

    def _udp_bind(self, deadline: float) -> socket.socket:
        """Bind, then ``recvfrom`` until ``len > 0``; that datagram is not parsed."""
        cfg = self.config
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((cfg.host, cfg.port))
        while True:
            ready, _, _ = select.select([sock], [], [], _POLL_S)
            if ready:
                data, self._reply_to = sock.recvfrom(65536)
                if data:
                    return sock
            if self._stop.is_set():
                sock.close()
                raise PeerError("stopped before the simulator sent anything")
            if time.monotonic() > deadline:
                sock.close()
                raise PeerError(f"nothing from the simulator on UDP {cfg.host}:{cfg.port} "
                                f"within {cfg.connect_timeout_s:g} s")

    def _write(self, data: bytes) -> None:
        sock = self._sock
        if sock is None:
            raise PeerError("send before the link is up")
        try:
            if self.config.transport == "tcp":
                sock.sendall(data)
            else:
                sock.sendto(data, self._reply_to)
        except (BrokenPipeError, ConnectionResetError) as exc:
            raise _PlantClosed() from exc
        except ConnectionRefusedError:
            pass  # UDP: an ICMP "port unreachable" from an earlier datagram; UDP loses it

    def _receive(self, timeout_s: float) -> bytes | None:
        """One chunk (a datagram, or what TCP had), b"" at nothing; raise at TCP EOF."""
        sock = self._sock
        ready, _, _ = select.select([sock], [], [], max(timeout_s, 0.0))
        if not ready:
            return b""
        try:
            if self.config.transport == "tcp":
                data = sock.recv(65536)
                if not data:
                    raise _PlantClosed()
                return data
            data, source = sock.recvfrom(65536)
        except ConnectionResetError as exc:
            raise _PlantClosed() from exc
        except ConnectionRefusedError:
            return b""  # UDP, the simulator not listening yet
        if self.config.transport == "udp-bind":
            self._reply_to = source  # recvfrom(..., &_srcaddr, ...) on every datagram
        return data

    def _close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    # --- what PX4 sends ----------------------------------------------------------------
    def _announce(self) -> None:
        """SITL: one HEARTBEAT (``send_heartbeat()``), then the ground-truth request
        (``request_hil_state_quaternion()``). HITL: the 1 Hz heartbeat starts."""
        if self.config.hitl:
            self._heartbeat()
            return
        self._heartbeat()
        self._mav.send(mavlink.MAVLink_command_long_message(
            0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, STATE_MESSAGE_ID,
            STATE_INTERVAL_US, 0, 0, 0, 0, 0))

    def _heartbeat(self) -> None:
        armed = self.brain.controller.armed
        if self.config.hitl:  # MavlinkStreamHeartbeat: the board's mavlink module
            base = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MODE_FLAG_HIL
                    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | (MODE_FLAG_ARMED if armed else 0))
            status = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
            msg = mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, PX4_AUTOPILOT, base, 0, status, 3)
        else:  # send_heartbeat(): hb = {} with autopilot 12 and the armed bit
            msg = mavlink.MAVLink_heartbeat_message(0, PX4_AUTOPILOT,
                                                    MODE_FLAG_ARMED if armed else 0, 0, 0, 3)
        self._mav.send(msg)
        self.record.heartbeats_sent += 1
        self._last_heartbeat = time.monotonic()

    def _send_controls(self, pwm: np.ndarray) -> None:
        r = self.record
        if r.first_sensor_usec is None:  # cannot happen by construction; counted to show it
            r.controls_before_first_sensor += 1
        c = self.brain.controller
        armed = c.armed
        # memset to 0, outputs copied only if armed (SITL); a disarmed PWMSim channel sits at
        # its disarmed value, which it maps to 0 (HITL): all zero either way
        controls = pwm_to_controls(pwm, self.config.airframe) if armed else [0.0] * 16
        if self.config.hitl:
            time_usec = self._board_usec()
            mode = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MODE_FLAG_HIL
                    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
                    | (MODE_FLAG_ARMED if armed else 0)
                    | (mavlink.MAV_MODE_FLAG_AUTO_ENABLED if c.mode != "ready" else 0))
            flags = motor_bitmap(self.config.airframe)
        else:
            time_usec = r.clock_usec  # hrt_absolute_time(): the last HIL_SENSOR time
            mode = MODE_FLAG_CUSTOM | (MODE_FLAG_ARMED if armed else 0)
            flags = LOCKSTEP_FLAG if self.config.lockstep_build else 0
        self._mav.send(mavlink.MAVLink_hil_actuator_controls_message(
            time_usec, controls, mode, flags))
        r.controls.append((time_usec, r.clock_usec, mode, flags))

    def _board_usec(self) -> int:
        return max(1, round((time.monotonic() - self._boot) * 1e6))

    # --- the loop ----------------------------------------------------------------------
    def _loop(self) -> None:
        cfg = self.config
        r = self.record
        last_rx = time.monotonic()
        while not self._stop.is_set():
            wait = _POLL_S
            if cfg.hitl and self._outputs_new:  # wake for the next controls that are due
                wait = min(wait, self._next_controls - time.monotonic())
            data = self._receive(wait)
            now = time.monotonic()
            if data:
                last_rx = now
                for msg in self._mav.parse_buffer(data) or ():
                    self._handle(msg)
                    if self._hang_up_due():
                        r.ended_because = "hung up"
                        return
            if r.first_sensor_usec is None:
                if now - r.connected_at > cfg.first_sensor_timeout_s:
                    raise PeerError(f"no HIL_SENSOR within {cfg.first_sensor_timeout_s:g} s "
                                    "of connecting")
                if (cfg.transport == "udp-out"
                        and now - self._last_heartbeat >= cfg.heartbeat_repeat_s):
                    self._announce()  # the simulator may not have been listening
            if now - last_rx > cfg.silence_timeout_s:
                raise PeerError(f"nothing from the simulator for {cfg.silence_timeout_s:g} s "
                                f"(clock at {r.clock_usec} us)")
            if cfg.hitl:
                self._hitl_pace(now)
        r.ended_because = "stopped"

    def _hang_up_due(self) -> bool:
        at = self.config.hang_up_at_s
        return at is not None and self.record.clock_usec >= at * 1e6

    def _hitl_pace(self, now: float) -> None:
        if now >= self._next_controls and self._outputs_new:
            self._send_controls(self.brain.controller.pwm_us)
            self._outputs_new = False
            period = 1.0 / HITL_CONTROLS_HZ
            # a late board does not catch up in a burst: the stream sends the latest outputs
            self._next_controls = max(self._next_controls + period, now)
        if now - self._last_heartbeat >= HITL_HEARTBEAT_S:
            self._heartbeat()

    def _handle(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        r = self.record
        r.received[kind] += 1
        if kind == "HIL_SENSOR":
            self._on_sensor(msg)
        elif kind == "HIL_GPS":
            r.gps += 1
            self.brain.on_gps(msg)
        elif kind == "HIL_STATE_QUATERNION":
            r.states.append((msg.time_usec, *msg.attitude_quaternion, msg.lat, msg.lon,
                             msg.alt, msg.vx, msg.vy, msg.vz))
        elif kind == "COMMAND_ACK":
            r.acks.append((msg.command, msg.result))
        elif kind == "HEARTBEAT":
            r.heartbeats[(msg.type, msg.autopilot)] += 1

    def _on_sensor(self, msg: mavlink.MAVLink_hil_sensor_message) -> None:
        r = self.record
        if msg.id != 0:  # instances 1 and 2 feed other sensors and move no clock
            r.other_ids += 1
            return
        t = int(msg.time_usec)
        new_time = self._note_time(t)
        r.sensors += 1
        if self.config.hitl:  # a board takes every sample, whatever its time_usec says
            self._hitl_sensor(msg)
            return
        if not new_time:
            return  # the same time again (no timed wait ends), or back (the filters cannot)
        if t == 0:
            return  # if (_actuator_outputs.timestamp > 0): nothing to send at clock 0
        if t - r.first_sensor_usec < self.config.init_s * 1e6:
            return  # px4_lockstep_wait_for_components(): the modules are still starting
        self._send_controls(self._think(readings_from_hil_sensor(msg)))

    def _note_time(self, t: int) -> bool:
        """Take ``time_usec`` as the clock (``px4_clock_settime()`` takes it as it comes,
        even backwards) and record how it moved; True when it went forward (or is the
        first)."""
        r = self.record
        if t == 0:
            r.zero_clock += 1  # PX4's clock stays 0: outputs stamped 0 are never sent
        forward = True
        if r.first_sensor_usec is None:
            r.first_sensor_usec = t
            r.startup_s = time.monotonic() - r.connected_at
        elif t == r.clock_usec:
            r.repeats.append(t)
            forward = False
        elif t < r.clock_usec:
            r.backwards.append((r.clock_usec, t))
            forward = False
        else:
            r.deltas[t - r.clock_usec] += 1
        r.clock_usec = t
        return forward

    def _hitl_sensor(self, msg: mavlink.MAVLink_hil_sensor_message) -> None:
        # the board stamps the sample with its own clock (hrt_absolute_time()), not time_usec
        readings = replace(readings_from_hil_sensor(msg), time_s=self._board_usec() * 1e-6)
        self._think(readings)
        self._outputs_new = True

    def _think(self, readings: SensorReadings) -> np.ndarray:
        brain = self.brain
        was_armed = brain.controller.armed
        pwm = brain.step(readings)
        r = self.record
        if brain.controller.armed and not was_armed and r.armed_at_s is None:
            r.armed_at_s = brain.controller.time_s
        if brain.said:
            r.announcements.extend(brain.said)
            brain.said.clear()
        return pwm
