"""The messages PX4 v1.14 sends that pymavlink 2.4.50's ``common`` dialect lacks.

PX4 v1.14 builds against mavlink/mavlink at 81524c2b (README.txt of ../shared/px4-sitl),
whose ``common.xml`` already defines, as work in progress, the events protocol (EVENT 410,
CURRENT_EVENT_SEQUENCE 411, REQUEST_EVENT 412, RESPONSE_EVENT_ERROR 413) and LINK_NODE_STATUS
8, ESC_INFO 290, ESC_STATUS 291 and TIME_ESTIMATE_TO_TARGET 380. pymavlink 2.4.50's generated
``common`` (and its ``development``) has none of them, so they arrive as ``UNKNOWN_410`` and
so on, with no CRC check. Their definitions (field names, types, order, from common.xml of that
era, ``mavlink/mavlink`` ``message_definitions/v1.0/common.xml`` at 0014eb4b) are below, and
:func:`register` builds a message class for each the way pymavlink's own generator does
(``pymavlink/generator/mavparse.py``: fields sorted by type size for the wire, ``crc_extra``
from the name, types and names of the base fields) and adds it to ``common``'s map, so that
every parser, decoder and ``send`` of the project knows them. The CRC extras it computes are
mavgen's: 160, 106, 33, 77, 117, 251, 10, 232 (``tests/groundstation/test_extra_messages.py``).
"""

from __future__ import annotations

import struct
from types import ModuleType

from pymavlink.dialects.v20 import common
from pymavlink.generator.mavcrc import x25crc

#: (id, name, fields in XML order as (type, name, array length)); no extensions among them
DEFINITIONS: tuple[tuple[int, str, tuple[tuple[str, str, int], ...]], ...] = (
    (8, "LINK_NODE_STATUS", (
        ("uint64_t", "timestamp", 0), ("uint8_t", "tx_buf", 0), ("uint8_t", "rx_buf", 0),
        ("uint32_t", "tx_rate", 0), ("uint32_t", "rx_rate", 0), ("uint16_t", "rx_parse_err", 0),
        ("uint16_t", "tx_overflows", 0), ("uint16_t", "rx_overflows", 0),
        ("uint32_t", "messages_sent", 0), ("uint32_t", "messages_received", 0),
        ("uint32_t", "messages_lost", 0))),
    (290, "ESC_INFO", (
        ("uint8_t", "index", 0), ("uint64_t", "time_usec", 0), ("uint16_t", "counter", 0),
        ("uint8_t", "count", 0), ("uint8_t", "connection_type", 0), ("uint8_t", "info", 0),
        ("uint16_t", "failure_flags", 4), ("uint32_t", "error_count", 4),
        ("int16_t", "temperature", 4))),
    (291, "ESC_STATUS", (
        ("uint8_t", "index", 0), ("uint64_t", "time_usec", 0), ("int32_t", "rpm", 4),
        ("float", "voltage", 4), ("float", "current", 4))),
    (380, "TIME_ESTIMATE_TO_TARGET", (
        ("int32_t", "safe_return", 0), ("int32_t", "land", 0),
        ("int32_t", "mission_next_item", 0), ("int32_t", "mission_end", 0),
        ("int32_t", "commanded_action", 0))),
    (410, "EVENT", (
        ("uint8_t", "destination_component", 0), ("uint8_t", "destination_system", 0),
        ("uint32_t", "id", 0), ("uint32_t", "event_time_boot_ms", 0),
        ("uint16_t", "sequence", 0), ("uint8_t", "log_levels", 0),
        ("uint8_t", "arguments", 40))),
    (411, "CURRENT_EVENT_SEQUENCE", (("uint16_t", "sequence", 0), ("uint8_t", "flags", 0))),
    (412, "REQUEST_EVENT", (
        ("uint8_t", "target_system", 0), ("uint8_t", "target_component", 0),
        ("uint16_t", "first_sequence", 0), ("uint16_t", "last_sequence", 0))),
    (413, "RESPONSE_EVENT_ERROR", (
        ("uint8_t", "target_system", 0), ("uint8_t", "target_component", 0),
        ("uint16_t", "sequence", 0), ("uint16_t", "sequence_oldest_available", 0),
        ("uint8_t", "reason", 0))),
)

#: MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET and MAV_EVENT_ERROR_REASON_UNAVAILABLE
EVENT_SEQUENCE_RESET = 1
EVENT_ERROR_UNAVAILABLE = 0

_FORMAT = {"uint8_t": ("B", 1), "int8_t": ("b", 1), "uint16_t": ("H", 2),
           "int16_t": ("h", 2), "uint32_t": ("I", 4), "int32_t": ("i", 4),
           "uint64_t": ("Q", 8), "int64_t": ("q", 8), "float": ("f", 4), "double": ("d", 8)}


def crc_extra(name: str, wire_fields: list[tuple[str, str, int]]) -> int:
    """mavparse's ``message_checksum``: the CRC of the name and the base fields' types,
    names and array lengths, in wire order, folded to a byte."""
    crc = x25crc()
    crc.accumulate_str(name + " ")
    for ftype, fname, length in wire_fields:
        crc.accumulate_str(ftype + " ")
        crc.accumulate_str(fname + " ")
        if length:
            crc.accumulate([length])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


def _message_class(msg_id: int, name: str,
                   fields: tuple[tuple[str, str, int], ...]) -> type[common.MAVLink_message]:
    """A class as mavgen's Python generator writes it for the message."""
    # the wire order: by type size, largest first, stable (mavparse's sort)
    wire = sorted(fields, key=lambda f: _FORMAT[f[0]][1], reverse=True)
    fieldnames = [f[1] for f in fields]
    ordered = [f[1] for f in wire]
    unpack = "<" + "".join(f"{f[2] or ''}{_FORMAT[f[0]][0]}" for f in wire)
    lengths = [f[2] or 1 for f in wire]
    orders = [ordered.index(n) for n in fieldnames]
    extra = crc_extra(name, list(wire))

    def __init__(self: common.MAVLink_message, *values: object) -> None:
        common.MAVLink_message.__init__(self, msg_id, name)
        self._fieldnames = fieldnames
        self._instance_field = None
        self._instance_offset = -1
        for field, value in zip(fieldnames, values, strict=True):
            setattr(self, field, value)

    def pack(self: common.MAVLink_message, mav: common.MAVLink,
             force_mavlink1: bool = False) -> bytes:
        flat: list[object] = []
        for field, length in zip(ordered, lengths, strict=True):
            value = getattr(self, field)
            flat.extend(value if length > 1 else [value])
        return self._pack(mav, extra, self.unpacker.pack(*flat), force_mavlink1=force_mavlink1)

    attrs = {
        "__doc__": f"{name} ({msg_id}), from mavlink's common.xml (not in pymavlink 2.4.50).",
        "id": msg_id, "msgname": name, "fieldnames": fieldnames, "ordered_fieldnames": ordered,
        "fieldtypes": [f[0] for f in fields], "fielddisplays_by_name": {},
        "fieldenums_by_name": {}, "fieldunits_by_name": {},
        "native_format": bytearray(("<" + "".join(_FORMAT[f[0]][0] for f in wire)).encode()),
        "orders": orders, "lengths": lengths, "array_lengths": [f[2] for f in wire],
        "crc_extra": extra, "unpacker": struct.Struct(unpack), "instance_field": None,
        "instance_offset": -1, "__init__": __init__, "pack": pack,
    }
    class_name = "MAVLink_" + name.lower() + "_message"
    return type(class_name, (common.MAVLink_message,), attrs)


CLASSES: dict[str, type[common.MAVLink_message]] = {}


def register(dialect: ModuleType = common) -> None:
    """Add the messages to a pymavlink dialect, ``common`` by default (``ardupilotmega``, which
    includes common.xml, gets the same classes); once, and a message the dialect itself already
    defines is left as it is."""
    for msg_id, name, fields in DEFINITIONS:
        mine = CLASSES.get(name)
        if msg_id in dialect.mavlink_map and dialect.mavlink_map[msg_id] is not mine:
            continue
        cls = mine or _message_class(msg_id, name, fields)
        CLASSES[name] = cls
        dialect.mavlink_map[msg_id] = cls
        setattr(dialect, f"MAVLINK_MSG_ID_{name}", msg_id)
        setattr(dialect, cls.__name__, cls)
