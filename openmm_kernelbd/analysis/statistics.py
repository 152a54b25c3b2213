"""Statistics of kernel-BD series: equilibration, block averages, density and compressibility.

Plain functions in the style of ``mdtraj.compute_*``: numpy arrays in, floats, arrays or
:class:`Estimate` (value and standard error) out. Everything here uses OpenMM's unit
system as plain floats:

=================  ==================
length             nm
time               ps
energy             kJ/mol
temperature        K
number density     nm^-3
pressure           kJ/mol/nm^3   (times :data:`BAR_PER_KJ_MOL_NM3` gives bar)
compressibility    nm^3 mol/kJ   (divided by :data:`BAR_PER_KJ_MOL_NM3` gives 1/bar)
diffusion          nm^2/ps
friction           amu/ps        (OpenMM's mass * gamma)
=================  ==================

The measurements follow docs/theory.md section 11: equilibrium density, compressibility
from two pressures, from NPT volume fluctuations or from the structure factor S(k -> 0),
self-diffusion from the MSD of unwrapped positions, and g(r). (The NVT pressure slope,
which runs simulations, is ``measure.nvt_pressure_slope``.)
"""

from dataclasses import dataclass
import math
import warnings

import numpy as np
from openmm.unit import AVOGADRO_CONSTANT_NA, bar, mole

from ..units import R_KJ, as_pressure

__all__ = [
    "AVOGADRO",
    "BAR_PER_KJ_MOL_NM3",
    "MOLAR_GAS_CONSTANT",
    "Estimate",
    "block_average",
    "compressibility_from_two_pressures",
    "compressibility_from_volume_fluctuations",
    "detect_equilibration",
    "equilibrium_density",
    "statistical_inefficiency",
]

# The physical constants are those of units.py (OpenMM's), re-exported under these names.
MOLAR_GAS_CONSTANT = R_KJ
"""R = N_A k_B in kJ/(mol K) (``units.R_KJ``). ``R*T`` is k_B T in kJ/mol."""

AVOGADRO = AVOGADRO_CONSTANT_NA.value_in_unit(mole**-1)
"""N_A in 1/mol (OpenMM's ``unit.AVOGADRO_CONSTANT_NA``)."""

BAR_PER_KJ_MOL_NM3 = as_pressure(1.0).value_in_unit(bar)
"""1 kJ/mol/nm^3 in bar (= 16.6053906717...): ``P_bar = P * BAR_PER_KJ_MOL_NM3``."""

MIN_SERIES_LENGTH = 10
"""Fewest samples a time series may have; below it no correlation time can be estimated."""

MIN_BLOCKS = 4
"""Fewest blocks in a block average; the error of the error is 1/sqrt(2 (n_blocks - 1))."""

BLOCK_LENGTH_PER_INEFFICIENCY = 4.0
"""Default block length in units of the statistical inefficiency g. For an AR(1) series
the variance of a block mean of length c*g falls short of its long-block limit by
(1 - exp(-2c))/(2c): 25 % at c = 2, 12 % at c = 4 (6 % in the error bar)."""

N_EQUILIBRATION_CANDIDATES = 50
"""Candidate starting points tried by :func:`detect_equilibration` (coarse grid)."""





@dataclass(frozen=True)
class Estimate:
    """A measured value and its standard error, in the units of the quantity measured.

    Parameters
    ----------
    value : float
        Best estimate.
    error : float
        One standard error (>= 0), same units as ``value``.
    """

    value: float
    error: float

    def __post_init__(self):
        object.__setattr__(self, "value", float(self.value))
        object.__setattr__(self, "error", float(self.error))
        if not self.error >= 0.0:
            raise ValueError(f"Estimate error must be a non-negative number, got {self.error}")

    def ratio_to(self, reference):
        """Return ``Estimate(value/reference, error/|reference|)``.

        Parameters
        ----------
        reference : float
            Exact reference value (e.g. the EoS density n_eos or Einstein's D), same units
            as ``value``; its own uncertainty is taken as zero.
        """
        reference = float(reference)
        if reference == 0.0 or not math.isfinite(reference):
            raise ValueError(f"reference must be finite and non-zero, got {reference}")
        return Estimate(self.value / reference, self.error / abs(reference))

    def __str__(self):
        """Value and error rounded to two significant digits of the error, e.g.
        ``1.0234 ± 0.0012`` or ``(1.2346 ± 0.0056)e+05``."""
        if not (self.error > 0.0 and math.isfinite(self.error) and math.isfinite(self.value)):
            return f"{self.value:.6g} ± {self.error:.2g}"
        error_exponent = math.floor(math.log10(self.error))
        decimals = 1 - error_exponent
        if 0 <= decimals <= 6:
            return f"{self.value:.{decimals}f} ± {self.error:.{decimals}f}"
        if self.value != 0.0:
            exponent = math.floor(math.log10(abs(self.value)))
        else:
            exponent = error_exponent
        digits = max(0, exponent - error_exponent + 1)
        scale = 10.0**exponent
        mantissas = f"{self.value / scale:.{digits}f} ± {self.error / scale:.{digits}f}"
        return f"({mantissas})e{exponent:+03d}"


# ----------------------------------------------------------------------------------------
# Time series
# ----------------------------------------------------------------------------------------


def _as_series(series, name="series"):
    """Return ``series`` as a 1D float64 array of finite values with enough samples."""
    x = np.asarray(series, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {x.shape}")
    if x.size < MIN_SERIES_LENGTH:
        raise ValueError(
            f"{name} is too short: {x.size} samples, need at least {MIN_SERIES_LENGTH}"
        )
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return x


def _autocorrelation(x):
    """Normalized autocorrelation C(t) = <dx_i dx_(i+t)>_(N-t pairs) / var(x), t = 0..N-1.

    Returns None when the series is constant (var = 0).
    """
    n = x.size
    dx = x - x.mean()
    variance = np.dot(dx, dx) / n
    if variance == 0.0:
        return None
    spectrum = np.fft.rfft(dx, n=2 * n)
    lagged_sums = np.fft.irfft(spectrum * np.conj(spectrum), n=2 * n)[:n]
    return lagged_sums / (n - np.arange(n)) / variance


def statistical_inefficiency(series):
    """Statistical inefficiency g of a time series (integrated autocorrelation time).

    ``g = 1 + 2 * sum_{t=1}^{N-1} (1 - t/N) C(t)``, with C the normalized autocorrelation
    function, the sum stopped at the first t where C(t) <= 0; g >= 1. A series of N samples
    holds about N/g uncorrelated ones. For an AR(1) process with coefficient phi,
    g = (1 + phi)/(1 - phi).

    Parameters
    ----------
    series : array_like, shape (N,)
        Samples at equal intervals, any units; N >= ``MIN_SERIES_LENGTH``.

    Returns
    -------
    g : float
        Statistical inefficiency in units of the sampling interval (1.0 for a constant
        series).
    """
    x = _as_series(series)
    c = _autocorrelation(x)
    if c is None:
        return 1.0
    n = x.size
    non_positive = np.flatnonzero(c[1:] <= 0.0)
    stop = non_positive[0] + 1 if non_positive.size else n  # first lag with C <= 0
    t = np.arange(1, stop)
    g = 1.0 + 2.0 * np.sum((1.0 - t / n) * c[1:stop])
    return max(1.0, float(g))


def detect_equilibration(series):
    """Index where the equilibrated part of a time series starts (Chodera, JCTC 2016).

    Picks the start t0 that maximizes the number of effectively uncorrelated samples
    ``N_eff(t0) = (N - t0) / g(t0)``, where g(t0) is :func:`statistical_inefficiency` of
    ``series[t0:]``. Candidates are ``N_EQUILIBRATION_CANDIDATES`` evenly spaced indices in
    the first half of the series, so t0 <= N/2 and its resolution is about N/100.

    Parameters
    ----------
    series : array_like, shape (N,)
        Samples at equal intervals, any units; N >= 2 * ``MIN_SERIES_LENGTH``.

    Returns
    -------
    t0 : int
        Index of the first sample to keep.
    """
    x = _as_series(series)
    if x.size < 2 * MIN_SERIES_LENGTH:
        raise ValueError(
            f"series is too short to detect equilibration: {x.size} samples, "
            f"need at least {2 * MIN_SERIES_LENGTH}"
        )
    candidates = np.unique(np.linspace(0, x.size // 2, N_EQUILIBRATION_CANDIDATES).astype(int))
    n_eff = [(x.size - t0) / statistical_inefficiency(x[t0:]) for t0 in candidates]
    return int(candidates[int(np.argmax(n_eff))])


def _default_block_length(g, n, stacklevel):
    """Block length for n samples of inefficiency g (see :func:`block_average`); the
    warning is attributed ``stacklevel`` frames up."""
    length = max(1, math.ceil(BLOCK_LENGTH_PER_INEFFICIENCY * g))
    if n // length < MIN_BLOCKS:
        warnings.warn(
            f"series of {n} samples with statistical inefficiency {g:.1f} is too short for "
            f"{MIN_BLOCKS} blocks of {length} samples; using {MIN_BLOCKS} shorter blocks, "
            "so the error bar is likely underestimated. Run longer.",
            stacklevel=stacklevel,
        )
        length = n // MIN_BLOCKS
    return length


def _blocks(x, n_blocks):
    """Reshape x into (n_blocks, length), dropping the remainder from the start."""
    if n_blocks is None:
        length = _default_block_length(statistical_inefficiency(x), x.size, stacklevel=4)
        n_blocks = x.size // length
    else:
        n_blocks = int(n_blocks)
        if n_blocks < 2:
            raise ValueError(f"n_blocks must be at least 2, got {n_blocks}")
        if n_blocks > x.size:
            raise ValueError(f"n_blocks ({n_blocks}) exceeds the number of samples ({x.size})")
        length = x.size // n_blocks
    return x[x.size - n_blocks * length :].reshape(n_blocks, length)


def block_average(series, n_blocks=None):
    """Mean of a correlated time series and its standard error by block averaging.

    The series is cut into ``n_blocks`` consecutive blocks of equal length L (the
    ``N mod n_blocks`` leftover samples are dropped from the start, the least equilibrated
    end); with block means m_b,

        value = mean(m_b),    error = std(m_b, ddof=1) / sqrt(n_blocks).

    With ``n_blocks=None`` the block length is ``L = ceil(4 g)`` with g from
    :func:`statistical_inefficiency` (``BLOCK_LENGTH_PER_INEFFICIENCY``), so that block
    means are nearly independent; if that leaves fewer than ``MIN_BLOCKS`` blocks, 4 shorter
    blocks are used and a warning says the error is probably too small.

    Parameters
    ----------
    series : array_like, shape (N,)
        Samples at equal intervals, any units; N >= ``MIN_SERIES_LENGTH``.
    n_blocks : int, optional
        Number of blocks (>= 2); chosen from g when omitted.

    Returns
    -------
    Estimate
        Mean and its standard error, in the units of ``series``.
    """
    x = _as_series(series)
    block_means = _blocks(x, n_blocks).mean(axis=1)
    error = block_means.std(ddof=1) / math.sqrt(block_means.size)
    return Estimate(block_means.mean(), error)


def _equilibrated(x, equilibration_start):
    """Return x from its equilibration start (detected when ``equilibration_start`` is None)."""
    if equilibration_start is None:
        equilibration_start = detect_equilibration(x)
    equilibration_start = int(equilibration_start)
    if not 0 <= equilibration_start <= x.size - MIN_SERIES_LENGTH:
        raise ValueError(
            f"equilibration_start must be in [0, {x.size - MIN_SERIES_LENGTH}] to leave "
            f"{MIN_SERIES_LENGTH} samples, got {equilibration_start}"
        )
    return x[equilibration_start:]


# ----------------------------------------------------------------------------------------
# Density and compressibility
# ----------------------------------------------------------------------------------------


def equilibrium_density(number_density_series, *, equilibration_start=None):
    """Equilibrium number density: equilibration cut, then :func:`block_average`.

    Parameters
    ----------
    number_density_series : array_like, shape (N,)
        Number density N_particles/V of each frame, nm^-3 (e.g. from an NPT run with a
        MonteCarloBarostat).
    equilibration_start : int, optional
        Index of the first sample to keep; found by :func:`detect_equilibration` when
        omitted (pass 0 to keep everything).

    Returns
    -------
    Estimate
        <n> and its standard error, nm^-3. ``.ratio_to(n_eos)`` gives n_sim/n_eos (Fig 3).
    """
    n = _as_series(number_density_series, "number_density_series")
    if np.any(n <= 0.0):
        raise ValueError("number densities must be positive")
    return block_average(_equilibrated(n, equilibration_start))


def compressibility_from_volume_fluctuations(
    volumes_nm3, temperature_K, *, equilibration_start=None, n_blocks=None
):
    """Isothermal compressibility from NPT volume fluctuations.

    ``kappa = var(V) / (k_B T <V>)`` with k_B T = R T in kJ/mol (R =
    :data:`MOLAR_GAS_CONSTANT`), after the equilibration cut. The error is a block
    jackknife: the series is cut into blocks (block length ``ceil(4 g)``, g the larger
    statistical inefficiency of V and of (V - <V>)^2, as in :func:`block_average`), kappa is
    recomputed leaving out each block in turn, and
    ``error = sqrt((B - 1)/B * sum_b (kappa_(-b) - mean kappa_(-b))^2)``.

    Parameters
    ----------
    volumes_nm3 : array_like, shape (N,)
        Box volume of each frame, nm^3.
    temperature_K : float
        Temperature, K.
    equilibration_start : int, optional
        Index of the first sample to keep; found by :func:`detect_equilibration` on the
        volumes when omitted (pass 0 to keep everything).
    n_blocks : int, optional
        Number of jackknife blocks (>= 2); chosen from g when omitted.

    Returns
    -------
    Estimate
        kappa and its standard error, nm^3 mol/kJ (``/ BAR_PER_KJ_MOL_NM3`` gives 1/bar).
    """
    v = _as_series(volumes_nm3, "volumes_nm3")
    if np.any(v <= 0.0):
        raise ValueError("volumes must be positive")
    kT = _thermal_energy(temperature_K)
    v = _equilibrated(v, equilibration_start)
    kappa = v.var(ddof=1) / (kT * v.mean())

    if n_blocks is None:
        g = max(statistical_inefficiency(v), statistical_inefficiency((v - v.mean()) ** 2))
        n_blocks = v.size // _default_block_length(g, v.size, stacklevel=3)
    blocks = _blocks(v, n_blocks)
    count = blocks.size - blocks.shape[1]  # samples left when one block is removed
    total = blocks.sum() - blocks.sum(axis=1)
    total_sq = np.sum(blocks**2) - np.sum(blocks**2, axis=1)
    mean = total / count
    var = (total_sq - count * mean**2) / (count - 1)
    kappa_loo = var / (kT * mean)
    b = kappa_loo.size
    error = math.sqrt((b - 1) / b * np.sum((kappa_loo - kappa_loo.mean()) ** 2))
    return Estimate(kappa, error)


def compressibility_from_two_pressures(density1, density2, pressure1, pressure2):
    """Isothermal compressibility by finite difference between two NPT runs (Fig 4).

    ``kappa = (ln n2 - ln n1) / (P2 - P1)``, with the density errors propagated to first
    order as independent: ``error = sqrt((e1/n1)^2 + (e2/n2)^2) / |P2 - P1|``.

    Parameters
    ----------
    density1, density2 : Estimate
        Equilibrium number densities at the two pressures, nm^-3 (any common unit works).
    pressure1, pressure2 : float
        The two pressures, kJ/mol/nm^3 (bar / ``BAR_PER_KJ_MOL_NM3``).

    Returns
    -------
    Estimate
        kappa and its standard error, nm^3 mol/kJ (1/(pressure unit) in general).
    """
    for name, density in (("density1", density1), ("density2", density2)):
        if not isinstance(density, Estimate):
            raise TypeError(f"{name} must be an Estimate, got {type(density).__name__}")
        if not density.value > 0.0:
            raise ValueError(f"{name} must be positive, got {density.value}")
    dp = float(pressure2) - float(pressure1)
    if dp == 0.0 or not math.isfinite(dp):
        raise ValueError(f"pressure1 and pressure2 must differ, got {pressure1} and {pressure2}")
    kappa = (math.log(density2.value) - math.log(density1.value)) / dp
    relative1 = density1.error / density1.value
    relative2 = density2.error / density2.value
    return Estimate(kappa, math.hypot(relative1, relative2) / abs(dp))


def _thermal_energy(temperature_K):
    """k_B T in kJ/mol for a temperature in K."""
    temperature = float(temperature_K)
    if not (temperature > 0.0 and math.isfinite(temperature)):
        raise ValueError(f"temperature_K must be positive, got {temperature_K}")
    return MOLAR_GAS_CONSTANT * temperature


