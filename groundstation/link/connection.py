"""The MAVLink link of the ground station: a :class:`~groundstation.link.transport.Transport`
(raw chunks in, bytes kept for the recorder) with the ground station's own duties on top: its
heartbeat and the stream rates it asks for.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from flightdata.mavlink.dialect import mavlink
from groundstation.link.protocol import LinkError
from groundstation.link.transport import Transport

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER, what QGroundControl uses

#: Named sets of telemetry rates (Hz) the ground station asks for when told to
#: (``aliv monitor --rates NAME``); by default it asks for none, and the vehicle keeps the
#: rates it has. PX4 keeps a rate it was asked for until it reboots, so a request over a
#: telemetry radio costs the pilot's own ground station its share of the link.
RATE_PROFILES: dict[str, dict[str, float]] = {
    # a USB cable or a local UDP link: everything the live view and the ground EKF use,
    # HIGHRES_IMU at 250 Hz among it (about 700 messages/s, 40 kB/s)
    "usb": {
        "ATTITUDE": 50.0,
        "ATTITUDE_QUATERNION": 50.0,
        "HIGHRES_IMU": 250.0,
        "SCALED_PRESSURE": 20.0,
        "SERVO_OUTPUT_RAW": 50.0,
        "LOCAL_POSITION_NED": 30.0,
        "ATTITUDE_TARGET": 20.0,
        "POSITION_TARGET_LOCAL_NED": 10.0,
        "SYS_STATUS": 1.0,
        "ACTUATOR_OUTPUT_STATUS": 10.0,
    },
    # a 57600-baud telemetry radio (about 5 kB/s, shared with QGroundControl): the attitude,
    # the outputs and the position at a few hertz, about 1 kB/s; no raw IMU
    "radio": {
        "ATTITUDE": 10.0,
        "SERVO_OUTPUT_RAW": 4.0,
        "LOCAL_POSITION_NED": 4.0,
        "SCALED_PRESSURE": 2.0,
        "SYS_STATUS": 1.0,
    },
}


def message_id(name: str) -> int:
    """MAVLink id of a message name of the common dialect (ValueError if unknown)."""
    msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name.upper()}", None)
    if msg_id is None:
        raise ValueError(f"unknown MAVLink message {name!r} (common dialect)")
    return int(msg_id)


@dataclass(frozen=True)
class LinkConfig:
    connection: str
    source_system: int = GCS_SYSTEM_ID
    source_component: int = GCS_COMPONENT_ID
    signing_key: bytes | None = None
    #: Message name -> rate in Hz asked with MAV_CMD_SET_MESSAGE_INTERVAL; 0 stops it.
    #: Empty (the default): nothing is asked, the vehicle's rates are left as they are.
    rates_hz: Mapping[str, float] = field(default_factory=dict)
    heartbeat_period_s: float = 1.0
    whole_frames_per_datagram: bool = True
    read_size: int = 65536

    def __post_init__(self) -> None:
        for name, hz in self.rates_hz.items():
            message_id(name)
            if not (math.isfinite(hz) and hz >= 0):
                raise ValueError(f"rate of {name}: {hz} is not a rate in Hz (0 stops it)")


def parse_rate_options(options: list[str] | None,
                       profile: str | None = None) -> dict[str, float]:
    """The rates to ask for: a named profile (``--rates usb``), then ``MSG=HZ`` options
    over it (``--rate HIGHRES_IMU=100``); empty when neither is given."""
    if profile is None:
        rates: dict[str, float] = {}
    elif profile in RATE_PROFILES:
        rates = dict(RATE_PROFILES[profile])
    else:
        raise ValueError(f"--rates {profile!r}: one of {', '.join(RATE_PROFILES)}")
    for option in options or ():
        name, sep, value = option.partition("=")
        if not sep:
            raise ValueError(f"--rate {option}: expected MSG=HZ, e.g. HIGHRES_IMU=100")
        try:
            hz = float(value)
        except ValueError:
            raise ValueError(f"--rate {option}: {value!r} is not a number") from None
        name = name.strip().upper()
        message_id(name)
        rates[name] = hz
    return rates


class Link(Transport):
    """One MAVLink connection, as the ground station uses it."""

    def __init__(self, config: LinkConfig) -> None:
        super().__init__(config.connection, config.source_system, config.source_component,
                         signing_key=config.signing_key,
                         whole_frames_per_datagram=config.whole_frames_per_datagram,
                         read_size=config.read_size)
        self.config = config
        self._next_heartbeat = 0.0

    # --- sending -----------------------------------------------------------------------
    def send_heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                     mavlink.MAV_STATE_ACTIVE)

    def service(self, now_s: float) -> None:
        """Periodic sending: the GCS heartbeat at 1 Hz."""
        if now_s >= self._next_heartbeat and not self.closed:
            self.send_heartbeat()
            self._next_heartbeat = now_s + self.config.heartbeat_period_s

    def request_streams(self, target_system: int, target_component: int) -> int:
        """Ask for each configured message at its rate; returns how many requests went."""
        sent = 0
        for name, hz in self.config.rates_hz.items():
            interval_us = 1e6 / hz if hz > 0 else -1.0
            self.conn.mav.command_long_send(
                target_system, target_component, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                float(message_id(name)), interval_us, 0, 0, 0, 0, 0)
            sent += 1
        return sent


__all__ = ["RATE_PROFILES", "Link", "LinkConfig", "LinkError", "message_id",
           "parse_rate_options"]
