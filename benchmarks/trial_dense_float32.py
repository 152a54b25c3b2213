"""A trial layout for issue 24: both EoS passes in float32, partners gathered per cell (dense).

The issue asks whether "single-precision distances with double accumulation"
bring the force pass to 8 ns per pair. ``bench_simd_pass.py`` measured the
dense layout in double precision: every candidate of a cell's gathered
partners in one AVX2 loop (4 doubles), w masked to zero beyond rc instead of
compacted; its pass 1 was 40 % faster than the package's and its pass 2, which
recomputed sqrt and w'/r, 2.8x slower. This trial keeps that layout and
changes two things:

- the gathered coordinates are float32, relative to the first particle of the
  cell being visited (|u| <= 1.5 rc, so a coordinate carries an absolute error of at
  most 1.5 rc 2^-24 however large the box), and both pair loops run in float32:
  8 lanes per AVX2 instruction and the packed float sqrt;
- pass 1 stores w'(r)/r of every candidate (zero beyond rc) in a dense float32
  cache, 4 bytes per candidate in the order pass 2 visits them, so pass 2
  does no sqrt and no polynomial.

Sums stay in double where they leave a cell: each particle's kernel sum and
force, and the virial, are float32 within one cell's visit (at most a few
hundred terms) and added into float64 buffers after it. ``bench_mixed_pass.py``
measures its difference from the package's double-precision pass on the same
positions (docs/precision.md derives the bound for the package's own layout).

Only the Lucy kernel (w'/r a polynomial) and grids of at least 5 cells per
axis. ``bench_mixed_pass.py`` times it against the package's passes; it was
slower than the layout the package took (``forces/numba_mixed.py``), so it
stays a trial (docs/benchmarks/mixed_pass/README.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numba
import numpy as np

from openmm_kernelbd.forces.cell_pass import PAIR_FASTMATH, sum_chunks, sort_into_cells, unsort_forces
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
# The package's pair loop and slot sum, which this layout shares with it.
from openmm_kernelbd.forces.numba_mixed import _force_pairs, _slot_forces

sys.path.insert(0, str(Path(__file__).resolve().parent))
# The inlined Horner of the double-precision trial this one is the float32 form of.
from bench_simd_pass import _horner  # noqa: E402

jit = numba.njit(fastmath=PAIR_FASTMATH)


@numba.njit(inline="always")
def _copy_run(gx, gy, gz, gj, xs, ys, zs, start, sx, sy, sz):
    # The shift (image minus the cell's origin) is added in double, then rounded once.
    for t in range(xs.shape[0]):
        gx[t] = np.float32(xs[t] + sx)
        gy[t] = np.float32(ys[t] + sy)
        gz[t] = np.float32(zs[t] + sz)
        gj[t] = start + t


@numba.njit(inline="always")
def _gather_cell(a, xs, ys, zs, cell_start, run_start, runs, lx, ly, lz, gx, gy, gz, gj):
    """Cell a's own particles, then its half stencil's runs at their images, relative to
    the cell's first particle, in float32; returns the count."""
    start = cell_start[a]
    m = cell_start[a + 1] - start
    x0, y0, z0 = xs[start], ys[start], zs[start]
    _copy_run(gx[:m], gy[:m], gz[:m], gj[:m], xs[start : start + m], ys[start : start + m], zs[start : start + m], start, -x0, -y0, -z0)
    for q in range(run_start[a], run_start[a + 1]):
        start = cell_start[runs[q, 0]]
        length = cell_start[runs[q, 1] + 1] - start
        sx, sy, sz = lx * runs[q, 2] - x0, ly * runs[q, 3] - y0, lz * runs[q, 4] - z0
        end = m + length
        _copy_run(gx[m:end], gy[m:end], gz[m:end], gj[m:end], xs[start : start + length], ys[start : start + length], zs[start : start + length], start, sx, sy, sz)
        m = end
    return m


#: The neighbour part of each gathered list is padded to a multiple of this many slots
#: (far-away dummies, masked out): LLVM's AVX2 loop takes 8 floats x 4 unrolled per
#: iteration and leaves the remainder to a scalar loop, which otherwise ran on
#: about 16 of every particle's ~240 candidates.
PAD = 32
#: Dummy coordinate [nm, relative]: far beyond any cutoff, finite in every power w takes.
FAR = 1.0e4


@numba.njit
def _padded(length):
    return (length + PAD - 1) // PAD * PAD


@numba.njit
def _cache_sizes(cell_start, run_start, runs, chunk_cells):
    """Candidates each chunk visits: the dense cache's length per chunk (own-cell pairs once,
    the padded neighbour part for every particle of the cell)."""
    sizes = np.zeros(chunk_cells.shape[0] - 1, dtype=np.int64)
    for c in range(chunk_cells.shape[0] - 1):
        for a in range(chunk_cells[c], chunk_cells[c + 1]):
            own = cell_start[a + 1] - cell_start[a]
            m = own
            for q in range(run_start[a], run_start[a + 1]):
                m += cell_start[runs[q, 1] + 1] - cell_start[runs[q, 0]]
            sizes[c] += own * (own - 1) // 2 + own * _padded(m - own)
    return sizes


@numba.njit(inline="always")
def _pad_cell(own, m, gx, gy, gz):
    """Fill the gathered list from m up to own + the padded neighbour length with dummies; returns that end."""
    end = own + _padded(m - own)
    far = np.float32(FAR)
    gx[m:end] = far
    gy[m:end] = far
    gz[m:end] = far
    return end


@numba.njit(inline="always", fastmath=PAIR_FASTMATH)
def _density_pairs(xi, yi, zi, px, py, pz, pw, out, cutoff2, w_coefficients, g_coefficients):
    """w summed over one particle's candidates (returned), added to theirs, and w'/r cached (0 beyond rc)."""
    zero = np.float32(0.0)
    ni = zero
    for t in range(px.shape[0]):
        dx = xi - px[t]
        dy = yi - py[t]
        dz = zi - pz[t]
        r2 = dx * dx + dy * dy + dz * dz
        r = np.sqrt(r2)
        inside = r2 < cutoff2
        w = _horner(w_coefficients, r)
        w = w if inside else zero
        g = _horner(g_coefficients, r)
        out[t] = g if inside else zero
        ni += w
        pw[t] += w
    return ni


@jit
def _density_chunk(c, xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, cutoff2, w_coefficients, g_coefficients, nsum, cache):
    n = xs.shape[0] + PAD
    zero = np.float32(0.0)
    buffer = nsum[c]
    buffer[:] = 0.0
    cg = cache[c]
    gx, gy, gz, gw = np.empty(n, np.float32), np.empty(n, np.float32), np.empty(n, np.float32), np.empty(n, np.float32)
    gj = np.empty(n, dtype=np.uint32)
    count = 0
    for a in range(chunk_cells[c], chunk_cells[c + 1]):
        own = cell_start[a + 1] - cell_start[a]
        if own == 0:
            continue
        m = _gather_cell(a, xs, ys, zs, cell_start, run_start, runs, box[0], box[1], box[2], gx, gy, gz, gj)
        end = _pad_cell(own, m, gx, gy, gz)
        gw[:end] = zero
        for p in range(own):
            xi, yi, zi = gx[p], gy[p], gz[p]
            # The cell's own later particles, then the (padded) neighbour part.
            k = own - p - 1
            ni = _density_pairs(xi, yi, zi, gx[p + 1 : own], gy[p + 1 : own], gz[p + 1 : own], gw[p + 1 : own], cg[count : count + k], cutoff2, w_coefficients, g_coefficients)
            count += k
            k = end - own
            ni += _density_pairs(xi, yi, zi, gx[own:end], gy[own:end], gz[own:end], gw[own:end], cg[count : count + k], cutoff2, w_coefficients, g_coefficients)
            count += k
            gw[p] += ni
        for t in range(m):
            buffer[gj[t]] += np.float64(gw[t])


@numba.njit(parallel=True)
def _density_pass(xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, cutoff2, w_coefficients, g_coefficients, nsum, cache):
    for c in numba.prange(chunk_cells.shape[0] - 1):
        _density_chunk(c, xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, cutoff2, w_coefficients, g_coefficients, nsum, cache)


@jit
def _force_chunk(c, xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, fprime, cache, forces, virials):
    n = xs.shape[0] + PAD
    zero = np.float32(0.0)
    buffer = forces[c]
    buffer[:, :] = 0.0
    cg = cache[c]
    gx, gy, gz, gf = np.empty(n, np.float32), np.empty(n, np.float32), np.empty(n, np.float32), np.empty(n, np.float32)
    ax, ay, az = np.empty(n, np.float32), np.empty(n, np.float32), np.empty(n, np.float32)
    wxx = wyy = wzz = wxy = wxz = wyz = 0.0
    gj = np.empty(n, dtype=np.uint32)
    count = 0
    for a in range(chunk_cells[c], chunk_cells[c + 1]):
        own = cell_start[a + 1] - cell_start[a]
        if own == 0:
            continue
        m = _gather_cell(a, xs, ys, zs, cell_start, run_start, runs, box[0], box[1], box[2], gx, gy, gz, gj)
        end = _pad_cell(own, m, gx, gy, gz)
        for t in range(m):
            gf[t] = np.float32(fprime[gj[t]])
        gf[m:end] = zero
        ax[:end] = zero
        ay[:end] = zero
        az[:end] = zero
        for p in range(own):
            xi, yi, zi, fpi = gx[p], gy[p], gz[p], gf[p]
            k = own - p - 1
            fx, fy, fz = _force_pairs(xi, yi, zi, fpi, gx[p + 1 : own], gy[p + 1 : own], gz[p + 1 : own], gf[p + 1 : own], cg[count : count + k], ax[p + 1 : own], ay[p + 1 : own], az[p + 1 : own])
            count += k
            k = end - own
            hx, hy, hz = _force_pairs(xi, yi, zi, fpi, gx[own:end], gy[own:end], gz[own:end], gf[own:end], cg[count : count + k], ax[own:end], ay[own:end], az[own:end])
            count += k
            ax[p] += fx + hx
            ay[p] += fy + hy
            az[p] += fz + hz
        # The slots' forces into their particles and the cell's virial (u relative to its first particle).
        v = _slot_forces(buffer, gj, gx, gy, gz, ax, ay, az, m)
        wxx, wyy, wzz, wxy, wxz, wyz = wxx + v[0], wyy + v[1], wzz + v[2], wxy + v[3], wxz + v[4], wyz + v[5]
    virials[c, 0, 0], virials[c, 1, 1], virials[c, 2, 2] = wxx, wyy, wzz
    virials[c, 0, 1], virials[c, 0, 2], virials[c, 1, 2] = wxy, wxz, wyz
    virials[c, 1, 0], virials[c, 2, 0], virials[c, 2, 1] = wxy, wxz, wyz


@numba.njit(parallel=True)
def _force_pass(xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, fprime, cache, forces, virials):
    for c in numba.prange(chunk_cells.shape[0] - 1):
        _force_chunk(c, xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, fprime, cache, forces, virials)


class MixedPassTrial(KernelDensityComputation):
    """``KernelDensityComputation`` with the trial's two float32 passes (same phases, same profile)."""

    def _evaluate(self, positions, box_lengths, cw, marks, clock):
        mark = (lambda name: marks.append((name, clock()))) if marks is not None else (lambda name: None)
        mark("start")
        positions, box = self._inputs(positions, box_lengths)
        n_cells = self._cells(box)
        run_start, runs, by_rounding = self._stencil
        if by_rounding.any() or self._g_inverse != 0.0:
            raise ValueError("the trial needs >= 5 cells per axis and a kernel with w'/r a polynomial (Lucy)")
        w32 = tuple(np.float32(v) for v in self._w_poly)
        g32 = tuple(np.float32(v) for v in self._g_poly)
        cutoff2 = np.float32(self.cutoff**2)
        with self._numba_threads():
            xs, ys, zs, order, cell_start = sort_into_cells(positions, box, n_cells)
            n, chunks = len(xs), self._n_chunks
            chunk_cells = np.searchsorted(cell_start, np.linspace(0, n, chunks + 1)[1:-1])
            chunk_cells = np.concatenate(([0], chunk_cells, [len(cell_start) - 1])).astype(np.int64)
            wanted = int(_cache_sizes(cell_start, run_start, runs, chunk_cells).max())
            if getattr(self, "_dense", None) is None or self._dense.shape[1] < wanted:
                self._dense = np.empty((chunks, int(1.1 * wanted) + 64), dtype=np.float32)
            mark("cell_list")
            nsum = np.empty((chunks, n))
            _density_pass(xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, cutoff2, w32, g32, nsum, self._dense)
            nsum = sum_chunks(nsum)
            mark("density_pass")
            density = cw * (nsum + self._self_value)
            self.last_density = density
            energy = float(np.sum(self.fluid.f_ex(density)))
            fprime = cw * self.fluid.p_ex(density) / density**2
            mark("eos")
            forces, virials = np.empty((chunks, n, 3)), np.empty((chunks, 3, 3))
            _force_pass(xs, ys, zs, box, cell_start, run_start, runs, chunk_cells, fprime, self._dense, forces, virials)
            self.last_virial = virials.sum(axis=0)
            mark("force_pass")
            forces = unsort_forces(forces, order)
            mark("reduce")
        return energy, forces
