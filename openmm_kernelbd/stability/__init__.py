"""Stability of the explicit schemes: estimates, the onset signal, the sampling bias, the run-time guard.

==============  ===============================================================
``estimate``    the linear-stability bound ``critical_timestep`` (pure)
``onset``       the stiff-band density-mode signal of an instability (pure)
``bias``        what a stable but large step costs in sampling (pure)
``guard``       ``StabilityGuard``: stops a run at the onset, names the cause
==============  ===============================================================

Nothing here runs a simulation by itself; the bisection that measures the
critical step is a workflow (``workflows.critical_step``).
"""

from .estimate import TimestepWarning, critical_timestep, kernel_stiffness, warn_near_critical
from .guard import SimulationBlowUp, StabilityGuard

__all__ = ["SimulationBlowUp", "StabilityGuard", "TimestepWarning", "critical_timestep", "kernel_stiffness", "warn_near_critical"]
