"""Two threads against one on each numba threading layer: the force call and the whole step.

numba fixes its threading layer when a process first runs a parallel function,
so each layer is timed in a fresh worker process (``NUMBA_THREADING_LAYER``
set, ``NUMBA_NUM_THREADS=2``), and the workers alternate between the layers
for ``--rounds`` rounds, so that a drift of a shared machine touches both alike.
Each worker times, on 1 and 2 threads, for each backend and N:

* the force call (``energy_and_forces``);
* the step (``simulation.step(k)`` on OpenMM's CPU platform, 'Threads' 1 or 2,
  which is also the numba thread count; k steps make a call of about 50 ms).

The thread counts alternate in ``--blocks`` blocks of 3 untimed and 5 timed
calls: a run keeps one thread count, and the first calls after a change are
slower (threads are woken and spread over the cores again). That first call is
timed on its own as well (thread counts alternating call by call), and reported
beside the steady calls. Wall clock; the efficiency is wall(1 thread) /
(2 x wall(2 threads)) of the steady medians and minima.

``workqueue`` is what a pip-installed virtual environment ran before
``cell_pass`` loaded the tbb wheel's library (the loader could not find it,
and numba fell back without a word); ``tbb`` is what it runs now. The Table 1
HDPE melt (Nm = 32, kt_rm = 1), Nc = 128; uniform random positions for the
force call, the lattice start and dt = 0.1 dt_crit for the step.

    python benchmarks/threading_layer.py --out docs/benchmarks/threading_layer
    python benchmarks/threading_layer.py --quick --out /tmp/threading_layer     # seconds (tests)

Writes ``threading_layer.md`` and ``threading_layer.csv`` to ``--out``.
"""

from __future__ import annotations

import datetime
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]
LAYERS = ("workqueue", "tbb")
BACKENDS = ("numba", "numba-mixed")


def time_in_blocks(variants: dict, blocks: int, warm: int, timed: int, calls: int = 1) -> dict:
    """Wall seconds per call of each variant, in alternating blocks.

    Each block makes ``warm`` untimed calls, then ``timed`` timed ones: the first
    calls after a change of thread count are slow (threads are woken and placed
    on the cores again), which a run at one thread count pays once, not every call.
    ``calls`` is the count each call stands for (steps per ``step(calls)``).
    """
    samples = {key: [] for key in variants}
    for _ in range(blocks):
        for key, call in variants.items():
            for _ in range(warm):
                call()
            for _ in range(timed):
                start = time.perf_counter()
                call()
                samples[key].append((time.perf_counter() - start) / calls)
    return samples


def step_simulations(n_particles: int, nc: float, backend: str) -> dict:
    """The melt's Simulation on OpenMM's CPU platform with 'Threads' 1 and 2 (also the numba thread count)."""
    import openmm.unit as u

    from openmm_kernelbd import BrownianDynamics, KernelBDModel
    from openmm_kernelbd.scenes import hdpe_melt
    from openmm_kernelbd.stability import critical_timestep

    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    dt = 0.1 * critical_timestep(model, probe).value_in_unit(u.picosecond)
    dynamics = BrownianDynamics(timestep=dt * u.picosecond, friction=scene.friction)
    return {
        threads: model.create_simulation(n_particles, dynamics, platform="CPU", platform_properties={"Threads": str(threads)},
                                         positions="lattice", seed=1, backend=backend)
        for threads in (1, 2)
    }  # fmt: skip


def worker(sizes, nc, blocks: int) -> list[dict]:
    """This process's rows: the force call and the step on 1 and 2 threads, each backend and N."""
    sys.path.insert(0, str(REPOSITORY / "benchmarks"))
    import numba
    from bench_pair_pass import scene

    from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
    from openmm_kernelbd.forces.numba_mixed import MixedPrecisionComputation

    classes = {"numba": KernelDensityComputation, "numba-mixed": MixedPrecisionComputation}
    rows = []
    for backend in BACKENDS:
        for n_particles in sizes:
            model, positions, box = scene(n_particles, nc)
            computations = {t: classes[backend](model.fluid, model.kernel, model.rc, threads=t) for t in (1, 2)}
            calls = {t: (lambda c=c: c.energy_and_forces(positions, box, model.cw)) for t, c in computations.items()}
            simulations = step_simulations(n_particles, nc, backend)
            simulations[1].step(2)
            start = time.perf_counter()
            simulations[1].step(2)
            count = max(1, round(0.05 / ((time.perf_counter() - start) / 2)))  # steps in a call of about 50 ms
            steps = {t: (lambda s=s: s.step(count)) for t, s in simulations.items()}
            for what, variants, per_call in (("force call", calls, 1), ("step", steps, count)):
                first = time_in_blocks(variants, 2 * blocks, 0, 1, per_call)  # the first call after a change of thread count
                steady = time_in_blocks(variants, blocks, 3, 5, per_call)
                for threads in (1, 2):
                    rows.append({"what": what, "backend": backend, "n": n_particles, "threads": threads,
                                 "wall_median_ms": 1e3 * statistics.median(steady[threads]),
                                 "wall_min_ms": 1e3 * min(steady[threads]),
                                 "first_call_median_ms": 1e3 * statistics.median(first[threads]),
                                 "steps_per_call": per_call if what == "step" else 0})  # fmt: skip
    for row in rows:
        row["layer_in_use"] = numba.threading_layer()
    return rows


def run_rounds(sizes, nc, blocks, rounds, out=print) -> list[dict]:
    rows = []
    for round_number in range(1, rounds + 1):
        for layer in LAYERS:
            environment = {**os.environ, "NUMBA_THREADING_LAYER": layer, "NUMBA_NUM_THREADS": "2"}
            command = [sys.executable, __file__, "--worker", "--sizes", *map(str, sizes), "--nc", str(nc), "--blocks", str(blocks)]
            load = os.getloadavg()[0]
            result = subprocess.run(command, env=environment, capture_output=True, text=True, check=True)
            for row in json.loads(result.stdout.splitlines()[-1]):
                rows.append({"round": round_number, "layer": layer, **row, "load_before": load, "load_after": os.getloadavg()[0]})
            out(f"round {round_number}, {layer}: done, load {load:.1f}")
    return rows


def efficiencies(rows) -> list[dict]:
    """Per (round, layer, what, backend, N): wall(1) / (2 wall(2)) from the medians and from the minima."""
    table = []
    keys = sorted({(r["what"], r["backend"], r["n"], r["layer"], r["round"]) for r in rows})
    for what, backend, n, layer, round_number in keys:
        pick = {r["threads"]: r for r in rows if (r["what"], r["backend"], r["n"], r["layer"], r["round"]) == (what, backend, n, layer, round_number)}
        one, two = pick[1], pick[2]
        table.append({
            "what": what, "backend": backend, "n": n, "layer": layer, "round": round_number, "layer_in_use": two["layer_in_use"],
            "one_median_ms": one["wall_median_ms"], "two_median_ms": two["wall_median_ms"],
            "one_min_ms": one["wall_min_ms"], "two_min_ms": two["wall_min_ms"],
            "efficiency_medians": one["wall_median_ms"] / (2 * two["wall_median_ms"]),
            "efficiency_minima": one["wall_min_ms"] / (2 * two["wall_min_ms"]),
            "efficiency_first_calls": one["first_call_median_ms"] / (2 * two["first_call_median_ms"]),
            "two_first_ms": two["first_call_median_ms"],
            "load": f"{two['load_before']:.1f} / {two['load_after']:.1f}",
        })  # fmt: skip
    return table


def markdown(table, command, machine) -> str:
    lines = [
        "# Two threads against one on each numba threading layer",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        "",
        f"Machine: {machine}. 1-min load average before / after each worker in the last column.",
        "",
        "Each (layer, round) is one fresh process. Wall clock, the thread counts in alternating blocks of 3 untimed and"
        " 5 timed calls (steady); 'first call' is the median of calls made right after a change of thread count."
        " Efficiency = wall(1 thread) / (2 x wall(2 threads)). 'layer in use' is `numba.threading_layer()` in the worker.",
        "",
        "| what | backend | N | layer | round | layer in use | 1 thread, median / min [ms] | 2 threads, median / min [ms] | 2 threads, first call [ms] "
        "| efficiency, medians | efficiency, minima | efficiency, first calls | load |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in table:
        lines.append(
            f"| {row['what']} | {row['backend']} | {row['n']} | {row['layer']} | {row['round']} | {row['layer_in_use']} | "
            f"{row['one_median_ms']:.3f} / {row['one_min_ms']:.3f} | {row['two_median_ms']:.3f} / {row['two_min_ms']:.3f} | "
            f"{row['two_first_ms']:.3f} | {100 * row['efficiency_medians']:.0f} % | {100 * row['efficiency_minima']:.0f} % | "
            f"{100 * row['efficiency_first_calls']:.0f} % | {row['load']} |"
        )
    lines += ["", "Over the rounds (median of the rounds' efficiencies; min-max in brackets):", "",
              "| what | backend | N | layer | efficiency, medians | efficiency, minima | efficiency, first calls |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
    for key in sorted({(r["what"], r["backend"], r["n"], r["layer"]) for r in table}):
        picked = [r for r in table if (r["what"], r["backend"], r["n"], r["layer"]) == key]
        cells = []
        for name in ("efficiency_medians", "efficiency_minima", "efficiency_first_calls"):
            values = [100 * r[name] for r in picked]
            cells.append(f"{statistics.median(values):.0f} % ({min(values):.0f}-{max(values):.0f})")
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {key[3]} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    from openmm_kernelbd.scripting import command_line, script_parser, write_results

    parser = script_parser(__doc__, out=REPOSITORY / "docs" / "benchmarks" / "threading_layer", quick="N = 600, Nc = 32, 2 blocks, 1 round")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--nc", type=int, default=128)
    parser.add_argument("--blocks", type=int, default=8, help="blocks of 3 untimed and 5 timed calls per thread count")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--worker", action="store_true", help="(internal) time in this process and print the rows as JSON")
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.sizes, args.nc, args.blocks)))
        return 0
    if args.quick:
        args.sizes, args.nc, args.blocks, args.rounds = [600], 32, 2, 1
    from openmm_kernelbd.provenance import describe_machine

    command = command_line(__file__, argv).strip()
    rows = run_rounds(args.sizes, args.nc, args.blocks, args.rounds)
    table = efficiencies(rows)
    write_results(args.out, "threading_layer", markdown(table, command, describe_machine()), rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
