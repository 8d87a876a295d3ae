"""One MAVLink connection read as raw chunks, with its peer: the ground station's link and
the HIL plant's link to the board both read through :class:`Transport`.

Reading is done here rather than with pymavlink's ``recv_msg``/``recv_match``, which parse one
message per call and hand out no bytes: :meth:`Transport.read` returns each chunk exactly as it
came (a UDP datagram, or what a serial port or TCP socket had), so a recorder keeps garbage
too, and :meth:`Transport.parse` decodes a chunk as ``mav.parse_buffer`` would (robust
parsing: bad bytes come back as BAD_DATA messages), with the compiled splitter of
:mod:`flightdata.mavlink.framing`. UDP and serial are read through the connection's own
``recv``; TCP sockets directly, because pymavlink's TCP ``recv`` prints to stdout on EOF and a
closed ``tcpin`` peer would otherwise spin (the socket stays readable at EOF).

Datagrams: PX4, ArduPilot and MAVProxy put whole frames in each UDP datagram, so a datagram
that ends inside a frame holds a frame cut short. Its bytes are dropped and counted
(``truncated``) rather than left in the parser, where they would swallow the start of the
next, good datagram. Pass ``whole_frames_per_datagram=False`` for a serial-to-UDP bridge that
splits frames across datagrams.

The peer: who is at the other end, where the connection kind lets one tell. ``udpout``, ``tcp``
and serial have one from the start; ``udpin`` once something arrived (replies go to the
senders seen); ``tcpin`` while a client is connected (when it hangs up, the next one is
accepted, and :attr:`Transport.peer_generation` counts them). A TCP client's hang-up, or a
serial device that went away, sets :attr:`Transport.closed`; :meth:`Transport.reopen` tries
again.
"""

from __future__ import annotations

import contextlib
import select
import socket
import time

from flightdata.mavlink.dialect import mavlink
from flightdata.mavlink.framing import FrameReader
from groundstation.link.protocol import LinkError, full_connection, mavutil, open_connection

#: the kernel receive buffer asked for on datagram links (capped by net.core.rmem_max)
RECEIVE_BUFFER_BYTES = 4 * 2**20
#: a ``udpin`` link answers at most this many senders (pymavlink sends everything to every
#: sender it ever heard: a flood from many ports would be answered many times over)
MAX_UDP_PEERS = 8
#: the first byte of a MAVLink 1 or 2 frame: a sender whose datagram starts otherwise is
#: read, never answered
MAVLINK_START_BYTES = frozenset({0xFE, 0xFD})


class Transport:
    """A MAVLink connection read chunk by chunk."""

    def __init__(self, connection: str, source_system: int, source_component: int,
                 signing_key: bytes | None = None, whole_frames_per_datagram: bool = True,
                 read_size: int = 65536, output: bool = False) -> None:
        # with its kind: a bare HOST:PORT shows (and reopens) as the UDP link it is
        self.name = full_connection(connection, output)
        self._source = (source_system, source_component)
        self._signing_key = signing_key
        self.whole_frames_per_datagram = whole_frames_per_datagram
        self.read_size = read_size
        self.closed = False  # a TCP peer hung up, or the serial device went away
        self.truncated = 0
        self.unanswered_senders = 0  # udpin datagrams from senders not taken as peers
        self.peer_generation = 0  # tcpin: clients accepted so far
        self.conn = open_connection(self.name, source_system, source_component, signing_key)
        self._frames: FrameReader | None = None
        self._kind_of_connection()
        self._enlarge_receive_buffer()

    def _kind_of_connection(self) -> None:
        conn = self.conn
        self.is_datagram = isinstance(conn, mavutil.mavudp)
        self.listens = (isinstance(conn, mavutil.mavtcpin)
                        or (self.is_datagram and conn.udp_server))
        self._tcp_client = isinstance(conn, mavutil.mavtcp)
        self._tcp_server = isinstance(conn, mavutil.mavtcpin)
        self._serial = isinstance(conn, mavutil.mavserial)

    def _enlarge_receive_buffer(self) -> None:
        """A datagram socket's kernel buffer holds what arrives while the station is busy
        (a recording flush, a burst of junk): Linux's default, about 200 KiB, is two seconds
        of a 921600-baud link, gone in one stall; ask for RECEIVE_BUFFER_BYTES (the kernel
        caps it at net.core.rmem_max, 4 MiB here)."""
        sock = getattr(self.conn, "port", None)
        if self.is_datagram and isinstance(sock, socket.socket):
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)

    @property
    def mav(self) -> mavlink.MAVLink:
        """pymavlink's protocol object: the parser and the encoder (signed if keyed)."""
        return self.conn.mav

    @property
    def has_peer(self) -> bool:
        """Whether what is sent now reaches someone (as far as the connection can tell)."""
        if self.closed:
            return False
        if self._tcp_server:
            return self.conn.port is not None
        if self.listens:  # udpin
            return bool(self.conn.clients)
        return True

    def forget_peer(self) -> None:
        """Wait for a new peer: a ``udpin`` forgets the senders seen, a ``tcpin`` drops its
        client. Other kinds keep theirs."""
        if self._tcp_server and self.conn.port is not None:
            self._drop_tcpin_client()
        elif self.listens:
            self.conn.clients.clear()
            self.conn.clients_last_alive.clear()

    # --- reading -----------------------------------------------------------------------
    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for bytes (or a TCP client); True when some may be there."""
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
            return self._read_socket(self.conn.port)
        if self._tcp_server:
            return self._read_tcpin()
        if self.listens:  # udpin
            return self._read_udpin()
        try:
            data = self.conn.recv(self.read_size)
        except OSError:
            if self._serial:
                self.closed = True  # the device went away (a USB board rebooting)
            return b""
        return data if isinstance(data, bytes | bytearray) and data else b""

    def _read_udpin(self) -> bytes:
        """pymavlink's ``mavudp.recv``, but a sender becomes a peer (one that is answered)
        only if its datagram starts as a MAVLink frame and fewer than MAX_UDP_PEERS are
        known; a known peer stays one."""
        c = self.conn
        try:
            data, sender = c.port.recvfrom(65535)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return b""
        except OSError:
            return b""
        if sender in c.clients:
            c.clients_last_alive[sender] = time.time()
        elif data and data[0] in MAVLINK_START_BYTES and len(c.clients) < MAX_UDP_PEERS:
            c.clients.add(sender)
            c.clients_last_alive[sender] = time.time()
        else:
            self.unanswered_senders += 1
        return data

    def _read_socket(self, sock: socket.socket) -> bytes:
        try:
            data = sock.recv(self.read_size)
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
            self.peer_generation += 1
        try:
            data = c.port.recv(self.read_size)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:  # the peer hung up: listen for the next one
            self._drop_tcpin_client()
        return data

    def _drop_tcpin_client(self) -> None:
        c = self.conn
        with contextlib.suppress(OSError):
            c.port.close()
        c.port = None
        c.fd = c.listen.fileno()

    def parse(self, chunk: bytes) -> list:
        """Decode a chunk: messages, BAD_DATA and UNKNOWN_* included, in order (the
        station's compiled splitter, :class:`~flightdata.mavlink.framing.FrameReader`, with
        the connection's parser's dialect and signing)."""
        reader = self._frames
        if reader is None or reader.parser is not self.conn.mav:  # new, or reopened
            reader = self._frames = FrameReader(
                self.conn.mav, self.is_datagram and self.whole_frames_per_datagram)
        truncated = reader.truncated
        msgs = reader.split(chunk)
        self.truncated += reader.truncated - truncated
        return msgs

    def receive(self, timeout: float) -> list:
        """Wait up to ``timeout`` s, then decode everything waiting (possibly nothing)."""
        msgs: list = []
        if self.wait(timeout):
            while chunk := self.read():
                msgs.extend(self.parse(chunk))
        return msgs

    # --- sending -----------------------------------------------------------------------
    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.conn.mav.send(msg)

    def write(self, data: bytes) -> None:
        """Raw bytes, as they are (forwarding)."""
        if not self.closed:
            with contextlib.suppress(OSError):
                self.conn.write(data)

    # --- life --------------------------------------------------------------------------
    def reopen(self) -> bool:
        """After :attr:`closed`: try once to open the connection again; True when open."""
        if not self.closed:
            return True
        with contextlib.suppress(Exception):
            self.conn.close()
        try:
            self.conn = open_connection(self.name, *self._source, self._signing_key)
        except LinkError:
            return False
        self._kind_of_connection()
        self.closed = False
        return True

    def close(self) -> None:
        with contextlib.suppress(Exception):  # a dead port or socket: nothing left to do
            self.conn.close()
