"""Is every core of this machine equally fast? One-thread force calls pinned to each CPU in turn.

A parallel pass with one chunk per thread finishes when its slowest thread
does, so a core that runs slower for a while (on a virtual machine: a host
core shared with another tenant) caps the two-thread efficiency whatever the
code does. This script measures that directly: the numba backend's one-thread
``energy_and_forces`` call (Table 1 HDPE melt, Nm = 32, kt_rm = 1, Nc = 128,
uniform random positions), the process pinned (``os.sched_setaffinity``) to
each CPU it may use in turn, ``--rounds`` rounds, wall clock per call. In each
round the CPUs are timed back to back, so the per-round ratio of two CPUs'
times compares them under the same conditions.

    python benchmarks/vcpu_speed.py --out docs/benchmarks/threading_layer/vcpu_speed
    python benchmarks/vcpu_speed.py --quick --out /tmp/vcpu_speed     # seconds (tests)

Writes ``vcpu_speed.md`` and ``vcpu_speed.csv`` to ``--out``.
"""

from __future__ import annotations

import datetime
import os
import statistics
import sys
import time
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]


def measure(n_particles: int, nc: int, rounds: int, backend: str) -> list[dict]:
    sys.path.insert(0, str(REPOSITORY / "benchmarks"))
    from bench_pair_pass import scene

    from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
    from openmm_kernelbd.forces.numba_mixed import MixedPrecisionComputation

    model, positions, box = scene(n_particles, nc)
    computation_class = {"numba": KernelDensityComputation, "numba-mixed": MixedPrecisionComputation}[backend]
    computation = computation_class(model.fluid, model.kernel, model.rc, threads=1)
    cpus = sorted(os.sched_getaffinity(0))
    computation.energy_and_forces(positions, box, model.cw)  # compile, size the buffers
    rows = []
    start = time.perf_counter()
    try:
        for round_number in range(1, rounds + 1):
            for cpu in cpus:
                os.sched_setaffinity(0, {cpu})
                computation.energy_and_forces(positions, box, model.cw)  # the first call after the move warms this core's caches
                began = time.perf_counter()
                computation.energy_and_forces(positions, box, model.cw)
                rows.append({"round": round_number, "cpu": cpu, "seconds_since_start": began - start,
                             "wall_ms": 1e3 * (time.perf_counter() - began)})  # fmt: skip
    finally:
        os.sched_setaffinity(0, set(cpus))
    return rows


def markdown(rows, command, machine, n_particles, nc, backend) -> str:
    cpus = sorted({r["cpu"] for r in rows})
    by_round = {}
    for r in rows:
        by_round.setdefault(r["round"], {})[r["cpu"]] = r["wall_ms"]
    lines = [
        "# One-thread force calls pinned to each CPU in turn",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        "",
        f"Machine: {machine}; 1-min load average {os.getloadavg()[0]:.1f} at the end.",
        "",
        f"The {backend} backend's `energy_and_forces` on one thread, N = {n_particles}, Nc = {nc}; wall ms per call,"
        " the CPUs timed back to back in each round (the call after each move, after one call that warms the core).",
        "",
        "| CPU | median ms | min ms | max ms |",
        "|---|---|---|---|",
    ]
    for cpu in cpus:
        times = [r["wall_ms"] for r in rows if r["cpu"] == cpu]
        lines.append(f"| {cpu} | {statistics.median(times):.2f} | {min(times):.2f} | {max(times):.2f} |")
    if len(cpus) == 2:
        ratios = [times[cpus[0]] / times[cpus[1]] for times in by_round.values()]
        lines += ["", f"Per-round ratio CPU {cpus[0]} / CPU {cpus[1]}: median {statistics.median(ratios):.3f}, "
                  f"min {min(ratios):.3f}, max {max(ratios):.3f}; rounds where one CPU took over 1.2x the other's time: "
                  f"{sum(1 for q in ratios if q > 1.2 or q < 1 / 1.2)} of {len(ratios)}."]  # fmt: skip
    lines += ["", "| round | " + " | ".join(f"CPU {cpu}, ms" for cpu in cpus) + " |", "|---|" + "---|" * len(cpus)]
    for round_number, times in sorted(by_round.items()):
        lines.append(f"| {round_number} | " + " | ".join(f"{times[cpu]:.2f}" for cpu in cpus) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    from openmm_kernelbd.provenance import describe_machine
    from openmm_kernelbd.scripting import command_line, script_parser, write_results

    parser = script_parser(__doc__, out=REPOSITORY / "docs" / "benchmarks" / "threading_layer" / "vcpu_speed", quick="N = 600, Nc = 32, 3 rounds")
    parser.add_argument("--n", type=int, default=16000)
    parser.add_argument("--nc", type=int, default=128)
    parser.add_argument("--rounds", type=int, default=120)
    parser.add_argument("--backend", default="numba", choices=["numba", "numba-mixed"])
    args = parser.parse_args(argv)
    if args.quick:
        args.n, args.nc, args.rounds = 600, 32, 3
    command = command_line(__file__, argv).strip()
    rows = measure(args.n, args.nc, args.rounds, args.backend)
    write_results(args.out, "vcpu_speed", markdown(rows, command, describe_machine(), args.n, args.nc, args.backend), rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
