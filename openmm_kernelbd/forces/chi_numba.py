"""The chi term's numba pass: E_chi of ``chi.py`` over the shared cell pass (``chi.chi_python_force`` wraps it).

Pass 1 of ``cell_pass`` caches each pair's displacement d = r_i - r_j and
w'(r)/r; one more compiled pass over that cache sums ``w(r)`` over the A-B
pairs, the forces ``-(w'(r)/r) d`` and the virial ``sum d_a F_b``
(``last_virial`` [kJ/mol]), in fixed-order per-chunk buffers (the result does
not depend on the thread count); the prefactor ``chi kT Cw / n_r`` multiplies
them at the end. Double precision.
Units: nm, kJ/mol, kJ/mol/nm.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..kernels import PolynomialKernel
from .cell_pass import CellPairPass, all_finite, horner, jit, run_chunks, sort_into_cells, unsort_forces
from .customgb import CHI, CW


@jit()
def _chi_chunk(c, chunk_first, pair_first, pair_last, pair_j, pair_v, species, w_coefficients, energies, forces, virials):
    """For chunk c: ``sum w(r)`` over its A-B pairs, ``-sum (w'(r)/r) d`` per particle (sorted order)
    and ``sum d_a F_b`` with F = -(w'(r)/r) d (all before the prefactor)."""
    buffer = forces[c]
    buffer[:, :] = 0.0
    cj, cv = pair_j[c], pair_v[c]
    energy = 0.0
    wxx = 0.0
    wyy = 0.0
    wzz = 0.0
    wxy = 0.0
    wxz = 0.0
    wyz = 0.0
    for i in range(chunk_first[c], chunk_first[c + 1]):
        si = species[i]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for p in range(pair_first[i], pair_last[i]):
            j = cj[p]
            if species[j] == si:
                continue
            dx, dy, dz = cv[p, 0], cv[p, 1], cv[p, 2]
            energy += horner(w_coefficients, math.sqrt(dx * dx + dy * dy + dz * dz))
            g = cv[p, 3]
            px = -g * dx
            py = -g * dy
            pz = -g * dz
            fx += px
            fy += py
            fz += pz
            buffer[j, 0] -= px
            buffer[j, 1] -= py
            buffer[j, 2] -= pz
            wxx += dx * px
            wyy += dy * py
            wzz += dz * pz
            wxy += dx * py
            wxz += dx * pz
            wyz += dy * pz
        buffer[i, 0] += fx
        buffer[i, 1] += fy
        buffer[i, 2] += fz
    energies[c] = energy
    virials[c, 0, 0], virials[c, 1, 1], virials[c, 2, 2] = wxx, wyy, wzz
    virials[c, 0, 1], virials[c, 0, 2], virials[c, 1, 2] = wxy, wxz, wyz
    virials[c, 1, 0], virials[c, 2, 0], virials[c, 2, 1] = wxy, wxz, wyz


@jit(parallel=True)
def _chi_pass(chunk_first, pair_first, pair_last, pair_j, pair_v, species, w_coefficients, energies, forces, virials):
    """``_chi_chunk`` for every chunk, in parallel."""
    for c in numba.prange(chunk_first.shape[0] - 1):
        _chi_chunk(c, chunk_first, pair_first, pair_last, pair_j, pair_v, species, w_coefficients, energies, forces, virials)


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

    def _settings(self):
        return {"kernel": self.kernel, "cutoff": self.cutoff, "species": self.species, "prefactor": self.prefactor, "threads": self.threads}

    def __call__(self, state):
        positions, edges = self._read(state)
        parameters = state.getParameters()
        result = self.energy_and_forces(positions, edges, parameters[CHI], parameters[CW])
        self._remember(state, positions, edges, parameters)
        return result

    def energy_and_forces(self, positions, box_lengths, chi: float, cw: float):
        """E_chi [kJ/mol] and its forces (N, 3) [kJ/mol/nm] of positions [nm] in an orthorhombic box [nm]."""
        positions, box = self._inputs(positions, box_lengths)
        if positions.shape != (len(self.species), 3):
            raise ValueError(f"positions must be an ({len(self.species)}, 3) array, got shape {positions.shape}")
        if not all_finite(positions):
            self.last_virial = np.full((3, 3), math.nan)
            return math.nan, np.full(positions.shape, math.nan)
        n_cells = self._cells(box)
        with self._numba_threads():
            xs, ys, zs, order, cell_start = sort_into_cells(positions, box, n_cells)
            _, chunk_first, pair_first, pair_last = self._pair_pass((xs, ys, zs), cell_start, box, n_cells)
            energies = np.zeros(self._n_chunks)
            forces = np.empty((self._n_chunks, len(positions), 3))
            virials = np.empty((self._n_chunks, 3, 3))
            run_chunks(_chi_pass, _chi_chunk, self._n_chunks, chunk_first, pair_first, pair_last, self._pair_j, self._pair_v,
                       self.species[order], self._w_poly, energies, forces, virials)
            forces = unsort_forces(forces, order)
        scale = chi * self.prefactor * cw
        self.last_virial = scale * virials.sum(axis=0)
        return scale * float(energies.sum()), scale * forces
