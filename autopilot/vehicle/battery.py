"""A battery that drains with thrust: what BATTERY_STATUS and SYS_STATUS report.

A 4S lithium-polymer pack. The current is an avionics draw plus a term proportional to
rotor power; rotor power follows momentum theory, ``P = T^1.5 / sqrt(2 rho A)``, divided by
a propulsion efficiency. The open-circuit voltage falls linearly with the charge used, and
the internal resistance makes the terminal voltage sag under load. Simple, but it makes a
long hover visibly cost charge and a climb cost more than a descent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class BatteryParams:
    cells: int = 4
    capacity_mah: float = 5000.0
    cell_full_v: float = 4.2
    cell_empty_v: float = 3.5
    internal_resistance_ohm: float = 0.02
    avionics_current_a: float = 0.4
    rotor_disk_area_m2: float = 4 * math.pi * 0.127**2  # four 10-inch propellers
    air_density: float = 1.225  # kg/m^3
    propulsion_efficiency: float = 0.5


class Battery:
    """Charge state of one pack, advanced with the collective thrust it supplies."""

    def __init__(self, params: BatteryParams | None = None) -> None:
        self.params = params or BatteryParams()
        self.consumed_mah = 0.0
        self.current_a = self.params.avionics_current_a
        #: State of charge an injected battery failure reports instead of the true one.
        self.injected_remaining: float | None = None

    def update(self, dt: float, thrust_n: float) -> None:
        """Draw current for ``dt`` seconds while the rotors make ``thrust_n`` newtons."""
        p = self.params
        power_w = max(thrust_n, 0.0) ** 1.5 / math.sqrt(2 * p.air_density * p.rotor_disk_area_m2)
        self.current_a = p.avionics_current_a + power_w / p.propulsion_efficiency / self.voltage_v
        self.consumed_mah = min(self.consumed_mah + self.current_a * dt / 3.6, p.capacity_mah)

    @property
    def charge(self) -> float:
        """True state of charge, 0..1."""
        return max(0.0, 1.0 - self.consumed_mah / self.params.capacity_mah)

    @property
    def remaining(self) -> float:
        """Reported state of charge, 0..1 (the true one unless a failure is injected)."""
        return self.charge if self.injected_remaining is None else self.injected_remaining

    @property
    def open_circuit_v(self) -> float:
        p = self.params
        return p.cells * (p.cell_empty_v + (p.cell_full_v - p.cell_empty_v) * self.charge)

    @property
    def voltage_v(self) -> float:
        """Terminal voltage under the present load, V."""
        return self.open_circuit_v - self.current_a * self.params.internal_resistance_ohm

    @property
    def cell_voltages_v(self) -> list[float]:
        return [self.voltage_v / self.params.cells] * self.params.cells
