"""Running a Simulation: the guarded run loop, checkpoints that resume, reporters.

==============  ===============================================================
``runner``      ``run(simulation, steps, guard)``: steps, checkpoints, guard
``checkpoint``  save, verify and resume checkpoints with their outputs
``reporters``   ``KernelStateReporter`` (CSV of the state, kernel density)
==============  ===============================================================
"""

from .runner import run

__all__ = ["run"]
