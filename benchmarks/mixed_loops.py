"""The pieces of the mixed-precision backend's pass, timed alone (issue 24; docs/benchmarks/mixed_pass/README.md).

- the two pair loops of ``forces/numba_mixed.py`` (``_density_pairs``, ``_force_pairs``)
  over L contiguous candidates, called from a loop compiled with the same fastmath
  flags, in ns per candidate: long runs (what the x-row layout gives) against short
  ones (what a run of cells holds);
- a float32 square root on 8 lanes against a float64 one on 4;
- the per-row gather (``_gather_row``) over every x-row of the benchmark scene, in ns
  per gathered slot, with the slots per particle;
- pass 1 entered through numba's parallel region (``_density_pass``, ``prange`` over one
  chunk) against a plain call of its chunk kernel (what ``cell_pass.run_chunks`` does on
  one thread), in us per call.

One thread, CPU time, best of ``--repeats``.

    NUMBA_NUM_THREADS=1 python benchmarks/mixed_loops.py --out docs/benchmarks/mixed_pass
    python benchmarks/mixed_loops.py --quick --out /tmp/mixed_loops      # smoke run (tests)

Writes ``loops.md`` to ``--out``.
"""

from __future__ import annotations

import datetime
import sys
import time
from pathlib import Path

import numba
import numpy as np

from openmm_kernelbd.forces import numba_mixed
from openmm_kernelbd.forces.cell_pass import PAIR_FASTMATH, sort_into_cells
from openmm_kernelbd.forces.numba_mixed import MixedPrecisionComputation
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scripting import script_parser

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pair_pass import scene  # noqa: E402

REPOSITORY = Path(__file__).resolve().parents[1]


@numba.njit(fastmath=PAIR_FASTMATH)
def _density_loop(reps, px, py, pz, pk, pw, out):
    total = np.float32(0.0)
    half = np.float32(0.5)
    for _ in range(reps):
        total += numba_mixed._density_pairs(half, half, half, np.float32(-1.0), px, py, pz, pk, pw, out)
    return total


@numba.njit(fastmath=PAIR_FASTMATH)
def _force_loop(reps, qx, qy, qz, qf, gg, bx, by, bz):
    total = np.float32(0.0)
    half = np.float32(0.5)
    for _ in range(reps):
        fx, fy, fz = numba_mixed._force_pairs(half, half, half, np.float32(0.1), qx, qy, qz, qf, gg, bx, by, bz)
        total += fx
    return total


@numba.njit(fastmath=PAIR_FASTMATH)
def _sqrt32(values, reps):
    total = np.float32(0.0)
    for r in range(reps):
        for t in range(values.shape[0]):
            total += np.sqrt(values[t] + np.float32(r))
    return total


@numba.njit(fastmath=PAIR_FASTMATH)
def _sqrt64(values, reps):
    total = 0.0
    for r in range(reps):
        for t in range(values.shape[0]):
            total += np.sqrt(values[t] + r)
    return total


@numba.njit
def _gather_all(xs, ys, zs, box, inverse_rc, nx, cell_start, table, most):
    gx, gy, gz = np.empty(most, np.float32), np.empty(most, np.float32), np.empty(most, np.float32)
    key, gj = np.empty(most, np.float32), np.empty(most, np.int32)
    slot_start = np.empty(nx + 1, np.int64)
    slots = 0
    for row in range(table.shape[0]):
        slots += numba_mixed._gather_row(row, xs, ys, zs, box, inverse_rc, nx, cell_start, table, gx, gy, gz, key, gj, slot_start)
    return slots


def best(function, repeats):
    times = []
    for _ in range(repeats):
        start = time.process_time()
        function()
        times.append(time.process_time() - start)
    return min(times)


def pair_loops(lengths, repeats, reps):
    rows = []
    rng = np.random.default_rng(0)
    for length in lengths:
        arrays = [rng.random(length).astype(np.float32) for _ in range(8)]
        density_args = (arrays[0], arrays[1], arrays[2], arrays[3], arrays[4], arrays[5])
        _density_loop(1, *density_args)
        _force_loop(1, *arrays)
        for name, run in (("pass 1 loop (_density_pairs)", lambda: _density_loop(reps, *density_args)),
                          ("pass 2 loop (_force_pairs)", lambda: _force_loop(reps, *arrays))):  # fmt: skip
            rows.append((name, length, 1e9 * best(run, repeats) / (reps * length)))
    return rows


def square_roots(repeats, reps):
    values = np.random.default_rng(1).random(1024)
    v32 = values.astype(np.float32)
    _sqrt32(v32, 1)
    _sqrt64(values, 1)
    return [("float32 sqrt (8 lanes)", 1e9 * best(lambda: _sqrt32(v32, reps), repeats) / (reps * 1024)),
            ("float64 sqrt (4 lanes)", 1e9 * best(lambda: _sqrt64(values, reps), repeats) / (reps * 1024))]  # fmt: skip


def gathers(sizes, repeats):
    rows = []
    for n_particles in sizes:
        model, positions, box = scene(n_particles, 128)
        computation = MixedPrecisionComputation(model.fluid, model.kernel, model.rc, threads=1)
        n_cells = computation._cells(box)
        table, nx, chunk_rows = computation._setup(n_cells)[:3]
        xs, ys, zs, order, cell_start = sort_into_cells(np.ascontiguousarray(positions), box, n_cells)
        most = numba_mixed._slot_counts(cell_start, table, nx, chunk_rows)[1]
        inverse_rc = computation._inverse_rc
        slots = _gather_all(xs, ys, zs, box, inverse_rc, nx, cell_start, table, most)
        seconds = best(lambda: _gather_all(xs, ys, zs, box, inverse_rc, nx, cell_start, table, most), repeats)
        rows.append((n_particles, tuple(int(v) for v in n_cells), slots / n_particles, 1e9 * seconds / slots))
    return rows


def parallel_region(sizes, repeats):
    """us per pass-1 call at each N: through the parallel region, and the chunk kernel called directly."""
    rows = []
    for n_particles in sizes:
        model, positions, box = scene(n_particles, 128)
        computation = MixedPrecisionComputation(model.fluid, model.kernel, model.rc, threads=1)
        computation.energy_and_forces(positions, box, model.cw)  # sizes the buffers
        n_cells = computation._cells(box)
        table, nx, chunk_rows, block_start, row_offset = computation._setup(n_cells)
        xs, ys, zs, order, cell_start = sort_into_cells(np.ascontiguousarray(positions), box, n_cells)
        nsum = np.empty((len(chunk_rows) - 1, n_particles))
        needed = np.zeros(len(chunk_rows) - 1, dtype=np.int64)
        arguments = (xs, ys, zs, box, computation._inverse_rc, nx, cell_start, table, chunk_rows, nsum,
                     computation._cache32, computation._gathered, block_start, row_offset, needed)  # fmt: skip
        numba_mixed._density_pass(*arguments)
        numba_mixed._density_chunk(0, *arguments)
        region = best(lambda: numba_mixed._density_pass(*arguments), repeats)
        direct = best(lambda: [numba_mixed._density_chunk(c, *arguments) for c in range(len(chunk_rows) - 1)], repeats)
        rows.append((n_particles, 1e6 * region, 1e6 * direct))
    return rows


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=REPOSITORY / "docs" / "benchmarks" / "mixed_pass", quick="short loops, N = 2000 only, 2 repeats")
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args(argv)
    reps, sizes = (20000, [2000, 16000]) if not args.quick else (200, [2000])
    repeats = 2 if args.quick else args.repeats
    command = "python benchmarks/mixed_loops.py " + " ".join(argv if argv is not None else sys.argv[1:])
    loops = pair_loops([16, 32, 256], repeats, reps)
    roots = square_roots(repeats, max(1, reps // 10))
    gathered = gathers(sizes, repeats)
    regions = parallel_region(sizes, max(repeats, 30) if not args.quick else 2)
    lines = [
        "# The mixed-precision pass in pieces (issue 24)",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        f"Machine: {describe_machine()}. One thread, CPU time, best of {repeats}.",
        "",
        "## The pair loops, ns per candidate (L contiguous candidates per call)",
        "",
        "| loop | L | ns per candidate |",
        "|---|---|---|",
        *[f"| {name} | {length} | {ns:.3f} |" for name, length, ns in loops],
        "",
        "## Square roots, ns each",
        "",
        "| | ns |",
        "|---|---|",
        *[f"| {name} | {ns:.3f} |" for name, ns in roots],
        "",
        "## The per-row gather (`_gather_row`, every x-row of the scene once)",
        "",
        "| N (Nc = 128) | cells | slots per particle | ns per slot |",
        "|---|---|---|---|",
        *[f"| {n} | {'x'.join(map(str, cells))} | {per:.1f} | {ns:.2f} |" for n, cells, per, ns in gathered],
        "",
        "## Pass 1 through numba's parallel region or called directly (one thread; best of at least 30)",
        "",
        "| N (Nc = 128) | `_density_pass` (prange), us | `_density_chunk` per chunk, us |",
        "|---|---|---|",
        *[f"| {n} | {region:.1f} | {direct:.1f} |" for n, region, direct in regions],
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "loops.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
