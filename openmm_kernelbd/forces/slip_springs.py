"""Slip-springs: harmonic springs between chains whose ends hop along the backbones (kinetic Monte Carlo).

The entanglement model of Vogiatzis, Megariotis & Theodorou (Macromolecules
50, 3004, 2017) and Sgouros, Megariotis & Theodorou (Macromolecules 50, 4524,
2017), on the kernel scheme. docs/theory-slip-springs.md derives every rule
below; in short:

- A slip-spring joins beads i and j of different chains (or, with
  ``intrachain=True``, of one chain at least two bonds apart). Its free energy
  is ``F(r) = 3 kT r^2 / (2 a^2)``, a ``harmonic spring k = 3 kT/a^2``, r0 = 0;
  ``a^2`` is ``mean_square_length``. r is the length of the spring's own
  vector: the minimum image when it is made, then followed continuously
  (``spring_vectors``), so a spring that stretches past half the box keeps
  joining the same images of its beads instead of jumping to the other side.
- Every ``hop_interval`` steps (elapsed time ``t``, ``q = nu t``) each spring
  makes at most one move, with the positions held: one of its ends steps to a
  bonded neighbour of its bead, or, from a chain end within the attempt radius
  R_att of its partner, leaves into "vacuum" and the spring is destroyed. The
  move from state i to j has probability ``q exp(F_i/kT) min(1, exp((F_cap -
  max(F_i, F_j))/kT))``, F of the vacuum taken as F_i; that is the authors'
  rate ``nu exp(F_i/kT)`` wherever both free energies are below
  ``F_cap = kT ln(1/(4q))``, and it holds a spring's four probabilities at or
  below 1/4 each, so no renormalisation ever breaks detailed balance.
- Each chain end e creates, for every bead j within R_att that it may join,
  Poisson(``z q min(1, exp((F_cap - F_ej)/kT))``) springs (e, j); z is the
  activity. They are drawn by thinning uniform proposals (``draw_creations``),
  so no neighbour search is needed.
- The springs are then an ideal gas on the pairs of beads: at fixed positions
  the number on each allowed pair p is exactly Poisson with mean
  ``z exp(-F_p/kT)``, and the joint equilibrium with the beads is
  ``exp(-U/kT) prod_p (z exp(-F_p/kT))^n_p / n_p!``.

The force is an ``openmm.PythonForce`` (every platform, both EoS backends)
whose computation holds only a token; every copy of the computation (OpenMM
8.6 calls the System's own object from its Contexts, but copies it when the
System is copied or serialized) finds the current (M, 2) pair array in the
module registry ``_LIVE`` by that token, so a hop never reinitialises the
Context. Units: nm, ps, kJ/mol.
"""

from __future__ import annotations

import math
import uuid
import weakref

import numpy as np
import openmm
import openmm.unit as u

from .. import units
from ..terms import Term, build_of

#: Name of the force in the System.
FORCE_NAME = "SlipSprings"

#: Entanglement molar mass of polyethylene melt [g/mol]: Fetters, Lohse, Richter, Witten and
#: Zirkel, Macromolecules 27, 4639 (1994), from G_N^0 = 2.6 MPa. RECALLED, not read from a
#: source in this repository: check before quoting it.
POLYETHYLENE_ENTANGLEMENT_MASS = 828.0
#: <R^2>/M of polyethylene at 450 K [nm^2 mol/g] (chains.polyethylene_r2_per_mass at 450 K).
_PE_R2_PER_MASS_450K = 1.200e-2
#: Default a^2 = M_e <R^2>/M: the squared tube diameter of polyethylene at 450 K [nm^2].
POLYETHYLENE_TUBE_DIAMETER_SQUARED = POLYETHYLENE_ENTANGLEMENT_MASS * _PE_R2_PER_MASS_450K
#: Springs starting on pairs with F above this [kT] are not drawn (weight below exp(-12) = 6e-6).
INITIAL_FREE_ENERGY_RANGE = 12.0
#: Largest q = nu x (time between kMC steps): above it F_cap = kT ln(1/4q) falls below ~1 kT and the
#: cap would change the authors' rates for typical springs, not only for rare stretched ones.
MAX_HOP_PROBABILITY = 0.05

#: The hop rules (theory-slip-springs.md section 2): "authors", p = q e^{F_i} (capped), the rate of
#: the authors' code, in which a stretched spring slips faster in both directions; "metropolis",
#: p = q min(1, e^{F_i - F_j}), in which no move is faster than q. Both are in detailed balance
#: with the same stationary law, so they differ in the kinetics only.
HOP_RULES = ("authors", "metropolis")

#: Token -> the live springs of one System (what the Context's copy of the computation reads).
_LIVE = weakref.WeakValueDictionary()


class SlipSprings(Term):
    """Slip-springs as a ``terms.Term``: ``KernelBDModel(fluid, ..., slip_springs=SlipSprings())`` (module docstring).

    Parameters
    ----------
    mean_square_length : Quantity [length^2]
        a^2, the spring's <r^2> when free (k = 3 kT/a^2). Default: polyethylene's
        squared tube diameter at 450 K, M_e <R^2>/M = 9.94 nm^2.
    entanglement_mass : Quantity [mass]
        Sets the mean number of springs: one spring end per this much chain mass,
        so a chain of mass M carries M/(2 M_e) springs on average (counted in an
        ideal melt, theory doc). Default 828 Da (polyethylene, recalled; see
        ``POLYETHYLENE_ENTANGLEMENT_MASS``). Give ``activity`` instead to set z.
    activity : float or None
        z, dimensionless: the mean number on a pair is z exp(-F/kT).
    attempt_radius : Quantity [length] or None
        R_att: springs are created and destroyed only when their ends are this
        close. Default a.
    hop_rate : Quantity [1/time] or None
        nu, the hop rate of an unstretched spring end. Default kT/(zeta b^2):
        an end then diffuses along the contour as fast as the chain's centre of
        mass diffuses in the Rouse model (the authors' choice, with A_0 = 0).
    hop_interval : int
        BD steps between kMC steps; nu x hop_interval x dt must stay below
        ``MAX_HOP_PROBABILITY``.
    intrachain : bool
        Whether springs may join two beads of one chain (at least two bonds apart).
    seed : int
        Of the kMC's random numbers.
    hop_rule : str
        "authors" (default): a move i -> j with probability q e^{F_i/kT} per kMC step (capped), the
        authors' transition-state rate; "metropolis": q min(1, e^{(F_i - F_j)/kT}), no faster than
        an unstretched spring (``HOP_RULES``; docs/theory-slip-springs.md sections 2 and 5).
    """

    name = "slip-springs (slip_springs=SlipSprings)"
    needs = frozenset({"chains"})
    structured = True
    cheap_virial = True  # one term per spring

    def __init__(self, *, mean_square_length=None, entanglement_mass=None, activity=None, attempt_radius=None,
                 hop_rate=None, hop_interval: int = 10, intrachain: bool = False, seed: int = 1, hop_rule: str = "authors"):
        if entanglement_mass is not None and activity is not None:
            raise ValueError("give entanglement_mass (the mean number of springs) or activity (z), not both")
        self.a2 = (units.positive(mean_square_length, "mean_square_length", lambda v, n: units._in(v, n, u.nanometer**2),
                                  "the springs' mean-square length") if mean_square_length is not None
                   else POLYETHYLENE_TUBE_DIAMETER_SQUARED)
        self.entanglement_mass = (units.positive(entanglement_mass, "entanglement_mass", units.mass, "the entanglement mass")
                                  if entanglement_mass is not None else POLYETHYLENE_ENTANGLEMENT_MASS)
        if activity is not None:
            if u.is_quantity(activity) or isinstance(activity, bool) or not (isinstance(activity, (int, float)) and activity > 0
                                                                            and math.isfinite(activity)):
                raise ValueError(f"activity is a positive dimensionless number, got {activity!r}")
            activity = float(activity)
        self.activity = activity
        self.attempt_radius = (units.positive(attempt_radius, "attempt_radius", units.length, "the attempt radius")
                               if attempt_radius is not None else math.sqrt(self.a2))
        self.hop_rate = (units.positive(hop_rate, "hop_rate", lambda v, n: units._in(v, n, u.picosecond**-1), "the hop rate")
                         if hop_rate is not None else None)
        if isinstance(hop_interval, bool) or not (isinstance(hop_interval, (int, np.integer)) and hop_interval > 0):
            raise ValueError(f"hop_interval must be a positive int of steps, got {hop_interval!r}")
        self.hop_interval = int(hop_interval)
        if not isinstance(intrachain, bool):
            raise TypeError(f"intrachain must be True or False, got {intrachain!r}")
        self.intrachain, self.seed = intrachain, int(seed)
        if hop_rule not in HOP_RULES:
            raise ValueError(f"hop_rule must be one of {', '.join(map(repr, HOP_RULES))}, got {hop_rule!r}")
        self.hop_rule = hop_rule
        self._built = []  # (build, springs) of every System this term went into

    # -- the term ------------------------------------------------------------------------
    @classmethod
    def from_keyword(cls, value):
        if value is None:
            return None
        if not isinstance(value, SlipSprings):
            raise TypeError(f"slip_springs must be a SlipSprings(...), got {value!r}")
        return value

    @property
    def keyword_value(self):
        return self

    def spring_constant(self, kT: float) -> float:
        """k = 3 kT/a^2 [kJ/mol/nm^2]."""
        return 3.0 * kT / self.a2

    def forces(self, build):
        springs = Springs(self, build)
        self._built.append((build, springs))
        force = openmm.PythonForce(SpringComputation(springs.token, springs.k))
        force.setName(FORCE_NAME)
        force.setUsesPeriodicBoundaryConditions(True)
        return [force]

    def stiffness_bound(self, model, number_density, k, w_hat):
        # a bead with n spring ends has stiffness n k; n is Poisson about the mean ends per bead,
        # so take its 1 - 1e-6 quantile (a bound for all but one bead in a million per kMC step)
        from scipy.stats import poisson

        ends = self.ends_per_bead(model.fluid.mass, number_density)
        return 0.0, self.spring_constant(model.fluid.kT) * max(1.0, float(poisson.ppf(1.0 - 1e-6, ends)))

    def virial(self, build, positions, box, cw):
        springs = self._springs_of(build)
        d = spring_vectors(springs.pairs, springs.reference, positions, box)
        return -self.spring_constant(build.model.fluid.kT) * np.einsum("pa,pb->ab", d, d) / float(np.prod(box))

    def after_steps(self, simulation, steps):
        springs = self._springs_of(build_of(simulation))
        state = simulation.context.getState(getPositions=True)
        positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
        box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
        if not np.isfinite(positions).all():
            return  # a blow-up: the runner's guard reports it
        q = springs.hop_rate(simulation) * steps * simulation.integrator.getStepSize().value_in_unit(u.picosecond)
        springs.kmc_step(positions, box, q)

    def state(self, build):
        return self._springs_of(build).state()

    def restore(self, build, state):
        self._springs_of(build).restore(state)

    def describe(self):
        number = f"z={self.activity:.4g}" if self.activity is not None else f"M_e={self.entanglement_mass:.4g} Da"
        rate = "nu=kT/(zeta b^2)" if self.hop_rate is None else f"nu={self.hop_rate:.4g}/ps"
        rule = "" if self.hop_rule == "authors" else f", {self.hop_rule} hops"
        return f"slip-springs (a^2={self.a2:.4g} nm^2, {number}, {rate}{rule}, every {self.hop_interval} steps)"

    # -- helpers -------------------------------------------------------------------------
    def ends_per_bead(self, particle_mass: float, number_density: float) -> float:
        """Mean spring ends per bead: m/M_e, or with an activity 2 z n (2 pi a^2/3)^(3/2) (ideal interchain pairs)."""
        if self.activity is None:
            return particle_mass / self.entanglement_mass
        return self.activity * number_density * (2.0 * math.pi * self.a2 / 3.0) ** 1.5

    def activity_for(self, build) -> float:
        """z for ``build``: the activity given, or the one giving M/(2 M_e) springs per chain in an ideal melt."""
        if self.activity is not None:
            return self.activity
        n, nb = build.n_particles, build.chain_length
        target = 0.5 * n * build.model.fluid.mass / self.entanglement_mass
        return target / ideal_pair_sum(n, nb, build.edges, self.a2, build.bond_length, self.intrachain)

    def _springs_of(self, build):
        for made, springs in self._built:
            if made is build:
                return springs
        raise ValueError("this build's System has no slip-springs of this term")


# -- the live springs of one System ----------------------------------------------------------


class Springs:
    """The (M, 2) pair array, the random generator and the kMC of one System's slip-springs."""

    def __init__(self, term: SlipSprings, build):
        self.token = uuid.uuid4().hex
        self.chain_length, self.n_particles = build.chain_length, build.n_particles
        self.bond_length = build.bond_length
        self.kT = build.model.fluid.kT
        self.mass = build.model.fluid.mass
        self.a2, self.k = term.a2, term.spring_constant(self.kT)
        self.attempt_radius, self.intrachain, self.rule = term.attempt_radius, term.intrachain, term.hop_rule
        self.activity = term.activity_for(build)
        self.nu = term.hop_rate
        self.pairs = np.empty((0, 2), dtype=np.int64)
        #: (M, 3) each spring's vector x_i - x_j [nm] at its last force evaluation or kMC step: the image it
        #: follows (``spring_vectors``)
        self.reference = np.empty((0, 3))
        self.rng = np.random.default_rng(term.seed)
        self.started = False
        #: moves made since the start: hops, creations, destructions; and kMC moves whose probability the cap lowered
        self.counts = {"hops": 0, "created": 0, "destroyed": 0, "capped": 0}
        _LIVE[self.token] = self

    def hop_rate(self, simulation) -> float:
        """nu [1/ps]: the term's, or kT/(zeta b^2) with zeta = m gamma read from the integrator."""
        if self.nu is None:
            integrator = simulation.integrator
            if isinstance(integrator, openmm.BrownianIntegrator):
                gamma = integrator.getFriction().value_in_unit(u.picosecond**-1) if u.is_quantity(integrator.getFriction()) \
                    else integrator.getFriction()
            else:
                gamma = integrator.getGlobalVariableByName("gamma")
            self.nu = self.kT / (self.mass * gamma * self.bond_length**2)
        return self.nu

    def start(self, positions, box) -> None:
        """Draw the equilibrium springs of these positions: Poisson(z exp(-F)) on every allowed pair."""
        from scipy.spatial import cKDTree

        reach = math.sqrt(2.0 * INITIAL_FREE_ENERGY_RANGE * self.a2 / 3.0)  # cKDTree measures minimum images at any range
        wrapped = np.mod(positions, box)
        wrapped[wrapped >= box] = 0.0  # mod can round up to exactly the box length
        tree = cKDTree(wrapped, boxsize=box)
        pairs = tree.query_pairs(reach, output_type="ndarray").astype(np.int64)
        pairs = pairs[allowed_pairs(pairs[:, 0], pairs[:, 1], self.chain_length, self.intrachain)]
        d = minimum_image(positions[pairs[:, 0]] - positions[pairs[:, 1]], box)
        counts = self.rng.poisson(self.activity * np.exp(-free_energy(np.einsum("pa,pa->p", d, d), self.a2)))
        self.pairs = np.repeat(pairs, counts, axis=0)
        self.reference = np.repeat(d, counts, axis=0)
        self.started = True

    def kmc_step(self, positions, box, q: float) -> None:
        """One kMC step at fixed positions [nm] in the box of edges ``box`` [nm]; ``q`` = nu x elapsed time."""
        if not self.started:
            self.start(positions, box)
        if not 0.0 < q <= MAX_HOP_PROBABILITY:
            raise ValueError(f"the hop probability per kMC step nu t = {q:.4g} must be in (0, {MAX_HOP_PROBABILITY}]: "
                             f"lower hop_interval or the time step (or hop_rate)")
        cap = math.log(1.0 / (4.0 * q))
        self.reference = spring_vectors(self.pairs, self.reference, positions, box)  # follow each spring to now
        targets, probabilities, capped, vectors = move_probabilities(self.pairs, positions, box, self.chain_length, self.a2,
                                                                     self.attempt_radius, self.intrachain, q, cap, self.rule,
                                                                     self.reference)
        draw = self.rng.random(len(self.pairs))
        chosen = (np.cumsum(probabilities, axis=1) <= draw[:, None]).sum(axis=1)  # 4: stay
        moving = chosen < 4
        rows = np.flatnonzero(moving)
        new = targets[rows, chosen[rows]]
        vacuum = new[:, 0] < 0
        self.counts["hops"] += int(np.sum(~vacuum))
        self.counts["destroyed"] += int(np.sum(vacuum))
        self.counts["capped"] += int(np.sum(capped[rows, chosen[rows]]))
        pairs, reference = self.pairs.copy(), self.reference.copy()
        pairs[rows[~vacuum]] = new[~vacuum]
        reference[rows[~vacuum]] = vectors[rows[~vacuum], chosen[rows[~vacuum]]]  # a hop moves the vector by one bond
        keep = np.ones(len(pairs), dtype=bool)
        keep[rows[vacuum]] = False
        born = draw_creations(self.rng, positions, box, self.chain_length, self.a2, self.attempt_radius, self.intrachain,
                              self.activity * q, cap, self.rule)
        self.counts["created"] += len(born)
        self.pairs = np.concatenate([pairs[keep], born])
        self.reference = np.concatenate([reference[keep], minimum_image(positions[born[:, 0]] - positions[born[:, 1]], box)])

    def state(self) -> dict:
        return {"pairs": self.pairs.copy(), "reference": self.reference.copy(), "rng": self.rng.bit_generator.state,
                "started": self.started, "counts": dict(self.counts)}

    def restore(self, state: dict) -> None:
        # The state only: the hop rate is a setting of the term this Simulation was built with (or,
        # by default, of its integrator), like every other parameter. Checkpoints written before this
        # carry a "nu"; taking it made them silently override a Simulation's own SlipSprings(hop_rate=...).
        self.pairs = np.asarray(state["pairs"], dtype=np.int64).reshape(-1, 2)
        # checkpoints written before springs followed their images have none: the minimum image, at the next use
        self.reference = np.asarray(state["reference"], dtype=float).reshape(-1, 3) if "reference" in state else None
        self.rng.bit_generator.state = state["rng"]
        self.started, self.counts = state["started"], dict(state["counts"])


class SpringComputation:
    """The PythonForce computation: harmonic springs k [kJ/mol/nm^2] on the pairs of ``_LIVE[token]``."""

    def __init__(self, token: str, k: float):
        self.token, self.k = token, k

    def __getstate__(self):  # a copied System (deepcopy, XML) pickles the computation: the token finds the live pairs
        return {"token": self.token, "k": self.k}

    def __setstate__(self, state):
        self.__init__(**state)

    def __call__(self, state):
        positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
        box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
        springs = _LIVE.get(self.token)
        if springs is None:
            raise RuntimeError("the slip-springs of this Context are gone (their System's term was garbage-collected)")
        if not springs.started:
            springs.start(positions, box)
        # follow each spring at every evaluation, not only at kMC steps: plain simulation.step calls (no
        # runner, so no kMC) would otherwise let a spring drift from its last kMC vector until the nearest
        # image is another one. The image chosen is the same, so the energy and forces are unchanged.
        springs.reference = spring_vectors(springs.pairs, springs.reference, positions, box)
        return spring_energy_and_forces(springs.pairs, positions, box, self.k, springs.reference)


# -- the equations, in numpy (theory doc) ------------------------------------------------


def minimum_image(d, box):
    return d - box * np.round(d / box)


def spring_vectors(pairs, reference, positions, box):
    """x_i - x_j [nm] of each spring at the image nearest its ``reference`` vector (None: the minimum image).

    A spring joins two beads, not two periodic lattices of them: measured as the minimum image, a spring
    stretched past half an edge would jump to the other side, a change of the network's topology (a frozen
    network measured that way lost its modulus; docs/theory-slip-springs.md section 6). Between kMC steps a
    spring moves far less than half an edge, so the image nearest its last vector is its own, whether the
    positions come wrapped or not.
    """
    d = minimum_image(positions[pairs[:, 0]] - positions[pairs[:, 1]], box)
    if reference is None:
        return d
    return d + box * np.round((reference - d) / box)


def free_energy(r2, a2):
    """F/kT = 3 r^2/(2 a^2) of springs of squared length ``r2`` [nm^2]."""
    return 1.5 * r2 / a2


def spring_energy_and_forces(pairs, positions, box, k: float, reference=None):
    """E = (k/2) sum r^2 [kJ/mol] and the forces (N, 3) [kJ/mol/nm] of springs on ``pairs`` (``spring_vectors``)."""
    d = spring_vectors(pairs, reference, positions, box)
    forces = np.zeros_like(positions)
    np.add.at(forces, pairs[:, 0], -k * d)
    np.add.at(forces, pairs[:, 1], k * d)
    return 0.5 * k * float(np.sum(d * d)), forces


def allowed_pairs(i, j, chain_length: int, intrachain: bool):
    """Whether beads i and j may carry a spring: other chains, or the same chain two or more bonds apart."""
    i, j = np.asarray(i), np.asarray(j)
    other = i // chain_length != j // chain_length
    return other | (intrachain & (np.abs(i - j) >= 2))


def move_probabilities(pairs, positions, box, chain_length, a2, attempt_radius, intrachain, q, cap, rule="authors",
                       reference=None):
    """The four moves of each spring and their probabilities in one kMC step, under hop ``rule`` (``HOP_RULES``).

    Returns ``targets`` (M, 4, 2): the pair after moving end 0 down, end 0 up,
    end 1 down, end 1 up the backbone ([-1, -1] where the move leaves the chain
    into vacuum, i.e. destroys the spring); ``probabilities`` (M, 4), 0 for a
    move that is not allowed; ``capped`` (M, 4): where the cap lowered one;
    ``vectors`` (M, 4, 3): each hop's new spring vector, the old one (``spring_vectors``
    with ``reference``) plus or minus the bond the end steps along.
    """
    m = len(pairs)
    d = spring_vectors(pairs, reference, positions, box)
    f_now = free_energy(np.einsum("pa,pa->p", d, d), a2)
    targets = np.empty((m, 4, 2), dtype=np.int64)
    probabilities = np.zeros((m, 4))
    capped = np.zeros((m, 4), dtype=bool)
    vectors = np.zeros((m, 4, 3))
    for move, (end, step) in enumerate(((0, -1), (0, 1), (1, -1), (1, 1))):
        bead, other = pairs[:, end], pairs[:, 1 - end]
        target = bead + step
        off_chain = target // chain_length != bead // chain_length  # bead is a chain end, and steps off it
        target_safe = np.where(off_chain, bead, target)
        new = np.empty((m, 2), dtype=np.int64)
        new[:, end], new[:, 1 - end] = target_safe, other
        bond = minimum_image(positions[target_safe] - positions[bead], box)
        dn = d + bond if end == 0 else d - bond  # d = x_end0 - x_end1
        vectors[:, move] = dn
        f_new = free_energy(np.einsum("pa,pa->p", dn, dn), a2)
        hop_ok = ~off_chain & allowed_pairs(target_safe, other, chain_length, intrachain)
        destroy_ok = off_chain & (np.einsum("pa,pa->p", d, d) < attempt_radius**2)
        if rule == "metropolis":  # at most q: the vacuum counts as F_i, so a destruction has q exactly
            rise = np.where(off_chain, 0.0, f_new - f_now)
            probabilities[:, move] = np.where(hop_ok | destroy_ok, q * np.exp(-np.maximum(0.0, rise)), 0.0)
        else:
            top = np.where(off_chain, f_now, np.maximum(f_now, f_new))  # the vacuum counts as F_i
            probabilities[:, move] = np.where(hop_ok | destroy_ok, q * np.exp(f_now + np.minimum(0.0, cap - top)), 0.0)
            capped[:, move] = (hop_ok | destroy_ok) & (top > cap)
        new[off_chain] = -1
        targets[:, move] = new
    return targets, probabilities, capped, vectors


def chain_ends(n_particles: int, chain_length: int) -> np.ndarray:
    return np.concatenate([np.arange(0, n_particles, chain_length), np.arange(chain_length - 1, n_particles, chain_length)])


def creation_means(first, second, positions, box, chain_length, a2, attempt_radius, intrachain, zq, cap, rule="authors"):
    """Mean number of springs created on (chain end ``first``, bead ``second``) in one kMC step, for an allowed
    pair closer than R_att (else 0): ``z q min(1, exp((F_cap - F)/kT))`` under the authors' rule, ``z q exp(-F/kT)``
    under Metropolis (each the destruction's probability times z exp(-F/kT), for detailed balance)."""
    d = minimum_image(positions[first] - positions[second], box)
    r2 = np.einsum("pa,pa->p", d, d)
    ok = allowed_pairs(first, second, chain_length, intrachain) & (r2 < attempt_radius**2)  # strict, as the destruction's
    f = free_energy(r2, a2)
    return np.where(ok, zq * np.exp(-f if rule == "metropolis" else np.minimum(0.0, cap - f)), 0.0)


def draw_creations(rng, positions, box, chain_length, a2, attempt_radius, intrachain, zq, cap, rule="authors") -> np.ndarray:
    """The springs created in one kMC step, (K, 2): Poisson(``creation_means``) on every (chain end, bead) pair.

    Drawn by thinning, with no neighbour search: each chain end proposes Poisson(z q N) partners
    uniformly among the N beads (so Poisson(z q) on each pair), and a proposal is kept with
    probability ``creation_means / (z q)``; a thinned Poisson process is Poisson with the thinned mean.
    """
    n = len(positions)
    ends = chain_ends(n, chain_length)
    proposals = rng.poisson(zq * n, size=len(ends))
    first = np.repeat(ends, proposals)
    second = rng.integers(0, n, size=len(first))
    keep = rng.random(len(first)) * zq < creation_means(first, second, positions, box, chain_length, a2, attempt_radius,
                                                         intrachain, zq, cap, rule)
    return np.column_stack([first[keep], second[keep]]).astype(np.int64)


def ideal_pair_sum(n_particles, chain_length, edges, a2, bond_length, intrachain) -> float:
    """sum over allowed pairs of <exp(-F/kT)> in an ideal melt of Gaussian chains (theory doc, eq. S).

    Beads of different chains are uncorrelated: the integral of exp(-3 r^2/2a^2) over the
    minimum-image cell, prod_x sqrt(2 pi a^2/3) erf(L_x sqrt(3/8a^2)), over V each; beads s bonds
    apart on one chain are Gaussian with variance s b^2, so (1 + s b^2/a^2)^(-3/2) (cell ignored).
    """
    edges = np.asarray(edges, dtype=float)
    cell = float(np.prod([math.sqrt(2.0 * math.pi * a2 / 3.0) * math.erf(x * math.sqrt(3.0 / (8.0 * a2))) for x in edges]))
    total = 0.5 * n_particles * (n_particles - chain_length) * cell / float(np.prod(edges))
    if intrachain:
        s = np.arange(2, chain_length)
        total += n_particles // chain_length * float(np.sum((chain_length - s) * (1.0 + s * bond_length**2 / a2) ** -1.5))
    return total


# -- finding a simulation's springs -------------------------------------------------------


def live_springs(simulation) -> Springs:
    """The ``Springs`` behind the slip-spring force of ``simulation``'s System (found through its ``terms.Build``)."""
    build = build_of(simulation)
    term = build.term(SlipSprings)
    if term is None:
        raise ValueError("this simulation has no slip-springs: build it from KernelBDModel(..., slip_springs=SlipSprings())")
    return term._springs_of(build)


def slip_spring_pairs(simulation) -> np.ndarray:
    """The current slip-springs of ``simulation``: bead indices of their two ends, int array (M, 2).

    The topology holds the chemical bonds only; write these beside the trajectory
    (``SlipSpringReporter``) to keep the springs of every frame.
    """
    return live_springs(simulation).pairs.copy()


class SlipSpringReporter:
    """An OpenMM reporter writing the slip-springs every ``interval`` steps, one line per report:
    ``step M i1 j1 i2 j2 ...`` (bead indices, 0-based, as in the topology). On a step that is also a kMC
    step, the springs written are those that acted up to it (OpenMM reports inside ``step``, the runner
    moves the springs after it)."""

    def __init__(self, file, interval: int):
        if not (isinstance(interval, int) and interval > 0):
            raise ValueError(f"interval must be a positive int of steps, got {interval!r}")
        self._handle = open(file, "w") if isinstance(file, (str, bytes)) or hasattr(file, "__fspath__") else file
        self._interval = interval
        self._handle.write("# step n_springs then the bead pairs (i j) of each slip-spring\n")

    def describeNextReport(self, simulation):
        steps = self._interval - simulation.currentStep % self._interval
        return {"steps": steps, "periodic": None, "include": []}

    def report(self, simulation, state):
        pairs = slip_spring_pairs(simulation)
        self._handle.write(f"{simulation.currentStep} {len(pairs)} " + " ".join(map(str, pairs.ravel())) + "\n")
        self._handle.flush()

    def __del__(self):
        try:
            self._handle.close()
        except Exception:
            pass
