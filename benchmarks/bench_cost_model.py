"""Measure the cost model once: ms/step over N, Nc, integrator, backend and threads.

The Table 1 HDPE melt (Nm = 32, kt_rm = 1), NVT at the reference density, lattice
start, dt = 0.1 of the predicted dt_crit, OpenMM's CPU platform. All settings are
built first; then each of ``--passes`` passes times every setting once, in turn
(interleaved, so a load change hits all settings alike), and the median over passes
is kept. The load average is recorded before and after. Writes

- ``cost_model.csv`` (one row per setting: medians, min, max) and ``cost_model.md``
  (table, the fit, the LM/Euler ratios, command, machine) to --output,
- the fit ``a + b N + c N Nc`` per (backend, integrator, threads) to --fit
  (``openmm_kernelbd/data/cost_model.csv``, which ``cost_model.CostModel.load`` reads).

    python benchmarks/bench_cost_model.py
    python benchmarks/bench_cost_model.py --quick --output /tmp/cost --fit /tmp/cost/fit.csv
"""

from __future__ import annotations

import csv
import statistics
import time
from pathlib import Path

import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.workflows.cost_model import fit, write_fit
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import command_line, script_parser

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("backend", "integrator", "threads", "particles", "nc", "ms_per_step", "ms_min", "ms_max", "steps_per_pass")


def build(n_particles, nc, integrator, backend, threads):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe), friction=scene.friction, integrator=integrator)
    simulation = model.create_simulation(n_particles, dynamics, backend=backend, platform_properties={"Threads": str(threads)})
    simulation.step(5)
    return simulation


def load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def main(argv=None):
    parser = script_parser(__doc__, out=ROOT / "docs" / "benchmarks", out_flag="--output")
    parser.add_argument("--fit", type=Path, default=ROOT / "openmm_kernelbd" / "data" / "cost_model.csv")
    parser.add_argument("--passes", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=0.15, help="target seconds per timing")
    parser.add_argument("--from-csv", action="store_true", help="refit and rewrite the report from --output/cost_model.csv")
    args = parser.parse_args(argv)
    if args.from_csv:
        with (args.output / "cost_model.csv").open() as handle:
            rows = [{**r, "threads": int(r["threads"]), "particles": int(r["particles"]), "nc": float(r["nc"]),
                     **{k: float(r[k]) for k in ("ms_per_step", "ms_min", "ms_max")}} for r in csv.DictReader(handle)]
        header = (args.output / "cost_model.md").read_text().split("\n\n## Fit")[0]
        report(rows, args, header + "\nReport refitted from cost_model.csv by `python benchmarks/bench_cost_model.py --from-csv`.")
        return
    grid = []
    if args.quick:
        args.passes, args.seconds = 2, 0.02
        grid = [("numba", i, 1, n, nc) for i in ("euler", "leimkuhler-matthews") for n in (300, 600) for nc in (32, 64)]
    else:
        for threads in (1, 2):
            for integrator in ("euler", "leimkuhler-matthews"):
                grid += [("numba", integrator, threads, n, nc) for n in (500, 1000, 2000, 4000) for nc in (32, 64, 128, 256)]
                grid += [("customgb", integrator, threads, n, nc) for n in (1000, 2000, 4000) for nc in (64, 128, 256)]
    args.output.mkdir(parents=True, exist_ok=True)
    load_before = load()
    simulations = {}
    for key in grid:
        backend, integrator, threads, n, nc = key
        try:
            simulations[key] = build(n, nc, integrator, backend, threads)
        except ValueError as error:  # the box is shorter than 2 rc
            print(f"skipped {key}: {error}")
    steps = {}
    for key, simulation in simulations.items():  # calibrate the steps per timing
        started = time.perf_counter()
        simulation.step(3)
        steps[key] = max(3, min(300, round(args.seconds / ((time.perf_counter() - started) / 3))))
    times = {key: [] for key in simulations}
    for p in range(args.passes):
        for key, simulation in simulations.items():
            started = time.perf_counter()
            simulation.step(steps[key])
            times[key].append((time.perf_counter() - started) / steps[key] * 1e3)
        print(f"pass {p + 1}/{args.passes} done, load {load()}", flush=True)
    load_after = load()
    rows = [{"backend": k[0], "integrator": k[1], "threads": k[2], "particles": k[3], "nc": k[4],
             "ms_per_step": statistics.median(t), "ms_min": min(t), "ms_max": max(t), "steps_per_pass": steps[k]}
            for k, t in times.items()]
    with (args.output / "cost_model.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    header = "\n".join([
        "# Cost model: ms/step of the Table 1 melt",
        "",
        f"Command: `{command_line(__file__, argv).strip()}`",
        f"Machine: {describe_machine()}. Load average (1, 5, 15 min) {load_before} before, {load_after} after;",
        "a shared 2-core machine, other work may have run at the same time.",
        f"{args.passes} interleaved passes; NVT at the reference density, dt = 0.1 dt_crit, CPU platform.",
    ])
    report(rows, args, header)


def report(rows, args, header) -> None:
    fits = fit(rows)
    write_fit(fits, args.fit)
    by_key = {(r["backend"], r["integrator"], r["threads"], r["particles"], r["nc"]): r["ms_min"] for r in rows}
    lines = [
        header,
        "",
        "## Fit ms/step = a + b N + c N Nc (to the fastest pass of each setting)",
        "",
        "| backend | integrator | threads | a [ms] | b [us/particle] | c [ns/pair] | scatter | points |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for f in fits:
        lines.append(f"| {f.backend} | {f.integrator} | {f.threads} | {f.a_ms:.3f} | {f.b_ms * 1e3:.3f} | {f.c_ms * 1e6:.2f} | "
                     f"{100 * f.relative_scatter:.1f} % | {f.points} |")
    lines += ["", "## Leimkuhler-Matthews over Euler, measured in the same passes (fastest pass)", "",
              "| backend | threads | N | Nc | Euler [ms] | LM [ms] | LM - Euler [ms] | LM/Euler |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for (backend, integrator, threads, n, nc), euler in sorted(by_key.items()):
        if integrator != "euler" or (backend, "leimkuhler-matthews", threads, n, nc) not in by_key:
            continue
        lm = by_key[(backend, "leimkuhler-matthews", threads, n, nc)]
        lines.append(f"| {backend} | {threads} | {n} | {nc:g} | {euler:.3f} | {lm:.3f} | {lm - euler:.3f} | {lm / euler:.3f} |")
    lines += ["", "## Measured", "", "| backend | integrator | threads | N | Nc | ms/step (median) | min | max |",
              "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['backend']} | {r['integrator']} | {r['threads']} | {r['particles']} | {r['nc']:g} | "
                     f"{r['ms_per_step']:.3f} | {r['ms_min']:.3f} | {r['ms_max']:.3f} |")
    (args.output / "cost_model.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
