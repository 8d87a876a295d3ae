"""The MAVLink parameter protocol, client side: read all, get, set, push a file and verify.

* read all: PARAM_REQUEST_LIST, then, when the stream stalls, PARAM_REQUEST_READ by index for
  each index still missing (a radio link drops some), until all ``param_count`` are in.
* get: PARAM_REQUEST_READ by name, re-sent until the PARAM_VALUE comes.
* set: PARAM_SET (re-sent) until the vehicle echoes PARAM_VALUE for that name; the echo holds
  the value the vehicle kept, which may differ (out of range, read-only): reported.
* push: a parameter file, every entry set and then read back and compared.

Integer parameters: PX4 puts the integer's bytes in the float field (byte-wise encoding);
ArduPilot and most others send a float of the same value (C cast). The vehicle's HEARTBEAT
autopilot decides. Nothing is sent to the vehicle but what the caller asks: listing and
getting only read.

Parameter files (:mod:`groundstation.parameters.files`): QGroundControl's ``.params``
(tab-separated ``sysid compid name value type`` under its header), MAVProxy's ``NAME VALUE``
and Mission Planner's ``NAME,VALUE``, told apart by their content. :func:`target_problems`
says when a QGroundControl file is meant for another system or component, :func:`push` refuses
a file whose types are not the vehicle's (QGroundControl skips those lines), :func:`diff`
compares a file with the vehicle, and :func:`params_file_text` writes QGroundControl's format
with the vehicle's ids and types.
"""

from __future__ import annotations

import contextlib
import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from flightdata.mavlink.dialect import mavlink
from flightdata.mavlink.param_values import (
    INT_TYPES,
    TYPE_NAMES,
    decode_value,
    encode_value,
    format_value,
    same_value,
)
from groundstation.link.connection import Link
from groundstation.parameters.fetch import Param, ParamTable
from groundstation.parameters.files import (
    FileEntry,
    ParamFile,
    ParamFileError,
    load_param_file,
    qgc_text,
    type_name,
)

__all__ = ["INT_TYPES", "TYPE_NAMES", "DiffRow", "Param", "ParamClient", "ParamError", "ParamFile",
           "decode_value", "diff", "encode_value", "format_value", "load_file",
           "params_file_text", "push", "read_param_file", "same_value", "target_problems",
           "type_problems"]

class ParamError(ValueError):
    """A parameter problem for the user (unknown name, bad file, no answer): one line."""


@dataclass(frozen=True)
class ParamsConfig:
    timeout_s: float = 10.0
    resend_s: float = 0.5  # a request without an answer is sent again after this
    stall_s: float = 0.3  # a list stream quiet this long: ask for the missing indices
    missing_per_round: int = 16


def coerce_value(name: str, value: float, param_type: int) -> float:
    """The value as the parameter's type holds it, or ParamError."""
    if not math.isfinite(value):
        raise ParamError(f"{name}: {value} is not a finite number")
    fmt = INT_TYPES.get(param_type)
    if fmt is None:
        return value
    if value != int(value):
        raise ParamError(f"{name} is an integer parameter ({TYPE_NAMES[param_type]}); "
                         f"{value:g} is not an integer")
    try:
        struct.pack(fmt, int(value))
    except struct.error:
        raise ParamError(f"{name}: {int(value)} is out of range for "
                         f"{TYPE_NAMES[param_type]}") from None
    return float(int(value))


# --- files ----------------------------------------------------------------------------
def load_file(path: str | Path) -> ParamFile:
    """A parameter file in any of the three formats; ParamError (naming the file and the
    line) if it is not one."""
    try:
        return load_param_file(path)
    except ParamFileError as exc:
        raise ParamError(str(exc)) from None


def read_param_file(path: str | Path) -> list[tuple[str, float]]:
    """Entries of a parameter file in order; ParamError (with the line) if it is not one."""
    return load_file(path).values()


# --- the client -------------------------------------------------------------------------
@dataclass(frozen=True)
class Target:
    sysid: int
    compid: int
    autopilot: int

    @property
    def bytewise(self) -> bool:
        return self.autopilot == mavlink.MAV_AUTOPILOT_PX4


def find_vehicle(link: Link, timeout_s: float, sysid: int | None = None,
                 clock: Callable[[], float] = time.monotonic) -> Target:
    """Wait for a vehicle's HEARTBEAT (of system ``sysid`` if given), sending ours."""
    deadline = clock() + timeout_s
    while clock() < deadline:
        link.service(clock())
        if not link.wait(min(0.1, max(0.0, deadline - clock()))):
            continue
        while chunk := link.read():
            for m in link.parse(chunk):
                if (m._type == "HEARTBEAT" and m.type != mavlink.MAV_TYPE_GCS
                        and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID
                        and (sysid is None or m.get_srcSystem() == sysid)):
                    return Target(m.get_srcSystem(), m.get_srcComponent(), m.autopilot)
    who = f"system {sysid}" if sysid is not None else "a vehicle"
    raise ParamError(f"no heartbeat from {who} on {link.name} within {timeout_s:g} s")


class ParamClient:
    """Parameters of one vehicle over a :class:`Link`."""

    def __init__(self, link: Link, target: Target, config: ParamsConfig | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.link = link
        self.target = target
        self.config = config or ParamsConfig()
        self.clock = clock
        self.table = ParamTable(target.bytewise)  # everything heard so far
        self._heard: dict[str, int] = {}  # name -> PARAM_VALUEs received (for echoes)

    @property
    def params(self) -> dict[str, Param]:
        return self.table.by_name

    @property
    def count(self) -> int | None:
        return self.table.count

    # --- receiving ---------------------------------------------------------------------
    def _pump(self, timeout: float) -> int:
        """Take what arrives within ``timeout``; returns PARAM_VALUEs received."""
        self.link.service(self.clock())
        got = 0
        if self.link.wait(timeout):
            while chunk := self.link.read():
                for m in self.link.parse(chunk):
                    if (m._type == "PARAM_VALUE" and m.get_srcSystem() == self.target.sysid
                            and m.get_srcComponent() == self.target.compid):
                        self._on_value(m)
                        got += 1
        return got

    def _on_value(self, m) -> None:
        name = self.table.take(m).name
        self._heard[name] = self._heard.get(name, 0) + 1

    # --- requests ----------------------------------------------------------------------
    def fetch_all(self, timeout_s: float | None = None) -> dict[str, Param]:
        """Every parameter of the vehicle, by name (ParamError if some never came)."""
        cfg = self.config
        timeout_s = cfg.timeout_s if timeout_s is None else timeout_s
        mav, tgt = self.link.mav, self.target
        deadline = self.clock() + timeout_s
        mav.param_request_list_send(tgt.sysid, tgt.compid)
        last_news = self.clock()
        while self.clock() < deadline:
            if self.table.complete:
                return dict(self.params)
            if self._pump(0.02):
                last_news = self.clock()
            elif self.clock() - last_news > (cfg.stall_s if self.count else cfg.resend_s):
                if self.count is None:
                    mav.param_request_list_send(tgt.sysid, tgt.compid)
                else:
                    for i in self.table.missing()[:cfg.missing_per_round]:
                        mav.param_request_read_send(tgt.sysid, tgt.compid, b"", i)
                last_news = self.clock()
        have = len(self.table.by_index)
        raise ParamError(f"received {have} of {self.count if self.count else '?'} parameters "
                         f"within {timeout_s:g} s")

    def get(self, name: str, timeout_s: float | None = None) -> Param:
        """One parameter, read from the vehicle now (ParamError if it does not answer)."""
        timeout_s = self.config.timeout_s if timeout_s is None else timeout_s
        before = self._heard.get(name, 0)
        self._until(lambda: self._heard.get(name, 0) > before,
                    lambda: self.link.mav.param_request_read_send(
                        self.target.sysid, self.target.compid, name.encode("ascii"), -1),
                    timeout_s)
        if self._heard.get(name, 0) <= before:
            raise ParamError(f"no parameter {name} (the vehicle did not answer within "
                             f"{timeout_s:g} s)")
        return self.params[name]

    def set(self, name: str, value: float, param_type: int | None = None,
            timeout_s: float | None = None) -> Param:
        """Set and return the value the vehicle echoes (it may keep a different one)."""
        timeout_s = self.config.timeout_s if timeout_s is None else timeout_s
        if param_type is None:
            known = self.params.get(name) or self.get(name, timeout_s)
            param_type = known.param_type
        value = coerce_value(name, value, param_type)
        raw = encode_value(value, param_type, self.target.bytewise)
        before = self._heard.get(name, 0)
        self._until(lambda: self._heard.get(name, 0) > before,
                    lambda: self.link.mav.param_set_send(
                        self.target.sysid, self.target.compid, name.encode("ascii"), raw,
                        param_type),
                    timeout_s)
        if self._heard.get(name, 0) <= before:
            raise ParamError(f"{name}: the vehicle did not answer the set within "
                             f"{timeout_s:g} s")
        return self.params[name]

    def _until(self, done: Callable[[], bool], send: Callable[[], None],
               timeout_s: float) -> None:
        deadline = self.clock() + timeout_s
        next_send = self.clock()
        while not done() and self.clock() < deadline:
            if self.clock() >= next_send:
                send()
                next_send = self.clock() + self.config.resend_s
            self._pump(0.02)


@dataclass(frozen=True)
class PushResult:
    name: str
    wanted: float
    before: float
    after: float | None  # read back; None: no answer
    param_type: int

    @property
    def ok(self) -> bool:
        return self.after is not None and same_value(self.wanted, self.after, self.param_type)

    @property
    def status(self) -> str:
        if self.after is None:
            return "NO ANSWER"
        if not self.ok:
            return "DIFFERS"
        return "unchanged" if same_value(self.before, self.wanted, self.param_type) else "set"


def target_problems(pfile: ParamFile, target: Target) -> list[str]:
    """Why a QGroundControl file is not meant for this vehicle: its lines name another
    system (QGroundControl then refuses the whole file: "The parameters in the stream have
    been saved from System Id %1, but the current vehicle has the System Id %2.") or another
    component (QGroundControl then finds no such parameter and skips the line). Empty for
    MAVProxy and Mission Planner files, which carry no ids."""
    problems = []
    other = [s for s in pfile.sysids if s != target.sysid]
    if other:
        problems.append(f"{pfile.path} is for system {', '.join(map(str, other))} (its "
                        f"lines' first field) and the vehicle is system {target.sysid}")
    other = [c for c in pfile.compids if c != target.compid]
    if other:
        problems.append(f"{pfile.path} is for component {', '.join(map(str, other))} (its "
                        f"lines' second field) and the vehicle's autopilot is component "
                        f"{target.compid}")
    return problems


def type_problems(current: dict[str, Param], types: dict[str, int]) -> list[str]:
    """Names whose type in the file is not the vehicle's (QGroundControl skips them:
    "Parameters not loaded due to type mismatch")."""
    return [f"{name} is {type_name(kind)} in the file and {type_name(current[name].param_type)}"
            " on the vehicle" for name, kind in types.items()
            if name in current and current[name].param_type != kind]


def push(client: ParamClient, entries: list[tuple[str, float]],
         timeout_s: float | None = None, types: dict[str, int] | None = None,
         current: dict[str, Param] | None = None) -> list[PushResult]:
    """Set every entry that differs, then read every entry back and compare.

    Checks the whole file against the vehicle's list first (``current``, the vehicle's
    parameters just fetched, or fetched here): an unknown name, a value its type cannot hold,
    or (given ``types``, the file's MAV_PARAM_TYPE per name) a type that is not the vehicle's
    raises ParamError before anything is sent."""
    current = client.fetch_all(timeout_s) if current is None else current
    unknown = [name for name, _ in entries if name not in current]
    if unknown:
        raise ParamError("unknown parameter" + ("s" if len(unknown) > 1 else "") + ": "
                         + ", ".join(unknown))
    wrong = type_problems(current, types or {})
    if wrong:
        raise ParamError("the file's types are not the vehicle's: " + "; ".join(wrong))
    wanted = [(name, coerce_value(name, value, current[name].param_type))
              for name, value in entries]
    for name, value in wanted:
        p = current[name]
        if not same_value(p.value, value, p.param_type):
            with contextlib.suppress(ParamError):  # shows as NO ANSWER or DIFFERS below
                client.set(name, value, p.param_type, timeout_s)
    results = []
    for name, value in wanted:
        p = current[name]
        try:
            after: float | None = client.get(name, timeout_s).value
        except ParamError:
            after = None
        results.append(PushResult(name, value, p.value, after, p.param_type))
    return results


# --- comparing and saving -----------------------------------------------------------------
@dataclass(frozen=True)
class DiffRow:
    """A parameter the file and the vehicle do not agree on."""

    name: str
    vehicle: Param | None  # None: not on the vehicle
    file: FileEntry | None  # None: not in the file

    @property
    def status(self) -> str:
        if self.vehicle is None:
            return "not on the vehicle"
        if self.file is None:
            return "not in the file"
        if not same_in_file(self.file.value, self.vehicle):
            return "differs"
        return "type differs"

    @property
    def counts(self) -> bool:
        """Whether pushing the file would change or miss something (a parameter the file
        leaves out does not count)."""
        return self.file is not None


def same_in_file(value: float, p: Param) -> bool:
    """A file's value equals the vehicle's as the vehicle stores it (an integer type: the
    same integer, not a fraction of one; REAL32: the same float32)."""
    if p.is_integer:
        return value == p.value
    return same_value(value, p.value, p.param_type)


def diff(current: dict[str, Param], pfile: ParamFile) -> list[DiffRow]:
    """What differs between the vehicle's parameters and a file: the file's order first
    (values or types that differ, names the vehicle lacks), then the vehicle's parameters the
    file leaves out, by name."""
    rows = []
    in_file = pfile.by_name()
    for entry in pfile.entries:
        p = current.get(entry.name)
        if p is None or not same_in_file(entry.value, p) or (
                entry.param_type is not None and entry.param_type != p.param_type):
            rows.append(DiffRow(entry.name, p, entry))
    rows += [DiffRow(name, current[name], None) for name in sorted(current)
             if name not in in_file]
    return rows


def params_file_text(params: dict[str, Param], target: Target,
                     comments: list[str] | tuple[str, ...] = ()) -> str:
    """The vehicle's parameters in QGroundControl's ``.params`` format, with its system and
    component ids and the types it gave, sorted by name as QGroundControl saves them."""
    rows = [(p.name, p.value, p.param_type) for p in sorted(params.values(),
                                                            key=lambda p: p.name)]
    try:
        return qgc_text(rows, target.sysid, target.compid, comments)
    except ParamFileError as exc:
        raise ParamError(str(exc)) from None
