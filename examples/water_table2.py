"""The paper's Table 2 / Figure 7: coarse-grained water at 277 K and 1 atm, calibrated.

Six systems, Helfand EoS, Nc = 256, dt = 0.1 dt_crit (the paper's protocol):
W1, W10, W100 take the experimental density and compressibility as the EoS
coefficients (naive); W1t, W10t, W100t take the Nm-corrected coefficients of
eqs 44-46, so the EoS itself hits 1000 kg/m^3 and 0.5 GPa^-1. Each is
calibrated (Cw, then C_zeta) and reported beside the paper's Cw and C_zeta.

    python examples/water_table2.py --out docs/water            # committed results
    python examples/water_table2.py --quick --out /tmp/water    # smoke run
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
from openmm_kernelbd.scenes import TABLE_2  # noqa: E402
from openmm_kernelbd.stability import critical_timestep  # noqa: E402
from openmm_kernelbd.scripting import script_parser  # noqa: E402

KG_M3 = unit.kilogram / unit.meter**3
PRESSURE = 1 * unit.atmosphere


def water_model(name: str, n_neighbors: float) -> tuple[KernelBDModel, object]:
    scene = scenes.water(name)
    return KernelBDModel(scene.fluid, n_neighbors=n_neighbors), scene.friction


def run_system(name, args) -> dict:
    model, friction = water_model(name, args.nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=friction, pressure=PRESSURE)
    dynamics = BrownianDynamics(timestep=args.dt_fraction * critical_timestep(model, probe), friction=friction,
                                pressure=PRESSURE, barostat_interval=10)
    _, _, report = calibrate(model, dynamics, args.particles, args.steps, args.out / "runs" / name,
                             progress=not args.no_progress, frame_interval=args.frames, seed=args.seed)
    to_kg_m3 = model.fluid.mass * units.as_mass_density(1.0).value_in_unit(KG_M3)
    to_per_gpa = units.as_compressibility(1.0).value_in_unit(unit.gigapascal**-1)
    rho_eos = report.before.n_eos * to_kg_m3
    row = {"system": name, "nm": TABLE_2[name]["nm"], "rho_r": model.fluid.reference_density.value_in_unit(KG_M3),
           "kappa_r": model.fluid.reference_compressibility.value_in_unit(unit.gigapascal**-1),
           "rho_eos": rho_eos, "kappa_eos": report.before.kappa_eos * to_per_gpa}
    for label, m in (("before", report.before), ("after", report.after_cw)):
        row[f"rho_sim_{label}"] = m.density.value * to_kg_m3
        row[f"rho_sim_{label}_err"] = m.density.error * to_kg_m3
        row[f"kappa_sim_{label}"] = m.compressibility.value * to_per_gpa
        row[f"kappa_sim_{label}_err"] = m.compressibility.error * to_per_gpa
    restored = report.after.diffusion.ratio_to(report.d_target) if report.after else None
    row.update(cw=report.cw, cw_paper=TABLE_2[name]["cw"], c_zeta=report.c_zeta.value, c_zeta_err=report.c_zeta.error,
               c_zeta_paper=TABLE_2[name]["c_zeta"], d_restored=restored.value if restored else np.nan,
               d_restored_err=restored.error if restored else np.nan, cw_iterations=len(report.cw_history) - 1)
    return row


def write_outputs(rows, args) -> None:
    with open(args.out / "table2.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "# Water, Table 2 / Figure 7: calibrated Cw and C_zeta against the paper",
        "",
        f"Command: `python examples/water_table2.py {' '.join(args.argv)}`  ",
        f"Machine: {describe_machine()}; platform CPU. N = {args.particles} (the paper: 3000), Nc = {args.nc:g}, "
        f"dt = {args.dt_fraction} dt_crit (linear-stability estimate), {args.steps} steps per calibration run; "
        "errors are one standard error.",
        "",
        "| system | Nm | rho_r | kappa_r | rho_eos | kappa_eos | rho_sim (Cw=1) | rho_sim (Cw) | kappa_sim (Cw) | Cw | Cw paper | C_zeta | C_zeta paper | D/D_E restored |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['system']} | {r['nm']} | {r['rho_r']:.2f} | {r['kappa_r']:.3f} | {r['rho_eos']:.1f} | {r['kappa_eos']:.4f} "
            f"| {r['rho_sim_before']:.1f} ± {r['rho_sim_before_err']:.1f} | {r['rho_sim_after']:.1f} ± {r['rho_sim_after_err']:.1f} "
            f"| {r['kappa_sim_after']:.3f} ± {r['kappa_sim_after_err']:.3f} | {r['cw']:.4f} | {r['cw_paper']} "
            f"| {r['c_zeta']:.3f} ± {r['c_zeta_err']:.3f} | {r['c_zeta_paper']} | {r['d_restored']:.3f} ± {r['d_restored_err']:.3f} |"
        )
    (args.out / "table2.md").write_text("\n".join(lines) + "\n")

    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    x = np.arange(len(rows))
    names = [r["system"] for r in rows]
    left.bar(x - 0.2, [r["rho_sim_after"] for r in rows], 0.4, yerr=[r["rho_sim_after_err"] for r in rows], label="simulated (Cw)")
    left.bar(x + 0.2, [r["rho_eos"] for r in rows], 0.4, hatch="//", fill=False, label="EoS")
    left.axhline(1000, color="k", ls="--", lw=1, label="experiment")
    left.set_ylim(900, 1020)
    left.set_ylabel(r"$\rho$ [kg/m$^3$]")
    right.bar(x - 0.2, [1 / r["kappa_sim_after"] for r in rows], 0.4,
              yerr=[r["kappa_sim_after_err"] / r["kappa_sim_after"] ** 2 for r in rows], label="simulated (Cw)")
    right.bar(x + 0.2, [1 / r["kappa_eos"] for r in rows], 0.4, hatch="//", fill=False, label="EoS")
    right.axhline(2.0, color="k", ls="--", lw=1, label="experiment")
    right.set_ylabel(r"$\kappa^{-1}$ [GPa]")
    for axis in (left, right):
        axis.set_xticks(x, names)
    left.legend(fontsize=8)
    figure.savefig(args.out / "figure7.png", dpi=110)
    plt.close(figure)


def main(argv=None) -> None:
    parser = script_parser(__doc__, out="docs/water", quick="W1t only, Nc = 64, 300 particles, 600 steps")
    parser.add_argument("--systems", nargs="+", default=list(TABLE_2), choices=list(TABLE_2))
    parser.add_argument("--nc", type=float, default=256)
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=6000, help="steps per calibration run")
    parser.add_argument("--dt-fraction", type=float, default=0.1)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    args.argv = list(argv) if argv is not None else sys.argv[1:]
    if args.quick:
        args.systems, args.nc, args.particles, args.steps, args.frames = ["W1t"], 64, 300, 600, 20
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.systems:
        rows.append(run_system(name, args))
        write_outputs(rows, args)
        print(f"{name}: Cw = {rows[-1]['cw']:.4f} (paper {rows[-1]['cw_paper']}), "
              f"C_zeta = {rows[-1]['c_zeta']:.3f} (paper {rows[-1]['c_zeta_paper']})", flush=True)
    print((args.out / "table2.md").read_text())


if __name__ == "__main__":
    main()
