"""The onset of the explicit-step instability, read from the stiffest density modes.

Pure functions of positions, box and kernel (no runs); ``StabilityGuard`` uses them.

Why the stiff modes. The force on a density mode of wave vector k is
proportional to ``k^2 w^(k)^2`` times the EoS stiffness (docs/theory.md section 8),
largest at ``q* = k* rc`` (3.35 for Lucy) whatever the EoS; a square-gradient
term multiplies it by ``1 + (kappa/kappa*) q^2`` and moves the peak up to
q rc ~ 4.5. Both peaks follow from the kernel alone: ``stiff_band`` spans them.
The drift maps such a mode ``rho_k -> (1 - x) rho_k`` with ``x = dt K(k)/zeta``,
and overshoots once ``x > 2``: a period-2 oscillation.

The signal: the structure factor ``S(k) = |rho_k|^2 / N`` on that band, in
box-scaled coordinates (``k = 2 pi m / L`` with integer m; a barostat move
changes nothing). Linear response of a mode of Euler's chain, with the
free-diffusion factor ``e^{-c}``, ``c = k^2 kT dt/zeta`` (exact under Euler),
gives the stationary value

    S = (1 - e^{-2c}) / (1 - e^{-2c} (1 - x)^2),

which is below 1 (the ideal gas) exactly when ``0 < x < 2``, whatever c: a
fluid whose stiff modes are more structured than an ideal gas is one whose
step overshoots. Leimkuhler-Matthews samples a harmonic mode exactly
(``S = S_eq < 1``) up to the same x = 2. Past it the modes grow and saturate in
clumps at ``S`` of 1.5 to 32 (docs/critical_timestep/signals.md); a large c
(a soft fluid, kt_r >~ 0.15, where one step diffuses a particle across the kernel)
decorrelates the modes every step and holds S near 1: no blow-up, in theory or
in the runs.

The test (``overshoot_threshold``): under "S <= 1", the sum of ``|rho_k|^2/N``
over M independent Gaussian modes is at most Gamma(M, 1) distributed, so the
band's pooled sum is compared with Gamma's upper quantile at a chosen
false-alarm probability; the band is split in ``BAND_BINS`` bins of |k|,
each tested, so a shifted peak (a user's force, the SG term) is not diluted
by the modes around it.

Far past the onset (several times the estimate, a stiff fluid) each step
scrambles the stiff modes and S falls back to about 1; there the drift read
from the forces, with the exact diffusion factor, still says the chain grows:
``drift_amplification`` above ``DEEP_AMPLIFICATION`` is the guard's second test.

Two other readings are kept for comparison (docs/critical_timestep/README.md, "Which signal"):
``amplification`` (the lag-1 regression of the modes between consecutive
steps, ``-> e^{-c}(1 - x)`` for Euler and ``1 - x/2`` for LM below the onset)
and ``force_stiffness`` (x read from the forces of one state).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.special import gammainccinv

from ..kernels import PolynomialKernel, transform_grid

#: The band spans the wave numbers where the EoS stiffness q^2 w^(q)^2, or the
#: square-gradient one q^4 w^(q)^2, is at least this fraction of its maximum
#: (for Lucy: q rc = k rc from 2.32 to 5.57).
BAND_FRACTION = 0.8

#: ``drift_amplification`` above this (a mode's linear chain growing by half per
#: step) is the guard's test far past the onset. Measured: at most 0.65 below
#: and just past the onset, 2.5-5 from 2x the estimate on, about 0 for a soft fluid
#: at any step (docs/critical_timestep/far.md).
DEEP_AMPLIFICATION = 1.5

#: Bins of |k| the band is split into, each tested on its own.
BAND_BINS = 3

#: Fewest wave vectors (one of each +-pair) per bin: in a small box a bin is
#: widened to the nearest ones (towards its centre) so its sum has this many.
MIN_MODES = 8


def stiffest_wavenumber(kernel: PolynomialKernel) -> float:
    """``q* = argmax_q q^2 w^(q)^2`` (3.35 for Lucy), in units of 1/rc."""
    q, w = transform_grid(kernel)
    return float(q[np.argmax(q**2 * w**2)])


@lru_cache(maxsize=None)
def stiff_band(kernel: PolynomialKernel, fraction: float = BAND_FRACTION) -> tuple[float, float]:
    """``(q_low, q_high)`` [1/rc]: where q^2 w^2 or q^4 w^2 is >= ``fraction`` of its maximum."""
    q, w = transform_grid(kernel)
    eos, sg = q**2 * w**2, q**4 * w**2
    # only the main lobe: stop at the first zero of w^
    lobe = q < q[np.argmax(w <= 0)] if np.any(w <= 0) else np.ones_like(q, dtype=bool)
    inside = lobe & ((eos >= fraction * eos[lobe].max()) | (sg >= fraction * sg[lobe].max()))
    return float(q[inside].min()), float(q[inside].max())


def band_wavevectors(box_lengths, kernel: PolynomialKernel, cutoff: float, *, bins: int = BAND_BINS,
                     min_modes: int = MIN_MODES) -> list[np.ndarray]:
    """Integer vectors m (one of each +-pair) with ``q = |2 pi m / L| rc`` in each bin of the stiff band.

    ``box_lengths`` [nm] (orthorhombic) and ``cutoff`` rc [nm]. The band
    ``stiff_band(kernel)`` is cut into ``bins`` equal bins of q; a bin that
    holds fewer than ``min_modes`` vectors takes the ``min_modes`` nearest its
    centre instead.
    """
    box = np.asarray(box_lengths, dtype=float).reshape(3)
    q_low, q_high = stiff_band(kernel)
    reach = np.ceil(1.2 * q_high * box / (2.0 * math.pi * cutoff)).astype(int)
    axes = [np.arange(-r, r + 1) for r in reach]
    m = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    first = np.where(m[:, 0] != 0, m[:, 0], np.where(m[:, 1] != 0, m[:, 1], m[:, 2]))
    m = m[first > 0]  # one of each +-pair: rho_{-k} is the conjugate of rho_k
    q = np.linalg.norm(2.0 * math.pi * m / box, axis=1) * cutoff
    edges = np.linspace(q_low, q_high, bins + 1)
    chosen = []
    for low, high in zip(edges[:-1], edges[1:]):
        inside = (q >= low) & (q < high)
        if inside.sum() >= min_modes:
            chosen.append(m[inside])
        else:
            chosen.append(m[np.argsort(np.abs(q - 0.5 * (low + high)), kind="stable")[:min_modes]])
    return chosen


def density_modes(positions, box_lengths, wavevectors) -> np.ndarray:
    """``rho_m = sum_j exp(2 pi i m . x_j / L)`` for each integer vector m, complex (M,).

    Box-scaled coordinates: the modes of a configuration and of its affine
    rescaling (a barostat move) are equal; unwrapped positions give the same.
    """
    scaled = np.asarray(positions, dtype=float) / np.asarray(box_lengths, dtype=float).reshape(3)
    phase = 2.0 * math.pi * (scaled @ np.asarray(wavevectors, dtype=float).T)
    return np.exp(1j * phase).sum(axis=0)


def band_power(positions, box_lengths, kernel: PolynomialKernel, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
    """Per bin of the stiff band: ``(sum over its modes of |rho_k|^2 / N, number of modes)``.

    The bin's mean structure factor is the first over the second.
    """
    positions = np.asarray(positions, dtype=float)
    bins = band_wavevectors(box_lengths, kernel, cutoff)
    power = np.array([np.sum(np.abs(density_modes(positions, box_lengths, m)) ** 2) for m in bins]) / len(positions)
    return power, np.array([len(m) for m in bins])


def drift_amplification(positions, forces, box_lengths, kernel: PolynomialKernel, cutoff: float,
                        dt_over_zeta: float, kT: float) -> np.ndarray:
    """Per bin of the stiff band: the linear chain's growth per step, ``e^{-c} |1 - x_F|``.

    ``x_F`` is the drift's own reading of ``x = dt K/zeta`` on the bin's modes
    (``force_stiffness``: every force in the System, no EoS assumed) and
    ``c = <k^2> kT dt/zeta`` the bin's exact free-diffusion factor. Above 1 the
    modes grow; far past the onset (several times the estimate) the stiff
    modes are scrambled every step and S falls back to ~1, but this reading
    stays at 2.5-5 (docs/critical_timestep/far.md). ``positions`` [nm],
    ``forces`` [kJ/mol/nm], ``dt_over_zeta`` [nm^2 mol/kJ], ``kT`` [kJ/mol].
    """
    box = np.asarray(box_lengths, dtype=float).reshape(3)
    out = []
    for m in band_wavevectors(box, kernel, cutoff):
        k = 2.0 * math.pi * np.asarray(m, dtype=float) / box
        c = float(np.mean(np.sum(k**2, axis=1))) * kT * dt_over_zeta
        x = force_stiffness(positions, forces, box, m, dt_over_zeta)
        out.append(math.exp(-c) * abs(1.0 - x))
    return np.array(out)


def overshoot_threshold(n_modes: int, false_alarm: float) -> float:
    """The sum of ``n_modes`` values of ``|rho_k|^2/N`` that modes with S <= 1 exceed
    with probability ``false_alarm``: the upper quantile of Gamma(n_modes, 1).

    Each independent complex Gaussian mode with S = 1 contributes an
    exponential variable of mean 1; a stiffer mode (S < 1) contributes less.
    """
    if not n_modes >= 1:
        raise ValueError(f"the test needs at least one mode, got {n_modes!r}")
    if not 0.0 < false_alarm < 1.0:
        raise ValueError(f"the false-alarm probability must lie in (0, 1), got {false_alarm!r}")
    return float(gammainccinv(n_modes, false_alarm))


# -- candidate signals kept for comparison (docs/critical_timestep/README.md) --------


def amplification(modes) -> float:
    """Lag-1 regression ``a_hat = Re sum rho(n+1) conj rho(n) / sum |rho(n)|^2``.

    ``modes`` is a sequence of at least two arrays from ``density_modes``, one
    step apart. For Euler's AR(1) modes it estimates ``e^{-c} (1 - x)``; for
    Leimkuhler-Matthews, whose noise ``R_n + R_{n+1}`` is shared by consecutive
    steps, a harmonic mode gives ``1 - x/2`` (``tests/test_onset.py``).
    """
    modes = [np.asarray(r) for r in modes]
    if len(modes) < 2:
        raise ValueError("the lag-1 regression needs the modes of at least two consecutive steps")
    cross = sum(float(np.sum((later * np.conj(earlier)).real)) for earlier, later in zip(modes[:-1], modes[1:]))
    return cross / sum(float(np.sum(np.abs(earlier) ** 2)) for earlier in modes[:-1])


def force_stiffness(positions, forces, box_lengths, wavevectors, dt_over_zeta: float) -> float:
    """The drift's own reading of ``x = dt K/zeta`` on some modes, from one state.

    ``x_F = -(dt/zeta) Re sum conj(rho_k) sum_j i k.F_j exp(i k.x_j) / sum |rho_k|^2``:
    the drift moves mode k by ``-x rho_k`` in linear response; in Boltzmann
    equilibrium it equals ``c (1/S(k) - 1)`` exactly (integration by parts).
    ``positions`` [nm], ``forces`` [kJ/mol/nm], ``dt_over_zeta`` [nm^2 mol/kJ].
    """
    box = np.asarray(box_lengths, dtype=float).reshape(3)
    k = 2.0 * math.pi * np.asarray(wavevectors, dtype=float) / box
    phase = np.exp(1j * (np.asarray(positions, dtype=float) @ k.T))  # (N, M)
    rho = phase.sum(axis=0)
    drift = 1j * np.einsum("nd,md,nm->m", np.asarray(forces, dtype=float), k, phase)
    return float(-dt_over_zeta * np.sum((np.conj(rho) * drift).real) / np.sum(np.abs(rho) ** 2))
