"""openmm-kernelbd: meshless kernel-based particle-field Brownian dynamics in OpenMM.

The scheme of Sgouros & Theodorou, J. Phys. Chem. B 128, 6907 (2024): each
particle's density is a kernel sum over its neighbours, and an equation of
state turns that density into a free energy. See README.md for the map of the
package and docs/theory.md for the equations.
"""

from .analysis.rheology import stress_relaxation
from .eos import EquationOfState, Helfand, SanchezLacombe
from .fluid import Fluid
from .forces.slip_springs import SlipSpringReporter, SlipSprings, slip_spring_pairs
from .kernels import LUCY, PolynomialKernel, cutoff_from_neighbors, neighbors_from_cutoff
from .model import BrownianDynamics, KernelBDModel, initial_positions
from .spinodal import SpinodalWarning
from .reduced import ReducedUnits
from .running.runner import run
from .running.stress import StressReporter
from .scenes import scene
from .stability import SimulationBlowUp, StabilityGuard, TimestepWarning, critical_timestep

__all__ = [
    "BrownianDynamics",
    "EquationOfState",
    "Fluid",
    "Helfand",
    "KernelBDModel",
    "LUCY",
    "PolynomialKernel",
    "ReducedUnits",
    "SanchezLacombe",
    "SimulationBlowUp",
    "SlipSpringReporter",
    "SlipSprings",
    "SpinodalWarning",
    "StabilityGuard",
    "StressReporter",
    "TimestepWarning",
    "critical_timestep",
    "cutoff_from_neighbors",
    "initial_positions",
    "neighbors_from_cutoff",
    "run",
    "scene",
    "slip_spring_pairs",
    "stress_relaxation",
]

__version__ = "0.1.0"
