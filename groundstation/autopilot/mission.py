"""The MAVLink mission protocol, served as PX4 serves it.

Written from PX4's ``src/modules/mavlink/mavlink_mission.cpp`` (``MavlinkMissionManager``):

- one :class:`MissionStore` for the vehicle (PX4's dataman), three lists by
  ``mission_type``: the mission, the geofence and the rally points. Fence and rally points are
  stored and given back; the simulated vehicle does not enforce them.
- one :class:`MissionManager` per link (PX4 runs one per MAVLink instance), a state machine
  IDLE / SENDLIST (a download) / GETLIST (an upload):

  * download: MISSION_REQUEST_LIST is answered with MISSION_COUNT (0 for an empty list, so
    that QGroundControl's connect sequence, which asks for all three lists, completes; an
    empty list is done then and there), each
    MISSION_REQUEST_INT (or MISSION_REQUEST) with MISSION_ITEM_INT (or MISSION_ITEM); a
    request for the previous item again is answered again; any other sequence number ends
    the transfer with MISSION_ACK ERROR. The client's MISSION_ACK ends it; so does having sent
    the last item, for whatever the client does next (MAVProxy's ``wp list`` sends no ACK:
    PX4 lets only a new download start then, and reports "Operation timeout" 5 s later; and
    it waits 5 s for the ACK of an empty list too).
  * upload: MISSION_COUNT starts it (0 clears the list at once, ACCEPTED; more than the
    store holds: NO_SPACE); the vehicle asks for each item with MISSION_REQUEST_INT, asks
    again after 0.5 s without an answer (``MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT``) and gives
    up after 5 s of silence (``..._PROTOCOL_TIMEOUT_DEFAULT``, STATUSTEXT "Operation
    timeout"). An item that does not parse ends it with the error PX4 gives
    (UNSUPPORTED_FRAME, UNSUPPORTED, ERROR for a fence or rally item in a mission); the last
    one with MISSION_ACK ACCEPTED. Only one upload at a time over all links (PX4's static
    ``_transfer_in_progress``): a second gets MISSION_ACK ERROR. A duplicate of the last item
    after the ACK is answered ACCEPTED again.
  * MISSION_CLEAR_ALL (also MAV_MISSION_TYPE_ALL), MISSION_SET_CURRENT (out of the list:
    STATUSTEXT "WPM: WP CURR CMD: Not in list"), MISSION_ACK from the client.
  * MISSION_CURRENT once a (simulated) second (PX4's ``_slow_rate_limiter{1000 * 1000}``)
    and whenever the current item changes; MISSION_ITEM_REACHED when one is reached, and
    again with each of the next ten MISSION_CURRENTs.

Items are kept as they came (MISSION_ITEM_INT's fields), so a download gives back what was
uploaded. Protocol timeouts run on the wall clock: they are a matter of the link and of the
peer's own timers, whatever the simulation speed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from flightdata.mavlink.dialect import mavlink

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY = mavlink.MAV_MISSION_TYPE_RALLY
ALL = mavlink.MAV_MISSION_TYPE_ALL
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}

#: How many items each list holds (PX4's ``MAX_COUNT``: DM_KEY_WAYPOINTS_OFFBOARD_0_MAX and
#: the fence and safe-point slots less one).
MAX_COUNT = {MISSION: 500, FENCE: 63, RALLY: 7}

RETRY_TIMEOUT_S = 0.5
PROTOCOL_TIMEOUT_S = 5.0
MISSION_CURRENT_PERIOD_S = 1.0
REACHED_REPEATS = 10

_GLOBAL_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                            mavlink.MAV_FRAME_GLOBAL_INT,
                            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
_RELATIVE_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                              mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})


def _cmds(*names: str) -> frozenset[int]:
    return frozenset(getattr(mavlink, f"MAV_CMD_{n}") for n in names
                     if hasattr(mavlink, f"MAV_CMD_{n}"))


#: Commands PX4 takes with a position (``parse_mavlink_mission_item``, global frames) and
#: without one (MAV_FRAME_MISSION).
GLOBAL_COMMANDS = _cmds(
    "NAV_WAYPOINT", "NAV_LOITER_UNLIM", "NAV_LOITER_TIME", "NAV_LAND", "NAV_TAKEOFF",
    "NAV_LOITER_TO_ALT", "NAV_ROI", "DO_SET_ROI", "DO_SET_ROI_LOCATION", "NAV_VTOL_TAKEOFF",
    "NAV_VTOL_LAND", "CONDITION_GATE", "NAV_FENCE_RETURN_POINT",
    "NAV_FENCE_POLYGON_VERTEX_INCLUSION", "NAV_FENCE_POLYGON_VERTEX_EXCLUSION",
    "NAV_FENCE_CIRCLE_INCLUSION", "NAV_FENCE_CIRCLE_EXCLUSION", "NAV_RALLY_POINT")
MISSION_FRAME_COMMANDS = _cmds(
    "DO_JUMP", "NAV_ROI", "DO_SET_ROI", "DO_WINCH", "DO_GRIPPER", "DO_CHANGE_SPEED",
    "DO_SET_HOME", "DO_LAND_START", "DO_TRIGGER_CONTROL", "DO_DIGICAM_CONTROL",
    "DO_MOUNT_CONFIGURE", "DO_MOUNT_CONTROL", "DO_GIMBAL_MANAGER_PITCHYAW", "SET_CAMERA_FOCUS",
    "DO_GIMBAL_MANAGER_CONFIGURE", "IMAGE_START_CAPTURE", "IMAGE_STOP_CAPTURE",
    "VIDEO_START_CAPTURE", "VIDEO_STOP_CAPTURE", "DO_CONTROL_VIDEO", "DO_SET_CAM_TRIGG_DIST",
    "OBLIQUE_SURVEY", "DO_SET_CAM_TRIGG_INTERVAL", "SET_CAMERA_MODE", "SET_CAMERA_SOURCE",
    "DO_VTOL_TRANSITION", "NAV_DELAY", "NAV_RETURN_TO_LAUNCH", "DO_SET_ROI_WPNEXT_OFFSET",
    "DO_SET_ROI_NONE", "CONDITION_DELAY", "CONDITION_DISTANCE", "DO_SET_ACTUATOR")
FENCE_COMMANDS = _cmds(
    "NAV_FENCE_RETURN_POINT", "NAV_FENCE_POLYGON_VERTEX_INCLUSION",
    "NAV_FENCE_POLYGON_VERTEX_EXCLUSION", "NAV_FENCE_CIRCLE_INCLUSION",
    "NAV_FENCE_CIRCLE_EXCLUSION")
_POLYGON = _cmds("NAV_FENCE_POLYGON_VERTEX_INCLUSION", "NAV_FENCE_POLYGON_VERTEX_EXCLUSION")
_NOT_IN_A_MISSION = FENCE_COMMANDS | _cmds("NAV_RALLY_POINT")


@dataclass(frozen=True)
class MissionItem:
    """One stored item, as MISSION_ITEM_INT carries it (x, y: degE7 in a global frame)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MISSION

    @property
    def is_global(self) -> bool:
        return self.frame in _GLOBAL_FRAMES

    @property
    def relative_alt(self) -> bool:
        return self.frame in _RELATIVE_FRAMES


def parse_item(msg: mavlink.MAVLink_message, int_mode: bool) -> tuple[MissionItem | None, int]:
    """A MISSION_ITEM(_INT) as stored, or None and the MAV_MISSION_RESULT refusing it."""
    frame, command = int(msg.frame), int(msg.command)
    if frame in _GLOBAL_FRAMES:
        if command not in GLOBAL_COMMANDS:
            return None, mavlink.MAV_MISSION_UNSUPPORTED
        if int_mode:
            x, y = int(msg.x), int(msg.y)
        else:  # MISSION_ITEM: degrees as floats
            if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
                return None, mavlink.MAV_MISSION_INVALID_PARAM5_X
            x, y = round(msg.x * 1e7), round(msg.y * 1e7)
    elif frame == mavlink.MAV_FRAME_MISSION:
        if command not in MISSION_FRAME_COMMANDS:
            return None, mavlink.MAV_MISSION_UNSUPPORTED
        x = int(msg.x) if int_mode else (round(msg.x) if math.isfinite(msg.x) else 0)
        y = int(msg.y) if int_mode else (round(msg.y) if math.isfinite(msg.y) else 0)
    else:
        return None, mavlink.MAV_MISSION_UNSUPPORTED_FRAME
    item = MissionItem(int(msg.seq), frame, command, int(msg.current), int(msg.autocontinue),
                       float(msg.param1), float(msg.param2), float(msg.param3),
                       float(msg.param4), x, y, float(msg.z),
                       int(getattr(msg, "mission_type", MISSION)))
    return item, mavlink.MAV_MISSION_ACCEPTED


class MissionStore:
    """The vehicle's three lists, shared by every link (PX4's dataman and the static state of
    ``MavlinkMissionManager``). ``version`` counts the mission's changes; ``current_seq`` is
    the mission's current item."""

    def __init__(self) -> None:
        self.lists: dict[int, list[MissionItem]] = {MISSION: [], FENCE: [], RALLY: []}
        self.current_seq = 0
        self.version = 0
        self.transfer_in_progress = False  # an upload on some link
        self.on_current: Callable[[int], None] | None = None  # MISSION_SET_CURRENT

    @property
    def mission(self) -> list[MissionItem]:
        return self.lists[MISSION]

    def count(self, mission_type: int) -> int:
        return len(self.lists.get(mission_type, ()))

    def replace(self, mission_type: int, items: list[MissionItem],
                current: int | None = None) -> None:
        self.lists[mission_type] = list(items)
        if mission_type == MISSION:
            self.current_seq = current if current is not None and 0 <= current < len(items) \
                else 0
            self.version += 1

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < self.count(MISSION):
            return False
        self.current_seq = seq
        if self.on_current is not None:
            self.on_current(seq)
        return True


@dataclass
class MissionProgress:
    """What the navigator tells the mission managers: the current item, the last reached
    (-1: none yet) and MISSION_CURRENT's mission_state."""

    current: int = 0
    reached: int = -1
    state: int = mavlink.MISSION_STATE_UNKNOWN


class MissionManager:
    """The mission protocol on one link. ``send`` and ``say`` go to that link."""

    IDLE, SENDLIST, GETLIST = "idle", "sendlist", "getlist"

    def __init__(self, store: MissionStore, mav: mavlink.MAVLink,
                 send: Callable[[mavlink.MAVLink_message], None],
                 say: Callable[[int, str], None],
                 system_id: int = 1, component_id: int = 1,
                 wall_clock: Callable[[], float] = time.monotonic) -> None:
        self.store = store
        self.mav = mav
        self.send = send
        self.say = say
        self.system_id = system_id
        self.component_id = component_id
        self.clock = wall_clock
        self.state = self.IDLE
        self.mission_type = MISSION
        self.int_mode = True
        self.partner = (0, 0)
        self.transfer_seq = 0
        self.transfer_count = 0
        self.transfer_current = -1
        self._received: list[MissionItem] = []
        self._time_last_recv = 0.0
        self._time_last_sent = 0.0
        self._next_current_s = 0.0
        self._last_current = -1
        self._last_reached = -1
        self._reached_sent = REACHED_REPEATS
        self.uploads = 0
        self.downloads = 0
        self.errors = 0
        self.handlers: dict[str, Callable[[mavlink.MAVLink_message], None]] = {
            "MISSION_REQUEST_LIST": self.on_request_list,
            "MISSION_REQUEST_INT": self.on_request_int,
            "MISSION_REQUEST": self.on_request,
            "MISSION_COUNT": self.on_count,
            "MISSION_ITEM_INT": self.on_item_int,
            "MISSION_ITEM": self.on_item,
            "MISSION_ACK": self.on_ack,
            "MISSION_CLEAR_ALL": self.on_clear_all,
            "MISSION_SET_CURRENT": self.on_set_current,
        }

    # --- helpers -------------------------------------------------------------------------
    def for_us(self, msg: mavlink.MAVLink_message) -> bool:
        """PX4's CHECK_SYSID_COMPID_MISSION: our system; our component, the mission planner
        or every component."""
        return (msg.target_system == self.system_id
                and msg.target_component in (self.component_id,
                                             mavlink.MAV_COMP_ID_MISSIONPLANNER,
                                             mavlink.MAV_COMP_ID_ALL))

    def _from_partner(self, msg: mavlink.MAVLink_message) -> bool:
        return (msg.get_srcSystem(), msg.get_srcComponent()) == self.partner

    def _ack(self, target: tuple[int, int], result: int) -> None:
        if result != mavlink.MAV_MISSION_ACCEPTED:
            self.errors += 1
        self.send(self.mav.mission_ack_encode(target[0], target[1], result, self.mission_type))

    def _critical(self, text: str) -> None:
        self.say(mavlink.MAV_SEVERITY_CRITICAL, text)

    def _idle(self) -> None:
        self.state = self.IDLE

    def _list(self) -> list[MissionItem]:
        return self.store.lists.get(self.mission_type, [])

    # --- download ------------------------------------------------------------------------
    def on_request_list(self, msg: mavlink.MAVLink_message) -> None:
        if not self.for_us(msg):
            return
        kind = int(getattr(msg, "mission_type", MISSION))
        busy = self.state != self.IDLE and not (
            self.state == self.SENDLIST and kind == self.mission_type and self._from_partner(msg))
        if busy:
            self.say(mavlink.MAV_SEVERITY_INFO, "Mission download request ignored, already active")
            return
        if kind not in self.store.lists:
            self.mission_type = kind
            self._ack((msg.get_srcSystem(), msg.get_srcComponent()),
                      mavlink.MAV_MISSION_UNSUPPORTED)
            return
        self._time_last_recv = self.clock()
        self.state = self.SENDLIST
        self.mission_type = kind
        self.transfer_seq = 0
        self.transfer_count = self.store.count(kind)
        self.partner = (msg.get_srcSystem(), msg.get_srcComponent())
        self._time_last_sent = self.clock()
        self.send(self.mav.mission_count_encode(*self.partner, self.transfer_count, kind))
        if self.transfer_count == 0:
            # nothing to send: done (PX4 waits for an ACK that MAVProxy does not send for an
            # empty list, and reports "Operation timeout" 5 s later)
            self.downloads += 1
            self._idle()

    def on_request_int(self, msg: mavlink.MAVLink_message) -> None:
        self.int_mode = True
        self._on_request_both(msg)

    def on_request(self, msg: mavlink.MAVLink_message) -> None:
        self.int_mode = False
        self._on_request_both(msg)

    def _on_request_both(self, msg: mavlink.MAVLink_message) -> None:
        if not self.for_us(msg):
            return
        if not self._from_partner(msg):
            if self.state != self.IDLE:
                self._critical("WPM: REJ. CMD: partner id mismatch")
            return
        if self.state == self.IDLE:
            return  # PX4 ignores it silently ("some OSDs have buggy implementations")
        if self.state != self.SENDLIST:
            self._critical("WPM: REJ. CMD: Busy")
            return
        if int(getattr(msg, "mission_type", MISSION)) != self.mission_type:
            return
        self._time_last_recv = self.clock()
        seq = int(msg.seq)
        if seq == self.transfer_seq and self.transfer_seq < self.transfer_count:
            self.transfer_seq += 1
        elif seq != self.transfer_seq - 1:  # not the previous one asked again either
            self._idle()
            self._ack(self.partner, mavlink.MAV_MISSION_ERROR)
            self._critical("WPM: REJ. CMD: Req. WP was unexpected")
            return
        items = self._list()
        if seq >= len(items):
            self._idle()
            self._ack(self.partner, mavlink.MAV_MISSION_ERROR)
            self._critical("WPM: REJ. CMD: Req. WP was unexpected")
            return
        self._time_last_sent = self.clock()
        self.send(self._item_message(items[seq]))

    def _item_message(self, item: MissionItem) -> mavlink.MAVLink_message:
        current = 1 if (self.mission_type == MISSION and item.seq == self.store.current_seq) \
            else 0
        if self.int_mode:
            return self.mav.mission_item_int_encode(
                *self.partner, item.seq, item.frame, item.command, current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
                self.mission_type)
        x, y = ((item.x / 1e7, item.y / 1e7) if item.is_global else (float(item.x),
                                                                     float(item.y)))
        return self.mav.mission_item_encode(
            *self.partner, item.seq, item.frame, item.command, current, item.autocontinue,
            item.param1, item.param2, item.param3, item.param4, x, y, item.z, self.mission_type)

    def on_ack(self, msg: mavlink.MAVLink_message) -> None:
        if not self.for_us(msg):
            return
        if not self._from_partner(msg):
            self._critical("REJ. WP CMD: partner id mismatch")
            return
        kind = int(getattr(msg, "mission_type", MISSION))
        if self.state == self.SENDLIST and kind == self.mission_type:
            self._time_last_recv = self.clock()
            if msg.type == mavlink.MAV_MISSION_ACCEPTED and self.transfer_seq == \
                    self.transfer_count:
                self.downloads += 1
            self._idle()
        elif self.state == self.GETLIST:
            if msg.type == mavlink.MAV_MISSION_OPERATION_CANCELLED:
                self._idle()
                self.store.transfer_in_progress = False
            elif msg.type == mavlink.MAV_MISSION_UNSUPPORTED:  # the other item form, then
                self.int_mode = not self.int_mode
                self._request(self.transfer_seq)

    # --- upload --------------------------------------------------------------------------
    def on_count(self, msg: mavlink.MAVLink_message) -> None:
        if not self.for_us(msg):
            return
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        kind = int(getattr(msg, "mission_type", MISSION))
        if self.state == self.GETLIST:
            self._time_last_recv = self.clock()
            if source != self.partner:
                self._ack(source, mavlink.MAV_MISSION_ERROR)
                return
            if self.transfer_seq != 0:
                self._critical("WPM: REJ. CMD: Busy")
                self._ack(self.partner, mavlink.MAV_MISSION_ERROR)
                return
            self._request(0)  # our first request was lost: again
            return
        if self.state != self.IDLE:
            self._critical("WPM: IGN MISSION_COUNT: Busy")
            self._ack(source, mavlink.MAV_MISSION_ERROR)
            return
        self._time_last_recv = self.clock()
        if self.store.transfer_in_progress:  # an upload over another link
            self._ack(source, mavlink.MAV_MISSION_ERROR)
            return
        self.partner = source
        self.mission_type = kind
        if kind not in self.store.lists:
            self._ack(source, mavlink.MAV_MISSION_INVALID)
            return
        count = int(msg.count)
        if count > MAX_COUNT[kind]:
            self._ack(source, mavlink.MAV_MISSION_NO_SPACE)
            return
        if count == 0:
            self.store.replace(kind, [])
            self.uploads += 1
            self._ack(source, mavlink.MAV_MISSION_ACCEPTED)
            return
        self.store.transfer_in_progress = True
        self.state = self.GETLIST
        self.transfer_seq = 0
        self.transfer_count = count
        self.transfer_current = -1
        self._received = []
        self._request(0)

    def _request(self, seq: int) -> None:
        self._time_last_sent = self.clock()
        if self.int_mode:
            msg = self.mav.mission_request_int_encode(*self.partner, seq, self.mission_type)
        else:
            msg = self.mav.mission_request_encode(*self.partner, seq, self.mission_type)
        self.send(msg)

    def on_item_int(self, msg: mavlink.MAVLink_message) -> None:
        self.int_mode = True
        self._on_item_both(msg)

    def on_item(self, msg: mavlink.MAVLink_message) -> None:
        self.int_mode = False
        self._on_item_both(msg)

    def _on_item_both(self, msg: mavlink.MAVLink_message) -> None:
        if not self.for_us(msg):
            return
        if not self._from_partner(msg):
            self._critical("REJ. MIS ITEM: partner id mismatch")
            return
        if int(getattr(msg, "mission_type", MISSION)) != self.mission_type:
            self._ack(self.partner, mavlink.MAV_MISSION_ERROR)
            return
        if self.state == self.IDLE:
            if self.transfer_seq == int(msg.seq) + 1:  # our ACK was lost: it was all here
                self._ack(self.partner, mavlink.MAV_MISSION_ACCEPTED)
            else:
                self._critical("IGN MISSION_ITEM: No transfer")
                self._ack(self.partner, mavlink.MAV_MISSION_ERROR)
            return
        if self.state != self.GETLIST:
            self._critical("IGN MISSION_ITEM: Busy")
            self._ack(self.partner, mavlink.MAV_MISSION_ERROR)
            return
        self._time_last_recv = self.clock()
        if int(msg.seq) != self.transfer_seq:
            return  # not the one asked for: ignored, it will be asked again
        item, result = parse_item(msg, self.int_mode)
        if item is not None:
            if self.mission_type == MISSION and item.command in _NOT_IN_A_MISSION:
                item, result = None, mavlink.MAV_MISSION_ERROR
            elif (self.mission_type == FENCE and item.command in _POLYGON
                  and round(item.param1) < 3):
                item, result = None, mavlink.MAV_MISSION_ERROR  # "Fence: too few vertices"
        if item is None:
            self._critical("IGN MISSION_ITEM: Invalid item")
            self._ack(self.partner, result)
            self._idle()
            self.store.transfer_in_progress = False
            return
        self._received.append(replace(item, mission_type=self.mission_type))
        if item.current:
            self.transfer_current = item.seq
        self.transfer_seq = item.seq + 1
        if self.transfer_seq < self.transfer_count:
            self._request(self.transfer_seq)
            return
        current = self.transfer_current if self.transfer_current >= 0 else None
        self.store.replace(self.mission_type, self._received, current)
        self._idle()
        self.uploads += 1
        self._ack(self.partner, mavlink.MAV_MISSION_ACCEPTED)
        self.store.transfer_in_progress = False

    # --- the rest ------------------------------------------------------------------------
    def on_clear_all(self, msg: mavlink.MAVLink_message) -> None:
        if not self.for_us(msg):
            return
        if self.state != self.IDLE:
            self._critical("WPM: IGN CLEAR CMD: Busy")
            return
        self._time_last_recv = self.clock()
        kind = int(getattr(msg, "mission_type", MISSION))
        self.mission_type = kind
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == ALL:
            for each in (MISSION, FENCE, RALLY):
                self.store.replace(each, [])
        elif kind in self.store.lists:
            self.store.replace(kind, [])
        else:
            self._ack(source, mavlink.MAV_MISSION_ERROR)
            return
        self._ack(source, mavlink.MAV_MISSION_ACCEPTED)

    def on_set_current(self, msg: mavlink.MAVLink_message) -> None:
        if not self.for_us(msg):
            return
        if self.state != self.IDLE:
            self._critical("WPM: IGN WP CURR CMD: Busy")
            return
        self._time_last_recv = self.clock()
        if not self.store.set_current(int(msg.seq)):
            self._critical("WPM: WP CURR CMD: Not in list")

    def handle(self, msg: mavlink.MAVLink_message) -> bool:
        """Handle one mission message; False if it is not one."""
        handler = self.handlers.get(msg.get_type())
        if handler is None:
            return False
        if msg.get_type() not in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
            self._settle()
        handler(msg)
        return True

    def _settle(self) -> None:
        """A download whose last item went out is done, ACK or not (MAVProxy sends none)."""
        if self.state == self.SENDLIST and self.transfer_seq >= self.transfer_count:
            self.downloads += 1
            self._idle()

    # --- periodic ------------------------------------------------------------------------
    def tick(self, now_s: float, progress: MissionProgress) -> None:
        """Retries and timeouts (wall clock); MISSION_CURRENT and MISSION_ITEM_REACHED
        (simulated time), as PX4's ``MavlinkMissionManager::send()``."""
        count = self.store.count(MISSION)
        if progress.current != self._last_current:
            self._last_current = progress.current
            if count > 0:
                self._send_current(progress)
        if progress.reached != self._last_reached:
            self._last_reached = progress.reached
            self._reached_sent = 0
            if count > 0 and progress.reached >= 0:
                self.send(self.mav.mission_item_reached_encode(progress.reached))
        if now_s + 1e-9 >= self._next_current_s:
            self._next_current_s = now_s + MISSION_CURRENT_PERIOD_S
            self._send_current(progress)
            if count > 0 and progress.reached >= 0 and self._reached_sent < REACHED_REPEATS:
                self.send(self.mav.mission_item_reached_encode(progress.reached))
                self._reached_sent += 1
        wall = self.clock()
        if self.state == self.GETLIST and wall - self._time_last_sent > RETRY_TIMEOUT_S:
            self._request(self.transfer_seq)  # ask again
        if self.state != self.IDLE and wall - self._time_last_recv > PROTOCOL_TIMEOUT_S:
            if self.state == self.SENDLIST and self.transfer_seq >= self.transfer_count:
                self._settle()  # all sent, no ACK: done, not timed out
                return
            self._critical("Operation timeout")
            if self.state == self.GETLIST:
                self.store.transfer_in_progress = False
            self._idle()

    def _send_current(self, progress: MissionProgress) -> None:
        count = self.store.count(MISSION)
        self.send(self.mav.mission_current_encode(
            progress.current, count if count > 0 else 65535, progress.state, 0))
