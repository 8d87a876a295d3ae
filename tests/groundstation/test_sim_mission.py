"""``aliv sim`` as PX4 SITL serves a ground station and an API: the mission protocol and the
missions flown, reposition and Return, the operator over the scenario pilot, the ground mode,
the streams of both links, the firmware version, FTP's NAKs and the truth switch.

pymavlink plays the peers, on the ground-station link and on the API link at once. The
vehicle is stepped by the test (as ``tests/groundstation/test_autopilot.py`` does): a
message the test sends is handled before the next step, so results are exact and do not
depend on the machine. Flights are judged by the simulator's truth. Every endpoint and socket
a test opens is closed by it.

PX4's behaviour the tests hold to is cited where it is checked; the sources are named in the
docstrings of ``groundstation/autopilot/mission.py``, ``navigator.py``, ``commands.py``,
``streams.py`` and ``ftp.py``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aliv.main import main
from analysis.model.state import X_POS, Y_POS, Z_POS
from flightdata.mavlink.dialect import mavlink, px4_mode_name
from groundstation.autopilot.endpoint import EndpointConfig, SimSettings, build_simulation
from groundstation.autopilot.mission import RETRY_TIMEOUT_S
from groundstation.autopilot.streams import STREAMS
from groundstation.hil.messages import Home
from groundstation.link.ftp_protocol import (
    CMD_BURST_READ_FILE,
    CMD_CREATE_FILE,
    CMD_LIST_DIRECTORY,
    CMD_NONE,
    CMD_OPEN_FILE_RO,
    ERR_EOF,
    ERR_FAIL_ERRNO,
    ERR_FILE_NOT_FOUND,
    ERR_INVALID_SESSION,
    ERR_UNKNOWN_COMMAND,
    HEADER,
    RSP_ACK,
    RSP_NAK,
)
from groundstation.link.protocol import free_udp_port, open_connection
from tests.helpers import MavlinkInbox, closing_factory, wait_for

LINK_TIMEOUT_S = 30.0  # ends a test that would hang; never a measurement
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
SITE = Home()
QUIET = dict.fromkeys(STREAMS, 0.0)  # a test turns on what it measures


class Peer(MavlinkInbox):
    """A pymavlink ground station (or API program) on one of the vehicle's links."""

    def __init__(self, sim: Sim, conn) -> None:
        self.sim = sim
        self.conn = self.inbox_conn = conn
        self.inbox: list = []

    def serve(self) -> None:  # the test steps the vehicle's links itself
        self.sim.ep.service_link(wait_s=0.002)

    def idle(self) -> None:
        self.conn.select(0.01)

    @property
    def mav(self):
        return self.conn.mav

    def command(self, command: int, *params: float):
        p = list(params) + [math.nan] * (7 - len(params))
        self.mav.command_long_send(1, 1, command, 0, *p)
        return self.expect("COMMAND_ACK", lambda m: m.command == command)

    def command_int(self, command: int, frame: int, *params: float, x: int, y: int, z: float):
        p = list(params) + [math.nan] * (4 - len(params))
        self.mav.command_int_send(1, 1, frame, command, 0, 0, *p, x, y, z)
        return self.expect("COMMAND_ACK", lambda m: m.command == command)

    def set_mode(self, main: int, sub: int = 0):
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, main, sub)

    def upload(self, items: list[tuple], mission_type: int = 0) -> int:
        """The mission protocol's upload, as a client does it; the MISSION_ACK's result."""
        self.mav.mission_count_send(1, 1, len(items), mission_type)
        while True:
            msg = self.expect("MISSION_REQUEST_INT" if items else "MISSION_ACK",
                              lambda m: True)
            if msg.get_type() == "MISSION_ACK":
                return msg.type
            self.mav.mission_item_int_send(1, 1, msg.seq, *items[msg.seq], mission_type)
            if msg.seq == len(items) - 1:
                return self.expect("MISSION_ACK").type

    def download(self, mission_type: int = 0) -> list:
        self.mav.mission_request_list_send(1, 1, mission_type)
        count = self.expect("MISSION_COUNT").count
        items = []
        for seq in range(count):
            self.mav.mission_request_int_send(1, 1, seq, mission_type)
            items.append(self.expect("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s))
        self.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type)
        return items


class Sim:
    """The simulated vehicle with a peer on the ground-station link and one on the API link."""

    def __init__(self, seed: int = 0, rates: dict | None = None,
                 api_rates: dict | None = None, truth: bool = False,
                 scenario: str | None = None, quiet: bool = True) -> None:
        gport, aport = free_udp_port(), free_udp_port()
        gcs = open_connection(f"udpin:127.0.0.1:{gport}", 255, 190)
        api = open_connection(f"udpin:127.0.0.1:{aport}", 245, 158)
        gcs_rates = dict(QUIET) if quiet else {}
        if truth:
            gcs_rates.pop("HIL_STATE_QUATERNION", None)  # the switch's own rate
        gcs_rates.update(rates or {})
        api_rate_map = dict(QUIET) if quiet else {}
        api_rate_map.update(api_rates or {})
        self.ep = build_simulation(SimSettings(
            connect=f"udpout:127.0.0.1:{gport}", api=f"udpout:127.0.0.1:{aport}", seed=seed,
            scenario=scenario,
            endpoint=EndpointConfig(rates_hz=tuple(gcs_rates.items()),
                                    api_rates_hz=tuple(api_rate_map.items()), truth=truth)))
        self.gcs = Peer(self, gcs)
        self.api = Peer(self, api)
        self.ep.step()  # the first HEARTBEAT, from which each peer learns the address
        self.gcs.expect("HEARTBEAT")
        self.api.expect("HEARTBEAT")

    @property
    def c(self):
        return self.ep.source.controller

    @property
    def time_s(self) -> float:
        return self.ep.source.time_s

    @property
    def truth(self) -> np.ndarray:
        return self.ep.source.truth

    def mode(self) -> str:
        return self.ep.px4_mode()

    def run_until(self, t_s: float) -> None:
        while self.time_s < t_s - 1e-9:
            self.ep.step()

    def run_for(self, s: float) -> None:
        self.run_until(self.time_s + s)

    def run_while(self, busy, limit_s: float, every=None) -> None:
        end = self.time_s + limit_s
        while busy():
            assert self.time_s < end, f"still busy after {limit_s} s ({self.c.events[-5:]})"
            self.ep.step()
            if every is not None:
                every()

    def take_off(self, altitude_m: float = 2.5) -> None:
        self.run_until(0.4)  # the estimator is ready after 50 IMU samples
        assert self.gcs.command(400, 1).result == mavlink.MAV_RESULT_ACCEPTED
        if altitude_m != 2.5:
            amsl = self.ep.telemetry.home_amsl_m() + altitude_m
            assert self.gcs.command(22, *([math.nan] * 6), amsl).result == 0
        else:
            assert self.gcs.command(22).result == mavlink.MAV_RESULT_ACCEPTED
        self.run_while(lambda: self.c.mode != "hold", 30.0)

    def close(self) -> None:
        self.ep.close()
        self.gcs.conn.close()
        self.api.conn.close()


@pytest.fixture
def sim():
    yield from closing_factory(Sim)


def latlon(north_m: float, east_m: float) -> tuple[int, int]:
    lat, lon, _ = SITE.to_geodetic(north_m, east_m, 0.0)
    return lat, lon


def waypoint(north_m: float, east_m: float, alt_m: float, command=16, hold_s: float = 0.5,
             radius_m: float = 1.0) -> tuple:
    """MISSION_ITEM_INT fields after seq: frame .. z (relative altitude), as MAVSDK makes a
    waypoint (hold 0.5 s, acceptance 1 m, yaw NaN)."""
    lat, lon = latlon(north_m, east_m)
    return (REL, command, 0, 1, hold_s, radius_m, 0.0, math.nan, lat, lon, alt_m)


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-6, abs=1e-6)


# --- the protocol ---------------------------------------------------------------------------
def test_upload_then_download_gives_back_the_plan_and_fence_rally_are_empty(sim):
    s = sim()
    plan = [waypoint(0, 0, 5, command=mavlink.MAV_CMD_NAV_TAKEOFF),
            waypoint(8, 0, 5), waypoint(8, 8, 6), waypoint(0, 8, 6),
            (mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1.0, 2.0,
             -1.0, 0.0, 0, 0, math.nan),
            waypoint(0, 0, 5)]
    assert s.gcs.upload(plan) == mavlink.MAV_MISSION_ACCEPTED
    back = s.gcs.download()
    assert [m.seq for m in back] == list(range(len(plan)))
    for sent, got in zip(plan, back, strict=True):
        frame, command, _current, autocontinue, p1, p2, p3, p4, x, y, z = sent
        assert (got.frame, got.command, got.autocontinue, got.x, got.y) == \
            (frame, command, autocontinue, x, y)
        for a, b in ((p1, got.param1), (p2, got.param2), (p3, got.param3), (p4, got.param4),
                     (z, got.z)):
            assert _same(a, b)
    assert back[0].current == 1 and not any(m.current for m in back[1:])
    # QGroundControl's connect sequence asks for the geofence and the rally points too
    for kind in (mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
        s.gcs.mav.mission_request_list_send(1, 1, kind)
        count = s.gcs.expect("MISSION_COUNT", lambda m, k=kind: m.mission_type == k)
        assert count.count == 0
    s.run_for(1.1)  # MISSION_CURRENT once a second (PX4's _slow_rate_limiter)
    current = s.gcs.all_of("MISSION_CURRENT")[-1]
    assert (current.seq, current.total) == (0, len(plan))
    assert current.mission_state == mavlink.MISSION_STATE_NOT_STARTED
    assert s.ep.summary()["mission"]["mission"] == len(plan)
    # the same store on the API link (PX4's dataman behind every MAVLink instance)
    assert len(s.api.download()) == len(plan)
    # MISSION_COUNT 0 clears, and so does MISSION_CLEAR_ALL
    assert s.gcs.upload([]) == mavlink.MAV_MISSION_ACCEPTED
    assert s.gcs.download() == []
    assert s.gcs.upload(plan[:2]) == mavlink.MAV_MISSION_ACCEPTED
    s.gcs.mav.mission_clear_all_send(1, 1, mavlink.MAV_MISSION_TYPE_ALL)
    assert s.gcs.expect("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    assert s.ep.store.count(0) == 0


def test_the_old_float_items_work_too(sim):
    s = sim()
    lat, lon = latlon(3.0, -2.0)
    s.gcs.mav.mission_count_send(1, 1, 1, 0)
    assert s.gcs.expect("MISSION_REQUEST_INT").seq == 0
    s.gcs.mav.mission_item_send(1, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 16, 0, 1,
                                0.0, 2.0, 0.0, 0.0, lat / 1e7, lon / 1e7, 4.0, 0)
    assert s.gcs.expect("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    s.gcs.mav.mission_request_list_send(1, 1, 0)
    assert s.gcs.expect("MISSION_COUNT").count == 1
    s.gcs.mav.mission_request_send(1, 1, 0, 0)  # float request: a float item
    item = s.gcs.expect("MISSION_ITEM")
    assert item.x == pytest.approx(lat / 1e7, abs=2e-7) and item.z == 4.0


def test_protocol_errors_are_answered_as_px4_answers_them(sim):
    s = sim()
    g = s.gcs
    # a frame PX4 does not take (body offset), a fence vertex in a mission, too many items
    assert g.upload([(mavlink.MAV_FRAME_BODY_FRD, 16, 0, 1, 0, 0, 0, 0, 0, 0, 5.0)]) == \
        mavlink.MAV_MISSION_UNSUPPORTED_FRAME
    fence_vertex = (REL, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 0, 1, 4.0, 0, 0,
                    0, *latlon(1, 1), 0.0)
    assert g.upload([fence_vertex]) == mavlink.MAV_MISSION_ERROR
    assert g.upload([(REL, 31000, 0, 1, 0, 0, 0, 0, 0, 0, 5.0)]) == \
        mavlink.MAV_MISSION_UNSUPPORTED  # a command PX4 has not
    g.mav.mission_count_send(1, 1, 501, 0)
    assert g.expect("MISSION_ACK").type == mavlink.MAV_MISSION_NO_SPACE
    # a polygon of three vertices is a fence PX4 stores (fewer is refused)
    fence = [fence_vertex[:4] + (3.0,) + fence_vertex[5:]] * 3
    assert g.upload(fence, mavlink.MAV_MISSION_TYPE_FENCE) == mavlink.MAV_MISSION_ACCEPTED
    assert len(g.download(mavlink.MAV_MISSION_TYPE_FENCE)) == 3
    assert s.ep.store.count(0) == 0  # the mission is untouched by all that
    # one upload at a time, over all links (PX4's static _transfer_in_progress)
    g.mav.mission_count_send(1, 1, 2, 0)
    assert g.expect("MISSION_REQUEST_INT").seq == 0
    s.api.mav.mission_count_send(1, 1, 1, 0)
    assert s.api.expect("MISSION_ACK").type == mavlink.MAV_MISSION_ERROR
    # an item lost: the vehicle asks again after 0.5 s (wall clock: the peer's timers)
    wait_for("the request again",
             lambda: (s.ep.step(), s.ep.links[0].mission.state == "getlist",
                      g.conn.select(RETRY_TIMEOUT_S / 5), g.pull(),
                      [m for m in g.inbox if m.get_type() == "MISSION_REQUEST_INT"])[-1],
             LINK_TIMEOUT_S)
    for seq in (0, 1):
        g.mav.mission_item_int_send(1, 1, seq, *waypoint(seq, 0, 3), 0)
    assert g.expect("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    # a download asked out of order ends with ERROR
    g.all_of("MISSION_REQUEST_INT")
    g.mav.mission_request_list_send(1, 1, 0)
    assert g.expect("MISSION_COUNT").count == 2
    g.mav.mission_request_int_send(1, 1, 1, 0)
    assert g.expect("MISSION_ACK").type == mavlink.MAV_MISSION_ERROR
    assert any("unexpected" in t for t in g.texts())
    # MISSION_SET_CURRENT within the list moves the current item; outside, it says so
    g.mav.mission_set_current_send(1, 1, 1)
    s.ep.service_link(wait_s=0.5)
    assert s.ep.store.current_seq == 1
    g.mav.mission_set_current_send(1, 1, 7)
    s.ep.service_link(wait_s=0.5)
    assert s.ep.store.current_seq == 1
    assert any("Not in list" in t for t in g.texts())


# --- flying it --------------------------------------------------------------------------------
def _fly_mission(s: Sim, plan: list[tuple], limit_s: float = 120.0):
    """Upload, select Mission on the ground, arm (PX4 starts the mission), fly until the
    vehicle is down and disarmed; the reached items with the truth when each was reached."""
    assert s.gcs.upload(plan) == mavlink.MAV_MISSION_ACCEPTED
    s.run_until(0.4)
    assert s.gcs.set_mode(4, 4).result == mavlink.MAV_RESULT_ACCEPTED
    assert s.mode() == "AUTO.MISSION" and not s.c.armed  # selected on the ground
    assert s.gcs.command(400, 1).result == mavlink.MAV_RESULT_ACCEPTED
    reached: list[tuple[int, np.ndarray]] = []
    modes: set[str] = set()

    def watch(every_step: bool = True) -> None:
        if s.c.armed:
            modes.add(s.mode())
        if every_step and s.ep.steps % 25:
            return  # read the link every 0.1 s simulated
        for m in s.gcs.all_of("MISSION_ITEM_REACHED"):
            if not reached or reached[-1][0] != m.seq:
                reached.append((m.seq, s.truth.copy()))

    s.run_while(lambda: s.c.armed, limit_s, watch)
    s.run_for(1.5)
    watch(every_step=False)
    return reached, modes


def test_a_mission_takes_off_flies_its_waypoints_and_lands(sim):
    s = sim(seed=4)
    points = [(0, 0, 4), (8, 0, 4), (8, 8, 5), (0, 8, 5)]
    plan = [waypoint(*points[0], command=mavlink.MAV_CMD_NAV_TAKEOFF)]
    plan += [waypoint(*p) for p in points[1:]]
    plan.append((REL, mavlink.MAV_CMD_NAV_LAND, 0, 1, 0, 0, 0, math.nan, *latlon(0, 0), 0.0))
    reached, modes = _fly_mission(s, plan)
    assert [seq for seq, _ in reached] == list(range(len(plan)))
    # each waypoint reached within its acceptance radius (1 m) and NAV_MC_ALT_RAD (0.8 m),
    # judged by the estimate; by the truth within 1.2 m and 1 m
    for (seq, truth), (north, east, alt) in zip(reached[1:4], points[1:], strict=True):
        assert math.hypot(truth[X_POS] - north, truth[Y_POS] - east) < 1.2, seq
        assert -truth[Z_POS] == pytest.approx(alt, abs=1.0), seq
    assert modes >= {"AUTO.MISSION"} and "AUTO.LOITER" not in modes  # never left the mission
    assert math.hypot(*s.truth[[X_POS, Y_POS]]) < 0.5 and s.truth[Z_POS] == pytest.approx(
        0.0, abs=0.02)
    assert not s.c.armed
    assert s.mode() == "AUTO.MISSION"  # on the ground in the mode selected, as PX4
    assert any("Mission finished" in t for t in s.gcs.texts())


def test_a_mission_from_the_air_ends_holding_in_mission_and_hold_pauses_it(sim):
    s = sim(seed=5)
    s.take_off()
    plan = [waypoint(5, 0, 3), waypoint(5, 5, 3), waypoint(0, 5, 3)]
    assert s.gcs.upload(plan) == mavlink.MAV_MISSION_ACCEPTED
    assert s.gcs.set_mode(4, 4).result == mavlink.MAV_RESULT_ACCEPTED
    s.run_while(lambda: s.ep.store.current_seq < 1, 30.0)
    assert s.gcs.set_mode(4, 3).result == mavlink.MAV_RESULT_ACCEPTED  # Hold: paused
    paused_at = s.truth[[X_POS, Y_POS]].copy()
    s.run_for(3.0)
    assert s.mode() == "AUTO.LOITER"
    assert np.linalg.norm(s.truth[[X_POS, Y_POS]] - paused_at) < 1.0
    assert s.ep.navigator.mission_state() == mavlink.MISSION_STATE_PAUSED
    assert s.gcs.set_mode(4, 4).result == mavlink.MAV_RESULT_ACCEPTED  # resumes at item 1
    s.run_while(lambda: s.ep.navigator.mission_state() != mavlink.MISSION_STATE_COMPLETE,
                60.0)
    s.run_for(2.0)
    assert s.mode() == "AUTO.MISSION" and s.c.armed and s.c.mode == "hold"
    assert np.linalg.norm(s.truth[[X_POS, Y_POS]] - [0, 5]) < 0.6
    assert s.ep.navigator.progress.reached == 2


def test_mission_do_items_speed_jump_and_a_return_item(sim):
    """DO_CHANGE_SPEED sets the cruise speed, DO_JUMP repeats, NAV_RETURN_TO_LAUNCH leaves
    the mission for Return (MAVSDK: PX4 sends no MISSION_ITEM_REACHED for it)."""
    s = sim(seed=9)
    speed = (mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1.0, 1.5,
             -1.0, 0.0, 0, 0, math.nan)
    jump = (mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_JUMP, 0, 1, 1.0, 1.0, 0, 0, 0, 0,
            math.nan)  # back to item 1, once
    rtl = (mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 1, 0, 0, 0, 0,
           0, 0, math.nan)
    plan = [speed, waypoint(4, 0, 3), waypoint(4, 4, 3), jump, rtl]
    assert s.gcs.upload(plan) == mavlink.MAV_MISSION_ACCEPTED
    s.take_off()
    assert s.gcs.command(mavlink.MAV_CMD_MISSION_START, 0).result == mavlink.MAV_RESULT_ACCEPTED
    visits: list[int] = []
    modes: set[str] = set()

    def watch() -> None:
        modes.add(s.mode())
        reached = s.ep.navigator.progress.reached
        if reached >= 0 and (not visits or visits[-1] != reached):
            visits.append(reached)

    s.run_while(lambda: s.c.armed, 120.0, lambda: s.c.armed and watch())
    assert visits == [0, 1, 2, 1, 2, 3]  # the jump flew items 1 and 2 twice
    assert s.ep.navigator.limits.cruise_m_s == 1.5
    assert {"AUTO.MISSION", "AUTO.RTL"} <= modes
    assert math.hypot(*s.truth[[X_POS, Y_POS]]) < 0.5  # returned home and landed


def test_reposition_from_offboard_takes_the_vehicle_to_hold(sim):
    s = sim(seed=10)
    s.take_off()
    mask = (0b111 << 3) | (0b111 << 6) | (1 << 10) | (1 << 11)
    s.gcs.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask,
                                                 0, 0, -2.5, 0, 0, 0, 0, 0, 0, 0, 0)
    s.ep.service_link(wait_s=0.5)
    assert s.gcs.set_mode(6).result == mavlink.MAV_RESULT_ACCEPTED
    assert s.mode() == "OFFBOARD"
    lat, lon = latlon(-3.0, 2.0)
    ack = s.gcs.command_int(mavlink.MAV_CMD_DO_REPOSITION, REL, -1, 1, x=lat, y=lon, z=3.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and s.mode() == "AUTO.LOITER"
    s.run_for(10.0)
    assert s.truth[[X_POS, Y_POS, Z_POS]] == pytest.approx([-3.0, 2.0, -3.0], abs=0.5)
    assert s.mode() == "AUTO.LOITER" and s.c.mode == "hold"


def test_mission_mode_without_a_mission_is_refused_in_the_air(sim):
    s = sim()
    s.take_off()
    ack = s.gcs.set_mode(4, 4)
    assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert s.mode() == "AUTO.LOITER"


# --- reposition and return ---------------------------------------------------------------------
def test_reposition_flies_to_the_point_in_hold_and_return_lands_at_home(sim):
    s = sim(seed=6)
    s.take_off()
    lat, lon = latlon(6.0, -4.0)
    home_amsl = s.ep.telemetry.home_amsl_m()
    # QGroundControl's "Go to location" without the mode-change flag: PX4 says UNSUPPORTED
    ack = s.gcs.command_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_INT, -1, 0,
                            x=lat, y=lon, z=home_amsl + 4.0)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    ack = s.gcs.command_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_INT, -1,
                            mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, x=lat, y=lon,
                            z=home_amsl + 4.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and s.mode() == "AUTO.LOITER"
    s.run_for(15.0)
    assert s.truth[[X_POS, Y_POS, Z_POS]] == pytest.approx([6.0, -4.0, -4.0], abs=0.5)
    # "Change altitude": the altitude alone, relative to home, the position kept
    ack = s.gcs.command_int(mavlink.MAV_CMD_DO_REPOSITION, REL, -1,
                            mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
                            x=2**31 - 1, y=2**31 - 1, z=6.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    s.run_for(8.0)
    assert s.truth[[X_POS, Y_POS, Z_POS]] == pytest.approx([6.0, -4.0, -6.0], abs=0.5)
    # Return: home at the altitude flown (above MIS_TAKEOFF_ALT), then land there
    modes: set[str] = set()
    assert s.gcs.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == \
        mavlink.MAV_RESULT_ACCEPTED
    assert s.mode() == "AUTO.RTL"
    s.run_while(lambda: s.c.armed, 60.0, lambda: s.c.armed and modes.add(s.mode()))
    assert modes == {"AUTO.RTL"}  # climb, home, land: all in Return
    assert math.hypot(*s.truth[[X_POS, Y_POS]]) < 0.5
    assert s.truth[Z_POS] == pytest.approx(0.0, abs=0.02)
    s.run_for(0.5)
    assert s.mode() == "AUTO.LOITER"  # on the ground: Hold, the mode last selected
    # Return on the ground is refused
    assert s.gcs.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == \
        mavlink.MAV_RESULT_DENIED


def test_return_by_mode_as_mavsdk_asks_and_landing_is_overridden(sim):
    s = sim(seed=7)
    s.take_off()
    assert s.gcs.command(mavlink.MAV_CMD_NAV_LAND).result == mavlink.MAV_RESULT_ACCEPTED
    s.run_for(3.0)
    low = -s.truth[Z_POS]
    assert s.gcs.set_mode(4, 5).result == mavlink.MAV_RESULT_ACCEPTED  # AUTO.RTL
    heights: list[float] = []
    s.run_while(lambda: s.c.armed, 60.0, lambda: heights.append(-s.truth[Z_POS]))
    # back up towards the return altitude (MIS_TAKEOFF_ALT above home) before landing again;
    # it counts as reached within NAV_MC_ALT_RAD (0.8 m), as PX4's does, so how far the climb
    # goes before the leg home depends on how the descent was caught
    assert low < 2.2 and max(heights) > low + 0.1
    assert max(heights) == pytest.approx(2.5, abs=0.4)
    assert math.hypot(*s.truth[[X_POS, Y_POS]]) < 0.5


# --- the operator over the scenario pilot -------------------------------------------------------
@pytest.mark.parametrize("action", ["hold", "reposition", "return", "land"])
def test_an_operator_command_wins_over_the_scenario_pilot(sim, action):
    s = sim(seed=8, scenario="att-step-roll")
    s.run_while(lambda: s.c.mode != "manoeuvre" or s.ep.pilot.state != "flying", 40.0)
    s.run_for(1.0)
    if action == "hold":
        ack = s.gcs.set_mode(4, 3)
    elif action == "reposition":
        ack = s.gcs.command_int(mavlink.MAV_CMD_DO_REPOSITION, REL, -1, 1,
                                x=latlon(3, 3)[0], y=latlon(3, 3)[1], z=3.0)
    elif action == "return":
        ack = s.gcs.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    else:
        ack = s.gcs.command(mavlink.MAV_CMD_NAV_LAND)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert s.ep.pilot.state == "handed-over" and not s.ep.pilot.active
    assert any("took over" in t for t in s.gcs.texts())
    flown = s.ep.pilot.flown
    started = len(s.c.events)
    s.run_for(12.0)
    assert s.ep.pilot.flown == flown
    assert not any("manoeuvre att-step" in e or "manoeuvre return" in e
                   for e in s.c.events[started:])  # the pilot flew nothing more
    expected = {"hold": "AUTO.LOITER", "reposition": "AUTO.LOITER", "return": "AUTO.RTL",
                "land": "AUTO.LAND"}[action]
    if action in ("return", "land"):
        assert not s.c.armed or s.mode() == expected
    else:
        assert s.mode() == expected and s.c.mode == "hold"


# --- what a ground station sees -----------------------------------------------------------------
def test_on_the_ground_it_reports_hold_and_health_without_a_fence_breach(sim):
    s = sim(rates={"SYS_STATUS": 1.0})
    s.ep.send_heartbeat()
    beat = s.gcs.expect("HEARTBEAT")
    assert px4_mode_name(beat.custom_mode) == "AUTO.LOITER"  # PX4's UserModeIntention
    assert beat.base_mode & mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    assert not beat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    s.run_for(1.1)
    status = s.gcs.all_of("SYS_STATUS")[-1]
    fence = mavlink.MAV_SYS_STATUS_GEOFENCE
    gps = mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert status.onboard_control_sensors_health & fence  # no breach (MAVProxy reads it)
    assert not status.onboard_control_sensors_present & fence
    assert status.onboard_control_sensors_present & gps and \
        status.onboard_control_sensors_health & gps
    assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert status.battery_remaining == 100
    # BATTERY_STATUS asked for: given, not DENIED
    ack = s.gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    battery = s.gcs.expect("BATTERY_STATUS")
    assert battery.voltages[0] == pytest.approx(16_800, abs=100) and battery.voltages[1] == 65535
    assert battery.battery_remaining == 100 and battery.temperature == 32767
    for msg_id, kind in ((mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, "GPS_RAW_INT"),
                         (mavlink.MAVLINK_MSG_ID_VFR_HUD, "VFR_HUD"),
                         (mavlink.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION"),
                         (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, "EXTENDED_SYS_STATE")):
        assert s.gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id).result == 0
        s.gcs.expect(kind)
    s.gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT)
    fix = s.gcs.expect("GPS_RAW_INT")
    assert fix.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX and fix.satellites_visible >= 6
    assert fix.lat == pytest.approx(38.7369e7, abs=100)


def _rates(s: Sim, seconds: float) -> tuple[dict[str, float], dict[str, float]]:
    """Messages per simulated second on each link (ground station, API), by type."""
    counts: tuple[dict[str, int], dict[str, int]] = ({}, {})
    end = s.time_s + seconds
    while s.time_s < end - 1e-9:
        s.run_for(0.2)
        for peer, count in zip((s.gcs, s.api), counts, strict=True):
            peer.pull()
            for m in peer.inbox:
                count[m.get_type()] = count.get(m.get_type(), 0) + 1
            peer.inbox.clear()
    return tuple({k: v / seconds for k, v in c.items()} for c in counts)


def test_each_link_streams_as_px4_sitl_does(sim):
    """The ground-station link: PX4's "normal" rates with SITL's 50 Hz attitude; the API
    link: PX4's "onboard" rates. No truth unless asked."""
    s = sim(quiet=False)
    s.run_for(0.5)
    for peer in (s.gcs, s.api):
        peer.pull()
        peer.inbox.clear()
    gcs, api = _rates(s, 4.0)
    for name, hz in (("GPS_RAW_INT", 5), ("VFR_HUD", 4), ("BATTERY_STATUS", 0.5),
                     ("HOME_POSITION", 0.5), ("SYS_STATUS", 1), ("EXTENDED_SYS_STATE", 1),
                     ("ATTITUDE", 50), ("MISSION_CURRENT", 1)):
        assert gcs.get(name, 0) == pytest.approx(hz, abs=0.3), name
    for name, hz in (("ATTITUDE", 100), ("GLOBAL_POSITION_INT", 50), ("SYS_STATUS", 5),
                     ("EXTENDED_SYS_STATE", 5), ("VFR_HUD", 10), ("GPS_RAW_INT", 10)):
        assert api.get(name, 0) == pytest.approx(hz, abs=0.3), name
    assert "HIL_STATE_QUATERNION" not in gcs and "HIL_STATE_QUATERNION" not in api


def test_the_truth_goes_to_the_ground_station_on_the_switch_only(sim):
    s = sim(rates={}, truth=True)
    s.run_for(2.0)
    assert len(s.gcs.all_of("HIL_STATE_QUATERNION")) == pytest.approx(50, abs=1)  # 25 Hz
    assert not s.api.all_of("HIL_STATE_QUATERNION")
    # without the switch, a client may still ask for it (PX4 SITL has the stream)
    quiet = sim()
    ack = quiet.gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                            mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 100_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    quiet.run_for(1.0)
    assert len(quiet.gcs.all_of("HIL_STATE_QUATERNION")) == pytest.approx(10, abs=1)


def test_commands_are_answered_on_the_link_they_came_on(sim):
    s = sim()
    s.run_until(0.4)
    ack = s.api.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE,
                        10_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    s.run_for(1.0)
    assert len(s.api.all_of("ATTITUDE")) == pytest.approx(100, abs=1)
    assert not s.gcs.all_of("ATTITUDE")  # that link's streams are its own
    assert not s.gcs.all_of("COMMAND_ACK")
    assert s.api.command(400, 1).result == mavlink.MAV_RESULT_ACCEPTED
    s.run_for(0.1)
    assert "armed" in s.gcs.texts() and "armed" in s.api.texts()  # on every link
    s.api.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 3.0, mavlink.MAV_PARAM_TYPE_REAL32)
    for peer in (s.api, s.gcs):  # a changed parameter goes out on every link
        assert peer.expect("PARAM_VALUE").param_value == 3.0


def test_autopilot_version_is_a_px4_release(sim):
    s = sim()
    s.gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    version = s.gcs.expect("AUTOPILOT_VERSION")
    sw = version.flight_sw_version
    assert (sw >> 24, (sw >> 16) & 0xFF, (sw >> 8) & 0xFF, sw & 0xFF) == (1, 14, 3, 255)
    # QGroundControl's PX4 plugin: at least 1.4.1 (PX4FirmwarePlugin::_handleAutopilotVersion)
    assert (sw >> 24, (sw >> 16) & 0xFF, (sw >> 8) & 0xFF) >= (1, 4, 1)
    for bit in ("MISSION_INT", "MISSION_FLOAT", "MISSION_FENCE", "MISSION_RALLY", "FTP",
                "MAVLINK2", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE"):
        assert version.capabilities & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit


# --- MAVLink FTP -------------------------------------------------------------------------------
def _ftp(s: Sim, seq: int, opcode: int, path: bytes = b"", session: int = 0,
         offset: int = 0) -> tuple:
    payload = HEADER.pack(seq, session, opcode, len(path), 0, 0, 0, offset) + path
    s.gcs.mav.file_transfer_protocol_send(0, 1, 1, list(payload.ljust(251, b"\0")))
    reply = bytes(s.gcs.expect("FILE_TRANSFER_PROTOCOL").payload)
    r_seq, _session, r_op, size, req_op, _b, _p, _off = HEADER.unpack_from(reply)
    data = reply[HEADER.size:HEADER.size + size]
    return r_seq, r_op, req_op, data


def test_ftp_requests_get_px4s_naks_at_once(sim):
    """MAVProxy's first request (open @PARAM/param.pck) is answered: no timeout. The vehicle's
    one folder is PX4's ``/etc`` (its event definitions, test_sim_events.py)."""
    s = sim()
    assert _ftp(s, 10, CMD_OPEN_FILE_RO, b"@PARAM/param.pck") == \
        (11, RSP_NAK, CMD_OPEN_FILE_RO, bytes([ERR_FILE_NOT_FOUND]))
    assert _ftp(s, 10, CMD_OPEN_FILE_RO, b"@PARAM/param.pck")[0] == 11  # resent: same reply
    assert _ftp(s, 11, CMD_NONE)[1] == RSP_ACK
    assert _ftp(s, 12, CMD_LIST_DIRECTORY, b"/")[3] == b"Detc\0"
    assert _ftp(s, 13, CMD_LIST_DIRECTORY, b"/", offset=1)[3] == bytes([ERR_EOF])  # no more
    assert _ftp(s, 14, CMD_LIST_DIRECTORY, b"/fs/microsd/log")[3] == \
        bytes([ERR_FILE_NOT_FOUND])
    assert _ftp(s, 15, CMD_BURST_READ_FILE, session=3)[3] == bytes([ERR_INVALID_SESSION])
    assert _ftp(s, 16, CMD_CREATE_FILE, b"/x")[3] == bytes([ERR_FAIL_ERRNO, 30])  # EROFS
    assert _ftp(s, 17, 99)[3] == bytes([ERR_UNKNOWN_COMMAND])
    assert s.ep.summary()["ftp"] == {"requests": 9, "naks": 6}


# --- the command line ---------------------------------------------------------------------------
def test_cli_api_none_truth_and_their_errors(capsys):
    port = free_udp_port()
    assert main(["sim", "--connect", f"udpout:127.0.0.1:{port}", "--api", "none", "--truth",
                 "--speed", "inf", "--duration", "1", "--quiet", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert list(data["links"]) == ["gcs"]
    assert data["messages_sent"]["HIL_STATE_QUATERNION"] == pytest.approx(25, abs=1)
    assert data["px4_mode"] == "AUTO.LOITER"
    api = free_udp_port()
    assert main(["sim", "--connect", f"udpout:127.0.0.1:{port}", "--api",
                 f"udpout:127.0.0.1:{api}", "--speed", "inf", "--duration", "1", "--quiet",
                 "--json", "--api-rate", "attitude=20"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["links"]["api"]["connection"] == f"udpout:127.0.0.1:{api}"
    assert data["links"]["api"]["messages_sent"]["ATTITUDE"] == pytest.approx(20, abs=1)
    assert "HIL_STATE_QUATERNION" not in data["messages_sent"]
    for argv, fragment in ((["--api", f"udpout:127.0.0.1:{port}"], "same connection"),
                           (["--api-rate", "NOPE=1"], "--api-rate"),
                           (["--api", "/dev/no-such-port"], "no such serial device")):
        assert main(["sim", "--connect", f"udpout:127.0.0.1:{port}", "--duration", "0.1",
                     *argv]) == 2
        err = capsys.readouterr().err
        assert fragment in err and err.count("\n") == 1

