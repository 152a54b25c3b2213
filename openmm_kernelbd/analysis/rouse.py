"""The discrete Gaussian chain and the discrete Rouse model: closed forms.

A chain of N beads joined by N - 1 springs of stiffness k = 3 kT/b^2 (r0 = 0),
each bead with friction zeta, in Brownian dynamics and with no other forces
(Doi & Edwards, The Theory of Polymer Dynamics, 1986, ch. 4; the discrete
modes as in Verdier, J. Chem. Phys. 45, 2118 (1966)). Plain floats: nm, ps,
kJ/mol, dalton/ps.

Rouse modes, p = 0 .. N-1, beads n = 1 .. N::

    X_p = (1/N) sum_n x_n cos(p pi (n - 1/2) / N)

diagonalise the free-ended spring matrix (eigenvalues 4 sin^2(p pi/(2N))),
so each X_p (p >= 1) is an independent Ornstein-Uhlenbeck process with

    <X_p . X_p> = b^2 / (8 N sin^2(p pi / (2N)))
    tau_p       = zeta b^2 / (12 kT sin^2(p pi / (2N)))

and X_0, the centre of mass, diffuses with D = kT/(N zeta).
"""

from __future__ import annotations

import math

import numpy as np


def _sin2(p, chain_length):
    p = np.asarray(p, dtype=float)
    if np.any(p < 1) or np.any(p > chain_length - 1):
        raise ValueError(f"Rouse modes p run from 1 to chain_length - 1 = {chain_length - 1}, got {p}")
    return np.sin(p * math.pi / (2.0 * chain_length)) ** 2


def end_to_end_squared(chain_length: int, bond_length: float) -> float:
    """<R_ee^2> = (N - 1) b^2 [nm^2]."""
    return (chain_length - 1) * bond_length**2


def gyration_squared(chain_length: int, bond_length: float) -> float:
    """<R_g^2> = b^2 (N^2 - 1) / (6 N) [nm^2] (the continuous limit is N b^2/6)."""
    return bond_length**2 * (chain_length**2 - 1) / (6.0 * chain_length)


def mode_amplitude_squared(p, chain_length: int, bond_length: float):
    """<X_p . X_p> = b^2 / (8 N sin^2(p pi/(2N))) [nm^2]."""
    return bond_length**2 / (8.0 * chain_length * _sin2(p, chain_length))


def relaxation_time(p, chain_length: int, bond_length: float, friction: float, kT: float):
    """tau_p = zeta b^2 / (12 kT sin^2(p pi/(2N))) [ps]: the decay time of <X_p(t) . X_p(0)>."""
    return friction * bond_length**2 / (12.0 * kT * _sin2(p, chain_length))


def center_of_mass_diffusion(chain_length: int, friction: float, kT: float) -> float:
    """D_cm = kT / (N zeta) [nm^2/ps]."""
    return kT / (chain_length * friction)


def monomer_msd(t, chain_length: int, bond_length: float, friction: float, kT: float):
    """Bead mean-squared displacement averaged over the N beads [nm^2] at lag times t [ps].

    ``6 D_cm t + 4 sum_p <X_p^2> (1 - exp(-t/tau_p))``: the mode sum of
    x_n = X_0 + 2 sum_p X_p cos(p pi (n - 1/2)/N), whose cos^2 averages to
    1/2 over the beads. Between tau_(N-1) and tau_1 it follows
    :func:`rouse_power_law`.
    """
    t = np.asarray(t, dtype=float)
    p = np.arange(1, chain_length)
    amplitude = mode_amplitude_squared(p, chain_length, bond_length)
    tau = relaxation_time(p, chain_length, bond_length, friction, kT)
    internal = 4.0 * np.sum(amplitude * -np.expm1(-t[..., None] / tau), axis=-1)
    return 6.0 * center_of_mass_diffusion(chain_length, friction, kT) * t + internal


def _mode_sum(t, weights, chain_length, bond_length, friction, kT, relaxed):
    """sum_p weights_p <X_p^2> f(t/tau_p), f = 1 - exp(-x) (``relaxed``) or exp(-x), over p = 1 .. N-1."""
    p = np.arange(1, chain_length)
    amplitude = weights * mode_amplitude_squared(p, chain_length, bond_length)
    x = np.asarray(t, dtype=float)[..., None] / relaxation_time(p, chain_length, bond_length, friction, kT)
    return np.sum(amplitude * (-np.expm1(-x) if relaxed else np.exp(-x)), axis=-1)


def bead_msd(t, bead: int, chain_length: int, bond_length: float, friction: float, kT: float):
    """Mean-squared displacement of bead ``bead`` (1 .. N) [nm^2] at lag times t [ps].

    ``6 D_cm t + 8 sum_p <X_p^2> cos^2(p pi (n - 1/2)/N) (1 - exp(-t/tau_p))``: the
    same mode sum as :func:`monomer_msd`, for one bead instead of their average.
    """
    if not 1 <= bead <= chain_length:
        raise ValueError(f"bead runs from 1 to chain_length = {chain_length}, got {bead}")
    p = np.arange(1, chain_length)
    weights = 8.0 * np.cos(p * math.pi * (bead - 0.5) / chain_length) ** 2
    internal = _mode_sum(t, weights, chain_length, bond_length, friction, kT, relaxed=True)
    return 6.0 * center_of_mass_diffusion(chain_length, friction, kT) * np.asarray(t, dtype=float) + internal


def end_to_end_correlation(t, chain_length: int, bond_length: float, friction: float, kT: float):
    """<R(t) . R(0)> / <R^2> of the end-to-end vector R = x_N - x_1 at lag times t [ps].

    R = 2 sum_p X_p [cos(p pi (N - 1/2)/N) - cos(p pi/(2N))], so only odd p enter,
    each decaying with its tau_p.
    """
    p = np.arange(1, chain_length)
    weights = (2.0 * (np.cos(p * math.pi * (chain_length - 0.5) / chain_length) - np.cos(p * math.pi / (2 * chain_length)))) ** 2
    decayed = _mode_sum(t, weights, chain_length, bond_length, friction, kT, relaxed=False)
    return decayed / _mode_sum(0.0, weights, chain_length, bond_length, friction, kT, relaxed=False)


def rouse_power_law(t, bond_length: float, friction: float, kT: float):
    """The continuous Rouse chain's inner regime, MSD = (12 kT b^2 t / (pi zeta))^(1/2) [nm^2]."""
    return np.sqrt(12.0 * kT * bond_length**2 * np.asarray(t, dtype=float) / (math.pi * friction))
