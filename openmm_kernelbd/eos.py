"""Equations of state: the excess free energy that acts on the kernel density.

An EoS here is a free energy density ``a_ex(rho)`` [energy/volume] of the mass
density rho (docs/theory.md section 4). Written per unit mass, ``phi(rho) = a_ex/rho``,
it does not depend on how many monomers a particle stands for; a particle of
mass m carries ``f_ex(n) = m * phi(m n)`` (eq 14). Everything follows from phi:

    P_ex(rho)     = rho^2 dphi/drho
    1/kappa_ex    = rho dP_ex/drho

Each EoS gives phi as numpy and as an OpenMM expression, plus P_ex and
1/kappa_ex in closed form (tests check those against the derivatives of phi).
Numbers are plain floats in the package's internal units (see ``units``):
rho in dalton/nm^3, pressures in kJ/mol/nm^3, temperatures in K. The public
constructors take ``openmm.unit`` quantities.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from . import units


def _bisect(function, low: float, high: float, iterations: int = 200) -> float:
    """Root of ``function`` bracketed by [low, high] (signs must differ)."""
    f_low = function(low)
    for _ in range(iterations):
        middle = 0.5 * (low + high)
        if middle in (low, high):
            break
        f_middle = function(middle)
        if (f_middle < 0) == (f_low < 0):
            low, f_low = middle, f_middle
        else:
            high = middle
    return 0.5 * (low + high)


class EquationOfState(ABC):
    """Excess free energy per unit mass phi(rho, T) and what follows from it."""

    #: Mass density beyond which the EoS has no meaning (inf if none).
    max_density: float = math.inf

    @abstractmethod
    def free_energy_per_mass(self, rho, temperature: float):
        """phi = a_ex/rho [kJ/mol per dalton] at mass density rho [dalton/nm^3]."""

    @abstractmethod
    def free_energy_per_mass_expression(self, rho: str, temperature: float) -> str:
        """OpenMM expression for phi in the variable named ``rho``."""

    @abstractmethod
    def excess_pressure(self, rho, temperature: float):
        """P_ex = rho^2 dphi/drho [kJ/mol/nm^3]."""

    @abstractmethod
    def excess_inverse_compressibility(self, rho, temperature: float):
        """1/kappa_ex = rho dP_ex/drho [kJ/mol/nm^3]."""

    @abstractmethod
    def reference_density(self, temperature: float) -> float:
        """Reference mass density rho_r [dalton/nm^3], where Nc is counted."""

    def reference_compressibility(self, temperature: float) -> float:
        """kappa_r = kappa_ex(rho_r) [nm^3 mol/kJ]."""
        rho_r = self.reference_density(temperature)
        return 1.0 / self.excess_inverse_compressibility(rho_r, temperature)

    def check_density(self, rho: float) -> None:
        if not (rho > 0 and rho < self.max_density):
            raise ValueError(
                f"density {units.as_mass_density(rho)} is outside the range of "
                f"{type(self).__name__} (0, {units.as_mass_density(self.max_density)})"
            )

    def equilibrium_density(self, pressure: float, temperature: float, ideal_slope: float) -> float:
        """Liquid-branch root of ``P_ex(rho) + ideal_slope*rho = pressure``.

        ``ideal_slope`` is kT/m [kJ/mol per dalton], so the ideal-gas pressure
        of the particles is included. The densest root is taken: scan down from
        ``max_density`` for the first sign change, then bisect.
        """

        def excess(rho):
            return self.excess_pressure(rho, temperature) + ideal_slope * rho - pressure

        high = self.max_density * (1.0 - 1e-12)
        for low in high * (1.0 - np.geomspace(1e-9, 1.0 - 1e-9, 2000)):
            if excess(low) < 0:
                return _bisect(excess, low, high)
            high = low
        raise ValueError(
            f"{type(self).__name__} has no liquid state at {units.as_pressure(pressure)}"
        )


@dataclass(frozen=True)
class Helfand(EquationOfState):
    """Helfand's quadratic EoS (HFD, docs/theory.md eqs 4.1-4.3).

    ``a_ex(rho) = (rho/rho_r - 1)^2 / (2 kappa_r)``, so
    ``P_ex = ((rho/rho_r)^2 - 1)/(2 kappa_r)`` and ``1/kappa_ex = (rho/rho_r)^2/kappa_r``.

    Parameters
    ----------
    density : Quantity [mass/length^3]
        Reference mass density rho_r.
    compressibility : Quantity [1/pressure]
        Reference compressibility kappa_r.
    """

    density: object
    compressibility: object
    _rho_r: float = field(init=False, repr=False)
    _kappa_r: float = field(init=False, repr=False)

    def __post_init__(self):
        rho_r = units.positive(self.density, "density", units.mass_density, "the Helfand reference density")
        kappa_r = units.positive(self.compressibility, "compressibility", units.compressibility, "the Helfand reference compressibility")
        object.__setattr__(self, "_rho_r", rho_r)
        object.__setattr__(self, "_kappa_r", kappa_r)

    @classmethod
    def for_target(cls, density, compressibility, *, particle_mass, temperature, pressure) -> "Helfand":
        """Coefficients whose fluid, ideal term included, has the target density
        and compressibility at (T, P) whatever the particle mass (eqs 44-46)::

            nr      = n_t sqrt(1 - 2 (P - n_t kT)/(1/kappa_t - n_t kT))
            kappa_r = (n_t/nr)^2 / (1/kappa_t - n_t kT)
        """
        rho_t = units.positive(density, "density", units.mass_density, "the target density")
        kappa_t = units.positive(compressibility, "compressibility", units.compressibility, "the target compressibility")
        m = units.positive(particle_mass, "particle_mass", units.mass, "the particle mass")
        kT = units.R_KJ * units.positive(temperature, "temperature", units.temperature, "the temperature")
        p = units.pressure(pressure, "pressure")
        n_t = rho_t / m
        stiffness = 1.0 / kappa_t - n_t * kT
        if stiffness <= 0:
            raise ValueError(
                "the target compressibility is larger than the ideal gas's at this density: "
                "no Helfand excess term can reach it"
            )
        square = 1.0 - 2.0 * (p - n_t * kT) / stiffness
        if square <= 0:
            raise ValueError("the target state needs an imaginary Helfand reference density")
        n_r = n_t * math.sqrt(square)
        kappa_r = (n_t / n_r) ** 2 / stiffness
        return cls(density=units.as_mass_density(n_r * m), compressibility=units.as_compressibility(kappa_r))

    def free_energy_per_mass(self, rho, temperature):
        rho = np.asarray(rho, dtype=float)
        return (rho / self._rho_r - 1.0) ** 2 / (2.0 * self._kappa_r * rho)

    def free_energy_per_mass_expression(self, rho, temperature):
        return f"({1.0 / self._rho_r!r}*{rho} - 1)^2/({2.0 * self._kappa_r!r}*{rho})"

    def excess_pressure(self, rho, temperature):
        return ((np.asarray(rho, dtype=float) / self._rho_r) ** 2 - 1.0) / (2.0 * self._kappa_r)

    def excess_inverse_compressibility(self, rho, temperature):
        return (np.asarray(rho, dtype=float) / self._rho_r) ** 2 / self._kappa_r

    def reference_density(self, temperature):
        return self._rho_r

    def equilibrium_density(self, pressure, temperature, ideal_slope):
        # Closed form of rho^2/(2 kappa_r rho_r^2) + c rho - (P + 1/(2 kappa_r)) = 0,
        # written without the cancellation of -b + sqrt(b^2 + ...).
        a = 1.0 / (2.0 * self._kappa_r * self._rho_r**2)
        q = pressure + 1.0 / (2.0 * self._kappa_r)
        if q <= 0:
            raise ValueError(f"Helfand has no state at {units.as_pressure(pressure)}")
        return 2.0 * q / (ideal_slope + math.sqrt(ideal_slope**2 + 4.0 * a * q))


@dataclass(frozen=True)
class SanchezLacombe(EquationOfState):
    """Sanchez-Lacombe EoS (docs/theory.md eqs 4.7-4.9), rt = rho/rho*, Tt = T/T*::

        phi   = (P*/rho*) (-rt + Tt (1/rt - 1) ln(1 - rt))
        P_ex  = P* (-rt^2 - Tt (ln(1 - rt) + rt))
        1/kappa_ex = P* rt^2 (Tt/(1 - rt) - 2)

    It diverges as rt -> 1: a density at or beyond rho* is an error.

    Parameters
    ----------
    temperature, pressure, density : Quantity
        The characteristic T* [temperature], P* [pressure] and rho* [mass/length^3].
    """

    temperature: object
    pressure: object
    density: object
    _t_star: float = field(init=False, repr=False)
    _p_star: float = field(init=False, repr=False)
    _rho_star: float = field(init=False, repr=False)

    def __post_init__(self):
        t = units.positive(self.temperature, "temperature", units.temperature, "T*")
        p = units.positive(self.pressure, "pressure", units.pressure, "P*")
        rho = units.positive(self.density, "density", units.mass_density, "rho*")
        object.__setattr__(self, "_t_star", t)
        object.__setattr__(self, "_p_star", p)
        object.__setattr__(self, "_rho_star", rho)

    @property
    def max_density(self):
        return self._rho_star

    def _reduced(self, rho, temperature):
        rt = np.asarray(rho, dtype=float) / self._rho_star
        if np.any(rt >= 1.0):
            raise ValueError(
                f"Sanchez-Lacombe density at or beyond rho* = {units.as_mass_density(self._rho_star)}"
            )
        return rt, temperature / self._t_star

    def free_energy_per_mass(self, rho, temperature):
        rt, tt = self._reduced(rho, temperature)
        return self._p_star / self._rho_star * (-rt + tt * (1.0 / rt - 1.0) * np.log1p(-rt))

    def free_energy_per_mass_expression(self, rho, temperature):
        tt = temperature / self._t_star
        rt = f"({1.0 / self._rho_star!r}*{rho})"
        return f"{self._p_star / self._rho_star!r}*(-{rt} + {tt!r}*(1/{rt} - 1)*log(1 - {rt}))"

    def excess_pressure(self, rho, temperature):
        rt, tt = self._reduced(rho, temperature)
        return self._p_star * (-(rt**2) - tt * (np.log1p(-rt) + rt))

    def excess_inverse_compressibility(self, rho, temperature):
        rt, tt = self._reduced(rho, temperature)
        return self._p_star * rt**2 * (tt / (1.0 - rt) - 2.0)

    def reference_density(self, temperature):
        """The nonzero root of P_ex = 0 (Section 3.4)."""
        tt = temperature / self._t_star
        if tt >= 2.0:
            # Near rt = 0, P_ex/P* = rt^2 (Tt/2 - 1) + O(rt^3) > 0 for Tt >= 2: no root.
            raise ValueError(f"Sanchez-Lacombe has no reference state at T >= 2 T* ({2 * self._t_star} K)")
        excess = lambda rt: -(rt**2) - tt * (math.log1p(-rt) + rt)  # noqa: E731
        low = 1e-3
        while excess(low) >= 0:  # P_ex < 0 below the root once rt^3 terms are small
            low *= 0.1
        return self._rho_star * _bisect(excess, low, 1.0 - 1e-15)
