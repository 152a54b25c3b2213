"""The chi term's numba pass: E_chi of ``chi.py`` over the shared cell pass (``chi.chi_python_force`` wraps it).

Pass 1 of ``cell_pass`` caches each pair's displacement d = r_i - r_j (as
the square-gradient force does); one more compiled pass over that cache sums
``w(r)`` over the A-B pairs and the forces ``-(w'(r)/r) d``, in fixed-order
per-chunk buffers (the result does not depend on the thread count); the
prefactor ``chi kT Cw / n_r`` multiplies both at the end. Double precision.
Units: nm, kJ/mol, kJ/mol/nm.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import openmm.unit as u

from ..box import state_edges
from ..kernels import PolynomialKernel
from .cell_pass import CellPairPass, horner, jit, sort_into_cells, unsort_forces
from .customgb import CHI, CW


@jit(parallel=True)
def _chi_pass(chunk_first, pair_first, pair_last, pair_j, pair_d, species, w_coefficients, g_coefficients, g_inverse, energies, forces):
    """Per chunk: ``sum w(r)`` over its A-B pairs and ``-sum (w'(r)/r) d`` per particle (sorted order)."""
    for c in numba.prange(chunk_first.shape[0] - 1):
        buffer = forces[c]
        buffer[:, :] = 0.0
        energy = 0.0
        for i in range(chunk_first[c], chunk_first[c + 1]):
            si = species[i]
            fx = 0.0
            fy = 0.0
            fz = 0.0
            for p in range(pair_first[i], pair_last[i]):
                j = pair_j[c, p]
                if species[j] == si:
                    continue
                dx, dy, dz = pair_d[c, p, 0], pair_d[c, p, 1], pair_d[c, p, 2]
                r = math.sqrt(dx * dx + dy * dy + dz * dz)
                energy += horner(w_coefficients, r)
                g = horner(g_coefficients, r)
                if g_inverse != 0.0 and r > 0.0:
                    g += g_inverse / r
                fx -= g * dx
                fy -= g * dy
                fz -= g * dz
                buffer[j, 0] += g * dx
                buffer[j, 1] += g * dy
                buffer[j, 2] += g * dz
            buffer[i, 0] += fx
            buffer[i, 1] += fy
            buffer[i, 2] += fz
        energies[c] = energy


class ChiComputation(CellPairPass):
    """The PythonForce computation of E_chi: a State in, (energy [kJ/mol], forces [kJ/mol/nm]) out.

    ``species`` holds a 0/1 label per particle, ``prefactor`` is kT/n_r
    [kJ/mol nm^3] (``chi.chi_prefactor``); chi and Cw are read from the
    State's global parameters on every call.
    """

    def __init__(self, kernel: PolynomialKernel, cutoff: float, species, prefactor: float, threads: int | None = None):
        super().__init__(kernel, cutoff, threads)
        self.species = np.ascontiguousarray(species, dtype=np.int64)
        self.prefactor = float(prefactor)

    def __getstate__(self):  # OpenMM pickles the computation: the settings, not the buffers
        return {"kernel": self.kernel, "cutoff": self.cutoff, "species": self.species, "prefactor": self.prefactor, "threads": self.threads}

    def __setstate__(self, state):
        self.__init__(**state)

    def __call__(self, state):
        positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
        parameters = state.getParameters()
        return self.energy_and_forces(positions, state_edges(state), parameters[CHI], parameters[CW])

    def energy_and_forces(self, positions, box_lengths, chi: float, cw: float):
        """E_chi [kJ/mol] and its forces (N, 3) [kJ/mol/nm] of positions [nm] in an orthorhombic box [nm]."""
        positions, box = self._inputs(positions, box_lengths)
        if positions.shape != (len(self.species), 3):
            raise ValueError(f"positions must be an ({len(self.species)}, 3) array, got shape {positions.shape}")
        if not np.isfinite(positions).all():
            return math.nan, np.full(positions.shape, math.nan)
        n_cells = self._cells(box)
        with self._numba_threads():
            xs, ys, zs, order, cell_start = sort_into_cells(positions, box, n_cells)
            # Pass 1 with g = 1: the cache holds each pair's d = r_i - r_j.
            _, chunk_first, pair_first, pair_last = self._pair_pass((xs, ys, zs), cell_start, box, n_cells, (1.0,), 0.0)
            energies = np.zeros(self._n_chunks)
            forces = np.empty((self._n_chunks, len(positions), 3))
            _chi_pass(chunk_first, pair_first, pair_last, self._pair_j, self._pair_v, self.species[order],
                      self._w, self._g, self._g_inverse, energies, forces)
            forces = unsort_forces(forces, order)
        scale = chi * self.prefactor * cw
        return scale * float(energies.sum()), scale * forces
