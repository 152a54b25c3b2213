"""The numba EoS force call, this tree against an earlier commit, timed interleaved in one process.

For each N (Table 1 HDPE melt, Nm = 32, kt_rm = 1, Nc = 128 by default, a
uniform random configuration at the reference density) the script builds the
``KernelDensityComputation`` of this tree and the one of ``--before`` (a git
commit: its ``forces/cell_pass.py`` and ``forces/numba_eos.py``, with
``--mixed`` its ``forces/numba_mixed.py`` too, are loaded from git as extra
modules of this package, so both share everything else),
then calls them alternately, ``--repeats`` times each, and reports the median
and the minimum CPU time per call (``time.process_time``: on a shared machine
the time the process was descheduled does not count; the minimum is the least
disturbed call) and the wall-clock median, with each phase of the call
(``profile``) and the ns per pair inside the kernel range (the pairs counted
by a k-d tree). On one thread unless ``--threads`` (several counts: each is
timed, interleaved; for two threads the CPU time counts both, so compare wall
times there. The counts alternate call by call, so every 2-thread call is the
first after a change of thread count, which is slower than the calls of a run
that keeps one count: ``threading_layer.py`` times the steady calls and gives
the efficiency). ``--locality`` adds this
tree called on the same positions put in its cell order: what keeping
OpenMM's particles sorted in space (a persistent permutation) could buy.
``--processes K`` repeats the comparison in K fresh processes and tabulates the
ratio of the two per process: the same comparison moves by a few per cent from
one process to the next (each lays out its arrays differently in memory).

    python benchmarks/bench_pair_pass.py --before 7f2a828 --locality --out docs/benchmarks/pair_pass
    python benchmarks/bench_pair_pass.py --threads 1 2 --sizes 2000 16000 128000 --out docs/benchmarks/threads
    python benchmarks/bench_pair_pass.py --mixed --threads 1 2 --out docs/benchmarks/mixed_pass/threads   # numba-mixed
    NUMBA_NUM_THREADS=1 python benchmarks/bench_pair_pass.py --mixed --before 6226fa3 --repeats 40 --out docs/benchmarks/mixed_pass/fixed_costs
    NUMBA_NUM_THREADS=1 python benchmarks/bench_pair_pass.py --mixed --before 6226fa3 --processes 5 --out docs/benchmarks/mixed_pass/fixed_costs/processes
    python benchmarks/bench_pair_pass.py --threads 1 2 --phase-clock wall --out docs/benchmarks/threading_layer/phases
    python benchmarks/bench_pair_pass.py --quick --out /tmp/pair_pass      # smoke run (tests)

Writes ``pair_pass.md`` and ``pair_pass.csv`` to ``--out``.
"""

from __future__ import annotations

import csv
import datetime
import importlib.util
import os
import statistics
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import openmm.unit as u

import openmm_kernelbd.forces
from openmm_kernelbd.scripting import command_line, script_parser, write_results
from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.forces.numba_mixed import MixedPrecisionComputation
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt

REPOSITORY = Path(__file__).resolve().parents[1]


def load_before(commit: str, mixed: bool = False):
    """``KernelDensityComputation`` (``mixed``: ``MixedPrecisionComputation``) as it was at ``commit``
    (its cell_pass, numba_eos and numba_mixed from git)."""
    names = {}
    for module in ("cell_pass", "numba_eos") + (("numba_mixed",) if mixed else ()):
        text = subprocess.run(
            ["git", "show", f"{commit}:openmm_kernelbd/forces/{module}.py"],
            cwd=REPOSITORY, check=True, capture_output=True, text=True,
        ).stdout  # fmt: skip
        text = text.replace("from .cell_pass import", "from .before_cell_pass import")
        text = text.replace("from .numba_eos import", "from .before_numba_eos import")
        name = f"openmm_kernelbd.forces.before_{module}"
        spec = importlib.util.spec_from_loader(name, loader=None)
        module_object = importlib.util.module_from_spec(spec)
        module_object.__package__ = "openmm_kernelbd.forces"
        sys.modules[name] = module_object
        exec(compile(text, f"<{commit}:{module}.py>", "exec"), module_object.__dict__)
        names[module] = module_object
    # Its profile() may predate the clock argument: give it the CPU clock through its time module.
    names["numba_eos"].time = types.SimpleNamespace(perf_counter=time.process_time)
    return names["numba_mixed"].MixedPrecisionComputation if mixed else names["numba_eos"].KernelDensityComputation


def phase_profile(computation, positions, box, cw, repeats: int, clock=time.process_time) -> dict:
    """Seconds of each phase of one call on ``clock`` (CPU time by default; median over ``repeats``)."""
    try:
        return computation.profile(positions, box, cw, repeats=repeats, clock=clock)
    except TypeError:  # a computation from before the clock argument (load_before set its clock)
        return computation.profile(positions, box, cw, repeats=repeats)


def scene(n_particles: int, nc: int, seed: int = 1):
    model = KernelBDModel(hdpe_melt(32, 1.0).fluid, n_neighbors=nc)
    edge = model.box_length_for(n_particles).value_in_unit(u.nanometer)
    positions = np.random.default_rng(seed).uniform(0.0, edge, (n_particles, 3))
    return model, positions, np.full(3, edge)


def cached_pairs(computation, positions, box) -> int:
    """Pairs inside the kernel range, counted by a direct k-d tree search."""
    from openmm_kernelbd.density import periodic_pairs

    return len(periodic_pairs(positions, box, computation.cutoff)[0])


def cell_order(computation, positions, box):
    """The permutation that puts particles in the computation's cell order (what a persistent sort would keep)."""
    from openmm_kernelbd.forces.cell_pass import sort_into_cells

    return sort_into_cells(np.ascontiguousarray(positions), box, computation._cells(box))[3]


def run(sizes, nc, before, threads, repeats, locality=False, out=print, mixed=False, phase_clock=time.process_time):
    rows = []
    classes = {"this tree": MixedPrecisionComputation if mixed else KernelDensityComputation}
    if before:
        classes = {f"before ({before})": load_before(before, mixed), **classes}
    for n_particles in sizes:
        model, positions, box = scene(n_particles, nc)
        inputs = {"random order": positions}
        if locality:
            probe = KernelDensityComputation(model.fluid, model.kernel, model.rc)
            inputs["cell order"] = positions[cell_order(probe, positions, box)]
        variants = {}
        for name, cls in classes.items():
            for count in threads:
                for order in inputs if name == "this tree" else ["random order"]:
                    variants[(name, count, order)] = cls(model.fluid, model.kernel, model.rc, threads=count)
        pairs = cached_pairs(variants[("this tree", threads[0], "random order")], positions, box)
        load = os.getloadavg()[0]
        samples = {key: ([], []) for key in variants}
        for computation, key in zip(variants.values(), variants):
            computation.energy_and_forces(inputs[key[2]], box, model.cw)  # compile / size the buffers
        for _ in range(repeats):
            for key, computation in variants.items():
                wall, cpu = time.perf_counter(), time.process_time()
                computation.energy_and_forces(inputs[key[2]], box, model.cw)
                samples[key][0].append(time.process_time() - cpu)
                samples[key][1].append(time.perf_counter() - wall)
        for key, computation in variants.items():
            name, count, order = key
            phases = phase_profile(computation, inputs[order], box, model.cw, max(5, repeats // 2), phase_clock)
            cpu, wall = samples[key]
            row = {
                "n": n_particles, "nc": nc, "variant": name, "input": order, "threads": count, "pairs": pairs,
                "cpu_median_ms": 1e3 * statistics.median(cpu), "cpu_min_ms": 1e3 * min(cpu),
                "wall_median_ms": 1e3 * statistics.median(wall), "wall_min_ms": 1e3 * min(wall),
                "ns_per_pair_median": 1e9 * statistics.median(cpu) / pairs, "ns_per_pair_min": 1e9 * min(cpu) / pairs,
                **{f"{phase}_ms": 1e3 * value for phase, value in phases.items()},
                "load_before": load, "load_after": os.getloadavg()[0],
            }  # fmt: skip
            rows.append(row)
            out(f"N = {n_particles}, {name}, {order}, {count} thr: {row['ns_per_pair_median']:.2f} ns/pair CPU "
                f"(min {row['ns_per_pair_min']:.2f}), wall median {row['wall_median_ms']:.2f} ms, load {load:.1f}")
    return rows


def markdown(rows, command, machine, phase_clock="cpu") -> str:
    phases = [key for key in rows[0] if key.endswith("_ms") and not key.startswith(("cpu_", "wall_"))]
    lines = [
        "# The numba EoS force call: before and after, interleaved in one process",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        "",
        f"Machine: {machine}. Shared with other developers' jobs: the 1-min load average at the start and end"
        " of each size is in the table (above the core count means the timings shared the cores).",
        "",
        "Scene: Table 1 HDPE melt (Nm = 32, kt_rm = 1), uniform random positions at the reference density;"
        " one `energy_and_forces` call (cell list rebuilt, both passes, the EoS step, forces back in particle order)."
        " CPU time per call (`time.process_time`), the variants called alternately; pairs counted by a k-d tree."
        + (" The phase columns are wall-clock medians (`profile` with `time.perf_counter`), so on several threads"
           " the serial phases' share of the call shows." if phase_clock == "wall" else
           " The phase columns are CPU-time medians (`profile`; on several threads both threads' time counts)."),
        "",
        "| N / Nc | variant | input | threads | pairs | CPU ms, median | CPU ms, min | wall ms, median | wall ms, min | ns/pair, median | ns/pair, min | "
        + " | ".join(p[:-3] + " ms" for p in phases) + " | load before / after |",
        "|---|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(phases) + "---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['n']} / {row['nc']} | {row['variant']} | {row['input']} | {row['threads']} | {row['pairs']} | {row['cpu_median_ms']:.3f} | "
            f"{row['cpu_min_ms']:.3f} | {row['wall_median_ms']:.3f} | {row['wall_min_ms']:.3f} | {row['ns_per_pair_median']:.2f} | {row['ns_per_pair_min']:.2f} | "
            + " | ".join(f"{row[p]:.3f}" for p in phases)
            + f" | {row['load_before']:.1f} / {row['load_after']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def compare_in_processes(args, command: str, arguments: list[str]) -> int:
    """``--processes K``: the same comparison in K fresh processes, one after the other, and a table
    of this tree's CPU median over the before commit's, per process and size, with their median."""
    if not args.before:
        raise SystemExit("--processes compares this tree with --before: name a commit")
    passed_on = []
    skip = False
    for argument in arguments:  # the command's own arguments, less --processes and --out
        if skip:
            skip = False
        elif argument in ("--processes", "--out"):
            skip = True
        elif not argument.startswith(("--processes=", "--out=")):
            passed_on.append(argument)
    ratios = {}
    for k in range(1, args.processes + 1):
        out = args.out / f"process_{k}"
        subprocess.run([sys.executable, __file__, *passed_on, "--out", str(out)], check=True)
        rows = list(csv.DictReader(open(out / "pair_pass.csv")))
        for row in rows:
            if row["variant"] == "this tree" and row["input"] == "random order":
                before = next(r for r in rows if r["variant"] != "this tree" and r["n"] == row["n"] and r["threads"] == row["threads"])
                ratios.setdefault((int(row["n"]), int(row["threads"])), []).append(float(row["cpu_median_ms"]) / float(before["cpu_median_ms"]))
    lines = [
        "# The numba EoS force call: this tree over an earlier commit, in fresh processes",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        "",
        f"Machine: {describe_machine()}.",
        "",
        f"Each process ran the comparison of `process_K/pair_pass.md` (this tree and {args.before} called alternately,"
        " CPU time per call). The ratios are this tree's median over the other's; below 1 is faster.",
        "",
        "| N | threads | " + " | ".join(f"process {k}" for k in range(1, args.processes + 1)) + " | median |",
        "|---|---|" + "---|" * (args.processes + 1),
    ]
    for (n, threads), values in ratios.items():
        lines.append(f"| {n} | {threads} | " + " | ".join(f"{v:.3f}" for v in values) + f" | {statistics.median(values):.3f} |")
    write_results(args.out, "pair_pass", "\n".join(lines) + "\n",
                  [{"n": n, "threads": t, "process": k + 1, "ratio": v} for (n, t), values in ratios.items() for k, v in enumerate(values)])
    print("\n".join(lines))
    return 0


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=REPOSITORY / "docs" / "benchmarks" / "pair_pass", quick="N = 600, Nc = 32, 3 repeats, no before")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--nc", type=int, default=128)
    parser.add_argument("--before", help="a git commit to time against (its cell_pass.py and numba_eos.py; with --mixed, numba_mixed.py too)")
    parser.add_argument("--threads", type=int, nargs="+", default=[1], help="numba thread counts, each timed")
    parser.add_argument("--locality", action="store_true", help="also time this tree on the positions put in cell order")
    parser.add_argument("--repeats", type=int, default=40)
    parser.add_argument("--mixed", action="store_true", help="time the numba-mixed backend's computation as 'this tree'")
    parser.add_argument("--phase-clock", choices=["cpu", "wall"], default="cpu",
                        help="the clock of the phase columns: CPU time (both threads counted) or wall clock (the serial phases' share)")
    parser.add_argument("--processes", type=int, default=1,
                        help="run the comparison this many times, each in a fresh process (into out/process_K), and tabulate "
                             "this tree's time over --before's per process: a process's memory layout moves a call by a few %%")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.nc, args.repeats, args.before, args.locality = [600], 32, 3, None, True
    command = command_line(__file__, argv).strip()
    if args.processes > 1:
        return compare_in_processes(args, command, sys.argv[1:] if argv is None else list(argv))
    clock = time.perf_counter if args.phase_clock == "wall" else time.process_time
    rows = run(args.sizes, args.nc, args.before, args.threads, args.repeats, args.locality, mixed=args.mixed, phase_clock=clock)
    write_results(args.out, "pair_pass", markdown(rows, command, describe_machine(), args.phase_clock), rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
