"""The springs' share of a chain-melt step, timed in one run for both CPU backends.

The Table 1 HDPE melt (Nm = 32, kt_rm = 1, NVT at the reference density,
dt = 0.1 dt_crit) of chains of 20 particles from the random-walk start, on
OpenMM's CPU platform with 1 thread: the same system built twice, with and
without its ``HarmonicBondForce``, timed in interleaved blocks of steps; the
share is ``1 - t(no springs)/t(with springs)`` from the medians of the
process CPU time per step (on a shared machine the wall time also counts other
users' work; the wall-clock medians are reported beside). Run it under the
timing lock. A second, direct measure: the springs in their own force group,
the CPU time of one evaluation of that group's forces against one step::

    flock /tmp/kbd-timing.lock python benchmarks/bench_chains.py            # writes docs/chains/bench_chains.md
    python benchmarks/bench_chains.py --quick --output /tmp/bench           # smoke run
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import openmm
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.chains import polyethylene_r2_per_mass, strand_bond_length
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import arguments_text, script_parser


def simulations(n, nc, backend, chain_length, seed=2):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    b = strand_bond_length(polyethylene_r2_per_mass(scene.fluid.temperature), scene.fluid.particle_mass)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe, bond_length=b), friction=scene.friction)
    chains = dict(chain_length=chain_length, bond_length=b)
    settings = dict(seed=seed, backend=backend, platform="CPU", platform_properties={"Threads": "1"})
    out = {"with springs": model.create_simulation(n, dynamics, **chains, **settings)}
    start = out["with springs"].context.getState(getPositions=True).getPositions(asNumpy=True)
    # Built fresh from the same random-walk positions, without the springs.
    out["without springs"] = model.create_simulation(n, dynamics, positions=start, **settings)
    return out


def main(argv=None):
    parser = script_parser(__doc__, out="docs/chains", out_flag="--output")
    parser.add_argument("--particles", type=int, default=2000)
    parser.add_argument("--nc", type=float, default=64.0)
    parser.add_argument("--steps", type=int, default=50, help="steps per timed block")
    parser.add_argument("--repeats", type=int, default=21)
    args = parser.parse_args(argv)
    if args.quick:
        args.particles, args.steps, args.repeats = 200, 20, 3
    args.output.mkdir(parents=True, exist_ok=True)
    load_before = Path("/proc/loadavg").read_text().split()[:3]
    rows = []
    for backend in ("numba", "customgb"):
        sims = simulations(args.particles, args.nc, backend, 20)
        for simulation in sims.values():
            simulation.step(args.steps)  # warm-up: JIT, cell lists, caches
        cpu = {label: [] for label in sims}
        wall = {label: [] for label in sims}
        for _ in range(args.repeats):
            for label, simulation in sims.items():  # interleaved
                started, started_cpu = time.perf_counter(), time.process_time()
                simulation.step(args.steps)
                cpu[label].append((time.process_time() - started_cpu) / args.steps * 1e3)
                wall[label].append((time.perf_counter() - started) / args.steps * 1e3)
        simulation = sims["with springs"]
        springs = next(f for f in simulation.system.getForces() if isinstance(f, openmm.HarmonicBondForce))
        springs.setForceGroup(1)
        simulation.context.reinitialize(preserveState=True)
        evaluation = []
        for _ in range(args.repeats):
            started_cpu = time.process_time()
            for _ in range(args.steps):
                simulation.context.getState(getForces=True, groups={1})
            evaluation.append((time.process_time() - started_cpu) / args.steps * 1e3)
        springs_ms = statistics.median(evaluation)
        with_ms, without_ms = (statistics.median(cpu[k]) for k in ("with springs", "without springs"))
        wall_with, wall_without = (statistics.median(wall[k]) for k in ("with springs", "without springs"))
        rows.append((backend, with_ms, without_ms, 1.0 - without_ms / with_ms, wall_with, wall_without, springs_ms, springs_ms / with_ms))
    load_after = Path("/proc/loadavg").read_text().split()[:3]
    lines = [
        "# The springs' share of a chain-melt step",
        "",
        f"Command: `flock /tmp/kbd-timing.lock python benchmarks/bench_chains.py {arguments_text(argv)}`  ",
        f"Machine: {describe_machine()}; load average before {load_before}, after {load_after}.",
        "",
        f"Table 1 HDPE melt, Nm = 32, N = {args.particles} in chains of 20, Nc = {args.nc:g}, NVT, dt = 0.1 dt_crit; "
        f"OpenMM CPU platform, 1 thread; median CPU ms/step of {args.repeats} interleaved blocks of {args.steps} steps; "
        "the same system with and without its HarmonicBondForce. Wall-clock medians beside, for the load.",
        "",
        "| backend | CPU ms/step with springs | CPU ms/step without | 1 - without/with (CPU) | wall ms/step with / without | "
        "springs' forces alone, CPU ms | springs alone / step |",
        "|---|---|---|---|---|---|---|",
    ]
    for backend, with_ms, without_ms, share, wall_with, wall_without, springs_ms, springs_share in rows:
        lines.append(f"| {backend} | {with_ms:.3f} | {without_ms:.3f} | {100 * share:.1f} % | {wall_with:.3f} / {wall_without:.3f} | "
                     f"{springs_ms:.4f} | {100 * springs_share:.2f} % |")
    text = "\n".join(lines) + "\n"
    (args.output / "bench_chains.md").write_text(text)
    print(text)
    return rows


if __name__ == "__main__":
    main()
