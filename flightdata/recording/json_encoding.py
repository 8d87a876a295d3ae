"""The JSON of aliv's recordings: the encoding every JSON channel uses, and the jsonschemas
of the ``/mavlink/<MSG_TYPE>`` channels.

JSON rules (the same with orjson or the standard library): NaN and +-inf are written as
``null``; ``bytes`` as a list of integers 0..255; numpy values as their Python values; anything
else JSON has no type for as its ``str()``. Integers are written exactly, however large (a
JavaScript reader such as Foxglove sees those beyond 2**53 rounded). The schemas say
``"number"`` for float fields although the value may be ``null``: Foxglove cannot parse a
schema whose ``type`` is a list, so the description says it instead.

:func:`to_json` goes through :data:`fast_dumps` (orjson when installed, else
:func:`stdlib_dumps`) and falls back to a slow, sure path on what that raises on; the
benchmark and the tests set :data:`fast_dumps` to :func:`stdlib_dumps` to measure and check
the standard library's path.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from typing import Any

try:  # about 10x faster than the standard library here; optional
    import orjson
except ImportError:  # pragma: no cover - depends on the environment
    orjson = None  # type: ignore[assignment]


# --- JSON -----------------------------------------------------------------------------------
def _default(obj: Any) -> Any:
    """Values JSON has no type for (called by both encoders)."""
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return list(bytes(obj))
    tolist = getattr(obj, "tolist", None)  # numpy scalars and arrays
    if callable(tolist):
        return tolist()
    if isinstance(obj, (set, frozenset)):
        return list(obj)
    return safe_str(obj)


def safe_str(obj: object) -> str:
    try:
        return str(obj)
    except Exception:
        return f"<{type(obj).__name__}>"


_stdlib_encode = json.JSONEncoder(ensure_ascii=False, allow_nan=False, separators=(",", ":"),
                                  default=_default).encode
_safe_encode = json.JSONEncoder(ensure_ascii=True, allow_nan=False,
                                separators=(",", ":")).encode


def stdlib_dumps(obj: object) -> bytes:
    """The standard library's encoder under the rules (it raises on NaN: :func:`to_json`
    catches it)."""
    return _stdlib_encode(obj).encode("utf-8")


def _orjson_dumps(obj: Any) -> bytes:
    return orjson.dumps(obj, default=_default)


# The fast encoder; it raises on what the slow path below handles (NaN with the standard
# library, integers beyond 64 bits and non-string keys with orjson, lone surrogates with both).
fast_dumps: Callable[[Any], bytes] = _orjson_dumps if orjson is not None else stdlib_dumps
JSON_BACKEND = "orjson" if orjson is not None else "json"


def to_json(obj: object) -> bytes:
    """``obj`` as compact UTF-8 JSON; never raises (see the module doc for the rules)."""
    try:
        return fast_dumps(obj)
    except Exception:
        return _safe_dumps(obj)


def _safe_dumps(obj: Any) -> bytes:
    try:
        return _safe_encode(_plain(obj, 0)).encode("ascii")
    except Exception:  # a mapping whose items() raises, a recursion limit...
        return _safe_encode({"_unencodable": safe_str(type(obj).__name__)}).encode("ascii")


_MAX_DEPTH = 32


def _plain(obj: Any, depth: int) -> Any:
    """``obj`` as plain JSON values: finite floats, str keys, lists (the slow, sure path)."""
    if obj is None or obj is True or obj is False:
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, str):
        return str(obj)
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return list(bytes(obj))
    if depth >= _MAX_DEPTH:
        return safe_str(obj)
    if isinstance(obj, Mapping):
        return {k if isinstance(k, str) else safe_str(k): _plain(v, depth + 1)
                for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [_plain(v, depth + 1) for v in obj]
    tolist = getattr(obj, "tolist", None)
    if callable(tolist):
        try:
            return _plain(tolist(), depth + 1)
        except Exception:
            pass
    return safe_str(obj)


# --- the /mavlink/<MSG_TYPE> schemas --------------------------------------------------------
_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1), "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1), "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1),
}
_NULL_NOTE = "null when the value was NaN or infinite"
_ID_PROPERTIES = {
    "_sysid": {"type": "integer", "minimum": 0, "maximum": 255,
               "description": "MAVLink system id of the sender"},
    "_compid": {"type": "integer", "minimum": 0, "maximum": 255,
                "description": "MAVLink component id of the sender"},
}
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

_mavlink_classes_cache: dict[str, Any] | None = None


def _mavlink_classes() -> dict[str, Any]:
    """pymavlink's ``common`` message classes by name (imported on first use: 0.2 s)."""
    global _mavlink_classes_cache
    if _mavlink_classes_cache is None:
        try:
            from pymavlink.dialects.v20 import common
        except ImportError:  # pragma: no cover - pymavlink is a dependency
            _mavlink_classes_cache = {}
        else:
            _mavlink_classes_cache = {cls.msgname: cls for cls in common.mavlink_map.values()}
    return _mavlink_classes_cache


def _ardupilot_class(msg_type: str) -> Any:
    """ArduPilot's own message ``msg_type`` (pymavlink's ``ardupilotmega``), or None."""
    from flightdata.mavlink.dialect import ARDUPILOT_DIALECT, dialect_module

    found = _ARDUPILOT_CLASSES.get(msg_type)
    if found is None and not _ARDUPILOT_CLASSES:
        module = dialect_module(ARDUPILOT_DIALECT)
        _ARDUPILOT_CLASSES.update({c.msgname: c for c in module.mavlink_map.values()})
        found = _ARDUPILOT_CLASSES.get(msg_type)
    return found


_ARDUPILOT_CLASSES: dict[str, Any] = {}


def _scalar_schema(ctype: str) -> dict[str, Any]:
    if ctype in ("float", "double"):
        return {"type": "number"}
    if ctype.startswith("char"):
        return {"type": "string"}
    base = ctype.split("_mavlink_version")[0]  # pymavlink spells one as uint8_t_mavlink_version
    lo_hi = _INT_RANGES.get(base)
    if lo_hi is None:
        return {"type": "number"}
    return {"type": "integer", "minimum": lo_hi[0], "maximum": lo_hi[1]}


def _field_schema(ctype: str, length: int, unit: str | None, enum: str | None,
                  display: str | None) -> dict[str, Any]:
    words = [f"{ctype}[{length}]" if length else ctype]
    if unit:
        words.append(f"unit {unit}")
    if enum:
        words.append(f"{'bitmask' if display == 'bitmask' else 'enum'} {enum}")
    if ctype in ("float", "double"):
        words.append(_NULL_NOTE)
    description = "; ".join(words)
    if ctype.startswith("char"):
        schema: dict[str, Any] = {"type": "string"}
        if length:
            schema["maxLength"] = length
    elif length:
        schema = {"type": "array", "items": _scalar_schema(ctype), "maxItems": length}
    else:
        schema = _scalar_schema(ctype)
    schema["description"] = description
    return schema


def mavlink_json_schema(msg_type: str, example: Mapping[str, Any] | None = None
                        ) -> dict[str, Any]:
    """The jsonschema of ``/mavlink/<msg_type>`` payloads.

    From pymavlink's ``common`` definition when it has ``msg_type`` (else ``ardupilotmega``'s,
    for ArduPilot's own messages): every field with its JSON
    type (integer with the C type's range, number, string, array), C type, unit and enum in its
    description, all fields required. Otherwise inferred from ``example`` (a field's first
    value), which is the best we can do for a message of another dialect.
    """
    cls = _mavlink_classes().get(msg_type) or _ardupilot_class(msg_type)
    if cls is None:
        schema = _inferred_object_schema(example or {}, 0)
        schema["$schema"] = JSON_SCHEMA_DIALECT
        schema["title"] = f"mavlink.{msg_type}"
        schema["description"] = (f"MAVLink message {msg_type} (not in the common dialect: "
                                 "schema inferred from its first message)")
        schema["properties"].update(_ID_PROPERTIES)
        schema["required"] = ["_sysid", "_compid"]
        return schema
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    units = getattr(cls, "fieldunits_by_name", {}) or {}
    enums = getattr(cls, "fieldenums_by_name", {}) or {}
    displays = getattr(cls, "fielddisplays_by_name", {}) or {}
    properties: dict[str, Any] = {}
    for name, ctype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        properties[name] = _field_schema(ctype, lengths.get(name, 0), units.get(name),
                                         enums.get(name), displays.get(name))
    properties.update(_ID_PROPERTIES)
    doc = " ".join((cls.__doc__ or "").split())
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": f"mavlink.{msg_type}",
        "description": f"MAVLink message {msg_type} (id {cls.id}): {doc}".rstrip(": "),
        "type": "object",
        "properties": properties,
        "required": [*cls.fieldnames, "_sysid", "_compid"],
    }


def _inferred_schema(value: Any, depth: int) -> dict[str, Any] | None:
    """A Foxglove-parseable schema of one value (None: no JSON type to declare, e.g. null)."""
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, int):
        return {"type": "integer"}
    if isinstance(value, float):
        return {"type": "number", "description": _NULL_NOTE}
    if isinstance(value, str):
        return {"type": "string"}
    if isinstance(value, (bytes, bytearray, memoryview)):
        return {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255}}
    if depth >= 8:
        return None
    if isinstance(value, Mapping):
        return _inferred_object_schema(value, depth + 1)
    if isinstance(value, (list, tuple)):
        items = next((s for s in (_inferred_schema(v, depth + 1) for v in value[:1]) if s),
                     {"type": "number"})
        return {"type": "array", "items": items}
    return None


def _inferred_object_schema(value: Mapping[str, Any], depth: int) -> dict[str, Any]:
    properties: dict[str, Any] = {}
    for key, item in value.items():
        if key == "mavpackettype":
            continue
        schema = _inferred_schema(item, depth)
        if schema is not None:
            properties[str(key)] = schema
    return {"type": "object", "properties": properties}

