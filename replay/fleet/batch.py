"""``aliv batch`` on Dask distributed: the per-log tasks over many logs, into the catalogue.

The cluster is a :class:`distributed.LocalCluster` with one single-threaded worker process
per core (or ``workers``), or an existing one given by its scheduler's address
(``tcp://host:8786``). Only paths and small rows cross the wire: one task per log
(:func:`replay.fleet.tasks.hash_and_process`) hashes the file on its worker and runs the
log's tasks that the catalogue has no row for with the same content hash, aliv version and
options (:func:`replay.fleet.catalogue.resume_key`; all of them with ``redo``). A bad log
comes back as rows with their errors. A worker that dies has its logs rescheduled by the
scheduler, and a task that raises is retried (``retries``); a log that still cannot be done
is named in :attr:`BatchResult.lost` and gets no row, so the next run tries it again.
"""

from __future__ import annotations

import logging
import os
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from replay.fleet import catalogue
from replay.fleet.tasks import (
    TaskOptions,
    aliv_version,
    hash_and_process,
    hash_file,
    process_log,
)

RETRIES = 2
#: how long a batch waits for the first worker of an existing cluster
WORKER_WAIT_S = 60.0


@dataclass(frozen=True)
class ClusterSpec:
    """Where the work runs: ``scheduler`` (an address such as ``tcp://host:8786``), else a
    LocalCluster of ``workers`` processes (None: one per core)."""

    scheduler: str | None = None
    workers: int | None = None


@dataclass
class BatchResult:
    logs: int
    #: logs whose tasks ran this time and all came back ``ok``
    done: int = 0
    #: logs with at least one row in error this time (a bad log, a task it cannot support)
    failed: int = 0
    #: logs left alone: every task already in the catalogue
    skipped: int = 0
    #: logs that could not be done (their worker died too often): no row, retried next time
    lost: list[str] = field(default_factory=list)
    #: why each of them could not be done (the last error Dask gave, one line)
    why_lost: dict[str, str] = field(default_factory=dict)
    #: the rows written this time
    rows: list[dict[str, Any]] = field(default_factory=list)
    workers: int = 0
    elapsed_s: float = 0.0
    #: wall time of the cluster's start (a LocalCluster) and of the catalogue's write
    startup_s: float = 0.0
    write_s: float = 0.0

    @property
    def work_s(self) -> float:
        """The work's own time: the rows' task times added up."""
        return sum(r.get("elapsed_s") or 0.0 for r in self.rows)

    def as_json(self) -> dict[str, Any]:
        ran = self.done + self.failed
        return {"logs": self.logs, "done": self.done, "failed": self.failed,
                "skipped": self.skipped, "lost": list(self.lost),
                "why_lost": dict(self.why_lost), "workers": self.workers,
                "rows_written": len(self.rows), "elapsed_s": round(self.elapsed_s, 3),
                "logs_per_s": round(ran / self.elapsed_s, 3) if self.elapsed_s > 0 else None}

    def line(self) -> str:
        """The final one-line summary."""
        rate = self.as_json()["logs_per_s"]
        lost = f", {len(self.lost)} could not be done" if self.lost else ""
        return (f"{self.logs} logs: {self.done} done, {self.failed} failed, {self.skipped} "
                f"skipped (already in the catalogue){lost}; {self.elapsed_s:.1f} s"
                + (f", {rate:.2f} logs/s" if rate else "") + f" on {self.workers} workers")


@contextmanager
def open_client(spec: ClusterSpec) -> Iterator[Any]:
    """A Dask client on the cluster ``spec`` names, closed (with its LocalCluster) after."""
    client, local = _client(spec)
    try:
        yield client
    finally:
        client.close()
        if local is not None:
            local.close()


def _client(spec: ClusterSpec) -> tuple[Any, Any]:
    """(client, cluster or None)."""
    from distributed import Client, LocalCluster

    if spec.scheduler:
        try:
            return Client(spec.scheduler, timeout="10s"), None
        except OSError as exc:
            raise ValueError(f"--scheduler {spec.scheduler}: cannot connect "
                             f"({' '.join(str(exc).split())})") from None
    n = spec.workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _why(future: Any) -> str:
    try:
        exc = future.exception(timeout=5)
    except Exception as err:  # the scheduler could not say: say that
        exc = err
    text = " ".join(str(exc).split()) if exc is not None else ""
    return f"{type(exc).__name__}: {text}" if exc is not None else future.status


class _Bar:
    """Progress on stderr when it is a terminal (tqdm): logs done, failed, skipped, rate."""

    def __init__(self, total: int, enabled: bool) -> None:
        self._bar = None
        if enabled:
            try:
                from tqdm import tqdm
            except ImportError:  # pragma: no cover - tqdm comes with aliv's dependencies
                return
            self._bar = tqdm(total=total, desc="aliv batch", unit="log", leave=False)

    def update(self, result: BatchResult) -> None:
        if self._bar is not None:
            self._bar.n = result.done + result.failed + result.skipped + len(result.lost)
            self._bar.set_postfix_str(f"{result.done} done, {result.failed} failed, "
                                      f"{result.skipped} skipped", refresh=False)
            self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def run_batch(paths: list[str] | tuple[str, ...], tasks: tuple[str, ...], options: TaskOptions,
              catalogue_path: str | Path, cluster: ClusterSpec = ClusterSpec(),
              redo: bool = False, progress: bool = False,
              on_log: Callable[[BatchResult, Any], None] | None = None) -> BatchResult:
    """Run ``tasks`` over ``paths`` and merge the rows into the catalogue (module doc).
    ``on_log(result, client)`` is called after each log (for tests and progress)."""
    from distributed import as_completed

    started = time.perf_counter()
    old = catalogue.read_rows(catalogue_path)
    known = {catalogue.resume_key(r) for r in old}
    version = aliv_version()
    result = BatchResult(logs=len(paths))
    client, local = _client(cluster)
    result.startup_s = time.perf_counter() - started
    hashes: dict[str, str] = {}
    bar = _Bar(len(paths), progress)
    try:
        try:  # a scheduler without workers would leave the batch waiting for ever
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except TimeoutError:
            raise ValueError(f"--scheduler {cluster.scheduler}: no worker joined in "
                             f"{WORKER_WAIT_S:.0f} s") from None
        result.workers = len(client.scheduler_info(n_workers=-1)["workers"])
        futures = {}
        token = uuid.uuid4().hex[:12]  # keys of this batch only, on a shared cluster
        for i, path in enumerate(paths):
            done_before = frozenset(
                (sha, task) for (p, sha, task, v, opts) in known
                if p == path and v == version and opts == options.key(task)) if not redo \
                else frozenset()
            # the largest logs first: the last log to finish is then a small one, and the
            # workers end together (longest processing time first)
            f = client.submit(hash_and_process, path, tasks, options, done_before,
                              key=f"aliv-log-{token}-{i}", pure=False, retries=RETRIES,
                              priority=_size(path))
            futures[f.key] = (f, path)
        for future in as_completed([f for f, _ in futures.values()]):
            _, path = futures[future.key]
            if future.status != "finished":
                result.lost.append(path)
                result.why_lost[path] = _why(future)
            else:
                outcome = future.result()
                if outcome.sha256:
                    hashes[path] = outcome.sha256
                if outcome.skipped:
                    result.skipped += 1
                else:
                    result.rows += outcome.rows
                    if all(r["status"] == "ok" for r in outcome.rows):
                        result.done += 1
                    else:
                        result.failed += 1
            bar.update(result)
            if on_log is not None:
                on_log(result, client)
    finally:
        bar.close()
        t0 = time.perf_counter()
        if result.rows or not Path(catalogue_path).exists():
            catalogue.write_rows(catalogue_path, catalogue.merged(old, result.rows, hashes))
        result.write_s = time.perf_counter() - t0
        client.close()
        if local is not None:
            local.close()
    result.elapsed_s = time.perf_counter() - started
    return result


def _size(path: str) -> int:
    """The file's size where this machine sees it (a priority only: 0 when it does not)."""
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


def run_sequential(paths: list[str] | tuple[str, ...], tasks: tuple[str, ...],
                   options: TaskOptions) -> list[dict[str, Any]]:
    """The batch's work in this process, one log after another, without Dask or a catalogue:
    what the batch is measured against (``bench/batch.py``)."""
    rows: list[dict[str, Any]] = []
    for path in paths:
        sha, size, error = hash_file(path)
        if error is None:
            rows += process_log(path, sha, size, tasks, options)
    return rows
