"""Ready-made scenes from the paper, built from the public API.

``hdpe_melt`` is Table 1: high-density polyethylene at 450 K, monomer mass
14.02658 g/mol, monomer friction 4.15e-13 kg/s, reference density
766.947 kg/m^3 and reference compressibility ``kt_rm x 4.8881 GPa^-1``
(``kt_rm`` is the per-monomer reduced compressibility, eq 34).
"""

from __future__ import annotations

from dataclasses import dataclass

import openmm.unit as u

from .eos import Helfand
from .fluid import Fluid

HDPE_MONOMER_MASS = 14.02658 * u.dalton
HDPE_MONOMER_FRICTION = 4.15e-13 * u.kilogram / u.second
HDPE_DENSITY = 766.947 * u.kilogram / u.meter**3
HDPE_COMPRESSIBILITY_PER_KT_RM = 4.8881 / u.gigapascal  # kappa_r giving kt_rm = 1 at 450 K
HDPE_TEMPERATURE = 450 * u.kelvin


@dataclass(frozen=True)
class Scene:
    """A fluid and the particle friction zeta that goes with it."""

    fluid: Fluid
    friction: object  # Quantity [mass/time]


def hdpe_melt(monomers_per_particle: int = 32, kt_rm: float = 1.0) -> Scene:
    """Table 1 HDPE melt, each particle standing for ``monomers_per_particle`` monomers."""
    if not (isinstance(monomers_per_particle, int) and monomers_per_particle > 0):
        raise ValueError(f"monomers_per_particle (Nm) must be a positive int, got {monomers_per_particle!r}")
    eos = Helfand(density=HDPE_DENSITY, compressibility=kt_rm * HDPE_COMPRESSIBILITY_PER_KT_RM)
    fluid = Fluid(eos, particle_mass=monomers_per_particle * HDPE_MONOMER_MASS, temperature=HDPE_TEMPERATURE)
    return Scene(fluid, monomers_per_particle * HDPE_MONOMER_FRICTION)
