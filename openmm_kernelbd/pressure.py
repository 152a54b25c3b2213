"""The pressure of a configuration: ``P = n kT - dA/dV``.

OpenMM's ``MonteCarloBarostat.computeCurrentPressure`` reads velocities, which
Brownian dynamics does not thermalise (the integrator has no velocities to
speak of), so it is meaningless here. Under BD the kinetic part is the ideal
``N kT/V`` exactly and
the configurational part comes from the energy:

- ``virial_pressure``: the pair virial of docs/theory.md eq 5.1. The force on i
  from j is ``F_ij = -Cw (f'(n_i) + f'(n_j)) w'(r_ij) r_ij/r_ij`` with
  ``f' = P_ex/n^2``, so ``P_ab = N kT/V delta_ab + (1/V) sum_{i<j} r_ij,a F_ij,b``.
  The full tensor is returned (interfaces need its anisotropy). It is the
  EoS part only; ``pressure_tensor`` adds every term of a built System
  (``terms.Term.virial``).
- ``pressure_by_volume_scaling``: ``-dA/dV`` by central differences of the
  Context's energy under an affine scaling of box and positions. Slower, but
  independent of the virial algebra; tests check the two against each other.

Pressures are in kJ/mol/nm^3 (``units.as_pressure`` gives bar). Functions
here are pure; ``measure.sample_pressure`` runs a simulation sampling them.
"""

from __future__ import annotations

import numpy as np
import openmm.unit as u

from .density import kernel_densities, periodic_pairs


def virial_pressure(model, positions, box_lengths) -> np.ndarray:
    """Pressure tensor [kJ/mol/nm^3], shape (3, 3), of positions [nm] in an orthorhombic box [nm]."""
    positions = np.asarray(positions, dtype=float)
    box = np.asarray(box_lengths, dtype=float)
    fluid, kernel, rc, cw = model.fluid, model.kernel, model.rc, model.cw
    n = kernel_densities(positions, box, kernel, rc, cw)
    fprime = fluid.p_ex(n) / n**2
    i, j, d, r = periodic_pairs(positions, box, rc)
    scalar = -cw * (fprime[i] + fprime[j]) * kernel.derivative(r, rc) / r  # F_ij = scalar * d
    volume = float(np.prod(box))
    tensor = np.einsum("p,pa,pb->ab", scalar, d, d) / volume
    return tensor + np.eye(3) * len(positions) * fluid.kT / volume


def pressure_tensor(build, positions, box_lengths, cw: float | None = None) -> np.ndarray:
    """The full pressure tensor [kJ/mol/nm^3], (3, 3), of a System's configuration: EoS, ideal and every term.

    ``build`` is the System's ``terms.Build`` (``terms.build_of(simulation)``);
    positions [nm] as the Context holds them (unwrapped), an orthorhombic box
    [nm]; ``cw`` the Context's Cw (default the model's). A term without a
    virial is refused by name (``terms.TermNotSupported``).
    """
    from .terms import require

    require(build.terms, "virial", "pressure_tensor")
    model = build.model if cw is None else build.model.replace(cw=cw)
    positions = np.asarray(positions, dtype=float)
    box = np.asarray(box_lengths, dtype=float).reshape(3)
    tensor = virial_pressure(model, positions, box)
    for term in build.terms:
        tensor = tensor + term.virial(build, positions, box, model.cw)
    return tensor


def pressure_by_volume_scaling(context, model, relative_step: float = 1e-5) -> float:
    """Isotropic pressure [kJ/mol/nm^3] of the Context's current state, ``N kT/V - dE/dV``.

    Box and positions are scaled by ``(1 +- relative_step)^(1/3)`` and restored.
    """
    state = context.getState(getPositions=True)
    positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    vectors = state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer)
    volume = float(np.linalg.det(vectors))
    energies = []
    for sign in (+1.0, -1.0):
        scale = (1.0 + sign * relative_step) ** (1.0 / 3.0)
        context.setPeriodicBoxVectors(*(vectors * scale))
        context.setPositions(positions * scale)
        energies.append(context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole))
    context.setPeriodicBoxVectors(*vectors)
    context.setPositions(positions)
    de_dv = (energies[0] - energies[1]) / (2.0 * relative_step * volume)
    return len(positions) * model.fluid.kT / volume - de_dv
