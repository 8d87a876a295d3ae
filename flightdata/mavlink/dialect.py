"""The MAVLink dialect every part of aliv speaks, and what is read off its messages alone.

MAVLink 2 and the ``common`` dialect throughout (pymavlink defaults to the ``all`` dialect on
MAVLink 1 unless told), with the messages of PX4's that pymavlink 2.4.50 lacks added to it
(:mod:`flightdata.mavlink.extra_messages`); PX4's custom mode numbers; the parser's reset. Both
the live side and the log readers import it, so it stands below both.

ArduPilot sends messages of its own (AHRS, AHRS2, MEMINFO, EKF_STATUS_REPORT, ...) that only
pymavlink's ``ardupilotmega`` dialect knows. That dialect includes common.xml, so it decodes
everything ``common`` does (the same classes' CRC extras; PX4's extra messages are registered
in it too): a parser reading bytes from a vehicle whose HEARTBEAT says
``MAV_AUTOPILOT_ARDUPILOTMEGA`` is switched to it (:func:`follow_heartbeat`,
:func:`use_dialect`); for PX4 and everything else it stays ``common``. ``ardupilotmega`` is
imported on first use (30 ms).
"""

from __future__ import annotations

import os
from types import ModuleType

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402  (the dialect module)

from flightdata.mavlink import extra_messages  # noqa: E402

# PX4's events protocol and the other messages PX4 v1.14 sends that pymavlink's common lacks
extra_messages.register()

DIALECT = "common"
#: the dialect of ArduPilot's vehicles and links (a superset of ``common``)
ARDUPILOT_DIALECT = "ardupilotmega"
DIALECT_NAMES = (DIALECT, ARDUPILOT_DIALECT)
_MODULES: dict[str, ModuleType] = {DIALECT: mavlink}

#: A decoded MAVLink message: pymavlink's base class, which every message of the dialect
#: (PX4's extra ones too) and the parser's ``MAVLink_bad_data`` derive from.
MavlinkMessage = mavlink.MAVLink_message


# --- PX4's custom modes ---------------------------------------------------------------
PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
                  7: "STABILIZED", 8: "RATTITUDE"}
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL",
                      6: "LAND", 8: "FOLLOW_TARGET", 9: "PRECLAND"}


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """HEARTBEAT custom_mode of a PX4 mode: main mode in bits 16-23, sub mode in 24-31."""
    return (main_mode << 16) | (sub_mode << 24)


def px4_mode_name(custom_mode: int) -> str:
    """Name of a PX4 custom mode, e.g. "AUTO.TAKEOFF" or "OFFBOARD"."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    name = PX4_MAIN_MODES.get(main, f"MODE{main}")
    if main == 4:
        name += "." + PX4_AUTO_SUB_MODES.get(sub, str(sub))
    return name


def drop_partial_frame(mav: mavlink.MAVLink) -> None:
    """Empty the parser's buffer (the bytes of a frame that will never complete)."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2


# --- the dialect of a vehicle ---------------------------------------------------------------
def dialect_module(name: str) -> ModuleType:
    """pymavlink's module of dialect ``name`` ("common" or "ardupilotmega"), PX4's extra
    messages registered in it."""
    module = _MODULES.get(name)
    if module is None:
        if name != ARDUPILOT_DIALECT:
            raise ValueError(f"unknown MAVLink dialect {name!r} (known: "
                             f"{', '.join(DIALECT_NAMES)})")
        from pymavlink.dialects.v20 import ardupilotmega

        extra_messages.register(ardupilotmega)
        module = _MODULES[name] = ardupilotmega
    return module


def dialect_for(autopilot: int | None) -> str:
    """The dialect to read a vehicle with, from its HEARTBEAT's ``autopilot``:
    ``ardupilotmega`` for ArduPilot, ``common`` for PX4 and the rest."""
    return ARDUPILOT_DIALECT if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA else DIALECT


def parser_dialect(parser: mavlink.MAVLink) -> str:
    """The dialect a parser decodes with."""
    for name, module in _MODULES.items():
        if type(parser) is module.MAVLink:
            return name
    return DIALECT


def use_dialect(parser: mavlink.MAVLink, name: str) -> None:
    """Make ``parser`` decode with dialect ``name`` from its next byte on, in place: its buffer,
    sequence, signing and counters stay (a link's ``mav`` keeps sending as before). pymavlink
    generates the same ``MAVLink`` class for every dialect, whose methods look messages up in
    their own module's map, so the switch is the class of the object."""
    parser.__class__ = dialect_module(name).MAVLink


def follow_heartbeat(parser: mavlink.MAVLink, msg: MavlinkMessage) -> bool:
    """Switch ``parser`` to ``ardupilotmega`` when ``msg`` is a HEARTBEAT from ArduPilot (once:
    a link carrying ArduPilot is read with the superset from then on). True when it switched."""
    if msg._type != "HEARTBEAT" or msg.autopilot != mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return False
    if parser_dialect(parser) == ARDUPILOT_DIALECT:
        return False
    use_dialect(parser, ARDUPILOT_DIALECT)
    return True
