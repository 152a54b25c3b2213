"""Stability of the explicit Euler scheme: estimates of the largest stable time step.

Pure functions of the model; nothing here runs a simulation. The run-time
guard is ``stability.guard.StabilityGuard``; measuring the critical step by
bisection is a workflow, ``workflows.critical_step``.

The estimate is the linear-stability bound derived in docs/theory.md section 8 (not
the paper's lost fit): the stiffest density mode of wave number k has
per-particle stiffness ``K = k^2 w^(k)^2 / (kappa_ex n)``, so Euler is stable for
``dt < 2 zeta kappa_ex(n) n rc^2 / max_q q^2 w^(q)^2`` (q = k rc), which for
Lucy's kernel is ``0.468 zeta~ kt_r rc~^2`` in reduced units. It is a
hypothesis to test against measured blow-ups, and the guard does not rely on it.

Chains add their springs' stiffness: the stiffest Rouse mode (neighbours
moving apart, p -> N) has per-particle stiffness ``4 k = 12 kT/b^2``, alone
stable for ``dt < 2 zeta/(4 k) = zeta b^2/(6 kT)``. Stiffnesses of a sum of
forces add at most (the largest eigenvalue of a sum of Hessians is at most
the sum of the largest ones), so the bound with springs is
``dt < 2 zeta / (K_kernel + 12 kT/b^2)``.

A chi term (``forces.chi``, pair energy ``c w(r)`` between A and B with
``c = chi kT Cw/n_r``) couples the density and composition modes: in the
(A, B) displacement amplitudes of a wave k it adds the off-diagonal
``c n k^2 w^(k) sqrt(phi_A phi_B)`` to the EoS's ``k^2 w^^2/(kappa_ex n)``
on the density mode, so the largest eigenvalue is at most
``k^2 [w^^2/(kappa_ex n) + |c| n |w^|/2]`` for every composition and sign
of chi (equality for a 50/50 blend; ``kernel_stiffness``'s ``chi_ratio``).

A flat wall (``forces.wall``) acts on each particle alone: its stiffness is
at most ``k_w + |affinity| kT max|W''|/rc^2`` and adds to the others' like the
springs' does.
"""

from __future__ import annotations

import math
import warnings
from functools import lru_cache

import numpy as np
import openmm.unit as u

from .. import units
from ..kernels import PolynomialKernel, transform_grid


@lru_cache(maxsize=None)
def kernel_stiffness(kernel: PolynomialKernel, gradient_ratio: float = 0.0, chi_ratio: float = 0.0) -> float:
    """``max_q q^2 [w^(q)^2 (1 + gradient_ratio q^2) + chi_ratio |w^(q)|]``, w^ the 3D Fourier transform, q = k rc.

    4.2755 for Lucy's kernel without a gradient term. ``gradient_ratio`` is
    the square-gradient stiffness over the EoS's at q = 1, ``kappa_SG kappa_ex
    n^2 / rc^2``: a density mode of wave number k costs ``(a'' + kappa_SG k^2)
    |w^ rho_k|^2 / 2`` with ``a'' = 1/(kappa_ex n^2)``. ``chi_ratio`` is the
    chi term's bound over the EoS's, ``|chi| kT Cw kappa_ex n^2 / (2 n_r)``
    (module docstring).
    """
    q, transform = transform_grid(kernel)
    return float(np.max(q**2 * (transform**2 * (1.0 + gradient_ratio * q**2) + chi_ratio * np.abs(transform))))


def critical_timestep(model, dynamics, number_density: float | None = None, *, bond_length=None, terms=None):
    """Linear-stability estimate of the largest stable Euler step, Quantity in ps.

    ``number_density`` [nm^-3] is the state point; by default the EoS density
    at the dynamics' pressure (the reference density in NVT). Every term of
    the model (``model.terms``, or ``terms`` when given, e.g. a
    ``terms.Build``'s) adds its stiffness bound (``Term.stiffness_bound``):
    the square gradient and chi on the kernel's density modes, the wall and
    springs on each particle. With ``bond_length`` b (Quantity [length]) of
    chains, their springs' ``12 kT/b^2`` is added (see the module docstring).
    A term that cannot bound its stiffness is refused by name.
    """
    from ..chains import ChainSprings
    from ..terms import require

    fluid = model.fluid
    terms = tuple(model.terms if terms is None else terms)
    if bond_length is not None and not any(isinstance(term, ChainSprings) for term in terms):
        # the springs' stiffness bound depends on b only, not on the chain length
        terms += (ChainSprings(2, units.length(bond_length, "bond_length")),)
    require(terms, "stiffness_bound", "critical_timestep")
    if number_density is None:
        if dynamics.pressure is None:
            number_density = fluid.reference_number_density
        else:
            number_density = fluid.equilibrium_number_density(units.pressure(dynamics.pressure))
    if not (math.isfinite(number_density) and number_density > 0):
        raise ValueError(f"the state point's number density must be positive and finite, got {number_density!r} nm^-3")
    inverse_kappa = float(fluid.eos.excess_inverse_compressibility(fluid.mass * number_density, fluid.kelvin))
    if not (math.isfinite(inverse_kappa) and inverse_kappa > 0):
        raise ValueError(
            f"the EoS has no positive excess stiffness at {number_density:.6g} nm^-3 "
            f"(1/kappa_ex = {inverse_kappa!r} kJ/mol/nm^3): no stability bound"
        )
    q, w_hat = transform_grid(model.kernel)
    # per-particle stiffness of the density mode k = q/rc in units of the EoS's kappa_ex^-1/(n rc^2):
    # the EoS gives q^2 w^^2 (module docstring), each term adds its own bound
    unit = inverse_kappa / (number_density * model.rc**2)
    modes = q**2 * w_hat**2
    particle = 0.0
    for term in terms:
        term_modes, term_particle = term.stiffness_bound(model, number_density, q / model.rc, w_hat)
        modes = modes + np.asarray(term_modes) / unit
        particle += term_particle
    bound = 2.0 * dynamics.zeta * number_density * model.rc**2 / (inverse_kappa * float(np.max(modes)))
    if particle:  # 2 zeta / (K_modes + K_particle)
        bound = 1.0 / (1.0 / bound + particle / (2.0 * dynamics.zeta))
    return bound * u.picosecond


#: ``warn_near_critical`` warns from this fraction of the estimate on: the
#: measured onsets lie at 0.95-1.15 of it for stiff fluids (docs/critical_timestep),
#: and Euler's bias grows as 1/(1 - dt/dt_crit) before it (``bias``).
WARN_FRACTION = 0.8


class TimestepWarning(UserWarning):
    """The chosen time step is close to, or beyond, the estimated largest stable step."""


def warn_near_critical(model, dynamics, fraction: float = WARN_FRACTION, *, bond_length=None) -> None:
    """Warn (``TimestepWarning``) when ``dynamics.dt`` exceeds ``fraction`` of ``critical_timestep``.

    Called by ``KernelBDModel.create_simulation``, so every run is warned
    before its first step; ``bond_length`` (chains) adds the springs to the
    estimate. A state with no stability bound (no positive excess
    stiffness) is not warned about here: ``critical_timestep`` says why.
    """
    try:
        estimate = critical_timestep(model, dynamics, bond_length=bond_length).value_in_unit(u.picosecond)
    except ValueError:
        return
    if dynamics.dt > fraction * estimate:
        warnings.warn(
            f"the time step {dynamics.dt:.4g} ps is {dynamics.dt / estimate:.3g} x the linear-stability estimate "
            f"{estimate:.4g} ps of the largest stable step (above {fraction:g} x): expect a biased sampling "
            f"(stationary energy and density variance inflated, openmm_kernelbd.stability.bias) or a blow-up, which "
            f"guard.StabilityGuard stops",
            TimestepWarning,
            stacklevel=3,
        )

