"""What the simulated PX4 starts with, before it is told otherwise: its two links, the messages
it streams and their rates.

A module of its own, beside :mod:`.streams` (which builds the messages from the vehicle and
imports the model and the flight controller with it), so that ``aliv sim --help``, which names
the links and every stream's rate, imports nothing heavy. :mod:`.streams` and :mod:`.endpoint`
import these from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

DEFAULT_CONNECTION = "udpout:127.0.0.1:14550"  # where PX4 SITL sends to a ground station
DEFAULT_API_CONNECTION = "udpout:127.0.0.1:14540"  # PX4 SITL's API/offboard link (MAVSDK)


@dataclass(frozen=True)
class StreamSpec:
    name: str  # the MAVLink message
    default_hz: float  # on the ground-station link
    max_hz: float
    onboard_hz: float = 0.0  # on the API link (PX4's "onboard" mode)


#: The streamed messages and their default rates on the ground-station link (PX4 SITL's:
#: "normal" mode with px4-rc.mavlink's 50 Hz attitude, positions, targets and outputs) and
#: on the API link (PX4's "onboard" mode; its "unlimited" GPS_RAW_INT is every fix, 10 Hz).
STREAMS: dict[str, StreamSpec] = {s.name: s for s in (
    StreamSpec("SYS_STATUS", 1.0, 10.0, 5.0),
    StreamSpec("EXTENDED_SYS_STATE", 1.0, 50.0, 5.0),
    StreamSpec("HOME_POSITION", 0.5, 10.0, 0.5),
    StreamSpec("GPS_RAW_INT", 5.0, 50.0, 10.0),
    StreamSpec("VFR_HUD", 4.0, 50.0, 10.0),
    StreamSpec("BATTERY_STATUS", 0.5, 10.0, 0.5),
    StreamSpec("ATTITUDE", 50.0, 250.0, 100.0),
    StreamSpec("ATTITUDE_QUATERNION", 50.0, 250.0, 50.0),
    # aliv's ground station runs its own filters on the raw IMU and the barometer
    StreamSpec("HIGHRES_IMU", 50.0, 250.0, 50.0),
    StreamSpec("SCALED_PRESSURE", 20.0, 50.0, 1.0),
    StreamSpec("SERVO_OUTPUT_RAW", 50.0, 250.0, 10.0),
    StreamSpec("ACTUATOR_OUTPUT_STATUS", 10.0, 250.0, 0.0),
    # px4-rc.mavlink's 50 Hz (PX4 SITL measured: docs/px4-conformance.md)
    StreamSpec("LOCAL_POSITION_NED", 50.0, 250.0, 30.0),
    StreamSpec("GLOBAL_POSITION_INT", 50.0, 250.0, 50.0),
    StreamSpec("ATTITUDE_TARGET", 50.0, 250.0, 10.0),
    StreamSpec("POSITION_TARGET_LOCAL_NED", 50.0, 250.0, 10.0),
    # The simulator's ground truth, as PX4 SITL's HIL_STATE_QUATERNION stream sends it when
    # asked (px4-rc.mavlink asks for it on SIH's display link only): off unless asked for
    # (``aliv sim --truth`` asks for TRUTH_RATE_HZ on the ground-station link). Never in HIL.
    StreamSpec("HIL_STATE_QUATERNION", 0.0, 250.0, 0.0),
)}

#: HIL_STATE_QUATERNION's rate with ``aliv sim --truth``.
TRUTH_RATE_HZ = 25.0


def parse_rate(text: str, option: str = "--rate") -> tuple[str, float]:
    """``MSG=HZ`` of ``--rate`` (MSG any case); ValueError naming what is wrong."""
    name, sep, hz_text = text.partition("=")
    name = name.strip().upper()
    if not sep or not name:
        raise ValueError(f"{option} {text!r}: expected MSG=HZ, e.g. ATTITUDE=100")
    if name not in STREAMS:
        raise ValueError(f"{option} {text!r}: {name} is not streamed; one of: "
                         + ", ".join(STREAMS))
    try:
        hz = float(hz_text)
    except ValueError:
        raise ValueError(f"{option} {text!r}: {hz_text!r} is not a number") from None
    check_rate(name, hz)
    return name, hz


def check_rate(name: str, hz: float) -> float:
    spec = STREAMS[name]
    if not (math.isfinite(hz) and 0.0 <= hz <= spec.max_hz):
        raise ValueError(f"{name}: rate {hz!r} Hz outside 0..{spec.max_hz:g} (0 turns it off)")
    return hz
