"""Analysis of kernel-BD runs: plain functions, numpy arrays in, floats or ``Estimate`` out.

=================  ==============================================================
``statistics``     equilibration, block averages, density, compressibility
``transport``      Einstein diffusion, MSD, self-diffusion
``structure``      g(r), S(k), the compressibility from S(k -> 0)
``polymers``       chain observables from mdtraj trajectories (R_ee, R_g, Rouse modes)
``rouse``          the Rouse model's closed forms
=================  ==============================================================

The names of ``statistics``, ``transport`` and ``structure`` are importable
from here (``analysis.block_average``).
"""

from .statistics import (
    AVOGADRO,
    BAR_PER_KJ_MOL_NM3,
    MOLAR_GAS_CONSTANT,
    Estimate,
    block_average,
    compressibility_from_two_pressures,
    compressibility_from_volume_fluctuations,
    detect_equilibration,
    equilibrium_density,
    statistical_inefficiency,
)
from .structure import compressibility_from_structure_factor, radial_distribution, structure_factor
from .transport import einstein_diffusion, mean_squared_displacement, self_diffusion

__all__ = [
    "AVOGADRO",
    "BAR_PER_KJ_MOL_NM3",
    "MOLAR_GAS_CONSTANT",
    "Estimate",
    "block_average",
    "compressibility_from_structure_factor",
    "compressibility_from_two_pressures",
    "compressibility_from_volume_fluctuations",
    "detect_equilibration",
    "einstein_diffusion",
    "equilibrium_density",
    "mean_squared_displacement",
    "radial_distribution",
    "self_diffusion",
    "statistical_inefficiency",
    "structure_factor",
]
