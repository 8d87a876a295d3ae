"""What the live view reads off the ground station.

The view stands beside the live station, not on it (docs/architecture.md: ``web`` imports the
flight schema and ``analysis`` only), so what it reads of a
:class:`groundstation.station.GroundStation` is named here, as protocols the station has
structurally (``tests/web/test_live_station.py`` checks each member on a real one). Every
member is read, never written, and only in the station's thread
(``station.run(on_tick=view.update)``): the ring buffers have no locks.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np


class LiveBuffer(Protocol):
    """One topic's ring buffer of one vehicle (:class:`flightdata.telemetry.RingBuffer`)."""

    @property
    def total(self) -> int:
        """Rows ever appended (0: none yet)."""
        ...

    def window(self, seconds: float, now: float | None = None) -> dict[str, np.ndarray]: ...
    def latest(self) -> dict[str, float | str] | None: ...


class LiveVehicle(Protocol):
    """One system the station hears (:class:`groundstation.station.Vehicle`)."""

    @property
    def autopilot_compid(self) -> int | None:
        """The component asked for telemetry (None: no autopilot heard: a GCS, a camera)."""
        ...


class VehicleWords(Protocol):
    """What a vehicle told its pilot (:class:`flightdata.decoder.VehicleMessage`): a
    STATUSTEXT, or one of PX4's events as text."""

    @property
    def t(self) -> float:
        """Ground time, s since the epoch."""
        ...

    @property
    def severity(self) -> str: ...
    @property
    def text(self) -> str: ...


class LiveStation(Protocol):
    """What :class:`web.view.LiveView` and :class:`web.sources.LiveSource` read of the live
    ground station."""

    @property
    def clock(self) -> Callable[[], int]:
        """The ground clock, ns since the epoch."""
        ...

    @property
    def started_t(self) -> float:
        """When the station started, ground time (s)."""
        ...

    @property
    def link_name(self) -> str:
        """The link's name ("" without a link)."""
        ...

    @property
    def vehicles(self) -> Mapping[int, LiveVehicle]:
        """Every system heard, by system id."""
        ...

    @property
    def vehicle_messages(self) -> Sequence[VehicleWords]:
        """The newest of what the vehicles said, oldest first."""
        ...

    @property
    def vehicle_message_count(self) -> int:
        """How many messages the vehicles have said (more than are kept)."""
        ...

    def vehicle_ids(self) -> list[int]: ...
    def buffer(self, sysid: int, topic: str) -> LiveBuffer | None: ...
    def status(self) -> dict[str, Any]: ...

