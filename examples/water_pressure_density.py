"""The paper's Figure 8: pressure against density in NVT for water W1t and W100t,
with the plain kernel (Cw = 1) and the renormalised one, against the EoS curve.

Cw comes from the one-shot estimate of eq 38 (one NPT run at 1 atm:
Cw = n_sim/n_eos); then NVT runs at densities around 1000 kg/m^3 sample the
virial pressure (``measure.sample_pressure``).

    python examples/water_pressure_density.py --out docs/water_pressure           # committed results
    python examples/water_pressure_density.py --quick --out /tmp/water_pressure   # smoke run
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import openmm.unit as unit  # noqa: E402

from openmm_kernelbd import BrownianDynamics, KernelBDModel, units  # noqa: E402
from openmm_kernelbd.provenance import describe_machine  # noqa: E402
from openmm_kernelbd.workflows.measure import measure_run, sample_pressure  # noqa: E402
from openmm_kernelbd.stability import critical_timestep  # noqa: E402
from openmm_kernelbd.scripting import arguments_text, script_parser  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from water_table2 import KG_M3, PRESSURE, water_model  # noqa: E402

BAR = units.as_pressure(1.0).value_in_unit(unit.bar)  # bar per kJ/mol/nm^3


def one_shot_cw(model, dynamics, args, out) -> float:
    """Eq 38: Cw = n_sim(Cw = 1)/n_eos from one NPT run."""
    m = measure_run(model, dynamics, args.particles, args.steps, out, report_interval=max(1, args.steps // 100),
                    frame_interval=max(1, args.steps // 20),
                    progress=not args.no_progress, plot=False, seed=args.seed)
    return m.density.value / m.n_eos


def curve(name, cw, dynamics, args) -> list[dict]:
    base, _ = water_model(name, args.nc)
    model = KernelBDModel(base.fluid, cutoff=base.cutoff, cw=cw)
    rows = []
    for factor in args.densities:
        rho = factor * 1000.0  # kg/m^3
        n = units.mass_density(rho * KG_M3) / model.fluid.mass
        box = (args.particles / n) ** (1 / 3) * unit.nanometer
        nvt = BrownianDynamics(timestep=dynamics.timestep, friction=dynamics.friction)
        simulation = model.create_simulation(args.particles, nvt, box_length=box, seed=args.seed)
        simulation.step(args.steps // 5)  # leave the lattice
        pressure, _ = sample_pressure(simulation, model, nvt, args.steps, sample_interval=max(2, args.steps // 100))
        eos = model.fluid.pressure(rho * KG_M3).value_in_unit(unit.bar)
        rows.append({"system": name, "cw": cw, "density_kg_m3": rho, "pressure_bar": pressure.value * BAR,
                     "pressure_err_bar": pressure.error * BAR, "eos_pressure_bar": eos})
        print(rows[-1], flush=True)
    return rows


def main(argv=None) -> None:
    parser = script_parser(__doc__, out="docs/water_pressure", quick="W1t only, Nc = 64, 300 particles, 400 steps, two densities")
    parser.add_argument("--systems", nargs="+", default=["W1t", "W100t"])
    parser.add_argument("--nc", type=float, default=256)
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=4000, help="steps per run")
    parser.add_argument("--densities", type=float, nargs="+", default=[0.97, 0.985, 1.0, 1.015, 1.03], help="in units of 1000 kg/m^3")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    argv_text = arguments_text(argv)
    if args.quick:
        args.systems, args.nc, args.particles, args.steps, args.densities = ["W1t"], 64, 300, 400, [0.99, 1.01]
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.systems:
        model, friction = water_model(name, args.nc)
        probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=friction, pressure=PRESSURE)
        dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe), friction=friction,
                                    pressure=PRESSURE, barostat_interval=10)
        cw = one_shot_cw(model, dynamics, args, args.out / "runs" / name)
        for value in (1.0, cw):
            rows.extend(curve(name, value, dynamics, args))

    with open(args.out / "figure8.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    figure, axes = plt.subplots(1, len(args.systems), figsize=(5.5 * len(args.systems), 4), constrained_layout=True, squeeze=False)
    lines = ["# Water, Figure 8: NVT pressure against density", "",
             f"Command: `python examples/water_pressure_density.py {argv_text}`  ",
             f"Machine: {describe_machine()}; platform CPU. N = {args.particles}, Nc = {args.nc:g}, {args.steps} steps per "
             "density; virial pressure, one standard error.", "",
             "| system | Cw | density [kg/m^3] | P_sim [bar] | P_eos [bar] |", "|---|---|---|---|---|"]
    for axis, name in zip(axes[0], args.systems):
        mine = [r for r in rows if r["system"] == name]
        for cw in sorted({r["cw"] for r in mine}, reverse=True):
            sel = [r for r in mine if r["cw"] == cw]
            axis.errorbar([r["density_kg_m3"] for r in sel], [r["pressure_bar"] for r in sel],
                          yerr=[r["pressure_err_bar"] for r in sel], marker="o" if cw == 1.0 else "s",
                          ls=":", capsize=3, label=f"Cw = {cw:.4f}")
            for r in sel:
                lines.append(f"| {name} | {cw:.4f} | {r['density_kg_m3']:.1f} | {r['pressure_bar']:.1f} ± {r['pressure_err_bar']:.1f} | {r['eos_pressure_bar']:.1f} |")
        grid = np.linspace(min(args.densities), max(args.densities), 50) * 1000
        model, _ = water_model(name, args.nc)
        axis.plot(grid, [model.fluid.pressure(g * KG_M3).value_in_unit(unit.bar) for g in grid], "k--", label="EoS (eq 42)")
        axis.axhline(PRESSURE.value_in_unit(unit.bar), color="gray", lw=0.8)
        axis.set_title(name)
        axis.set_xlabel(r"$\rho$ [kg/m$^3$]")
        axis.set_ylabel("P [bar]")
        axis.legend(fontsize=8)
    figure.savefig(args.out / "figure8.png", dpi=110)
    plt.close(figure)
    (args.out / "figure8.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
