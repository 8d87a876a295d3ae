"""``aliv export`` and ``aliv.logs`` (issue 26): every topic of a log as a table, the names as
the log has them.

The references are the logs' own readers, not aliv's: pyulog for every ULog of
../shared/flights (each topic and instance, every value, as CSV read back with numpy and as
Parquet read back with pyarrow), pymavlink's ``ardupilotmega`` for a tlog's frames, the
``mcap`` package for an MCAP file's messages.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from aliv.logs import open_log
from aliv.main import main
from flightdata.mavlink.dialect import drop_partial_frame
from replay.formats.tables import read_tables
from replay.formats.tlog import split_records
from tests.helpers import flight_files, flight_path

_CHAR_ITEM = re.compile(r"(.*)\[(\d+)\]")


def _export(capsys, log: Path, out: Path, *options: str) -> dict:
    assert main(["export", str(log), "-o", str(out), "--json", *options]) == 0
    return json.loads(capsys.readouterr().out)


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    """A CSV as numpy reads it: column -> its cells as text."""
    with path.open(encoding="utf-8") as f:
        header = f.readline().rstrip("\n").split(",")
    cells = np.loadtxt(path, delimiter=",", quotechar='"', dtype=str, skiprows=1, ndmin=2,
                       encoding="utf-8")
    if cells.shape[0] == 0:
        cells = np.zeros((0, len(header)), dtype=str)
    assert cells.shape[1] == len(header), path
    return {name: cells[:, i] for i, name in enumerate(header)}


def _pyulog(path: Path):
    from pyulog import ULog

    with contextlib.redirect_stdout(io.StringIO()):
        return ULog(str(path), disable_str_exceptions=True)


def _expected_ulog_columns(d) -> dict[str, np.ndarray]:
    """What ulog2csv writes of one pyulog Data: timestamp first, no padding, a char array as
    its text up to the first NUL."""
    out: dict[str, np.ndarray] = {"timestamp": d.data["timestamp"]}
    chars: dict[str, list[str]] = defaultdict(list)
    for f in d.field_data:
        name = f.field_name
        if name == "timestamp" or name.startswith("_padding"):
            continue
        item = _CHAR_ITEM.fullmatch(name)
        if item and f.type_str == "char":
            chars[item.group(1)].append(name)
            out.setdefault(item.group(1), np.zeros(0))
        else:
            out[name] = d.data[name]
    for base, names in chars.items():
        rows = np.stack([d.data[n] for n in names], axis=1).astype(np.uint8)
        texts = []
        for row in rows:
            zero = np.flatnonzero(row == 0)
            texts.append("".join(map(chr, row[:zero[0]] if zero.size else row)))
        out[base] = np.asarray(texts, dtype=str)
    return out


def _check_ulog_export(path: Path, out: dict, read_back) -> None:
    """Every topic and instance pyulog reads of ``path``, every value, in the files ``out``
    (``aliv export --json``) names, as ``read_back(file)`` (column -> values) gives them
    (None: a CSV, each column parsed as pyulog's type)."""
    reference = _pyulog(path)
    assert out["time_column"] == "timestamp" and out["format"] == "ulog"
    assert set(out["tables"]) == {f"{d.name}_{d.multi_id}" for d in reference.data_list}
    for d in reference.data_list:
        name = f"{d.name}_{d.multi_id}"
        expected = _expected_ulog_columns(d)
        entry = out["tables"][name]
        assert Path(entry["file"]).stem == name and entry["rows"] == len(d.data["timestamp"])
        reader = read_back or _read_csv_as({c: v.dtype for c, v in expected.items()})
        back = reader(Path(entry["file"]))
        assert list(back) == list(expected), name  # ulog2csv's columns, in its order
        for column, values in expected.items():
            where = f"{path.name} {name}.{column}"
            got = back[column]
            if values.dtype.kind == "U":
                assert got.tolist() == values.tolist(), where
                continue
            if got.dtype.kind == "U":  # CSV text: read as the log's type
                got = got.astype(values.dtype)
            assert got.dtype == values.dtype, where
            np.testing.assert_array_equal(got, values, where)


def _read_parquet(path: Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return {name: np.asarray(table.column(name).to_numpy(zero_copy_only=False))
            for name in table.column_names}


def _read_csv_as(types: dict[str, np.dtype]):
    """A reader of a CSV whose columns should be ``types``: numpy's loadtxt parses each
    column as its type (the header is checked first)."""

    def read(path: Path) -> dict[str, np.ndarray]:
        with path.open(encoding="utf-8") as f:
            header = f.readline().rstrip("\n").split(",")
        assert header == list(types), path
        dtype = [(n, "U256" if t.kind == "U" else t) for n, t in types.items()]
        rows = np.loadtxt(path, delimiter=",", quotechar='"', dtype=dtype, skiprows=1,
                          ndmin=1, encoding="utf-8")
        return {name: rows[name] for name in header}

    return read


@pytest.mark.parametrize("path", flight_files("ulog/*.ulg"))
def test_every_ulog_topic_round_trips_against_pyulog(path, tmp_path, capsys):
    """All 13 (the corrupt_* ones too: pyulog reads them through, and aliv reads what pyulog
    reads), as CSV read back with numpy, each column as the log's type."""
    out = _export(capsys, path, tmp_path / "csv")
    _check_ulog_export(path, out, None)


@pytest.mark.reallogs
@pytest.mark.parametrize("rel", ["ulog/sample_log_small.ulg", "ulog/motor_failure.ulg",
                                 "ulog/sample_px4_events.ulg"])
def test_ulog_topics_round_trip_as_parquet(rel, tmp_path, capsys):
    """Parquet keeps the log's types (uint64 stamps, float32, int8 bools, text)."""
    path = flight_path(rel)
    out = _export(capsys, path, tmp_path / "parquet", "--format", "parquet")
    assert all(entry["file"].endswith(".parquet") for entry in out["tables"].values())
    _check_ulog_export(path, out, _read_parquet)


def _mavlink_reference(stamps: list[int], frames: list[bytes]) -> dict[str, list]:
    """pymavlink's ardupilotmega over each record: type -> (record time in s, message)."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega

    parser = ardupilotmega.MAVLink(None)
    parser.robust_parsing = True
    found: dict[str, list] = defaultdict(list)
    for stamp, frame in zip(stamps, frames, strict=True):
        for msg in parser.parse_buffer(frame) or ():
            if msg.get_type() != "BAD_DATA" and not msg.get_type().startswith("UNKNOWN_"):
                found[msg.get_type()].append((stamp * 1e-6, msg))
        if parser.buf_len():
            drop_partial_frame(parser)
    return found


def _flat(msg) -> dict[str, object]:
    out: dict[str, object] = {"sysid": msg.get_srcSystem(), "compid": msg.get_srcComponent()}
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        if isinstance(value, list):
            out.update({f"{name}[{i}]": v for i, v in enumerate(value)})
        else:
            out[name] = value.decode("utf-8", "replace") if isinstance(value, bytes) else value
    return out


@pytest.mark.reallogs
def test_a_tlogs_message_types_round_trip_against_pymavlink(tmp_path, capsys):
    path = flight_path("tlog/vtol.tlog")  # ArduPlane: ardupilotmega
    records = split_records(path.read_bytes())
    reference = _mavlink_reference(records.stamps_us, records.frames)
    out = _export(capsys, path, tmp_path / "csv")
    assert out["time_column"] == "time_s" and set(out["tables"]) == set(reference)
    for name, msgs in reference.items():
        back = _read_csv(Path(out["tables"][name]["file"]))
        assert out["tables"][name]["rows"] == len(msgs), name
        rows = [_flat(m) for _, m in msgs]
        assert list(back) == ["time_s", *rows[0]], name
        np.testing.assert_allclose(back["time_s"].astype(np.float64), [t for t, _ in msgs],
                                   rtol=0, atol=1e-6)
        for column in rows[0]:
            got, want = back[column], [r[column] for r in rows]
            if isinstance(want[0], str):
                assert got.tolist() == want, (name, column)
            elif isinstance(want[0], float):
                np.testing.assert_array_equal(got.astype(np.float64).astype(np.float32),
                                              np.asarray(want, np.float32), f"{name}.{column}")
            else:
                assert got.astype(np.int64).tolist() == want, (name, column)


@pytest.mark.reallogs
def test_the_time_column_of_a_tlog_is_each_records_time():
    path = flight_path("tlog/vtol.tlog")
    records = split_records(path.read_bytes())
    log = open_log(path)
    attitude = log.table("ATTITUDE")
    want = [s * 1e-6 for s, f in zip(records.stamps_us, records.frames, strict=True)
            if (f[5] if f[0] == 0xFE else f[7]) == 30]
    np.testing.assert_allclose(attitude["time_s"], want, rtol=0, atol=1e-6)
    assert attitude.dtype.names[:3] == ("time_s", "sysid", "compid")
    assert log.format == "tlog" and "read with the ardupilotmega dialect" in log.notes


def _scalars(payload: dict, prefix: str = "") -> dict[str, object]:
    out = {}
    for key, value in payload.items():
        if isinstance(value, dict):
            out.update(_scalars(value, f"{prefix}{key}."))
        elif not isinstance(value, list):
            out[f"{prefix}{key}"] = value
    return out


@pytest.mark.reallogs
def test_an_aliv_mcap_round_trips_against_the_mcap_package(tmp_path, capsys):
    from mcap.reader import make_reader

    mcap = tmp_path / "small.mcap"
    assert main(["convert", str(flight_path("ulog/sample_log_small.ulg")), "-o",
                 str(mcap)]) == 0
    capsys.readouterr()
    out = _export(capsys, mcap, tmp_path / "csv")
    assert out["format"] == "mcap" and out["time_column"] == "log_time"
    by_topic: dict[str, list] = defaultdict(list)
    with mcap.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            by_topic[channel.topic].append((message.log_time, json.loads(message.data)))
    assert set(out["tables"]) == set(by_topic) and "/flight/imu" in by_topic
    assert Path(out["tables"]["/flight/imu"]["file"]).name == "flight_imu.csv"
    for topic, messages in by_topic.items():
        back = _read_csv(Path(out["tables"][topic]["file"]))
        assert back["log_time"].astype(np.uint64).tolist() == [t for t, _ in messages], topic
        rows = [_scalars(p) for _, p in messages]
        for column in {k for row in rows for k in row}:
            want = [row.get(column) for row in rows]
            got = back[column]
            if all(isinstance(v, str) for v in want):
                assert got.tolist() == want, (topic, column)
            elif all(isinstance(v, bool) for v in want):
                assert got.tolist() == [str(v) for v in want], (topic, column)
            else:
                expected = [math.nan if v is None else float(v) for v in want]
                np.testing.assert_array_equal(got.astype(np.float64), expected,
                                              f"{topic}.{column}")


@pytest.mark.reallogs
def test_a_foreign_mcap_channel_of_bytes_is_its_time_and_hex(tmp_path, capsys):
    from mcap.reader import make_reader

    path = flight_path("mcap/TenMessages.mcap")
    out = _export(capsys, path, tmp_path / "csv", "--format", "parquet")
    with path.open("rb") as f:
        messages = [(m.log_time, m.data.hex()) for _, _, m in
                    make_reader(f).iter_messages(log_time_order=False)]
    import pyarrow.parquet as pq

    [(name, entry)] = out["tables"].items()
    frame = pq.read_table(entry["file"])
    assert name == "example" and frame.column_names == ["log_time", "data"]
    assert list(zip(frame.column("log_time").to_pylist(), frame.column("data").to_pylist(),
                    strict=True)) == messages


@pytest.mark.reallogs
def test_topics_select_by_exact_name_and_the_api_gives_arrays(tmp_path, capsys):
    path = flight_path("ulog/motor_failure.ulg")  # 3 actuator_outputs instances
    out = _export(capsys, path, tmp_path / "some", "--topics",
                  "actuator_outputs,vehicle_attitude_0")
    assert list(out["tables"]) == ["actuator_outputs_0", "actuator_outputs_1",
                                   "actuator_outputs_2", "vehicle_attitude_0"]
    assert sorted(p.name for p in (tmp_path / "some").iterdir()) == [
        f"{n}.csv" for n in out["tables"]]
    assert main(["export", str(path), "-o", str(tmp_path / "x"), "--topics",
                 "vehicle_attitude,nonsense_topic,ATTITUDE"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'nonsense_topic', 'ATTITUDE'" in err
    assert "actuator_outputs_0" in err and "more)" in err and not (tmp_path / "x").exists()

    log = open_log(path)
    assert log.topics == read_tables(path).names and log.time_column == "timestamp"
    attitude = log.table("vehicle_attitude")  # its only instance
    assert attitude.dtype.names[0] == "timestamp" and attitude.dtype["timestamp"] == np.uint64
    assert attitude.dtype["q[0]"] == np.float32 and len(attitude) > 100
    with pytest.raises(KeyError, match="3 instances"):
        log.table("actuator_outputs")
    with pytest.raises(KeyError, match="no ULog topic 'ATTITUDE'"):
        log.table("ATTITUDE")
    assert log.flight().format == "ulog" and "imu" in log.flight().topics
    try:
        import pandas  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pip install pandas"):
            log.dataframe("vehicle_attitude_0")
    else:
        frame = log.dataframe("vehicle_attitude_0")
        assert list(frame.columns) == list(attitude.dtype.names) and len(frame) == len(attitude)


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    noise = tmp_path / "noise.bin"
    noise.write_bytes(bytes(range(256)) * 4)
    cases = [
        ([str(tmp_path / "missing.ulg"), "-o", str(tmp_path / "o")], "no such file"),
        ([str(noise), "-o", str(tmp_path / "o")], "not a ULog, MCAP or MAVLink tlog"),
        ([str(noise), "-o", str(tmp_path / "no" / "such" / "dir")], "parent folder"),
        ([str(noise), "-o", str(noise)], "not a folder"),
        ([str(noise), "-o", str(tmp_path / "o"), "--format", "xlsx"], "invalid choice"),
    ]
    for argv, words in cases:
        code = 2
        try:
            code = main(["export", *argv])
        except SystemExit as exc:  # argparse's own usage errors
            code = int(exc.code or 0)
        err = capsys.readouterr().err
        assert code == 2 and words in err and err.count("\n") == 1, (argv, err)
        assert "Traceback" not in err
