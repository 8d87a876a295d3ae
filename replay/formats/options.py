"""How the log readers read (frozen configuration)."""

from __future__ import annotations

from dataclasses import dataclass

from analysis.model.airframe import ACTUATOR_NAMES, DEFAULT_OUTPUT_MAPPING

NAME_OUTPUTS = ("auto", "always", "never")


@dataclass(frozen=True)
class ReadOptions:
    """Options of :func:`replay.formats.reader.open_log`.

    ``output_mapping``: the actuator on each of the output channels 1..8 (the airframe's
    ``output_mapping``; the ALIV3's by default). ``name_outputs``: when to fill
    actuator_outputs' named columns (m1 .. s_theta4) from the channels: ``"auto"`` when the
    log can come from an ALIV3 (see :mod:`replay.formats.output_names`), ``"always"``, ``"never"``
    (then only servo1..16 hold values).
    """

    output_mapping: tuple[str, ...] = DEFAULT_OUTPUT_MAPPING
    name_outputs: str = "auto"

    def __post_init__(self) -> None:
        if sorted(self.output_mapping) != sorted(ACTUATOR_NAMES):
            raise ValueError("output_mapping must list each of " + ", ".join(ACTUATOR_NAMES)
                             + " exactly once")
        if self.name_outputs not in NAME_OUTPUTS:
            raise ValueError(f"name_outputs {self.name_outputs!r}: expected one of "
                             + ", ".join(NAME_OUTPUTS))
