"""Plain helpers the test modules share (the fixtures are in ``tests/conftest.py``): a helper
two test modules use lives here, never in a ``test_`` module (``tests/test_test_layout.py``
checks that no test module imports another).

Every run imports this module (conftest does), so at load it imports only the standard
library and pytest: numpy and the product's modules are imported inside the helpers that use
them.

Where things are: :data:`ROOT` (the clone) and :data:`FLIGHTS`, the real flight logs, which
live beside the clone in ``../shared/flights`` and never in the repository. A test that reads
them is marked ``reallogs`` (``@pytest.mark.reallogs``, or by asking for the ``flights``
fixture); conftest skips it, with :func:`flights_missing`'s reason, only when that folder is
absent, and :func:`flight_path` refuses to serve a test that is not marked, so that
``pytest -m "not reallogs"`` really reads no log.

Waiting: tests run on a shared 2-core machine, so nothing here measures the wall clock.
:func:`wait_for` waits for a behaviour with a generous timeout and fails saying what it
waited for; it is never a measurement.
"""

from __future__ import annotations

import contextlib
import functools
import os
import re
import struct
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    import numpy as np

    from flightdata.mavlink.dialect import mavlink
    from groundstation.station import GroundStation

ROOT = Path(__file__).resolve().parents[1]
FLIGHTS = ROOT.parent / "shared" / "flights"
ULOG_DIR = FLIGHTS / "ulog"
CHROMIUM = "/usr/bin/chromium"

#: Set by conftest for the test being run: whether it is marked ``reallogs``.
current_test_reads_logs = False


def flights_missing() -> str | None:
    """Why the real logs cannot be read here, or None: the one skip rule for them."""
    if FLIGHTS.is_dir():
        return None
    return (f"{FLIGHTS} is absent: the real flight logs live in ../shared/flights beside "
            "the clone (CI has them)")


def flight_path(rel: str | Path) -> Path:
    """A real log, ``rel`` inside :data:`FLIGHTS` (``"ulog/sample.ulg"``).

    Only for tests marked ``reallogs``: for one that is not, it fails saying so. The folder
    being there, a log missing from it is a failure (a test names a log that is not
    shipped), not a skip.
    """
    if not current_test_reads_logs:
        raise AssertionError("this test reads ../shared/flights: mark it "
                             "@pytest.mark.reallogs (or ask for the flights fixture)")
    reason = flights_missing()
    if reason:
        pytest.skip(reason)
    path = FLIGHTS / rel
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not in {FLIGHTS} (the folder is there, so the logs "
                                "the tests name should be)")
    return path


def flight_files(*patterns: str) -> list[Any]:
    """The logs matching ``patterns`` (``"ulog/*.ulg"``) as ``parametrize`` values, each
    marked ``reallogs``; when the folder is absent, one such value (None), which conftest
    skips with the reason (an empty parameter set would skip saying nothing useful)."""
    if flights_missing():
        return [pytest.param(None, id="no-flights", marks=pytest.mark.reallogs)]
    return [pytest.param(path, id=path.name, marks=pytest.mark.reallogs)
            for pattern in patterns for path in sorted(FLIGHTS.glob(pattern))]


def browser_required() -> bool:
    """CI (``.ci/run``) sets ALIV_REQUIRE_BROWSER: there a missing Chromium is a failure."""
    return os.environ.get("ALIV_REQUIRE_BROWSER", "") not in ("", "0")


def chromium_missing() -> str | None:
    """Why the browser tests cannot run here, or None."""
    if os.path.exists(CHROMIUM):
        return None
    return f"{CHROMIUM} is missing (apt-get install -y chromium; never `playwright install`)"


def wait_for(what: str | Callable[[], str], predicate: Callable[[], Any],
             timeout_s: float = 30.0, poll_s: float = 0.02,
             step: Callable[[], Any] | None = None) -> Any:
    """Wait until ``predicate()`` is truthy and return its value; fail after ``timeout_s``
    saying it timed out waiting for ``what`` (or what ``what()`` says then). ``step`` (e.g. a
    station's poll) runs between tries instead of sleeping ``poll_s``. The timeout is
    generous on purpose: it is there to end a test that would hang, not to measure
    anything."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            said = what() if callable(what) else what
            pytest.fail(f"timed out after {timeout_s:g} s waiting for {said}", pytrace=False)
        if step is not None:
            step()
        else:
            time.sleep(poll_s)


class OutputLines:
    """The lines a process writes to ``pipe`` (text mode), collected by a thread as they come,
    so that a test can wait for one with a timeout (a blocking readline could wait forever)."""

    def __init__(self, pipe: IO[str]) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(pipe,), daemon=True)
        self._thread.start()

    def _read(self, pipe: IO[str]) -> None:
        for line in pipe:
            self.lines.append(line)

    def wait_for(self, pattern: str, timeout_s: float = 60.0) -> re.Match:
        """The first line matching ``pattern`` (re.search), once it is there."""
        regex = re.compile(pattern)

        def found() -> re.Match | None:
            return next((m for line in list(self.lines) if (m := regex.search(line))), None)

        return wait_for(lambda: f"a line matching {pattern!r} (last lines: "
                        f"{self.lines[-3:]})", found, timeout_s, poll_s=0.05)

    def text(self, timeout_s: float = 60.0) -> str:
        """Everything, once the pipe is closed (the process ended)."""
        self._thread.join(timeout_s)
        return "".join(self.lines)


class SimulatedMonotonic:
    """A stand-in for a module's ``time`` whose ``monotonic_ns`` is set by the test
    (everything else is the real :mod:`time`): code that ages things by the monotonic clock
    then behaves the same however busy the machine is."""

    def __init__(self, start_s: float = 1000.0) -> None:
        self.ns = int(start_s * 1e9)

    def advance(self, seconds: float) -> None:
        self.ns += int(round(seconds * 1e9))

    def monotonic_ns(self) -> int:
        return self.ns

    def monotonic(self) -> float:
        return self.ns * 1e-9

    def __getattr__(self, name: str) -> Any:
        return getattr(time, name)


@contextlib.contextmanager
def flying(endpoint: Any, station: Any, speed: float = 1.0,
           duration_s: float | None = None) -> Iterator[None]:
    """The simulated vehicle ``endpoint`` run in a thread at ``speed`` (until ``duration_s``
    of simulated time, if given: then the flight the station can receive is the same
    however fast the machine ran it) while the body polls ``station``; then the station, the
    vehicle's thread and the endpoint closed, in that order (the station first, so that it
    records nothing the vehicle sends while stopping)."""
    stop = threading.Event()
    thread = threading.Thread(target=endpoint.run, kwargs={"speed": speed, "stop": stop,
                                                           "duration_s": duration_s})
    thread.start()
    try:
        yield
    finally:
        station.close()
        stop.set()
        thread.join()
        endpoint.close()


def closing_factory(make: Callable[..., Any]) -> Iterator[Callable[..., Any]]:
    """The body of a fixture that hands the test a factory: every object ``make(**kwargs)``
    made is closed (``.close()``) after the test, in the order made."""
    made: list[Any] = []

    def factory(**kwargs: Any) -> Any:
        made.append(make(**kwargs))
        return made[-1]

    yield factory
    for thing in made:
        thing.close()


def stop_process(process: subprocess.Popen) -> str:
    """Terminate ``process`` (kill it if it does not end within 20 s) and return its stderr."""
    process.terminate()
    try:
        _, err = process.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        _, err = process.communicate()
    return err


class MavlinkInbox:
    """Mixin for the tests' pymavlink peers of the simulated vehicle: what ``inbox_conn``
    received, kept in ``inbox`` and taken out by type. ``serve()`` runs before each look (a
    peer that has to step the vehicle's link itself); ``idle()`` waits between looks."""

    inbox: list
    inbox_conn: Any
    #: ends a wait that would hang; never a measurement
    expect_timeout_s = 30.0

    def serve(self) -> None:
        pass

    def idle(self) -> None:
        self.inbox_conn.select(0.05)

    def pull(self) -> None:
        while (msg := self.inbox_conn.recv_msg()) is not None:
            if msg.get_type() != "BAD_DATA":
                self.inbox.append(msg)

    def expect(self, kind: str, cond: Callable[[Any], bool] = lambda m: True,
               timeout_s: float | None = None) -> Any:
        """The first ``kind`` message for which ``cond`` holds, taken out of the inbox."""
        def found() -> Any:
            self.serve()
            self.pull()
            for i, msg in enumerate(self.inbox):
                if msg.get_type() == kind and cond(msg):
                    return self.inbox.pop(i)
            return None

        return wait_for(lambda: f"{kind} ({sorted({m.get_type() for m in self.inbox})})",
                        found, timeout_s or self.expect_timeout_s, step=self.idle)

    def all_of(self, kind: str) -> list:
        """Every ``kind`` message received so far, taken out of the inbox."""
        self.pull()
        found = [m for m in self.inbox if m.get_type() == kind]
        self.inbox = [m for m in self.inbox if m.get_type() != kind]
        return found

    def texts(self) -> list[str]:
        """The STATUSTEXTs received so far, long ones put together from their chunks."""
        texts: list[str] = []
        chunks: dict[int, str] = {}
        for m in self.all_of("STATUSTEXT"):
            if m.id == 0:
                texts.append(m.text)
                continue
            chunks[m.id] = chunks.get(m.id, "") + m.text
            if len(m.text) < 50:  # the last chunk is the short one
                texts.append(chunks.pop(m.id))
        return texts + list(chunks.values())


# --- the ground station fed bytes offline (test_station, test_flood) --------------------------
class FakeRecorder:
    """Records calls the way flightdata.recording.writer.Recorder is called."""

    def __init__(self) -> None:
        self.raws: list[bytes] = []
        self.messages: list[tuple[str, dict, int, int]] = []
        self.events: list[tuple[str, dict]] = []
        self.poses = 0
        self.paths = ["fake.mcap"]
        self.closed = False

    def raw(self, log_time_ns: int, data: bytes, link: str = "") -> None:
        assert isinstance(log_time_ns, int)
        self.raws.append(bytes(data))

    def message(self, log_time_ns, msg_type, fields, sysid, compid) -> None:
        self.messages.append((msg_type, fields, sysid, compid))

    def event(self, log_time_ns, kind, **details) -> None:
        self.events.append((kind, details))

    def pose(self, log_time_ns, sysid, position_ned_m, quaternion_wxyz) -> None:
        self.poses += 1

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


class FakeClock:
    """The station's injectable clock (ns), moved by the test."""

    def __init__(self, t0_s: float = 1.8e9) -> None:
        self.ns = int(t0_s * 1e9)

    def __call__(self) -> int:
        return self.ns

    def advance(self, seconds: float) -> None:
        self.ns += int(seconds * 1e9)


def encoder(sysid: int = 1, compid: int = 1) -> mavlink.MAVLink:
    from flightdata.mavlink.dialect import mavlink

    return mavlink.MAVLink(None, sysid, compid)


def frame(mav: mavlink.MAVLink, msg) -> bytes:
    """Pack one message and advance the sender's sequence number, as send() does."""
    data = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return data


def heartbeat(armed: bool = False, custom_mode: int | None = None):
    """A PX4 quadrotor's HEARTBEAT; ``custom_mode`` by default PX4's mode 3."""
    from flightdata.mavlink.dialect import mavlink, px4_custom_mode

    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
        mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
        px4_custom_mode(3) if custom_mode is None else custom_mode, mavlink.MAV_STATE_ACTIVE, 3)


def offline_station(clock: FakeClock, **config) -> tuple[GroundStation, FakeRecorder]:
    """A station with no link, fed through ``ingest`` on ``clock``, recording into a fake."""
    from groundstation.station import GroundStation, StationConfig

    rec = FakeRecorder()
    return GroundStation(StationConfig(**config), recorder=rec, clock=clock), rec


# --- a fake PX4 parameter server on UDP (test_params, test_link_hardening) -------------------
_REAL32, _INT32 = 9, 6  # MAV_PARAM_TYPE_REAL32, MAV_PARAM_TYPE_INT32


class FakeParamServer:
    """PX4-like: integers byte-wise; drops two indices of the first list; LIM_MAX <= 10."""

    def __init__(self, port: int) -> None:
        from groundstation.link.protocol import open_connection

        self.params: dict[str, tuple[float, int]] = {
            "MPC_XY_P": (0.95, _REAL32), "SYS_AUTOSTART": (4001.0, _INT32),
            "LIM_MAX": (5.0, _REAL32), **{f"P_{i:02d}": (float(i), _REAL32) for i in range(20)}}
        self.names = list(self.params)
        self.sets = 0
        self.list_requests = 0
        self._stop = threading.Event()
        self.conn = open_connection(f"udpout:127.0.0.1:{port}", 1, 1)
        self.thread = threading.Thread(target=self._run)
        self.thread.start()

    def _value(self, name: str):
        value, kind = self.params[name]
        if kind == _INT32:
            value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return self.conn.mav.param_value_send(name.encode(), value, kind, len(self.names),
                                              self.names.index(name))

    def _run(self) -> None:
        from flightdata.mavlink.dialect import mavlink

        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb:
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR,
                                             mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3)
                next_hb = time.monotonic() + 0.1
            m = self.conn.recv_match(blocking=True, timeout=0.02)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "PARAM_REQUEST_LIST":
                self.list_requests += 1
                for i, name in enumerate(self.names):
                    if self.list_requests == 1 and i in (3, 7):
                        continue  # lost on the radio
                    self._value(name)
            elif kind == "PARAM_REQUEST_READ":
                name = (self.names[m.param_index] if 0 <= m.param_index < len(self.names)
                        else m.param_id)
                if name in self.params:
                    self._value(name)
            elif kind == "PARAM_SET" and m.param_id in self.params:
                value = m.param_value
                if m.param_type == _INT32:
                    value = struct.unpack("<i", struct.pack("<f", value))[0]
                if m.param_id == "LIM_MAX":
                    value = min(value, 10.0)
                self.params[m.param_id] = (float(value), self.params[m.param_id][1])
                self.sets += 1
                self._value(m.param_id)

    def close(self) -> None:
        self._stop.set()
        self.thread.join()
        self.conn.close()


# --- QGroundControl's parameter-file loader (test_param_files, test_params) -------------------
# MAV_PARAM_TYPE -> QGroundControl's FactMetaData value type (_mavTypeToFactType)
_FACT_TYPE = {1: "Uint8", 2: "Int8", 3: "Uint16", 4: "Int16", 5: "Uint32", 6: "Int32",
              7: "Uint64", 8: "Int64", 9: "Float", 10: "Double"}


def _mav_type_to_fact_type(mav_type: int) -> str:
    return _FACT_TYPE.get(mav_type, "Int32")  # default: "fall through" to valueTypeInt32


def _qt_to_int(text: str) -> tuple[int, bool]:
    """QString::toInt / toUInt for what a parameter line holds: an optionally signed run of
    decimal digits (0 and not ok otherwise). Qt's further leniencies are not modelled."""
    if re.fullmatch(r"[+-]?[0-9]+", text):
        return int(text), True
    return 0, False


def _qt_to_float(text: str) -> tuple[float, bool]:
    """QString::toFloat: a C-locale decimal (optional exponent); then convertDoubleToFloat."""
    import numpy as np

    if not re.fullmatch(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?", text):
        return 0.0, False
    d = float(text)
    if abs(d) > float(np.finfo(np.float32).max):  # std::fabs(d) > numeric_limits<float>::max()
        return 0.0, False
    if d != 0 and np.float32(d) == 0:  # if (d != 0 && float(d) == 0): underflow
        return 0.0, False
    return float(np.float32(d)), True


def qgc_load(text: str, vehicle_id: int, vehicle: dict[tuple[int, str], int]) -> dict:
    """QGroundControl's ``readParametersFromStream`` on ``text`` against a vehicle with the
    given id and parameters ((component, name) -> MAV_PARAM_TYPE): each rule one line, with
    the condition it quotes. Returns what was set, skipped and refused.

    The rules, from ``ParameterManager::readParametersFromStream`` (mavlink/qgroundcontrol,
    src/FactSystem/ParameterManager.cc, commit e7680e08cb5469f5cd830623114d71770b540381; the
    later ``ParameterFileTextIO::read`` / ``ParameterTextLine::parseLine`` keep them):

    * per ``stream.readLine()``: ``if (!line.startsWith("#"))``, then
      ``QStringList wpParams = line.split("\\t")``, ``int lineMavId = wpParams.at(0).toInt()``,
      and only ``if (wpParams.size() == 5)``: anything else (a short line, a blank line,
      spaces instead of tabs) is skipped without a word;
    * ``if (_vehicle->id() != lineMavId) return "The parameters in the stream have been saved
      from System Id %1, but the current vehicle has the System Id %2."``: the whole file is
      refused;
    * ``componentId = wpParams.at(1).toInt()``, ``paramName = wpParams.at(2)``,
      ``valStr = wpParams.at(3)``, ``mavType = wpParams.at(4).toUInt()``;
    * ``if (!parameterExists(componentId, paramName))``: skipped, "Parameters not loaded since
      they are not currently on the vehicle";
    * ``if (fact->type() != _mavTypeToFactType((MAV_PARAM_TYPE)mavType))``: skipped,
      "Parameters not loaded due to type mismatch"; ``_mavTypeToFactType``'s ``default:``
      falls through to ``valueTypeInt32`` (an unknown number is INT32);
    * ``fact->setRawValue(valStr)``: ``FactMetaData::convertAndValidateRaw``
      (src/FactSystem/FactMetaData.cc, commit 0067f42c6f198141141709fad2113d7cd1582134) takes
      ``rawValue.toInt(&convertOk)`` for INT8/16/32, ``toUInt`` for UINT8/16/32 and
      ``toFloat(&convertOk)`` for a float, and ``if (!convertOk) errorString += "Invalid
      number"``: the value is not set. Qt's ``QLocaleData::convertDoubleToFloat``
      (qlocale_p.h) fails a value beyond ``std::numeric_limits<float>::max()`` and one that
      underflows (``d != 0 && float(d) == 0``).
    """
    out: dict = {"set": {}, "skipped_lines": [], "missing": [], "type_mismatch": [],
                 "invalid": [], "refused": None}
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()  # QTextStream: atEnd() after the last "\n"
    for number, line in enumerate(lines, 1):
        line = line[:-1] if line.endswith("\r") else line  # readLine() drops "\r\n" too
        if line.startswith("#"):  # if (!line.startsWith("#"))
            continue
        wp_params = line.split("\t")  # QStringList wpParams = line.split("\t");
        line_mav_id, _ = _qt_to_int(wp_params[0])  # int lineMavId = wpParams.at(0).toInt();
        if len(wp_params) != 5:  # if (wpParams.size() == 5)
            out["skipped_lines"].append(number)
            continue
        if vehicle_id != line_mav_id:  # if (_vehicle->id() != lineMavId) return ...
            out["refused"] = (f"The parameters in the stream have been saved from System Id "
                              f"{line_mav_id}, but the current vehicle has the System Id "
                              f"{vehicle_id}.")
            return out
        component_id, _ = _qt_to_int(wp_params[1])  # componentId = wpParams.at(1).toInt();
        param_name = wp_params[2]  # QString paramName = wpParams.at(2);
        val_str = wp_params[3]  # QString valStr = wpParams.at(3);
        mav_type, _ = _qt_to_int(wp_params[4])  # uint mavType = wpParams.at(4).toUInt();
        if (component_id, param_name) not in vehicle:  # if (!parameterExists(...))
            out["missing"].append(param_name)
            continue
        fact_type = _mav_type_to_fact_type(vehicle[(component_id, param_name)])
        if fact_type != _mav_type_to_fact_type(mav_type):  # if (fact->type() != ...)
            out["type_mismatch"].append(param_name)
            continue
        if fact_type in ("Float", "Double"):  # typedValue = QVariant(rawValue.toFloat(&ok))
            value, ok = _qt_to_float(val_str)
        else:  # typedValue = QVariant(rawValue.toInt(&convertOk)) (toUInt for unsigned)
            value, ok = _qt_to_int(val_str)
            ok = ok and (value >= 0 or not fact_type.startswith("Uint"))
        if not ok:  # if (!convertOk) errorString += tr("Invalid number"): not set
            out["invalid"].append(param_name)
            continue
        out["set"][param_name] = value  # fact->setRawValue(valStr)
    return out


@functools.cache
def aliv3_param_types() -> dict[tuple[int, str], int]:
    """The simulated ALIV3 (aliv sim) as :func:`qgc_load` sees it: system 1, component 1, its
    parameters with the types its PARAM_VALUEs carry (params_server.encode_param)."""
    from analysis.control.flight_params import PARAMS
    from groundstation.parameters.server import encode_param

    return {(1, p.name): encode_param(p, p.default)[1] for p in PARAMS}


# --- synthetic attitude data from exact kinematics (test_estimators, test_full_ekf_wmm) -------
G = 9.81
DT = 0.004  # 250 Hz IMU


def earth_field(inclination_deg: float, declination_deg: float = 0.0) -> np.ndarray:
    import numpy as np

    inc, dec = np.radians(inclination_deg), np.radians(declination_deg)
    return np.array([np.cos(inc) * np.cos(dec), np.cos(inc) * np.sin(dec), np.sin(inc)])


def synth_attitude(
    n: int, *, amp=(0.5, 0.5), freq=(0.11, 0.07), psi0=0.3, yaw_rate=0.0, yaw_amp=0.0,
    yaw_freq=0.05, n_I=None, bias=(0.0, 0.0, 0.0), sig_gyro=0.01, sig_acc=(0.3, 0.3, 0.3),
    sig_mag=0.005, field_gauss=0.5, a_lin=0.0, rest_s=0.0, seed=1,
) -> dict[str, np.ndarray]:
    """A vehicle rotating in place (plus an optional horizontal oscillation of amplitude a_lin
    m/s^2): Euler angles are sinusoids (yaw may also turn at yaw_rate); body rates follow from
    the inverse of T (16); accelerometer = S^T (a_I - g e_z) (specific force); magnetometer =
    field_gauss S^T n_I; Gaussian noise on each; constant gyro bias. The attitude is held
    for the first rest_s seconds (the motion then starts with a step in the rates)."""
    import numpy as np

    from analysis.estimators.reference import dcm

    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    tm = np.maximum(t - rest_s, 0.0)
    on = (t > rest_s).astype(float)
    w1, w2, wy = 2 * np.pi * freq[0], 2 * np.pi * freq[1], 2 * np.pi * yaw_freq
    phi = amp[0] * np.sin(w1 * tm)
    dphi = on * amp[0] * w1 * np.cos(w1 * tm)
    theta = amp[1] * np.sin(w2 * tm + 0.7)
    dtheta = on * amp[1] * w2 * np.cos(w2 * tm + 0.7)
    psi = psi0 + yaw_rate * tm + yaw_amp * np.sin(wy * tm)
    dpsi = on * (yaw_rate + yaw_amp * wy * np.cos(wy * tm))
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    omega = np.stack([dphi - st * dpsi, cf * dtheta + sf * ct * dpsi,
                      -sf * dtheta + cf * ct * dpsi], axis=1)  # T^-1 Phi_dot
    S = np.stack([dcm(a, b, c) for a, b, c in zip(phi, theta, psi, strict=True)])
    a_I = np.zeros((n, 3))
    a_I[:, 0] = a_lin * np.sin(2 * np.pi * 0.3 * t)
    f = np.einsum("nij,ni->nj", S, a_I - np.array([0.0, 0.0, G]))
    n_I = earth_field(50.0) if n_I is None else np.asarray(n_I, dtype=np.float64)
    m = field_gauss * np.einsum("nij,i->nj", S, n_I)
    return {
        "t": t,
        "angles": np.stack([phi, theta, psi], axis=1),
        "omega": omega,
        "gyro": omega + np.asarray(bias) + sig_gyro * rng.standard_normal((n, 3)),
        "accel": f + np.asarray(sig_acc) * rng.standard_normal((n, 3)),
        "mag": m + field_gauss * sig_mag * rng.standard_normal((n, 3)),
        "n_I": n_I,
        "f_true": f,
        "m_true": m,
    }


def max_abs(a: np.ndarray, b: np.ndarray) -> float:
    import numpy as np

    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


# --- a made-up flight for the browser view (test_web, test_timeline) --------------------------
@dataclass
class FakeFlight:
    """What replay.formats.reader.open_log returns, for a made-up 10 s flight: roll, pitch and
    yaw ramps, a climb along a curve, rotor 2 tilting back (s_theta2 1500 -> 1750 us), motors
    ramping."""

    topics: dict
    duration_s: float
    format: str = "synthetic"
    vehicle: int = 1
    warnings: list = field(default_factory=list)

    @classmethod
    def make(cls, duration: float = 10.0, t0: float = 1.7e9) -> FakeFlight:
        import numpy as np

        t = t0 + np.arange(0.0, duration + 1e-9, 0.02)
        s = (t - t0) / duration
        base = {"t": t, "t_boot_s": t - t0, "sysid": np.ones(len(t))}
        outputs = {**base, **{m: 1100.0 + 200 * s + 20 * i
                              for i, m in enumerate(("m1", "m2", "m3", "m4"))},
                   "s_phi2": np.full(len(t), 1500.0), "s_phi4": np.full(len(t), 1500.0),
                   "s_theta2": 1500.0 + 250 * s, "s_theta4": np.full(len(t), 1500.0)}
        return cls({
            "attitude": {**base, "roll": np.radians(30) * s, "pitch": np.radians(15) * s,
                         "yaw": np.radians(90) * s},
            "actuator_outputs": outputs,
            "local_position": {**base, "x": 2 * s, "y": np.sin(2 * np.pi * s), "z": -1 - s},
            "attitude_setpoint": {**base, "roll": np.radians(35) * s, "pitch": 0 * s,
                                  "yaw": np.radians(90) * s},
        }, duration)

    def span(self) -> tuple[float, float]:
        return float(self.topics["attitude"]["t"][0]), float(self.topics["attitude"]["t"][-1])
