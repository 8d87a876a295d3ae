"""The MAVLink link of the ground station: open, heartbeat, ask for telemetry, read raw bytes.

Reading is done here rather than with pymavlink's ``recv_msg``/``recv_match``, which parse one
message per call and hand out no bytes: :meth:`Link.read` returns each chunk exactly as it came
(a UDP datagram, or what a serial port or TCP socket had), so the recorder keeps garbage too,
and :meth:`Link.parse` decodes a chunk with ``mav.parse_buffer`` (robust parsing: bad bytes
come back as BAD_DATA messages). UDP and serial are read through the connection's own
``recv``; TCP sockets directly, because pymavlink's TCP ``recv`` prints to stdout on EOF and a
closed ``tcpin`` peer would otherwise spin (the socket stays readable at EOF).

Datagrams: PX4, ArduPilot and MAVProxy put whole frames in each UDP datagram, so a datagram
that ends inside a frame holds a frame cut short. Its bytes are dropped and counted
(``truncated``) rather than left in the parser, where they would swallow the start of the
next, good datagram. Set ``LinkConfig.whole_frames_per_datagram=False`` for a serial-to-UDP
bridge that splits frames across datagrams.
"""

from __future__ import annotations

import contextlib
import math
import select
import socket
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

from groundstation.link.protocol import LinkError, mavlink, mavutil, open_connection

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER, what QGroundControl uses

#: Telemetry the ground station asks for (Hz). HIGHRES_IMU at 250 Hz feeds the ground EKF.
DEFAULT_RATES_HZ: dict[str, float] = {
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
    rates_hz: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))
    heartbeat_period_s: float = 1.0
    whole_frames_per_datagram: bool = True
    read_size: int = 65536

    def __post_init__(self) -> None:
        for name, hz in self.rates_hz.items():
            message_id(name)
            if not (math.isfinite(hz) and hz >= 0):
                raise ValueError(f"rate of {name}: {hz} is not a rate in Hz (0 stops it)")


def parse_rate_options(options: list[str] | None) -> dict[str, float]:
    """``MSG=HZ`` options over the defaults (``--rate HIGHRES_IMU=100``)."""
    rates = dict(DEFAULT_RATES_HZ)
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


class Link:
    """One MAVLink connection, as the ground station uses it."""

    def __init__(self, config: LinkConfig) -> None:
        self.config = config
        self.conn = open_connection(config.connection, config.source_system,
                                    config.source_component, signing_key=config.signing_key)
        self.name = config.connection
        self.is_datagram = isinstance(self.conn, mavutil.mavudp)
        self.closed = False  # a TCP peer hung up
        self.truncated = 0
        self._next_heartbeat = 0.0
        self._tcp_client = isinstance(self.conn, mavutil.mavtcp)
        self._tcp_server = isinstance(self.conn, mavutil.mavtcpin)

    @property
    def mav(self) -> mavlink.MAVLink:
        """pymavlink's protocol object: the parser and the encoder (signed if keyed)."""
        return self.conn.mav

    # --- reading -----------------------------------------------------------------------
    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for bytes; True when some may be there."""
        fd = self.conn.fd
        if fd is None or self.closed:
            time.sleep(max(0.0, timeout))
            return False
        try:
            readable, _, _ = select.select([fd], [], [], max(0.0, timeout))
        except (OSError, ValueError):
            time.sleep(max(0.0, timeout))
            return False
        return bool(readable)

    def read(self) -> bytes:
        """One chunk exactly as received, b"" when nothing is waiting (never blocks)."""
        if self.closed:
            return b""
        if self._tcp_client:
            return self._read_tcp()
        if self._tcp_server:
            return self._read_tcpin()
        try:
            data = self.conn.recv(self.config.read_size)
        except OSError:
            return b""
        return data if isinstance(data, bytes | bytearray) and data else b""

    def _read_tcp(self) -> bytes:
        try:
            data = self.conn.port.recv(self.config.read_size)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:
            self.closed = True  # EOF or reset: pymavlink was opened without autoreconnect
        return data

    def _read_tcpin(self) -> bytes:
        c = self.conn
        if c.port is None:
            try:
                c.port, _ = c.listen.accept()
            except OSError:
                return b""
            c.port.setsockopt(socket.SOL_TCP, socket.TCP_NODELAY, 1)
            c.port.setblocking(False)
            c.fd = c.port.fileno()
        try:
            data = c.port.recv(self.config.read_size)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:  # the peer hung up: listen for the next one
            c.port.close()
            c.port = None
            c.fd = c.listen.fileno()
        return data

    def parse(self, chunk: bytes) -> list:
        """Decode a chunk: messages, BAD_DATA and UNKNOWN_* included, in order."""
        mav = self.conn.mav
        msgs = mav.parse_buffer(chunk) or []
        if self.is_datagram and self.config.whole_frames_per_datagram and mav.buf_len():
            drop_partial_frame(mav)
            self.truncated += 1
        return msgs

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

    def close(self) -> None:
        with contextlib.suppress(Exception):  # a dead port or socket: nothing left to do
            self.conn.close()


def drop_partial_frame(mav: mavlink.MAVLink) -> None:
    """Empty the parser's buffer (the bytes of a frame that will never complete)."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2


__all__ = ["DEFAULT_RATES_HZ", "Link", "LinkConfig", "LinkError", "message_id",
           "parse_rate_options"]
