"""The paper's Table 3 / Figure 9: eight polymer melts with the Sanchez-Lacombe EoS, calibrated.

M = 1000 g/mol per particle, 1 atm, Nc = 256, dt = 0.1 dt_crit. For each
polymer the kernel is renormalised (Cw) so the NPT density is the EoS
density, and the result is reported beside the paper's Cw. Table 3 gives no
friction; the dynamics do not enter the density, so each particle gets the
HDPE monomer friction per 14.02658 g/mol of mass (stated, not the paper's).

    python examples/polymers_table3.py --out docs/polymers           # committed results
    python examples/polymers_table3.py --quick --out /tmp/polymers   # smoke run
"""

from __future__ import annotations

import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import openmm.unit as unit  # noqa: E402

from openmm_kernelbd import BrownianDynamics, KernelBDModel, scenes, units  # noqa: E402
from openmm_kernelbd.workflows.calibration import calibrate  # noqa: E402
from openmm_kernelbd.provenance import describe_machine  # noqa: E402
from openmm_kernelbd.scenes import TABLE_3  # noqa: E402
from openmm_kernelbd.stability import critical_timestep  # noqa: E402
from openmm_kernelbd.scripting import script_parser  # noqa: E402

KG_M3 = unit.kilogram / unit.meter**3
PRESSURE = 1 * unit.atmosphere


def run_polymer(name, args) -> dict:
    scene = scenes.polymer(name)
    fluid, friction, published = scene.fluid, scene.friction, scene.published
    rho_eos_paper, kappa_eos_paper, cw_paper = published["rho_eos"], published["kappa_eos"], published["cw"]
    model = KernelBDModel(fluid, n_neighbors=args.nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=friction, pressure=PRESSURE)
    dynamics = BrownianDynamics(timestep=args.dt_fraction * critical_timestep(model, probe), friction=friction,
                                pressure=PRESSURE, barostat_interval=10)
    _, _, report = calibrate(model, dynamics, args.particles, args.steps, args.out / "runs" / name,
                             restore_diffusion=False, progress=not args.no_progress, frame_interval=args.frames, seed=args.seed)
    to_kg_m3 = fluid.mass * units.as_mass_density(1.0).value_in_unit(KG_M3)
    to_per_gpa = units.as_compressibility(1.0).value_in_unit(unit.gigapascal**-1)
    row = {"polymer": name, "rho_eos": report.before.n_eos * to_kg_m3, "rho_eos_paper": rho_eos_paper,
           "kappa_eos": report.before.kappa_eos * to_per_gpa, "kappa_eos_paper": kappa_eos_paper}
    for label, m in (("before", report.before), ("after", report.after_cw)):
        row[f"rho_sim_{label}"] = m.density.value * to_kg_m3
        row[f"rho_sim_{label}_err"] = m.density.error * to_kg_m3
        row[f"kappa_sim_{label}"] = m.compressibility.value * to_per_gpa
        row[f"kappa_sim_{label}_err"] = m.compressibility.error * to_per_gpa
    row.update(cw=report.cw, cw_paper=cw_paper, cw_iterations=len(report.cw_history) - 1)
    return row


def write_outputs(rows, args) -> None:
    with open(args.out / "table3.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "# Polymers, Table 3 / Figure 9: Sanchez-Lacombe melts, calibrated Cw against the paper",
        "",
        f"Command: `python examples/polymers_table3.py {' '.join(args.argv)}`  ",
        f"Machine: {describe_machine()}; platform CPU. N = {args.particles} (the paper: 3000), Nc = {args.nc:g}, "
        f"dt = {args.dt_fraction} dt_crit (linear-stability estimate), {args.steps} steps per calibration run; "
        "errors are one standard error.",
        "",
        "| polymer | rho_eos (paper) | kappa_eos (paper) | rho_sim (Cw=1) | rho_sim (Cw) | rho_sim/rho_eos (Cw) | kappa_sim (Cw) | Cw | Cw paper |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['polymer']} | {r['rho_eos']:.1f} ({r['rho_eos_paper']}) | {r['kappa_eos']:.2f} ({r['kappa_eos_paper']}) "
            f"| {r['rho_sim_before']:.1f} ± {r['rho_sim_before_err']:.1f} | {r['rho_sim_after']:.1f} ± {r['rho_sim_after_err']:.1f} "
            f"| {r['rho_sim_after'] / r['rho_eos']:.4f} ± {r['rho_sim_after_err'] / r['rho_eos']:.4f} "
            f"| {r['kappa_sim_after']:.2f} ± {r['kappa_sim_after_err']:.2f} | {r['cw']:.4f} | {r['cw_paper']} |"
        )
    (args.out / "table3.md").write_text("\n".join(lines) + "\n")

    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 4), constrained_layout=True)
    x = np.arange(len(rows))
    left.bar(x - 0.2, [r["rho_sim_after"] for r in rows], 0.4, yerr=[r["rho_sim_after_err"] for r in rows], label="simulated (Cw)")
    left.bar(x + 0.2, [r["rho_eos"] for r in rows], 0.4, hatch="//", fill=False, label="EoS")
    left.set_ylabel(r"$\rho$ [kg/m$^3$]")
    left.set_ylim(600, 1250)
    right.bar(x - 0.2, [1 / r["kappa_sim_after"] for r in rows], 0.4,
              yerr=[r["kappa_sim_after_err"] / r["kappa_sim_after"] ** 2 for r in rows], label="simulated (Cw)")
    right.bar(x + 0.2, [1 / r["kappa_eos"] for r in rows], 0.4, hatch="//", fill=False, label="EoS")
    right.set_ylabel(r"$\kappa^{-1}$ [GPa]")
    for axis in (left, right):
        axis.set_xticks(x, [r["polymer"] for r in rows])
    left.legend(fontsize=8)
    figure.savefig(args.out / "figure9.png", dpi=110)
    plt.close(figure)


def main(argv=None) -> None:
    parser = script_parser(__doc__, out="docs/polymers", quick="PDMS only, Nc = 64, 300 particles, 600 steps")
    parser.add_argument("--polymers", nargs="+", default=list(TABLE_3), choices=list(TABLE_3))
    parser.add_argument("--nc", type=float, default=256)
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=6000, help="steps per calibration run")
    parser.add_argument("--dt-fraction", type=float, default=0.1)
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    args.argv = list(argv) if argv is not None else sys.argv[1:]
    if args.quick:
        args.polymers, args.nc, args.particles, args.steps, args.frames = ["PDMS"], 64, 300, 600, 20
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.polymers:
        rows.append(run_polymer(name, args))
        write_outputs(rows, args)
        print(f"{name}: Cw = {rows[-1]['cw']:.4f} (paper {rows[-1]['cw_paper']})", flush=True)
    print((args.out / "table3.md").read_text())


if __name__ == "__main__":
    main()
