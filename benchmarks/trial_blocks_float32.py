"""A trial layout for issue 24: both EoS passes as float32 blocks of 4 particles x a run of cells.

``trial_dense_float32.py`` showed where the dense SIMD layouts lose their time: the
pair loops themselves take 0.4 ns per candidate in float32, but each cell
(3.9 particles at Nc = 128) gathers and scatters about 240 partner slots, one
slot per pair, at 2-4 ns per slot. This trial gathers nothing. The particles
are sorted by cell (x fastest), so each run of a cell's half stencil (up to five
cells along x at one periodic image, ``cell_pass._cell_runs``) is a contiguous
block of the sorted arrays. A cell's particles are taken four at a time (the
last group padded with a dummy far away), and each group meets each run in one
loop over the run's particles that LLVM compiles to 8-float AVX2 code, the four
particles' coordinates held in registers (shifted by the run's image instead of
shifting the partners): GROMACS's cluster-pair idea with the cell runs as the
pair list, which costs nothing to build. Partners past a run's end (the loop is
rounded up to 8) are masked to zero.

- Coordinates are the sorted positions rounded to float32 once per call
  (absolute, as OpenMM's CPU platform keeps them), distances and both kernel
  polynomials float32;
- every particle's kernel sum and force are float64, a group's sum over one
  run (at most a few dozen terms) is float32;
- pass 1 caches w'(r)/r for every lane (zero where masked), in the order pass 2
  visits them;
- the virial is W = sum_i r_i (x) F_i - sum over runs of S (x) F(run on group),
  with S the run's image shift (the shift-force sum): no per-pair virial.

Only the Lucy kernel and grids of at least 5 cells per axis; pairs inside
one cell (about 3 % of all) take a scalar loop. ``bench_mixed_pass.py`` times it
against the package's passes: it was the slowest of the float32 layouts (its
loops of ~16 partners did not vectorise), so it stays a trial
(docs/benchmarks/mixed_pass/README.md).
"""

from __future__ import annotations

import numba
import numpy as np

from openmm_kernelbd.forces.cell_pass import PAIR_FASTMATH, sort_into_cells
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation

jit = numba.njit(fastmath=PAIR_FASTMATH)

#: Lanes per AVX2 register of float32: every run's loop is rounded up to this.
LANES = 8
#: Particles per group: held in registers while a run streams past.
GROUP = 4
#: Dummy coordinate [nm]: far beyond any cutoff from every particle and finite in w's powers.
FAR = 1.0e5


@numba.njit(inline="always")
def _rounded(length):
    return (length + LANES - 1) // LANES * LANES


@numba.njit(inline="always", fastmath=PAIR_FASTMATH)
def _w_and_g(xi, yi, zi, xj, yj, zj, valid, cutoff2, w_coefficients, g_coefficients):
    """w and w'/r of one pair, both zero beyond rc or in a masked lane (valid = 0)."""
    zero = np.float32(0.0)
    dx = xi - xj
    dy = yi - yj
    dz = zi - zj
    r2 = dx * dx + dy * dy + dz * dz
    r = np.sqrt(r2)
    value = w_coefficients[-1]
    for k in range(len(w_coefficients) - 2, -1, -1):
        value = value * r + w_coefficients[k]
    slope = g_coefficients[-1]
    for k in range(len(g_coefficients) - 2, -1, -1):
        slope = slope * r + g_coefficients[k]
    inside = r2 < cutoff2
    w = value * valid if inside else zero
    g = slope * valid if inside else zero
    return w, g


@numba.njit(inline="always", fastmath=PAIR_FASTMATH)
def _block_density(x0, y0, z0, x1, y1, z1, x2, y2, z2, x3, y3, z3, px, py, pz, valid, partner_sum, o0, o1, o2, o3, cutoff2, w_coefficients, g_coefficients):
    """Four particles against one run: their kernel sums over it (returned), each partner's
    sum over the four (added into ``partner_sum``, float64) and w'/r into the rows o0-o3."""
    n0 = np.float32(0.0)
    n1 = np.float32(0.0)
    n2 = np.float32(0.0)
    n3 = np.float32(0.0)
    for t in range(px.shape[0]):
        xj, yj, zj, v = px[t], py[t], pz[t], valid[t]
        w0, g0 = _w_and_g(x0, y0, z0, xj, yj, zj, v, cutoff2, w_coefficients, g_coefficients)
        w1, g1 = _w_and_g(x1, y1, z1, xj, yj, zj, v, cutoff2, w_coefficients, g_coefficients)
        w2, g2 = _w_and_g(x2, y2, z2, xj, yj, zj, v, cutoff2, w_coefficients, g_coefficients)
        w3, g3 = _w_and_g(x3, y3, z3, xj, yj, zj, v, cutoff2, w_coefficients, g_coefficients)
        n0 += w0
        n1 += w1
        n2 += w2
        n3 += w3
        partner_sum[t] += np.float64(w0 + w1 + w2 + w3)
        o0[t] = g0
        o1[t] = g1
        o2[t] = g2
        o3[t] = g3
    return n0, n1, n2, n3


@numba.njit
def _cache_sizes(cell_start, run_start, runs, chunk_cells):
    """Cache entries each chunk writes: own-cell pairs once, GROUP rounded rows per group and run."""
    sizes = np.zeros(chunk_cells.shape[0] - 1, dtype=np.int64)
    longest = 0
    for c in range(chunk_cells.shape[0] - 1):
        for a in range(chunk_cells[c], chunk_cells[c + 1]):
            own = cell_start[a + 1] - cell_start[a]
            groups = (own + GROUP - 1) // GROUP
            sizes[c] += own * (own - 1) // 2
            for q in range(run_start[a], run_start[a + 1]):
                length = cell_start[runs[q, 1] + 1] - cell_start[runs[q, 0]]
                longest = max(longest, length)
                sizes[c] += groups * GROUP * _rounded(length)
    return sizes, longest


@numba.njit(inline="always")
def _group(start, end, g):
    """The sorted indices of group g of a cell [start, end), a missing member as the dummy (index end of arrays)."""
    i0 = start + GROUP * g
    return i0, i0 + 1, i0 + 2, i0 + 3


@jit
def _density_chunk(c, x32, y32, z32, n, box, cell_start, run_start, runs, chunk_cells, ramp, cutoff2, w_coefficients, g_coefficients, nsum, cache):
    """Pass 1 for chunk c: ``nsum[c, k]`` (no self term, float64) and the w'/r cache."""
    buffer = nsum[c]
    buffer[:] = 0.0
    cg = cache[c]
    lx, ly, lz = np.float32(box[0]), np.float32(box[1]), np.float32(box[2])
    top = ramp.shape[0] - LANES
    count = 0
    for a in range(chunk_cells[c], chunk_cells[c + 1]):
        start, end = cell_start[a], cell_start[a + 1]
        # Pairs inside the cell, scalar, in the order pass 2 reads them back.
        for i in range(start, end):
            for j in range(i + 1, end):
                w, g = _w_and_g(x32[i], y32[i], z32[i], x32[j], y32[j], z32[j], np.float32(1.0), cutoff2, w_coefficients, g_coefficients)
                buffer[i] += np.float64(w)
                buffer[j] += np.float64(w)
                cg[count] = g
                count += 1
        for g in range((end - start + GROUP - 1) // GROUP):
            i0, i1, i2, i3 = _group(start, end, g)
            # A member past the cell's end is the dummy at index n (far away).
            i1 = i1 if i1 < end else n
            i2 = i2 if i2 < end else n
            i3 = i3 if i3 < end else n
            for q in range(run_start[a], run_start[a + 1]):
                j0 = cell_start[runs[q, 0]]
                length = cell_start[runs[q, 1] + 1] - j0
                if length == 0:
                    continue
                rounded = _rounded(length)
                # d = r_i - (r_j + S) = (r_i - S) - r_j: the shift goes to the four, not the partners.
                sx, sy, sz = lx * np.float32(runs[q, 2]), ly * np.float32(runs[q, 3]), lz * np.float32(runs[q, 4])
                j1 = j0 + rounded
                rows = cg[count : count + GROUP * rounded]
                m0, m1, m2, m3 = _block_density(
                    x32[i0] - sx, y32[i0] - sy, z32[i0] - sz, x32[i1] - sx, y32[i1] - sy, z32[i1] - sz,
                    x32[i2] - sx, y32[i2] - sy, z32[i2] - sz, x32[i3] - sx, y32[i3] - sy, z32[i3] - sz,
                    x32[j0:j1], y32[j0:j1], z32[j0:j1], ramp[top - length : top - length + rounded], buffer[j0:j1],
                    rows[:rounded], rows[rounded : 2 * rounded], rows[2 * rounded : 3 * rounded], rows[3 * rounded :],
                    cutoff2, w_coefficients, g_coefficients,
                )  # fmt: skip
                buffer[i0] += np.float64(m0)
                buffer[i1] += np.float64(m1)
                buffer[i2] += np.float64(m2)
                buffer[i3] += np.float64(m3)
                count += GROUP * rounded


@numba.njit(parallel=True)
def _density_pass(x32, y32, z32, n, box, cell_start, run_start, runs, chunk_cells, ramp, cutoff2, w_coefficients, g_coefficients, nsum, cache):
    for c in numba.prange(chunk_cells.shape[0] - 1):
        _density_chunk(c, x32, y32, z32, n, box, cell_start, run_start, runs, chunk_cells, ramp, cutoff2, w_coefficients, g_coefficients, nsum, cache)


@numba.njit(inline="always", fastmath=PAIR_FASTMATH)
def _pair_force(xi, yi, zi, fpi, xj, yj, zj, fpj, g):
    s = -(fpi + fpj) * g
    return s * (xi - xj), s * (yi - yj), s * (zi - zj)


@numba.njit(inline="always", fastmath=PAIR_FASTMATH)
def _block_force(x0, y0, z0, f0, x1, y1, z1, f1, x2, y2, z2, f2, x3, y3, z3, f3, px, py, pz, pf, o0, o1, o2, o3, bx, by, bz):
    """Four particles against one run: their forces from it (returned, 12 float32 sums) and
    minus the sum of the four on each partner (into ``bx, by, bz``, float64)."""
    zero = np.float32(0.0)
    ax0 = ay0 = az0 = ax1 = ay1 = az1 = ax2 = ay2 = az2 = ax3 = ay3 = az3 = zero
    for t in range(px.shape[0]):
        xj, yj, zj, fj = px[t], py[t], pz[t], pf[t]
        fx0, fy0, fz0 = _pair_force(x0, y0, z0, f0, xj, yj, zj, fj, o0[t])
        fx1, fy1, fz1 = _pair_force(x1, y1, z1, f1, xj, yj, zj, fj, o1[t])
        fx2, fy2, fz2 = _pair_force(x2, y2, z2, f2, xj, yj, zj, fj, o2[t])
        fx3, fy3, fz3 = _pair_force(x3, y3, z3, f3, xj, yj, zj, fj, o3[t])
        ax0 += fx0
        ay0 += fy0
        az0 += fz0
        ax1 += fx1
        ay1 += fy1
        az1 += fz1
        ax2 += fx2
        ay2 += fy2
        az2 += fz2
        ax3 += fx3
        ay3 += fy3
        az3 += fz3
        bx[t] -= np.float64(fx0 + fx1 + fx2 + fx3)
        by[t] -= np.float64(fy0 + fy1 + fy2 + fy3)
        bz[t] -= np.float64(fz0 + fz1 + fz2 + fz3)
    return ax0, ay0, az0, ax1, ay1, az1, ax2, ay2, az2, ax3, ay3, az3


@jit
def _force_chunk(c, x32, y32, z32, f32, n, box, cell_start, run_start, runs, chunk_cells, cache, forces, shift_virials):
    """Pass 2 for chunk c: ``forces[c, d, k]`` (float64) and the shift part of the virial, sum S (x) F."""
    buffer = forces[c]
    buffer[:, :] = 0.0
    fx_all, fy_all, fz_all = buffer[0], buffer[1], buffer[2]
    cg = cache[c]
    lx, ly, lz = np.float32(box[0]), np.float32(box[1]), np.float32(box[2])
    w = np.zeros((3, 3))
    count = 0
    for a in range(chunk_cells[c], chunk_cells[c + 1]):
        start, end = cell_start[a], cell_start[a + 1]
        for i in range(start, end):
            for j in range(i + 1, end):
                px, py, pz = _pair_force(x32[i], y32[i], z32[i], f32[i], x32[j], y32[j], z32[j], f32[j], cg[count])
                count += 1
                fx_all[i] += np.float64(px)
                fy_all[i] += np.float64(py)
                fz_all[i] += np.float64(pz)
                fx_all[j] -= np.float64(px)
                fy_all[j] -= np.float64(py)
                fz_all[j] -= np.float64(pz)
        for g in range((end - start + GROUP - 1) // GROUP):
            i0, i1, i2, i3 = _group(start, end, g)
            i1 = i1 if i1 < end else n
            i2 = i2 if i2 < end else n
            i3 = i3 if i3 < end else n
            for q in range(run_start[a], run_start[a + 1]):
                j0 = cell_start[runs[q, 0]]
                length = cell_start[runs[q, 1] + 1] - j0
                if length == 0:
                    continue
                rounded = _rounded(length)
                sx, sy, sz = lx * np.float32(runs[q, 2]), ly * np.float32(runs[q, 3]), lz * np.float32(runs[q, 4])
                j1 = j0 + rounded
                rows = cg[count : count + GROUP * rounded]
                f = _block_force(
                    x32[i0] - sx, y32[i0] - sy, z32[i0] - sz, f32[i0], x32[i1] - sx, y32[i1] - sy, z32[i1] - sz, f32[i1],
                    x32[i2] - sx, y32[i2] - sy, z32[i2] - sz, f32[i2], x32[i3] - sx, y32[i3] - sy, z32[i3] - sz, f32[i3],
                    x32[j0:j1], y32[j0:j1], z32[j0:j1], f32[j0:j1],
                    rows[:rounded], rows[rounded : 2 * rounded], rows[2 * rounded : 3 * rounded], rows[3 * rounded :],
                    fx_all[j0:j1], fy_all[j0:j1], fz_all[j0:j1],
                )  # fmt: skip
                count += GROUP * rounded
                gx = gy = gz = 0.0
                for k, i in enumerate((i0, i1, i2, i3)):
                    fx, fy, fz = np.float64(f[3 * k]), np.float64(f[3 * k + 1]), np.float64(f[3 * k + 2])
                    fx_all[i] += fx
                    fy_all[i] += fy
                    fz_all[i] += fz
                    gx += fx
                    gy += fy
                    gz += fz
                # The run's force on the group, F, enters the virial as -S (x) F (see the module doc).
                s = (np.float64(sx), np.float64(sy), np.float64(sz))
                for d in range(3):
                    w[d, 0] += s[d] * gx
                    w[d, 1] += s[d] * gy
                    w[d, 2] += s[d] * gz
    shift_virials[c] = w


@numba.njit(parallel=True)
def _force_pass(x32, y32, z32, f32, n, box, cell_start, run_start, runs, chunk_cells, cache, forces, shift_virials):
    for c in numba.prange(chunk_cells.shape[0] - 1):
        _force_chunk(c, x32, y32, z32, f32, n, box, cell_start, run_start, runs, chunk_cells, cache, forces, shift_virials)


@numba.njit
def _padded_float32(values, n, pad, fill):
    out = np.empty(n + pad, np.float32)
    for k in range(n):
        out[k] = np.float32(values[k])
    out[n:] = np.float32(fill)
    return out


@numba.njit
def _finish(forces, x32, y32, z32, order, n):
    """Chunks' forces summed (fixed order), in particle order, and sum_i r_i (x) F_i."""
    out = np.empty((n, 3))
    w = np.zeros((3, 3))
    for k in range(n):
        fx = fy = fz = 0.0
        for c in range(forces.shape[0]):
            fx += forces[c, 0, k]
            fy += forces[c, 1, k]
            fz += forces[c, 2, k]
        out[order[k], 0], out[order[k], 1], out[order[k], 2] = fx, fy, fz
        rx, ry, rz = np.float64(x32[k]), np.float64(y32[k]), np.float64(z32[k])
        w[0, 0] += rx * fx
        w[0, 1] += rx * fy
        w[0, 2] += rx * fz
        w[1, 0] += ry * fx
        w[1, 1] += ry * fy
        w[1, 2] += ry * fz
        w[2, 0] += rz * fx
        w[2, 1] += rz * fy
        w[2, 2] += rz * fz
    return out, w


class BlockPassTrial(KernelDensityComputation):
    """``KernelDensityComputation`` with the trial's two float32 block passes (same phases, same profile)."""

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
        pad = LANES + 1  # the dummy at index n, and a run's rounding past the last particle
        with self._numba_threads():
            xs, ys, zs, order, cell_start = sort_into_cells(positions, box, n_cells)
            n, chunks = len(xs), self._n_chunks
            x32, y32, z32 = (_padded_float32(v, n, pad, FAR) for v in (xs, ys, zs))
            chunk_cells = np.searchsorted(cell_start, np.linspace(0, n, chunks + 1)[1:-1])
            chunk_cells = np.concatenate(([0], chunk_cells, [len(cell_start) - 1])).astype(np.int64)
            sizes, longest = _cache_sizes(cell_start, run_start, runs, chunk_cells)
            if getattr(self, "_rows", None) is None or self._rows.shape[1] < sizes.max():
                self._rows = np.empty((chunks, int(1.1 * sizes.max()) + 64), dtype=np.float32)
            # ramp[top - length + t] is 1 for t < length, 0 for the rounding lanes after it.
            ramp = np.concatenate((np.ones(longest, np.float32), np.zeros(LANES, np.float32)))
            mark("cell_list")
            nsum = np.empty((chunks, n + pad))
            _density_pass(x32, y32, z32, n, box, cell_start, run_start, runs, chunk_cells, ramp, cutoff2, w32, g32, nsum, self._rows)
            nsum = nsum.sum(axis=0)[:n]  # fixed order over chunks
            mark("density_pass")
            density = cw * (nsum + self._self_value)
            self.last_density = density
            energy = float(np.sum(self.fluid.f_ex(density)))
            fprime = _padded_float32(cw * self.fluid.p_ex(density) / density**2, n, pad, 0.0)
            mark("eos")
            forces, shift_virials = np.empty((chunks, 3, n + pad)), np.empty((chunks, 3, 3))
            _force_pass(x32, y32, z32, fprime, n, box, cell_start, run_start, runs, chunk_cells, self._rows, forces, shift_virials)
            mark("force_pass")
            forces, position_virial = _finish(forces, x32, y32, z32, order, n)
            self.last_virial = position_virial - shift_virials.sum(axis=0)
            mark("reduce")
        return energy, forces
