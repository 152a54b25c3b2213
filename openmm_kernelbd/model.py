"""The builder: Systems and Simulations of the kernel-density EoS model.

``KernelBDModel`` joins a ``Fluid`` with a kernel of given range and builds
fresh ``openmm.System`` objects (``create_system`` never mutates its inputs);
``BrownianDynamics`` holds the integration settings. Positions are in nm,
energies in kJ/mol, like everything OpenMM returns.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import openmm
import openmm.app as app
import openmm.unit as u

from . import box as boxes
from . import chains, forces, units
from .eos import Helfand
from .forces import live
from .spinodal import warn_near_spinodal
from .fluid import Fluid
from .integrators import INTEGRATORS, leimkuhler_matthews_by_noise_force, make_integrator
from .kernels import LUCY, PolynomialKernel, cutoff_from_neighbors, neighbors_from_cutoff
from .reduced import ReducedUnits
from .stability.estimate import warn_near_critical
from .terms import Build, Term, check_needs, species_per_particle


@dataclass(frozen=True)
class BrownianDynamics:
    """Settings of a Brownian (position Langevin) run, docs/theory.md eq 6.1.

    Parameters
    ----------
    timestep : Quantity [time]
    friction : Quantity [mass/time]
        The particle friction coefficient zeta = Nm x monomer friction
        (kg/s or dalton/ps); OpenMM's gamma is zeta/m.
    pressure : Quantity [pressure] or None
        NPT through ``MonteCarloBarostat`` when given, NVT when None.
    barostat_interval : int
        Steps between volume moves (every 10-25 steps costs nothing extra).
    integrator : str
        "euler" (Euler-Maruyama, the paper's scheme, OpenMM's
        BrownianIntegrator) or "leimkuhler-matthews"; see ``integrators``.
    """

    timestep: object
    friction: object
    pressure: object = None
    barostat_interval: int = 25
    integrator: str = "euler"
    dt: float = field(init=False, repr=False)  # ps
    zeta: float = field(init=False, repr=False)  # dalton/ps

    def __post_init__(self):
        object.__setattr__(self, "dt", units.positive(self.timestep, "timestep", units.time, "the time step"))
        object.__setattr__(self, "zeta", units.positive(self.friction, "friction", units.friction, "the friction"))
        if self.pressure is not None and not math.isfinite(units.pressure(self.pressure, "pressure")):
            raise ValueError(f"pressure must be finite, got {self.pressure}")
        if not (isinstance(self.barostat_interval, int) and self.barostat_interval > 0):
            raise ValueError(f"barostat_interval must be a positive int, got {self.barostat_interval!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {self.integrator!r}; choose one of {', '.join(map(repr, INTEGRATORS))}")


#: Platforms on which Leimkuhler-Matthews runs as a 0 K BrownianIntegrator plus its noise
#: force (``integrators``): there a CustomIntegrator's per-DOF evaluator costs more than the
#: numpy noise; a GPU compiles the CustomIntegrator and would pay the host round trip instead.
NOISE_FORCE_PLATFORMS = ("CPU", "Reference")

#: Residue names of the species labels 0 and 1 (``create_topology``).
SPECIES_RESIDUES = ("A", "B")

#: The smallest Nc the package builds: below one ideal neighbour in the kernel the
#: kernel density is each particle's own self term, not a field.
MIN_NEIGHBORS = 1.0
#: The range of Nc over which the scheme has been measured (docs/grid: Nc = 32-256;
#: docs/critical_timestep: 32-256); a smaller Nc is warned about.
VALIDATED_NEIGHBORS = (32.0, 256.0)


class UnvalidatedKernelWarning(UserWarning):
    """The kernel holds fewer ideal neighbours than any measured setting."""


def _check_neighbors(n_neighbors: float, given) -> None:
    if n_neighbors < MIN_NEIGHBORS:
        raise ValueError(f"n_neighbors: Nc = {given} holds fewer than {MIN_NEIGHBORS:g} ideal neighbour in the kernel, so "
                         f"the kernel density is each particle's self term, not a field; the scheme is measured at "
                         f"Nc = {VALIDATED_NEIGHBORS[0]:g}-{VALIDATED_NEIGHBORS[1]:g}")
    if n_neighbors < VALIDATED_NEIGHBORS[0] * (1.0 - 1e-9):  # Nc from rc round-trips to 31.99999...: no warning
        warnings.warn(f"Nc = {given} is below the measured range Nc = {VALIDATED_NEIGHBORS[0]:g}-{VALIDATED_NEIGHBORS[1]:g} "
                      f"(docs/grid): the density, compressibility and diffusion have not been checked there",
                      UnvalidatedKernelWarning, stacklevel=3)


class KernelBDModel:
    """The meshless kernel-based particle-field model of one fluid.

    Parameters
    ----------
    fluid : Fluid
    n_neighbors : float, optional
        Ideal neighbour count Nc = (4 pi/3) rc^3 nr, counted at the EoS
        reference number density nr. Give this or ``cutoff``, not both.
    cutoff : Quantity [length], optional
        The kernel range rc.
    cw : float
        Kernel renormalisation Cw (eq 27); a global parameter of the force.
    kernel : PolynomialKernel
        Lucy's kernel by default.
    terms : tuple of terms.Term
        Terms beside the EoS given as objects (``terms.py``); the keywords
        below make the same objects (``forces.TERMS`` registers them), and
        ``model.terms`` holds them all. The model's attribute of a keyword
        (``model.chi``) reads the value it was given.
    square_gradient : Quantity [energy * length^5], optional
        kappa_SG of the square-gradient term (docs/theory.md eq 9.1), added to every
        System as its own force (``forces.square_gradient``, numba) when given;
        None (the default) leaves it out. Per molecule (J m^5) or molar
        (kJ/mol nm^5).
    chi : float
        Flory-Huggins chi between species A (label 0) and B (label 1),
        dimensionless; when not 0 every System gets the chi force
        (``forces.chi``, ``E_chi = (chi kT/n_r) sum_{A-B pairs} Cw w(r)``) and
        ``create_system`` needs the ``species`` labels. 0 (the default) adds none.
    wall : forces.wall.FlatWall, optional
        A flat solid wall normal to z (``forces.wall``), added to every System
        as a ``CustomExternalForce`` when given; None (the default) adds none.
    slip_springs : forces.slip_springs.SlipSprings, optional
        Slip-springs between chains (``forces.slip_springs``, docs/theory-slip-springs.md);
        they need chains (``create_system(..., chain_length=, bond_length=)``).
    """

    def __init__(self, fluid: Fluid, *, n_neighbors=None, cutoff=None, cw: float = 1.0, kernel: PolynomialKernel = LUCY,
                 terms: tuple = (), **term_keywords):
        if not isinstance(fluid, Fluid):
            raise TypeError(f"fluid must be a Fluid, got {fluid!r}")
        if (n_neighbors is None) == (cutoff is None):
            raise ValueError("give exactly one of n_neighbors (Nc) or cutoff (rc)")
        if isinstance(cw, bool) or not (isinstance(cw, (int, float)) and math.isfinite(cw) and cw > 0):
            raise ValueError(f"cw must be a positive number, got {cw!r}")
        self.fluid = fluid
        self.kernel = kernel
        self.cw = float(cw)
        n_r = fluid.reference_number_density
        if cutoff is None:
            if u.is_quantity(n_neighbors):
                raise TypeError(f"n_neighbors is a plain number (Nc), not a Quantity: got {n_neighbors}")
            if isinstance(n_neighbors, bool) or not (isinstance(n_neighbors, (int, float, np.integer, np.floating))
                                                     and math.isfinite(n_neighbors) and n_neighbors > 0):
                raise ValueError(f"n_neighbors: Nc must be positive and finite, got {n_neighbors!r}")
            self.rc = cutoff_from_neighbors(float(n_neighbors), n_r)
        else:
            self.rc = units.positive(cutoff, "cutoff", units.length, "the cutoff")
        self.n_neighbors = neighbors_from_cutoff(self.rc, n_r)
        _check_neighbors(self.n_neighbors, n_neighbors if cutoff is None else f"{self.n_neighbors:.3g} (from rc = {self.rc:.4g} nm)")
        self.terms = self._make_terms(tuple(terms), term_keywords)

    def _make_terms(self, terms: tuple, keywords: dict) -> tuple:
        """The model's terms: those given as objects, then one per term keyword (``forces.TERMS``)."""
        unknown = sorted(set(keywords) - set(forces.TERMS))
        if unknown:
            raise TypeError(f"KernelBDModel got unknown keyword(s) {', '.join(unknown)}; "
                            f"the term keywords are {', '.join(forces.TERMS)} (or terms=(...))")
        made = list(terms)
        for keyword, value in keywords.items():
            term = forces.TERMS[keyword].term(value)
            if term is not None:
                made.append(term)
        for term in made:
            if not isinstance(term, Term):
                raise TypeError(f"terms must be terms.Term objects, got {term!r}")
            if sum(type(other) is type(term) for other in made) > 1:
                raise ValueError(f"the model has the {term.name} twice")
            term.check(self)
        return tuple(made)

    def __getattr__(self, name):
        # model.chi, model.wall, model.square_gradient: the value the keyword was given, or
        # what it reads without the term (forces.TERMS), without the model knowing the names
        keywords = forces.TERMS
        if name in keywords and "terms" in self.__dict__:
            term = self.term(name)
            return keywords[name].absent if term is None else term.keyword_value
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def term(self, keyword: str):
        """The model's term made by ``keyword`` (a name in ``forces.TERMS``), or None."""
        kind = forces.TERMS[keyword].kind
        return next((term for term in self.terms if isinstance(term, kind)), None)

    def replace(self, *, fluid: Fluid | None = None, cw: float | None = None) -> "KernelBDModel":
        """A copy with another fluid or Cw and the same kernel, range and terms (what calibration changes)."""
        return KernelBDModel(self.fluid if fluid is None else fluid, cutoff=self.cutoff, cw=self.cw if cw is None else cw,
                             kernel=self.kernel, terms=self.terms)

    @classmethod
    def from_reduced(
        cls,
        *,
        compressibility: float,
        n_neighbors: float,
        timestep_over_friction: float,
        pressure: float | None = 0.0,
        cw: float = 1.0,
        mapping: ReducedUnits = ReducedUnits(mass=100.0, number_density=1.0, temperature=300.0),
        friction: float = 1.0,
    ) -> tuple["KernelBDModel", BrownianDynamics]:
        """A Helfand model and its dynamics from reduced parameters (section 1).

        ``compressibility`` is kt_r, ``timestep_over_friction`` is dt~/zeta~,
        ``pressure`` is P~ (None for NVT). The real-unit ``mapping`` (mass
        [dalton], reference number density [nm^-3], temperature [K]) and the
        reduced friction zeta~ are free choices: outcomes do not depend on them.
        """
        for name, value in (("compressibility", compressibility), ("timestep_over_friction", timestep_over_friction), ("friction", friction)):
            if u.is_quantity(value):
                raise TypeError(f"{name} is a reduced (dimensionless) number, not a Quantity")
            units.positive(value, name, what=f"the reduced {name}")
        kt = units.R_KJ * mapping.temperature
        eos = Helfand(
            density=units.as_mass_density(mapping.mass * mapping.number_density),
            compressibility=units.as_compressibility(compressibility / (mapping.number_density * kt)),
        )
        fluid = Fluid(eos, particle_mass=mapping.mass * u.dalton, temperature=mapping.temperature * u.kelvin)
        dynamics = BrownianDynamics(
            timestep=mapping.to_real("time", timestep_over_friction * friction),
            friction=mapping.to_real("friction", friction),
            pressure=None if pressure is None else mapping.to_real("pressure", pressure),
        )
        return cls(fluid, n_neighbors=n_neighbors, cw=cw), dynamics

    @property
    def cutoff(self):
        """The kernel range rc, Quantity in nm."""
        return self.rc * u.nanometer

    @property
    def reduced_units(self) -> ReducedUnits:
        return ReducedUnits.of_fluid(self.fluid)

    def __repr__(self):
        return (
            f"KernelBDModel({self.fluid.eos!r}, m={self.fluid.mass} Da, T={self.fluid.kelvin} K, "
            f"Nc={self.n_neighbors:.6g}, rc={self.rc:.6g} nm, Cw={self.cw}"
            + "".join(f", {term.describe()}" for term in self.terms)
            + ")"
        )

    # -- building ---------------------------------------------------------------
    def _check_box(self, edges: np.ndarray) -> None:
        if not np.all(edges > 2.0 * self.rc):
            raise ValueError(
                f"the kernel cutoff {self.rc:.4g} nm must be below half the box along every edge "
                f"({' x '.join(f'{x:.4g}' for x in edges)} nm): use more particles or a smaller n_neighbors"
            )

    def box_length_for(self, n_particles: int, pressure=None):
        """Cubic box edge for ``n_particles`` at the EoS density (at ``pressure``,
        or at the reference density when None), Quantity in nm."""
        _check_count(n_particles)
        if pressure is None:
            n = self.fluid.reference_number_density
        else:
            n = self.fluid.equilibrium_number_density(units.pressure(pressure, "pressure"))
        return (n_particles / n) ** (1.0 / 3.0) * u.nanometer

    def create_system(self, n_particles: int, box_length, *, backend: str = "customgb", threads: int | None = None,
                      chain_length: int = 1, bond_length=None, species=None) -> openmm.System:
        """A new System of ``n_particles`` in a periodic box.

        ``box_length`` is one length (a cube) or three edge lengths (an
        orthorhombic box; see ``box.edges``). The System holds the EoS force
        built by ``backend`` (a name in ``forces.BACKENDS``: 'customgb', the
        CustomGBForce, every platform; 'numba', compiled CPU kernels in an
        ``openmm.PythonForce`` on ``threads`` numba threads, None: numba's
        default; 'numba-mixed', the same in mixed precision for Lucy's kernel, docs/precision.md),
        and the forces of every term (``terms.Term.forces``): the
        model's (``model.terms``) and, with ``chain_length`` Nb > 1, the
        entropic springs (``chains.ChainSprings``) that join the particles into
        n_particles/Nb linear chains of consecutive indices with rms bond
        length ``bond_length`` b (Quantity [length]; the kernel density counts
        bonded neighbours like all others). ``species`` labels A/B (0/1 per
        particle, or per chain with chains) for a term that needs them (chi);
        a term's missing need is refused by name. Nothing else. The System
        carries its ``terms.Build`` as ``system.kernelbd_build``.
        """
        _check_count(n_particles)
        b = chains.check_chains(n_particles, chain_length, bond_length)
        edges = boxes.edges(box_length)
        self._check_box(edges)
        implementation = forces.backend(backend)
        if threads is not None and not implementation.takes_threads:
            raise ValueError(f"threads is the numba backend's thread count; the {backend} backend uses the platform's 'Threads' property")
        build = self.build(n_particles, edges, backend=backend, threads=threads, chain_length=chain_length,
                           bond_length=b, species=species, workflow="create_system")
        system = openmm.System()
        system.setDefaultPeriodicBoxVectors(*boxes.vectors(edges))
        for _ in range(n_particles):
            system.addParticle(self.fluid.mass)
        made = [(implementation.build(self, n_particles, threads), None)]
        made += [(force, term) for term in build.terms for force in term.forces(build)]
        for force, term in made:
            token = live.token_of(force)  # read before the System takes the force
            index = system.addForce(force)
            build.force_terms[index] = term
            if token is not None:
                build.live_tokens[index] = token
        system.kernelbd_build = build  # what the workflows read (terms.build_of)
        return system

    def build(self, n_particles: int, box_length, *, backend: str = "customgb", threads: int | None = None,
              chain_length: int = 1, bond_length=None, species=None, workflow: str = "create_system") -> Build:
        """The ``terms.Build`` of a System: every term in it (the model's, and chain springs for chains).

        Checks that each term gets what it needs (``workflow`` names the caller
        in the error). ``box_length`` a Quantity (``box.edges``) or the edges
        in nm; ``bond_length`` in nm or a Quantity.
        """
        check_needs(self.terms, workflow, species=species, chain_length=chain_length)
        terms = self.terms
        b = None
        if chain_length > 1:
            b = units.length(bond_length, "bond_length") if u.is_quantity(bond_length) else float(bond_length)
            terms = (chains.ChainSprings(chain_length, b), *terms)
        labels = None if species is None else species_per_particle(species, n_particles, chain_length)
        edges = box_length if isinstance(box_length, np.ndarray) else boxes.edges(box_length)
        return Build(self, n_particles, edges, backend, threads, chain_length, b, labels, terms)

    def create_topology(self, n_particles: int, box_length, *, chain_length: int = 1, species=None) -> app.Topology:
        """One residue and one element-less atom per particle, for reporters, mdtraj and VMD.

        Residues are named by species: ``chains.RESIDUE`` ('KBD') for a
        one-species fluid, 'A' and 'B' for the labels 0 and 1 of ``species``
        (one per particle, or per chain with chains; ``forces.chi``), so
        ``topology.select("resname A")`` picks a blend's A particles. Atoms are
        named ``chains.ATOM`` ('X', no element's symbol: mdtraj reads a virtual
        site, not an atom such as phosphorus). Unbonded particles share one
        chain; with ``chain_length`` > 1 each polymer is its own chain with a
        bond per spring.
        """
        _check_count(n_particles)
        names = [chains.RESIDUE] * n_particles
        if species is not None:
            from .forces.chi import species_per_particle

            names = [SPECIES_RESIDUES[label] for label in species_per_particle(species, n_particles, chain_length)]
        topology = app.Topology()
        if chain_length > 1:
            chains.add_chain_topology(topology, n_particles, chain_length, names)
        else:
            chain = topology.addChain()
            for name in names:
                topology.addAtom(chains.ATOM, None, topology.addResidue(name, chain))
        topology.setPeriodicBoxVectors(boxes.vectors(boxes.edges(box_length)) * u.nanometer)
        return topology

    def create_simulation(
        self,
        n_particles: int,
        dynamics: BrownianDynamics,
        *,
        box_length=None,
        seed: int = 1,
        platform: str = "CPU",
        platform_properties: dict | None = None,
        positions=None,
        backend: str = "auto",
        chain_length: int = 1,
        bond_length=None,
        species=None,
    ) -> app.Simulation:
        """A ready Simulation: the dynamics' integrator, a barostat for NPT, positions set.

        ``box_length`` (one length or three edges) defaults to a cube at the
        EoS density at the dynamics' pressure (the reference density in NVT).
        ``positions`` is 'lattice' (a simple cubic lattice, no close pairs;
        the default without chains), 'random' (uniform, seeded),
        'random-walk' (chains as ideal random walks of step ``bond_length``
        with no close pairs, ``chains.random_walk_positions``; the default
        with ``chain_length`` > 1) or the positions themselves, an (N, 3)
        length Quantity (a bare array, nm or Å, is refused); chains must be whole in them (the
        springs are not periodic). With a wall, 'lattice' and 'random' fill
        the fluid region h < z < Lz - h; a wall with NPT is refused (the
        isotropic barostat would scale z around the solid). ``chain_length`` and ``bond_length`` make
        chains and ``species`` labels the species for the chi term, see
        ``create_system``. ``backend`` is a name in
        ``forces.BACKENDS`` or 'auto': numba on the CPU platform when numba
        can be imported, the CustomGBForce otherwise. With numba on the CPU
        platform, its 'Threads' property, when given, is also the numba
        thread count.
        """
        if not isinstance(dynamics, BrownianDynamics):
            raise TypeError(f"dynamics must be a BrownianDynamics, got {dynamics!r}")
        if self.wall is not None and dynamics.pressure is not None:
            raise ValueError(f"a wall with NPT (pressure {dynamics.pressure}) is not supported: an isotropic barostat would "
                             f"scale the box's z edge around the fixed solid; run the wall at constant volume (pressure=None)")
        if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed > 0):
            raise ValueError(f"seed must be a positive int (OpenMM takes 0 to mean 'a new random seed'), got {seed!r}")
        if backend == "auto":
            backend = forces.default_backend(platform)
        threads = None
        if forces.backend(backend).takes_threads and platform == "CPU" and "Threads" in (platform_properties or {}):
            threads = int(platform_properties["Threads"])
        if box_length is None:
            box_length = self.box_length_for(n_particles, dynamics.pressure)
        # here, not in runner.run: every run is built here, not every run is guarded
        warn_near_critical(self, dynamics, bond_length=bond_length if chain_length > 1 else None)
        system = self.create_system(n_particles, box_length, backend=backend, threads=threads,
                                    chain_length=chain_length, bond_length=bond_length, species=species)
        edges = boxes.edges(box_length)
        warn_small_box(self, edges)
        warn_near_spinodal(self)
        if dynamics.pressure is not None:
            # MonteCarloBarostat converts only bar-like units, not kJ/mol/nm^3.
            bar = units.as_pressure(units.pressure(dynamics.pressure))
            barostat = openmm.MonteCarloBarostat(bar, self.fluid.temperature, dynamics.barostat_interval)
            barostat.setRandomNumberSeed(seed)
            system.addForce(barostat)
        gamma = dynamics.zeta / self.fluid.mass  # OpenMM's friction is zeta/m
        if dynamics.integrator == "leimkuhler-matthews" and platform in NOISE_FORCE_PLATFORMS:
            integrator = leimkuhler_matthews_by_noise_force(system, self.fluid.kelvin, gamma, dynamics.dt, seed)
        else:
            integrator = make_integrator(dynamics.integrator, self.fluid.kelvin, gamma, dynamics.dt)
            integrator.setRandomNumberSeed(seed)
        simulation = app.Simulation(
            self.create_topology(n_particles, box_length, chain_length=chain_length, species=species),
            system,
            integrator,
            openmm.Platform.getPlatformByName(platform),
            platform_properties or {},
        )
        if positions is None:
            positions = "lattice" if chain_length == 1 else "random-walk"
        if isinstance(positions, str) and positions == "random-walk":
            if chain_length == 1:
                raise ValueError("positions='random-walk' is the start of chains: give chain_length and bond_length")
            start = chains.random_walk_positions(n_particles, chain_length, edges, units.length(bond_length), seed=seed)
        else:
            start = _starting_positions(positions, n_particles, edges, seed, None if self.wall is None else self.wall.h)
        simulation.context.setPositions(start)
        return simulation


class SmallBoxWarning(UserWarning):
    """The box is smaller, in kernel ranges, than any box whose results were checked for box-size effects."""


#: The smallest box edge [rc] measured free of box-size effects: the Table 1 melt at Nc = 64
#: gives the same density root (0.05 %) and kappa (5-10 %) at 2.2, 2.4, 2.8, 3.3 and 4.2 rc
#: (docs/pressure_curvature/box_size.md); below it (down to the hard limit of 2 rc, where
#: the cutoff reaches half the box) nothing was measured.
SMALLEST_CHECKED_BOX = 2.2


def warn_small_box(model, edges) -> None:
    """Warn when the shortest box edge (nm) is below ``SMALLEST_CHECKED_BOX`` kernel ranges."""
    shortest = float(np.min(edges))
    if shortest < SMALLEST_CHECKED_BOX * model.rc:
        warnings.warn(
            f"the box edge {shortest:.4g} nm is {shortest / model.rc:.2f} rc (rc = {model.rc:.4g} nm), below "
            f"{SMALLEST_CHECKED_BOX} rc, the smallest box checked for box-size effects on the density and the "
            "compressibility (docs/pressure_curvature/box_size.md): use more particles", SmallBoxWarning, stacklevel=3)


def _starting_positions(positions, n_particles: int, edges: np.ndarray, seed: int, wall_half_thickness=None) -> np.ndarray:
    """The start [nm]: a method's name, or coordinates as a length Quantity (a bare array could be nm or Å).

    With a wall (the solid is the slab |z| < h), 'lattice' and 'random' fill
    the fluid region h < z < Lz - h only.
    """
    if isinstance(positions, str):
        if wall_half_thickness is None:
            return initial_positions(n_particles, edges, method=positions, seed=seed)
        fluid = edges - np.array([0.0, 0.0, 2.0 * wall_half_thickness])
        return initial_positions(n_particles, fluid, method=positions, seed=seed) + np.array([0.0, 0.0, wall_half_thickness])
    if not u.is_quantity(positions):
        raise TypeError("positions must be 'lattice', 'random', 'random-walk' or a length Quantity, e.g. "
                        f"positions * unit.nanometer (a bare array could be in nm or Å); got a bare {type(positions).__name__}")
    positions = np.asarray(positions.value_in_unit(u.nanometer), dtype=float)
    if positions.shape != (n_particles, 3) or not np.all(np.isfinite(positions)):
        raise ValueError(f"positions must be 'lattice', 'random' or finite coordinates of shape ({n_particles}, 3), got shape {positions.shape}")
    return positions


def _check_count(n_particles) -> None:
    if not (isinstance(n_particles, (int, np.integer)) and n_particles > 0):
        raise ValueError(f"n_particles must be a positive int, got {n_particles!r}")


def initial_positions(n_particles: int, box_length, *, method: str = "lattice", seed: int = 1) -> np.ndarray:
    """Starting positions [nm], shape (n_particles, 3), inside a box of edge ``box_length`` [nm]
    (one float for a cube, or three edge lengths).

    'lattice' fills a lattice of about equal spacing along every edge that
    holds every particle (a cube: ceil(N^(1/3)) sites per edge), spreading
    the particles evenly over its sites; 'random' places them
    uniformly with a seeded generator.
    """
    edges = np.broadcast_to(np.asarray(box_length, dtype=float), (3,))
    if method == "random":
        return np.random.default_rng(seed).uniform(0.0, 1.0, size=(n_particles, 3)) * edges
    if method != "lattice":
        raise ValueError(f"positions must be 'lattice' or 'random', got {method!r}")
    spacing = (np.prod(edges) / n_particles) ** (1.0 / 3.0)
    counts = np.ceil(edges / spacing - 1e-9).astype(int)  # a cube: ceil(N^(1/3)) sites per edge
    axes = [(np.arange(k) + 0.5) * (length / k) for k, length in zip(counts, edges)]
    sites = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    chosen = np.linspace(0, len(sites) - 1, n_particles).round().astype(int)
    return sites[chosen]
