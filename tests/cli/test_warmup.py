"""The warm-up that fills numba's cache ahead of time (``scripts/in-venv`` runs it), so that the
first ``aliv demo`` does not wait for its vehicle to compile."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from aliv.commands import warmup
from tests.helpers import ROOT


def _warmup(*argv: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """The module as scripts/in-venv runs it, in a process of its own (a fresh numba: what
    this process compiled or loaded says nothing about what the warm-up reaches). The
    timeout only ends one that would hang: with an empty cache it compiles for a minute."""
    return subprocess.run([sys.executable, "-m", "aliv.commands.warmup", *argv],
                          cwd=ROOT, capture_output=True, text=True, timeout=900,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})


def test_the_warm_up_reaches_every_kernel_and_leaves_its_marker():
    done = _warmup("--check")
    assert done.returncode == 0, f"kernels the warm-up missed:\n{done.stdout}{done.stderr}"
    assert done.stdout == ""
    assert done.stderr.startswith("aliv warmup: compiling the model's kernels (first run only, "
                                  "about ")
    for _, label, _ in warmup.STAGES:
        assert f"aliv warmup:   {label}... " in done.stderr
    marker = json.loads((warmup.cache_dir() / warmup.MARKER).read_text())
    assert marker["stages_s"] and all(v >= 0 for v in marker["stages_s"].values())
    assert marker["kernels"] > 0 and marker["compiled"] >= 0


def test_if_needed_does_nothing_once_the_cache_is_complete(tmp_path):
    cache = tmp_path / "numba" / "0123456789abcdef"
    cache.mkdir(parents=True)
    (cache / warmup.MARKER).write_text('{"stages_s": {}, "kernels": 1, "compiled": 1}\n')
    done = _warmup("--if-needed", env={"NUMBA_CACHE_DIR": str(cache)})
    assert done.returncode == 0 and done.stdout == done.stderr == ""


def test_the_expected_time_is_the_newest_warm_up_that_compiled(tmp_path, monkeypatch):
    base = tmp_path / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(base / "current"))
    assert not warmup.is_warm()
    assert warmup.expected_seconds() == warmup.TYPICAL_S
    assert warmup.expected_seconds("vehicle") == warmup.TYPICAL_VEHICLE_S

    def marker(folder: str, mtime: float, compiled: int, vehicle_s: float) -> None:
        path = base / folder / warmup.MARKER
        path.parent.mkdir(parents=True)
        path.write_text(json.dumps({"stages_s": {"vehicle": vehicle_s, "reruns": 10.0},
                                    "kernels": 50, "compiled": compiled}))
        os.utime(path, (mtime, mtime))

    marker("older", 1000.0, 50, 30.0)
    assert warmup.expected_seconds("vehicle") == 30.0 and warmup.expected_seconds() == 40.0
    marker("newer", 2000.0, 3, 2.0)  # found nearly everything cached: says nothing
    assert warmup.expected_seconds("vehicle") == 30.0
    marker("current", 3000.0, 40, 20.0)
    assert warmup.is_warm() and warmup.expected_seconds("vehicle") == 20.0
