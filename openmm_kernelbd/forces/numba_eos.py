"""The kernel-density EoS force on the CPU: numba kernels inside an ``openmm.PythonForce``.

The same model as the CustomGBForce of ``customgb.py``, computed by two compiled
passes over a cell list instead of OpenMM's expression interpreter::

    nsum_k = sum_{j != k} w(r_jk)                  [pass 1, numba]
    n_k    = Cw * (nsum_k + w(0))                  [the EoS step]
    E      = sum_k f_ex(n_k)                       [the EoS step]
    F_i    = -Cw sum_j (f'_i + f'_j) w'(r_ij) (r_i - r_j)/r_ij
                                                   [pass 2, numba]

with ``f'_k = df_ex/dn = P_ex(n_k)/n_k^2`` computed between the passes. The
kernel polynomial and its normalisation come from the ``PolynomialKernel``, the
free energy and pressure from the ``EquationOfState``: for the package's two
EoS the step is one compiled loop that repeats their numpy methods'
arithmetic (``eos_loop.py``, checked against them), for any other EoS the
Fluid's own numpy ``f_ex`` and ``p_ex``, so every EoS works.

Pass 1 is the shared cell pass of ``cell_pass.py``, caching for every pair
closer than rc the partner's index, d = r_i - r_j and ``w'(r)/r``; pass 2 reads
that cache instead of searching again, sums the configurational virial
``W_ab = sum_pairs d_a F_b`` [kJ/mol] on the way (``last_virial``; the pressure
tensor is ``(N kT delta_ab + W_ab)/V``), in the same fixed chunks (the result
does not depend on the thread count). Double precision throughout. Unlike the CustomGBForce, two particles at the same position get
finite forces (``w'(r)/r`` is a polynomial for Lucy's kernel).

Units: nm, kJ/mol, kJ/mol/nm, as OpenMM. The box is read from the State on
every call, so a MonteCarloBarostat may change it; it must be orthorhombic
with every edge above 2 rc.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
import openmm

from ..fluid import Fluid
from ..kernels import LUCY, PolynomialKernel
from . import live
from .cell_pass import PAIR_FASTMATH, CellPairPass, all_finite, jit, run_chunks, sort_into_cells, unsort_forces
from .customgb import CW
from .eos_loop import eos_step


@jit(fastmath=PAIR_FASTMATH)
def _force_chunk(c, chunk_first, fprime, pair_first, pair_last, pair_j, pair_v, forces, virials):
    """Pass 2 for chunk c: ``forces[c, k, :]`` from the pair cache and ``fprime = Cw df/dn``,
    and the chunk's virial ``virials[c, a, b] = sum d_a F_b`` (F the force on i from j)."""
    buffer = forces[c]
    buffer[:, :] = 0.0
    cj, cv = pair_j[c], pair_v[c]
    wxx = 0.0
    wyy = 0.0
    wzz = 0.0
    wxy = 0.0
    wxz = 0.0
    wyz = 0.0
    for i in range(chunk_first[c], chunk_first[c + 1]):
        fpi = fprime[i]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for p in range(pair_first[i], pair_last[i]):
            j = cj[p]
            s = -(fpi + fprime[j]) * cv[p, 3]
            dx, dy, dz = cv[p, 0], cv[p, 1], cv[p, 2]
            px = s * dx
            py = s * dy
            pz = s * dz
            fx += px
            fy += py
            fz += pz
            buffer[j, 0] -= px
            buffer[j, 1] -= py
            buffer[j, 2] -= pz
            # A central force: the tensor d (x) F = s d (x) d is symmetric.
            wxx += dx * px
            wyy += dy * py
            wzz += dz * pz
            wxy += dx * py
            wxz += dx * pz
            wyz += dy * pz
        buffer[i, 0] += fx
        buffer[i, 1] += fy
        buffer[i, 2] += fz
    virials[c, 0, 0], virials[c, 1, 1], virials[c, 2, 2] = wxx, wyy, wzz
    virials[c, 0, 1], virials[c, 0, 2], virials[c, 1, 2] = wxy, wxz, wyz
    virials[c, 1, 0], virials[c, 2, 0], virials[c, 2, 1] = wxy, wxz, wyz


@jit(parallel=True)
def _force_pass(chunk_first, fprime, pair_first, pair_last, pair_j, pair_v, forces, virials):
    """Pass 2 over every chunk, in parallel (see ``_force_chunk``)."""
    for c in numba.prange(chunk_first.shape[0] - 1):
        _force_chunk(c, chunk_first, fprime, pair_first, pair_last, pair_j, pair_v, forces, virials)


class KernelDensityComputation(CellPairPass):
    """The PythonForce computation: a State in, (energy [kJ/mol], forces [kJ/mol/nm]) out.

    Parameters
    ----------
    fluid : Fluid
        Its ``f_ex`` gives the energy and ``p_ex/n^2`` the derivative df/dn.
    kernel : PolynomialKernel
    cutoff : float [nm]
        The kernel range rc; every box edge must stay above 2 rc.
    threads : int or None
        numba threads for each call, 1 to ``numba.config.NUMBA_NUM_THREADS``;
        None uses numba's current setting (``numba.get_num_threads()``, all
        cores unless NUMBA_NUM_THREADS says otherwise). The result is the same
        to the last bit for every thread count.

    The object keeps work buffers between calls; it is not meant to be called
    from two threads at once.
    """

    def __init__(self, fluid: Fluid, kernel: PolynomialKernel, cutoff: float, threads: int | None = None):
        if not isinstance(fluid, Fluid):
            raise TypeError(f"fluid must be a Fluid, got {fluid!r}")
        super().__init__(kernel, cutoff, threads)
        self.fluid = fluid
        self._compiled_eos = eos_step(fluid)

    def _settings(self):
        return {"fluid": self.fluid, "kernel": self.kernel, "cutoff": self.cutoff, "threads": self.threads}

    def __call__(self, state):
        positions, edges = self._read(state)
        parameters = state.getParameters()
        result = self.energy_and_forces(positions, edges, parameters[CW])
        self._remember(state, positions, edges, parameters)
        return result

    def energy_and_forces(self, positions, box_lengths, cw: float):
        """Energy [kJ/mol] and forces, array (N, 3) [kJ/mol/nm], of ``positions`` [nm]
        (wrapped or not) in the orthorhombic box of edges ``box_lengths`` [nm]."""
        return self._evaluate(positions, box_lengths, cw, None, None)

    def kernel_density(self, positions, box_lengths, cw: float = 1.0) -> np.ndarray:
        """Each particle's kernel density ``n_k = Cw (sum_{j != k} w(r_jk) + w(0))`` [nm^-3], in particle
        order: pass 1 alone, as ``energy_and_forces`` computes it (NaN for every particle if a
        position is not finite, as the energy is then)."""
        positions, box = self._inputs(positions, box_lengths)
        if not all_finite(positions):  # the cell sort would put a NaN coordinate at 0
            return np.full(len(positions), math.nan)
        n_cells = self._cells(box)
        with self._numba_threads():
            xs, ys, zs, order, cell_start = sort_into_cells(positions, box, n_cells)
            nsum = self._density_sums((xs, ys, zs), cell_start, box, n_cells)
        density = np.empty_like(nsum)
        density[order] = cw * (nsum + self._self_value)
        return density

    def profile(self, positions, box_lengths, cw: float = 1.0, repeats: int = 20, clock=time.perf_counter) -> dict:
        """Median seconds per call of each phase of ``energy_and_forces``, over ``repeats`` calls.

        ``clock`` reads the time: wall clock by default; ``time.process_time``
        (CPU seconds of the process, all threads) leaves out the time the
        process waited for a core on a shared machine.

        Phases: ``cell_list`` (wrap and sort into cells), ``density_pass``
        (pass 1 and the sum of the chunks), ``eos`` (numpy f_ex and df/dn),
        ``force_pass`` (pass 2) and ``reduce`` (sum of the chunks' forces,
        back to particle order); ``total`` is the whole call.
        """
        samples = []
        for _ in range(repeats):
            marks = []
            self._evaluate(positions, box_lengths, cw, marks, clock)
            samples.append(marks)
        names = [name for name, _ in samples[0][1:]]
        result = {}
        for k, name in enumerate(names, start=1):
            result[name] = float(np.median([m[k][1] - m[k - 1][1] for m in samples]))
        result["total"] = float(np.median([m[-1][1] - m[0][1] for m in samples]))
        return result

    # -- the phases ---------------------------------------------------------------------
    def _evaluate(self, positions, box_lengths, cw, marks, clock):
        mark = (lambda name: marks.append((name, clock()))) if marks is not None else (lambda name: None)
        mark("start")
        positions, box = self._inputs(positions, box_lengths)
        if not all_finite(positions):
            # A blown-up run (the cell sort must not see NaN): NaN, like the CustomGBForce.
            self.last_virial = np.full((3, 3), math.nan)
            return math.nan, np.full(positions.shape, math.nan)
        n_cells = self._cells(box)
        with self._numba_threads():
            xs, ys, zs, order, cell_start = sort_into_cells(positions, box, n_cells)
            mark("cell_list")
            nsum = self._density_sums((xs, ys, zs), cell_start, box, n_cells)
            mark("density_pass")
            try:
                energy, fprime = self._eos_step(nsum, cw)
            except ValueError:
                # A density outside the EoS's range (Sanchez-Lacombe at rho*):
                # NaN, as the CustomGBForce's expression gives, so that both
                # backends fail alike (OpenMM stops on NaN coordinates and
                # runner.run reports a SimulationBlowUp).
                self.last_virial = np.full((3, 3), math.nan)
                return math.nan, np.full(positions.shape, math.nan)
            mark("eos")
            forces, self.last_virial = self._sorted_forces(fprime)
            mark("force_pass")
            forces = unsort_forces(forces, order)
            mark("reduce")
        return energy, forces

    def _eos_step(self, nsum, cw):
        """The energy [kJ/mol] and Cw df/dn per particle from the kernel sums: compiled for the
        package's EoS (``eos_loop``), the Fluid's numpy methods for any other."""
        if self._compiled_eos is not None:
            return self._compiled_eos(nsum, self._self_value, cw)
        n = nsum  # the pass's own array: made into n in place (numpy's calls cost more than their work at N = 2000)
        n += self._self_value
        n *= cw
        energy = float(self.fluid.f_ex(n).sum())
        fprime = cw * self.fluid.p_ex(n)
        fprime /= n * n  # Cw df/dn, df/dn = P_ex/n^2
        return energy, fprime

    def _density_sums(self, sorted_positions, cell_start, box, n_cells):
        """Pass 1: each particle's kernel sum without the self term, in cell order; keeps what pass 2 reads."""
        nsum, chunk_first, pair_first, pair_last = self._pair_pass(sorted_positions, cell_start, box, n_cells)
        self._pass_state = (chunk_first, pair_first, pair_last)
        return nsum

    def _sorted_forces(self, fprime):
        """Pass 2: the chunks' forces (chunks, N, 3), in cell order, and the virial W_ab [kJ/mol]."""
        chunk_first, pair_first, pair_last = self._pass_state
        forces = np.empty((self._n_chunks, len(fprime), 3))
        virials = np.empty((self._n_chunks, 3, 3))
        run_chunks(_force_pass, _force_chunk, self._n_chunks, chunk_first, fprime, pair_first, pair_last, self._pair_j, self._pair_v, forces, virials)
        return forces, virials.sum(axis=0)  # fixed order over chunks


def kernel_density_python_force(fluid: Fluid, kernel: PolynomialKernel, cutoff: float, cw: float = 1.0, threads: int | None = None) -> openmm.PythonForce:
    """An ``openmm.PythonForce`` computing the CustomGBForce's model with numba.

    Energy ``E = sum_k f_ex(n_k)`` with ``n_k = Cw (sum_{j != k} w(r_jk) + w(0))``
    [kJ/mol], the same expression as ``customgb.kernel_density_force``; ``Cw`` is
    the global parameter named ``customgb.CW`` (change it with
    ``context.setParameter``). ``cutoff`` is rc [nm]; ``threads`` as in
    ``KernelDensityComputation``. The force acts on every particle of the
    System and is periodic. A box edge at or below 2 rc raises a ValueError,
    which OpenMM passes on as an ``OpenMMException`` with its message; a
    density outside the EoS's range (Sanchez-Lacombe beyond rho*) gives NaN,
    as in the CustomGBForce.
    """
    if not (isinstance(cw, (int, float)) and math.isfinite(cw) and cw > 0):
        raise ValueError(f"cw must be a positive number, got {cw!r}")
    computation = KernelDensityComputation(fluid, kernel, cutoff, threads)
    force = live.tag(openmm.PythonForce(computation, {CW: float(cw)}), computation)
    force.setName("KernelDensityEoS")
    force.setUsesPeriodicBoundaryConditions(True)
    return force


def compile_kernels() -> None:
    """Compile (or load from numba's on-disk cache) this force's kernels on a small system.

    ``scripts/run.sh`` calls it during set-up, so that the first ``kernelbd run``
    does not spend its first seconds compiling under a progress bar at 0 %.
    """
    import openmm.unit as u

    from ..eos import Helfand, SanchezLacombe

    # Any fluid compiles the same kernels: this one is the Table 1 melt's (Nm = 32, kt_rm = 1),
    # written out so that a force does not import the scenes above it.
    eos = Helfand(density=766.947 * u.kilogram / u.meter**3, compressibility=4.8881 / u.gigapascal)
    fluid = Fluid(eos, particle_mass=32 * 14.02658 * u.dalton, temperature=450 * u.kelvin)
    box = np.full(3, 6.0)
    positions = np.random.default_rng(1).uniform(0.0, 6.0, (200, 3))
    KernelDensityComputation(fluid, LUCY, 1.9).energy_and_forces(positions, box, 1.0)
    # the other compiled EoS step (eos_loop), with the PDMS row's Sanchez-Lacombe parameters (scenes)
    sanchez_lacombe = SanchezLacombe(temperature=476 * u.kelvin, pressure=302 * u.megapascal, density=1104 * u.kilogram / u.meter**3)
    step = eos_step(Fluid(sanchez_lacombe, particle_mass=fluid.particle_mass, temperature=fluid.temperature))
    step(np.full(4, 1.0), 0.1, 1.0)
