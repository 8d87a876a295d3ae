"""A simulated flight battery: voltage, current and charge that drain with the thrust.

Enough for SYS_STATUS to show something a ground station can watch fall: a 4S LiPo whose
current grows with the rotor thrust (electrical power of a rotor goes as thrust^1.5 in
momentum theory), whose open-circuit voltage falls linearly with the charge used, and whose
internal resistance sags the voltage under load. Not a cell model; numbers are typical of a
2 kg quadrotor (about 18 A in hover, some 15 minutes of flight on 5 Ah).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BatteryConfig:
    cells: int = 4
    capacity_ah: float = 5.0
    cell_full_v: float = 4.2
    cell_empty_v: float = 3.5
    internal_resistance_ohm: float = 0.02
    idle_current_a: float = 0.5  # the autopilot, receivers, servos at rest
    hover_current_a: float = 18.0  # the four motors together, in hover


class SimulatedBattery:
    def __init__(self, config: BatteryConfig | None = None) -> None:
        self.config = config or BatteryConfig()
        self.used_ah = 0.0
        self.current_a = self.config.idle_current_a

    def update(self, thrust_ratio: float, dt_s: float) -> None:
        """``thrust_ratio``: the rotors' total thrust over the hover thrust (0 when stopped)."""
        cfg = self.config
        self.current_a = cfg.idle_current_a + cfg.hover_current_a * max(thrust_ratio, 0.0) ** 1.5
        self.used_ah = min(cfg.capacity_ah, self.used_ah + self.current_a * dt_s / 3600.0)

    @property
    def remaining(self) -> float:
        """Fraction of the charge left, 0..1."""
        return 1.0 - self.used_ah / self.config.capacity_ah

    @property
    def voltage_v(self) -> float:
        cfg = self.config
        open_circuit = cfg.cells * (cfg.cell_empty_v
                                    + (cfg.cell_full_v - cfg.cell_empty_v) * self.remaining)
        return open_circuit - cfg.internal_resistance_ohm * self.current_a
