"""Accuracy against speed: raw and calibrated accuracy of each (Nc, dt, integrator) against its cost.

For each scene (the Table 1 HDPE melt and water W1t, from ``scenes``), kernel range
Nc, time step (a fraction of the linear-stability estimate of dt_crit) and
integrator (Euler-Maruyama or Leimkuhler-Matthews):

- raw accuracy (Cw = 1): ``measure.nvt_pressure_slope`` at 1 atm gives the density
  where the NVT pressure meets 1 atm (n_sim/n_eos), kappa_sim/kappa_eos at it, and
  D_sim/D_Einstein from the MSD of the same runs;
- after calibration: Cw = n_sim/n_eos (eq 38, one shot), then a second pressure
  slope at n_eos with that Cw gives the density left over (where its pressure line
  meets 1 atm) and kappa_sim/kappa_eos with Cw. C_zeta makes D exact to its error;
- cost: ``cost_model.CostModel`` ms/step at --cost-particles for the numba backend
  on one thread (measured once by benchmarks/bench_cost_model.py, with its error),
  as wall seconds per unit of reduced time per particle; after C_zeta the step is
  C_zeta dt, so the calibrated cost is the raw one over C_zeta.

Every point is recorded in scan.jsonl as it finishes (a killed run resumes). Writes
chart.csv (what ``openmm_kernelbd.workflows.advisor`` reads), chart.md and accuracy_speed.png:
worst |ratio - 1| against cost with error bars on both axes, raw and calibrated, and
the Pareto front (a point is off it only when another is cheaper and more accurate by
more than the errors).

    nice -n 19 python examples/accuracy_speed.py --out docs/accuracy_speed   # committed results
    python examples/accuracy_speed.py --quick --out /tmp/accuracy_speed      # smoke run
"""

from __future__ import annotations

import csv

import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel, analysis, units
from openmm_kernelbd.workflows.advisor import CHART_FIELDS, cost, pareto_front, worst_error
from openmm_kernelbd.workflows.cost_model import CostModel
from openmm_kernelbd.workflows.measure import nvt_pressure_slope
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.workflows.scan import process_pool, run_scan
from openmm_kernelbd.scenes import scene as named_scene
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import arguments_text, script_parser

PRESSURE = 1 * unit.atmosphere
THREADS = {"Threads": "1"}


def measure_point(point: dict) -> dict:
    """The raw and calibrated accuracy of one chart point (picklable, for the scan)."""
    s = named_scene(point["scene"])
    model = KernelBDModel(s.fluid, n_neighbors=point["nc"])
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=s.friction, pressure=PRESSURE)
    dynamics = BrownianDynamics(timestep=point["dt_fraction"] * critical_timestep(model, probe), friction=s.friction,
                                pressure=PRESSURE, integrator=point["integrator"])
    n_eos = s.fluid.equilibrium_number_density(units.pressure(PRESSURE))
    raw = nvt_pressure_slope(model, dynamics, point["particles"], point["steps"], seed=point["seed"],
                             platform_properties=THREADS, diffusion_frames=60)
    density = raw.equilibrium_density.ratio_to(n_eos)
    cw = density.value  # eq 38
    calibrated_model = KernelBDModel(s.fluid, n_neighbors=point["nc"], cw=cw)
    cal = nvt_pressure_slope(calibrated_model, dynamics, point["particles"], point["steps"], seed=point["seed"] + 1,
                             number_density=n_eos * unit.nanometer**-3, platform_properties=THREADS)
    diffusion = raw.diffusion.ratio_to(analysis.einstein_diffusion(s.fluid.kelvin, dynamics.zeta))
    return {
        "kt_r": s.fluid.reduced_compressibility, "dt_ps": dynamics.dt, "tau_ps": model.reduced_units.tau,
        "density_ratio": density.value, "density_ratio_err": density.error,
        "compressibility_ratio": raw.ratio.value, "compressibility_ratio_err": raw.ratio.error,
        "diffusion_ratio": diffusion.value, "diffusion_ratio_err": diffusion.error,
        "cw": cw,
        "density_cal_ratio": cal.equilibrium_density.value / n_eos, "density_cal_ratio_err": cal.equilibrium_density.error / n_eos,
        "compressibility_cal_ratio": cal.ratio.value, "compressibility_cal_ratio_err": cal.ratio.error,
        "cpu_s": raw.cpu_seconds + cal.cpu_seconds, "machine": describe_machine(),
    }


def add_cost(row: dict, model: CostModel, n_particles: int) -> dict:
    ms = model.ms_per_step(n_particles, row["nc"], row["integrator"], "numba", 1)
    per = 1e-3 / (row["dt_ps"] / row["tau_ps"]) / n_particles  # wall s per reduced time per particle, per ms/step
    c_zeta = row["diffusion_ratio"]
    return {**row, "cost_particles": n_particles, "ms_per_step": ms.value, "ms_per_step_err": ms.error,
            "cost": ms.value * per, "cost_err": ms.error * per, "cost_cal": ms.value * per / c_zeta, "cost_cal_err": ms.error * per / c_zeta}


def plot(rows, scenes, png) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(11, 4.2 * len(scenes)), constrained_layout=True)
    FigureCanvasAgg(figure)
    axes = figure.subplots(len(scenes), 2, squeeze=False)
    for row_axes, name in zip(axes, scenes):
        mine = [r for r in rows if r["scene"] == name]
        for axis, calibrated in zip(row_axes, (False, True)):
            front = pareto_front(mine, calibrated)
            for integrator, marker in (("euler", "o"), ("leimkuhler-matthews", "s")):
                for nc, color in zip(sorted({r["nc"] for r in mine}), ("C0", "C1", "C2", "C3")):
                    sel = [r for r in mine if r["integrator"] == integrator and r["nc"] == nc]
                    if not sel:
                        continue
                    x = [cost(r, calibrated) for r in sel]
                    y = [worst_error(r, calibrated) for r in sel]
                    axis.errorbar([e.value for e in x], [e.value for e in y], xerr=[e.error for e in x], yerr=[e.error for e in y],
                                  fmt=marker, color=color, ms=5, capsize=2, label=f"{integrator}, Nc = {nc:g}")
            best = sorted(front, key=lambda r: cost(r, calibrated).value)
            axis.plot([cost(r, calibrated).value for r in best], [worst_error(r, calibrated).value for r in best], "k--", lw=1,
                      label="Pareto front (beyond errors)")
            axis.set_xscale("log")
            axis.set_yscale("log")
            axis.set_xlabel("cost [wall s per reduced time per particle]")
            axis.set_ylabel("worst |ratio - 1|")
            axis.set_title(f"{name}: {'after Cw and C_zeta calibration' if calibrated else 'raw, Cw = 1'}")
            axis.legend(fontsize=6)
    figure.savefig(png, dpi=110)


def main(argv=None) -> None:
    parser = script_parser(__doc__, out="docs/accuracy_speed", quick="HDPE, Nc = 64, one dt, both integrators, 300 particles, 400 steps")
    parser.add_argument("--scenes", nargs="+", default=["hdpe", "W1t"])
    parser.add_argument("--nc", type=float, nargs="+", default=[64, 128, 256])
    parser.add_argument("--dt-fractions", type=float, nargs="+", default=[0.1, 0.3, 0.6])
    parser.add_argument("--integrators", nargs="+", default=["euler", "leimkuhler-matthews"])
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=2000, help="steps of each of the pressure-slope runs")
    parser.add_argument("--cost-particles", type=int, default=2000, help="N at which the cost model prices a step")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    argv_text = arguments_text(argv)
    if args.quick:
        args.scenes, args.nc, args.dt_fractions, args.particles, args.steps = ["hdpe"], [64], [0.3], 300, 400
    args.out.mkdir(parents=True, exist_ok=True)
    points = [{"scene": s, "nc": nc, "dt_fraction": f, "integrator": i, "particles": args.particles, "steps": args.steps, "seed": args.seed}
              for s in args.scenes for nc in args.nc for f in args.dt_fractions for i in args.integrators]
    with process_pool(max_workers=1) as executor:
        records = run_scan(measure_point, points, args.out / "scan.jsonl", executor=executor)
    costs = CostModel.load()
    rows = [add_cost({**r["point"], **r["result"]}, costs, args.cost_particles) for r in records if "result" in r]
    failed = [r["point"] for r in records if "error" in r]
    with open(args.out / "chart.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, CHART_FIELDS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)

    fronts = {c: pareto_front(rows, c) for c in (False, True)}
    lines = ["# Accuracy against speed", "",
             f"Command: `nice -n 19 python examples/accuracy_speed.py {argv_text}`  ",
             # a rerun with the same options measures nothing new (scan.jsonl) and re-prices the points with
             # the cost model as it is now: the accuracy and the cost may come from different machines
             f"Accuracy runs on: {'; '.join(sorted({r.get('machine', 'not recorded in scan.jsonl') for r in rows}))} (shared). "
             f"OpenMM CPU platform, numba backend, one thread; N = {args.particles}, "
             f"{args.steps} steps per pressure-slope run (two runs at n(1 -+ 1 %), plus the density search), 1 atm. "
             f"Cost from the cost model as of this chart's writing (openmm_kernelbd/data/cost_model.csv; its machine and "
             f"command in docs/benchmarks/cost_model.md) at N = {args.cost_particles}: wall s per unit of "
             "reduced time per particle. Errors: one standard error. Raw: Cw = 1. Calibrated: Cw = n_sim/n_eos (eq 38) and "
             "C_zeta = D_sim/D_E; the density left after one Cw step and kappa with Cw are measured, D is exact to its error. "
             "Front: no other point cheaper and more accurate (worst of the three) by more than the errors; raw R, calibrated C.",
             "", "| scene | Nc | integrator | dt/dt_crit | n/n_eos | kappa/kappa_eos | D/D_E | Cw | n/n_eos (Cw) | kappa/kappa_eos (Cw) | ms/step | cost | front |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        front = "".join(tag for tag, c in (("R", False), ("C", True)) if r in fronts[c])
        lines.append(f"| {r['scene']} | {r['nc']:g} | {r['integrator']} | {r['dt_fraction']:g} "
                     f"| {r['density_ratio']:.4f} ± {r['density_ratio_err']:.4f} "
                     f"| {r['compressibility_ratio']:.3f} ± {r['compressibility_ratio_err']:.3f} "
                     f"| {r['diffusion_ratio']:.3f} ± {r['diffusion_ratio_err']:.3f} | {r['cw']:.4f} "
                     f"| {r['density_cal_ratio']:.4f} ± {r['density_cal_ratio_err']:.4f} "
                     f"| {r['compressibility_cal_ratio']:.3f} ± {r['compressibility_cal_ratio_err']:.3f} "
                     f"| {r['ms_per_step']:.2f} ± {r['ms_per_step_err']:.2f} | {r['cost']:.3g} ± {r['cost_err']:.1g} | {front} |")
    if failed:
        lines += ["", "Points that failed (recorded in scan.jsonl): " + "; ".join(str(p) for p in failed)]
    (args.out / "chart.md").write_text("\n".join(lines) + "\n")
    plot(rows, [s for s in args.scenes if any(r["scene"] == s for r in rows)], args.out / "accuracy_speed.png")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
