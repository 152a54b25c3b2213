"""A trial for issue 24: both EoS passes over a GROMACS-style list of 4x4 cluster pairs.

The package's numba pass (``forces/cell_pass.py``, ``forces/numba_eos.py``)
gathers each cell's half stencil, tests 3.7 candidates per pair, compacts the
pairs within rc with a scalar store per candidate and caches (j, d, w'/r) per
pair for pass 2. This script times, against it and interleaved in one process,
the layout of GROMACS's CPU kernels (Pall & Hess 2013):

- particles are sorted into columns of the x-y plane (edge about the cube root
  of 4 particles' volume), by z inside each column, and cut into clusters of 4
  consecutive particles; the last cluster of a column is padded with dummy
  particles, each far from everything and from each other (so every dummy lane
  falls beyond rc and no extra mask is needed);
- a list of cluster pairs whose bounding boxes are closer than rc is built on
  every call (half list: each unordered pair of clusters once, at the one
  periodic image that can be in range, given as a shift added to cluster i;
  two images where a pair of tall clusters reaches both);
- both passes run over that list as dense 4x4 blocks: the 4 particles of
  cluster j in the 4 lanes of an AVX2 register, the 4 particles of cluster i
  broadcast one after the other, w and w'/r masked to zero beyond rc (and, in
  a cluster's pair with itself, for the lanes j <= i). The j sums and forces
  are read and written as 4 contiguous doubles: no gather, no scatter, no
  compaction.

Pass 2 either reads w'/r from a cache of 16 doubles per block written by pass 1
(``block cache``; the displacements are recomputed, 3 subtractions per lane) or
recomputes everything, sqrt and polynomial included (``recompute``). Both are
timed. The virial is summed per lane from d (x) F, as in the package.

One chunk (no prange: the timings are on one thread; a threaded version would
need per-thread j buffers, as the package has). Only the Lucy kernel (w'/r a
polynomial) and boxes of at least about 4 rc, which the scenes timed here have.
The trial lives here, not in the package (docs/benchmarks/cluster_pass/).

    NUMBA_NUM_THREADS=1 python benchmarks/bench_cluster_pass.py --out docs/benchmarks/cluster_pass
    python benchmarks/bench_cluster_pass.py --quick --out /tmp/cluster_pass      # smoke run (tests)

Writes ``cluster_pass.md`` and ``cluster_pass.csv`` to ``--out``.
"""

from __future__ import annotations

import datetime
import math
import os
import re
import statistics
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numba
import numpy as np

from openmm_kernelbd.forces.cell_pass import PAIR_FASTMATH, sort_into_cells
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scripting import script_parser, write_csv

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pair_pass import cached_pairs, scene  # noqa: E402

REPOSITORY = Path(__file__).resolve().parents[1]

#: Particles per cluster: one AVX2 register of doubles.
CLUSTER = 4

#: Dummy particle k sits at (-DUMMY_FAR - DUMMY_STEP k) on every axis: 1e3 nm from any other
#: dummy and 1e7 nm from every real particle, so that its lanes are beyond rc at every
#: periodic shift (which is a few box lengths at most); coordinates of 1e7 nm still hold
#: 2e-9 nm, and w is finite there (the value is masked to zero anyway).
DUMMY_FAR = 1.0e7
DUMMY_STEP = 1.0e3

# No on-disk cache: inspect_asm needs the compiled module of this process.
jit = numba.njit(fastmath=PAIR_FASTMATH)


@contextmanager
def slp_vectorize():
    """Compile what is compiled inside the block with LLVM's SLP vectoriser on.

    numba switches it off by default (``NUMBA_SLP_VECTORIZE=0``) and reads the setting each
    time it optimises a new function, so the trial turns it on only around its own kernels'
    first calls: the package's kernels are compiled (or loaded) as always. The SLP vectoriser
    is what packs the 4 lanes of a block into one ymm register (see the blocks below).
    """
    previous = numba.config.SLP_VECTORIZE
    numba.config.SLP_VECTORIZE = 1
    try:
        yield
    finally:
        numba.config.SLP_VECTORIZE = previous


# A copy of cell_pass.horner that numba inlines: the block loops stay free of calls.
@numba.njit(inline="always", fastmath=PAIR_FASTMATH)
def _horner(coefficients, r):
    value = coefficients[-1]
    for k in range(len(coefficients) - 2, -1, -1):
        value = value * r + coefficients[k]
    return value


# -- clusters and the cluster-pair list --------------------------------------------


@jit
def build_clusters(positions, box, n_columns, z_bins):
    """Wrap, sort into x-y columns and by z inside each column, cut into clusters of 4.

    Returns per-cluster coordinates ``cx, cy, cz`` (n_clusters, 4) (dummies far
    away), ``slot_particle`` (4 n_clusters: the particle in each slot, -1 for
    a dummy), ``column_start`` (n_columns + 1 cluster offsets), ``column_of``
    (each cluster's column) and ``bounds`` (n_clusters, 6: x, y, z lower then
    upper bounds over the cluster's real particles).
    """
    n = positions.shape[0]
    ncx, ncy = n_columns[0], n_columns[1]
    lx, ly, lz = box[0], box[1], box[2]
    wrapped = np.empty((n, 3))
    key = np.empty(n, dtype=np.int64)
    counts = np.zeros(ncx * ncy * z_bins + 1, dtype=np.int64)
    for i in range(n):
        for d in range(3):
            length = box[d]
            x = positions[i, d] - length * math.floor(positions[i, d] / length)
            if x >= length:  # x/length rounded up to 1
                x = 0.0
            wrapped[i, d] = x
        kx = min(int(wrapped[i, 0] * ncx / lx), ncx - 1)
        ky = min(int(wrapped[i, 1] * ncy / ly), ncy - 1)
        kz = min(int(wrapped[i, 2] * z_bins / lz), z_bins - 1)
        key[i] = (ky * ncx + kx) * z_bins + kz
        counts[key[i] + 1] += 1
    for k in range(ncx * ncy * z_bins):
        counts[k + 1] += counts[k]
    # Counting sort by (column, z bin): O(N); a column is then nearly sorted by z.
    particle_start = counts[::z_bins].copy()  # each column's first sorted particle
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[counts[key[i]]] = i
        counts[key[i]] += 1
    # Insertion sort by z inside each column (few moves: only inside a z bin), so that
    # consecutive clusters have ordered z bounds and the list search can bisect.
    n_cols = ncx * ncy
    for c in range(n_cols):
        for p in range(particle_start[c] + 1, particle_start[c + 1]):
            i = order[p]
            z = wrapped[i, 2]
            q = p - 1
            while q >= particle_start[c] and wrapped[order[q], 2] > z:
                order[q + 1] = order[q]
                q -= 1
            order[q + 1] = i
    column_start = np.zeros(n_cols + 1, dtype=np.int64)
    for c in range(n_cols):
        m = particle_start[c + 1] - particle_start[c]
        column_start[c + 1] = column_start[c] + (m + CLUSTER - 1) // CLUSTER
    n_clusters = column_start[n_cols]
    cx = np.empty((n_clusters, CLUSTER))
    cy = np.empty((n_clusters, CLUSTER))
    cz = np.empty((n_clusters, CLUSTER))
    slot_particle = np.full(n_clusters * CLUSTER, -1, dtype=np.int64)
    column_of = np.empty(n_clusters, dtype=np.int64)
    bounds = np.empty((n_clusters, 6))
    for c in range(n_cols):
        first, last = particle_start[c], particle_start[c + 1]
        for k in range(column_start[c], column_start[c + 1]):
            column_of[k] = c
            for d in range(3):
                bounds[k, d] = np.inf
                bounds[k, 3 + d] = -np.inf
            for t in range(CLUSTER):
                p = first + (k - column_start[c]) * CLUSTER + t
                slot = k * CLUSTER + t
                if p < last:
                    i = order[p]
                    slot_particle[slot] = i
                    x, y, z = wrapped[i, 0], wrapped[i, 1], wrapped[i, 2]
                    cx[k, t], cy[k, t], cz[k, t] = x, y, z
                    bounds[k, 0], bounds[k, 3] = min(bounds[k, 0], x), max(bounds[k, 3], x)
                    bounds[k, 1], bounds[k, 4] = min(bounds[k, 1], y), max(bounds[k, 4], y)
                    bounds[k, 2], bounds[k, 5] = min(bounds[k, 2], z), max(bounds[k, 5], z)
                else:
                    far = -DUMMY_FAR - DUMMY_STEP * slot
                    cx[k, t], cy[k, t], cz[k, t] = far, far, far
    return cx, cy, cz, slot_particle, column_start, column_of, bounds


@numba.njit(inline="always")
def _gap(lower_i, upper_i, lower_j, upper_j):
    """The distance between two intervals along one axis (0 when they overlap)."""
    # Selects, not max(): numba's max() handles NaN with branches, which mispredict here.
    a = lower_j - upper_i
    b = lower_i - upper_j
    a = a if a > b else b
    return a if a > 0.0 else 0.0


@jit
def build_pairs(n_columns, reach, column_start, bounds, box, cutoff, list_start, list_j, shifts):
    """The half list of cluster pairs whose bounding boxes are closer than ``cutoff``.

    Cluster i's partners are ``list_j[list_start[i]:list_start[i + 1]]``, each
    with ``shifts[e]``, the vector to add to cluster i's coordinates so that
    d = r_i + shift - r_j is the minimum image. Column offsets are a half
    stencil in x-y (each unordered pair of columns once; distinct because every
    axis has at least 2 reach + 1 columns), and in the own column only
    partners j >= i. Along z each of the three images has a window of the
    j column's clusters, which are in z order, as are the i clusters of a
    column: so the window's two ends only move up while i goes up the column
    (O(1) per i cluster and image; bisecting each window with np.searchsorted
    took 5.8 ns per pair at N = 2000, this 3.2, of which the window ends 0.9 and
    the candidate tests the rest). A pair of tall clusters may be listed at two z images: harmless,
    since with every edge above 2 rc a particle pair is inside rc at one image at
    most (the other image's lanes are masked). Returns the number of pairs
    found; more than ``list_j``'s capacity means the list is incomplete and the
    caller must grow it and call again.
    """
    ncx, ncy = n_columns[0], n_columns[1]
    lx, ly, lz = box[0], box[1], box[2]
    cutoff2 = cutoff * cutoff
    capacity = list_j.shape[0]
    n_offsets = 1 + reach + reach * (2 * reach + 1)
    # Per offset: the j column and the x, y shifts; per offset and image: the window [lo, hi).
    column_j = np.empty(n_offsets, dtype=np.int64)
    shift_xy = np.empty((n_offsets, 2))
    lo = np.empty((n_offsets, 3), dtype=np.int64)
    hi = np.empty((n_offsets, 3), dtype=np.int64)
    lower, upper = bounds[:, :3].copy(), bounds[:, 3:].copy()
    count = 0
    for ay in range(ncy):
        for ax in range(ncx):
            o = 0
            for oy in range(0, reach + 1):
                for ox in range(-reach, reach + 1):
                    if oy == 0 and ox < 0:
                        continue
                    bx, by = ax + ox, ay + oy
                    # j's column at the image the offset reaches; the shift moves i instead.
                    column_j[o] = (by % ncy) * ncx + bx % ncx
                    shift_xy[o, 0] = -lx * math.floor(bx / ncx)
                    shift_xy[o, 1] = -ly * math.floor(by / ncy)
                    for k in range(3):
                        lo[o, k] = hi[o, k] = column_start[column_j[o]]
                    o += 1
            col = ay * ncx + ax
            for ci in range(column_start[col], column_start[col + 1]):
                list_start[ci] = count
                xl, yl, zl, xu, yu, zu = bounds[ci, 0], bounds[ci, 1], bounds[ci, 2], bounds[ci, 3], bounds[ci, 4], bounds[ci, 5]
                # The z images that can be in range: i shifted down by lz (k = 0) only near the
                # top of the box, up (k = 2) only near the bottom (a small gain at N = 2000, where
                # the box is 4 rc and half the clusters are within rc of a z face).
                k_first = 0 if zu + cutoff > lz else 1
                k_last = 3 if zl < cutoff else 2
                for o in range(n_offsets):
                    last = column_start[column_j[o] + 1]
                    sx, sy = shift_xy[o, 0], shift_xy[o, 1]
                    gx_lo, gx_hi, gy_lo, gy_hi = xl + sx, xu + sx, yl + sy, yu + sy
                    for k in range(k_first, k_last):
                        sz = lz * (k - 1)  # j at its image z - sz
                        a = lo[o, k]
                        while a < last and upper[a, 2] <= zl + sz - cutoff:
                            a += 1
                        lo[o, k] = a
                        b = max(hi[o, k], a)
                        while b < last and lower[b, 2] < zu + sz + cutoff:
                            b += 1
                        hi[o, k] = b
                        if o == 0:
                            a = max(a, ci)  # own column: each pair once, from its lower cluster
                        if count + (b - a) > capacity:
                            count += b - a  # too small: the caller grows the list and calls again
                            continue
                        gz_lo, gz_hi = zl + sz, zu + sz
                        for cj in range(a, b):
                            # Written without a branch (the test fails about a third of the time).
                            dx = _gap(gx_lo, gx_hi, lower[cj, 0], upper[cj, 0])
                            dy = _gap(gy_lo, gy_hi, lower[cj, 1], upper[cj, 1])
                            dz = _gap(gz_lo, gz_hi, lower[cj, 2], upper[cj, 2])
                            list_j[count] = cj
                            shifts[count, 0], shifts[count, 1], shifts[count, 2] = sx, sy, sz
                            count += dx * dx + dy * dy + dz * dz < cutoff2
    list_start[column_start[ncx * ncy]] = count
    return count


# -- the two passes as 4x4 blocks ------------------------------------------------
#
# Each block is written lane by lane (4 statements, one per particle of cluster j)
# rather than as a loop over a slice: LLVM's loop vectoriser skips loops of 4 trips, and
# its SLP vectoriser then packs the 4 isomorphic statements into ymm instructions only if
# every load of cluster j comes before the block's first store (numba tells LLVM nothing
# about aliasing between arrays, so a store cannot be moved above a load).


@numba.njit(inline="always", fastmath=PAIR_FASTMATH)
def _kernel_lane(dx, dy, dz, cut2, w_coefficients, g_coefficients):
    """w and w'/r of one lane, both zero at r^2 >= cut2 (cut2 < 0 switches the lane off)."""
    r2 = dx * dx + dy * dy + dz * dz
    r = math.sqrt(r2)
    inside = r2 < cut2
    w = _horner(w_coefficients, r)
    g = _horner(g_coefficients, r)
    return (w if inside else 0.0), (g if inside else 0.0)


@numba.njit(inline="always", fastmath=PAIR_FASTMATH)
def _g_lane(dx, dy, dz, cut2, g_coefficients):
    """w'/r of one lane, zero at r^2 >= cut2 (pass 2 without the cache)."""
    r2 = dx * dx + dy * dy + dz * dz
    g = _horner(g_coefficients, math.sqrt(r2))
    return g if r2 < cut2 else 0.0


@jit
def density_blocks(cx, cy, cz, list_start, list_j, shifts, cut_full, cut_self, w_coefficients, g_coefficients, nsum, gcache):
    """Pass 1: ``nsum`` (n_clusters, 4), kernel sums without the self term; unless ``gcache``
    is None, w'/r of every lane of block e in ``gcache[e]`` (4 x 4: i, j), zero outside rc.

    None is a type to numba: it compiles a version without the stores (no branch in the block).
    """
    nsum[:, :] = 0.0
    acc = np.empty((CLUSTER, CLUSTER))  # the i particles' sums, one lane per j slot, reduced per cluster i
    for ci in range(cx.shape[0]):
        acc[:, :] = 0.0
        xr, yr, zr = cx[ci], cy[ci], cz[ci]
        for e in range(list_start[ci], list_start[ci + 1]):
            cj = list_j[e]
            sx, sy, sz = shifts[e, 0], shifts[e, 1], shifts[e, 2]
            x0, x1, x2, x3 = cx[cj, 0], cx[cj, 1], cx[cj, 2], cx[cj, 3]
            y0, y1, y2, y3 = cy[cj, 0], cy[cj, 1], cy[cj, 2], cy[cj, 3]
            z0, z1, z2, z3 = cz[cj, 0], cz[cj, 1], cz[cj, 2], cz[cj, 3]
            cut = cut_self if cj == ci else cut_full
            n0 = n1 = n2 = n3 = 0.0
            for ii in range(CLUSTER):
                xi, yi, zi = xr[ii] + sx, yr[ii] + sy, zr[ii] + sz
                c0, c1, c2, c3 = cut[ii, 0], cut[ii, 1], cut[ii, 2], cut[ii, 3]
                a0, a1, a2, a3 = acc[ii, 0], acc[ii, 1], acc[ii, 2], acc[ii, 3]
                w0, g0 = _kernel_lane(xi - x0, yi - y0, zi - z0, c0, w_coefficients, g_coefficients)
                w1, g1 = _kernel_lane(xi - x1, yi - y1, zi - z1, c1, w_coefficients, g_coefficients)
                w2, g2 = _kernel_lane(xi - x2, yi - y2, zi - z2, c2, w_coefficients, g_coefficients)
                w3, g3 = _kernel_lane(xi - x3, yi - y3, zi - z3, c3, w_coefficients, g_coefficients)
                acc[ii, 0], acc[ii, 1], acc[ii, 2], acc[ii, 3] = a0 + w0, a1 + w1, a2 + w2, a3 + w3
                n0 += w0
                n1 += w1
                n2 += w2
                n3 += w3
                if gcache is not None:
                    gcache[e, ii, 0], gcache[e, ii, 1], gcache[e, ii, 2], gcache[e, ii, 3] = g0, g1, g2, g3
            nsum[cj, 0] += n0
            nsum[cj, 1] += n1
            nsum[cj, 2] += n2
            nsum[cj, 3] += n3
        for ii in range(CLUSTER):
            nsum[ci, ii] += acc[ii, 0] + acc[ii, 1] + acc[ii, 2] + acc[ii, 3]


@jit
def force_blocks(cx, cy, cz, list_start, list_j, shifts, cut_full, cut_self, g_coefficients, fprime, gcache, fx, fy, fz, virial):
    """Pass 2: forces ``fx, fy, fz`` (n_clusters, 4) and the virial W_ab = sum d_a F_b.

    F on i from j is -(f'_i + f'_j) (w'/r) d with d = r_i + shift - r_j; w'/r from
    ``gcache``, or where it is None (a version of its own) recomputed lane by lane.
    """
    fx[:, :] = 0.0
    fy[:, :] = 0.0
    fz[:, :] = 0.0
    ax = np.empty((CLUSTER, CLUSTER))  # the i particles' forces per j slot, reduced per cluster i
    ay = np.empty((CLUSTER, CLUSTER))
    az = np.empty((CLUSTER, CLUSTER))
    # The virial per lane: 6 components x 4 lanes, summed at the end.
    v = np.zeros((6, CLUSTER))
    for ci in range(cx.shape[0]):
        ax[:, :] = 0.0
        ay[:, :] = 0.0
        az[:, :] = 0.0
        xr, yr, zr, fr = cx[ci], cy[ci], cz[ci], fprime[ci]
        for e in range(list_start[ci], list_start[ci + 1]):
            cj = list_j[e]
            sx, sy, sz = shifts[e, 0], shifts[e, 1], shifts[e, 2]
            x0, x1, x2, x3 = cx[cj, 0], cx[cj, 1], cx[cj, 2], cx[cj, 3]
            y0, y1, y2, y3 = cy[cj, 0], cy[cj, 1], cy[cj, 2], cy[cj, 3]
            z0, z1, z2, z3 = cz[cj, 0], cz[cj, 1], cz[cj, 2], cz[cj, 3]
            f0, f1, f2, f3 = fprime[cj, 0], fprime[cj, 1], fprime[cj, 2], fprime[cj, 3]
            cut = cut_self if cj == ci else cut_full
            # The j forces of this block, kept in registers and added to memory once.
            jx0 = jx1 = jx2 = jx3 = 0.0
            jy0 = jy1 = jy2 = jy3 = 0.0
            jz0 = jz1 = jz2 = jz3 = 0.0
            vxx0 = vxx1 = vxx2 = vxx3 = vyy0 = vyy1 = vyy2 = vyy3 = vzz0 = vzz1 = vzz2 = vzz3 = 0.0
            vxy0 = vxy1 = vxy2 = vxy3 = vxz0 = vxz1 = vxz2 = vxz3 = vyz0 = vyz1 = vyz2 = vyz3 = 0.0
            for ii in range(CLUSTER):
                xi, yi, zi, fi = xr[ii] + sx, yr[ii] + sy, zr[ii] + sz, fr[ii]
                dx0, dy0, dz0 = xi - x0, yi - y0, zi - z0
                dx1, dy1, dz1 = xi - x1, yi - y1, zi - z1
                dx2, dy2, dz2 = xi - x2, yi - y2, zi - z2
                dx3, dy3, dz3 = xi - x3, yi - y3, zi - z3
                if gcache is not None:
                    g0, g1, g2, g3 = gcache[e, ii, 0], gcache[e, ii, 1], gcache[e, ii, 2], gcache[e, ii, 3]
                else:
                    g0 = _g_lane(dx0, dy0, dz0, cut[ii, 0], g_coefficients)
                    g1 = _g_lane(dx1, dy1, dz1, cut[ii, 1], g_coefficients)
                    g2 = _g_lane(dx2, dy2, dz2, cut[ii, 2], g_coefficients)
                    g3 = _g_lane(dx3, dy3, dz3, cut[ii, 3], g_coefficients)
                s0 = -(fi + f0) * g0
                s1 = -(fi + f1) * g1
                s2 = -(fi + f2) * g2
                s3 = -(fi + f3) * g3
                px0, py0, pz0 = s0 * dx0, s0 * dy0, s0 * dz0
                px1, py1, pz1 = s1 * dx1, s1 * dy1, s1 * dz1
                px2, py2, pz2 = s2 * dx2, s2 * dy2, s2 * dz2
                px3, py3, pz3 = s3 * dx3, s3 * dy3, s3 * dz3
                ax[ii, 0], ax[ii, 1], ax[ii, 2], ax[ii, 3] = ax[ii, 0] + px0, ax[ii, 1] + px1, ax[ii, 2] + px2, ax[ii, 3] + px3
                ay[ii, 0], ay[ii, 1], ay[ii, 2], ay[ii, 3] = ay[ii, 0] + py0, ay[ii, 1] + py1, ay[ii, 2] + py2, ay[ii, 3] + py3
                az[ii, 0], az[ii, 1], az[ii, 2], az[ii, 3] = az[ii, 0] + pz0, az[ii, 1] + pz1, az[ii, 2] + pz2, az[ii, 3] + pz3
                jx0, jx1, jx2, jx3 = jx0 - px0, jx1 - px1, jx2 - px2, jx3 - px3
                jy0, jy1, jy2, jy3 = jy0 - py0, jy1 - py1, jy2 - py2, jy3 - py3
                jz0, jz1, jz2, jz3 = jz0 - pz0, jz1 - pz1, jz2 - pz2, jz3 - pz3
                # A central force: d (x) F = s d (x) d is symmetric, 6 components.
                vxx0, vxx1, vxx2, vxx3 = vxx0 + dx0 * px0, vxx1 + dx1 * px1, vxx2 + dx2 * px2, vxx3 + dx3 * px3
                vyy0, vyy1, vyy2, vyy3 = vyy0 + dy0 * py0, vyy1 + dy1 * py1, vyy2 + dy2 * py2, vyy3 + dy3 * py3
                vzz0, vzz1, vzz2, vzz3 = vzz0 + dz0 * pz0, vzz1 + dz1 * pz1, vzz2 + dz2 * pz2, vzz3 + dz3 * pz3
                vxy0, vxy1, vxy2, vxy3 = vxy0 + dx0 * py0, vxy1 + dx1 * py1, vxy2 + dx2 * py2, vxy3 + dx3 * py3
                vxz0, vxz1, vxz2, vxz3 = vxz0 + dx0 * pz0, vxz1 + dx1 * pz1, vxz2 + dx2 * pz2, vxz3 + dx3 * pz3
                vyz0, vyz1, vyz2, vyz3 = vyz0 + dy0 * pz0, vyz1 + dy1 * pz1, vyz2 + dy2 * pz2, vyz3 + dy3 * pz3
            # The block's virial into memory once per block (summed in memory at every ii step
            # instead, pass 2 was no slower within the noise: 5.2 against 5.1 ns/pair, N = 2000).
            v[0, 0], v[0, 1], v[0, 2], v[0, 3] = v[0, 0] + vxx0, v[0, 1] + vxx1, v[0, 2] + vxx2, v[0, 3] + vxx3
            v[1, 0], v[1, 1], v[1, 2], v[1, 3] = v[1, 0] + vyy0, v[1, 1] + vyy1, v[1, 2] + vyy2, v[1, 3] + vyy3
            v[2, 0], v[2, 1], v[2, 2], v[2, 3] = v[2, 0] + vzz0, v[2, 1] + vzz1, v[2, 2] + vzz2, v[2, 3] + vzz3
            v[3, 0], v[3, 1], v[3, 2], v[3, 3] = v[3, 0] + vxy0, v[3, 1] + vxy1, v[3, 2] + vxy2, v[3, 3] + vxy3
            v[4, 0], v[4, 1], v[4, 2], v[4, 3] = v[4, 0] + vxz0, v[4, 1] + vxz1, v[4, 2] + vxz2, v[4, 3] + vxz3
            v[5, 0], v[5, 1], v[5, 2], v[5, 3] = v[5, 0] + vyz0, v[5, 1] + vyz1, v[5, 2] + vyz2, v[5, 3] + vyz3
            fx[cj, 0], fx[cj, 1], fx[cj, 2], fx[cj, 3] = fx[cj, 0] + jx0, fx[cj, 1] + jx1, fx[cj, 2] + jx2, fx[cj, 3] + jx3
            fy[cj, 0], fy[cj, 1], fy[cj, 2], fy[cj, 3] = fy[cj, 0] + jy0, fy[cj, 1] + jy1, fy[cj, 2] + jy2, fy[cj, 3] + jy3
            fz[cj, 0], fz[cj, 1], fz[cj, 2], fz[cj, 3] = fz[cj, 0] + jz0, fz[cj, 1] + jz1, fz[cj, 2] + jz2, fz[cj, 3] + jz3
        for ii in range(CLUSTER):
            fx[ci, ii] += ax[ii, 0] + ax[ii, 1] + ax[ii, 2] + ax[ii, 3]
            fy[ci, ii] += ay[ii, 0] + ay[ii, 1] + ay[ii, 2] + ay[ii, 3]
            fz[ci, ii] += az[ii, 0] + az[ii, 1] + az[ii, 2] + az[ii, 3]
    vs = np.empty(6)
    for k in range(6):
        vs[k] = v[k, 0] + v[k, 1] + v[k, 2] + v[k, 3]
    virial[0, 0], virial[1, 1], virial[2, 2] = vs[0], vs[1], vs[2]
    virial[0, 1], virial[0, 2], virial[1, 2] = vs[3], vs[4], vs[5]
    virial[1, 0], virial[2, 0], virial[2, 1] = vs[3], vs[4], vs[5]


# -- the computation -------------------------------------------------------------------


class ClusterPassTrial(KernelDensityComputation):
    """``KernelDensityComputation`` with the trial's passes (same phases, same ``profile``).

    ``cached``: pass 2 reads w'/r from pass 1's per-block cache (else recomputes it).
    ``column_scale`` scales the x-y column edge from (4 / number density)^(1/3).
    Phase ``cell_list`` here is the whole set-up: columns, clusters, bounding boxes and the
    cluster-pair list.
    """

    def __init__(self, fluid, kernel, cutoff, threads=None, cached=True, column_scale=1.0):
        super().__init__(fluid, kernel, cutoff, threads)
        self.cached, self.column_scale = cached, column_scale
        self._list_j = np.empty(0, dtype=np.uint32)
        self._shifts = np.empty((0, 3))
        self._gcache = np.empty((0, CLUSTER, CLUSTER))
        cut2 = self.cutoff**2
        self._cut_full = np.full((CLUSTER, CLUSTER), cut2)
        # A cluster's block with itself: only the lanes j > i (each pair once, no i = j).
        self._cut_self = np.where(np.arange(CLUSTER)[None, :] > np.arange(CLUSTER)[:, None], cut2, -1.0)
        self.last_density = None
        self.last_blocks = 0

    def _columns(self, box, n):
        """Columns per x and y axis and their reach (columns within rc), at least 2 reach + 1 per axis."""
        edge = self.column_scale * (CLUSTER * np.prod(box) / n) ** (1.0 / 3.0)
        counts = []
        for length in box[:2]:
            count = max(1, int(length / edge))
            while count > 1 and count < 2 * math.ceil(self.cutoff * count / length) + 1:
                count -= 1  # wider columns: fewer within reach
            if count < 2 * math.ceil(self.cutoff * count / length) + 1:
                raise ValueError("box too small for the trial's column grid")
            counts.append(count)
        reach = max(math.ceil(self.cutoff * c / length) for c, length in zip(counts, box[:2]))
        return np.array(counts, dtype=np.int64), reach

    def cluster_list(self, positions, box):
        """Clusters and their pair list for ``positions`` (wrapped or not) in ``box``."""
        n = positions.shape[0]
        n_columns, reach = self._columns(box, n)
        if self._g_inverse != 0.0:
            raise ValueError("the trial needs a kernel with w'/r a polynomial (Lucy)")
        z_bins = max(1, int(2 * n / (CLUSTER * n_columns[0] * n_columns[1])))  # about 2 bins per cluster
        cx, cy, cz, slot_particle, column_start, column_of, bounds = build_clusters(positions, box, n_columns, z_bins)
        n_clusters = cx.shape[0]
        list_start = np.empty(n_clusters + 1, dtype=np.int64)
        while True:
            count = build_pairs(n_columns, reach, column_start, bounds, box, self.cutoff, list_start, self._list_j, self._shifts)
            if count <= len(self._list_j):
                break
            self._list_j = np.empty(int(1.2 * count), dtype=np.uint32)
            self._shifts = np.empty((len(self._list_j), 3))
        if self.cached and self._gcache.shape[0] < count:
            self._gcache = np.empty((len(self._list_j), CLUSTER, CLUSTER))
        self.last_blocks = count
        return cx, cy, cz, slot_particle, list_start

    def _evaluate(self, positions, box_lengths, cw, marks, clock):
        mark = (lambda name: marks.append((name, clock()))) if marks is not None else (lambda name: None)
        mark("start")
        positions, box = self._inputs(positions, box_lengths)
        self._cells(box)  # the package's check of the cutoff against the box
        n = positions.shape[0]
        with self._numba_threads(), slp_vectorize():
            cx, cy, cz, slot_particle, list_start = self.cluster_list(positions, box)
            mark("cell_list")
            shape = cx.shape
            gcache = self._gcache if self.cached else None
            nsum = np.empty(shape)
            density_blocks(cx, cy, cz, list_start, self._list_j, self._shifts, self._cut_full, self._cut_self,
                           self._w_poly, self._g_poly, nsum, gcache)  # fmt: skip
            real = slot_particle >= 0
            particles = slot_particle[real]
            density = np.empty(n)
            density[particles] = nsum.reshape(-1)[real]
            density = cw * (density + self._self_value)
            self.last_density = density
            mark("density_pass")
            energy = float(np.sum(self.fluid.f_ex(density)))
            fprime = np.zeros(shape[0] * shape[1])
            fprime[real] = (cw * self.fluid.p_ex(density) / density**2)[particles]
            mark("eos")
            fx, fy, fz = np.empty(shape), np.empty(shape), np.empty(shape)
            virial = np.empty((3, 3))
            force_blocks(cx, cy, cz, list_start, self._list_j, self._shifts, self._cut_full, self._cut_self,
                         self._g_poly, fprime.reshape(shape), gcache, fx, fy, fz, virial)  # fmt: skip
            self.last_virial = virial
            mark("force_pass")
            forces = np.empty((n, 3))
            forces[particles, 0] = fx.reshape(-1)[real]
            forces[particles, 1] = fy.reshape(-1)[real]
            forces[particles, 2] = fz.reshape(-1)[real]
            mark("reduce")
        return energy, forces


def package_density(computation: KernelDensityComputation, positions, box, cw) -> np.ndarray:
    """The package's n_i (particle order), from its own sort and pass 1."""
    positions, box = computation._inputs(positions, box)
    n_cells = computation._cells(box)
    with computation._numba_threads():
        xs, ys, zs, order, cell_start = sort_into_cells(positions, box, n_cells)
        nsum = computation._pair_pass((xs, ys, zs), cell_start, box, n_cells)[0]
    density = np.empty(len(order))
    density[order] = cw * (nsum + computation._self_value)
    return density


def simd_instructions() -> dict:
    """Packed-double (ymm) sqrt and FMA instructions in each pass's compiled code."""
    counts = {}
    for name, function in (("pass 1", density_blocks), ("pass 2", force_blocks)):
        asm = "\n".join(function.inspect_asm().values())
        counts[name] = {
            "vsqrtpd ymm": len(re.findall(r"vsqrtpd\s+[^\n]*%ymm", asm)),
            "vfmadd ymm": len(re.findall(r"vf[n]?m(?:add|sub)\w*pd\s+[^\n]*%ymm", asm)),
            "vsqrtsd": len(re.findall(r"vsqrtsd\s", asm)),
        }
    return counts


# -- the benchmark -----------------------------------------------------------------


def agreement(package, trial, positions, box, cw) -> dict:
    """The trial against the package on the same positions: relative differences of each output."""
    e0, f0 = package.energy_and_forces(positions, box, cw)
    v0 = package.last_virial.copy()
    e1, f1 = trial.energy_and_forces(positions, box, cw)
    n0 = package_density(package, positions, box, cw)
    n1 = trial.last_density if isinstance(trial, ClusterPassTrial) else package_density(trial, positions, box, cw)
    return {
        "density_rel": float(np.abs(n1 - n0).max() / np.abs(n0).max()),
        "energy_rel": abs(e1 - e0) / abs(e0),
        "force_rel": float(np.abs(f1 - f0).max() / np.abs(f0).max()),
        "virial_rel": float(np.abs(trial.last_virial - v0).max() / np.abs(v0).max()),
    }


def run(sizes, nc, repeats, out=print):
    rows = []
    for n_particles in sizes:
        model, positions, box = scene(n_particles, nc)
        variants = {
            "package (cache)": KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=1),
            "trial (clusters, block cache)": ClusterPassTrial(model.fluid, model.kernel, model.rc, threads=1, cached=True),
            "trial (clusters, recompute)": ClusterPassTrial(model.fluid, model.kernel, model.rc, threads=1, cached=False),
        }
        package = variants["package (cache)"]
        checks = {name: agreement(package, c, positions, box, model.cw) for name, c in variants.items()}  # compiles
        pairs = cached_pairs(package, positions, box)
        load = os.getloadavg()[0]
        samples = {name: [] for name in variants}
        for _ in range(repeats):
            for name, computation in variants.items():
                start = time.process_time()
                computation.energy_and_forces(positions, box, model.cw)
                samples[name].append(time.process_time() - start)
        for name, computation in variants.items():
            phases = computation.profile(positions, box, model.cw, repeats=max(5, repeats // 2), clock=time.process_time)
            cpu = samples[name]
            blocks = getattr(computation, "last_blocks", 0)
            row = {
                "n": n_particles, "nc": nc, "variant": name, "pairs": pairs,
                "blocks": blocks, "lanes_inside_rc": pairs / (CLUSTER * CLUSTER * blocks) if blocks else "",
                "cpu_median_ms": 1e3 * statistics.median(cpu), "cpu_min_ms": 1e3 * min(cpu),
                "ns_per_pair_median": 1e9 * statistics.median(cpu) / pairs, "ns_per_pair_min": 1e9 * min(cpu) / pairs,
                **{f"{phase}_ns_per_pair": 1e9 * value / pairs for phase, value in phases.items() if phase != "total"},
                **checks[name], "load_before": load, "load_after": os.getloadavg()[0],
            }  # fmt: skip
            rows.append(row)
            out(f"N = {n_particles}, {name}: {row['ns_per_pair_median']:.2f} ns/pair CPU (min {row['ns_per_pair_min']:.2f}), "
                f"list {row['cell_list_ns_per_pair']:.2f}, pass 1 {row['density_pass_ns_per_pair']:.2f}, "
                f"pass 2 {row['force_pass_ns_per_pair']:.2f}, load {load:.1f}")
    return rows


def markdown(rows, instructions, command, machine) -> str:
    phases = [key for key in rows[0] if key.endswith("_ns_per_pair")]
    asm = "; ".join(f"{name}: " + ", ".join(f"`{k}` {v}" for k, v in counts.items()) for name, counts in instructions.items())
    lines = [
        "# Both EoS passes over 4x4 cluster pairs (GROMACS layout), against the package's pass (issue 24)",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        f"Machine: {machine}; 1-min load average at the start and end of each size in the table.",
        "",
        "Scene: Table 1 HDPE melt (Nm = 32, kt_rm = 1), uniform random positions at the reference density, one thread;"
        " one `energy_and_forces` call each, the variants called in turn; CPU time (`time.process_time`), per pair"
        " inside rc (pairs counted by a k-d tree); phases from `profile` (medians). For the trial `cell_list` is the"
        " whole set-up: columns, clusters, bounding boxes and the cluster-pair list, rebuilt on every call."
        " `lanes inside rc`: pairs over 16 x the blocks computed. Agreement: against the package on the same positions"
        " (density and forces: largest difference over the largest value; energy relative; virial: largest"
        " component difference over the largest component).",
        "",
        f"Compiled code of the trial (all versions numba compiled of each pass): {asm}.",
        "",
        "| N / Nc | variant | pairs | blocks | lanes inside rc | ns/pair, median | ns/pair, min | "
        + " | ".join(p.replace("_ns_per_pair", "") + " ns/pair" for p in phases)
        + " | density rel | energy rel | force rel | virial rel | load before / after |",
        "|---|---|---|---|---|---|---|" + "---|" * len(phases) + "---|---|---|---|---|",
    ]
    for row in rows:
        lanes = f"{row['lanes_inside_rc']:.3f}" if row["blocks"] else "-"
        lines.append(
            f"| {row['n']} / {row['nc']} | {row['variant']} | {row['pairs']} | {row['blocks'] or '-'} | {lanes} | "
            f"{row['ns_per_pair_median']:.2f} | {row['ns_per_pair_min']:.2f} | "
            + " | ".join(f"{row[p]:.2f}" for p in phases)
            + f" | {row['density_rel']:.1e} | {row['energy_rel']:.1e} | {row['force_rel']:.1e} | {row['virial_rel']:.1e}"
            f" | {row['load_before']:.1f} / {row['load_after']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=REPOSITORY / "docs" / "benchmarks" / "cluster_pass", quick="N = 600, Nc = 32, 3 repeats")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--nc", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=40)
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.nc, args.repeats = [600], 32, 3
    command = "python benchmarks/bench_cluster_pass.py " + " ".join(argv if argv is not None else sys.argv[1:])
    rows = run(args.sizes, args.nc, args.repeats)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "cluster_pass.md").write_text(markdown(rows, simd_instructions(), command, describe_machine()))
    write_csv(args.out / "cluster_pass.csv", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
