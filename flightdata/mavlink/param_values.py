"""Parameter values as the MAVLink parameter protocol carries them, for both ends of it.

PARAM_VALUE and PARAM_SET carry every value in a float field. PX4 puts an integer's bytes in
that field (byte-wise encoding); ArduPilot and most others send a float of the same value (a C
cast): ``bytewise`` says which. The ground station's client
(:mod:`groundstation.parameters.client`), the simulated PX4's server
(:mod:`groundstation.parameters.server`) and the log readers
(:mod:`replay.formats.mavlink_replay`) all use these functions.
"""

from __future__ import annotations

import math
import struct

from flightdata.mavlink.dialect import mavlink

INT_TYPES = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<B", mavlink.MAV_PARAM_TYPE_INT8: "<b",
    mavlink.MAV_PARAM_TYPE_UINT16: "<H", mavlink.MAV_PARAM_TYPE_INT16: "<h",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I", mavlink.MAV_PARAM_TYPE_INT32: "<i",
}
TYPE_NAMES = {mavlink.MAV_PARAM_TYPE_REAL32: "REAL32", mavlink.MAV_PARAM_TYPE_UINT8: "UINT8",
              mavlink.MAV_PARAM_TYPE_INT8: "INT8", mavlink.MAV_PARAM_TYPE_UINT16: "UINT16",
              mavlink.MAV_PARAM_TYPE_INT16: "INT16", mavlink.MAV_PARAM_TYPE_UINT32: "UINT32",
              mavlink.MAV_PARAM_TYPE_INT32: "INT32", mavlink.MAV_PARAM_TYPE_REAL64: "REAL64"}



def format_value(value: float, param_type: int) -> str:
    if param_type in INT_TYPES:
        return str(int(value))
    return f"{value:.7g}"  # a REAL32 holds about 7 significant digits


def decode_value(raw: float, param_type: int, bytewise: bool) -> float:
    fmt = INT_TYPES.get(param_type)
    if fmt is None or not bytewise:
        return float(raw)
    word = struct.pack("<f", raw)
    size = struct.calcsize(fmt)
    return float(struct.unpack(fmt, word[:size])[0])


def encode_value(value: float, param_type: int, bytewise: bool) -> float:
    fmt = INT_TYPES.get(param_type)
    if fmt is None or not bytewise:
        return float(value)
    packed = struct.pack(fmt, int(value)).ljust(4, b"\0")
    return struct.unpack("<f", packed)[0]


def same_value(a: float, b: float, param_type: int) -> bool:
    """Equal as the vehicle stores them (float32 for REAL32)."""
    if param_type in INT_TYPES:
        return int(a) == int(b)
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return struct.pack("<f", a) == struct.pack("<f", b)



def param_name(param_id: str | bytes) -> str:
    """A PARAM_VALUE / PARAM_SET ``param_id`` as text (up to its first NUL)."""
    if isinstance(param_id, bytes):
        param_id = param_id.split(b"\0", 1)[0].decode("ascii", errors="replace")
    return param_id.split("\0", 1)[0]
