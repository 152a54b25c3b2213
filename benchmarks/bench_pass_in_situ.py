"""The EoS force call timed where it runs: inside OpenMM steps, against the same call timed alone (issue 24).

``bench_mixed_pass.py --backends-only`` times each backend's call on one fixed
configuration, the two backends called alternately. Every call of one backend then
follows a call of the other, which has filled the caches with its own arrays (the double
backend's pair cache alone is about 15 MB at N = 16 000). In a simulation a backend's
call follows the same backend's call of the step before, with only OpenMM's
integration between them. This script times the same computation three ways, in one
process, on one thread (CPU time, ``time.process_time``), for each N (Table 1 HDPE melt,
Nm = 32, kt_rm = 1, Nc = 128 by default):

- ``in a simulation``: the model's Simulation (Euler, NVT, dt = 0.1 dt_crit, OpenMM's
  CPU platform with ``Threads`` 1, positions ``random``, one numba thread) stepped
  ``--steps`` steps per round, the two backends' Simulations taking turns round by
  round; each ``energy_and_forces`` call OpenMM makes is timed. The first call of a
  round follows the other backend's round, so it is reported apart ("first of a round");
  the others ("in a simulation") follow a step of their own backend;
- ``alone, alternating backends``: what ``bench_mixed_pass.py --backends-only`` does, on
  the positions each Simulation had after its first two steps, ``--repeats`` calls each;
- ``alone, back to back``: the same positions, ``--repeats`` calls of one backend in a row.

Every round runs all routes of both backends in turn, and the table gives each route's
per-round ratio to the back-to-back calls (each round's median over the same round's), which
a change of the machine's speed between rounds does not move.

The pairs inside the kernel range are counted by a k-d tree on the positions of each
round (they move little: the melt is at its EoS density). ns per pair is each call's
CPU time over the pairs of its round's configuration.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_pass_in_situ.py --rounds 60 --out docs/benchmarks/mixed_pass/in_situ
    python benchmarks/bench_pass_in_situ.py --quick --out /tmp/in_situ      # smoke run (tests)

Writes ``in_situ.md`` and ``in_situ.csv`` to ``--out``.
"""

from __future__ import annotations

import datetime
import os
import statistics
import sys
import time
from pathlib import Path

from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.forces.cell_pass import state_positions_and_edges
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.forces.numba_mixed import MixedPrecisionComputation
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.scripting import command_line, script_parser, write_results

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_lm_tax import model_simulation  # noqa: E402
from bench_pair_pass import cached_pairs  # noqa: E402

HERE = Path(__file__).resolve().parent
BACKENDS = ("numba", "numba-mixed")
ROUTES = ("in a simulation", "first of a round", "alone, alternating backends", "alone, back to back")


class CallTimes:
    """Times every ``energy_and_forces`` call of the numba computations, under the label set in ``label``.

    Both backends' computations inherit ``energy_and_forces`` from ``KernelDensityComputation``:
    wrapping it there times every call OpenMM makes through either PythonForce.
    """

    def __init__(self):
        self.label = None
        self.samples = {}
        self._original = KernelDensityComputation.energy_and_forces

    def __enter__(self):
        original, times = self._original, self

        def timed(computation, positions, box_lengths, cw):
            start = time.process_time()
            result = original(computation, positions, box_lengths, cw)
            if times.label is not None:
                times.samples.setdefault(times.label, []).append(time.process_time() - start)
            return result

        KernelDensityComputation.energy_and_forces = timed
        return self

    def __exit__(self, *exc):
        KernelDensityComputation.energy_and_forces = self._original
        return False


def state_of(simulation):
    """Positions [nm] (N, 3) and box edges [nm] of ``simulation`` now."""
    return state_positions_and_edges(simulation.context.getState(getPositions=True))


def alone_computation(backend, nc):
    """A computation like the one the model's PythonForce of ``backend`` runs, and its Cw."""
    model = KernelBDModel(hdpe_melt(32, 1.0).fluid, n_neighbors=nc)
    cls = MixedPrecisionComputation if backend == "numba-mixed" else KernelDensityComputation
    return cls(model.fluid, model.kernel, model.rc, threads=1), model.cw


def run_size(n_particles, nc, rounds, steps, repeats, out=print):
    simulations = {backend: model_simulation(n_particles, nc, "euler", backend) for backend in BACKENDS}
    alone = {backend: alone_computation(backend, nc) for backend in BACKENDS}
    counter = alone["numba"][0]  # any computation: cached_pairs reads its cutoff
    with CallTimes() as times:
        for simulation in simulations.values():
            simulation.step(2)  # compile, size the buffers
        # alone: each backend's computation on its Simulation's positions after those steps
        alone = {backend: (*alone[backend], *state_of(simulations[backend])) for backend in BACKENDS}
        alone_pairs = {backend: cached_pairs(counter, positions, box) for backend, (_, _, positions, box) in alone.items()}
        for computation, cw, positions, box in alone.values():
            computation.energy_and_forces(positions, box, cw)
        pairs = {backend: [] for backend in BACKENDS}
        per_round = {}
        load = os.getloadavg()[0]
        # Each round runs every route of both backends, so that a drift of the machine's speed
        # reaches all routes alike.
        for _ in range(rounds):
            start = {key: len(seconds) for key, seconds in times.samples.items()}
            for backend, simulation in simulations.items():
                times.label = (backend, "round")
                simulation.step(steps)
                calls = times.samples.pop(times.label)
                times.samples.setdefault((backend, "first of a round"), []).append(calls[0])
                times.samples.setdefault((backend, "in a simulation"), []).extend(calls[1:])
                times.label = None
                pairs[backend] += [cached_pairs(counter, *state_of(simulation))] * len(calls)
            for _ in range(repeats):
                for backend, (computation, cw, positions, box) in alone.items():
                    times.label = (backend, "alone, alternating backends")
                    computation.energy_and_forces(positions, box, cw)
            for backend, (computation, cw, positions, box) in alone.items():
                times.label = (backend, "alone, back to back")
                for _ in range(repeats):
                    computation.energy_and_forces(positions, box, cw)
            times.label = None
            for key, seconds in times.samples.items():  # this round's calls: its median per route
                per_round.setdefault(key, []).append(statistics.median(seconds[start.get(key, 0):]))
        load_after = os.getloadavg()[0]
    rows = []
    for backend in BACKENDS:
        mean_pairs = statistics.mean(pairs[backend])
        for route in ROUTES:
            seconds = times.samples[(backend, route)]
            per_pair = alone_pairs[backend] if route.startswith("alone") else mean_pairs
            ns = sorted(1e9 * s / per_pair for s in seconds)
            quartiles = statistics.quantiles(ns, n=4) if len(ns) > 1 else ns * 3
            # each round's median over the same round's back-to-back median, per pair: a drift of
            # the machine's speed between rounds cancels
            reference = alone_pairs[backend]
            ratios = sorted((m / per_pair) / (b / reference) for m, b in zip(per_round[(backend, route)], per_round[(backend, "alone, back to back")]))
            ratio_quartiles = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else ratios * 3
            rows.append({"N": n_particles, "Nc": nc, "backend": backend, "route": route, "calls": len(ns),
                         "pairs": round(per_pair), "ns_per_pair_median": statistics.median(ns), "ns_per_pair_q1": quartiles[0],
                         "ns_per_pair_q3": quartiles[2], "ns_per_pair_min": ns[0], "per_round_ratio_median": statistics.median(ratios),
                         "per_round_ratio_q1": ratio_quartiles[0], "per_round_ratio_q3": ratio_quartiles[2],
                         "load_before": load, "load_after": load_after})  # fmt: skip
            out(f"N = {n_particles}, {backend}, {route}: {rows[-1]['ns_per_pair_median']:.2f} ns/pair "
                f"[{quartiles[0]:.2f}, {quartiles[2]:.2f}], {len(ns)} calls, load {load:.1f}")
    return rows


def markdown(rows, command, machine) -> str:
    lines = [
        "# The EoS force call inside OpenMM steps and alone (issue 24)",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        "",
        f"Machine: {machine}; 1-min load average before / after each size in the table.",
        "",
        "Table 1 HDPE melt (Nm = 32, kt_rm = 1), Euler, NVT, dt = 0.1 dt_crit, OpenMM CPU platform, `Threads` 1, "
        "one numba thread. CPU time of each `energy_and_forces` call (`time.process_time`) over the pairs inside "
        "the kernel range (k-d tree); median [quartiles] and minimum over the calls. 'per round / back to back' "
        "is each round's median ns/pair of the route over the same round's median alone back to back, "
        "median [quartiles] over the rounds. Routes: the script's docstring.",
        "",
        "| N / Nc | backend | route | calls | pairs | ns/pair, median [quartiles] | ns/pair, min | per round / back to back | load before / after |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['N']} / {r['Nc']} | {r['backend']} | {r['route']} | {r['calls']} | {r['pairs']} | "
                     f"{r['ns_per_pair_median']:.2f} [{r['ns_per_pair_q1']:.2f}, {r['ns_per_pair_q3']:.2f}] | "
                     f"{r['ns_per_pair_min']:.2f} | {r['per_round_ratio_median']:.3f} [{r['per_round_ratio_q1']:.3f}, "
                     f"{r['per_round_ratio_q3']:.3f}] | {r['load_before']:.1f} / {r['load_after']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=HERE.parent / "docs" / "benchmarks" / "mixed_pass" / "in_situ",
                           quick="N = 600, Nc = 32, 3 rounds of 3 steps, 2 calls alone")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--nc", type=int, default=128)
    parser.add_argument("--rounds", type=int, default=30)
    parser.add_argument("--steps", type=int, default=11, help="steps per backend per round")
    parser.add_argument("--repeats", type=int, default=4, help="calls of each backend alone, per route and round")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.nc, args.rounds, args.steps, args.repeats = [600], 32, 3, 3, 2
    rows = []
    for n in args.sizes:
        rows += run_size(n, args.nc, args.rounds, args.steps, args.repeats)
    write_results(args.out, "in_situ", markdown(rows, command_line(__file__, argv).strip(), describe_machine()), rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
