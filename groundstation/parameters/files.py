"""Parameter files as the MAVLink ground stations write them: QGroundControl's ``.params``,
MAVProxy's and Mission Planner's ``.parm``/``.param``.

Read (:func:`parse_param_text`, :func:`load_param_file`): the format is told by the content.

* **QGroundControl** (``ParameterManager::readParametersFromStream`` and
  ``writeParametersToStream`` in QGroundControl's ``src/FactSystem/ParameterManager.cc``):
  a header of ``#`` comments, first ``# Onboard parameters for Vehicle N`` and last
  ``# Vehicle-Id Component-Id Name Value Type``, then one line per parameter,
  ``sysid<TAB>compid<TAB>name<TAB>value<TAB>type`` with the type a MAV_PARAM_TYPE number
  (PX4 has INT32 = 6 and REAL32 = 9). QGroundControl skips a line that starts with ``#`` and,
  silently, any line that does not split into exactly five fields at tabs. It refuses the
  whole file when a line's sysid is not the vehicle's, and skips a line whose name the
  component lacks or whose type differs from the vehicle's. It converts the value with
  ``QString::toInt`` for the integer types (digits only: ``4001.0`` is no INT32) and
  ``toFloat`` for REAL32 (``FactMetaData::convertAndValidateRaw``).
* **MAVProxy** (``param save``/``param load``: pymavlink's ``mavparm.MAVParmDict``): ``NAME
  VALUE`` per line (``save`` writes ``"%-16.16s %f"``); ``load`` drops everything from a ``#``,
  reads a comma as a space, and wants two fields (a ``0x`` value is hexadecimal).
* **Mission Planner** (``ParamFile.loadParamFile``/``SaveParamFile`` in
  ``ExtLibs/Utilities/ParamFile.cs``): ``NAME,VALUE`` per line; a line starting with ``#`` is a
  comment; fields split at spaces, commas and tabs, and a line of other than two is skipped.

aliv is stricter than all three where they skip silently: a line they would ignore is an error
naming the file and the line (:class:`ParamFileError`), so that a file never means less to a
ground station than it does to aliv. A QGroundControl file must be QGroundControl's all
through; a MAVProxy or Mission Planner file has no QGroundControl line in it.

Write (:func:`qgc_text`): QGroundControl's format, the one that carries the ids and the types
(MAVProxy and Mission Planner skip its five-field lines; ``aliv params push`` reads all three).
Values: an integer type in decimal digits; a REAL32 as the shortest decimal that gives the same
float32 (``0.3``, not ``0.300000011920928955``) or, for a value that is no float32 (a tuned
double), the shortest that gives the same double; never an exponent.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightdata.mavlink.dialect import mavlink
from flightdata.mavlink.param_values import INT_TYPES, TYPE_NAMES

QGC, MAVPROXY, MISSION_PLANNER = "qgc", "mavproxy", "missionplanner"
FORMAT_NAMES = {QGC: "QGroundControl", MAVPROXY: "MAVProxy", MISSION_PLANNER: "Mission Planner"}

QGC_FIRST_LINE = "# Onboard parameters for Vehicle"
QGC_COLUMNS_LINE = "# Vehicle-Id Component-Id Name Value Type"

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32  # 9
INT32 = mavlink.MAV_PARAM_TYPE_INT32  # 6
REAL64 = mavlink.MAV_PARAM_TYPE_REAL64  # 10
#: MAV_PARAM_TYPE 1..10 (UINT8 .. REAL64): the numbers a QGroundControl line may carry.
PARAM_TYPES = range(mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_REAL64 + 1)
_TYPE_NAMES = {**TYPE_NAMES, mavlink.MAV_PARAM_TYPE_UINT64: "UINT64",
               mavlink.MAV_PARAM_TYPE_INT64: "INT64"}

_INT = re.compile(r"[+-]?[0-9]+")
_DECIMAL = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")
_NON_FINITE = {"nan": math.nan, "+nan": math.nan, "-nan": math.nan, "inf": math.inf,
               "+inf": math.inf, "-inf": -math.inf}


class ParamFileError(ValueError):
    """A parameter file that cannot be read as one: one line naming the file (and line)."""


@dataclass(frozen=True)
class FileEntry:
    """One parameter of a file. ``param_type``, ``sysid`` and ``compid``: QGroundControl's
    columns (None in MAVProxy and Mission Planner files, which have none)."""

    name: str
    value: float
    line: int
    param_type: int | None = None
    sysid: int | None = None
    compid: int | None = None


@dataclass(frozen=True)
class ParamFile:
    path: str
    format: str  # QGC, MAVPROXY or MISSION_PLANNER
    entries: tuple[FileEntry, ...]

    @property
    def format_name(self) -> str:
        return FORMAT_NAMES[self.format]

    @property
    def sysids(self) -> list[int]:
        """The system ids the file's lines name, in order of first appearance (QGC only)."""
        return list(dict.fromkeys(e.sysid for e in self.entries if e.sysid is not None))

    @property
    def compids(self) -> list[int]:
        return list(dict.fromkeys(e.compid for e in self.entries if e.compid is not None))

    def values(self) -> list[tuple[str, float]]:
        return [(e.name, e.value) for e in self.entries]

    def types(self) -> dict[str, int]:
        """name -> MAV_PARAM_TYPE of the entries that carry one."""
        return {e.name: e.param_type for e in self.entries if e.param_type is not None}

    def by_name(self) -> dict[str, FileEntry]:
        return {e.name: e for e in self.entries}


def type_name(param_type: int | None) -> str:
    if param_type is None:
        return "-"
    return _TYPE_NAMES.get(param_type, str(param_type))


# --- reading -------------------------------------------------------------------------------
def load_param_file(path: str | Path) -> ParamFile:
    """The parameter file at ``path`` (any of the three formats), or ParamFileError."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ParamFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ParamFileError(f"{path}: cannot read (not a text file: not UTF-8)") from None
    if "\0" in text:
        raise ParamFileError(f"{path}: cannot read (not a text file: it holds NUL bytes)")
    return parse_param_text(text, str(path))


def detect_format(lines: Sequence[str]) -> str:
    """QGC when the file has QGroundControl's first header line or its first parameter line
    has five fields; else Mission Planner when that line has a comma, else MAVProxy."""
    for line in lines:
        if line.startswith(QGC_FIRST_LINE):
            return QGC
        body = line.strip()
        if not body or body.startswith("#"):
            continue
        if len(line.split("\t")) == 5 or len(body.split("#", 1)[0].split()) == 5:
            return QGC
        return MISSION_PLANNER if "," in body.split("#", 1)[0] else MAVPROXY
    return MAVPROXY


def parse_param_text(text: str, source: str = "<text>") -> ParamFile:
    """The entries of a parameter file's text, in order; ``source`` names it in errors."""
    lines = text.removeprefix("\ufeff").splitlines()
    fmt = detect_format(lines)
    parse = _qgc_line if fmt == QGC else _two_field_line
    entries: dict[tuple[int | None, str], FileEntry] = {}
    for number, line in enumerate(lines, 1):
        where = f"{source}:{number}"
        entry = parse(line, number, where, fmt)
        if entry is None:
            continue
        key = (entry.compid, entry.name)
        old = entries.get(key)
        if old is not None:
            if not _same(old.value, entry.value) or old.param_type != entry.param_type:
                raise ParamFileError(f"{where}: {entry.name} is given twice, with different "
                                     f"values (line {old.line} and this one)")
            continue
        entries[key] = entry
    if not entries:
        raise ParamFileError(f"{source}: no parameters in the file")
    return ParamFile(source, fmt, tuple(entries.values()))


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _check_name(name: str, where: str) -> str:
    if not 0 < len(name) <= 16 or not name.isascii() or not name.isprintable() or any(
            c.isspace() for c in name):
        raise ParamFileError(f"{where}: {name!r} is not a parameter name (1-16 ASCII "
                             "characters, no spaces)")
    return name


def _qgc_line(line: str, number: int, where: str, fmt: str) -> FileEntry | None:
    # QGroundControl: `if (!line.startsWith("#"))` ... `line.split("\t")` ...
    # `if (wpParams.size() == 5)`; every other line is skipped. aliv takes blank lines and
    # comments as QGroundControl does and refuses the rest of what it would skip.
    if not line.strip() or line.lstrip().startswith("#"):
        return None
    fields = line.split("\t")
    if len(fields) != 5:
        if len(line.split()) == 5:
            why = "its fields are separated by spaces, not tabs"
        elif "#" in line:
            why = "a comment must be a line of its own, starting with '#'"
        else:
            why = f"it has {len(fields)} tab-separated field{'s' if len(fields) != 1 else ''}"
        raise ParamFileError(f"{where}: not a QGroundControl parameter line "
                             "'sysid<TAB>compid<TAB>name<TAB>value<TAB>type': "
                             f"{why} (QGroundControl would skip it)")
    if "#" in line:
        raise ParamFileError(f"{where}: a comment must be a line of its own, starting with "
                             "'#' (QGroundControl would read this line's type or value wrong)")
    if any(f != f.strip() or not f for f in fields):
        raise ParamFileError(f"{where}: a field is empty or has spaces around it "
                             f"({line.strip()!r})")
    sysid_text, compid_text, name, value_text, type_text = fields
    if not sysid_text.isdigit() or not 1 <= int(sysid_text) <= 255:
        raise ParamFileError(f"{where}: the system id {sysid_text!r} is not 1-255")
    if not compid_text.isdigit() or not 0 <= int(compid_text) <= 255:
        raise ParamFileError(f"{where}: the component id {compid_text!r} is not 0-255")
    _check_name(name, where)
    if not type_text.isdigit() or int(type_text) not in PARAM_TYPES:
        raise ParamFileError(f"{where}: the type {type_text!r} is not a MAV_PARAM_TYPE (1-10; "
                             "PX4 uses 6 for INT32 and 9 for REAL32)")
    param_type = int(type_text)
    value = _typed_value(value_text, param_type, name, where)
    return FileEntry(name, value, number, param_type, int(sysid_text), int(compid_text))


def _typed_value(text: str, param_type: int, name: str, where: str) -> float:
    if param_type in (REAL32, REAL64):
        return _decimal(text, where)
    # QString::toInt / toUInt: an integer in decimal digits
    if not _INT.fullmatch(text):
        raise ParamFileError(f"{where}: {name} is {type_name(param_type)}; {text!r} is not an "
                             "integer in decimal digits (QGroundControl reads it as one)")
    value = int(text)
    fmt = INT_TYPES.get(param_type)
    try:
        struct.pack(fmt or ("<Q" if param_type == mavlink.MAV_PARAM_TYPE_UINT64 else "<q"),
                    value)
    except struct.error:
        raise ParamFileError(f"{where}: {name}: {value} is out of range for "
                             f"{type_name(param_type)}") from None
    return float(value)


def _decimal(text: str, where: str, hex_ok: bool = False) -> float:
    if _DECIMAL.fullmatch(text):
        value = float(text)
        if math.isinf(value):
            raise ParamFileError(f"{where}: {text!r} is too large a number")
        return value
    if text.lower() in _NON_FINITE:
        return _NON_FINITE[text.lower()]
    if hex_ok and re.fullmatch(r"0[xX][0-9a-fA-F]+", text):
        return float(int(text[2:], 16))  # pymavlink mavparm: int(value[2:], 16)
    raise ParamFileError(f"{where}: {text!r} is not a number")


def _two_field_line(line: str, number: int, where: str, fmt: str) -> FileEntry | None:
    # pymavlink mavparm.load: line.split('#')[0].strip(); line.replace(',', ' '); split();
    # `if len(a) != 2: print("Invalid line")`. Mission Planner: split at ' ', ',' and '\t'.
    body = line.split("#", 1)[0].strip()
    if not body:
        return None
    fields = body.replace(",", " ").split()
    if len(fields) != 2:
        what = FORMAT_NAMES[fmt]
        if len(line.split("\t")) == 5:
            why = ("a QGroundControl line in a file that began as a "
                   f"{what} file: a file is one format all through")
        else:
            why = f"expected NAME VALUE or NAME,VALUE, got {len(fields)} fields"
        raise ParamFileError(f"{where}: {why} ({body!r})")
    name, value_text = fields
    _check_name(name, where)
    return FileEntry(name, _decimal(value_text, where, hex_ok=True), number)


# --- writing -------------------------------------------------------------------------------
def format_file_value(value: float, param_type: int) -> str:
    """A value as a QGroundControl line carries it (see the module doc)."""
    if param_type not in (REAL32, REAL64):
        return str(int(value))
    if not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if param_type == REAL32 and float(np.float32(value)) == value:
        text = np.format_float_positional(np.float32(value), unique=True, trim="-")
    else:
        text = np.format_float_positional(float(value), unique=True, trim="-")
    return "0" if text in ("-0", "0") else text


def qgc_text(rows: Iterable[tuple[str, float, int]], sysid: int, compid: int,
             comments: Iterable[str] = ()) -> str:
    """QGroundControl's ``.params`` text: its header (with ``comments`` as ``#`` lines between
    its first and last line) and a line per (name, value, MAV_PARAM_TYPE) row, in the order
    given."""
    if not 1 <= sysid <= 255 or not 0 <= compid <= 255:
        raise ParamFileError(f"system id {sysid} / component id {compid}: expected 1-255 / "
                             "0-255")
    out = [f"{QGC_FIRST_LINE} {sysid}", "#"]
    extra = [f"# {c}".rstrip() for text in comments for c in str(text).splitlines()]
    if extra:
        out += [*extra, "#"]
    out.append(QGC_COLUMNS_LINE)
    for name, value, param_type in rows:
        _check_name(name, name)
        if param_type not in PARAM_TYPES:
            raise ParamFileError(f"{name}: type {param_type} is not a MAV_PARAM_TYPE")
        out.append(f"{sysid}\t{compid}\t{name}\t{format_file_value(value, param_type)}\t"
                   f"{param_type}")
    return "\n".join(out) + "\n"


def aliv3_param_type(name: str) -> int:
    """The MAV_PARAM_TYPE the ALIV3's flight controller gives ``name`` (as ``aliv sim``
    serves it): INT32 for its integer parameters, REAL32 for the rest (the LQR, EKF and KF
    weights and the trims are floats)."""
    from analysis.control.flight_params import PARAM_SPECS

    spec = PARAM_SPECS.get(name)
    return INT32 if spec is not None and spec.integer else REAL32
