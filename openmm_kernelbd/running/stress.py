"""An OpenMM reporter for the full pressure tensor, written to CSV and fed to a multiple-tau correlator.

Every ``interval`` steps it computes ``pressure.pressure_tensor`` of the
Simulation's build (EoS, ideal and every term: chain springs, square
gradient, chi, wall and any term with a ``virial``; on every backend, since
it is a numpy recomputation from the positions) and

- writes one row ``step, time_ps, Pxx, Pyy, Pzz, Pxy, Pxz, Pyz`` (pressure
  tensor P = -sigma, kJ/mol/nm^3, as the header says), flushed at once, so a
  killed run keeps every row written;
- feeds the six stress channels of ``analysis.rheology`` to a
  ``MultipleTauCorrelator``, a new one every ``block_samples`` samples,
  so ``stress_relaxation(reporter.correlators, ...)`` gives G(t) with block
  errors without storing the series (``file=None`` writes nothing).

Resuming a killed run: ``running.checkpoint.resume(simulation, checkpoint,
state_csv=the_stress_csv)`` (or ``checkpoint.truncate_csv(the_stress_csv,
step)`` beside another state CSV) cuts the file back to the checkpoint's
step, dropping a row cut short by the kill; then add
``StressReporter(file, interval, append=True)``: the rows continue without
a gap or a repeat. The in-memory
correlators hold only this process's samples; the CSV is the whole record
(``read_stress``), from which ``stress_relaxation`` recomputes G(t).
The reporter reads positions itself, so it adds a ``getState`` per report;
it uses the Context's current Cw.
"""

from __future__ import annotations

import numpy as np
import openmm.unit as u

from ..analysis.rheology import new_correlator, stress_channels
from ..box import state_edges
from ..forces import CW
from ..pressure import pressure_tensor
from ..terms import build_of, require

COLUMNS = ("step", "time_ps", "Pxx_kj_mol_nm3", "Pyy_kj_mol_nm3", "Pzz_kj_mol_nm3",
           "Pxy_kj_mol_nm3", "Pxz_kj_mol_nm3", "Pyz_kj_mol_nm3")
#: Samples per correlator block by default: with the correlator's p = 16, m = 2 this
#: reaches lags of ~1/20 of a block with many products; blocks must outlast the terminal time.
DEFAULT_BLOCK_SAMPLES = 2**15


class StressReporter:
    """Report the pressure tensor every ``interval`` steps (module docstring).

    Parameters
    ----------
    file : str, path or None
        CSV file, overwritten (or continued with ``append``); None writes no file.
    interval : int
        Steps between samples; the correlators' sample time is ``interval`` steps.
    append : bool
        Continue an existing file (a resumed run) without a new header.
    block_samples : int
        Samples fed to each correlator before a new one starts (the blocks of the errors).
    """

    def __init__(self, file, interval: int, *, append: bool = False, block_samples: int = DEFAULT_BLOCK_SAMPLES):
        self._out = None
        if not (isinstance(interval, (int, np.integer)) and not isinstance(interval, bool) and interval > 0):
            raise ValueError(f"interval must be a positive int (steps), got {interval!r}")
        if not (isinstance(block_samples, (int, np.integer)) and block_samples >= 16):
            raise ValueError(f"block_samples must be an int >= 16, got {block_samples!r}")
        self.interval, self.block_samples = int(interval), int(block_samples)
        self.correlators = []
        if file is not None:
            self._out = open(file, "a" if append else "w")
            if not append:
                self._out.write(",".join(COLUMNS) + "\n")
                self._out.flush()
        self._checked = False

    def describeNextReport(self, simulation):
        steps = self.interval - simulation.currentStep % self.interval
        return {"steps": steps, "periodic": False, "include": ["positions"]}

    def report(self, simulation, state):
        build = build_of(simulation)
        if not self._checked:
            require(build.terms, "virial", "StressReporter")
            self._checked = True
        positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
        tensor = pressure_tensor(build, positions, state_edges(state), simulation.context.getParameter(CW))
        components = tensor[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
        if not self.correlators or self.correlators[-1].samples >= self.block_samples:
            self.correlators.append(new_correlator())
        self.correlators[-1].add(stress_channels(components[None])[0])
        if self._out is not None:
            time_ps = state.getTime().value_in_unit(u.picosecond)
            self._out.write(f"{simulation.currentStep},{time_ps!r}," + ",".join(repr(float(v)) for v in components) + "\n")
            self._out.flush()

    def close(self):
        if self._out is not None and not self._out.closed:
            self._out.close()

    def __del__(self):
        self.close()


def read_stress(file):
    """``(steps, times [ps], components [kJ/mol/nm^3] (n, 6: xx yy zz xy xz yz))`` of a StressReporter CSV."""
    with open(file) as handle:
        header = handle.readline().strip().split(",")
    if tuple(header) != COLUMNS:
        raise ValueError(f"{file} is not a StressReporter file: its header is {header}, expected {list(COLUMNS)}")
    data = np.loadtxt(file, delimiter=",", skiprows=1, ndmin=2)
    return data[:, 0].astype(np.int64), data[:, 1], data[:, 2:]
