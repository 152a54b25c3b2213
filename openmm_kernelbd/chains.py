"""Linear chains of kernel particles joined by entropic springs.

A particle of a chain stands for a strand of Nm monomers. Its bonds to the
next particle are Gaussian (entropic) springs whose mean-squared length is the
strand's own mean-squared end-to-end distance b^2:

    U_bond(r) = 3 kT r^2 / (2 b^2),   i.e.  k = 3 kT / b^2,  r0 = 0,

OpenMM's ``HarmonicBondForce`` (``U = k/2 (r - r0)^2``), so every platform runs
it. A free spring then has <r^2> = 3 kT/k = b^2 and a chain of Nb particles the
discrete Gaussian statistics of ``rouse``.

The bonds sit on top of the kernel free energy with no exclusions: the kernel
density n_k is the coarse-grained density field of all monomers around
particle k (docs/theory.md eq 2.5), and the monomers of a bonded neighbour fill space
like any other's. Leaving bonded pairs out would make a chain's own segments
invisible to the EoS, so a melt would read too dilute near every chain.

Bonds are not periodic: a soft spring of a b ~ 2.3 nm strand stretches past
half a small box often enough to matter, and the minimum image would then
pull the pair the wrong way. Chains are therefore kept whole (positions
unwrapped, as OpenMM's integrators and ``MonteCarloBarostat`` leave them,
since the barostat moves molecules by their centres).

Polyethylene's strand size comes from the melt's measured chain dimensions:
:func:`polyethylene_r2_per_mass`.
"""

from __future__ import annotations

import math

import numpy as np
import openmm
import openmm.app as app
import openmm.unit as u

from . import units
from .terms import LammpsPart, Term

#: <R^2>_0/M of polyethylene melt at 413 K [Angstrom^2 mol/g] (from SANS):
#: L. J. Fetters, D. J. Lohse, D. Richter, T. A. Witten, A. Zirkel,
#: "Connection between polymer molecular weight, density, chain dimensions,
#: and melt viscoelastic properties", Macromolecules 27, 4639 (1994), Table 1
#: (PE, 413 K, density 0.785 g/cm^3, packing length 1.69 Angstrom; C_inf 7.4
#: with 1.54 Angstrom C-C bonds, one per CH2).
POLYETHYLENE_R2_PER_MASS_413K = 1.25  # Angstrom^2 mol/g
POLYETHYLENE_R2_REFERENCE_TEMPERATURE = 413.0  # K
#: d ln<R^2>_0 / dT of polyethylene [1/K]: the thermoelastic (stress-temperature)
#: value of PE networks, A. Ciferri, C. A. J. Hoeve, P. J. Flory, J. Am. Chem.
#: Soc. 83, 1015 (1961), about -1.1e-3 1/K. It moves <R^2>/M by -4 % from
#: 413 K to 450 K; an error of 0.3e-3 1/K in it moves b by 0.6 %.
POLYETHYLENE_R2_TEMPERATURE_COEFFICIENT = -1.1e-3  # 1/K

#: Closest start distance between two particles, as a fraction of the mean
#: spacing (N/V)^(-1/3). A pair this close adds w(r) ~ w(0) to both
#: densities (the self term already is 6.8 % of n at Nc = 128), so the start
#: never overloads the kernel density; the excluded volume is 1.4 % of the box,
#: too little to swell the chains measurably (tests/test_chains.py).
MIN_START_SEPARATION = 0.3
#: Tries per particle before the random-walk start gives up.
MAX_START_TRIES = 1000


def polyethylene_r2_per_mass(temperature):
    """<R^2>_0/M of molten polyethylene at ``temperature``, Quantity in nm^2/dalton.

    Fetters et al. (1994) at 413 K with the temperature coefficient
    d ln<R^2>/dT = -1.1e-3 1/K; at 450 K it is 1.200 Angstrom^2 mol/g.
    """
    kelvin = units.temperature(temperature, "temperature")
    ratio = POLYETHYLENE_R2_PER_MASS_413K * math.exp(
        POLYETHYLENE_R2_TEMPERATURE_COEFFICIENT * (kelvin - POLYETHYLENE_R2_REFERENCE_TEMPERATURE)
    )
    return ratio * 1e-2 * u.nanometer**2 / u.dalton  # 1 Angstrom^2 = 1e-2 nm^2


def strand_bond_length(r2_per_mass, particle_mass):
    """b = sqrt(<R^2>/M x m): the rms end-to-end length of one particle's strand, Quantity in nm."""
    if not u.is_quantity(r2_per_mass):
        raise TypeError(f"r2_per_mass must be a Quantity [length^2/mass], got the bare value {r2_per_mass!r}")
    ratio = r2_per_mass.value_in_unit(u.nanometer**2 / u.dalton)
    mass = units.mass(particle_mass, "particle_mass")
    if not (ratio > 0 and mass > 0):
        raise ValueError(f"r2_per_mass and particle_mass must be positive, got {r2_per_mass} and {particle_mass}")
    return math.sqrt(ratio * mass) * u.nanometer


def spring_constant(bond_length: float, kT: float) -> float:
    """k = 3 kT / b^2 [kJ/mol/nm^2] from b [nm] and kT [kJ/mol]."""
    return 3.0 * kT / bond_length**2


#: The residue name of a one-species fluid's particles, and every particle's atom name:
#: "X" is no element's symbol, so mdtraj and VMD read no real atom (mdtraj: a virtual site)
#: where OpenMM writes the element-less atom's PDB element column as "EP".
RESIDUE, ATOM = "KBD", "X"


def check_chains(n_particles: int, chain_length, bond_length) -> float | None:
    """Validate the chain settings; return b [nm], or None for unbonded particles.

    ``chain_length`` must divide ``n_particles``; ``bond_length`` is required
    for chains (chain_length > 1) and refused without them.
    """
    if not (isinstance(chain_length, (int, np.integer)) and chain_length >= 1):
        raise ValueError(f"chain_length must be a positive int (particles per chain), got {chain_length!r}")
    if chain_length == 1:
        if bond_length is not None:
            raise ValueError(f"bond_length={bond_length} was given but chain_length is 1 (no bonds): give chain_length too")
        return None
    if n_particles % chain_length:
        raise ValueError(
            f"chain_length={chain_length} does not divide n_particles={n_particles}: "
            f"use a multiple of {chain_length} particles (e.g. {n_particles // chain_length * chain_length or chain_length})"
        )
    if bond_length is None:
        raise ValueError(f"chain_length={chain_length} needs a bond_length (the strand's rms end-to-end length b)")
    return units.positive(bond_length, "bond_length", units.length, "the bond length")


def bond_pairs(n_particles: int, chain_length: int) -> np.ndarray:
    """Bonded particle pairs (i, i+1) within each chain of consecutive indices, shape (n_bonds, 2)."""
    first = np.arange(n_particles).reshape(-1, chain_length)[:, :-1].ravel()
    return np.column_stack([first, first + 1])


def entropic_spring_force(n_particles: int, chain_length: int, bond_length: float, kT: float) -> openmm.HarmonicBondForce:
    """A ``HarmonicBondForce`` with k = 3 kT/b^2, r0 = 0 on every bond; b [nm], kT [kJ/mol]."""
    force = openmm.HarmonicBondForce()
    force.setName("EntropicSprings")
    force.setUsesPeriodicBoundaryConditions(False)  # chains are kept whole, see the module docstring
    k = spring_constant(bond_length, kT)
    for i, j in bond_pairs(n_particles, chain_length):
        force.addBond(int(i), int(j), 0.0, k)
    return force


class ChainSprings(Term):
    """The entropic springs of linear chains as a ``terms.Term``; the builder makes it from
    ``create_system(..., chain_length=Nb, bond_length=b)`` (Nb > 1), b in nm."""

    name = "chain springs (chain_length=, bond_length=)"
    structured = True  # intrachain correlations lift S(k) above an ideal gas's
    cheap_virial = True  # one term per bond

    def __init__(self, chain_length: int, bond_length: float):
        if not (math.isfinite(float(bond_length)) and float(bond_length) > 0):  # the spring constant is 3 kT/b^2
            raise ValueError(f"the bond length must be positive and finite, got {bond_length} nm")
        self.chain_length, self.bond_length = int(chain_length), float(bond_length)

    def _k(self, kT: float) -> float:
        return spring_constant(self.bond_length, kT)

    def forces(self, build):
        return [entropic_spring_force(build.n_particles, self.chain_length, self.bond_length, build.model.fluid.kT)]

    def stiffness_bound(self, model, number_density, k, w_hat):
        # the stiffest Rouse mode (neighbours moving apart) has per-particle stiffness 4 k = 12 kT/b^2
        return 0.0, 4.0 * self._k(model.fluid.kT)

    def virial(self, build, positions, box, cw):
        pairs = bond_pairs(build.n_particles, self.chain_length)
        d = positions[pairs[:, 0]] - positions[pairs[:, 1]]  # bonds are not periodic: chains are whole
        return -self._k(build.model.fluid.kT) * np.einsum("pa,pb->ab", d, d) / float(np.prod(box))

    def lammps(self, build):
        k = self._k(build.model.fluid.kT)
        return LammpsPart(bonds=tuple((int(i), int(j), 0.0, k) for i, j in bond_pairs(build.n_particles, self.chain_length)))

    def describe(self):
        return f"chains of {self.chain_length}, b={self.bond_length:.4g} nm"


def add_chain_topology(topology: app.Topology, n_particles: int, chain_length: int, residue_names=None) -> app.Topology:
    """Fill ``topology`` with one chain per polymer, one residue and atom per particle, a bond per spring.

    ``residue_names`` gives each particle's residue name (default: all ``RESIDUE``);
    every atom is named ``ATOM`` with no element (see ``KernelBDModel.create_topology``).
    """
    names = [RESIDUE] * n_particles if residue_names is None else list(residue_names)
    for c in range(n_particles // chain_length):
        chain = topology.addChain()
        atoms = [topology.addAtom(ATOM, None, topology.addResidue(names[c * chain_length + i], chain)) for i in range(chain_length)]
        for a, b in zip(atoms[:-1], atoms[1:]):
            topology.addBond(a, b)
    return topology


def random_walk_positions(n_particles: int, chain_length: int, box_length: float, bond_length: float, *, seed: int = 1,
                          min_separation: float = MIN_START_SEPARATION) -> np.ndarray:
    """Chains as Gaussian random walks with steps of mean-squared length b^2 [nm], shape (n_particles, 3).

    ``box_length`` [nm] is one edge (a cube) or three. Each chain starts at a
    uniform point of the box; each step is
    drawn from the spring's own distribution (3D normal, variance b^2/3 per
    axis), so the chains start with the ideal statistics. A step that lands
    closer than ``min_separation`` x (V/N)^(1/3) to any particle placed so far
    (minimum image) is redrawn. Positions are unwrapped: chains stay whole.
    """
    rng = np.random.default_rng(seed)
    box = np.broadcast_to(np.asarray(box_length, dtype=float), (3,))
    closest = min_separation * (np.prod(box) / n_particles) ** (1.0 / 3.0)
    sigma = bond_length / math.sqrt(3.0)
    positions = np.empty((n_particles, 3))
    for k in range(n_particles):
        for _ in range(MAX_START_TRIES):
            if k % chain_length == 0:
                trial = rng.uniform(0.0, 1.0, 3) * box
            else:
                trial = positions[k - 1] + rng.normal(0.0, sigma, 3)
            d = positions[:k] - trial
            d -= box * np.round(d / box)
            if k == 0 or np.min(np.einsum("ij,ij->i", d, d)) >= closest**2:
                positions[k] = trial
                break
        else:
            raise RuntimeError(
                f"no place for particle {k} farther than {closest:.3g} nm from the others after "
                f"{MAX_START_TRIES} tries: lower min_separation ({min_separation})"
            )
    return positions
