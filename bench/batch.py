"""Speed of ``aliv batch`` (:mod:`replay.fleet`) on the real ULogs of ``../shared/flights``.

The ULogs are repeated by symlinks in a temporary folder to ``FILES`` (40) logs, and
``--do info,estimate`` is run over them:

* ``batch_logs_per_s``: logs per second of the whole batch (:func:`replay.fleet.batch.run_batch`
  on a LocalCluster, one worker per core: cluster start, hashing, the work, the catalogue);
* ``batch_speedup_vs_sequential``: the same work in one fresh process, one log after another
  (:func:`replay.fleet.batch.run_sequential`, run in a subprocess so that it starts as cold as
  the workers do), divided by the batch's time, in the same run;
* ``batch_overhead_s``: the batch's own time beyond the work: its wall time less the rows'
  task times added up and divided by the workers.
* ``batch_plain_processes_speedup`` (a control, not a target): the same work split over as
  many plain processes as the batch had workers, started together, without Dask. It is the
  speedup the machine gives at that moment: on a shared machine whose cores are busy with
  other work it is below 2, and the batch cannot beat it.

Without ``../shared/flights`` the keys are there with null values and ``batch_bench_skipped``
says why. Run: ``python -m bench --only bench.batch [--quick]`` (``--quick``: the same 40
files, ``--do info`` only).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FLIGHTS = Path(__file__).resolve().parents[1].parent / "shared" / "flights"
FILES = 40
KEYS = ("batch_logs_per_s", "batch_speedup_vs_sequential", "batch_overhead_s")

SEQUENTIAL = """
import json, sys, time
from replay.fleet.batch import run_sequential
from replay.fleet.tasks import TaskOptions
paths, tasks = json.loads(sys.argv[1]), tuple(json.loads(sys.argv[2]))
t0 = time.perf_counter()
rows = run_sequential(paths, tasks, TaskOptions())
print(json.dumps({"elapsed_s": time.perf_counter() - t0, "rows": len(rows)}))
"""


def _repeated(folder: Path, logs: list[Path], n: int) -> list[str]:
    paths = []
    for i in range(n):
        src = logs[i % len(logs)]
        link = folder / f"{i:03d}_{src.name}"
        link.symlink_to(src)
        paths.append(str(link))
    return paths


def _plain_processes(paths: list[str], tasks: tuple[str, ...], n: int) -> float:
    """Wall time of ``n`` plain processes doing a share of the logs each, started together."""
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", SEQUENTIAL, json.dumps(paths[i::n]),
                               json.dumps(tasks)], stdout=subprocess.DEVNULL,
                              cwd=Path(__file__).resolve().parents[1],
                              env={**os.environ, "PYTHONWARNINGS": "ignore"})
             for i in range(n)]
    for proc in procs:
        if proc.wait() != 0:
            raise RuntimeError("a plain sequential process failed")
    return time.perf_counter() - t0


def run(quick: bool) -> dict[str, object]:
    logs = sorted((FLIGHTS / "ulog").glob("*.ulg"))
    if not logs:
        return {**dict.fromkeys(KEYS), "batch_bench_skipped":
                f"no ULogs in {FLIGHTS / 'ulog'} (the real logs live in ../shared/flights "
                "beside the clone)"}
    from replay.fleet.batch import ClusterSpec, run_batch
    from replay.fleet.tasks import TaskOptions

    tasks = ("info",) if quick else ("info", "estimate")
    with tempfile.TemporaryDirectory(prefix="aliv-bench-batch-") as tmp:
        paths = _repeated(Path(tmp), logs, FILES)
        result = run_batch(paths, tasks, TaskOptions(), Path(tmp) / "c.parquet",
                           ClusterSpec())
        proc = subprocess.run([sys.executable, "-c", SEQUENTIAL, json.dumps(paths),
                               json.dumps(tasks)], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).resolve().parents[1],
                              env={**os.environ, "PYTHONWARNINGS": "ignore"})
        sequential = json.loads(proc.stdout.strip().splitlines()[-1])
        plain = _plain_processes(paths, tasks, max(1, result.workers))
    overhead = result.elapsed_s - result.work_s / max(1, result.workers)
    return {
        "batch_logs_per_s": round(FILES / result.elapsed_s, 2),
        "batch_speedup_vs_sequential": round(sequential["elapsed_s"] / result.elapsed_s, 2),
        "batch_overhead_s": round(overhead, 2),
        "batch_plain_processes_speedup": round(sequential["elapsed_s"] / plain, 2),
        "batch_files": FILES,
        "batch_tasks": list(tasks),
        "batch_workers": result.workers,
        "batch_elapsed_s": round(result.elapsed_s, 2),
        "batch_sequential_s": round(sequential["elapsed_s"], 2),
        "batch_cluster_start_s": round(result.startup_s, 2),
        "batch_catalogue_write_s": round(result.write_s, 3),
        "batch_rows": len(result.rows),
        "batch_lost": len(result.lost),
    }
