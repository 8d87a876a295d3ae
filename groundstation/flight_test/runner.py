"""The flight test's sequence: find the vehicle, confirm, arm, take off, hover, fly the
manoeuvre, stop, land, disarm, and the figures.

Every phase waits in the vehicle's own time (:class:`~groundstation.flight_test.vehicle.
VehicleWatch`), so the test flies the same against PX4 SITL in lockstep at any pace and against
a real vehicle. A phase that cannot go on ends the test with :class:`FlightTestAborted`, whose
text is the one line the user reads:

- a refused command (arming above all: PX4's own reason, its last warning, is quoted);
- a failsafe: PX4 announcing one, or leaving the mode the test put it in;
- the vehicle disarming in the air, or its link or its clock going silent.

An aborted test that was airborne tells the vehicle to land (MAV_CMD_NAV_LAND, repeated, not
waited for). PX4's commands are in :mod:`.commands`, the setpoints in :mod:`.offboard`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flightdata.mavlink.dialect import mavlink, px4_custom_mode, px4_mode_name
from flightdata.telemetry import CAPACITY_BY_TOPIC, TelemetryConfig
from groundstation.flight_test import commands
from groundstation.flight_test.commands import PX4_HOLD, PX4_OFFBOARD, CommandFailed
from groundstation.flight_test.figures import (
    SETTLING_BAND,
    Start,
    Telemetry,
    hold_figures,
    step_figures,
    yaw_figures,
)
from groundstation.flight_test.manoeuvres import Guidance, Manoeuvre
from groundstation.flight_test.offboard import (
    SETPOINT_PERIOD_S,
    SETPOINT_WALL_PERIOD_S,
    AltitudeHold,
    AttitudeSetpoint,
    PositionSetpoint,
    Setpoint,
)
from groundstation.flight_test.vehicle import VehicleMessage, VehicleWatch
from groundstation.link.connection import LinkConfig
from groundstation.link.protocol import LinkError
from groundstation.parameters.fetch import ParamFetchConfig
from groundstation.station import GroundStation, RecorderLike, StationConfig

#: rows kept per topic: a test of a few minutes at PX4's onboard rates (ATTITUDE 100 Hz)
HISTORY_ROWS = 2 ** 16
FLIGHT_TOPICS = ("attitude", "local_position", "attitude_setpoint", "actuator_outputs",
                 "status")
#: the figures of :func:`hold_figures` that mean something whatever the manoeuvre
TILT_FIGURES = ("max_abs_roll_deg", "max_abs_pitch_deg", "stable")
#: a clock that has not moved while the vehicle was heard within this: a stopped clock,
#: not a lost link (which the silence says)
CLOCK_HEARD_S = 1.5
#: the shortest wait, in wall seconds, for what the vehicle reports in its heartbeat
MIN_WAIT_WALL_S = 3.0
#: a mode change of PX4's own is taken as one once it has lasted this long (vehicle time):
#: the heartbeat that follows a mode command may still carry the old mode
MODE_GRACE_S = 1.0


class FlightTestAborted(Exception):
    """The test could not go on; the text says why, in one line."""


@dataclass(frozen=True)
class FlightTestConfig:
    connection: str
    manoeuvre: Manoeuvre
    #: the test altitude above the take-off point, m
    altitude_m: float = 2.5
    sysid: int | None = None
    signing_key: bytes | None = None
    #: wall seconds to hear the vehicle at all, and silence that is a lost link
    connect_timeout_s: float = 30.0
    link_timeout_s: float = 5.0
    #: vehicle seconds for each phase
    ready_timeout_s: float = 120.0
    takeoff_timeout_s: float = 40.0
    settle_s: float = 5.0
    settle_timeout_s: float = 30.0
    after_s: float = 3.0
    land_timeout_s: float = 90.0
    #: the hover before the manoeuvre is settled within these
    settle_height_m: float = 0.15
    settle_speed_m_s: float = 0.2


@dataclass
class Phase:
    name: str
    t_boot_start_s: float
    t_boot_end_s: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "t_boot_start_s": _r(self.t_boot_start_s),
                "t_boot_end_s": _r(self.t_boot_end_s)}


@dataclass
class FlightTestResult:
    manoeuvre: Manoeuvre
    config: FlightTestConfig
    completed: bool = False
    stopped_because: str | None = None
    sysid: int | None = None
    autopilot: int | None = None
    phases: list[Phase] = field(default_factory=list)
    start: Start | None = None
    hover_thrust: float | None = None
    figures: dict[str, Any] = field(default_factory=dict)
    signals: dict[str, Any] = field(default_factory=dict)
    messages: list[VehicleMessage] = field(default_factory=list)
    parameters: dict[str, float] = field(default_factory=dict)
    recording: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        m = self.manoeuvre
        window = None
        if self.start is not None:
            window = {"t_boot_start_s": _r(self.start.t_boot_s),
                      "t_boot_end_s": _r(self.start.t_boot_s + m.duration_s)}
        return {
            "scenario": m.name,
            "description": m.description,
            "guidance": str(m.guidance),
            "aliv_scenario": m.scenario,
            "connection": self.config.connection,
            "sysid": self.sysid,
            "completed": self.completed,
            "stopped_because": self.stopped_because,
            "altitude_m": self.config.altitude_m,
            "duration_s": m.duration_s,
            "settling_band_pct": SETTLING_BAND * 100,
            "window": window,
            "start": None if self.start is None else {
                "x": _r(self.start.x), "y": _r(self.start.y), "z": _r(self.start.z),
                "yaw_deg": _r(math.degrees(self.start.yaw))},
            "hover_thrust": _r(self.hover_thrust),
            "signals": self.signals,
            "figures": self.figures,
            "parameters": self.parameters,
            "phases": [p.as_dict() for p in self.phases],
            "vehicle_messages": [msg.as_dict() for msg in self.messages],
            "recording": self.recording,
        }


def _r(value: float | None, digits: int = 6) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), digits)


class FlightTestSession:
    """The ground station, the watch on the vehicle, the setpoint stream and the waits."""

    def __init__(self, config: FlightTestConfig, recorder: RecorderLike | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.config = config
        self.log = log or (lambda _line: None)
        capacities = dict(CAPACITY_BY_TOPIC)
        capacities.update({name: HISTORY_ROWS for name in FLIGHT_TOPICS})
        station_config = StationConfig(
            link=LinkConfig(config.connection, signing_key=config.signing_key),
            telemetry=TelemetryConfig(capacity_by_topic=capacities),
            ground_estimate=None, params=ParamFetchConfig(enabled=False))
        self.station = GroundStation(station_config, recorder=recorder)
        self.watch = VehicleWatch(sysid=config.sysid, on_message=self._vehicle_said)
        self.station.message_hooks.append(self.watch)
        self.setpoint: Callable[[], Setpoint] | None = None
        self._sent_clock_s = -math.inf
        self._sent_wall_s = -math.inf
        #: the mode the test has put the vehicle in: leaving it is a failsafe
        self.expected_mode: int | None = None
        self._mode_off_since_s: float | None = None
        self.airborne = False
        self._clock_seen_s = math.nan
        self._clock_moved_wall_s = time.monotonic()

    # --- what commands.Session needs ----------------------------------------------------
    @property
    def sysid(self) -> int:
        assert self.watch.sysid is not None
        return self.watch.sysid

    @property
    def compid(self) -> int:
        assert self.watch.compid is not None
        return self.watch.compid

    def wall(self) -> float:
        return time.monotonic()

    def send(self, msg: mavlink.MAVLink_message) -> None:
        link = self.station.link
        if link is not None and not link.closed:
            link.send(msg)

    def acks_since(self, command: int, wall_s: float) -> int | None:
        ack = self.watch.acks.get(command)
        return ack.result if ack is not None and ack.wall_s >= wall_s else None

    def pump(self) -> None:
        """One round: read and decode, keep the setpoints coming, check the vehicle."""
        self.station.poll(0.005)
        watch = self.watch
        if not watch.heard:
            return
        now = self.wall()
        if watch.silent_for_s() > self.config.link_timeout_s:
            raise FlightTestAborted(f"lost the link to the vehicle: nothing heard for "
                                    f"{watch.silent_for_s():.1f} s")
        clock = watch.clock_s
        if clock != self._clock_seen_s:
            self._clock_seen_s, self._clock_moved_wall_s = clock, now
        elif now - self._clock_moved_wall_s > self.config.link_timeout_s and \
                watch.silent_for_s() < CLOCK_HEARD_S:
            # still talking, but its time does not move: a simulator that stopped
            raise FlightTestAborted(f"the vehicle's clock stopped at {clock:.2f} s (its "
                                    "simulator stopped?)")
        if self.setpoint is not None and math.isfinite(clock) and (
                clock >= self._sent_clock_s + SETPOINT_PERIOD_S
                or now >= self._sent_wall_s + SETPOINT_WALL_PERIOD_S):
            self.send(self.setpoint().message(clock, self.sysid, self.compid))
            self._sent_clock_s, self._sent_wall_s = clock, now
        self._check_vehicle()

    def _check_vehicle(self) -> None:
        watch = self.watch
        if self.airborne and not watch.armed:
            raise FlightTestAborted("the vehicle disarmed in the air"
                                    + _quoted(watch.last_warning(watch.clock_s - 5.0)))
        if self.expected_mode is None or watch.custom_mode is None:
            return
        if watch.custom_mode == self.expected_mode:
            self._mode_off_since_s = None
            return
        if self._mode_off_since_s is None:
            self._mode_off_since_s = watch.clock_s
        elif watch.clock_s - self._mode_off_since_s >= MODE_GRACE_S:
            raise FlightTestAborted(
                f"failsafe: PX4 left {px4_mode_name(self.expected_mode)} for {watch.mode}"
                + _quoted(watch.last_warning(self._mode_off_since_s - 2.0)))

    def _vehicle_said(self, message: VehicleMessage) -> None:
        if message.severity in ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING"):
            self.log(f"vehicle: {message.text}")
        if self.airborne and "failsafe" in message.text.lower():
            raise FlightTestAborted(f"failsafe: PX4 said \"{message.text}\"")

    # --- waits ---------------------------------------------------------------------------
    def wait_until(self, done: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Pump until ``done()``; ``timeout_s`` of the vehicle's time, else aborted (and never
        before :data:`MIN_WAIT_WALL_S` of the wall clock: a simulated vehicle may send its
        heartbeat on the wall clock while its time runs faster)."""
        started = self.watch.clock_s
        wall_started = self.wall()
        while not done():
            self.pump()
            now = self.watch.clock_s
            if not math.isfinite(started):
                started = now
            elif now - started > timeout_s and self.wall() - wall_started > MIN_WAIT_WALL_S:
                raise FlightTestAborted(f"{what}: not within {timeout_s:g} s of the vehicle's "
                                        "time" + _quoted(self.watch.last_warning(started)))

    def wait_for(self, seconds: float) -> None:
        """Pump for ``seconds`` of the vehicle's time."""
        until = self.watch.clock_s + seconds
        while not self.watch.clock_s >= until:
            self.pump()

    def read_parameter(self, name: str, timeout_s: float = 2.0) -> float | None:
        """One parameter (PARAM_REQUEST_READ), or None when the vehicle does not answer."""
        self.watch.parameters.pop(name, None)
        for _ in range(2):
            self.send(mavlink.MAVLink_param_request_read_message(
                self.sysid, self.compid, name.encode("ascii"), -1))
            deadline = self.wall() + timeout_s / 2
            while self.wall() < deadline:
                self.pump()
                if name in self.watch.parameters:
                    return self.watch.parameters[name]
        return None

    def close(self) -> None:
        self.station.close()


def _quoted(text: str | None) -> str:
    return f" (PX4: \"{text}\")" if text else ""


class FlightTest:
    """One flight test (see the module doc); :meth:`run` returns its result."""

    def __init__(self, config: FlightTestConfig, recorder: RecorderLike | None = None,
                 confirm: Callable[[VehicleWatch], bool] | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.config = config
        self.log = log or (lambda _line: None)
        self.confirm = confirm
        self.session = FlightTestSession(config, recorder, self.log)
        self.result = FlightTestResult(config.manoeuvre, config)

    # --- the sequence ----------------------------------------------------------------
    def run(self) -> FlightTestResult:
        result = self.result
        try:
            self._connect()
            if self.confirm is not None and not self.confirm(self.session.watch):
                raise FlightTestAborted("not confirmed: nothing was sent to the vehicle")
            self._fly()
            result.completed = True
        except FlightTestAborted as exc:
            result.stopped_because = str(exc)
            self._land_after_abort()
        except KeyboardInterrupt:
            result.stopped_because = "stopped by the user"
            self._land_after_abort()
        except BaseException:  # a fault of ours: the vehicle must not be left flying on it
            result.stopped_because = "aliv failed"
            self._land_after_abort()
            raise
        finally:
            self._finish()
        return result

    def _connect(self) -> None:
        session, watch, cfg = self.session, self.session.watch, self.config
        deadline = session.wall() + cfg.connect_timeout_s
        while not (watch.heard and math.isfinite(watch.clock_s)
                   and watch.position_ned is not None and watch.attitude is not None):
            session.pump()
            if session.wall() > deadline:
                what = ("no autopilot heartbeat" if not watch.heard else
                        "no local position (LOCAL_POSITION_NED) from the vehicle"
                        if watch.position_ned is None else
                        "no attitude (ATTITUDE) from the vehicle")
                raise LinkError(f"{cfg.connection}: {what} within {cfg.connect_timeout_s:g} s")
        self.result.sysid, self.result.autopilot = watch.sysid, watch.autopilot
        self.log(f"vehicle: system {watch.sysid}, {watch.mode}, "
                 f"{'armed' if watch.armed else 'disarmed'}, {watch.landed}")

    def _fly(self) -> None:
        session, watch, cfg, m = self.session, self.session.watch, self.config, \
            self.config.manoeuvre
        if watch.armed or watch.landed in ("in air", "taking off", "landing"):
            raise FlightTestAborted(f"the vehicle is already {'armed' if watch.armed else 'flying'}"
                                    ": a flight test starts from the ground, disarmed")
        self._phase("ready")
        if watch.custom_mode == px4_custom_mode(*PX4_OFFBOARD):
            # PX4 goes back to the mode the last test chose once it has landed; OFFBOARD
            # cannot arm without setpoints ("No offboard signal"), Hold can
            self.log("the vehicle is in OFFBOARD from the last test: switching to Hold")
            self._command(commands.set_mode, "Hold", *PX4_HOLD)
        self._wait_ready()
        if watch.armed or watch.landed in ("in air", "taking off", "landing"):
            raise FlightTestAborted(f"the vehicle is {'armed' if watch.armed else watch.landed}"
                                    ": a flight test starts from the ground, disarmed")
        assert watch.position_ned is not None and watch.attitude is not None
        ground_x, ground_y, ground_z = watch.position_ned
        target_z = ground_z - cfg.altitude_m
        self._read_parameters()

        self._phase("arm")
        try:
            commands.arm(session)
        except CommandFailed as exc:
            why = "no answer" if exc.result is None else commands.RESULTS.get(exc.result, "")
            raise FlightTestAborted(f"PX4 refused to arm ({why})" + _quoted(
                watch.last_warning(watch.clock_s - 5.0))) from None
        session.wait_until(lambda: watch.armed, 5.0, "arm: the heartbeat never said armed")
        self.log("armed")

        self._phase("takeoff")
        session.airborne = True
        takeoff_amsl = (watch.home_alt_m + cfg.altitude_m if watch.home_alt_m is not None
                        else math.nan)
        self._command(commands.takeoff, takeoff_amsl)
        session.expected_mode = None
        session.wait_until(lambda: self._took_off(ground_z), cfg.takeoff_timeout_s,
                           "takeoff: the vehicle did not climb")
        self.log(f"took off ({watch.mode})")

        self._phase("hover")
        x0, y0 = ground_x, ground_y
        yaw0 = watch.attitude[2]
        hold = PositionSetpoint(x0, y0, target_z, yaw0)
        session.setpoint = lambda: hold
        session.wait_for(0.5)  # PX4 switches to OFFBOARD only once setpoints are coming
        self._command(commands.set_mode, "OFFBOARD", *PX4_OFFBOARD)
        session.wait_until(lambda: watch.custom_mode == px4_custom_mode(*PX4_OFFBOARD), 3.0,
                           "offboard: PX4 did not switch")
        session.expected_mode = px4_custom_mode(*PX4_OFFBOARD)
        self.log(f"offboard: holding {cfg.altitude_m:g} m")
        settled = self._settle(hold)
        self.result.hover_thrust = self._hover_thrust(settled)

        self._phase(m.name)
        start = Start(watch.clock_s, x0, y0, target_z, yaw0)
        self.result.start = start
        session.setpoint = self._manoeuvre_setpoint(start)
        self.log(f"{m.name}: {m.description}")
        session.wait_for(m.duration_s)

        self._phase("stop")
        if m.guidance is Guidance.ATTITUDE and m.tilts:  # the mirrored tilt stops the drift
            session.setpoint = self._attitude_setpoint(start, m.stop_reference,
                                                       watch.clock_s)
            session.wait_for(m.duration_s)
        assert watch.position_ned is not None and watch.attitude is not None
        if m.guidance is Guidance.ATTITUDE:  # level, and hold where it got to
            px, py, _ = watch.position_ned
            stop = PositionSetpoint(px, py, target_z, watch.attitude[2])
        else:
            stop = session.setpoint()
        session.setpoint = lambda: stop
        session.wait_for(cfg.after_s)

        self._phase("land")
        session.expected_mode = None
        self._command(commands.land)
        session.setpoint = None
        session.wait_until(lambda: watch.landed == "on ground", cfg.land_timeout_s,
                           "land: the vehicle did not land")
        session.airborne = False
        self.log("landed")
        self._phase("disarm")
        on_ground = watch.clock_s
        session.wait_until(lambda: not watch.armed or watch.clock_s - on_ground > 5.0,
                           10.0, "disarm")
        if watch.armed:
            self._command(commands.disarm)
            session.wait_until(lambda: not watch.armed, 5.0, "disarm: still armed")
        self.log("disarmed")
        self._end_phase()

    # --- pieces --------------------------------------------------------------------------
    def _phase(self, name: str) -> None:
        self._end_phase()
        self.result.phases.append(Phase(name, self.session.watch.clock_s))

    def _end_phase(self) -> None:
        if self.result.phases and not math.isfinite(self.result.phases[-1].t_boot_end_s):
            self.result.phases[-1].t_boot_end_s = self.session.watch.clock_s

    def _command(self, send: Callable[..., None], *args: object) -> None:
        try:
            send(self.session, *args)
        except CommandFailed as exc:
            raise FlightTestAborted(f"PX4 refused {exc}"
                                    + _quoted(self.session.watch.last_warning(
                                        self.session.watch.clock_s - 5.0))) from None

    def _wait_ready(self) -> None:
        """Until the vehicle is on the ground and its pre-arm checks pass (SYS_STATUS's
        MAV_SYS_STATUS_PREARM_CHECK, where it reports them), for ``ready_timeout_s``; then
        the arming goes ahead anyway, and a vehicle that is not ready says why it refuses."""
        watch = self.session.watch
        began = watch.clock_s
        self.log("waiting for the vehicle to be ready to arm")
        while not (watch.prearm_ok is not False and watch.landed_state is not None):
            self.session.pump()
            if watch.clock_s - began > self.config.ready_timeout_s:
                self.log(f"not ready after {self.config.ready_timeout_s:g} s: arming anyway, "
                         "for the vehicle's reason")
                return

    def _read_parameters(self) -> None:
        """What the figures are read against: the vehicle's hover thrust and rate limits
        (a read, nothing is changed)."""
        names = ["MPC_THR_HOVER", "MIS_TAKEOFF_ALT"]
        if self.config.manoeuvre.name.startswith("yaw"):
            names += ["MC_YAWRATE_MAX", "MC_YAW_P"]
        for name in names:
            value = self.session.read_parameter(name)
            if value is not None:
                self.result.parameters[name] = value

    def _took_off(self, ground_z: float) -> bool:
        watch = self.session.watch
        if watch.position_ned is None:
            return False
        height = ground_z - watch.position_ned[2]
        done_climbing = watch.custom_mode == px4_custom_mode(*PX4_HOLD)
        return watch.landed == "in air" and (done_climbing or
                                              height >= 0.8 * self.config.altitude_m)

    def _settle(self, hold: PositionSetpoint) -> float:
        """Hold until the vehicle has been still at the target for ``settle_s``; returns the
        vehicle time it settled at."""
        session, watch, cfg = self.session, self.session.watch, self.config
        begun = watch.clock_s
        still_since: list[float] = [math.nan]

        def settled() -> bool:
            assert watch.position_ned is not None and watch.velocity_ned is not None
            near = abs(watch.position_ned[2] - hold.z) < cfg.settle_height_m and \
                math.hypot(*watch.velocity_ned) < cfg.settle_speed_m_s
            if not near:
                still_since[0] = math.nan
            elif not math.isfinite(still_since[0]):
                still_since[0] = watch.clock_s
            return near and watch.clock_s - still_since[0] >= min(
                cfg.settle_s, 1.0) and watch.clock_s - begun >= cfg.settle_s

        session.wait_until(settled, cfg.settle_timeout_s,
                           f"hover: not settled at {cfg.altitude_m:g} m")
        return watch.clock_s

    def _hover_thrust(self, settled_s: float) -> float | None:
        """PX4's collective thrust while it held the hover (ATTITUDE_TARGET), the vehicle's
        MPC_THR_HOVER if it sent none."""
        buf = self.session.station.buffer(self.session.sysid, "attitude_setpoint")
        if buf is not None and len(buf):
            rows = buf.window(10.0)
            t, thrust = rows["t_boot_s"], rows["thrust"]
            recent = (t >= settled_s - 2.0) & np.isfinite(thrust)
            if recent.any():
                return float(np.mean(thrust[recent]))
        return self.result.parameters.get("MPC_THR_HOVER")

    def _manoeuvre_setpoint(self, start: Start) -> Callable[[], Setpoint]:
        m, watch = self.config.manoeuvre, self.session.watch
        if m.guidance is Guidance.POSITION:
            def position() -> Setpoint:
                r = m.reference(watch.clock_s - start.t_boot_s)
                return PositionSetpoint(start.x + r.get("x_m", 0.0),
                                        start.y + r.get("y_m", 0.0),
                                        start.z + r.get("z_m", 0.0),
                                        start.yaw + r.get("yaw_deg", 0.0))
            return position
        return self._attitude_setpoint(start, m.reference, start.t_boot_s)

    def _attitude_setpoint(self, start: Start, reference: Callable[[float], dict[str, float]],
                           since_s: float) -> Callable[[], Setpoint]:
        """Attitude setpoints following ``reference`` (offsets from ``start``, SI) from
        ``since_s`` on, the altitude held at the start's."""
        watch = self.session.watch
        if self.result.hover_thrust is None:
            raise FlightTestAborted("no hover thrust to fly an attitude manoeuvre on: the "
                                    "vehicle sent no ATTITUDE_TARGET and no MPC_THR_HOVER")
        hold = AltitudeHold(self.result.hover_thrust, start.z)

        def attitude() -> Setpoint:
            r = reference(watch.clock_s - since_s)
            assert watch.attitude is not None and watch.position_ned is not None
            vz = watch.velocity_ned[2] if watch.velocity_ned is not None else 0.0
            roll, pitch, _ = watch.attitude
            return AttitudeSetpoint(r.get("roll_deg", 0.0), r.get("pitch_deg", 0.0),
                                    start.yaw + r.get("yaw_deg", 0.0),
                                    hold.thrust(roll, pitch, watch.position_ned[2], vz))
        return attitude

    def _land_after_abort(self) -> None:
        session = self.session
        if not session.watch.heard or not (session.airborne or session.watch.armed):
            return
        session.setpoint = None
        session.expected_mode = None
        session.airborne = False
        self.log("telling the vehicle to land")
        commands.tell_to_land(session)

    def _finish(self) -> None:
        self._end_phase()
        session, result = self.session, self.result
        result.messages = list(session.watch.messages)
        try:
            if result.start is not None and result.sysid is not None:
                self._figures()
        finally:
            result.recording = list(getattr(session.station.recorder, "paths", []) or [])
            session.close()

    def _figures(self) -> None:
        station, sysid, result = self.session.station, self.result.sysid, self.result
        assert result.start is not None and sysid is not None

        def rows(topic: str) -> dict[str, np.ndarray] | None:
            buf = station.buffer(sysid, topic)
            return buf.all() if buf is not None and len(buf) else None

        attitude, position = rows("attitude"), rows("local_position")
        if attitude is None or position is None:
            return
        tel = Telemetry.from_topics(attitude, position, rows("actuator_outputs"))
        m = result.manoeuvre
        result.signals = {name: metrics.as_dict()
                          for name, metrics in step_figures(m, tel, result.start).items()}
        figures: dict[str, Any] = hold_figures(m, tel, result.start, result.start.z)
        if m.moves:  # the hold's altitude and drift mean nothing when the reference moves
            figures = {k: v for k, v in figures.items() if k in TILT_FIGURES}
        if m.name.startswith("yaw"):
            figures.update(yaw_figures(m, tel, result.start))
            limit = result.parameters.get("MC_YAWRATE_MAX")
            if limit is not None:
                figures["yaw_rate_limit_deg_s"] = limit
        result.figures = figures
