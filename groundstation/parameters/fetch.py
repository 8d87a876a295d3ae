"""A vehicle's parameters, fetched in the background of the live station, as QGroundControl
fetches them when it connects: PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for what
the stream missed, without ever blocking the station's loop.

:class:`ParamTable` is what has been heard (by index and name, with the vehicle's count);
every PARAM_VALUE from the vehicle's autopilot fills it, whoever asked (a QGroundControl
sharing the link through ``--out`` fills it too). :class:`ParamFetch` decides what to ask
next. The raw PARAM_VALUE frames are recorded like all others, so a recording carries the
parameters (the log readers take them from there).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from flightdata.mavlink.dialect import MavlinkMessage, mavlink
from flightdata.mavlink.param_values import INT_TYPES, decode_value, format_value, param_name

NO_INDEX = 0xFFFF  # PARAM_VALUE's param_index for a value not sent by index


@dataclass(frozen=True)
class ParamFetchConfig:
    enabled: bool = True
    #: no PARAM_VALUE for this long: ask again (the list, or the missing indices)
    stall_s: float = 1.0
    #: missing indices asked for in one round (a radio carries a few hundred messages/s)
    missing_per_round: int = 20
    #: rounds without progress before giving up (the vehicle does not answer)
    patience_rounds: int = 5


@dataclass(frozen=True)
class Param:
    """One parameter as the vehicle reported it."""

    name: str
    value: float  # decoded: an integer type holds an integral float
    param_type: int
    index: int
    count: int

    @property
    def is_integer(self) -> bool:
        return self.param_type in INT_TYPES

    @property
    def text(self) -> str:
        return format_value(self.value, self.param_type)


class ParamTable:
    """The parameters heard from one vehicle (the station's fetch and ``aliv params``)."""

    def __init__(self, bytewise: bool) -> None:
        self.bytewise = bytewise  # PX4 packs integers' bytes into PARAM_VALUE's float
        self.by_name: dict[str, Param] = {}
        self.by_index: dict[int, str] = {}
        self.count: int | None = None

    def take(self, msg: MavlinkMessage) -> Param:
        name = param_name(msg.param_id)
        value = decode_value(msg.param_value, msg.param_type, self.bytewise)
        entry = Param(name, value, msg.param_type, msg.param_index, msg.param_count)
        self.by_name[name] = entry
        if 0 < msg.param_count < NO_INDEX:
            self.count = msg.param_count
        if 0 <= msg.param_index < min(self.count or NO_INDEX, NO_INDEX):
            self.by_index[msg.param_index] = name
        return entry

    @property
    def complete(self) -> bool:
        return self.count is not None and len(self.by_index) >= self.count

    def missing(self) -> list[int]:
        """The indices not heard yet (none known before the count is)."""
        return [] if self.count is None else [
            i for i in range(self.count) if i not in self.by_index]

    def values(self) -> dict[str, float]:
        return {name: e.value for name, e in sorted(self.by_name.items())}


Send = Callable[[mavlink.MAVLink_message], None]


class ParamFetch:
    """Fetching one vehicle's parameters, a step at a time (:meth:`service`)."""

    def __init__(self, sysid: int, compid: int, autopilot: int, config: ParamFetchConfig,
                 t: float) -> None:
        self.sysid, self.compid = sysid, compid
        self.config = config
        self.table = ParamTable(bytewise=autopilot == mavlink.MAV_AUTOPILOT_PX4)
        self.started_t = t
        self.last_news_t = -float("inf")
        self._asked_t = -float("inf")
        self._rounds_without_news = 0
        self._had = 0
        self.gave_up = False
        self.reported = False

    @property
    def done(self) -> bool:
        return self.table.complete or self.gave_up

    def take(self, msg: MavlinkMessage, t: float) -> None:
        self.table.take(msg)
        self.last_news_t = t

    def service(self, send: Send, t: float) -> None:
        """Ask for what is missing when the stream of values has stalled."""
        if self.done or t - max(self.last_news_t, self._asked_t) < self.config.stall_s:
            return
        heard = len(self.table.by_index)
        self._rounds_without_news = 0 if heard > self._had else self._rounds_without_news + 1
        self._had = heard
        if self._rounds_without_news > self.config.patience_rounds:
            self.gave_up = True
            return
        if self.table.count is None:
            send(mavlink.MAVLink_param_request_list_message(self.sysid, self.compid))
        else:
            for i in self.table.missing()[:self.config.missing_per_round]:
                send(mavlink.MAVLink_param_request_read_message(self.sysid, self.compid,
                                                                b"", i))
        self._asked_t = t

    def status(self) -> dict[str, Any]:
        return {"received": len(self.table.by_index), "count": self.table.count,
                "complete": self.table.complete, "gave_up": self.gave_up}
