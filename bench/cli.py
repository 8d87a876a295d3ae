"""The command line's start-up: ``aliv --help`` and each subcommand's ``--help``.

``cli_help_s``: the median wall time of ``aliv --help`` in a fresh process (the interpreter's
own start included, as a user waits for it); ``cli_subcommand_help_s``: the same per
subcommand, and ``cli_subcommand_help_max_s`` the slowest.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

from aliv.main import COMMANDS

ALIV = str(Path(sys.executable).with_name("aliv"))


def _median_s(args: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        subprocess.run([ALIV, *args], capture_output=True, check=True)
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def run(quick: bool = False) -> dict[str, object]:
    repeats = 3 if quick else 5
    per_command = {name: round(_median_s([name, "--help"], repeats), 3) for name in COMMANDS}
    return {"cli_help_s": round(_median_s(["--help"], repeats), 3),
            "cli_subcommand_help_s": per_command,
            "cli_subcommand_help_max_s": max(per_command.values())}
