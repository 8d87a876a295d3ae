"""The HIL bridge: aliv as the simulator that PX4 SITL and a HITL Pixhawk expect.

It follows PX4's simulator interface (``SimulatorMavlink.cpp`` for SITL, the mavlink module's
HIL handling for HITL; docs/px4-simulator-interface.md has the citations). One run:

1. **Peer.** Wait until someone is there: a TCP client on ``tcpin`` (PX4 SITL connects to the
   simulator's port 4560), a first datagram on ``udpin``; ``udpout``, ``tcp`` and serial have one
   at once.
2. **Freewheel.** Speak first: HEARTBEAT (1 Hz, which USB auto-start on a Pixhawk waits for),
   then step the plant at real time with no controls and send HIL_SENSOR (first ``time_usec`` one
   period above 0, growing every step), HIL_GPS and, if asked, HIL_STATE_QUATERNION. PX4 in
   lockstep takes its clock from those samples and answers only once it runs and its modules
   are up; Gazebo and jMAVSim step the same way until the first actuator message.
3. **Flight.** At the first HIL_ACTUATOR_CONTROLS decide lockstep
   (:func:`~groundstation.hil.lockstep.decide_lockstep`, or ``--lockstep``). In lockstep, wait
   for the answer to each sample before the next step (PX4 SITL stamps its controls with the
   sample's time), sending the sample again when an answer is lost; in real time, step at the
   wall clock's pace with the latest controls.

A run ends at its duration, when the board is silent for ``board_timeout_s``, or when the board
goes away or restarts: a TCP hang-up, a serial device that vanished, a new HEARTBEAT from a
PX4 SITL (it sends one only when its simulator link starts), or a board clock that went back
(a HITL board rebooted). Then the next run starts with the vehicle back on the ground, as a
restarted PX4 expects; ``runs`` bounds how many.

The board's other traffic can be forwarded to a ground station (``forward``), as Gazebo
forwards QGroundControl's in HITL.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from analysis.model.airframe import ALIV3, Airframe
from flightdata.mavlink.dialect import mavlink
from groundstation.hil.lockstep import (
    LockstepDecision,
    LockstepOption,
    ResendTimer,
    decide_lockstep,
)
from groundstation.hil.plant import HilPlant, HilReport, PlantConfig
from groundstation.link.protocol import LinkError
from groundstation.link.transport import Transport

SIMULATOR_SYSID = 1
SIMULATOR_COMPID = mavlink.MAV_COMP_ID_USER1  # not the autopilot (compid 1)
HIL_STATE_QUATERNION_ID = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
#: a HITL board's controls carry its boot clock; going back more than this is a reboot
CLOCK_BACK_S = 1.0
#: how often a closed link (a TCP client's server gone, a serial device away) is tried again
REOPEN_PERIOD_S = 0.5


@dataclass(frozen=True)
class HilConfig:
    seed: int = 0
    #: each run stops after this much simulated time (None: until stopped)
    duration_s: float | None = None
    #: stop after this many runs (None: 1 with a duration, else until stopped)
    runs: int | None = None
    lockstep: LockstepOption = LockstepOption.AUTO
    gps_rate_hz: float = 10.0
    #: HIL_STATE_QUATERNION rate; None: as the board asks (PX4 SITL asks 200 Hz; a HITL board
    #: does not, and must not get it: PX4's HITL receiver publishes it as its own attitude)
    state_rate_hz: float | None = None
    #: wall seconds the board may be silent; also how long a first board may take to answer
    board_timeout_s: float = 10.0
    #: lockstep: simulated seconds per wall second at most (1: real time, as Gazebo runs
    #: PX4 SITL, so that a pilot or QGroundControl sees a real-time vehicle; inf: as fast as
    #: the board answers)
    speed: float = 1.0
    #: lockstep: the longest wait for an answer before the sample is sent again (a lost
    #: sample or answer; aliv's board answers a sample again, PX4 SITL does not). On a
    #: datagram link the wait adapts to the measured round trip
    #: (:class:`~groundstation.hil.lockstep.ResendTimer`), never below ``resend_floor_s``,
    #: doubling at each resend; a stream (TCP) loses nothing, so there it is this ceiling.
    resend_after_s: float = 1.0
    resend_floor_s: float = 0.005
    #: lockstep on a datagram link: wall seconds after a sample without an answer, even to
    #: its resends, before the step is taken with the latest controls (a lost answer from a
    #: board that does not answer twice). Long beside a round trip, so that a board only
    #: held up by a busy machine is waited for and a seed still gives one flight; on a
    #: stream it is twice ``resend_after_s``.
    step_on_after_s: float = 0.25
    heartbeat_period_s: float = 1.0
    keep_trajectory: bool = False
    plant: PlantConfig = field(default_factory=PlantConfig)

    def plant_config(self) -> PlantConfig:
        cfg = self.plant
        return PlantConfig(self.seed, self.gps_rate_hz, cfg.home, cfg.sensors,
                           self.keep_trajectory, cfg.vision, cfg.mag_offset_gauss)

    @property
    def max_runs(self) -> int | None:
        if self.runs is not None:
            return self.runs
        return 1 if self.duration_s is not None else None


class RunEnded(Exception):
    """The present run is over (the board went away or restarted); the reason is the text."""


@dataclass
class _Board:
    """What has come from the board during a run."""

    latest: mavlink.MAVLink_hil_actuator_controls_message | None = None
    controls_received: int = 0
    echoes_sample_time: bool = False
    last_heard_s: float = 0.0
    heartbeats: int = 0
    decision: LockstepDecision | None = None
    restarted: str = ""


class HilBridge:
    """The plant side of HIL over one MAVLink connection, run after run."""

    def __init__(self, connection: str, config: HilConfig | None = None,
                 airframe: Airframe = ALIV3, signing_key: bytes | None = None,
                 forward: str | None = None, log: Callable[[str], None] | None = None) -> None:
        self.config = config or HilConfig()
        self.airframe = airframe
        self.connection = connection
        self._log = log or (lambda _line: None)
        # the vehicle first, the link after: a board that connects is answered at once
        self.plant = HilPlant(airframe, self.config.plant_config())
        self.link = self._open(connection, signing_key)
        try:
            self.forward = (Transport(forward, SIMULATOR_SYSID, SIMULATOR_COMPID, output=True)
                            if forward else None)
        except LinkError:
            self.link.close()
            raise
        self.runs: list[HilReport] = []
        self._stop = False
        self._state_rate_asked: float | None = None
        self._next_heartbeat_s = 0.0
        self._resend = self._resend_timer()

    def _open(self, connection: str, signing_key: bytes | None) -> Transport:
        """Open the board's link; a TCP client retries until the server is up (as PX4 does)."""
        deadline = time.monotonic() + self.config.board_timeout_s
        while True:
            try:
                return Transport(connection, SIMULATOR_SYSID, SIMULATOR_COMPID, signing_key)
            except LinkError:
                if not connection.startswith("tcp:") or time.monotonic() > deadline:
                    raise
                time.sleep(REOPEN_PERIOD_S)

    def _resend_timer(self) -> ResendTimer:
        cfg = self.config
        floor = cfg.resend_floor_s if self.link.is_datagram else cfg.resend_after_s
        return ResendTimer(floor, cfg.resend_after_s)

    # --- the public face ---------------------------------------------------------------
    @property
    def report(self) -> HilReport:
        """The last run's figures (the present one's, before any run has ended)."""
        return self.runs[-1] if self.runs else self.plant.report

    @property
    def trajectory(self) -> list[np.ndarray]:
        """The truth of every step of the latest run, if kept."""
        return self.plant.trajectory

    def stop(self) -> None:
        self._stop = True

    def run(self) -> HilReport:
        """Serve runs until the run limit, :meth:`stop`, or a first board that never answers
        (:class:`LinkError`). Returns the last run's figures; :attr:`runs` has them all."""
        self._log(f"waiting for the board on {self.connection}")
        try:
            while not self._stop:
                try:
                    report = self._one_run()
                except KeyboardInterrupt:
                    if self.plant.report.first_controls_after_s is not None or not self.runs:
                        self.runs.append(self.plant.finish("stopped"))
                    raise
                if report is None:  # stopped before a board answered
                    if not self.runs:
                        self.runs.append(self.plant.finish("stopped"))
                    break
                self.runs.append(report)
                self._log(f"run {len(self.runs)} ended ({report.stopped_because}) at "
                          f"{report.sim_time_s:.2f} s simulated, {report.steps} steps")
                limit = self.config.max_runs
                if report.stopped_because == "stopped" or (limit and len(self.runs) >= limit):
                    break
                if report.stopped_because == "board silent":
                    self.link.forget_peer()  # speak again only to a board that speaks
                self._state_rate_asked = None  # a new board asks for itself
                self.plant = self._next_plant()
                self._log("waiting for the board to come back")
        finally:
            self.link.close()
            if self.forward is not None:
                self.forward.close()
        return self.report

    def _next_plant(self) -> HilPlant:
        """The vehicle of the next run, back on the ground. Its clock goes on from the last
        run's, unless the board is a new TCP client (a new PX4 process, its clock unset)."""
        offset = 0
        if not (self.link.listens and not self.link.is_datagram):
            offset = self.plant.time_usec + round(self.plant.period_s * 1e6)
        return HilPlant(self.airframe, self.config.plant_config(), clock_offset_us=offset)

    # --- one run -----------------------------------------------------------------------
    def _one_run(self) -> HilReport | None:
        """Peer, freewheel, flight; None when stopped before the board answered."""
        board = _Board()
        if not self._wait_for_peer(board):
            return None
        peer_s = time.monotonic()
        generation = self.link.peer_generation
        plant = self.plant
        self._resend = self._resend_timer()  # a new board: its round trip is not known yet
        plant.set_state_rate(self._state_rate())
        try:
            first = self._freewheel(plant, board, peer_s, generation)
            if first is None:
                return None
            report = plant.report
            report.first_controls_after_s = time.monotonic() - peer_s
            decision = decide_lockstep(first.flags, first.mode, self.config.lockstep)
            board.decision = decision
            report.lockstep, report.lockstep_reason = decision.lockstep, decision.reason
            self._log(f"first controls after {report.first_controls_after_s:.2f} s "
                      f"({report.freewheel_steps} freewheel steps): "
                      f"{'lockstep' if decision.lockstep else 'real time'}, because "
                      f"{decision.reason}")
            if decision.lockstep:
                why = self._fly_lockstep(plant, board, generation)
            else:
                why = self._free_run(plant, board, generation, until_first_controls=False)
        except RunEnded as ended:
            why = str(ended)
        report = plant.report
        report.round_trip_ms = (self._resend.smoothed_s or 0.0) * 1e3
        report.resend_after_ms = self._resend.timeout_s * 1e3
        return plant.finish(why)

    def _wait_for_peer(self, board: _Board) -> bool:
        next_reopen = 0.0
        hint_at = time.monotonic() + self.config.board_timeout_s
        while not self._stop:
            if hint_at is not None and time.monotonic() >= hint_at and self.link.listens \
                    and not self.link.is_datagram:
                hint_at = None
                self._log(f"no board has connected in {self.config.board_timeout_s:g} s. A PX4 "
                          "SITL connects to its simulator once, at start-up "
                          "(SimulatorMavlink::run): one that was flying with an aliv hil that "
                          "stopped waits for it forever and never connects again; restart "
                          "PX4 too")
            if self.link.closed:
                now = time.monotonic()
                if now >= next_reopen:
                    next_reopen = now + REOPEN_PERIOD_S
                    self.link.reopen()
                time.sleep(0.05)
                continue
            if self.link.has_peer:
                return True
            self._poll(board, 0.1, None)
        return False

    def _freewheel(self, plant: HilPlant, board: _Board, peer_s: float,
                   generation: int) -> mavlink.MAVLink_hil_actuator_controls_message | None:
        """Step at real time with no controls until the board's first controls arrive."""
        why = self._free_run(plant, board, generation, until_first_controls=True,
                             peer_s=peer_s)
        if why == "first controls":
            plant.report.freewheel_steps = plant.report.steps
            return board.latest
        if why == "stopped":
            return None
        raise RunEnded(why)

    def _free_run(self, plant: HilPlant, board: _Board, generation: int,
                  until_first_controls: bool, peer_s: float | None = None) -> str:
        """Step at the wall clock's pace with the latest controls; returns why it stopped.

        Falling behind by more than half a second (a suspended process) drops the lost time
        rather than catching up in a burst."""
        cfg = self.config
        wall0 = time.monotonic()
        sim0 = plant.time_s
        while True:
            if until_first_controls and board.latest is not None:
                return "first controls"
            why = self._should_end(plant, board, generation)
            now = time.monotonic()
            if until_first_controls and not self.runs and (
                    why == "duration" or now - (peer_s or now) > cfg.board_timeout_s):
                waited = min(now - (peer_s or now), cfg.board_timeout_s)
                raise LinkError(
                    f"no HIL_ACTUATOR_CONTROLS from the board in {waited:.1f} s of sending it "
                    "sensors (is PX4 running with SYS_HITL=1, or SITL with the none model?)")
            if why:
                return why
            if not until_first_controls and now - board.last_heard_s > cfg.board_timeout_s:
                return "board silent"
            due = wall0 + (plant.time_s - sim0)
            if now < due:
                self._poll(board, min(due - now, 0.02), plant)
                continue
            if now - due > 0.5:
                wall0 += now - due
            plant.step(board.latest)
            self._send_step(plant, peer_s)
            self._poll(board, 0.0, plant)

    def _fly_lockstep(self, plant: HilPlant, board: _Board, generation: int) -> str:
        """One step per answer: the sample just sent is answered before the next step, and
        simulated time runs at most ``speed`` times the wall clock."""
        speed = self.config.speed
        wall0, sim0 = time.monotonic(), plant.time_s
        while True:
            why = self._should_end(plant, board, generation)
            if why:
                return why
            controls = self._answer(plant, board, generation)
            if math.isfinite(speed):
                due = wall0 + (plant.time_s - sim0) / speed
                while (now := time.monotonic()) < due:
                    self._poll(board, min(due - now, 0.02), plant)
                if now - due > 0.5:  # fell behind (a slow board): do not catch up in a burst
                    wall0 += now - due
            plant.step(controls)
            self._send_step(plant, None)

    def _answer(self, plant: HilPlant, board: _Board,
                generation: int) -> mavlink.MAVLink_hil_actuator_controls_message:
        """The controls that answer the present sample. PX4 SITL stamps them with the time
        of the sample it acted on, so older ones (answers to freewheel samples) do not count;
        a board that does not echo the time answers with any new message.

        An answer that does not come within the resend timer's wait is taken as lost: the
        sample is sent again, after doubled waits again and again (aliv's board answers it
        again; PX4 SITL answers it only if the sample itself was lost), and once
        ``step_on_after_s`` has passed with no answer the step is taken with the latest
        controls."""
        cfg = self.config
        timer = self._resend
        sent_us = plant.time_usec
        count = board.controls_received
        asked_s = time.monotonic()
        wait_s = timer.timeout_s
        resend_s = asked_s + wait_s
        step_on_s = asked_s + (cfg.step_on_after_s if self.link.is_datagram
                               else 2 * cfg.resend_after_s)
        resent = False
        while True:
            latest = board.latest
            if latest is not None and (latest.time_usec >= sent_us if board.echoes_sample_time
                                       else board.controls_received > count):
                if resent:
                    plant.report.recovery_wait_s += time.monotonic() - asked_s
                else:
                    timer.observe(time.monotonic() - asked_s)
                return latest
            why = self._should_end(plant, board, generation)
            if why:
                raise RunEnded(why)
            now = time.monotonic()
            # silence since the board last spoke, not since this sample: steps taken on the
            # latest controls do not make a silent board heard
            if now - board.last_heard_s > cfg.board_timeout_s:
                raise RunEnded("board silent")
            if now >= step_on_s and resent and latest is not None:
                # the answer is lost (PX4 does not answer a sample twice): step on with the
                # latest controls, as a lost datagram in real time would
                plant.report.unanswered_steps += 1
                plant.report.recovery_wait_s += now - asked_s
                return latest
            if now >= resend_s:  # a lost sample: offer it again (aliv's board re-answers)
                self.link.send(plant.sensor_message())
                plant.report.resent_samples += 1
                wait_s = timer.backed_off(wait_s)
                resend_s, resent = now + wait_s, True
                step_on_s = max(step_on_s, resend_s)  # each resend is given its wait
            until = min(resend_s, step_on_s) if resent else resend_s
            self._poll(board, min(0.05, max(0.0, until - now)), plant)

    def _should_end(self, plant: HilPlant, board: _Board, generation: int) -> str:
        if self._stop:
            return "stopped"
        cfg = self.config
        if cfg.duration_s is not None and plant.time_s >= cfg.duration_s - 1e-9:
            return "duration"
        if self.link.closed or self.link.peer_generation != generation or not \
                self.link.has_peer:
            return "board disconnected"
        if board.restarted:
            self._log(f"the board restarted ({board.restarted})")
            return "board restarted"
        return ""

    # --- sending -----------------------------------------------------------------------
    def _send_step(self, plant: HilPlant, peer_s: float | None) -> None:
        now = time.monotonic()
        if now >= self._next_heartbeat_s:
            self.link.send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE, 3))
            self._next_heartbeat_s = now + self.config.heartbeat_period_s
        for msg in plant.messages():
            self.link.send(msg)
        if plant.report.first_sensor_after_s is None and peer_s is not None:
            plant.report.first_sensor_after_s = now - peer_s

    def _state_rate(self) -> float:
        if self.config.state_rate_hz is not None:
            return self.config.state_rate_hz
        return self._state_rate_asked or 0.0

    # --- receiving ---------------------------------------------------------------------
    def _poll(self, board: _Board, timeout: float, plant: HilPlant | None) -> None:
        """Read what has come (waiting up to ``timeout``), forwarding both ways."""
        if self.forward is not None:
            self._forward_to_board()
        if not self.link.wait(max(0.0, timeout)):
            return
        while chunk := self.link.read():
            if self.forward is not None:
                self.forward.write(chunk)
            for msg in self.link.parse(chunk):
                self._on_message(msg, board, plant)

    def _forward_to_board(self) -> None:
        assert self.forward is not None
        if self.forward.wait(0.0):
            while chunk := self.forward.read():
                self.link.write(chunk)

    def _on_message(self, msg: mavlink.MAVLink_message, board: _Board,
                    plant: HilPlant | None) -> None:
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            self._on_controls(msg, board, plant)
        elif kind == "HEARTBEAT":
            board.heartbeats += 1
            d = board.decision
            if d is not None and d.lockstep and d.px4_sitl:
                board.restarted = "a HEARTBEAT after its first controls: a new PX4 SITL"
        elif kind == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._on_set_interval(msg, plant)
        else:
            return
        board.last_heard_s = time.monotonic()

    def _on_controls(self, msg: mavlink.MAVLink_hil_actuator_controls_message, board: _Board,
                     plant: HilPlant | None) -> None:
        previous = board.latest
        if previous is None and plant is not None:
            # PX4 SITL answers with the time of a sample it was sent; a HITL board with its
            # own boot clock, which has nothing to do with ours
            board.echoes_sample_time = 0 < msg.time_usec <= plant.time_usec
        elif previous is not None and msg.time_usec + CLOCK_BACK_S * 1e6 < previous.time_usec:
            board.restarted = "its clock went back: the board rebooted"
        board.latest = msg
        board.controls_received += 1

    def _on_set_interval(self, msg: mavlink.MAVLink_command_long_message,
                         plant: HilPlant | None) -> None:
        """PX4 SITL asks for ground truth: SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 us)."""
        if round(msg.param1) != HIL_STATE_QUATERNION_ID:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        else:
            interval_us = msg.param2
            hz = 0.0 if interval_us < 0 else (50.0 if interval_us == 0 else 1e6 / interval_us)
            self._state_rate_asked = hz
            if plant is not None and self.config.state_rate_hz is None:
                plant.set_state_rate(hz)
            result = mavlink.MAV_RESULT_ACCEPTED
        self.link.send(mavlink.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
