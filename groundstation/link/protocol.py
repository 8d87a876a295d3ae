"""MAVLink plumbing shared by the ground station, the simulated vehicle and the HIL bridge.

MAVLink 2 and the ``common`` dialect throughout (:mod:`flightdata.mavlink.dialect`).
Connection strings are pymavlink's: ``udpin:HOST:PORT``,
``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, or a serial device with
``,BAUD`` (``/dev/ttyACM0,921600``). A bare ``HOST:PORT`` is read as pymavlink's
``mavlink_connection`` reads it (:func:`full_connection`): UDP, listening there, or sending
there for an output (forwarding), as MAVProxy's ``--master`` and ``--out`` take it. A
connection that cannot be opened raises :class:`LinkError` with a one-line message.

Signing: a key file holds a passphrase; the key is its SHA-256, as MAVProxy's ``signing
setup`` makes it.
"""

from __future__ import annotations

import hashlib
import ipaddress
import re
import socket
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from pymavlink import mavutil

from flightdata.mavlink.dialect import DIALECT


class LinkError(Exception):
    """A link that cannot be opened or used: one line, for the user."""


#: the kinds of network link, as pymavlink names them (``KIND:HOST:PORT``)
NETWORK_KINDS = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
#: a bare ``HOST:PORT``: a host with neither a path's slash nor a baud's comma, a port number
_HOST_PORT = re.compile(r"[^\s:/,]+:\d+")


def full_connection(connection: str, output: bool = False) -> str:
    """``connection`` with its kind: a bare ``HOST:PORT`` as pymavlink's
    ``mavlink_connection`` reads it, a UDP socket (any ``:`` and no known prefix is
    ``mavudp``) that listens on HOST:PORT (``udpin:``, its ``input=True`` default, as
    MAVProxy's ``--master 127.0.0.1:14550``), or, for an ``output``, one that sends there
    (``udpout:``, ``input=False``, as MAVProxy opens its ``--out``). Anything else (a kind
    given, a serial device, a file that exists) is returned unchanged."""
    if (_HOST_PORT.fullmatch(connection) and connection.split(":")[0] not in NETWORK_KINDS
            and not Path(connection).exists()):
        return f"{'udpout' if output else 'udpin'}:{connection}"
    return connection


def open_connection(connection: str, source_system: int, source_component: int,
                    signing_key: bytes | None = None,
                    output: bool = False) -> mavutil.mavfile:
    """Open a pymavlink connection on MAVLink 2 / common, or raise :class:`LinkError`.
    ``output``: the link forwards to another ground station (a bare HOST:PORT then sends
    there; :func:`full_connection`)."""
    if not isinstance(connection, str) or not connection.strip():
        raise LinkError("empty connection string")
    connection = full_connection(connection, output)
    kind = connection.split(":", 1)[0]
    known = NETWORK_KINDS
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
                            "tcp:, tcpin:, HOST:PORT)")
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


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody on this machine is using now (for a local pair of endpoints)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]
