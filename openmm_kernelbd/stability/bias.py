"""What a finite time step does to the sampled fluid, from linear response (RPA).

Pure functions of the model, the dynamics and the box; nothing here runs.

The model's energy is ``E = sum_i f(n_i)`` with ``f = a_ex(n)/n`` and
``n_i = Cw sum_j w(r_ij)`` (self term included). Writing ``n_i`` through the
density modes ``rho_k = sum_j exp(i k.x_j)`` and expanding f to second order
about ``m = Cw (n + w(0))`` (the mean of n_i in an ideal gas), the energy's quadratic part is
``sum_k A_k |rho_k|^2`` with

    beta_k = 2 N A_k / kT = (n/kT) (2 f'(m) Cw w^_k + f''(m) n Cw^2 w^_k^2),

w^ the kernel's Fourier transform. Only the EoS curvature is kept here,
``beta_k = Cw^2 w^_k^2 n (1/(kappa_ex n^2) + kappa_SG k^2) / kT`` (the stiffness of docs/theory.md section 8,
``x_k = c_k beta_k`` reaching 2 at the linear-stability estimate): the first
term, a soft pair repulsion ``2 f'(m) Cw w(r)`` from the self term's density
offset, makes beta negative where w^ < 0 and, taken alone at small kt_r,
predicts a cluster instability that the runs do not show. The random-phase
approximation then gives
the equilibrium structure factor ``S_k = 1/(1 + beta_k)`` and, through the
same sums, the mean and the variance of n_i and the energy (the Campbell
sums, exact for an ideal gas)::

    <n_i>   = m + (Cw/V) sum_{k!=0} w^_k (S_k - 1)
    Var n_i = (n Cw^2/V) sum_{k!=0} w^_k^2 S_k
    E/N     = f(<n_i>) + f''(<n_i>) Var n_i / 2

A time step changes only S_k. Each mode has drift factor ``1 - x_k`` with
``x_k = c_k beta_k`` and ``c_k = k^2 kT dt/zeta`` and, under Euler, the exact
free-diffusion factor ``e^{-c_k}``: an AR(1) chain whose stationary value is

    S_k(dt) = (1 - e^{-2c}) / (1 - e^{-2c} (1 - x)^2)
            -> S_k(0) / (1 - (x/2) beta/(1 + beta))   for small c,

the variance inflation 1/(1 - dt K/(2 zeta)) of the excess part. The chain
is unstable where ``e^{-c}|1 - x| > 1``. Leimkuhler-Matthews samples a
harmonic mode exactly (variance kT/K for every x < 2, the closed form of
``tests/test_integrators.py``; ``tests/test_bias.py`` checks the AR form),
so to this order its S_k(dt) is S_k(0) up to its onset x = 2.

``sampling_bias`` sums these over the box's wave vectors; the runs in
docs/critical_timestep/bias.md test the prediction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import box as boxes
from ..kernels import transform_grid

#: Wave numbers summed, q = k rc up to this (w^ has fallen to ~1e-4 of w^(0)).
Q_MAX = 14.0


@dataclass(frozen=True)
class SamplingBias:
    """Predicted averages at the step ``dt`` and in the dt -> 0 limit (RPA)."""

    energy_kT: float  #: energy per particle [kT] at dt
    energy_kT_exact: float  #: the same as dt -> 0
    density_variance: float  #: Var n_i [nm^-6] at dt
    density_variance_exact: float
    largest_drift: float  #: max_k x_k = dt K_k / zeta
    largest_amplification: float  #: max_k |a_k| (|a| > 1: the chain grows)

    @property
    def energy_error(self) -> float:
        """(E(dt) - E(0)) / E(0)."""
        return self.energy_kT / self.energy_kT_exact - 1.0

    @property
    def variance_error(self) -> float:
        """(Var(dt) - Var(0)) / Var(0) of the kernel density."""
        return self.density_variance / self.density_variance_exact - 1.0

    @property
    def stable(self) -> bool:
        return self.largest_amplification < 1.0


def mode_stiffness(model, number_density: float, box_lengths) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(k^2 [nm^-2], w^_k, beta_k)`` for every wave vector k != 0 of the box with k rc <= Q_MAX."""
    edges = np.asarray(box_lengths, dtype=float).reshape(3)
    reach = np.ceil(Q_MAX * edges / (2.0 * math.pi * model.rc)).astype(int)
    axes = [2.0 * math.pi * np.arange(-r, r + 1) / length for r, length in zip(reach, edges)]
    k2 = sum(np.meshgrid(*(a**2 for a in axes), indexing="ij")).ravel()
    k2 = k2[(k2 > 0) & (k2 * model.rc**2 <= Q_MAX**2)]
    q_grid, w_grid = transform_grid(model.kernel)
    w = np.interp(np.sqrt(k2) * model.rc, q_grid, w_grid)
    fluid = model.fluid
    inverse_kappa = float(fluid.eos.excess_inverse_compressibility(fluid.mass * number_density, fluid.kelvin))
    # the EoS's a'' = 1/(kappa_ex n^2) gives the mode k the stiffness k^2 Cw^2 w^2 n a''; each term adds its own
    stiffness = k2 * model.cw**2 * w**2 * inverse_kappa / number_density
    for term in model.terms:
        stiffness = stiffness + term.mode_stiffness(model, number_density, np.sqrt(k2), w)
    beta = stiffness / (k2 * fluid.kT)
    return k2, w, beta


def _derivatives(fluid, n: float, h: float = 1e-4) -> tuple[float, float]:
    """f'(n), f''(n) of the per-particle excess free energy by central differences (relative step h)."""
    d = h * n
    f = [float(fluid.f_ex(n + i * d)) for i in (-2, -1, 0, 1, 2)]
    first = (f[0] - 8 * f[1] + 8 * f[3] - f[4]) / (12 * d)
    second = (-f[0] + 16 * f[1] - 30 * f[2] + 16 * f[3] - f[4]) / (12 * d**2)
    return first, second


def stationary_structure_factor(beta, c, integrator: str = "euler"):
    """S_k of a mode of stiffness ratio ``beta`` and diffusion factor ``c = k^2 kT dt/zeta`` (module docstring).

    Euler: the AR(1) value; Leimkuhler-Matthews: the exact 1/(1 + beta).
    Returns inf where the chain is unstable.
    """
    beta, c = np.asarray(beta, dtype=float), np.asarray(c, dtype=float)
    x = c * beta
    if integrator == "leimkuhler-matthews":
        return np.where(np.abs(1.0 - x) < 1.0, 1.0 / (1.0 + beta), np.inf)
    if integrator != "euler":
        raise ValueError(f"unknown integrator {integrator!r}")
    decay = np.exp(-2.0 * c)
    growth = decay * (1.0 - x) ** 2
    # -expm1(-2c) keeps precision as dt -> 0, where both numerator and denominator vanish
    return np.where(growth < 1.0, -np.expm1(-2.0 * c) / np.maximum(1.0 - growth, 1e-300), np.inf)


def sampling_bias(model, dynamics, n_particles: int, box_length=None, number_density: float | None = None) -> SamplingBias:
    """Predicted energy and kernel-density variance at ``dynamics.dt`` and as dt -> 0.

    ``box_length`` (one length or three edges, Quantity) defaults to the cube
    of ``n_particles`` at ``number_density`` [nm^-3], itself by default the
    EoS density at the dynamics' pressure (the reference density in NVT).
    The mode sum runs over that box's wave vectors, so a small box's missing
    long waves are missing here too.
    """
    from ..terms import require

    # the mode sum is over the homogeneous density modes: a term that breaks them (chi's
    # composition modes, a wall) has no exact stiffness there, and is refused
    require(model.terms, "mode_stiffness", "sampling_bias", "the predicted bias covers the homogeneous density modes only")
    fluid = model.fluid
    if number_density is None:
        if dynamics.pressure is None:
            number_density = fluid.reference_number_density
        else:
            from .. import units

            number_density = fluid.equilibrium_number_density(units.pressure(dynamics.pressure))
    edges = np.full(3, (n_particles / number_density) ** (1.0 / 3.0)) if box_length is None else boxes.edges(box_length)
    volume = float(np.prod(edges))
    n = n_particles / volume
    k2, w, beta = mode_stiffness(model, n, edges)
    c = k2 * fluid.kT * dynamics.dt / dynamics.zeta
    at_dt = stationary_structure_factor(beta, c, dynamics.integrator)
    exact = 1.0 / (1.0 + beta)
    m = model.cw * (n + model.kernel.self_value(model.rc))

    def averages(s):
        mean = m + model.cw / volume * np.sum(w * (s - 1.0))
        variance = n * model.cw**2 / volume * np.sum(w**2 * s)
        f = float(fluid.f_ex(mean))
        _, f2 = _derivatives(fluid, mean)
        return (f + 0.5 * f2 * variance) / fluid.kT, variance

    x = c * beta
    # LM: no free-diffusion factor known in closed form; its harmonic modes are stable while x < 2
    amplification = np.exp(-c) * np.abs(1.0 - x) if dynamics.integrator == "euler" else np.abs(1.0 - x)
    e_dt, v_dt = averages(at_dt) if np.all(np.isfinite(at_dt)) else (math.inf, math.inf)
    e_0, v_0 = averages(exact)
    return SamplingBias(e_dt, e_0, v_dt, v_0, float(x.max()), float(amplification.max()))


def predicted_onset(model, dynamics, n_particles: int, *, high: float = 3.0, tolerance: float = 1e-3):
    """The smallest step at which some mode's chain grows (``SamplingBias.stable`` false), Quantity in ps.

    Bisected between 0 and ``high`` x ``dynamics.dt`` on the same box as
    ``sampling_bias``; None when the chain is stable up to ``high`` x (a
    soft fluid under Euler: free diffusion erases the modes every step).
    """
    from dataclasses import replace

    import openmm.unit as u

    def stable(dt):
        return sampling_bias(model, replace(dynamics, timestep=dt * u.picosecond), n_particles).stable

    low, top = 0.0, high * dynamics.dt
    if stable(top):
        return None
    while top - low > tolerance * dynamics.dt:
        middle = 0.5 * (low + top)
        low, top = (middle, top) if stable(middle) else (low, middle)
    return top * u.picosecond
