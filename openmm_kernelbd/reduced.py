"""Reduced units (docs/theory.md section 1) and the mapping to real ones.

``sigma_r = nr^(-1/3)``, ``eps_r = kT``, ``m_r = m``,
``tau_r = sigma_r sqrt(m_r/eps_r)``. Outcomes depend only on the reduced
compressibility ``kt_r = kappa_r nr kT``, the neighbour count Nc, the ratio
``dt~/zeta~`` and the reduced pressure ``P~ = P sigma_r^3/kT``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import openmm.unit as u

from . import units

# kind -> (internal converter, internal unit, powers of (sigma [nm], kT [kJ/mol], m [dalton], tau [ps]))
_KINDS = {
    "length": (units.length, units.LENGTH, (1, 0, 0, 0)),
    "time": (units.time, units.TIME, (0, 0, 0, 1)),
    "energy": (lambda q, name: q.value_in_unit(units.ENERGY), units.ENERGY, (0, 1, 0, 0)),
    "pressure": (units.pressure, units.PRESSURE, (-3, 1, 0, 0)),
    "compressibility": (units.compressibility, units.COMPRESSIBILITY, (3, -1, 0, 0)),
    "friction": (units.friction, units.FRICTION, (0, 0, 1, -1)),
    "diffusion": (lambda q, name: q.value_in_unit(u.nanometer**2 / u.picosecond), u.nanometer**2 / u.picosecond, (2, 0, 0, -1)),
    "number_density": (units.number_density, units.NUMBER_DENSITY, (-3, 0, 0, 0)),
}


@dataclass(frozen=True)
class ReducedUnits:
    """The reduced unit system of particles of ``mass`` [dalton] at reference
    number density ``number_density`` [nm^-3] and ``temperature`` [K] (floats)."""

    mass: float
    number_density: float
    temperature: float

    @classmethod
    def of_fluid(cls, fluid) -> "ReducedUnits":
        return cls(fluid.mass, fluid.reference_number_density, fluid.kelvin)

    @property
    def sigma(self) -> float:
        """sigma_r [nm]."""
        return self.number_density ** (-1.0 / 3.0)

    @property
    def energy(self) -> float:
        """eps_r = kT [kJ/mol]."""
        return units.R_KJ * self.temperature

    @property
    def tau(self) -> float:
        """tau_r [ps]: nm sqrt(dalton/(kJ/mol)) is exactly one ps."""
        return self.sigma * math.sqrt(self.mass / self.energy)

    def _scale(self, kind: str) -> float:
        if kind not in _KINDS:
            raise ValueError(f"unknown kind {kind!r}; choose one of {sorted(_KINDS)}")
        powers = _KINDS[kind][2]
        scale = 1.0
        for base, power in zip((self.sigma, self.energy, self.mass, self.tau), powers):
            scale *= base**power
        return scale

    def to_reduced(self, kind: str, quantity) -> float:
        """A real Quantity of ``kind`` ('length', 'time', 'pressure', ...) in reduced units."""
        scale = self._scale(kind)
        return _KINDS[kind][0](quantity, kind) / scale

    def to_real(self, kind: str, value: float):
        """A reduced value of ``kind`` as a real Quantity."""
        scale = self._scale(kind)
        return float(value) * scale * _KINDS[kind][1]
