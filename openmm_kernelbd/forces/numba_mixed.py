"""The kernel-density EoS force in mixed precision: float32 pairs on 8 SIMD lanes, float64 sums.

The same model and the same two passes as ``numba_eos.py`` (whose class this
one extends: reading the State, the EoS step between the passes, the
reporters' hooks), with each pair's arithmetic in float32 so that LLVM
compiles the pair loops to 8-float AVX2 code, and a layout that gives those
loops long, contiguous runs of partners. docs/precision.md derives the error
this leaves and tests/test_numba_mixed.py checks it at that bound; the
timings are in docs/benchmarks/mixed_pass/.

The layout. Particles are sorted into cells of edge >= rc/2 (``cell_pass``,
x fastest), so an x-row of cells (fixed y and z cell, every x) is contiguous.
For each x-row, the 13 x-rows of its half stencil (its own and the 12 with a
larger (z, y) offset) are gathered once, x-major: for each x cell the own
row's cell first, then the 12 others. The half-stencil partners of every
particle of cell x are then the slots of x cells x-2 .. x+2, about 250 of them
at Nc = 128: one contiguous loop per particle, or two next to the periodic x
boundary, where the particle meets the cells at the row's other end with its x
shifted by a box length (no ghost cells are copied). Each loop is padded to a
multiple of ``PAD`` candidates with slots out of reach, so that it has no
remainder loop. A key per slot masks the
pairs the own row would count twice: the particle's index within the row for
own-row slots (counted when above the visiting particle's), +inf for the
other rows; through the boundary on the left the visiting key is above every
own-row slot (those pairs are counted from the row's other end), on the right
below all of them.

Units and precision. The pair loops work in units of rc, on Lucy's reduced
polynomials p(x) and q(x) = p'(x)/x, whose integer coefficients are exact in
float32 and compiled in (``P_COEFFICIENTS``); the scales A/rc^3 (the kernel
sums) and A/rc^4 (multiplying each slot's f', so that pass 2's forces come out
in kJ/mol/nm) and rc (the virial) are applied in double. The gathered
coordinates are float32, each multiplied by 1/rc in double and rounded once: x
as in the box (so its rounding grows with the box edge; a shifted x is shifted
in double, then rounded), y and z relative to one particle of the row.
Distances, x, p and q are float32; a particle's sum over one loop and a slot's
sum over one row's visits are float32; each particle's kernel sum and force
are float64 from there on, and so is the virial (each row's sum over its slots
of u (x) F, which equals the sum over its pairs of d (x) F, plus the box shift
times the force of the pairs met through the x boundary). Pass 1 caches q for
every candidate (zero where masked) in the order pass 2 visits them, and the
gathered rows, which pass 2 reads back.

It computes Lucy's kernel only (any other runs on the 'numba' backend) and,
for the layout, needs at least 5 cells per axis (box edges of at least 2.5 rc).
A smaller box is computed by the double-precision pass of ``numba_eos``
instead, call by call (a barostat may shrink the box across the limit); the
result is then exact to double precision, inside this backend's bound.
The result does not depend on the thread count: the rows are split into a
fixed number of chunks, summed in a fixed order.

Units: nm, kJ/mol, kJ/mol/nm.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import openmm

from ..fluid import Fluid
from ..kernels import LUCY, PolynomialKernel
from . import live
from .cell_pass import PAIR_FASTMATH, jit, run_chunks, sum_chunks
from .customgb import CW
from .numba_eos import KernelDensityComputation

#: Cells each particle reaches along x on either side (cells of edge >= rc/2).
REACH = 2
#: The fewest cells per axis the x-row layout works with: 2 REACH + 1 distinct cells.
MIN_CELLS = 2 * REACH + 1
#: Lucy's kernel in the reduced distance x = r/rc, the only kernel this backend computes:
#: w(r) = (A/rc^3) p(x), p = 1 - 6x^2 + 8x^3 - 3x^4, and w'(r)/r = (A/rc^5) q(x), q = p'(x)/x =
#: -12 + 24x - 12x^2 (kernels.LUCY). The pair loops work in units of rc, with these exact float32
#: coefficients and the cutoff x^2 < 1 compiled in. Against w's and w'/r's coefficients in nm,
#: rounded to float32 and passed at run time, that made the results closer to double precision
#: and the call no slower (docs/benchmarks/mixed_pass/README.md, session 15).
#: p without its zero linear term: p_0, then p_2, p_3, p_4 (``_density_pairs``).
P_COEFFICIENTS = tuple(np.float32(c) for k, c in enumerate(LUCY.coefficients) if k != 1)
Q_COEFFICIENTS = tuple(np.float32(k * c) for k, c in enumerate(LUCY.coefficients) if k >= 2)
ONE = np.float32(1.0)
#: The key of every slot outside the own row: above every visiting particle's key.
BIG = np.float32(3.0e38)
#: A visiting particle's key for the partners it meets through the x boundary on the left
#: (cells at the row's far end): above every own-row slot's key, whose pairs the own row
#: counts from its other end, and below the other rows' BIG.
LEFT_KEY = np.float32(1.0e30)
#: Rows of the gathered arrays start this many float32s apart modulo 4 KiB (1088
#: bytes): arrays the pair loops read at the same index then never share a 4 KiB offset,
#: at which the CPU's check of loads against earlier stores stalls (4K aliasing).
STAGGER = 272
#: Each loop of a particle runs over a multiple of PAD candidates, the 16 floats of the main
#: loop LLVM makes of it (8 lanes, unrolled twice). The remainder loops, entered with a trip
#: count that changes from one particle to the next, cost more than the extra candidates
#: (docs/benchmarks/mixed_pass/README.md, session 15). The extra candidates add zeros: the
#: slots that follow a run lie in x blocks at least two cell edges (>= rc) beyond the
#: particle's cell, and the PAD slots after each gathered row have the key -BIG, which
#: masks them for every visiting key, and finite coordinates (pass 2 multiplies them by 0).
PAD = 16


def row_table(n_cells) -> np.ndarray:
    """For each x-row (cy, cz), row index cz ny + cy: the 13 rows of its half stencil, own row first.

    Rows ``(first cell, y image, z image)``, images in box lengths: the own row,
    then the (z, y) offsets (0, 1), (0, 2) and (1 or 2, -2 .. 2).
    """
    nx, ny, nz = (int(n) for n in n_cells)
    offsets = [(0, 0), (1, 0), (2, 0)] + [(oy, oz) for oz in (1, 2) for oy in range(-REACH, REACH + 1)]
    table = np.empty((ny * nz, len(offsets), 3), dtype=np.int64)
    for cz in range(nz):
        for cy in range(ny):
            for k, (oy, oz) in enumerate(offsets):
                ty, tz = cy + oy, cz + oz
                table[cz * ny + cy, k] = ((tz % nz) * ny + ty % ny) * nx, ty // ny, tz // nz
    return table


@jit()
def _staggered(rows, length):
    """A (rows, >= length) float32 array whose rows are offset as ``STAGGER`` says."""
    stride = (length + 1023) // 1024 * 1024 + STAGGER
    return np.empty((rows, stride), np.float32)


@jit()
def _slot_counts(cell_start, table, nx, chunk_rows):
    """Per chunk, the slots its rows gather, each row followed by PAD slots, and the most of one row.

    An x-row's cells are consecutive in cell order, so each of the 13 rows a row gathers
    counts with two lookups.
    """
    chunks = chunk_rows.shape[0] - 1
    slots = np.zeros(chunks, dtype=np.int64)
    most = 0
    for c in range(chunks):
        for row in range(chunk_rows[c], chunk_rows[c + 1]):
            row_slots = 0
            for k in range(table.shape[1]):
                first_cell = table[row, k, 0]
                row_slots += cell_start[first_cell + nx] - cell_start[first_cell]
            most = max(most, row_slots + PAD)
            slots[c] += row_slots + PAD
    return slots, most


@jit()
def _gather_row(row, xs, ys, zs, box, inverse_rc, nx, cell_start, table, gx, gy, gz, key, gj, slot_start):
    """Gather x-row ``row``'s 13 rows of cells (module docstring); returns the slot count.

    ``slot_start[x]`` is the first slot of x block x (the 13 cells at x). Coordinates in units
    of rc (``inverse_rc`` = 1/rc), multiplied in double and rounded once.
    """
    ly, lz = box[1], box[2]
    first = cell_start[table[row, 0, 0]]  # the row's first particle: the keys count from it
    origin = min(first, xs.shape[0] - 1)  # any particle will do as the origin (the row may be empty)
    y0, z0 = ys[origin], zs[origin]
    rows = table.shape[1]
    m = 0
    for cx in range(nx):
        slot_start[cx] = m
        for k in range(rows):
            cell = table[row, k, 0] + cx
            # the row's periodic image and origin: computed here, not in arrays made per row
            sy, sz = ly * table[row, k, 1] - y0, lz * table[row, k, 2] - z0
            # A cell holds about 4 particles: indexed copies, on unsigned indices (numba
            # then skips its negative-index wraparound), measured faster than slices.
            slot = np.uint64(m)
            for j in range(np.uint64(cell_start[cell]), np.uint64(cell_start[cell + 1])):
                gx[slot] = np.float32(xs[j] * inverse_rc)
                gy[slot] = np.float32((ys[j] + sy) * inverse_rc)
                gz[slot] = np.float32((zs[j] + sz) * inverse_rc)
                gj[slot] = np.int32(j)
                slot += np.uint64(1)
            m = np.int64(slot)
    slot_start[nx] = m
    key[:m] = BIG
    for cx in range(nx):  # the own row's slots, first in each block: their index in the row
        cell = table[row, 0, 0] + cx
        start = cell_start[cell]
        for t in range(cell_start[cell + 1] - start):
            key[slot_start[cx] + t] = np.float32(start + t - first)
    return m


@jit(inline="always")
def _candidates(cx, nx, slot_start):
    """The candidate slots of the particles of cell cx: the blocks x = cx - 2 .. cx + 2, as a
    direct run ``lo:hi`` and a run ``wlo:whi`` through the periodic x boundary.

    ``side`` is -1 when the wrapped blocks lie left of x = 0 (at the row's end), +1 when they
    lie past x = nx - 1 (at its start), 0 when there are none (``wlo == whi``). A particle
    meets the wrapped run with its x shifted by ``-side`` box lengths.
    """
    first, last = cx - REACH, cx + REACH
    lo, hi = slot_start[max(first, 0)], slot_start[min(last, nx - 1) + 1]
    if first < 0:
        return lo, hi, slot_start[nx + first], slot_start[nx], -1
    if last >= nx:
        return lo, hi, slot_start[0], slot_start[last - nx + 1], 1
    return lo, hi, lo, lo, 0


@jit(inline="always", fastmath=PAIR_FASTMATH)
def _density_pairs(xi, yi, zi, ki, px, py, pz, pk, pw, out):
    """p summed over one particle's candidates (returned) and added to each; q into ``out``.

    Reduced units (``P_COEFFICIENTS``). Both are zero beyond x = 1 and where the key masks the
    pair. p has no linear term, so p = p_0 + x^2 (p_2 + p_3 x + p_4 x^2) reuses x^2 and takes
    one multiply-add less than Horner's scheme over all of them.
    """
    zero = np.float32(0.0)
    ni = zero
    for t in range(px.shape[0]):
        dx = xi - px[t]
        dy = yi - py[t]
        dz = zi - pz[t]
        x2 = dx * dx + dy * dy + dz * dz
        x = np.sqrt(x2)
        counted = (x2 < ONE) & (pk[t] > ki)
        w = P_COEFFICIENTS[0] + x2 * (P_COEFFICIENTS[1] + x * (P_COEFFICIENTS[2] + x * P_COEFFICIENTS[3]))
        w = w if counted else zero
        g = Q_COEFFICIENTS[0] + x * (Q_COEFFICIENTS[1] + x * Q_COEFFICIENTS[2])
        out[t] = g if counted else zero
        ni += w
        pw[t] += w
    return ni


@jit(fastmath=PAIR_FASTMATH)
def _density_chunk(c, xs, ys, zs, box, inverse_rc, nx, cell_start, table, chunk_rows, nsum, cache, gathered, block_start, row_offset, needed):
    """Pass 1 for the rows of chunk c: ``nsum[c]`` (float64, cell order, p summed: w without A/rc^3),
    the cache of q (w'/r without A/rc^5) and the gathered rows.

    ``needed[c]`` is the cache entries the chunk wanted. Past the cache's capacity it stops
    computing pairs and only counts them: the caller then grows the cache and runs it again.
    """
    buffer = nsum[c]
    buffer[:] = 0.0
    cg = cache[c]
    capacity = cg.shape[0]
    zero = np.float32(0.0)
    count = 0
    offset = 0
    for row in range(chunk_rows[c], chunk_rows[c + 1]):
        gx, gy, gz = gathered[0, c, offset:], gathered[1, c, offset:], gathered[2, c, offset:]
        gj = gathered[3, c, offset:].view(np.int32)
        key, gw = gathered[4, c, offset:], gathered[5, c, offset:]
        slot_start = block_start[row]
        m = _gather_row(row, xs, ys, zs, box, inverse_rc, nx, cell_start, table, gx, gy, gz, key, gj, slot_start)
        row_offset[row] = offset
        offset += m + PAD
        gw[: m + PAD] = zero
        gx[m : m + PAD] = zero  # the PAD slots after the row: masked, finite
        gy[m : m + PAD] = zero
        gz[m : m + PAD] = zero
        key[m : m + PAD] = -BIG
        for cx in range(nx):
            own = slot_start[cx]
            cell = table[row, 0, 0] + cx
            lo, hi, wlo, whi, side = _candidates(cx, nx, slot_start)
            k, wk = hi - lo, whi - wlo
            kp, wkp = (k + PAD - 1) // PAD * PAD, (wk + PAD - 1) // PAD * PAD  # runs padded with slots out of reach
            hi, whi = lo + kp, wlo + wkp
            # the cell's particles share their candidates: the slices are made once
            px, py, pz, pk, pw = gx[lo:hi], gy[lo:hi], gz[lo:hi], key[lo:hi], gw[lo:hi]
            qx, qy, qz, qk, qw = gx[wlo:whi], gy[wlo:whi], gz[wlo:whi], key[wlo:whi], gw[wlo:whi]
            wrapped_key = LEFT_KEY if side < 0 else -BIG  # left: not the own row's slots; right: all
            for p in range(cell_start[cell + 1] - cell_start[cell]):
                s = own + p
                if count + kp + wkp > capacity:
                    count += kp + wkp
                    continue
                ni = _density_pairs(gx[s], gy[s], gz[s], key[s], px, py, pz, pk, pw, cg[count : count + kp])
                count += kp
                if wk:
                    # x shifted in double from the sorted coordinate, then rounded once
                    xi = np.float32((xs[gj[s]] - side * box[0]) * inverse_rc)
                    ni += _density_pairs(xi, gy[s], gz[s], wrapped_key, qx, qy, qz, qk, qw, cg[count : count + wkp])
                    count += wkp
                gw[s] += ni
        for t in range(m):
            buffer[gj[t]] += np.float64(gw[t])
    needed[c] = count


@jit(parallel=True)
def _density_pass(xs, ys, zs, box, inverse_rc, nx, cell_start, table, chunk_rows, nsum, cache, gathered, block_start, row_offset, needed):
    for c in numba.prange(chunk_rows.shape[0] - 1):
        _density_chunk(c, xs, ys, zs, box, inverse_rc, nx, cell_start, table, chunk_rows, nsum, cache, gathered, block_start, row_offset, needed)


@jit(inline="always", fastmath=PAIR_FASTMATH)
def _force_pairs(xi, yi, zi, fpi, qx, qy, qz, qf, gg, bx, by, bz):
    """The force on one particle from its candidates (returned) and minus it on each of them."""
    zero = np.float32(0.0)
    fx = zero
    fy = zero
    fz = zero
    for t in range(qx.shape[0]):
        s = -(fpi + qf[t]) * gg[t]
        px = s * (xi - qx[t])
        py = s * (yi - qy[t])
        pz = s * (zi - qz[t])
        fx += px
        fy += py
        fz += pz
        bx[t] -= px
        by[t] -= py
        bz[t] -= pz
    return fx, fy, fz


@jit(inline="always")
def _slot_forces(buffer, gj, gx, gy, gz, ax, ay, az, m):
    """Add slots 0..m-1's float32 forces into their particles' float64 ``buffer`` rows and return
    the slots' virial sum u (x) F as (xx, yy, zz, xy, xz, yz).

    That sum equals the sum over the gathered pairs of d (x) F: each pair added +F and -F
    to two slots, and d is the difference of their coordinates u. Two loops, the virial's
    first: alone it compiles to SIMD. Against both sums in one loop the call was 1.8 %
    faster at N = 2000 and 0.7 % at 16 000 (docs/benchmarks/mixed_pass/fixed_costs/virial_first/).
    """
    wxx = wyy = wzz = wxy = wxz = wyz = 0.0
    for t in range(m):
        fx, fy, fz = np.float64(ax[t]), np.float64(ay[t]), np.float64(az[t])
        ux, uy, uz = np.float64(gx[t]), np.float64(gy[t]), np.float64(gz[t])
        wxx += ux * fx
        wyy += uy * fy
        wzz += uz * fz
        wxy += ux * fy
        wxz += ux * fz
        wyz += uy * fz
    for t in range(m):
        j = gj[t]
        buffer[j, 0] += np.float64(ax[t])
        buffer[j, 1] += np.float64(ay[t])
        buffer[j, 2] += np.float64(az[t])
    return wxx, wyy, wzz, wxy, wxz, wyz


@jit(fastmath=PAIR_FASTMATH)
def _force_chunk(c, xs, lx, inverse_rc, force_scale, nx, cell_start, table, chunk_rows, fprime, cache, gathered, block_start, row_offset, forces, virials):
    """Pass 2 for the rows of chunk c: ``forces[c]`` (float64, cell order, kJ/mol/nm) and the chunk's
    virial in units of rc (its pairs' d in reduced units).

    Each slot's f' is multiplied by ``force_scale`` = A/rc^4 (in double, then rounded), so that
    -(f'_i + f'_j) q(x) d/rc, the pair's force in reduced units, is the force in kJ/mol/nm.
    """
    buffer = forces[c]
    buffer[:, :] = 0.0
    cg = cache[c]
    zero = np.float32(0.0)
    wxx = wyy = wzz = wxy = wxz = wyz = 0.0
    count = 0
    for row in range(chunk_rows[c], chunk_rows[c + 1]):
        slot_start = block_start[row]
        offset, m = row_offset[row], block_start[row, nx]
        gx, gy, gz = gathered[0, c, offset : offset + m + PAD], gathered[1, c, offset : offset + m + PAD], gathered[2, c, offset : offset + m + PAD]
        gj = gathered[3, c, offset : offset + m].view(np.int32)
        # Rows 4-7 held pass 1's keys and sums: now f' and the slots' forces.
        gf, ax, ay, az = gathered[4, c, offset:], gathered[5, c, offset:], gathered[6, c, offset:], gathered[7, c, offset:]
        for t in range(m):
            gf[t] = np.float32(fprime[gj[t]] * force_scale)
        ax[:m] = zero
        ay[:m] = zero
        az[:m] = zero
        for cx in range(nx):
            own = slot_start[cx]
            cell = table[row, 0, 0] + cx
            lo, hi, wlo, whi, side = _candidates(cx, nx, slot_start)
            k, wk = (hi - lo + PAD - 1) // PAD * PAD, (whi - wlo + PAD - 1) // PAD * PAD  # as pass 1's: its cache is 0 there
            hi, whi = lo + k, wlo + wk
            qx, qy, qz, qf, bx, by, bz = gx[lo:hi], gy[lo:hi], gz[lo:hi], gf[lo:hi], ax[lo:hi], ay[lo:hi], az[lo:hi]
            rx, ry, rz, rf, cx_, cy_, cz_ = gx[wlo:whi], gy[wlo:whi], gz[wlo:whi], gf[wlo:whi], ax[wlo:whi], ay[wlo:whi], az[wlo:whi]
            shift = -side * lx  # nm
            reduced_shift = shift * inverse_rc  # in units of rc, as the slots' coordinates and the virial sums
            for p in range(cell_start[cell + 1] - cell_start[cell]):
                s = own + p
                fx, fy, fz = _force_pairs(gx[s], gy[s], gz[s], gf[s], qx, qy, qz, qf, cg[count : count + k], bx, by, bz)
                count += k
                if wk:
                    xi = np.float32((xs[gj[s]] + shift) * inverse_rc)
                    hx, hy, hz = _force_pairs(xi, gy[s], gz[s], gf[s], rx, ry, rz, rf, cg[count : count + wk], cx_, cy_, cz_)
                    count += wk
                    fx, fy, fz = fx + hx, fy + hy, fz + hz
                    # these pairs' d is (u_i + shift) - u_j: the slots' sum below misses shift (x) F
                    wxx += reduced_shift * np.float64(hx)
                    wxy += reduced_shift * np.float64(hy)
                    wxz += reduced_shift * np.float64(hz)
                ax[s] += fx
                ay[s] += fy
                az[s] += fz
        v = _slot_forces(buffer, gj, gx, gy, gz, ax, ay, az, m)
        wxx, wyy, wzz, wxy, wxz, wyz = wxx + v[0], wyy + v[1], wzz + v[2], wxy + v[3], wxz + v[4], wyz + v[5]
    virials[c, 0, 0], virials[c, 1, 1], virials[c, 2, 2] = wxx, wyy, wzz
    virials[c, 0, 1], virials[c, 0, 2], virials[c, 1, 2] = wxy, wxz, wyz
    virials[c, 1, 0], virials[c, 2, 0], virials[c, 2, 1] = wxy, wxz, wyz


@jit(parallel=True)
def _force_pass(xs, lx, inverse_rc, force_scale, nx, cell_start, table, chunk_rows, fprime, cache, gathered, block_start, row_offset, forces, virials):
    for c in numba.prange(chunk_rows.shape[0] - 1):
        _force_chunk(c, xs, lx, inverse_rc, force_scale, nx, cell_start, table, chunk_rows, fprime, cache, gathered, block_start, row_offset, forces, virials)


class MixedPrecisionComputation(KernelDensityComputation):
    """``KernelDensityComputation`` with float32 pair arithmetic (module docstring; docs/precision.md).

    Same arguments, same outputs (energy [kJ/mol], forces [kJ/mol/nm] in the
    caller's particle order, ``last_virial``), within the bound of docs/precision.md
    of the double-precision computation. ``kernel`` must be Lucy's (``P_COEFFICIENTS``).
    """

    def __init__(self, fluid: Fluid, kernel: PolynomialKernel, cutoff: float, threads: int | None = None):
        super().__init__(fluid, kernel, cutoff, threads)
        if tuple(kernel.coefficients) != tuple(LUCY.coefficients):
            raise ValueError(
                f"the mixed-precision backend computes Lucy's kernel, its coefficients compiled in; "
                f"{kernel.name!r} (coefficients {tuple(kernel.coefficients)}) is not Lucy's: use the 'numba' backend"
            )
        rc = self.cutoff
        # the reduced units' scales (module docstring): w = (A/rc^3) p, and A/rc^4 multiplies f'
        self._inverse_rc, self._w_scale, self._force_scale = 1.0 / rc, kernel.normalization / rc**3, kernel.normalization / rc**4
        self._row_grid = None
        self._row_cells = None
        self._gathered = None  # the gathered rows, sized on the first call (_density_sums)
        self._cache32 = None  # pass 1's w'/r per candidate, grown as a call needs

    def _setup(self, n_cells):
        """What depends on the grid only, made once per grid."""
        if self._row_grid != tuple(n_cells):
            table = row_table(n_cells)
            nx, rows, chunks = int(n_cells[0]), len(table), self._n_chunks
            self._row_grid = tuple(n_cells)
            self._rows = (
                table, nx, np.linspace(0, rows, chunks + 1).round().astype(np.int64),
                np.empty((rows, nx + 1), dtype=np.int64), np.empty(rows, dtype=np.int64),
            )  # fmt: skip
        return self._rows

    def _density_sums(self, sorted_positions, cell_start, box, n_cells):
        self._row_cells = None
        if min(n_cells) < MIN_CELLS:  # too few cells for the rows: the double-precision passes (module docstring)
            return super()._density_sums(sorted_positions, cell_start, box, n_cells)
        table, nx, chunk_rows, block_start, row_offset = self._setup(n_cells)
        chunks = self._n_chunks
        slots, most = _slot_counts(cell_start, table, nx, chunk_rows)
        if self._gathered is None or self._gathered.shape[2] < slots.max() + most:
            # x, y, z (float32), the particle index (int32, in the float32 array), then pass 1's
            # keys and kernel sums, which pass 2 overwrites with f' and the slots' forces.
            self._gathered = _staggered(8 * chunks, int(1.1 * slots.max()) + most).reshape(8, chunks, -1)
        if self._cache32 is None:
            # each particle's candidates: 5 x 13 cells of the mean occupancy, and some room
            per_cell = len(sorted_positions[0]) / float(np.prod(n_cells))
            self._cache32 = np.empty((chunks, int(1.3 * 65 * per_cell * len(sorted_positions[0]) / chunks) + 64), dtype=np.float32)
        nsum = np.empty((chunks, len(sorted_positions[0])))
        needed = np.zeros(chunks, dtype=np.int64)
        while True:
            run_chunks(_density_pass, _density_chunk, chunks, *sorted_positions, box, self._inverse_rc, nx, cell_start, table, chunk_rows, nsum, self._cache32, self._gathered, block_start, row_offset, needed)
            if needed.max() <= self._cache32.shape[1]:
                break
            self._cache32 = np.empty((chunks, int(1.2 * needed.max()) + 64), dtype=np.float32)
        self._row_cells = (cell_start, sorted_positions[0], float(box[0]))  # what pass 2 reads with the gathered rows
        total = sum_chunks(nsum)  # fixed order over chunks
        total *= self._w_scale  # p summed, in units of A/rc^3
        return total

    def _sorted_forces(self, fprime):
        if self._row_cells is None:
            return super()._sorted_forces(fprime)
        table, nx, chunk_rows, block_start, row_offset = self._rows
        forces = np.empty((self._n_chunks, len(fprime), 3))
        virials = np.empty((self._n_chunks, 3, 3))
        cell_start, xs, lx = self._row_cells
        run_chunks(_force_pass, _force_chunk, self._n_chunks, xs, lx, self._inverse_rc, self._force_scale, nx, cell_start, table, chunk_rows, fprime, self._cache32, self._gathered, block_start, row_offset, forces, virials)
        return forces, virials.sum(axis=0) * self.cutoff  # the pairs' d in nm


def mixed_precision_python_force(fluid: Fluid, kernel: PolynomialKernel, cutoff: float, cw: float = 1.0, threads: int | None = None) -> openmm.PythonForce:
    """``numba_eos.kernel_density_python_force`` computed in mixed precision (``MixedPrecisionComputation``)."""
    if not (isinstance(cw, (int, float)) and math.isfinite(cw) and cw > 0):
        raise ValueError(f"cw must be a positive number, got {cw!r}")
    computation = MixedPrecisionComputation(fluid, kernel, cutoff, threads)
    force = live.tag(openmm.PythonForce(computation, {CW: float(cw)}), computation)
    force.setName("KernelDensityEoSMixed")
    force.setUsesPeriodicBoundaryConditions(True)
    return force
