"""The compressibility of the paper's water systems after calibration, by the NVT pressure slope.

For W1t, W10t and W100t (``scenes.water``; Table 2: N = 3000 in the paper) with the
Cw measured by examples/water_table2.py (docs/water/table2.csv), Nc = 256,
dt = 0.1 of the predicted dt_crit, Euler, numba backend, one thread: the pressure
slope at the EoS density (where Cw puts the simulated fluid) gives
kappa_sim/kappa_eos and kappa_sim in 1/GPa. Rows go to water_compressibility.jsonl
as they finish; the md and csv at the end.

    nice -n 19 python benchmarks/water_compressibility.py --out docs/water_compressibility
    python benchmarks/water_compressibility.py --quick --out /tmp/water_kappa
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel, units
from openmm_kernelbd.workflows.measure import nvt_pressure_slope
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import water
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import script_parser

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("system", "cw", "number_density", "kappa_eos_per_gpa", "kappa_sim_per_gpa", "kappa_sim_per_gpa_err", "ratio", "ratio_err", "steps", "cpu_s")


def main(argv=None):
    parser = script_parser(__doc__, out_required=True)
    parser.add_argument("--systems", nargs="+", default=["W1t", "W10t", "W100t"])
    parser.add_argument("--particles", type=int, default=3000)
    parser.add_argument("--nc", type=float, default=256)
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args(argv)
    if args.quick:
        args.systems, args.particles, args.nc, args.steps = ["W1t"], 600, 64, 300
    args.out.mkdir(parents=True, exist_ok=True)
    cw_measured = {r["system"]: float(r["cw"]) for r in csv.DictReader(open(ROOT / "docs" / "water" / "table2.csv"))}
    log = args.out / "water_compressibility.jsonl"
    rows = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    for name in args.systems:
        if any(r["system"] == name for r in rows):
            continue
        s = water(name)
        model = KernelBDModel(s.fluid, n_neighbors=args.nc, cw=cw_measured[name])
        probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=s.friction, pressure=s.pressure)
        dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe), friction=s.friction, pressure=s.pressure)
        n_eos = s.fluid.equilibrium_number_density(units.pressure(s.pressure))
        slope = nvt_pressure_slope(model, dynamics, args.particles, args.steps, number_density=n_eos * unit.nanometer**-3,
                                   platform_properties={"Threads": "1"})
        kappa = slope.compressibility
        per_gpa = units.as_compressibility(1.0).value_in_unit(unit.gigapascal**-1)
        r = {"system": name, "cw": cw_measured[name], "number_density": n_eos, "kappa_eos_per_gpa": slope.kappa_eos * per_gpa,
             "kappa_sim_per_gpa": kappa.value * per_gpa, "kappa_sim_per_gpa_err": kappa.error * per_gpa,
             "ratio": slope.ratio.value, "ratio_err": slope.ratio.error, "steps": args.steps, "cpu_s": slope.cpu_seconds}
        rows.append(r)
        with log.open("a") as handle:
            handle.write(json.dumps(r) + "\n")
        print(r, flush=True)
    with (args.out / "water_compressibility.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    lines = ["# Water (Table 2) compressibility after Cw calibration, NVT pressure slope", "",
             f"Command: `nice -n 19 python benchmarks/water_compressibility.py --out {args.out}`" + (" --quick" if args.quick else ""),
             f"Machine: {describe_machine()}.",
             f"N = {args.particles}, Nc = {args.nc:g}, dt = 0.1 dt_crit (predicted), Euler, numba, 1 thread; Cw from docs/water/table2.csv; "
             f"two NVT runs of {args.steps} steps at n_eos (1 -+ 1 %). Errors: one standard error.", "",
             "| system | Cw | kappa_eos [1/GPa] | kappa_sim [1/GPa] | kappa_sim/kappa_eos | CPU s |", "|---|---:|---:|---|---|---:|"]
    for r in rows:
        lines.append(f"| {r['system']} | {r['cw']:.4f} | {r['kappa_eos_per_gpa']:.4f} | {r['kappa_sim_per_gpa']:.4f} ± {r['kappa_sim_per_gpa_err']:.4f} "
                     f"| {r['ratio']:.4f} ± {r['ratio_err']:.4f} | {r['cpu_s']:.0f} |")
    (args.out / "water_compressibility.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
