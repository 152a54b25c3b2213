"""The three compressibility routes on the Table 1 melt, and what 1 % costs on each.

For the HDPE melt (scenes.hdpe_melt(32, 1.0): Nm = 32, kt_rm = 1, 450 K, 1 atm),
N particles, dt = 0.1 of the predicted dt_crit, Euler, numba backend, one thread,
at each Nc it measures kappa_sim/kappa_eos by

- ``slope``: measure.nvt_pressure_slope (the default route of measure_compressibility),
- ``volume``: NPT volume fluctuations, and ``s_of_k``: S(k -> 0), both from one NPT
  run (measure.npt_compressibility), against kappa_eos at that run's mean density,

and at Nc = 128 repeats the slope with delta = 2 % and 5 % (the finite-difference bias
check: the chord slope's bias grows as delta^2) and with fewer steps (the 1 % benchmark). CPU seconds (process time, one thread) to a
1 % standard error are extrapolated as cpu * (error / 0.01)^2. Rows are appended to
routes.jsonl as they finish; a rerun keeps the rows already there (same Nc, route,
delta; NPT rows by Nc and route), so a killed run resumes. routes.csv and routes.md
are written at the end.

    nice -n 19 python benchmarks/compressibility_routes.py --out docs/compressibility
    python benchmarks/compressibility_routes.py --quick --out /tmp/routes
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.workflows.measure import npt_compressibility, nvt_pressure_slope
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import script_parser

FIELDS = ("nc", "route", "steps", "delta", "number_density", "ratio", "ratio_err", "cpu_s", "cpu_s_to_1pc")


def dynamics_for(model, scene, fraction=0.1):
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    return BrownianDynamics(timestep=fraction * critical_timestep(model, probe), friction=scene.friction, pressure=1 * unit.atmosphere)


def row(nc, route, steps, delta, density, ratio, cpu):
    return {"nc": nc, "route": route, "steps": steps, "delta": delta, "number_density": density,
            "ratio": ratio.value, "ratio_err": ratio.error, "cpu_s": cpu,
            "cpu_s_to_1pc": cpu * (ratio.error / ratio.value / 0.01) ** 2}


def main(argv=None):
    parser = script_parser(__doc__, out_required=True, quick="600 particles, Nc = 64, short runs")
    parser.add_argument("--particles", type=int, default=2000)
    parser.add_argument("--nc", type=float, nargs="+", default=[64, 128, 256])
    parser.add_argument("--slope-steps", type=int, default=6000)
    parser.add_argument("--check-steps", type=int, default=4000, help="slope steps of the delta = 2 and 5 %% checks at Nc = 128")
    parser.add_argument("--bench-steps", type=int, default=2500, help="slope steps of the 1 %% benchmark at Nc = 128")
    parser.add_argument("--npt-steps", type=int, default=14000)
    args = parser.parse_args(argv)
    if args.quick:
        args.particles, args.nc, args.slope_steps, args.check_steps, args.bench_steps, args.npt_steps = 600, [64], 400, 400, 400, 1000
    args.out.mkdir(parents=True, exist_ok=True)
    scene = hdpe_melt(32, 1.0)
    threads = {"Threads": "1"}
    log = args.out / "routes.jsonl"
    rows = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []

    def done(nc, route, delta=None, steps=None):
        return next((r for r in rows if r["nc"] == nc and r["route"] == route and (delta is None or r["delta"] == delta)
                     and (steps is None or r["steps"] == steps)), None)

    def keep(r):
        rows.append(r)
        with log.open("a") as handle:
            handle.write(json.dumps(r) + "\n")
        print(f"Nc {r['nc']:g} {r['route']:>8} delta {r['delta']}: {r['ratio']:.4f} ± {r['ratio_err']:.4f} "
              f"({r['cpu_s']:.1f} CPU s, {r['cpu_s_to_1pc']:.1f} s to 1 %)", flush=True)

    def slope_row(nc, model, dynamics, steps, delta, seed):
        if done(nc, "slope", delta, steps) is None:
            slope = nvt_pressure_slope(model, dynamics, args.particles, steps, delta=delta, seed=seed, platform_properties=threads)
            keep(row(nc, "slope", steps, delta, slope.number_density, slope.ratio, slope.cpu_seconds))

    for nc in args.nc:
        model = KernelBDModel(scene.fluid, n_neighbors=nc)
        dynamics = dynamics_for(model, scene)
        slope_row(nc, model, dynamics, args.slope_steps, 0.01, 1)
        if nc == 128:
            slope_row(nc, model, dynamics, args.check_steps, 0.02, 1)
            slope_row(nc, model, dynamics, args.check_steps, 0.05, 2)
            slope_row(nc, model, dynamics, args.bench_steps, 0.01, 3)
        if done(nc, "volume") is None:
            npt = npt_compressibility(model, dynamics, args.particles, args.npt_steps, platform_properties=threads)
            keep(row(nc, "volume", args.npt_steps, "", npt.number_density.value, npt.volume_fluctuations, npt.cpu_seconds))
            keep(row(nc, "s_of_k", args.npt_steps, "", npt.number_density.value, npt.structure_factor, npt.cpu_seconds))
    rows.sort(key=lambda r: (r["nc"], ["slope", "volume", "s_of_k"].index(r["route"])))

    with (args.out / "routes.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "# Compressibility of the Table 1 melt by three routes",
        "",
        f"Command: `nice -n 19 python benchmarks/compressibility_routes.py --out {args.out}`"
        + (" --quick" if args.quick else ""),
        f"Machine: {describe_machine()}; load at the end {Path('/proc/loadavg').read_text().split()[:3]}",
        f"HDPE Nm = 32, kt_rm = 1, 1 atm, N = {args.particles}, dt = 0.1 dt_crit (predicted), Euler, numba, 1 thread.",
        "kappa_eos is the EoS compressibility at the density of the route (slope: the centre density found by the",
        "estimator; NPT routes: the run's mean density). CPU s to 1 % = cpu_s * (relative error / 0.01)^2.",
        "",
        "| Nc | route | steps | delta | n [nm^-3] | kappa_sim/kappa_eos | CPU s | CPU s to 1 % |",
        "|---:|---|---:|---:|---:|---|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['nc']:g} | {r['route']} | {r['steps']} | {r['delta']} | {r['number_density']:.5f} | "
                     f"{r['ratio']:.4f} ± {r['ratio_err']:.4f} | {r['cpu_s']:.1f} | {r['cpu_s_to_1pc']:.1f} |")
    (args.out / "routes.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    started = time.perf_counter()
    main()
    print(f"done in {time.perf_counter() - started:.0f} s")
