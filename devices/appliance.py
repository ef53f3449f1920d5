"""Appliances and the user's demand for them.

Each appliance unit follows a two-state Markov process (Poisson switching): it is wanted "on"
for an exponential time of mean ``mean_on_s``, then "off" for one of mean ``mean_off_s``. What
the user wants (demand) and what runs (consumption) differ only when the home-gateway holds a
low-priority load off on the controller's command.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Priority(StrEnum):
    HIGH = "high"  # prerequisite for normal life: never switched off
    LOW = "low"  # curtailable, switched off in a predefined order


@dataclass(frozen=True, slots=True)
class ApplianceSpec:
    """One kind of appliance in a house (``units`` identical, independent units)."""

    name: str
    power_w: float
    priority: Priority
    mean_on_s: float
    mean_off_s: float
    units: int = 1

    @property
    def duty(self) -> float:
        """Stationary probability that a unit is wanted on."""
        return self.mean_on_s / (self.mean_on_s + self.mean_off_s)

    @property
    def mean_demand_w(self) -> float:
        return self.units * self.power_w * self.duty


class Load:
    """One appliance unit: the user's wish (``demanded``) and the gateway's hold (``held``)."""

    __slots__ = ("spec", "unit", "demanded", "held", "bit")

    def __init__(self, spec: ApplianceSpec, unit: int, demanded: bool) -> None:
        self.spec = spec
        self.unit = unit
        self.demanded = demanded
        self.held = False
        self.bit = 0  # its bit in its house's masks (set by the house: curtailable loads only)

    @property
    def curtailable(self) -> bool:
        return self.spec.priority is Priority.LOW

    @property
    def running(self) -> bool:
        return self.demanded and not self.held

    @property
    def power_w(self) -> float:
        return self.spec.power_w

    def __repr__(self) -> str:
        state = "on" if self.running else ("held" if self.held and self.demanded else "off")
        return f"Load({self.spec.name}#{self.unit} {state})"
