"""A seeded impairment proxy on loopback UDP, between two MAVLink endpoints under test.

The proxy stands where the *target* would be for a *client* that speaks first: the client
sends to :attr:`LossyUdpProxy.port`, the proxy passes each datagram on to the target from a
socket of its own and passes the target's replies back to whoever last spoke to it. Each
direction drops datagrams with its own probability, drawn from its own ``random.Random``
seeded from ``seed``, so the n-th datagram of a direction meets the same fate in every run.
It owes nothing to the wall clock: no delays, only loss (and, optionally, duplicates), so a
test through it asserts behaviour, never timing.

Both sockets are bound in the constructor, so the proxy is ready before :meth:`start` returns;
``with LossyUdpProxy(...) as proxy:`` starts and stops its thread.
"""

from __future__ import annotations

import contextlib
import random
import selectors
import socket
import threading
from dataclasses import dataclass, field

LOOPBACK = "127.0.0.1"


@dataclass
class DirectionTally:
    """What one direction of the proxy did."""

    passed: int = 0
    dropped: int = 0
    duplicated: int = 0


@dataclass
class ProxyTally:
    to_target: DirectionTally = field(default_factory=DirectionTally)
    to_client: DirectionTally = field(default_factory=DirectionTally)


class _Impairment:
    """One direction's seeded fate for each datagram: drop it, pass it once or twice."""

    def __init__(self, seed: int, direction: int, loss: float, duplicate: float) -> None:
        if not (0.0 <= loss <= 1.0 and 0.0 <= duplicate <= 1.0):
            raise ValueError(f"loss and duplicate are probabilities, got {loss}, {duplicate}")
        self._rng = random.Random(seed * 2 + direction)
        self.loss, self.duplicate = loss, duplicate

    def copies(self) -> int:
        if self._rng.random() < self.loss:
            return 0
        return 2 if self._rng.random() < self.duplicate else 1


class LossyUdpProxy:
    """Loopback UDP between a client and ``target_port``, losing datagrams both ways."""

    def __init__(self, target_port: int, *, loss_to_target: float = 0.0,
                 loss_to_client: float = 0.0, duplicate: float = 0.0, seed: int = 0) -> None:
        self.target = (LOOPBACK, target_port)
        self.tally = ProxyTally()
        self._to_target = _Impairment(seed, 0, loss_to_target, duplicate)
        self._to_client = _Impairment(seed, 1, loss_to_client, duplicate)
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for sock in (self._front, self._back):
            sock.bind((LOOPBACK, 0))
            sock.setblocking(False)
        self.port: int = self._front.getsockname()[1]
        self._client: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="lossy-udp-proxy",
                                        daemon=True)

    def start(self) -> LossyUdpProxy:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        self._front.close()
        self._back.close()

    def __enter__(self) -> LossyUdpProxy:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def _serve(self) -> None:
        with selectors.DefaultSelector() as selector:
            selector.register(self._front, selectors.EVENT_READ)
            selector.register(self._back, selectors.EVENT_READ)
            while not self._stop.is_set():
                for key, _ in selector.select(timeout=0.05):
                    self._drain(key.fileobj)  # type: ignore[arg-type]

    def _drain(self, sock: socket.socket) -> None:
        while True:
            try:
                data, sender = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:  # the other end is not up yet (an ICMP error)
                continue
            if sock is self._front:
                self._client = sender
                self._pass(data, self._back, self.target, self._to_target,
                           self.tally.to_target)
            elif self._client is not None:
                self._pass(data, self._front, self._client, self._to_client,
                           self.tally.to_client)

    @staticmethod
    def _pass(data: bytes, out: socket.socket, to: tuple[str, int], fate: _Impairment,
              tally: DirectionTally) -> None:
        copies = fate.copies()
        if copies == 0:
            tally.dropped += 1
            return
        tally.passed += 1
        tally.duplicated += copies - 1
        for _ in range(copies):
            # nobody there yet, or a full buffer: as on a real link, the datagram is lost
            with contextlib.suppress(ConnectionRefusedError, BlockingIOError):
                out.sendto(data, to)
