"""PX4's navigation state and its automatic flight: missions, Return and the reposition of Hold.

The flight controller (``analysis/control/flight_controller.py``) flies what it is told:
take off, hold, land, offboard targets, a reference schedule (``start_manoeuvre``). This is
the part of PX4's commander and navigator above it:

- **The navigation state** (``vehicle_status.nav_state``), what HEARTBEAT reports. On the
  ground it is the mode the operator selected, Hold until one is: PX4's
  ``UserModeIntention`` starts at NAVIGATION_STATE_AUTO_LOITER, and after a disarm goes back
  to the last selected mode that allows arming (``_nav_state_after_disarming``; not takeoff,
  land or return). Position and altitude control are flown as Hold (the vehicle has no
  sticks) but reported as what was selected.
- **Missions** (AUTO.MISSION, PX4's ``src/modules/navigator/mission.cpp``): the items of the
  :class:`~groundstation.autopilot.mission.MissionStore` one after the other from the current
  one. NAV_TAKEOFF climbs to its altitude (on the ground a waypoint does the same first, as
  PX4 inserts a vertical take-off); NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM and
  NAV_LOITER_TO_ALT fly a straight line to their point
  (:class:`~groundstation.autopilot.trajectory.Move`), which is reached within the item's
  acceptance radius (``NAV_ACC_RAD``, 2 m, if it has none) and ``NAV_MC_ALT_RAD`` (0.8 m),
  then held for the item's time; NAV_LAND flies to its point and lands; NAV_RETURN_TO_LAUNCH
  switches to Return; DO_CHANGE_SPEED sets the cruise speed, DO_JUMP jumps, DO_SET_HOME sets
  home, NAV_DELAY and CONDITION_DELAY wait; other DO items are passed over. Each item done
  is MISSION_ITEM_REACHED. After the last one the vehicle holds there, still in Mission, as
  PX4 does; a mission that ends landed leaves it on the ground. Arming in Mission starts the
  mission (PX4 takes off from the ground in Mission mode); Hold pauses it, Mission resumes it
  at the current item.
- **Return** (AUTO.RTL, ``rtl.cpp``): climb to the return altitude, fly home, land. The
  return altitude is the altitude flown, but at least ``MIS_TAKEOFF_ALT`` above home (PX4's
  RTL_RETURN_ALT of 60 m and its cone are sized for larger vehicles and fields).
- **Reposition** (MAV_CMD_DO_REPOSITION, QGroundControl's "Go to location" and "Change
  altitude", MAVSDK's ``goto_location``): Hold flies to the point and holds it
  (``Navigator::run``, VEHICLE_CMD_DO_REPOSITION: a missing latitude, longitude or altitude
  keeps the current one; the yaw, param4, in radians as PX4 takes it).

Headings: a move keeps the heading unless its item or command gives one (PX4 turns toward
each waypoint by default, MPC_YAW_MODE; the ALIV3 moves sideways with its core level, so it
has no need to face where it goes).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from analysis.control.flight_controller import FlightController
from analysis.model.state import PSI, X_POS, Z_POS
from flightdata.mavlink.dialect import mavlink
from groundstation.autopilot.mission import MissionItem, MissionProgress, MissionStore
from groundstation.autopilot.sources import VehicleSource
from groundstation.autopilot.streams import TelemetryBuilder
from groundstation.autopilot.trajectory import Move, MoveLimits

NAV_ACC_RAD_M = 2.0  # PX4's NAV_ACC_RAD default
NAV_MC_ALT_RAD_M = 0.8  # PX4's NAV_MC_ALT_RAD default
MAX_SPEED_M_S = 5.0  # DO_CHANGE_SPEED is capped here (PX4: MPC_XY_VEL_MAX 12 m/s)

#: Modes after which the vehicle on the ground reports the same (PX4's
#: ``_nav_state_after_disarming``: the last selected mode that does not prevent arming).
IDLE_MODES = ("loiter", "mission", "posctl", "altctl")
HOLD_MODES = ("loiter", "posctl", "altctl")

_TAKEOFFS = (mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_VTOL_TAKEOFF)
_LANDS = (mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_VTOL_LAND)
_GOTOS = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME,
          mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LOITER_TO_ALT)
_HOLD_TIME = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME)
_DELAYS = (mavlink.MAV_CMD_NAV_DELAY, mavlink.MAV_CMD_CONDITION_DELAY)


@dataclass(frozen=True)
class Refusal:
    """Why a navigator action was not taken; ``transient``: it may pass by itself."""

    text: str
    transient: bool = False


class Navigator:
    """Call :meth:`update` once per step. The actions return None, or a :class:`Refusal`."""

    def __init__(self, source: VehicleSource, telemetry: TelemetryBuilder,
                 store: MissionStore, limits: MoveLimits | None = None,
                 say: Callable[[int, str], None] | None = None) -> None:
        self.source = source
        self.telemetry = telemetry
        self.store = store
        self.limits = limits or MoveLimits()
        self.say = say or (lambda _severity, _text: None)
        self.idle = "loiter"  # what the vehicle on the ground reports
        self.hold_flavour = "loiter"  # what a hold without a task reports
        self.task: _Task | None = None
        self.progress = MissionProgress()
        self._mission_version = store.version
        store.on_current = self._on_set_current

    @property
    def controller(self) -> FlightController:
        return self.source.controller

    # --- what is reported ------------------------------------------------------------------
    def nav_state(self) -> str:
        c = self.controller
        if self.task is not None:
            return self.task.nav
        if c.mode == "ready":
            return self.idle
        if c.mode == "hold":
            return self.hold_flavour
        return {"takeoff": "takeoff", "land": "land", "offboard": "offboard",
                "manoeuvre": "mission"}[c.mode]

    def flying(self) -> bool:
        c = self.controller
        return c.armed and c.mode != "ready"

    def armable(self) -> bool:
        """Would the checks let the vehicle arm in the mode selected (SYS_STATUS's
        PREARM_CHECK: PX4's ``can_arm_mode_flags``, whether armed or not)?"""
        if not self.controller.estimator.ready:
            return False
        return self.idle != "mission" or self.store.count(0) > 0

    def mission_state(self) -> int:
        if self.store.count(0) == 0:
            return mavlink.MISSION_STATE_UNKNOWN
        task = self.task
        if isinstance(task, MissionTask):
            return mavlink.MISSION_STATE_COMPLETE if task.finished \
                else mavlink.MISSION_STATE_ACTIVE
        if self.progress.reached < 0:
            return mavlink.MISSION_STATE_NOT_STARTED
        return mavlink.MISSION_STATE_PAUSED

    # --- stepping --------------------------------------------------------------------------
    def update(self, now_s: float) -> None:
        if self.store.version != self._mission_version:
            self._mission_version = self.store.version
            self._mission_changed()
        if self.task is not None:
            self.task.update(now_s)
            if self.task is not None and self.task.over:
                self.task = None
        self.progress.current = self.store.current_seq
        self.progress.state = self.mission_state()

    def _mission_changed(self) -> None:
        """A new mission (or none): forget what was reached; a mission being flown starts
        over at the new current item."""
        self.progress.reached = -1
        if isinstance(self.task, MissionTask):
            self.task = MissionTask(self, self.store.current_seq)

    def _on_set_current(self, seq: int) -> None:
        if isinstance(self.task, MissionTask):
            self.task = MissionTask(self, seq)

    # --- actions -----------------------------------------------------------------------------
    def cancel(self) -> None:
        """The operator takes the vehicle (hold, land, offboard, take off): no task."""
        task = self.task
        self.task = None
        if isinstance(task, MissionTask):
            self.store.current_seq = task.index if task.index < self.store.count(0) else 0

    def select(self, nav: str) -> Refusal | None:
        """DO_SET_MODE to one of the hold flavours, Mission or Return."""
        c = self.controller
        if nav == "mission":
            return self.start_mission()
        if nav == "rtl":
            return self.return_to_launch()
        if nav not in HOLD_MODES:
            raise ValueError(nav)
        if not self.flying():
            self.cancel()
            self.idle = nav  # selected on the ground (always allowed while disarmed)
            return None
        self.cancel()
        ok, why = c.hold()
        if not ok:
            return Refusal(why)
        self.hold_flavour = nav
        if nav in IDLE_MODES:
            self.idle = nav
        return None

    def start_mission(self, first: int | None = None) -> Refusal | None:
        if first is not None and not self.store.set_current(first):
            return Refusal(f"no mission item {first}")
        if not self.flying():
            self.cancel()
            self.idle = "mission"  # PX4 allows any mode while disarmed; arming starts it
            if self.controller.armed and self.store.count(0) > 0:
                self.task = MissionTask(self, self.store.current_seq)
            return None
        if self.store.count(0) == 0:
            return Refusal("no mission", transient=True)
        if not isinstance(self.task, MissionTask):
            self.cancel()
            self._stop_landing()
            self.task = MissionTask(self, self.store.current_seq)
        self.idle = "mission"
        return None

    def on_armed(self) -> None:
        """Arming in Mission starts the mission, from the ground."""
        if self.idle == "mission" and self.store.count(0) > 0 and self.task is None:
            self.task = MissionTask(self, self.store.current_seq)

    def return_to_launch(self) -> Refusal | None:
        if not self.flying():
            return Refusal("not flying")
        if self.controller.mode == "land" and isinstance(self.task, ReturnTask):
            return None
        self.cancel()
        self._stop_landing()
        self.task = ReturnTask(self)
        return None

    def _stop_landing(self) -> None:
        """A landing or offboard flight the operator overrides: hold first (the moves start
        from a hold)."""
        if self.controller.mode in ("land", "offboard"):
            self.controller.hold()

    def reposition(self, north_east: tuple[float, float] | None, down: float | None,
                   yaw: float | None) -> Refusal | None:
        """Fly to (north, east) metres and ``down`` (NED, about the site), None keeping the
        current one, and hold there (Hold)."""
        if not self.flying():
            self.cancel()
            self.idle = "loiter"  # PX4: the mode switch is taken, the point is not flown
            return None
        self.cancel()
        self._stop_landing()
        self.task = GotoTask(self, north_east, down, yaw)
        self.hold_flavour = "loiter"
        self.idle = "loiter"
        return None

    # --- geometry --------------------------------------------------------------------------
    def item_target(self, item: MissionItem) -> tuple[np.ndarray, float | None]:
        """The NED point of a global item (a latitude and longitude of 0 or an altitude of
        NaN keep the current ones) and its heading (param4 degrees, None if NaN)."""
        target = self.setpoint()
        if item.x != 0 or item.y != 0:
            north, east, _ = self.telemetry.site.to_ned(item.x, item.y, 0)
            target[0], target[1] = north, east
        if math.isfinite(item.z):
            target[2] = self.down_of_altitude(item.z, item.relative_alt)
        yaw = math.radians(item.param4) if math.isfinite(item.param4) else None
        return target, yaw

    def down_of_altitude(self, altitude_m: float, relative: bool) -> float:
        """NED down of an altitude above home (relative) or above sea level."""
        if relative:
            return float(self.telemetry.home_ned[2]) - altitude_m
        return self.telemetry.site.alt_m - altitude_m

    def setpoint(self) -> np.ndarray:
        """Where the vehicle is aiming now (NED): the controller's reference in flight."""
        c = self.controller
        source = c.reference if self.flying() and c.mode != "takeoff" else c.estimate
        return np.array(source[X_POS:Z_POS + 1], dtype=float)

    def move_to(self, target: np.ndarray, yaw: float | None, name: str) -> Move | None:
        """Start flying a straight line to ``target``; None if the controller will not."""
        c = self.controller
        origin = c.reference.copy()
        start = origin[X_POS:Z_POS + 1]
        move = Move(start, target, origin[PSI], origin[PSI] if yaw is None else yaw,
                    self.limits)
        ok, _why = c.start_manoeuvre(move.offsets(origin), math.inf, name)
        return move if ok else None

    def arrived(self, target: np.ndarray, radius_m: float) -> bool:
        x = self.controller.estimate
        return (math.hypot(x[X_POS] - target[0], x[X_POS + 1] - target[1]) <= radius_m
                and abs(x[Z_POS] - target[2]) <= NAV_MC_ALT_RAD_M)


class _Task:
    nav = "loiter"

    def __init__(self, nav: Navigator) -> None:
        self.navigator = nav
        self.over = False

    @property
    def controller(self) -> FlightController:
        return self.navigator.controller

    def update(self, now_s: float) -> None:
        raise NotImplementedError


class _Leg:
    """A straight move being flown, and whether its end has been reached."""

    def __init__(self, nav: Navigator, target: np.ndarray, yaw: float | None, name: str,
                 radius_m: float = NAV_ACC_RAD_M) -> None:
        self.navigator = nav
        self.target = target
        self.radius_m = radius_m
        self.move = nav.move_to(target, yaw, name)
        self.started_s = nav.controller.time_s

    def done(self) -> bool:
        if self.move is None:
            return True  # the controller would not fly it (landed meanwhile)
        elapsed = self.navigator.controller.time_s - self.started_s
        return elapsed >= self.move.duration_s and self.navigator.arrived(self.target,
                                                                         self.radius_m)


class GotoTask(_Task):
    """Hold's reposition: fly to the point, then hold it."""

    nav = "loiter"

    def __init__(self, nav: Navigator, north_east: tuple[float, float] | None,
                 down: float | None, yaw: float | None) -> None:
        super().__init__(nav)
        target = nav.setpoint()
        if north_east is not None:
            target[0], target[1] = north_east
        if down is not None:
            target[2] = down
        self.target = target
        self.yaw = yaw
        self.leg: _Leg | None = None

    def update(self, now_s: float) -> None:
        c = self.controller
        if not c.armed or c.mode in ("ready", "land", "offboard"):
            self.over = True
            return
        if c.mode == "takeoff":
            return  # the climb ends first, then the move
        if self.leg is None:
            self.leg = _Leg(self.navigator, self.target, self.yaw, "reposition")
            return
        if self.leg.done():
            c.hold()
            self.navigator.hold_flavour = "loiter"
            self.over = True


class ReturnTask(_Task):
    """Return: climb to the return altitude, fly home, land."""

    nav = "rtl"

    def __init__(self, nav: Navigator) -> None:
        super().__init__(nav)
        home = nav.telemetry.home_ned
        here = nav.setpoint()
        lowest = float(home[2]) - nav.controller.params["MIS_TAKEOFF_ALT"]
        self.down = min(here[2], lowest)  # NED: smaller is higher
        self.home = np.array([home[0], home[1], self.down])
        self.phase = "climb"
        self.leg: _Leg | None = None
        nav.say(mavlink.MAV_SEVERITY_INFO, "RTL: start return at "
                f"{nav.telemetry.home_ned[2] - self.down:.0f} m above home")

    def update(self, now_s: float) -> None:
        c = self.controller
        nav = self.navigator
        if self.phase == "land":
            if not c.armed or c.mode == "ready":
                self.over = True
            return
        if not c.armed or c.mode in ("ready", "offboard"):
            self.over = True
            return
        if c.mode == "takeoff":
            return
        if self.leg is None:
            here = nav.setpoint()
            if self.phase == "climb" and here[2] > self.down + NAV_MC_ALT_RAD_M:
                self.leg = _Leg(nav, np.array([here[0], here[1], self.down]), None, "rtl climb")
            else:
                self.phase = "home"
                self.leg = _Leg(nav, self.home, None, "rtl", radius_m=0.5)
            return
        if not self.leg.done():
            return
        if self.phase == "climb":
            self.phase = "home"
            self.leg = _Leg(nav, self.home, None, "rtl", radius_m=0.5)
            return
        ok, _why = c.land()
        nav.say(mavlink.MAV_SEVERITY_INFO, "RTL: land at home")
        self.phase = "land"
        if not ok:
            self.over = True


class MissionTask(_Task):
    """The mission, item by item from ``start``."""

    nav = "mission"

    def __init__(self, nav: Navigator, start: int) -> None:
        super().__init__(nav)
        self.index = start
        self.finished = False
        self.phase = "begin"  # begin, takeoff, leg, wait, land, done
        self.leg: _Leg | None = None
        self.pending: MissionItem | None = None  # the item to fly after an inserted take-off
        self.wait_until = 0.0
        self.jumps: dict[int, int] = {}

    @property
    def items(self) -> list[MissionItem]:
        return self.navigator.store.mission

    def update(self, now_s: float) -> None:
        c = self.controller
        if self.finished:
            if not c.armed or c.mode == "ready":
                self.over = True  # ended on the ground
            return
        if (not c.armed or c.mode == "offboard") and self.phase != "land":
            self.over = True
            return
        # one item's end a step at most (PX4's navigator moves on once a cycle): each gets its
        # MISSION_ITEM_REACHED, DO items included
        if self.index >= len(self.items):
            self._finish()
            return
        if self.phase == "begin":
            self._begin(self.items[self.index], now_s)
        elif self.phase == "takeoff":
            if c.mode != "hold":
                return
            if self.pending is not None:  # the climb inserted before a waypoint
                item, self.pending = self.pending, None
                self._begin(item, now_s)
                return
            self._reached()
        elif self.phase == "leg":
            if not self.leg.done():
                return
            item = self.items[self.index]
            if item.command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
                self.phase = "loiter"  # there for good (PX4: until the operator acts)
                return
            if item.command in _LANDS:
                self._land()
                return
            hold = item.param1 if item.command in _HOLD_TIME else 0.0
            self.phase = "wait"
            self.wait_until = now_s + (hold if math.isfinite(hold) and hold > 0 else 0.0)
        elif self.phase == "wait":
            if now_s + 1e-9 >= self.wait_until:
                self._reached()
        elif self.phase == "land":
            if c.armed and c.mode != "ready":
                return
            self._reached()
            self.navigator.say(mavlink.MAV_SEVERITY_INFO, "Mission finished, landed")
            self.finished = True
            self.over = True

    # --- items ---------------------------------------------------------------------------
    def _begin(self, item: MissionItem, now_s: float) -> None:
        c = self.controller
        nav = self.navigator
        cmd = item.command
        on_ground = c.mode == "ready"
        if cmd in _TAKEOFFS or (cmd in _GOTOS + _LANDS and on_ground and item.is_global):
            target, _ = nav.item_target(item) if item.is_global else (nav.setpoint(), None)
            if on_ground:
                if cmd in _LANDS:  # nothing to land from
                    self._reached()
                    return
                altitude = -target[2]  # the controller's take-off altitude: -down
                if cmd not in _TAKEOFFS:
                    altitude = max(altitude, -(float(nav.telemetry.home_ned[2])
                                               - c.params["MIS_TAKEOFF_ALT"]))
                    self.pending = item
                ok, why = c.takeoff(altitude if altitude > 0 else None)
                if not ok:
                    nav.say(mavlink.MAV_SEVERITY_WARNING, f"Mission: cannot take off ({why})")
                    self._finish()
                    return
                self.phase = "takeoff"
                return
            if cmd in _TAKEOFFS:  # already flying: climb (or descend) to its altitude
                here = nav.setpoint()
                here[2] = target[2]
                self._leg(here, None, item, radius=NAV_ACC_RAD_M)
                return
        if cmd in _GOTOS + _LANDS and item.is_global:
            target, yaw = nav.item_target(item)
            if cmd in _LANDS:
                if item.x == 0 and item.y == 0:
                    self._land()
                    return
                target[2] = nav.setpoint()[2]  # to the point at the altitude flown, then down
            radius = item.param2 if (cmd == mavlink.MAV_CMD_NAV_WAYPOINT
                                     and math.isfinite(item.param2) and item.param2 > 0) \
                else NAV_ACC_RAD_M
            self._leg(target, yaw, item, radius)
            return
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            # PX4 leaves the mission for Return (MAVSDK: no MISSION_ITEM_REACHED for it)
            nav.store.current_seq = self.index
            self.over = True
            nav.task = ReturnTask(nav)
            return
        if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if math.isfinite(item.param2) and item.param2 > 0:
                speed = min(item.param2, MAX_SPEED_M_S)
                nav.limits = replace(nav.limits, cruise_m_s=speed)
            self._reached()
            return
        if cmd == mavlink.MAV_CMD_DO_JUMP:
            target, repeats = int(item.param1), int(item.param2) if math.isfinite(
                item.param2) else 0
            done = self.jumps.get(self.index, 0)
            if 0 <= target < len(self.items) and (repeats < 0 or done < repeats):
                self.jumps[self.index] = done + 1
                self.index = target
                self.phase = "begin"
                nav.store.current_seq = target
                return
            self._reached()
            return
        if cmd == mavlink.MAV_CMD_DO_SET_HOME:
            if item.param1 == 1 or not item.is_global:
                nav.telemetry.set_home()
            else:
                target, _ = nav.item_target(item)
                nav.telemetry.home_ned = target
            self._reached()
            return
        if cmd in _DELAYS:
            delay = item.param1 if math.isfinite(item.param1) and item.param1 > 0 else 0.0
            self.phase = "wait"
            self.wait_until = now_s + delay
            return
        self._reached()  # a DO item the simulated vehicle has nothing to do for

    def _leg(self, target: np.ndarray, yaw: float | None, item: MissionItem,
             radius: float) -> None:
        self.leg = _Leg(self.navigator, target, yaw, f"mission item {item.seq}", radius)
        self.phase = "leg"

    def _land(self) -> None:
        ok, _why = self.controller.land()
        self.phase = "land" if ok else "wait"
        self.wait_until = 0.0

    def _reached(self) -> None:
        nav = self.navigator
        nav.progress.reached = self.index
        self.index += 1
        self.phase = "begin"
        if self.index < len(self.items):
            nav.store.current_seq = self.index

    def _finish(self) -> None:
        c = self.controller
        if c.armed and c.mode == "manoeuvre":
            c.hold()  # hold the last point (its reference), in Mission
        if not self.finished:
            self.navigator.say(mavlink.MAV_SEVERITY_INFO, "Mission finished, loitering")
        self.finished = True
        self.index = len(self.items)
