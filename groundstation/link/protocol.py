"""MAVLink plumbing shared by the ground station, the simulated vehicle and the HIL bridge.

MAVLink 2 and the ``common`` dialect throughout (pymavlink defaults to the ``all`` dialect on
MAVLink 1 unless told), with the messages of PX4's that pymavlink 2.4.50 lacks added to it
(:mod:`groundstation.link.extra_messages`). Connection strings are pymavlink's: ``udpin:HOST:PORT``,
``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, or a serial device with
``,BAUD`` (``/dev/ttyACM0,921600``). A connection that cannot be opened raises
:class:`LinkError` with a one-line message.

Signing: a key file holds a passphrase; the key is its SHA-256, as MAVProxy's ``signing
setup`` makes it.
"""

from __future__ import annotations

import hashlib
import ipaddress
import os
import socket
import time
from collections.abc import Callable, Iterable
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402, F401  (re-exported)

from groundstation.link import extra_messages  # noqa: E402

# PX4's events protocol and the other messages PX4 v1.14 sends that pymavlink's common lacks
extra_messages.register()

DIALECT = "common"


class LinkError(Exception):
    """A link that cannot be opened or used: one line, for the user."""


def open_connection(connection: str, source_system: int, source_component: int,
                    signing_key: bytes | None = None) -> mavutil.mavfile:
    """Open a pymavlink connection on MAVLink 2 / common, or raise :class:`LinkError`."""
    if not isinstance(connection, str) or not connection.strip():
        raise LinkError("empty connection string")
    kind = connection.split(":", 1)[0]
    known = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
    baud = 57600
    device = connection
    if kind not in known:
        device, _, baud_text = connection.partition(",")
        if baud_text:
            try:
                baud = int(baud_text)
            except ValueError:
                raise LinkError(f"{connection}: baud rate {baud_text!r} is not a number") from None
        if not Path(device).exists():
            raise LinkError(f"{connection}: no such serial device (or use udpin:, udpout:, "
                            "tcp:, tcpin:)")
    elif connection.count(":") < 2:
        raise LinkError(f"{connection}: expected {kind}:HOST:PORT")
    try:
        conn = mavutil.mavlink_connection(
            device, baud=baud, source_system=source_system, source_component=source_component,
            dialect=DIALECT, autoreconnect=False, retries=1,
        )
    except Exception as exc:  # pymavlink raises socket, serial and plain exceptions alike
        raise LinkError(f"{connection}: cannot open ({_reason(exc)})") from None
    conn.mav.robust_parsing = True  # bad bytes are skipped and counted, never fatal
    if kind == "udpout":
        _bind_loopback_sender(conn, connection)
    if signing_key is not None:
        conn.setup_signing(signing_key, sign_outgoing=True)
    return conn


def _bind_loopback_sender(conn: mavutil.mavfile, connection: str) -> None:
    """A ``udpout`` socket speaks from an unbound port, which the kernel puts on every
    interface (0.0.0.0) at the first send: anyone on the network could then send to it. To a
    peer on this machine it speaks from loopback only; to another host, from whatever
    interface reaches it (the host given says where the link goes)."""
    host = connection.split(":")[1]
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: resolved by the kernel, left alone
        loopback = False
    if loopback:
        try:
            conn.port.bind(("127.0.0.1", 0))
        except OSError as exc:
            conn.close()
            raise LinkError(f"{connection}: cannot bind a loopback port ({_reason(exc)})") \
                from None


def _reason(exc: BaseException) -> str:
    text = getattr(exc, "strerror", None) or str(exc) or exc.__class__.__name__
    return text.splitlines()[0]


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing key: SHA-256 of the passphrase held in ``path``."""
    path = Path(path)
    try:
        passphrase = path.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise LinkError(f"--signing-key {path}: cannot read ({_reason(exc)})") from None
    if not passphrase:
        raise LinkError(f"--signing-key {path}: the file is empty (it must hold a passphrase)")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def require_signing(conn: mavutil.mavfile, key: bytes,
                    unsigned_allowed: Iterable[int] = (),
                    on_unsigned: Callable[[int], None] | None = None) -> None:
    """Accept only correctly signed messages, except the ids in ``unsigned_allowed``.

    pymavlink then drops every other unsigned or wrongly signed message (it raises
    "Invalid signature" inside the parser, which robust parsing turns into a bad-data
    message) and counts them in ``conn.mav.signing.reject_count`` / ``badsig_count``.
    """
    allowed = frozenset(unsigned_allowed)

    def allow(_mav: object, msg_id: int) -> bool:
        ok = msg_id in allowed
        if not ok and on_unsigned is not None:
            on_unsigned(msg_id)
        return ok

    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=allow)


def ground_time_ns() -> int:
    """The ground clock: Unix time in nanoseconds."""
    return time.time_ns()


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


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody on this machine is using now (for a local pair of endpoints)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]
