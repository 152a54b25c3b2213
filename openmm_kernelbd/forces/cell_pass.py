"""The cell-list pair pass that the numba forces share (EoS, square gradient, chi).

Pass 1 of each computation: wrap and sort the particles by cell (cells of
edge at least ``rc/2``), visit each unordered pair of neighbouring cells once
(a half stencil), sum the kernel over each particle's neighbours and cache,
for every pair closer than rc, the partner's index, the displacement
d = r_i - r_j and w'(r)/r. The later passes of every term read that one cache. The
cell list is rebuilt on every call: Brownian steps move particles too far for
a Verlet skin to pay. Work is split into a fixed number of chunks of cells
(numba ``prange``), each writing its own buffer, summed in a fixed order: the
result does not depend on the thread count. Double precision throughout.

Units: nm. The box must be orthorhombic with every edge above 2 rc.
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
import uuid
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata

import numba
import numpy as np
import openmm
import openmm.unit as u

from ..box import vector_edges
from ..kernels import PolynomialKernel
from . import live

# GNU OpenMP, numba's default threading layer on Linux, kills any process
# forked after it ran (multiprocessing's default start method on Linux; the
# package's own pools spawn, workflows.scan.process_pool). Unless the user
# chose a layer, ask for a fork-safe one: TBB
# (a dependency on Linux x86_64, loaded below; thread-safe too, and measured
# as fast as OpenMP here) or, where TBB is missing, numba's workqueue (fork-safe,
# but its two-thread calls were slower than one thread in the median on the
# 2-core test machine: docs/benchmarks/threading_layer/).
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "forksafe"


def _load_wheel_tbb() -> None:
    """Load the ``tbb`` wheel's ``libtbb.so.12`` so that numba's TBB layer finds it.

    pip puts the library in ``<prefix>/lib``, where the dynamic loader does not
    look, so in a virtual environment numba's TBB layer fails to load without a
    word and the run falls back to the workqueue (numba issues #6108 and #7148).
    Loaded once by path with RTLD_GLOBAL, it satisfies numba's later load by name.
    Nothing happens where the wheel is absent (not Linux x86_64) or fails to load.
    """
    try:
        files = metadata.files("tbb") or ()
    except metadata.PackageNotFoundError:
        return
    for file in files:
        if file.name == "libtbb.so.12" and os.path.exists(file.locate()):
            try:
                ctypes.CDLL(str(file.locate()), mode=ctypes.RTLD_GLOBAL)
            except OSError:
                pass  # numba then picks another layer, as it would have
            return


if sys.platform == "linux":
    _load_wheel_tbb()

_layer_checked = False


def _warn_on_the_workqueue() -> None:
    """Warn once if several threads run on numba's workqueue that the user did not choose.

    On this package's test machine its two-thread calls were slower than one thread's
    in the median at N = 2000 (docs/benchmarks/threading_layer/), so a fallback to it
    must not pass in silence. Called after a pass on several threads: before any parallel
    function ran, numba has no layer to name.
    """
    global _layer_checked
    if _layer_checked:
        return
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel function has run yet
        return
    _layer_checked = True
    if layer == "workqueue" and os.environ.get("NUMBA_THREADING_LAYER") != "workqueue":
        warnings.warn(
            "numba runs its parallel passes on the workqueue threading layer because TBB could not be loaded; "
            "on this package's test machine that layer made two threads slower than one at N = 2000 and 66 % "
            "efficient at N = 16 000 (docs/benchmarks/threading_layer/). Install TBB (pip install 'tbb>=2021.6') "
            "or run on one thread (threads=1, or the CPU platform's 'Threads': '1').",
            RuntimeWarning,
        )


#: Cells per kernel range along each axis: cells of edge >= rc/2 and a
#: stencil of 5^3 cells test 15.6 rc^3 of volume per particle, against 27 rc^3
#: for cells of edge rc (profiled: the faster of 1, 2 and 3 at Nc = 64-256).
CELLS_PER_CUTOFF = 2

#: The pair cache is sized for this many times the ideal pair count
#: N Nc/2 of the current box; it grows (and pass 1 reruns) if a denser
#: configuration needs more.
_PAIR_CAPACITY_FACTOR = 1.3


#: numba ``fastmath`` flags for the pair loops: ``contract`` lets LLVM fuse a*b + c into one
#: FMA instruction (one rounding instead of two: results move by ~1e-16 relative),
#: ``reassoc`` lets it reorder a loop's sums. Neither changes how NaN or inf propagate,
#: and the compiled order is fixed, so results still do not depend on the thread count.
#: Measured: docs/benchmarks/fma/.
PAIR_FASTMATH = {"contract", "reassoc"}


def jit(parallel: bool = False, inline: str = "never", fastmath=False, error_model: str = "python"):
    """``numba.njit`` with an on-disk cache where one can be written, without it where not.

    ``error_model="numpy"`` divides as IEEE does (inf or NaN for a zero divisor) instead of
    testing every divisor for zero, a branch that keeps a loop of divisions scalar."""
    options = dict(parallel=parallel, inline=inline, fastmath=fastmath, error_model=error_model)

    def decorate(function):
        try:
            return numba.njit(cache=True, **options)(function)
        except RuntimeError:  # numba finds no writable cache directory
            return numba.njit(**options)(function)

    return decorate


# -- compiled kernels --------------------------------------------------------------


@jit(fastmath={"reassoc"})
def all_finite(values):
    """``np.isfinite(values).all()`` of a C-contiguous array without numpy's temporary boolean
    array (this runs on every call). x * 0 is 0 for every finite x and NaN for inf and NaN,
    so the sum is 0 exactly when all are finite; a loop without branches compiles to SIMD."""
    flat = values.reshape(values.size)  # a view; iterating ravel() or two indices stayed scalar
    total = 0.0
    for t in range(flat.shape[0]):
        total += flat[t] * 0.0
    return total == 0.0


@jit()
def sort_into_cells(positions, box, n_cells):
    """Wrap positions into the box and counting-sort them by cell.

    Returns the sorted wrapped coordinates (x, y, z arrays), ``order`` (sorted
    slot -> particle index) and ``cell_start`` (ncells + 1 offsets).
    """
    n = positions.shape[0]
    nx, ny, nz = n_cells[0], n_cells[1], n_cells[2]
    lx, ly, lz = box[0], box[1], box[2]
    # Inverse edges and cells per nm: multiplies instead of divides, and a first loop without
    # branches, which compiles to SIMD. Branching on whether a coordinate is in the box was
    # faster on positions in it but far slower once particles had diffused out, as they have
    # in a long run (docs/benchmarks/mixed_pass/fixed_costs/).
    ix, iy, iz = 1.0 / lx, 1.0 / ly, 1.0 / lz
    sx, sy, sz = nx / lx, ny / ly, nz / lz
    wrapped = np.empty((n, 3))
    cell = np.empty(n, dtype=np.int64)
    for i in range(n):
        x, y, z = positions[i, 0], positions[i, 1], positions[i, 2]
        x -= lx * np.floor(x * ix)
        y -= ly * np.floor(y * iy)
        z -= lz * np.floor(z * iz)
        # x/length's rounding may leave a coordinate a rounding error outside [0, length)
        x = x + lx if x < 0.0 else x
        y = y + ly if y < 0.0 else y
        z = z + lz if z < 0.0 else z
        x = x - lx if x >= lx else x
        y = y - ly if y >= ly else y
        z = z - lz if z >= lz else z
        # still outside by a rounding (or NaN, which the callers reject first): 0
        x = x if (0.0 <= x) & (x < lx) else 0.0
        y = y if (0.0 <= y) & (y < ly) else 0.0
        z = z if (0.0 <= z) & (z < lz) else 0.0
        wrapped[i, 0], wrapped[i, 1], wrapped[i, 2] = x, y, z
        cell[i] = (min(int(z * sz), nz - 1) * ny + min(int(y * sy), ny - 1)) * nx + min(int(x * sx), nx - 1)
    counts = np.zeros(nx * ny * nz + 1, dtype=np.int64)
    for i in range(n):
        counts[cell[i] + 1] += 1
    for k in range(nx * ny * nz):
        counts[k + 1] += counts[k]
    cell_start = counts.copy()
    order = np.empty(n, dtype=np.int64)
    xs = np.empty(n)
    ys = np.empty(n)
    zs = np.empty(n)
    for i in range(n):
        slot = counts[cell[i]]
        counts[cell[i]] += 1
        order[slot] = i
        xs[slot] = wrapped[i, 0]
        ys[slot] = wrapped[i, 1]
        zs[slot] = wrapped[i, 2]
    return xs, ys, zs, order, cell_start


@jit()
def _cell_runs(n_cells, axis_cell, axis_image, offsets, ordered):
    """Each cell's half stencil as runs of consecutive cells at one periodic image.

    The runs of cell a are ``runs[run_start[a]:run_start[a + 1]]``, each row
    (first cell, last cell, image x, image y, image z) with the images in box
    lengths (-1, 0 or 1): stencil offsets that land on consecutive cells at
    the same image are merged, so one run is one block of consecutive sorted
    particles. It depends on the grid only, not on the box size.
    """
    nx, ny, nz = n_cells[0], n_cells[1], n_cells[2]
    n_offsets = offsets.shape[0]
    runs = np.empty((nx * ny * nz * n_offsets, 5), dtype=np.int64)
    run_start = np.zeros(nx * ny * nz + 1, dtype=np.int64)
    count = 0
    for a in range(nx * ny * nz):
        ax = a % nx
        ay = (a // nx) % ny
        az = a // (nx * ny)
        open_run = False
        for o in range(n_offsets):
            kx, ky, kz = offsets[o, 0], offsets[o, 1], offsets[o, 2]
            b = (axis_cell[2, az, kz] * ny + axis_cell[1, ay, ky]) * nx + axis_cell[0, ax, kx]
            if ordered[o] and b < a:
                continue  # a self-inverse offset: this pair of cells is visited from b
            sx, sy, sz = axis_image[0, ax, kx], axis_image[1, ay, ky], axis_image[2, az, kz]
            if open_run and b == runs[count - 1, 1] + 1 and (sx, sy, sz) == (runs[count - 1, 2], runs[count - 1, 3], runs[count - 1, 4]):
                runs[count - 1, 1] = b  # extends the open run
            else:
                runs[count, 0], runs[count, 1] = b, b
                runs[count, 2], runs[count, 3], runs[count, 4] = sx, sy, sz
                count += 1
                open_run = True
        run_start[a + 1] = count
    return run_start, runs[:count].copy()


@jit(inline="always")
def _gather(gx, gy, gz, gj, xs, ys, zs, start, sx, sy, sz):
    for t in range(xs.shape[0]):
        gx[t] = xs[t] + sx
        gy[t] = ys[t] + sy
        gz[t] = zs[t] + sz
        gj[t] = start + t


@jit(fastmath=PAIR_FASTMATH)
def horner(coefficients, r):
    """sum_k coefficients[k] r^k, the tuple's length fixed at compile time."""
    value = coefficients[-1]
    for k in range(len(coefficients) - 2, -1, -1):
        value = value * r + coefficients[k]
    return value


@jit(fastmath=PAIR_FASTMATH)
def _density_chunk(c, xs, ys, zs, box, n_cells, cell_start, run_start, runs, by_rounding, chunk_cells, cutoff2, w_coefficients, g_coefficients, g_inverse, nsum, pair_first, pair_last, pair_j, pair_v, pair_count):
    """Pass 1 for the cells of chunk c: kernel sums ``nsum[c, k]`` (no self term) and the pair cache.

    The pairs particle i (sorted order) owns are slots ``pair_first[i]:pair_last[i]``
    of chunk c's cache: ``pair_j[c, slot]`` the partner and ``pair_v[c, slot]``
    the displacement d = r_i - r_j (minimum image) in columns 0-2 and w'(r)/r
    in column 3 (one 32-byte row per pair: measured faster than separate
    arrays, docs/benchmarks/roofline.md). ``pair_count[c]`` is the number of pairs the chunk found; beyond the
    cache's capacity the cache is incomplete and the caller must grow it and
    rerun.

    For each cell the partners are gathered once into contiguous arrays, own
    cell first, each neighbour cell at the periodic image that its stencil
    offset reaches; every particle of the cell then scans that list in one
    loop the compiler vectorises (squared distances), the pairs within the
    cutoff are compacted without branches, and a scalar loop computes w and
    w'/r of those, scatters w into the partners' sums and fills the cache
    (a version that moved w and w'/r into a vectorised loop of its own, with
    the partners copied to contiguous arrays first, was slower: the copies
    cost more than the SIMD saved). Along an axis with fewer
    than 2 reach + 1 cells (``by_rounding``) a cell can be reached through
    two images, so there the image is chosen per pair (minimum image).
    """
    lx, ly, lz = box[0], box[1], box[2]
    ix, iy, iz = 1.0 / lx, 1.0 / ly, 1.0 / lz
    round_x, round_y, round_z = by_rounding[0], by_rounding[1], by_rounding[2]
    any_rounding = round_x or round_y or round_z
    # The minimum-image shift per axis, zero where the stencil's image is exact:
    # subtracting 0 * floor(...) leaves d unchanged to the bit.
    rx = lx if round_x else 0.0
    ry = ly if round_y else 0.0
    rz = lz if round_z else 0.0
    n = xs.shape[0]
    capacity = pair_j.shape[1]
    buffer = nsum[c]
    buffer[:] = 0.0
    count = 0
    cj, cv = pair_j[c], pair_v[c]
    gx = np.empty(n)
    gy = np.empty(n)
    gz = np.empty(n)
    gj = np.empty(n, dtype=np.uint32)
    r2 = np.empty(n)
    accepted = np.empty(n, dtype=np.uint32)
    for a in range(chunk_cells[c], chunk_cells[c + 1]):
        own_start = cell_start[a]
        own_count = cell_start[a + 1] - own_start
        # Gather the partners: own cell, then each run of neighbour cells at its image.
        m = own_count
        gx[:m] = xs[own_start : own_start + m]
        gy[:m] = ys[own_start : own_start + m]
        gz[:m] = zs[own_start : own_start + m]
        for t in range(m):
            gj[t] = own_start + t
        for q in range(run_start[a], run_start[a + 1]):
            start = cell_start[runs[q, 0]]
            length = cell_start[runs[q, 1] + 1] - start
            sx, sy, sz = lx * runs[q, 2], ly * runs[q, 3], lz * runs[q, 4]
            _gather(gx[m : m + length], gy[m : m + length], gz[m : m + length], gj[m : m + length], xs[start : start + length], ys[start : start + length], zs[start : start + length], start, sx, sy, sz)
            m += length
        for p in range(own_count):
            i = own_start + p
            xi, yi, zi = xs[i], ys[i], zs[i]
            # Squared distances to the partners after i in the list.
            length = m - p - 1
            px, py, pz = gx[p + 1 : m], gy[p + 1 : m], gz[p + 1 : m]
            if any_rounding:
                for t in range(length):
                    dx = xi - px[t]
                    dy = yi - py[t]
                    dz = zi - pz[t]
                    dx -= rx * math.floor(dx * ix + 0.5)
                    dy -= ry * math.floor(dy * iy + 0.5)
                    dz -= rz * math.floor(dz * iz + 0.5)
                    r2[t] = dx * dx + dy * dy + dz * dz
            else:
                for t in range(length):
                    dx = xi - px[t]
                    dy = yi - py[t]
                    dz = zi - pz[t]
                    r2[t] = dx * dx + dy * dy + dz * dz
            k = 0
            for t in range(length):
                accepted[k] = t
                k += r2[t] < cutoff2
            pair_first[i] = count
            partners = gj[p + 1 : m]
            # The pairs within the cutoff: w, w'/r, the sums and the cache.
            ni = 0.0
            store = count + k <= capacity
            for q in range(k):
                t = accepted[q]
                dx = xi - px[t]
                dy = yi - py[t]
                dz = zi - pz[t]
                if any_rounding:
                    dx -= rx * math.floor(dx * ix + 0.5)
                    dy -= ry * math.floor(dy * iy + 0.5)
                    dz -= rz * math.floor(dz * iz + 0.5)
                r = math.sqrt(r2[t])
                w = horner(w_coefficients, r)
                j = partners[t]
                ni += w
                buffer[j] += w
                if store:
                    g = horner(g_coefficients, r)
                    if g_inverse != 0.0 and r > 0.0:
                        g += g_inverse / r
                    cj[count + q] = j
                    cv[count + q, 0] = dx
                    cv[count + q, 1] = dy
                    cv[count + q, 2] = dz
                    cv[count + q, 3] = g
            count += k
            buffer[i] += ni
            pair_last[i] = count
    pair_count[c] = count


@jit(parallel=True)
def _density_pass(xs, ys, zs, box, n_cells, cell_start, run_start, runs, by_rounding, chunk_cells, cutoff2, w_coefficients, g_coefficients, g_inverse, nsum, pair_first, pair_last, pair_j, pair_v, pair_count):
    """Pass 1 over every chunk, in parallel (see ``_density_chunk``)."""
    for c in numba.prange(chunk_cells.shape[0] - 1):
        _density_chunk(
            c, xs, ys, zs, box, n_cells, cell_start, run_start, runs, by_rounding,
            chunk_cells, cutoff2, w_coefficients, g_coefficients, g_inverse,
            nsum, pair_first, pair_last, pair_j, pair_v, pair_count,
        )  # fmt: skip


def run_chunks(parallel_pass, chunk_pass, chunks: int, *arguments) -> None:
    """Run a pass over its ``chunks`` chunks: ``parallel_pass(*arguments)`` (numba's ``prange``
    over ``chunk_pass``) on several threads, a plain loop of ``chunk_pass(c, *arguments)`` on one.

    Same chunks, same order, so the same result to the bit. On one thread the parallel
    region's set-up is pure cost: 42 us a call at N = 2000, a tenth of the mixed pass 1
    (docs/benchmarks/mixed_pass/loops.md).
    """
    if numba.get_num_threads() == 1:
        for c in range(chunks):
            chunk_pass(c, *arguments)
    else:
        parallel_pass(*arguments)


@jit()
def sum_chunks(buffers):
    """``buffers.sum(axis=0)``, chunk by chunk in a fixed order.

    Serial: it is cheap, and each parallel region costs a thread wake-up,
    which on a loaded machine can take a scheduler time slice.
    """
    total = buffers[0].copy()
    for c in range(1, buffers.shape[0]):
        total += buffers[c]
    return total


@jit(inline="always")
def _unsort_range(forces, order, out, first, last):
    # x, y and z summed side by side, with no loop over them around the loop over chunks:
    # that nesting compiled to a loop several times slower on one chunk
    for k in range(first, last):
        x, y, z = forces[0, k, 0], forces[0, k, 1], forces[0, k, 2]
        for c in range(1, forces.shape[0]):
            x += forces[c, k, 0]
            y += forces[c, k, 1]
            z += forces[c, k, 2]
        i = order[k]
        out[i, 0], out[i, 1], out[i, 2] = x, y, z


@jit()
def _unsort_serial(forces, order):
    out = np.empty((forces.shape[1], 3))
    _unsort_range(forces, order, out, 0, forces.shape[1])
    return out


@jit(parallel=True)
def _unsort_parallel(forces, order, threads):
    n = forces.shape[1]
    out = np.empty((n, 3))
    for t in numba.prange(threads):
        _unsort_range(forces, order, out, t * n // threads, (t + 1) * n // threads)
    return out


def unsort_forces(forces, order):
    """Sum the chunks' force buffers (chunks, N, 3) in a fixed order, in particle order.

    Each particle's sum is the same whichever thread makes it: on several threads
    the particles are split between them.
    """
    threads = numba.get_num_threads()
    if threads == 1:
        return _unsort_serial(forces, order)
    return _unsort_parallel(forces, order, threads)


# -- geometry set-up in numpy ------------------------------------------------------


def _half_stencil(n_cells: tuple[int, int, int], reach: int):
    """The cell offsets to visit from each cell so that every pair of neighbouring cells is met once.

    Per axis the offsets -reach..reach, each taken once modulo the cell
    count (a small grid has fewer distinct neighbours). Of each offset and its
    opposite the lexicographically larger in (z, y, x) is kept; an offset that
    is its own opposite modulo the grid (a component of n/2) is kept with
    ``ordered`` True, meaning "only towards the higher cell index".

    Returns per-axis tables ``axis_cell[d, a, k]`` (the cell reached from cell
    a by the axis's k-th offset) and ``axis_image[d, a, k]`` (-1, 0 or 1 box
    lengths to add to reach it; 0 along an axis where the image is chosen per
    pair), the offsets as (M, 3) indices k into those tables, ``ordered`` and
    ``by_rounding`` (per axis: fewer than 2 reach + 1 cells).
    """
    by_rounding = np.array([n < 2 * reach + 1 for n in n_cells], dtype=np.bool_)
    axes = []
    for n in n_cells:
        residues = {o % n for o in range(-reach, reach + 1)}
        axes.append(sorted(r - n if r > n // 2 else r for r in residues))  # canonical, in (-n/2, n/2]
    width = max(len(axis) for axis in axes)
    axis_cell = np.zeros((3, max(n_cells), width), dtype=np.int64)
    axis_image = np.zeros((3, max(n_cells), width), dtype=np.int64)
    for d, (n, axis) in enumerate(zip(n_cells, axes)):
        for a in range(n):
            for k, o in enumerate(axis):
                axis_cell[d, a, k] = (a + o) % n
                axis_image[d, a, k] = 0 if by_rounding[d] else (a + o) // n

    def canonical(o):
        return tuple((v % n) - n if (v % n) > n // 2 else v % n for v, n in zip(o, n_cells))

    offsets, ordered = [], []
    for kz, oz in enumerate(axes[2]):
        for ky, oy in enumerate(axes[1]):
            for kx, ox in enumerate(axes[0]):
                o = (ox, oy, oz)
                if o == (0, 0, 0):
                    continue
                opposite = canonical((-ox, -oy, -oz))
                if opposite == o or o[::-1] > opposite[::-1]:
                    offsets.append((kx, ky, kz))
                    ordered.append(opposite == o)
    offsets = np.array(offsets, dtype=np.int64).reshape(-1, 3)
    return axis_cell, axis_image, offsets, np.array(ordered, dtype=np.bool_), by_rounding


def _kernel_coefficients(kernel: PolynomialKernel, cutoff: float):
    """Coefficients in powers of r of ``w(r)`` and of ``g(r) = w'(r)/r = g_inverse/r + sum g_k r^k``."""
    a = np.array(
        [kernel.normalization * c / cutoff ** (3 + k) for k, c in enumerate(kernel.coefficients)], dtype=float
    )
    if len(a) < 2:
        a = np.append(a, 0.0)
    g_inverse = float(a[1])
    g = np.array([k * a[k] for k in range(2, len(a))], dtype=float)
    return tuple(a), (tuple(g) if len(g) else (0.0,)), g_inverse


# -- the computation -----------------------------------------------------------------


def _in_nm(quantity) -> np.ndarray:
    """The numpy array of an OpenMM State's Quantity in nm, without a copy when it is in nm already."""
    # An OpenMM State returns nm; value_in_unit would still multiply by 1 and copy
    # (docs/benchmarks/round_trip.md).
    return quantity._value if quantity.unit is u.nanometer else quantity.value_in_unit(u.nanometer)


def state_positions_and_edges(state, buffer: np.ndarray | None = None):
    """Positions [nm], (N, 3), and the box edges [nm] of an OpenMM State (a triclinic box raises).

    With ``buffer`` (an (N, 3) float array kept by the caller) the positions are
    copied into it and it is returned: inside a PythonForce, filling a fresh
    array cost 3.4 ms at N = 128 000 against 0.4 ms for a kept one (the first
    touch of new pages; docs/benchmarks/round_trip.md). That uses the State's
    ``_getVectorAsNumpy``, which OpenMM's own ``getPositions(asNumpy=True)``
    calls; where it is missing, the public route is taken.
    """
    edges = vector_edges(_in_nm(state.getPeriodicBoxVectors(asNumpy=True)))
    fill = getattr(state, "_getVectorAsNumpy", None)
    if buffer is not None and fill is not None:
        fill(openmm.State.Positions, buffer)
        return buffer, edges
    return _in_nm(state.getPositions(asNumpy=True)), edges


@dataclass(frozen=True)
class Evaluation:
    """One force evaluation as a Context ran it: what a reporter pairs ``virial`` with.

    ``step`` is the State's step count (the integrators evaluate once per step,
    before moving, so a step's evaluation belongs to the step it starts from),
    ``time`` [ps] the State's time, ``positions`` [nm] (N, 3) as the State held
    them, ``edges`` [nm] the box, ``parameters`` the global parameters (Cw, chi)
    and ``virial`` the pass's W_ab [kJ/mol].
    """

    step: int
    time: float
    positions: np.ndarray
    edges: np.ndarray
    parameters: dict
    virial: np.ndarray


class CellPairPass:
    """Pass 1 over a cell list, shared by the EoS, square-gradient and chi forces.

    Holds the settings all three validate (kernel, cutoff [nm], numba
    threads), the cell grid of the current box and the pair cache: for each
    pair closer than rc, in chunk c's slots, the partner index ``_pair_j[c]``,
    the displacement d = r_i - r_j ``_pair_v[c, :, 0:3]`` and w'(r)/r ``_pair_v[c, :, 3]``.

    A computation called by OpenMM (``__call__``) also keeps its last two
    evaluations at different step counts (``evaluation_at``) and registers
    itself under its ``token`` (``live``): that is how ``running.stress``
    reads the virial of the Context's own copy. Subclasses give their
    settings in ``_settings``; the pickle adds the token.
    """

    def __init__(self, kernel: PolynomialKernel, cutoff: float, threads: int | None = None):
        if not isinstance(kernel, PolynomialKernel):
            raise TypeError(f"kernel must be a PolynomialKernel, got {kernel!r}")
        if u.is_quantity(cutoff) or not (isinstance(cutoff, (int, float)) and math.isfinite(cutoff) and cutoff > 0):
            raise ValueError(f"cutoff is the kernel range in nm as a positive float, got {cutoff!r}")
        if threads is not None:
            limit = numba.config.NUMBA_NUM_THREADS
            if isinstance(threads, bool) or not (isinstance(threads, (int, np.integer)) and 1 <= threads <= limit):
                raise ValueError(
                    f"threads must be an int from 1 to {limit} (numba's NUMBA_NUM_THREADS) or None, got {threads!r}"
                )
            threads = int(threads)
        self.kernel, self.cutoff, self.threads = kernel, float(cutoff), threads
        self._w_poly, self._g_poly, self._g_inverse = _kernel_coefficients(kernel, self.cutoff)
        self._self_value = kernel.self_value(self.cutoff)
        # Fixed for the process, not by the thread count, so that results do not depend on it.
        self._n_chunks = numba.config.NUMBA_NUM_THREADS
        self._grid = None
        self._cells_of = (None, None)  # (box edges, grid) of the last call
        self._stencil = None
        self._allocate_cache(0)
        #: Shared by every pickled copy of this computation (forces.live).
        self.token = uuid.uuid4().hex
        #: The last evaluations OpenMM made, at most two, at different step counts, oldest first.
        self._evaluations = []
        #: The configurational virial W_ab = sum over pairs of d_a F_b [kJ/mol] of the last
        #: force evaluation (None before the first): P_ab = (N kT delta_ab + W_ab)/V.
        self.last_virial = None

    def _settings(self) -> dict:
        """The constructor's arguments (what a pickle keeps)."""
        raise NotImplementedError

    def __getstate__(self):  # OpenMM pickles the computation: the settings and the token, not the buffers
        return {**self._settings(), "token": self.token}

    def __setstate__(self, state):
        state = dict(state)
        token = state.pop("token", None)  # None: a pickle made before tokens existed
        self.__init__(**state)
        if token is not None:
            self.token = token

    def _allocate_cache(self, slots: int) -> None:
        self._pair_j = np.empty((self._n_chunks, slots), dtype=np.uint32)
        self._pair_v = np.empty((self._n_chunks, slots, 4))

    def _read(self, state):
        """Positions [nm] (into a kept buffer) and box edges [nm] of the State OpenMM passes."""
        if not hasattr(state, "_getNumParticles"):
            return state_positions_and_edges(state)
        n = state._getNumParticles()
        # Two kept buffers, one per kept evaluation: take the buffer of the evaluation this call
        # replaces (the last one when it is at the same step, else the older one) and drop that
        # evaluation now, so that a call that fails leaves no record of positions it overwrote.
        kept, step = self._evaluations, state.getStepCount()
        if kept and kept[-1].step == step:
            buffer = kept.pop().positions
        elif len(kept) == 2:
            buffer = kept.pop(0).positions
        else:
            buffer = np.zeros((n, 3))
        if buffer.shape != (n, 3):
            buffer = np.zeros((n, 3))
        return state_positions_and_edges(state, buffer)

    def _remember(self, state, positions, edges, parameters) -> None:
        """Keep this call's evaluation (after it ran) and register the computation as live (``live``)."""
        if not hasattr(state, "_getNumParticles"):
            return  # not a State of a Context: nothing a reporter could look for
        time = state.getTime().value_in_unit(u.picosecond)
        record = Evaluation(state.getStepCount(), time, positions, edges, parameters, self.last_virial)
        self._evaluations = (self._evaluations + [record])[-2:]
        live.register(self)

    def evaluation_at(self, step: int) -> Evaluation | None:
        """The last evaluation OpenMM made at step count ``step``, if it is one of the two kept."""
        return next((e for e in reversed(self._evaluations) if e.step == step), None)

    @property
    def latest_step(self) -> int | None:
        """The step count of the last evaluation OpenMM made (None before the first)."""
        return self._evaluations[-1].step if self._evaluations else None

    @staticmethod
    def _inputs(positions, box_lengths):
        """``positions`` [nm] as a contiguous (N, 3) float array and the three box edges [nm]."""
        positions = np.ascontiguousarray(positions, dtype=float)
        box = np.asarray(box_lengths, dtype=float).reshape(3)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ValueError(f"positions must be an (N, 3) array, got shape {positions.shape}")
        return positions, box

    @contextmanager
    def _numba_threads(self):
        """Run the block on ``self.threads`` numba threads (None: numba's setting), then restore it."""
        previous = numba.get_num_threads()
        threads = previous if self.threads is None else self.threads
        if threads != previous:  # numba's thread setting is a call into its threading layer: skipped when nothing changes
            numba.set_num_threads(threads)
        try:
            yield
            if threads > 1:
                _warn_on_the_workqueue()
        finally:
            if threads != previous:
                numba.set_num_threads(previous)

    def _cells(self, box: np.ndarray) -> np.ndarray:
        """The cell grid for this box; the stencil is rebuilt only when the grid changes."""
        edges = box.tolist()
        if edges == self._cells_of[0]:  # the same box as the last call (no barostat move since): nothing to check
            return self._cells_of[1]
        if np.any(self.cutoff >= 0.5 * box):
            raise ValueError(
                f"the kernel cutoff {self.cutoff:.4g} nm must be below half the box (edges {box} nm): "
                "use more particles or a smaller n_neighbors"
            )
        grid = tuple(int(length * CELLS_PER_CUTOFF / self.cutoff) for length in box)
        if grid != self._grid:
            axis_cell, axis_image, offsets, ordered, by_rounding = _half_stencil(grid, CELLS_PER_CUTOFF)
            run_start, runs = _cell_runs(np.array(grid, dtype=np.int64), axis_cell, axis_image, offsets, ordered)
            self._grid, self._stencil = grid, (run_start, runs, by_rounding)
        self._cells_of = (edges, np.array(grid, dtype=np.int64))
        return self._cells_of[1]

    def _pair_pass(self, sorted_positions, cell_start, box, n_cells):
        """Kernel sums (no self term, sorted order), the chunks' first particles and the pair cache bounds."""
        n = len(sorted_positions[0])
        chunks = self._n_chunks
        # Chunks of whole cells holding about equal numbers of particles.
        chunk_cells = np.searchsorted(cell_start, np.linspace(0, n, chunks + 1)[1:-1])
        chunk_cells = np.concatenate(([0], chunk_cells, [len(cell_start) - 1])).astype(np.int64)
        ideal_pairs = 0.5 * n * (4.0 * math.pi / 3.0) * self.cutoff**3 * n / np.prod(box)
        wanted = int(_PAIR_CAPACITY_FACTOR * ideal_pairs / chunks) + 64
        if self._pair_j.shape[1] < wanted:
            self._allocate_cache(wanted)
        nsum = np.empty((chunks, n))
        pair_first = np.empty(n, dtype=np.int64)
        pair_last = np.empty(n, dtype=np.int64)
        pair_count = np.zeros(chunks, dtype=np.int64)
        while True:
            run_chunks(
                _density_pass, _density_chunk, chunks,
                *sorted_positions, box, n_cells, cell_start, *self._stencil,
                chunk_cells, self.cutoff**2, self._w_poly, self._g_poly, self._g_inverse,
                nsum, pair_first, pair_last, self._pair_j, self._pair_v, pair_count,
            )  # fmt: skip
            needed = int(pair_count.max())
            if needed <= self._pair_j.shape[1]:
                break
            self._allocate_cache(int(1.2 * needed))
        return sum_chunks(nsum), cell_start[chunk_cells], pair_first, pair_last
