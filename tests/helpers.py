"""Plain helpers the test modules share (the fixtures are in ``tests/conftest.py``).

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
import os
import re
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import pytest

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
