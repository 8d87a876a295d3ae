"""Any supported log into an MCAP file of our layout (``aliv convert LOG -o OUT.mcap``).

The flight (:func:`replay.formats.reader.open_log`) is written by
:mod:`flightdata.recording.flight_writer` into a
temporary folder beside ``OUT`` and renamed onto it when complete, so ``OUT`` is never a
half-written file. A tlog's frames go to ``/mavlink/raw`` too (re-decodable as a live
recording), as do the raw frames of one of our own recordings.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from flightdata.flight import Flight
from flightdata.recording.flight_layout import JSON_METADATA, TLOG_LINK
from flightdata.recording.flight_writer import WriteCounts, recorder_for, write_flight
from flightdata.recording.json_encoding import to_json
from flightdata.recording.reader import RecordingReader
from flightdata.recording.writer import RAW_TOPIC, RecordingError
from replay.formats.detect import LogError
from replay.formats.options import ReadOptions
from replay.formats.reader import open_log
from replay.formats.tlog import split_records


@dataclass(frozen=True)
class ConvertResult:
    flight: Flight
    output: Path
    counts: WriteCounts
    size_bytes: int


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def _check_output(src: Path, out: Path) -> None:
    if _same_file(src, out):
        raise LogError(f"{out}: is the input file; refusing to overwrite it")
    if out.is_dir():
        raise LogError(f"{out}: is a directory; give a file name (e.g. {out / 'flight.mcap'})")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise LogError(f"{out}: cannot write: no such directory {parent}")
    if not os.access(parent, os.W_OK):
        raise LogError(f"{out}: cannot write: permission denied in {parent}")


def _raw_frames(flight: Flight) -> tuple[Iterator[tuple[int, bytes]], str]:
    if flight.format == "tlog":
        records = split_records(flight.path.read_bytes())
        return zip((ts * 1000 for ts in records.stamps_us), records.frames,
                   strict=True), TLOG_LINK
    if flight.format == "mcap":
        reader = RecordingReader(flight.path, warn=False)
        return ((r.log_time_ns, r.payload) for r in reader.records(topics=(RAW_TOPIC,))
                if isinstance(r.payload, bytes)), "recording"
    return iter(()), ""


def metadata_of(flight: Flight) -> dict[str, str]:
    meta = {"converted_from": flight.path.name, "source_format": flight.format,
            "time_base": flight.time_base}
    values = {"vehicle": flight.vehicle, "parameters": flight.parameters,
              "parameter_changes": flight.parameter_changes, "warnings": flight.warnings,
              "sources": flight.sources}
    for key in JSON_METADATA:
        meta[key] = to_json(values[key]).decode("utf-8")
    return meta


def convert(src: Path | str, out: Path | str, options: ReadOptions | None = None
            ) -> ConvertResult:
    """Read ``src`` and write ``out`` (LogError, one line, on anything that stops it)."""
    src, out = Path(src), Path(out)
    _check_output(src, out)
    flight = open_log(src, options)
    try:
        folder = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent or "."))
    except OSError as exc:
        raise LogError(f"{out}: cannot write ({exc.strerror or exc})") from None
    try:
        try:
            rec = recorder_for(folder, metadata_of(flight))
            frames, link = _raw_frames(flight)
            with rec:
                counts = write_flight(rec, flight, frames, link)
            if rec.error is not None:
                raise LogError(f"{out}: writing failed ({rec.error})")
            os.replace(rec.path, out)
        except RecordingError as exc:
            raise LogError(f"{out}: {str(exc).splitlines()[0]}") from None
        except OSError as exc:
            raise LogError(f"{out}: cannot write ({exc.strerror or exc})") from None
    finally:
        with contextlib.suppress(OSError):
            shutil.rmtree(folder)
    return ConvertResult(flight, out, counts, out.stat().st_size)
