"""Cells of rc/3 with a sphere-pruned half stencil against the tree's cells of rc/2, interleaved (issue 24).

Not used by the package: an experiment kept so that its numbers can be rerun. A
subclass of ``KernelDensityComputation`` builds a grid of cells of edge >= rc/3
(reach 3) and drops from the half stencil the offsets whose cells cannot hold a
pair closer than rc (closest points h sqrt(sum max(|o_d| - 1, 0)^2) >= rc with
h >= rc/3); both are called alternately on the same positions, one numba
thread, CPU time, and their phases profiled. Run with ``NUMBA_NUM_THREADS=1``::

    NUMBA_NUM_THREADS=1 python benchmarks/rc3_cells.py 30 2000 16000 > docs/benchmarks/rc3_cells.txt
"""
import os, sys, time, statistics
import numpy as np
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_pair_pass import scene, cached_pairs
from openmm_kernelbd.forces import cell_pass
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.provenance import describe_machine

def pruned_stencil(n_cells, reach):
    axis_cell, axis_image, offsets, ordered, by_rounding = cell_pass._half_stencil(n_cells, reach)
    keep = []
    for k, (kx, ky, kz) in enumerate(offsets):
        o = []
        for d, kk in enumerate((kx, ky, kz)):
            # the offset value along axis d: axis tables hold cells; recover from cell 0
            n = n_cells[d]
            c = axis_cell[d, 0, kk]
            v = c if c <= n // 2 else c - n
            o.append(v)
        # cells of edge h >= rc/reach: the closest points of two cells o apart are
        # h * sqrt(sum max(|o_d| - 1, 0)^2) >= rc when that sum >= reach^2
        s = sum(max(abs(v) - 1, 0) ** 2 for v in o)
        keep.append(s < reach * reach or any(by_rounding))
    keep = np.array(keep)
    return axis_cell, axis_image, offsets[keep], ordered[keep], by_rounding, len(offsets), int(keep.sum())

class Rc3(KernelDensityComputation):
    reach = 3
    def _cells(self, box):
        grid = tuple(int(length * self.reach / self.cutoff) for length in box)
        if grid != self._grid:
            axis_cell, axis_image, offsets, ordered, by_rounding, before, after = pruned_stencil(grid, self.reach)
            self.counts = (before, after)
            run_start, runs = cell_pass._cell_runs(np.array(grid, dtype=np.int64), axis_cell, axis_image, offsets, ordered)
            self._grid, self._stencil = grid, (run_start, runs, by_rounding)
        return np.array(grid, dtype=np.int64)

repeats = int(sys.argv[1])
print("command: NUMBA_NUM_THREADS=1 python benchmarks/rc3_cells.py " + " ".join(sys.argv[1:]))
print(describe_machine(), "| time.process_time per call, CPU ms per phase from profile()")
for n in [int(x) for x in sys.argv[2:]]:
    model, positions, box = scene(n, 128)
    tree = KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=1)
    rc3 = Rc3(model.fluid, model.kernel, model.rc, threads=1)
    e0, f0 = tree.energy_and_forces(positions, box, model.cw)
    e1, f1 = rc3.energy_and_forces(positions, box, model.cw)
    print(n, "stencil offsets", rc3.counts, "dE/E", abs(e1 - e0) / abs(e0), "dF/maxF", np.abs(f1 - f0).max() / np.abs(f0).max())
    pairs = cached_pairs(tree, positions, box)
    s = {"rc/2 (tree)": [], "rc/3 pruned": []}
    load = os.getloadavg()[0]
    for _ in range(repeats):
        for name, c in (("rc/2 (tree)", tree), ("rc/3 pruned", rc3)):
            t = time.process_time(); c.energy_and_forces(positions, box, model.cw); s[name].append(time.process_time() - t)
    for name, v in s.items():
        print(f"N={n} {name}: {1e9*statistics.median(v)/pairs:.2f} ns/pair median, {1e9*min(v)/pairs:.2f} min, load {load:.1f}/{os.getloadavg()[0]:.1f}")
    for name, c in (("rc/2 (tree)", tree), ("rc/3 pruned", rc3)):
        p = c.profile(positions, box, model.cw, repeats=10, clock=time.process_time)
        print("  ", name, {k: round(1e3 * v, 3) for k, v in p.items()})
