"""The fixed costs of one EoS force call, piece by piece, against the forms they replaced (issue 24).

At N = 2000 the pair passes take about 85 % of a call; the rest is a cell sort, the EoS,
the force sum back into particle order and the Python around them. This script times, on
one thread (wall clock, the median of interleaved repeats), each piece of the current code
next to the form it replaced, written out here:

- the cell sort (``cell_pass.sort_into_cells``) on positions inside the box and on the same
  positions moved by whole box lengths (as OpenMM passes them once particles have diffused
  out), against its two earlier forms: a divide per coordinate, and a branch on whether
  the coordinate is in the box (the three sort the same positions to the same bits);
- the chunks' force sum into particle order (``cell_pass.unsort_forces``) against the
  earlier loop over x, y and z around the loop over chunks;
- the finite check of the positions (``cell_pass.all_finite``) against
  ``np.isfinite(positions).all()``;
- numba's thread setting (``numba.get_num_threads`` and ``numba.set_num_threads``), which
  the call now touches only when the thread count changes;
- the EoS step between the passes: the compiled loop (``forces.eos_loop``) against the
  numpy it replaced (the Fluid's ``f_ex`` summed and ``p_ex / n^2``, with n made in place).

    python benchmarks/fixed_costs.py --out docs/benchmarks/mixed_pass/fixed_costs
    python benchmarks/fixed_costs.py --quick --out /tmp/fixed_costs      # smoke run (tests)

Writes ``fixed_costs.md`` and ``fixed_costs.csv`` to ``--out``.
"""

from __future__ import annotations

import datetime
import math
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np

from openmm_kernelbd.forces.cell_pass import all_finite, sort_into_cells, unsort_forces
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scripting import command_line, script_parser, write_results

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pair_pass import scene  # noqa: E402

REPOSITORY = Path(__file__).resolve().parents[1]


@numba.njit
def earlier_sort(positions, box, n_cells, branch_on_the_box):
    """``sort_into_cells`` in its earlier forms: a divide per coordinate to wrap it and one to
    find its cell (6226fa3), or, with ``branch_on_the_box``, no divide for a coordinate in the
    box and multiplies for the rest (9229994)."""
    n = positions.shape[0]
    wrapped = np.empty((n, 3))
    cell = np.empty(n, dtype=np.int64)
    counts = np.zeros(n_cells[0] * n_cells[1] * n_cells[2] + 1, dtype=np.int64)
    for i in range(n):
        k = 0
        for d in (2, 1, 0):
            length = box[d]
            x = positions[i, d]
            if not branch_on_the_box:
                x -= length * math.floor(x / length)
                if x >= length:
                    x = 0.0
                k = k * n_cells[d] + min(int(x * n_cells[d] / length), n_cells[d] - 1)
            else:
                if not (0.0 <= x < length):
                    x -= length * math.floor(x * (1.0 / length))
                    if x < 0.0:
                        x += length
                    if x >= length:
                        x -= length
                    if not (0.0 <= x < length):
                        x = 0.0
                k = k * n_cells[d] + min(int(x * (n_cells[d] / length)), n_cells[d] - 1)
            wrapped[i, d] = x
        cell[i] = k
        counts[k + 1] += 1
    for k in range(counts.shape[0] - 1):
        counts[k + 1] += counts[k]
    cell_start = counts.copy()
    order = np.empty(n, dtype=np.int64)
    xs, ys, zs = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        slot = counts[cell[i]]
        counts[cell[i]] += 1
        order[slot] = i
        xs[slot], ys[slot], zs[slot] = wrapped[i, 0], wrapped[i, 1], wrapped[i, 2]
    return xs, ys, zs, order, cell_start


@numba.njit
def nested_unsort(forces, order):
    """The force sum as it was before: a loop over x, y and z around the loop over chunks."""
    out = np.empty((forces.shape[1], 3))
    for k in range(forces.shape[1]):
        for d in range(3):
            s = 0.0
            for c in range(forces.shape[0]):
                s += forces[c, k, d]
            out[order[k], d] = s
    return out


def thread_setting():
    """What the call did before on every call: read, set, read and set back numba's thread count."""
    previous = numba.get_num_threads()
    numba.set_num_threads(previous)
    numba.get_num_threads()
    numba.set_num_threads(previous)


def numpy_eos_step(fluid, nsum, self_value, cw):
    """The EoS step as numba_eos computed it before ``eos_loop``: the Fluid's numpy methods."""
    n = nsum.copy()  # the call made n in place from pass 1's array; a copy keeps nsum for the next repeat
    n += self_value
    n *= cw
    energy = float(fluid.f_ex(n).sum())
    fprime = cw * fluid.p_ex(n)
    fprime /= n * n
    return energy, fprime


def pieces(n_particles: int):
    """Whether each replaced form agrees with the current one, and (piece, form, function) for each
    timed piece, on the Table 1 melt at N = n_particles, Nc = 128."""
    model, positions, box = scene(n_particles, 128)
    computation = KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=1)
    n_cells = computation._cells(box)
    moved = positions + box * np.random.default_rng(2).integers(-3, 4, positions.shape)
    order = sort_into_cells(positions, box, n_cells)[3]
    forces = np.random.default_rng(3).normal(size=(1, n_particles, 3))
    self_value = model.kernel.self_value(model.rc)
    nsum = computation.kernel_density(positions, box, model.cw) / model.cw - self_value
    compiled = computation._compiled_eos(nsum, self_value, model.cw)
    before = numpy_eos_step(model.fluid, nsum, self_value, model.cw)
    # the replaced forms must compute what the current ones do: checked, and written beside the times
    sorts = [sort_into_cells(positions, box, n_cells)] + [earlier_sort(positions, box, n_cells, branch) for branch in (False, True)]
    agree = {
        "cell sort": all(np.array_equal(a, b) for other in sorts[1:] for a, b in zip(sorts[0], other)),
        "force sum into particle order": bool(np.array_equal(unsort_forces(forces, order), nested_unsort(forces, order))),
        "finite check": all_finite(positions) == bool(np.isfinite(positions).all()),
        "EoS step": f"f' {'the same bits' if np.array_equal(compiled[1], before[1]) else 'differs'}; energy {abs(compiled[0] - before[0]) / abs(before[0]):.1e} apart (relative)",
    }
    return agree, [
        ("cell sort", "in the box, no branches (now)", lambda: sort_into_cells(positions, box, n_cells)),
        ("cell sort", "moved by box lengths, no branches (now)", lambda: sort_into_cells(moved, box, n_cells)),
        ("cell sort", "in the box, divides (6226fa3)", lambda: earlier_sort(positions, box, n_cells, False)),
        ("cell sort", "moved by box lengths, divides (6226fa3)", lambda: earlier_sort(moved, box, n_cells, False)),
        ("cell sort", "in the box, branch on the box (9229994)", lambda: earlier_sort(positions, box, n_cells, True)),
        ("cell sort", "moved by box lengths, branch on the box (9229994)", lambda: earlier_sort(moved, box, n_cells, True)),
        ("force sum into particle order", "x, y, z side by side (now)", lambda: unsort_forces(forces, order)),
        ("force sum into particle order", "loop over x, y, z around the chunks (before)", lambda: nested_unsort(forces, order)),
        ("finite check", "all_finite (now)", lambda: all_finite(positions)),
        ("finite check", "np.isfinite(...).all() (before)", lambda: np.isfinite(positions).all()),
        ("numba thread setting", "one read (now, threads unchanged)", numba.get_num_threads),
        ("numba thread setting", "read, set, read, set back (before)", thread_setting),
        ("EoS step", "compiled loop, eos_loop (now)", lambda: computation._compiled_eos(nsum, self_value, model.cw)),
        ("EoS step", "the Fluid's numpy f_ex and p_ex (before)", lambda: numpy_eos_step(model.fluid, nsum, self_value, model.cw)),
    ]


def run(sizes, repeats, out=print):
    rows = []
    for n_particles in sizes:
        agree, timed = pieces(n_particles)
        for _, _, function in timed:
            function()  # compile
        samples = [[] for _ in timed]
        for _ in range(repeats):
            for sample, (_, _, function) in zip(samples, timed):
                start = time.perf_counter()
                function()
                sample.append(time.perf_counter() - start)
        for sample, (piece, form, _) in zip(samples, timed):
            row = {"n": n_particles, "piece": piece, "form": form, "median_us": 1e6 * statistics.median(sample), "min_us": 1e6 * min(sample),
                   "same_result": agree.get(piece, "")}
            rows.append(row)
            out(f"N = {n_particles}, {piece}, {form}: {row['median_us']:.2f} us (min {row['min_us']:.2f})")
    return rows


def markdown(rows, command, machine) -> str:
    lines = [
        "# The fixed costs of one EoS force call, piece by piece (issue 24)",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        "",
        f"Machine: {machine}.",
        "",
        "Scene: Table 1 HDPE melt (Nm = 32, kt_rm = 1), Nc = 128, uniform random positions at the reference density;"
        " one thread; wall clock per call, the pieces called in turn, median and minimum over the repeats."
        " The forms marked 'before' are the code these pieces replaced, kept in `benchmarks/fixed_costs.py`.",
        "",
        "| N | piece | form | us, median | us, min | same result as the other form |",
        "|---|---|---|---|---|---|",
    ]
    lines += [f"| {r['n']} | {r['piece']} | {r['form']} | {r['median_us']:.2f} | {r['min_us']:.2f} | {r['same_result']} |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=REPOSITORY / "docs" / "benchmarks" / "mixed_pass" / "fixed_costs", quick="N = 600, 20 repeats")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--repeats", type=int, default=2000)
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.repeats = [600], 20
    numba.set_num_threads(1)  # the one-thread path of unsort_forces, as the Done-when's timings use
    rows = run(args.sizes, args.repeats)
    write_results(args.out, "fixed_costs", markdown(rows, command_line(__file__, argv).strip(), describe_machine()), rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
