"""The paper's systems with their published numbers: the one home of the paper's data.

Like ``openmmtools.testsystems``, each scene carries what the paper printed
for it, so examples, tests and the CLI compare against one copy:

- ``hdpe_melt(Nm, kt_rm)``: Table 1, high-density polyethylene at 450 K,
  monomer mass 14.02658 g/mol, monomer friction 4.15e-13 kg/s, reference
  density 766.947 kg/m^3, reference compressibility ``kt_rm x 4.8881 GPa^-1``
  (``kt_rm`` the per-monomer reduced compressibility, eq 34).
- ``water(name)``: Table 2, coarse-grained water at 277 K and 1 atm, Helfand
  EoS; W1, W10, W100 take the experimental density and compressibility as
  the EoS coefficients, W1t, W10t, W100t the Nm-corrected ones (eqs 44-46).
- ``polymer(name)``: Table 3, eight Sanchez-Lacombe melts of M = 1000 g/mol
  particles at 1 atm. Table 3 gives no friction: each particle gets the HDPE
  monomer friction per 14.02658 g/mol of mass (this package's choice).

``scene(name)`` finds any of them by name ("hdpe", "W1t", "PDMS", ...).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import openmm.unit as u

from .eos import Helfand, SanchezLacombe
from .fluid import Fluid

KG_M3 = u.kilogram / u.meter**3
PER_GPA = u.gigapascal**-1

HDPE_MONOMER_MASS = 14.02658 * u.dalton
HDPE_MONOMER_FRICTION = 4.15e-13 * u.kilogram / u.second
HDPE_DENSITY = 766.947 * KG_M3
HDPE_COMPRESSIBILITY_PER_KT_RM = 4.8881 / u.gigapascal  # kappa_r giving kt_rm = 1 at 450 K
HDPE_TEMPERATURE = 450 * u.kelvin

WATER_MASS = 18.01528 * u.dalton
WATER_TEMPERATURE = 277 * u.kelvin
WATER_DENSITY = 1000 * KG_M3  # experiment, the Nm-corrected EoS's target
WATER_COMPRESSIBILITY = 0.5 / u.gigapascal
WATER_MONOMER_FRICTION = 3.0328e-12 * u.kilogram / u.second  # kT/D_exp, Table 2 footnote

POLYMER_PARTICLE_MASS = 1000 * u.dalton
POLYMER_FRICTION = 1000 / 14.02658 * HDPE_MONOMER_FRICTION

#: Table 2 as printed: name -> Nm, Nm-corrected EoS?, rho_r [kg/m^3], kappa_r [1/GPa],
#: rho_eos [kg/m^3], kappa_eos [1/GPa], Cw, C_zeta.
TABLE_2 = {
    "W1": dict(nm=1, corrected=False, rho_r=1000.00, kappa_r=0.500, rho_eos=938.2, kappa_eos=0.5318, cw=0.984, c_zeta=0.981),
    "W10": dict(nm=10, corrected=False, rho_r=1000.00, kappa_r=0.500, rho_eos=993.7, kappa_eos=0.5031, cw=0.994, c_zeta=0.966),
    "W100": dict(nm=100, corrected=False, rho_r=1000.00, kappa_r=0.500, rho_eos=999.4, kappa_eos=0.5003, cw=0.998, c_zeta=0.950),
    "W1t": dict(nm=1, corrected=True, rho_r=1066.05, kappa_r=0.470, rho_eos=1000.0, kappa_eos=0.5000, cw=0.984, c_zeta=0.980),
    "W10t": dict(nm=10, corrected=True, rho_r=1006.36, kappa_r=0.497, rho_eos=1000.0, kappa_eos=0.5000, cw=0.994, c_zeta=0.966),
    "W100t": dict(nm=100, corrected=True, rho_r=1000.59, kappa_r=0.500, rho_eos=1000.0, kappa_eos=0.5000, cw=0.998, c_zeta=0.946),
}

#: Table 3 as printed: name -> T* [K], P* [MPa], rho* [kg/m^3], T [K], rho_r [kg/m^3],
#: kappa_r [1/GPa], rho_eos [kg/m^3], kappa_eos [1/GPa], kt_r, Cw.
TABLE_3 = {
    "PDMS": dict(t_star=476, p_star=302, rho_star=1104, t=320, rho_r=947.6, kappa_r=1.64, rho_eos=943.8, kappa_eos=1.71, kt_r=0.0041, cw=0.993),
    "PVAc": dict(t_star=590, p_star=509, rho_star=1283, t=340, rho_r=1155.4, kappa_r=0.64, rho_eos=1153.0, kappa_eos=0.66, kt_r=0.0021, cw=0.993),
    "PnBMA": dict(t_star=627, p_star=431, rho_star=1125, t=390, rho_r=991.2, kappa_r=0.93, rho_eos=988.3, kappa_eos=0.96, kt_r=0.0030, cw=0.993),
    "PIB": dict(t_star=643, p_star=354, rho_star=974, t=354, rho_r=887.2, kappa_r=0.81, rho_eos=885.4, kappa_eos=0.84, kt_r=0.0021, cw=0.993),
    "PE": dict(t_star=649, p_star=425, rho_star=904, t=450, rho_r=766.9, kappa_r=1.27, rho_eos=764.2, kappa_eos=1.32, kt_r=0.0036, cw=0.994),
    "PMMA": dict(t_star=696, p_star=503, rho_star=1269, t=414, rho_r=1132.9, kappa_r=0.70, rho_eos=1129.8, kappa_eos=0.73, kt_r=0.0027, cw=0.994),
    "PS": dict(t_star=735, p_star=357, rho_star=1105, t=428, rho_r=992.3, kappa_r=0.94, rho_eos=989.0, kappa_eos=0.98, kt_r=0.0033, cw=0.994),
    "PEO": dict(t_star=656, p_star=492, rho_star=1180, t=450, rho_r=1005.2, kappa_r=1.06, rho_eos=1001.3, kappa_eos=1.11, kt_r=0.0040, cw=0.994),
}


@dataclass(frozen=True)
class Scene:
    """A fluid, the particle friction zeta that goes with it, its pressure, and what the paper printed."""

    fluid: Fluid
    friction: object  # Quantity [mass/time]
    name: str = ""
    pressure: object = field(default_factory=lambda: 1 * u.atmosphere)
    published: dict = field(default_factory=dict)


def hdpe_melt(monomers_per_particle: int = 32, kt_rm: float = 1.0) -> Scene:
    """Table 1 HDPE melt, each particle standing for ``monomers_per_particle`` monomers."""
    if isinstance(monomers_per_particle, bool) or not (isinstance(monomers_per_particle, int) and monomers_per_particle > 0):
        raise ValueError(f"monomers_per_particle (Nm) must be a positive int, got {monomers_per_particle!r}")
    if isinstance(kt_rm, bool) or not (isinstance(kt_rm, (int, float)) and kt_rm > 0 and kt_rm != float("inf")):
        raise ValueError(f"kt_rm must be a positive finite number, got {kt_rm!r}")
    eos = Helfand(density=HDPE_DENSITY, compressibility=kt_rm * HDPE_COMPRESSIBILITY_PER_KT_RM)
    fluid = Fluid(eos, particle_mass=monomers_per_particle * HDPE_MONOMER_MASS, temperature=HDPE_TEMPERATURE)
    return Scene(fluid, monomers_per_particle * HDPE_MONOMER_FRICTION, f"hdpe (Nm={monomers_per_particle}, kt_rm={kt_rm:g})")


def water(name: str) -> Scene:
    """A Table 2 water system: 'W1', 'W10', 'W100' (naive EoS) or 'W1t', 'W10t', 'W100t' (Nm-corrected)."""
    if name not in TABLE_2:
        raise ValueError(f"unknown water system {name!r}; Table 2 has {', '.join(TABLE_2)}")
    row = TABLE_2[name]
    mass = row["nm"] * WATER_MASS
    if row["corrected"]:
        eos = Helfand.for_target(WATER_DENSITY, WATER_COMPRESSIBILITY, particle_mass=mass,
                                 temperature=WATER_TEMPERATURE, pressure=1 * u.atmosphere)
    else:
        eos = Helfand(density=WATER_DENSITY, compressibility=WATER_COMPRESSIBILITY)
    fluid = Fluid(eos, particle_mass=mass, temperature=WATER_TEMPERATURE)
    return Scene(fluid, row["nm"] * WATER_MONOMER_FRICTION, name, published=dict(row))


def polymer(name: str) -> Scene:
    """A Table 3 Sanchez-Lacombe melt: 'PDMS', 'PVAc', 'PnBMA', 'PIB', 'PE', 'PMMA', 'PS' or 'PEO'."""
    if name not in TABLE_3:
        raise ValueError(f"unknown polymer {name!r}; Table 3 has {', '.join(TABLE_3)}")
    row = TABLE_3[name]
    eos = SanchezLacombe(temperature=row["t_star"] * u.kelvin, pressure=row["p_star"] * u.megapascal,
                         density=row["rho_star"] * KG_M3)
    fluid = Fluid(eos, particle_mass=POLYMER_PARTICLE_MASS, temperature=row["t"] * u.kelvin)
    return Scene(fluid, POLYMER_FRICTION, name, published=dict(row))


#: Every scene name ``scene`` knows.
NAMES = ("hdpe", *TABLE_2, *TABLE_3)


def scene(name: str, *, monomers_per_particle: int = 32, kt_rm: float = 1.0) -> Scene:
    """The scene called ``name``: 'hdpe' (Table 1, with ``monomers_per_particle`` and ``kt_rm``),
    a Table 2 water system or a Table 3 polymer."""
    if name == "hdpe":
        return hdpe_melt(monomers_per_particle, kt_rm)
    if name in TABLE_2:
        return water(name)
    if name in TABLE_3:
        return polymer(name)
    raise ValueError(f"unknown scene {name!r}; choose one of {', '.join(NAMES)}")


@dataclass(frozen=True)
class EntangledScene:
    """A chain melt with slip-springs: the model, the chains' bond length and a dynamics to scale.

    ``dynamics`` carries the scene's friction; its 1 ps time step is a probe, to be
    replaced by a fraction of ``critical_timestep(model, dynamics, bond_length=...)``.
    """

    melt: Scene
    model: object  # KernelBDModel with the slip_springs term
    bond_length: object  # Quantity [length]
    dynamics: object  # BrownianDynamics

    @property
    def slip_springs(self):
        return self.model.term("slip_springs")


def entangled_polyethylene(monomers_per_particle: int = 32, n_neighbors: int = 64, **slip_springs) -> EntangledScene:
    """Polyethylene at 450 K with entanglements: Table 1's HDPE (``hdpe_melt``), polyethylene's
    b = sqrt(<R^2>/M x m) per particle (``chains.strand_bond_length``) and ``SlipSprings(**slip_springs)``
    (defaults: polyethylene's tube diameter and entanglement mass, see ``forces.slip_springs``).

    Build it with ``scene.model.create_simulation(n, dynamics, chain_length=Nb, bond_length=scene.bond_length)``.
    """
    # imported here: the model and the forces are built on this module's fluids, not the other way round
    from .chains import polyethylene_r2_per_mass, strand_bond_length
    from .forces.slip_springs import SlipSprings
    from .model import BrownianDynamics, KernelBDModel

    melt = hdpe_melt(monomers_per_particle, 1.0)
    bond_length = strand_bond_length(polyethylene_r2_per_mass(melt.fluid.temperature), melt.fluid.particle_mass)
    model = KernelBDModel(melt.fluid, n_neighbors=n_neighbors, slip_springs=SlipSprings(**slip_springs))
    return EntangledScene(melt, model, bond_length, BrownianDynamics(timestep=1 * u.picosecond, friction=melt.friction))
