"""A real PX4 for the tests: PX4 SITL from ``../shared/px4-sitl`` (v1.14; its README.txt says
how it was built) flown by ``aliv hil``, each pair on an instance number of its own.

``-i N`` moves PX4's simulator port to 4560+N and its API link to 14540+N (``run-px4-sitl``),
and PX4's lock and socket files are per instance and per machine, so every test that starts
a PX4 takes a number no other test takes (:data:`INSTANCES`, 0..9, 0 being PX4's own
default ports; above 9 PX4 puts every instance's API link on 14549). PX4's ground-station
link still sends to UDP 14550 whatever N is; the tests run one at a time, so no other test
listens there meanwhile.

The pace: PX4 runs in lockstep with ``aliv hil``, at :data:`SPEED` times real time at most,
with ``PX4_SIM_SPEED_FACTOR`` set to the same, which PX4's own rcS reads to stretch its
link-loss timeouts (``COM_OF_LOSS_T`` and the others) by it. Four times real time (about what
PX4 and aliv hil reach together on 2 cores) keeps a busy machine's pauses of half a second
inside the offboard timeout. Every wait here waits for a line the process prints, with a
timeout that ends a hung test; nothing measures the wall clock.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tests.helpers import ROOT, OutputLines

PX4_SITL = ROOT.parent / "shared" / "px4-sitl"
RUN_PX4 = PX4_SITL / "run-px4-sitl"
ALIV = str(Path(sys.executable).with_name("aliv"))
SPEED = 4.0
MODEL = "none_aliv3"
AIRFRAME_NAME = f"4901_{MODEL}"
#: the instance numbers of the tests that start a PX4, one each (see the module doc)
INSTANCES = range(0, 10)
#: a timeout that ends a hung wait (a PX4 start-up on a busy machine is some seconds)
START_S = 120.0
FLIGHT_S = 600.0


def px4_missing() -> str | None:
    if RUN_PX4.is_file():
        return None
    return f"{RUN_PX4} is absent: PX4 SITL lives in ../shared/px4-sitl beside the clone (CI " \
           "has it)"


def px4_required() -> bool:
    """``.ci/run`` sets ALIV_REQUIRE_PX4: there a missing PX4 is a failure, not a skip."""
    return os.environ.get("ALIV_REQUIRE_PX4", "") not in ("", "0")


def generate_airframe(folder: Path, *extra: str) -> Path:
    """``aliv model px4-airframe -o FOLDER/4901_none_aliv3`` (the command under test)."""
    path = folder / AIRFRAME_NAME
    done = subprocess.run([ALIV, "model", "px4-airframe", "-o", str(path), *extra],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return path


class AlivHil:
    """``aliv hil tcpin:127.0.0.1:4560+N --json``, ready once it listens."""

    def __init__(self, instance: int, *extra: str, speed: float = SPEED) -> None:
        self.instance = instance
        self.process = subprocess.Popen(
            [ALIV, "hil", f"tcpin:127.0.0.1:{4560 + instance}", "--speed", str(speed), "--json",
             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stderr = OutputLines(self.process.stderr)
        self.stderr.wait_for("waiting for the board", START_S)
        self.summary: dict[str, Any] | None = None

    def stop(self) -> dict[str, Any]:
        """Ctrl-C, and its JSON summary."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        return self.wait()

    def wait(self, timeout_s: float = 60.0) -> dict[str, Any]:
        """Its JSON summary, once it has ended (by itself, after ``--runs``; else Ctrl-C
        after ``timeout_s``)."""
        try:
            out, _ = self.process.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.send_signal(signal.SIGINT)
            out, _ = self.process.communicate(timeout=timeout_s)
        self.summary = json.loads(out) if out.strip() else {}
        return self.summary

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.communicate(timeout=60)


@dataclass
class Px4:
    """``run-px4-sitl WD --airframe FILE --model none_aliv3 -i N``."""

    workdir: Path
    airframe: Path
    instance: int
    process: subprocess.Popen = field(init=False)
    stdout: OutputLines = field(init=False)

    def __post_init__(self) -> None:
        env = {**os.environ, "PX4_SIM_SPEED_FACTOR": f"{SPEED:g}"}
        self.process = subprocess.Popen(
            [str(RUN_PX4), str(self.workdir), "--airframe", str(self.airframe), "--model",
             MODEL, "-i", str(self.instance)], stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, env=env)
        self.stdout = OutputLines(self.process.stdout)

    def wait_ready(self) -> None:
        """PX4's own "Ready for takeoff!" (its pre-arm checks pass)."""
        self.stdout.wait_for("Ready for takeoff", START_S)

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.process.poll() is None:
            self.process.send_signal(sig)
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=30)

    def ulogs(self) -> list[Path]:
        return sorted((self.workdir / "rootfs" / "log").glob("*/*.ulg"))

    @property
    def api(self) -> str:
        return f"udpin:127.0.0.1:{14540 + self.instance}"


@dataclass
class FlightTestRun:
    returncode: int
    result: dict[str, Any]
    stderr: str


class FlightTestProcess:
    """``aliv flight-test CONN --scenario NAME --yes --json`` running beside the pair."""

    def __init__(self, px4: Px4, scenario: str, *extra: str) -> None:
        self.process = subprocess.Popen(
            [ALIV, "flight-test", px4.api, "--scenario", scenario, "--yes", "--json", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stderr = OutputLines(self.process.stderr)
        self._out = OutputLines(self.process.stdout)

    def finish(self) -> FlightTestRun:
        code = self.process.wait(timeout=FLIGHT_S)
        out = self._out.text()
        return FlightTestRun(code, json.loads(out) if out.strip() else {}, self.stderr.text())


def flight_test(px4: Px4, scenario: str, *extra: str) -> FlightTestRun:
    return FlightTestProcess(px4, scenario, *extra).finish()


#: PX4 SITL's ground-station link: every instance sends to UDP 14550 (see the module doc)
GROUND_LINK = "udpin:127.0.0.1:14550"


class Monitor:
    """``aliv monitor udpin:127.0.0.1:14550 --headless --no-browser --json`` on PX4's
    ground-station link, as QGroundControl would sit there (its status and the vehicle's
    words on stderr, the JSON summary on stdout at the end)."""

    def __init__(self, record: Path | None, *extra: str) -> None:
        where = ["--record", str(record)] if record is not None else ["--no-record"]
        self.process = subprocess.Popen(
            [ALIV, "monitor", GROUND_LINK, "--headless", "--no-browser", "--json", *where,
             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stderr = OutputLines(self.process.stderr)
        self._out = OutputLines(self.process.stdout)

    def wait_for_definitions(self) -> None:
        """PX4's event definitions read from the vehicle over MAVLink FTP (the session is
        free again for another client)."""
        self.stderr.wait_for("PX4 event definitions: ", START_S)

    def stop(self) -> dict[str, Any]:
        """Ctrl-C, and its JSON summary."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        self.process.wait(timeout=60)
        out = self._out.text()
        return json.loads(out) if out.strip() else {}

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait(timeout=60)


def aliv(*args: str, timeout_s: float = FLIGHT_S) -> subprocess.CompletedProcess:
    """An aliv command run to its end (stdout and stderr as text)."""
    return subprocess.run([ALIV, *args], capture_output=True, text=True, timeout=timeout_s)


def px4_command(px4: Px4, *command: str) -> str:
    """A PX4 client command (``WD/bin/px4-failure gps off``) on the running instance."""
    done = subprocess.run([str(px4.workdir / "bin" / f"px4-{command[0]}"), "--instance",
                           str(px4.instance), *command[1:]], capture_output=True, text=True,
                          timeout=60)
    return done.stdout + done.stderr

