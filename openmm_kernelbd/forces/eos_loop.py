"""The EoS step between the numba backends' two passes, as one compiled loop.

Between pass 1 and pass 2 a call turns each particle's kernel sum into its
density and evaluates the EoS there (docs/theory.md eqs 2.5, 3.1)::

    n_k  = Cw (nsum_k + w(0))
    E    = sum_k f_ex(n_k),   f_ex(n) = m phi(m n)
    f'_k = Cw P_ex(m n_k) / n_k^2          (Cw df_ex/dn)

In numpy, with the EoS's own methods, that takes about a dozen array
operations, each a pass over N values with its own temporary: 33 us at
N = 2000 against 7 us for the loop (docs/benchmarks/mixed_pass/fixed_costs/
eos_loop/). For the package's two equations of state the same arithmetic runs
here in one loop, in the numpy methods' order of operations, so that f' is the
same to the bit where the functions are (tests/test_eos_loop.py); only the
energy is summed in another order. Any other ``EquationOfState`` (a user's
subclass included: it may override a method) has no loop here, and
``eos_step`` returns None: the caller then uses the numpy methods, so every EoS
still works.

Units: number density nm^-3, energies kJ/mol, f' kJ/mol nm^3.
"""

from __future__ import annotations

import math

import numpy as np

from ..eos import Helfand, SanchezLacombe
from ..fluid import Fluid
from .cell_pass import jit


@jit(fastmath={"reassoc"})
def _sum(values):
    """The sum of ``values`` in whatever order SIMD takes (any order is within (N - 1) u sum |values|)."""
    total = 0.0
    for k in range(values.shape[0]):
        total += values[k]
    return total


@jit(error_model="numpy")  # IEEE division, as numpy's: the loop then compiles to SIMD
def _helfand_step(nsum, self_value, cw, mass, rho_r, two_kappa_r, fprime, energies):
    """Helfand: phi = (rho/rho_r - 1)^2 / (2 kappa_r rho), P_ex = ((rho/rho_r)^2 - 1) / (2 kappa_r),
    in the order of operations of ``eos.Helfand``'s numpy. Fills ``fprime`` and each
    particle's f_ex into ``energies``; returns True (every density has a value)."""
    for k in range(nsum.shape[0]):
        n = (nsum[k] + self_value) * cw
        rho = mass * n
        reduced = rho / rho_r
        energies[k] = mass * ((reduced - 1.0) * (reduced - 1.0) / (two_kappa_r * rho))
        fprime[k] = cw * ((reduced * reduced - 1.0) / two_kappa_r) / (n * n)
    return True


@jit(error_model="numpy")
def _sanchez_lacombe_step(nsum, self_value, cw, mass, rho_star, reduced_t, p_star, p_over_rho_star, fprime, energies):
    """Sanchez-Lacombe, rt = rho/rho*: phi = (P*/rho*)(-rt + Tt (1/rt - 1) ln(1 - rt)),
    P_ex = P* (-rt^2 - Tt (ln(1 - rt) + rt)), in the order of operations of
    ``eos.SanchezLacombe``'s numpy. Returns False if a density reaches rho*, where the
    EoS has no value."""
    valid = True
    for k in range(nsum.shape[0]):
        n = (nsum[k] + self_value) * cw
        rt = mass * n / rho_star
        valid &= rt < 1.0
        log = math.log1p(-rt)
        energies[k] = mass * (p_over_rho_star * (-rt + reduced_t * (1.0 / rt - 1.0) * log))
        fprime[k] = cw * (p_star * (-(rt * rt) - reduced_t * (log + rt))) / (n * n)
    return valid


def eos_step(fluid: Fluid):
    """The compiled EoS step for ``fluid``'s EoS, or None when it has none (module docstring).

    The step is ``step(nsum, self_value, cw) -> (energy [kJ/mol], fprime)``, ``fprime`` a new
    array [kJ/mol nm^3] in the order of ``nsum``; it raises ValueError where the EoS has
    no value, as the EoS's numpy methods do.
    """
    eos, mass, temperature = fluid.eos, fluid.mass, fluid.kelvin
    if type(eos) is Helfand:
        constants = (mass, eos._rho_r, 2.0 * eos._kappa_r)
        kernel = _helfand_step
    elif type(eos) is SanchezLacombe:
        constants = (mass, eos._rho_star, temperature / eos._t_star, eos._p_star, eos._p_star / eos._rho_star)
        kernel = _sanchez_lacombe_step
    else:
        return None

    def step(nsum, self_value: float, cw: float):
        fprime, energies = np.empty_like(nsum), np.empty_like(nsum)
        if not kernel(nsum, self_value, cw, *constants, fprime, energies):
            raise ValueError(f"a density at or beyond the {type(eos).__name__} EoS's limit")
        return _sum(energies), fprime

    return step
