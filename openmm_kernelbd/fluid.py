"""A fluid: an equation of state, a particle mass and a temperature.

The thermodynamic state of a scene, kept apart from the kernel and the
dynamics. Public methods take and return ``openmm.unit`` quantities; the
float methods ``f_ex``, ``p_ex`` and ``f_ex_expression`` work in number
density [nm^-3] and are what the force and the tests use.

Total pressure and compressibility include the particles' ideal-gas term
(docs/theory.md eqs 4.2-4.3)::

    P(n)       = P_ex(n) + n kT
    1/kappa(n) = 1/kappa_ex(n) + n kT
"""

from __future__ import annotations

from dataclasses import dataclass, field

from . import units
from .eos import EquationOfState


@dataclass(frozen=True)
class Fluid:
    """Particles of mass ``particle_mass`` (Nm x monomer mass) at ``temperature``.

    Parameters
    ----------
    eos : EquationOfState
    particle_mass : Quantity [mass] (dalton, g/mol or kg)
    temperature : Quantity [temperature]
    """

    eos: EquationOfState
    particle_mass: object
    temperature: object
    mass: float = field(init=False, repr=False)  # dalton
    kelvin: float = field(init=False, repr=False)
    kT: float = field(init=False, repr=False)  # kJ/mol

    def __post_init__(self):
        if not isinstance(self.eos, EquationOfState):
            raise TypeError(f"eos must be an EquationOfState, got {self.eos!r}")
        mass = units.positive(self.particle_mass, "particle_mass", units.mass, "the particle mass")
        kelvin = units.positive(self.temperature, "temperature", units.temperature, "the temperature")
        object.__setattr__(self, "mass", mass)
        object.__setattr__(self, "kelvin", kelvin)
        object.__setattr__(self, "kT", units.R_KJ * kelvin)

    # -- per particle, number density n in nm^-3, floats --------------------
    def f_ex(self, n):
        """Per-particle excess free energy f_ex(n) = m phi(m n) [kJ/mol]."""
        return self.mass * self.eos.free_energy_per_mass(self.mass * n, self.kelvin)

    def f_ex_expression(self, n: str) -> str:
        """OpenMM expression for f_ex in the variable named ``n``."""
        phi = self.eos.free_energy_per_mass_expression("rho", self.kelvin)
        return f"{self.mass!r}*phi; phi = {phi}; rho = {self.mass!r}*{n}"

    def p_ex(self, n):
        """Excess pressure P_ex(n) = n^2 df_ex/dn [kJ/mol/nm^3]."""
        return self.eos.excess_pressure(self.mass * n, self.kelvin)

    def inverse_compressibility(self, n):
        """Total 1/kappa = 1/kappa_ex + n kT [kJ/mol/nm^3] at number density n."""
        return self.eos.excess_inverse_compressibility(self.mass * n, self.kelvin) + n * self.kT

    @property
    def reference_number_density(self) -> float:
        """nr = rho_r/m [nm^-3]."""
        return self.eos.reference_density(self.kelvin) / self.mass

    @property
    def reduced_compressibility(self) -> float:
        """kt_r = kappa_r nr kT (eq 10), dimensionless."""
        kappa_r = self.eos.reference_compressibility(self.kelvin)
        return kappa_r * self.reference_number_density * self.kT

    def equilibrium_number_density(self, pressure: float) -> float:
        """n_eos [nm^-3] at an internal pressure [kJ/mol/nm^3]."""
        return self.eos.equilibrium_density(pressure, self.kelvin, self.kT / self.mass) / self.mass

    # -- public, with units ---------------------------------------------------
    @property
    def reference_density(self):
        """rho_r, Quantity in kg/m^3."""
        return units.as_mass_density(self.eos.reference_density(self.kelvin))

    @property
    def reference_compressibility(self):
        """kappa_r = kappa_ex(rho_r), Quantity in 1/GPa."""
        return units.as_compressibility(self.eos.reference_compressibility(self.kelvin))

    def _rho(self, density) -> float:
        rho = units.mass_density(density, "density")
        self.eos.check_density(rho)
        return rho

    def pressure(self, density):
        """Total pressure P_ex + n kT at a mass density, Quantity in bar."""
        rho = self._rho(density)
        return units.as_pressure(float(self.eos.excess_pressure(rho, self.kelvin)) + rho / self.mass * self.kT)

    def compressibility(self, density):
        """Total compressibility kappa at a mass density, Quantity in 1/GPa."""
        inverse = float(self.inverse_compressibility(self._rho(density) / self.mass))
        if inverse <= 0:
            raise ValueError(f"the fluid is mechanically unstable at {density}")
        return units.as_compressibility(1.0 / inverse)

    def equilibrium_density(self, pressure):
        """The EoS density at a pressure (ideal term included), Quantity in kg/m^3."""
        p = units.pressure(pressure, "pressure")
        return units.as_mass_density(self.mass * self.equilibrium_number_density(p))
