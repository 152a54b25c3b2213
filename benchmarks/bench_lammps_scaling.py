"""Strong scaling on this machine: LAMMPS on 1 and 2 MPI ranks beside the numba backend on 1 and 2 threads.

The Table 1 HDPE melt (Nm = 32, kt_rm = 1, 450 K) at the reference density,
NVT, Nc as given, the same start for every code; dt = 0.1 of the
linear-stability estimate, from the lattice start (a random start's close pairs
would time the first steps' large forces, not the melt). The LAMMPS input is
exactly what ``openmm_kernelbd.export.lammps.write_lammps`` writes for that Simulation
(fix brownian, neighbour list checked every step, 2 A skin), with the
dump and thermo output pushed past the run. Per (N, code, ranks or threads) a
repeat is

* OpenMM: ``simulation.step(k)`` on the CPU platform with the numba backend,
  'Threads' = 1 or 2, wall time over k;
* LAMMPS: ``[mpirun -np R] lmp -in in.kernelbd -var steps k``, the ``Loop time``
  that LAMMPS reports (start-up and input reading excluded) over k;

the repeats taken round-robin over all codes so load changes hit all alike;
median and min-max reported, with LAMMPS's own Pair / Neigh / Comm breakdown
of its last repeat and the load average before and after. Run it under the
timing lock::

    flock /tmp/kbd-timing.lock python benchmarks/bench_lammps_scaling.py --out docs/lammps
    python benchmarks/bench_lammps_scaling.py --quick --out /tmp/scaling     # N = 2000, seconds
"""

from __future__ import annotations

import datetime
import os
import re
import statistics
import sys
import time
from pathlib import Path

import openmm.unit as u

from openmm_kernelbd import BrownianDynamics, KernelBDModel

from openmm_kernelbd.export import lammps
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import command_line, script_parser, write_csv

LOOP = re.compile(r"^Loop time of (\S+) on (\d+) procs for (\d+) steps", re.M)
MEMORY = re.compile(r"^Per MPI rank memory allocation \(min/avg/max\) = (\S+) \| (\S+) \| (\S+) Mbytes", re.M)
GHOSTS = re.compile(r"^Nghost:\s+(\S+) ave", re.M)
SECTION = re.compile(r"^(Pair|Neigh|Comm|Modify|Output|Other)\s*\|([^|]*)\|([^|]*)\|", re.M)


def build(n_particles: int, nc: float, threads: int):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    dt = 0.1 * critical_timestep(model, probe).value_in_unit(u.picosecond)
    dynamics = BrownianDynamics(timestep=dt * u.picosecond, friction=scene.friction)
    simulation = model.create_simulation(n_particles, dynamics, platform="CPU", platform_properties={"Threads": str(threads)},
                                         positions="lattice", seed=1, backend="numba")  # fmt: skip
    return model, dynamics, simulation


def time_openmm(simulation, steps: int) -> float:
    start = time.perf_counter()
    simulation.step(steps)
    return (time.perf_counter() - start) / steps


def time_lammps(folder: Path, steps: int, ranks: int) -> tuple[float, dict]:
    output = lammps.run_lammps(folder, steps=steps, seed=1, ranks=ranks)
    seconds, procs, done = LOOP.findall(output)[-1]
    if int(procs) != ranks or int(done) != steps:
        raise RuntimeError(f"LAMMPS ran {done} steps on {procs} procs, wanted {steps} on {ranks}")
    last = output[output.rfind("Loop time of") :]
    breakdown = {name.lower(): float(avg) / steps for name, _, avg in SECTION.findall(last) if avg.strip()}
    breakdown["memory_mb_per_rank"] = float(MEMORY.findall(output)[-1][2])  # the largest rank
    breakdown["ghosts_per_rank"] = float(GHOSTS.findall(output)[-1])
    return float(seconds) / steps, breakdown


def main(argv=None) -> int:
    parser = script_parser(__doc__, out="docs/lammps")
    parser.add_argument("--sizes", type=int, nargs="+", default=[16000, 128000])
    parser.add_argument("--nc", type=float, default=128)
    parser.add_argument("--seconds", type=float, default=3.0, help="about this long per repeat (sets the step count)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.nc, args.seconds, args.repeats = [2000], 32, 0.3, 2
    command = command_line(__file__, argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows, breakdowns, loads = [], {}, {}
    started = time.perf_counter()
    for n_particles in args.sizes:
        load_before = os.getloadavg()[0]
        simulations = {}
        for threads in (1, 2):
            model, dynamics, simulations[threads] = build(n_particles, args.nc, threads)
        folder = args.out / f"scaling_N{n_particles}"
        lammps.write_lammps(simulations[1], model, dynamics, folder, frame_interval=10**9, thermo_interval=10**9)
        # calibrate the steps per repeat on the numba 1-thread run (after its JIT warm-up)
        simulations[1].step(2)
        one = time_openmm(simulations[1], 2)
        steps = max(4, round(args.seconds / one))
        simulations[2].step(2)
        codes = [("numba", 1), ("numba", 2), ("lammps", 1), ("lammps", 2)]
        samples = {code: [] for code in codes}
        time_lammps(folder, 2, 1)  # warm the file cache and the binary
        for _ in range(args.repeats):
            for code, count in codes:
                if code == "numba":
                    samples[(code, count)].append(time_openmm(simulations[count], steps))
                else:
                    per_step, breakdown = time_lammps(folder, steps, count)
                    samples[(code, count)].append(per_step)
                    breakdowns[(n_particles, count)] = breakdown
        loads[n_particles] = (load_before, os.getloadavg()[0])
        for (code, count), values in samples.items():
            extra = breakdowns[(n_particles, count)] if code == "lammps" else {}
            rows.append({
                "N": n_particles, "Nc": args.nc, "code": code, "workers": count,
                "ms_per_step": 1e3 * statistics.median(values), "ms_min": 1e3 * min(values), "ms_max": 1e3 * max(values),
                "steps_per_repeat": steps, "repeats": len(values),
                "load_before": loads[n_particles][0], "load_after": loads[n_particles][1],
                "lammps_mb_per_rank": extra.get("memory_mb_per_rank", ""), "lammps_ghosts_per_rank": extra.get("ghosts_per_rank", ""),
            })  # fmt: skip
            print(rows[-1], flush=True)
        for name in (lammps.DATA, lammps.TABLE):
            (folder / name).unlink()
    write_csv(args.out / "scaling.csv", rows)
    ms = {(r["N"], r["code"], r["workers"]): r for r in rows}
    lines = [
        "# Strong scaling on this machine: LAMMPS ranks beside numba threads",
        "",
        f"Made by `{command.strip()}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC "
        + ("(quick smoke run, not a measurement)" if args.quick else f"({time.perf_counter() - started:.0f} s wall)")
        + f", under `flock /tmp/kbd-timing.lock`. Machine: {describe_machine()}; LAMMPS 22 Jul 2025 Update 4 "
        "(PyPI `lammps[mpi]==2025.7.22.4.0`, mpich from its wheel).",
        "",
        "Load average (1 min) before / after each size: "
        + ", ".join(f"N = {n}: {a:.2f} / {b:.2f}" for n, (a, b) in loads.items())
        + " (2 cores shared with other developers' jobs: a load above 2 means the timings share the cores).",
        "",
        f"Scene: Table 1 HDPE melt, Nm = 32, kt_rm = 1, Nc = {args.nc:g}, NVT at the reference density, lattice start, "
        "dt = 0.1 dt_crit. numba: OpenMM CPU platform, numba backend, 'Threads' = workers. LAMMPS: the "
        "`write_lammps` input (`eam/alloy`, `fix brownian`, neighbour list checked every step), workers = MPI ranks "
        "(`mpirun -np`), 1 OpenMP thread each; LAMMPS's `Loop time` per step. Median of the repeats "
        "(min-max in brackets), taken round-robin.",
        "",
        "| N | numba 1 thr, ms | numba 2 thr, ms | numba speed-up | LAMMPS 1 rank, ms | LAMMPS 2 ranks, ms | LAMMPS speed-up | numba 1 / LAMMPS 1 | numba 2 / LAMMPS 2 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def cell(n, code, w):
        r = ms[(n, code, w)]
        return f"{r['ms_per_step']:.1f} ({r['ms_min']:.1f}-{r['ms_max']:.1f})"

    for n in args.sizes:
        t = {(c, w): ms[(n, c, w)]["ms_per_step"] for c in ("numba", "lammps") for w in (1, 2)}
        lines.append(
            f"| {n} | {cell(n, 'numba', 1)} | {cell(n, 'numba', 2)} | {t[('numba', 1)] / t[('numba', 2)]:.2f} | "
            f"{cell(n, 'lammps', 1)} | {cell(n, 'lammps', 2)} | {t[('lammps', 1)] / t[('lammps', 2)]:.2f} | "
            f"{t[('numba', 1)] / t[('lammps', 1)]:.2f} | {t[('numba', 2)] / t[('lammps', 2)]:.2f} |"
        )
    lines += ["", "LAMMPS's own breakdown of its last repeat, ms per step (average over ranks):", "",
              "| N | ranks | Pair | Neigh | Comm | Modify | Other | memory per rank, MB | ghost atoms per rank |",
              "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for (n, ranks), b in sorted(breakdowns.items()):
        cells = " | ".join(f"{1e3 * b.get(k, 0.0):.2f}" for k in ("pair", "neigh", "comm", "modify", "other"))
        lines.append(f"| {n} | {ranks} | {cells} | {b['memory_mb_per_rank']:.1f} | {b['ghosts_per_rank']:.0f} |")
    lines.append("")
    (args.out / "scaling.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
