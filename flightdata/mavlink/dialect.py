"""The MAVLink dialect every part of aliv speaks, and what is read off its messages alone.

MAVLink 2 and the ``common`` dialect throughout (pymavlink defaults to the ``all`` dialect on
MAVLink 1 unless told), with the messages of PX4's that pymavlink 2.4.50 lacks added to it
(:mod:`flightdata.mavlink.extra_messages`); PX4's custom mode numbers; the parser's reset. Both
the live side and the log readers import it, so it stands below both.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402  (the dialect module)

from flightdata.mavlink import extra_messages  # noqa: E402

# PX4's events protocol and the other messages PX4 v1.14 sends that pymavlink's common lacks
extra_messages.register()

DIALECT = "common"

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
