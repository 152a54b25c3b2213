"""The Flory-Huggins chi term between two species A and B, an opt-in force.

Hybrid particle-field models write the A/B incompatibility as
``(chi kT / n_r) int n_A(r) n_B(r) dr`` (docs/blend/README.md derives it);
on the kernel, with n_B seen by each A particle through the same
renormalised kernel as the EoS (docs/theory.md eq 2.5), it is the pair sum::

    E_chi = (chi kT / n_r) sum_{i in A} sum_{j in B} Cw w(r_ij)

n_r the EoS reference number density. Every pair is A-B, so no self term
enters (a particle's own w(0) belongs to its own species). The force on i
from j is ``-(chi kT Cw / n_r) w'(r) (r_i - r_j)/r``, central, so the virial
is the usual pair virial (``chi_virial``).

Two implementations of the same energy:

- ``chi_force``: an ``openmm.CustomNonbondedForce`` with one interaction
  group (A x B); every platform runs it (single precision on CPU/OpenCL/CUDA).
- ``chi_python_force``: numba over the shared cell pass (``cell_pass``,
  the compiled pass in ``chi_numba``) in an ``openmm.PythonForce``, double
  precision, for the numba backend.

Both declare the global parameters ``Cw`` (shared with the EoS force: OpenMM
lets several forces declare one global parameter when the defaults agree) and
``chi`` (so a live Context can change chi). Units: nm, kJ/mol, kJ/mol/nm.
"""

from __future__ import annotations

import math

import numpy as np
import openmm
import openmm.unit as u

from ..density import periodic_pairs
from ..kernels import PolynomialKernel
from ..terms import Term, species_per_particle  # noqa: F401  (species_per_particle: kept importable here)
from . import live
from .customgb import CHI, CW

#: Name of the force in the System.
FORCE_NAME = "FloryHugginsChi"


def chi_prefactor(fluid) -> float:
    """kT / n_r [kJ/mol nm^3]: the chi energy per unit chi and unit pair kernel overlap."""
    return fluid.kT / fluid.reference_number_density


def check_chi(chi) -> float:
    if u.is_quantity(chi) or isinstance(chi, bool) or not (isinstance(chi, (int, float, np.floating)) and math.isfinite(chi)):
        raise ValueError(f"chi is a dimensionless finite number, got {chi!r}")
    return float(chi)


def chi_force(fluid, kernel: PolynomialKernel, cutoff: float, chi: float, species, cw: float = 1.0) -> openmm.CustomNonbondedForce:
    """A ``CustomNonbondedForce`` for E_chi (module docstring), periodic, cutoff rc [nm].

    ``species`` holds a 0/1 label per particle of the System.
    """
    labels = np.asarray(species)
    force = openmm.CustomNonbondedForce(f"{CHI}*{chi_prefactor(fluid)!r}*{CW}*{kernel.expression('r', cutoff)}")
    force.setName(FORCE_NAME)
    force.addGlobalParameter(CHI, check_chi(chi))
    force.addGlobalParameter(CW, float(cw))
    for _ in range(len(labels)):
        force.addParticle([])
    force.addInteractionGroup([int(k) for k in np.flatnonzero(labels == 0)], [int(k) for k in np.flatnonzero(labels == 1)])
    force.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffPeriodic)
    force.setCutoffDistance(float(cutoff))
    force.setUseLongRangeCorrection(False)  # the kernel ends at rc: nothing beyond it
    force.setUseSwitchingFunction(False)
    return force


def chi_python_force(fluid, kernel: PolynomialKernel, cutoff: float, chi: float, species, cw: float = 1.0,
                     threads: int | None = None) -> openmm.PythonForce:
    """An ``openmm.PythonForce`` computing the same E_chi as ``chi_force``, with numba in double precision."""
    from .chi_numba import ChiComputation  # numba only when asked for

    computation = ChiComputation(kernel, cutoff, species, chi_prefactor(fluid), threads)
    force = live.tag(openmm.PythonForce(computation, {CHI: check_chi(chi), CW: float(cw)}), computation)
    force.setName(FORCE_NAME)
    force.setUsesPeriodicBoundaryConditions(True)
    return force


class Chi(Term):
    """The chi term as a ``terms.Term``: ``KernelBDModel(..., chi=chi)`` with ``create_system(..., species=labels)``.

    The force is the ``CustomNonbondedForce`` (every platform) on the
    customgb backend and the numba twin on the numba backends (double precision on
    numba-mixed too: chi is a small share of the cost). A System
    whose labels hold one species only gets no force (there are no A-B pairs).
    """

    name = "chi term (chi=)"
    needs = frozenset({"species"})

    def __init__(self, chi: float):
        self.chi = check_chi(chi)
        if self.chi == 0:
            raise ValueError("chi = 0 is no chi term: leave chi out")
        self.keyword_value = self.chi

    @classmethod
    def from_keyword(cls, value):
        """The term for ``chi=value``; None for 0 (no force is built)."""
        return None if check_chi(value) == 0 else cls(value)

    def forces(self, build):
        model, labels = build.model, build.species
        if labels.min() == labels.max():
            return []
        from . import backend  # the registry (this module is imported from it lazily)

        if backend(build.backend).takes_threads:  # numba or numba-mixed: the numba twin, in double precision
            return [chi_python_force(model.fluid, model.kernel, model.rc, self.chi, labels, model.cw, build.threads)]
        return [chi_force(model.fluid, model.kernel, model.rc, self.chi, labels, model.cw)]

    def stiffness_bound(self, model, number_density, k, w_hat):
        # the off-diagonal density-composition coupling c n k^2 w^ sqrt(phi_A phi_B) is at most
        # |c| n k^2 |w^|/2 over every composition and sign of chi (docs/theory.md, stability)
        c = abs(self.chi) * chi_prefactor(model.fluid) * model.cw
        return 0.5 * c * number_density * k**2 * np.abs(w_hat), 0.0

    def virial(self, build, positions, box, cw):
        return chi_virial(build.model, build.species, positions, box, chi=self.chi, cw=cw)

    def describe(self):
        return f"chi={self.chi:.6g}"


# -- numpy analysis -------------------------------------------------------------------------


def chi_virial(model, species, positions, box_lengths, chi: float | None = None, cw: float | None = None) -> np.ndarray:
    """The chi term's part of the pressure tensor [kJ/mol/nm^3], (3, 3): ``(1/V) sum_{A-B pairs} d (x) F_ij``.

    ``F_ij = -(chi kT Cw/n_r) w'(r) d/r``; add it to ``pressure.virial_pressure``.
    ``species`` per particle, positions [nm], orthorhombic box [nm]; chi and
    Cw default to the model's.
    """
    chi = model.chi if chi is None else chi
    cw = model.cw if cw is None else cw
    labels = np.asarray(species)
    box = np.asarray(box_lengths, dtype=float).reshape(3)
    i, j, d, r = periodic_pairs(positions, box, model.rc)
    cross = labels[i] != labels[j]
    d, r = d[cross], r[cross]
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.where(r > 0, model.kernel.derivative(r, model.rc) / r, 0.0)
    scalar = -chi * chi_prefactor(model.fluid) * cw * g  # F_ij = scalar d
    return np.einsum("p,pa,pb->ab", scalar, d, d) / float(np.prod(box))


def cross_densities(model, species, positions, box_lengths, cw: float | None = None) -> np.ndarray:
    """Per particle, the kernel density of the other species, ``Cw sum_{j other} w(r_kj)`` [nm^-3], (N,).

    E_chi = (chi kT/n_r) x the sum of this over the A particles; its mean over
    a mixed bulk gives the effective chi of the kernel model (docs/blend).
    """
    cw = model.cw if cw is None else cw
    labels = np.asarray(species)
    i, j, _, r = periodic_pairs(positions, np.asarray(box_lengths, dtype=float).reshape(3), model.rc)
    cross = labels[i] != labels[j]
    w = model.kernel.value(r[cross], model.rc)
    n = np.zeros(len(labels))
    np.add.at(n, i[cross], w)
    np.add.at(n, j[cross], w)
    return cw * n
