"""The paper's Table 1 HDPE melt measured: density, compressibility and diffusion
against the EoS and Einstein values as functions of the kernel range and time step
(the trends of the paper's Figures 3-5).

For each Nc and each time step (a fraction of the linear-stability estimate of
dt_crit) it runs NPT at P1 and reports

- n_sim/n_eos,
- kappa_sim/kappa_eos from the NVT pressure slope at the measured density
  (``measure.nvt_pressure_slope``, two NVT runs of --kappa-steps) and, as a
  cross-check, from the NPT volume fluctuations, both against kappa_eos at the
  measured density,
- D_sim/D_Einstein from the MSD,

each with its standard error. (The paper's finite difference of ln n between
1 and 5 atm needs two NPT runs and far more steps for the same error; it is a
one-sided chord, kappa at about (P1 + P2)/2.) Writes results.csv, results.md
and ratios.png.

    python examples/hdpe_measurements.py --out docs/hdpe           # the committed results
    python examples/hdpe_measurements.py --quick --out /tmp/hdpe   # a smoke run
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.workflows.measure import measure_run
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import script_parser

FIELDS = ("nc", "dt_ps", "dt_over_dt_crit", "density_ratio", "density_ratio_err",
          "kappa_slope_ratio", "kappa_slope_ratio_err", "kappa_fluct_ratio", "kappa_fluct_ratio_err",
          "diffusion_ratio", "diffusion_ratio_err", "wall_s")


def measure_point(scene, nc, fraction, args, out: Path) -> dict:
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dt_crit = critical_timestep(model, probe)
    timestep = fraction * dt_crit
    started = time.perf_counter()
    dynamics = BrownianDynamics(timestep=timestep, friction=scene.friction, pressure=args.p1 * unit.atmosphere)
    first = measure_run(
        model, dynamics, args.particles, args.steps, out / f"nc{nc:g}_dt{fraction:g}",
        report_interval=args.report, frame_interval=args.frames, seed=args.seed, platform=args.platform,
        progress=not args.no_progress, box_length=model.box_length_for(args.particles, dynamics.pressure),
        compressibility_steps=args.kappa_steps,
    )
    return {
        "nc": nc,
        "dt_ps": timestep.value_in_unit(unit.picosecond),
        "dt_over_dt_crit": fraction,
        "density_ratio": first.density_ratio.value,
        "density_ratio_err": first.density_ratio.error,
        "kappa_slope_ratio": first.pressure_slope.value,
        "kappa_slope_ratio_err": first.pressure_slope.error,
        "kappa_fluct_ratio": first.compressibility_ratio.value,
        "kappa_fluct_ratio_err": first.compressibility_ratio.error,
        "diffusion_ratio": first.diffusion_ratio.value if first.diffusion else math.nan,
        "diffusion_ratio_err": first.diffusion_ratio.error if first.diffusion else math.nan,
        "wall_s": time.perf_counter() - started,
    }


def write_outputs(rows, args, out: Path) -> None:
    with open(out / "results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "# HDPE melt (Table 1): measured over exact",
        "",
        f"Command: `python examples/hdpe_measurements.py {' '.join(args.argv)}`  ",
        f"Machine: {describe_machine()}; platform {args.platform}; "
        f"N = {args.particles}, {args.steps} NPT steps and 2 x {args.kappa_steps} NVT steps per point, Nm = 32, kt_rm = 1, 450 K, "
        f"P = {args.p1} atm. kappa_eos at the measured density. Errors are one standard error.",
        "",
        "| Nc | dt [ps] | dt/dt_crit,est | n_sim/n_eos | kappa_slope/kappa_eos | kappa_fluct/kappa_eos | D_sim/D_Einstein | wall [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['nc']:g} | {r['dt_ps']:.4g} | {r['dt_over_dt_crit']:g} "
            f"| {r['density_ratio']:.4f} ± {r['density_ratio_err']:.4f} "
            f"| {r['kappa_slope_ratio']:.4f} ± {r['kappa_slope_ratio_err']:.4f} "
            f"| {r['kappa_fluct_ratio']:.3f} ± {r['kappa_fluct_ratio_err']:.3f} "
            f"| {r['diffusion_ratio']:.3f} ± {r['diffusion_ratio_err']:.3f} | {r['wall_s']:.0f} |"
        )
    (out / "results.md").write_text("\n".join(lines) + "\n")

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(12, 3.8), constrained_layout=True)
    FigureCanvasAgg(figure)
    axes = figure.subplots(1, 3)
    panels = (("density_ratio", "$n_{sim}/n_{eos}$"), ("kappa_slope_ratio", r"$\kappa_{sim}/\kappa_{eos}$ (NVT pressure slope)"),
              ("diffusion_ratio", r"$D_{sim}/D_{Einstein}$"))
    for axis, (key, label) in zip(axes, panels):
        for nc in args.nc:
            mine = [r for r in rows if r["nc"] == nc]
            axis.errorbar([r["dt_over_dt_crit"] for r in mine], [r[key] for r in mine],
                          yerr=[r[key + "_err"] for r in mine], marker="o", capsize=3, label=f"Nc = {nc:g}")
        axis.axhline(1.0, color="k", ls="--", lw=1)
        axis.set_xlabel(r"$\Delta t / \Delta t_{crit}$ (linear-stability estimate)")
        axis.set_ylabel(label)
    axes[0].legend()
    figure.savefig(out / "ratios.png", dpi=110)


def main(argv=None) -> None:
    parser = script_parser(__doc__, out="docs/hdpe", quick="500 particles, Nc = 64, one time step, 400 steps")
    parser.add_argument("--nc", type=float, nargs="+", default=[64, 128], help="kernel neighbour counts Nc")
    parser.add_argument("--dt-fractions", type=float, nargs="+", default=[0.1, 0.3, 0.6], help="time steps as fractions of the estimated dt_crit")
    parser.add_argument("--particles", type=int, default=2000)
    parser.add_argument("--steps", type=int, default=10000, help="steps of the NPT run")
    parser.add_argument("--kappa-steps", type=int, default=2000, help="steps of each NVT run of the pressure slope")
    parser.add_argument("--p1", type=float, default=1.0, help="pressure, atm")
    parser.add_argument("--report", type=int, default=25, help="steps between state rows")
    parser.add_argument("--frames", type=int, default=200, help="steps between trajectory frames")
    parser.add_argument("--platform", default="CPU")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    args.argv = list(argv) if argv is not None else __import__("sys").argv[1:]
    if args.quick:
        args.nc, args.dt_fractions, args.particles, args.steps, args.report, args.frames = [64], [0.2], 500, 400, 10, 20
        args.kappa_steps = 200
    scene = hdpe_melt(32, 1.0)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for nc in args.nc:
        for fraction in args.dt_fractions:
            rows.append(measure_point(scene, nc, fraction, args, args.out / "runs"))
            print({k: round(v, 4) if isinstance(v, float) else v for k, v in rows[-1].items()}, flush=True)
            write_outputs(rows, args, args.out)
    print((args.out / "results.md").read_text())


if __name__ == "__main__":
    main()
