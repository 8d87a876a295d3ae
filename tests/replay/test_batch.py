"""``aliv batch`` on Dask and ``aliv catalogue`` (:mod:`replay.fleet`), on a few small real logs
and two bad files: one row per log and task with the errors where due, resume, the real
``dask scheduler`` / ``dask worker`` processes giving the same catalogue as the LocalCluster,
a worker killed mid-run losing no log, and DuckDB queries.

The clusters are started once per module (each start costs a few seconds of worker imports).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from aliv.main import main
from replay.fleet.batch import ClusterSpec, run_batch
from replay.fleet.tasks import TaskOptions
from tests import helpers

pytestmark = pytest.mark.reallogs

LOGS = ("ulog/sample_log_small.ulg", "ulog/sample_appended_multiple.ulg",
        "ulog/6ba1abc7-b433-4029-b8f5-3b2bb12d3b6c.ulg", "ulog/ekf_selector_whipsaw.ulg",
        "mcap/talker.mcap")
TASKS = ("info", "estimate")
#: what differs between two runs of the same work: when and how long
VOLATILE = ("elapsed_s", "done_at")
VENV_BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> list[str]:
    if helpers.flights_missing():
        pytest.skip(helpers.flights_missing())
    folder = tmp_path_factory.mktemp("logs")
    corrupt = folder / "corrupt.ulg"
    corrupt.write_bytes(b"ULog\x01\x12\x35" + bytes(range(256)) * 8)  # magic, then garbage
    foreign = folder / "notes.tlog"
    foreign.write_text("not a telemetry log\n" * 50)
    return [str(helpers.FLIGHTS / rel) for rel in LOGS] + [str(corrupt), str(foreign)]


@pytest.fixture(scope="module")
def local_run(logs, tmp_path_factory) -> tuple[Path, dict, dict]:
    """``aliv batch`` on a LocalCluster of two workers, then again (resume)."""
    out = tmp_path_factory.mktemp("local") / "c.parquet"
    argv = ["batch", *logs, "--do", ",".join(TASKS), "-o", str(out), "--workers", "2",
            "--json"]
    first = _json_of(argv)
    second = _json_of(argv)
    return out, first, second


def _json_of(argv: list[str]) -> dict:
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(argv)
    assert code == 0, buf.getvalue()
    return json.loads(buf.getvalue())


def _address(scheduler_file: Path) -> str | None:
    """The address in the scheduler's file, once it is written whole."""
    try:
        return json.loads(scheduler_file.read_text())["address"]
    except (OSError, ValueError, KeyError):
        return None


def _table(path: Path) -> list[dict]:
    rows = pq.read_table(path).to_pylist()
    return sorted(({k: v for k, v in r.items() if k not in VOLATILE} for r in rows),
                  key=lambda r: (r["path"], r["task"]))


def test_one_row_per_log_and_task_with_the_errors(local_run, logs):
    out, first, _ = local_run
    assert first["logs"] == len(logs) and first["lost"] == [] and first["workers"] == 2
    rows = {(Path(r["path"]).name, r["task"]): r for r in _table(out)}
    assert len(rows) == len(logs) * len(TASKS)
    for name in ("sample_log_small.ulg", "sample_appended_multiple.ulg"):
        assert rows[name, "info"]["status"] == rows[name, "estimate"]["status"] == "ok"
        est = rows[name, "estimate"]
        assert est["attitude_rmse_roll"] is not None and est["attitude_rmse_roll"] < 1.0
        assert est["format"] == "ulog" and "imu" in est["topics"] and len(est["sha256"]) == 64
    # readable, but without an IMU: info is fine, the rerun is an error naming the topics
    assert rows["ekf_selector_whipsaw.ulg", "info"]["status"] == "ok"
    whipsaw = rows["ekf_selector_whipsaw.ulg", "estimate"]
    assert whipsaw["status"] == "error" and "missing topics" in whipsaw["error"]
    for name in ("talker.mcap", "corrupt.ulg", "notes.tlog"):  # foreign, corrupt, not a log
        for task in TASKS:
            assert rows[name, task]["status"] == "error" and rows[name, task]["error"]
    assert "no flight topics" in rows["talker.mcap", "info"]["error"]
    assert first["done"] + first["failed"] == len(logs) and first["failed"] >= 4


def test_rerun_redoes_nothing(local_run, logs):
    out, _, second = local_run
    assert second["skipped"] == len(logs)
    assert second["done"] == second["failed"] == second["rows_written"] == 0


def test_real_scheduler_and_workers_give_the_same_catalogue(local_run, logs, tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes on loopback, as a cluster runs
    them; then one of the workers killed while the batch runs (its logs are rescheduled)."""
    out, _, _ = local_run
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen(
        [str(VENV_BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
         "--no-dashboard", "--scheduler-file", str(sched_file)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)]
    try:
        helpers.wait_for("the scheduler's file", lambda: _address(sched_file), 60)
        for i in range(2):
            procs.append(subprocess.Popen(
                [str(VENV_BIN / "dask"), "worker", "--scheduler-file", str(sched_file),
                 "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                 "--name", f"w{i}"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path))
        from distributed import Client

        with Client(scheduler_file=str(sched_file), timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
            address = client.scheduler.address
        remote = tmp_path / "remote.parquet"
        killed: list[int] = []

        def kill_a_busy_worker(_result, batch_client) -> None:
            if killed:
                return
            pids = batch_client.run(os.getpid)
            busy = [w for w, keys in batch_client.processing().items() if keys] or list(pids)
            killed.append(pids[busy[0]])
            os.kill(pids[busy[0]], signal.SIGKILL)  # its nanny starts a new one

        result = run_batch(logs, TASKS, TaskOptions(), remote, ClusterSpec(scheduler=address),
                           on_log=kill_a_busy_worker)
        assert killed and result.lost == []
        assert result.done + result.failed == len(logs)
        assert _table(remote) == _table(out)

        across = _json_of(["tune", "--across", logs[0], "--across", logs[1], "--across",
                           logs[2], "--scheduler", address, "--max-evaluations", "8",
                           "--json"])
        in_order = sorted(logs[:3])  # held back: the last by path
        assert across["tuned_on"] == [Path(p).name for p in in_order[:2]]
        assert across["held_back"] == [Path(in_order[2]).name]
        assert across["evaluations"] <= 8 and across["improved"] in (True, False)
        assert across["objective_after"] <= across["objective_before"]
    finally:  # the workers first: without their scheduler they would try to reconnect
        for group in (procs[1:], procs[:1]):
            for p in group:
                p.terminate()
            for p in group:
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


def test_catalogue_where_and_columns(local_run, capsys):
    out, _, _ = local_run
    capsys.readouterr()
    assert main(["catalogue", str(out), "--where", "task = 'estimate' AND status = 'error'",
                 "--columns", "name,error", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows} == {"ekf_selector_whipsaw.ulg", "talker.mcap",
                                         "corrupt.ulg", "notes.tlog"}
    assert main(["catalogue", str(out), "--where", "attitude_rmse_roll < 1"]) == 0
    text = capsys.readouterr().out
    assert "sample_log_small.ulg" in text and "talker.mcap" not in text


@pytest.mark.parametrize("argv,says", [
    (["--where", "attitude_rmse_roll >> 'x"], "--where"),
    (["--where", "no_such_column > 1"], "no_such_column"),
    (["--columns", "name,nope"], "nope"),
])
def test_catalogue_bad_query_is_one_line(local_run, capsys, argv, says):
    out, _, _ = local_run
    capsys.readouterr()
    assert main(["catalogue", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert says in err and err.count("\n") == 1 and "Traceback" not in err


def test_bad_arguments_are_one_line(tmp_path, capsys):
    for argv, says in ((["batch", str(tmp_path / "none.ulg")], "no such file"),
                       (["batch", str(tmp_path / "*.ulg")], "matches no file"),
                       (["batch", str(tmp_path), "-o", str(tmp_path / "c.csv")], ".parquet"),
                       (["batch", str(tmp_path), "--workers", "0"], "--workers"),
                       (["catalogue", str(tmp_path / "none.parquet")], "no such file")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert says in err and err.count("\n") == 1, err


def test_vibration_rows_and_a_missing_module(tmp_path, monkeypatch, capsys):
    """The vibration task's figures become ``vibration_*`` columns of the catalogue (in this
    process: the task is the same function a worker runs); without replay.vibration,
    ``--do vibration`` is one line and exit 2 before any cluster starts."""
    from replay.fleet.catalogue import read_rows, write_rows
    from replay.fleet.tasks import hash_file, process_log

    log = str(helpers.flight_path("ulog/sample_log_small.ulg"))
    sha, size, _ = hash_file(log)
    (row,) = process_log(log, sha, size, ("vibration",), TaskOptions())
    assert row["status"] == "ok", row["error"]
    levels = [k for k in row if k.startswith("vibration_") and k.endswith("_rms_total")]
    assert levels and all(row[k] > 0 for k in levels)
    write_rows(tmp_path / "v.parquet", [row])
    (back,) = read_rows(tmp_path / "v.parquet")
    assert all(back[k] == row[k] for k in levels)

    monkeypatch.setitem(sys.modules, "replay.vibration", None)  # as if it were not there
    assert main(["batch", log, "--do", "info,vibration", "-o",
                 str(tmp_path / "c.parquet")]) == 2
    err = capsys.readouterr().err
    assert "vibration" in err and err.count("\n") == 1


def test_fleet_report_is_one_self_contained_page(local_run, tmp_path):
    from replay.fleet.report import write_report

    out, _, _ = local_run
    page = tmp_path / "fleet.html"
    write_report(page, out)
    text = page.read_text()
    assert text.count("data:image/png;base64,") >= 2  # the time line and the RMSE
    assert "The flights on a time line" in text and "attitude RMSE" in text
    assert "src=\"http" not in text and "<script" not in text
    assert "talker.mcap" in text and "no flight topics" in text  # the errors are listed


def test_a_changed_file_replaces_its_rows_and_keeps_the_others():
    from replay.fleet.catalogue import merged, resume_key

    def row(path: str, sha: str, task: str, v: float) -> dict:
        return {"path": path, "sha256": sha, "task": task, "aliv_version": "1",
                "options": "{}", "value": v}

    old = [row("a", "1", "info", 1.0), row("a", "1", "tune", 2.0), row("b", "9", "info", 3.0)]
    # a.ulg changed (hash 2) and only its info was redone: its stale tune row goes
    new = merged(old, [row("a", "2", "info", 4.0)], {"a": "2", "b": "9"})
    assert sorted((r["path"], r["task"], r["value"]) for r in new) == [
        ("a", "info", 4.0), ("b", "info", 3.0)]
    assert resume_key(old[2]) == ("b", "9", "info", "1", "{}")
