"""A battery that drains with the power the rotors draw.

Shaft power of a rotor is its drag torque times its speed, k |w|^3 (the toolbox's Q = k w^2),
divided by a motor/ESC efficiency, plus a constant avionics load. The pack voltage is an open-
circuit curve linear in state of charge minus the I R drop. Defaults: a 4S 5 Ah Li-ion pack
(74 Wh), enough for about eleven minutes of hover of the 4 kg toolbox quadrotor.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Battery", "BatteryParams"]


@dataclass(frozen=True, slots=True, kw_only=True)
class BatteryParams:
    capacity_wh: float = 74.0
    cells: int = 4
    cell_full_v: float = 4.2
    cell_empty_v: float = 3.5
    internal_resistance_ohm: float = 0.02
    efficiency: float = 0.7  # shaft power / electrical power
    avionics_w: float = 5.0


class Battery:
    """State of charge, integrated from electrical power."""

    def __init__(self, params: BatteryParams | None = None) -> None:
        self.params = params or BatteryParams()
        self.energy_wh = self.params.capacity_wh
        self.current_a = 0.0
        self.consumed_mah = 0.0

    @property
    def remaining(self) -> float:
        """State of charge, 0..1."""
        return max(0.0, self.energy_wh / self.params.capacity_wh)

    @property
    def open_circuit_v(self) -> float:
        p = self.params
        return p.cells * (p.cell_empty_v + (p.cell_full_v - p.cell_empty_v) * self.remaining)

    @property
    def voltage_v(self) -> float:
        return self.open_circuit_v - self.current_a * self.params.internal_resistance_ohm

    def drain(self, shaft_power_w: float, dt_s: float) -> None:
        """Draw the electrical power behind ``shaft_power_w`` for ``dt_s`` seconds."""
        p = self.params
        power = shaft_power_w / p.efficiency + p.avionics_w
        self.current_a = power / max(self.open_circuit_v, 1e-3)
        self.energy_wh = max(0.0, self.energy_wh - power * dt_s / 3600.0)
        self.consumed_mah += self.current_a * dt_s / 3.6
