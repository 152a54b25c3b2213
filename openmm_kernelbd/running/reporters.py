"""An OpenMM reporter for the quantities of this model, written to CSV.

Columns: step, time [ps], box volume [nm^3], mass density [kg/m^3], potential
energy per particle [kJ/mol], and the mean and largest kernel density
[nm^-3] (recomputed with ``density.kernel_densities``, the force cannot
expose its own). One line is flushed per report, so a crashed run keeps its
series.
"""

from __future__ import annotations

import numpy as np
import openmm.unit as u

from .. import units
from ..box import state_edges
from ..density import kernel_densities
from ..forces import CW

COLUMNS = (
    "step",
    "time_ps",
    "volume_nm3",
    "density_kg_m3",
    "energy_per_particle_kj_mol",
    "mean_kernel_density_nm3",
    "max_kernel_density_nm3",
)


class KernelStateReporter:
    """Report the state of a kernel-density simulation every ``report_interval`` steps.

    Parameters
    ----------
    file : str or path
        CSV file, overwritten (or continued, with ``append``).
    report_interval : int
    model : KernelBDModel
        Gives the kernel, its range and the mass; Cw is read from the Context,
        so a calibration that changes it live is reported right.
    append : bool
        Continue an existing file (a resumed run, see ``checkpoint.resume``)
        instead of starting a new one with a header.
    """

    def __init__(self, file, report_interval: int, model, append: bool = False):
        if not (isinstance(report_interval, int) and report_interval > 0):
            raise ValueError(f"report_interval must be a positive int, got {report_interval!r}")
        self._interval = report_interval
        self._model = model
        self._out = open(file, "a" if append else "w")
        if not append:
            self._out.write(",".join(COLUMNS) + "\n")

    def describeNextReport(self, simulation):
        steps = self._interval - simulation.currentStep % self._interval
        return {"steps": steps, "periodic": False, "include": ["positions", "energy"]}

    def report(self, simulation, state):
        positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
        box = state_edges(state)
        volume = float(np.prod(box))
        n_particles = len(positions)
        density = units.as_mass_density(n_particles * self._model.fluid.mass / volume).value_in_unit(u.kilogram / u.meter**3)
        energy = state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole) / n_particles
        cw = simulation.context.getParameter(CW)
        n = kernel_densities(positions, box, self._model.kernel, self._model.rc, cw)
        row = (simulation.currentStep, state.getTime().value_in_unit(u.picosecond), volume, density, energy, n.mean(), n.max())
        self._out.write(",".join(repr(float(v)) if i else str(v) for i, v in enumerate(row)) + "\n")
        self._out.flush()

    def close(self):
        self._out.close()

    def __del__(self):
        out = getattr(self, "_out", None)  # absent when __init__ refused its arguments
        if out is not None and not out.closed:
            out.close()
