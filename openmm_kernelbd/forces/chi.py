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
- ``chi_numba.chi_python_force``: numba over the shared cell pass
  (``cell_pass``) in an ``openmm.PythonForce``, double precision, for the
  numba backend.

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
from .customgb import CW

#: Name of the global parameter holding chi (dimensionless).
CHI = "chi"

#: Name of the force in the System.
FORCE_NAME = "FloryHugginsChi"


def species_per_particle(species, n_particles: int, chain_length: int = 1) -> np.ndarray:
    """Labels 0 (A) / 1 (B) per particle, int array (n_particles,).

    ``species`` holds one label per particle, or, for chains of
    ``chain_length`` > 1, one per chain (each chain is one species).
    """
    labels = np.asarray(species)
    n_chains = n_particles // chain_length
    if labels.ndim != 1 or len(labels) not in (n_particles, n_chains):
        expected = f"{n_particles} (one per particle)" + (f" or {n_chains} (one per chain)" if chain_length > 1 else "")
        raise ValueError(f"species must be a 1-D sequence of {expected} labels, got shape {labels.shape}")
    if not np.all((labels == 0) | (labels == 1)):
        raise ValueError(f"species labels must be 0 (A) or 1 (B), got the values {sorted(set(np.unique(labels).tolist()))}")
    labels = labels.astype(np.int64)
    if len(labels) != n_particles:
        labels = np.repeat(labels, chain_length)
    return labels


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


def add_chi_force(system: openmm.System, model, species, backend: str, threads: int | None = None):
    """Append the model's chi force to ``system`` for ``backend`` ('customgb' or 'numba'); return its index.

    Nothing is added (None returned) when the model's chi is 0 or one species is absent.
    """
    chi = getattr(model, "chi", 0.0)
    labels = np.asarray(species)
    if chi == 0 or labels.min() == labels.max():
        return None
    if backend == "numba":
        from .chi_numba import chi_python_force  # numba only when asked for

        force = chi_python_force(model.fluid, model.kernel, model.rc, chi, labels, model.cw, threads)
    else:
        force = chi_force(model.fluid, model.kernel, model.rc, chi, labels, model.cw)
    return system.addForce(force)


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
