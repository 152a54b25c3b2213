"""The paper's Figures 3-5 (Nm = 32) and Figure 6 (universality over Nm) on one resumable scan.

Figures 3-5 grid: the Table 1 HDPE melt at kt_rm = 0.1, 1, 10; Nc = 32, 64, 128, 256;
Nm = 32; dt = 0.05, 0.3, 0.6, 0.95 of the linear-stability estimate of the critical step
(``stability.critical_timestep``, the same estimate for both integrators); Euler and
Leimkuhler-Matthews; Cw = 1; 1 atm. Each point measures

- n_sim/n_eos from an NPT run at 1 atm (barostat every 10 steps), and a second way from
  the NVT pressure slope (where the measured P(n) meets 1 atm);
- kappa_sim/kappa_eos from the NVT pressure slope (``measure.nvt_pressure_slope``);
- D_sim/D_Einstein from the MSD of the NPT run.

Figure 6: cells at Nm = 128 and 512 with the same kt_r = kt_rm/Nm as the Nm = 32 cells
(kt_rm scaled by Nm/32), Nc = 64, Euler at 0.3 dt_crit, with Cw = 1 and with the
one-shot calibrated Cw_opt = n_sim(Cw = 1)/n_eos (eq 38) from the NVT route of the Cw = 1
point; each Cw_opt point also gives C_zeta = D_sim/D_Einstein and the friction-restored
D (eqs 39-40), D_sim/(C_zeta D_Einstein) measured on a second seed.

Every point is one ``scan.run_scan`` job (1 worker) recorded in ``OUT/scan.jsonl`` as it
finishes: an interrupted grid resumes where it stopped. Blow-ups are recorded as errors.

    NUMBA_NUM_THREADS=1 nice -n 19 python examples/grid_figures.py --out docs/grid   # committed
    python examples/grid_figures.py --quick --out /tmp/grid                          # smoke run
"""

from __future__ import annotations

import csv
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel, units
from openmm_kernelbd.workflows.measure import measure_run, nvt_pressure_slope
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.workflows.scan import process_pool, run_scan
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import command_line, script_parser

KT_RM = (1.0, 0.1, 10.0)  # kt_rm = 1 first: the cells the docs compare most
NC = (32, 64, 128, 256)
FRACTIONS = (0.05, 0.3, 0.6, 0.95)
INTEGRATORS = ("euler", "leimkuhler-matthews")
UNIVERSALITY_NM = (128, 512)
PROPERTIES = {"Threads": "1"}


def particles_for(nc: float) -> int:
    """The box must exceed 2 rc at n(1 + 2 %): N > 1.91 Nc n/n_r; 2.2 Nc leaves room."""
    return max(300, int(math.ceil(2.2 * nc)))


def steps_for(fraction: float, base: int) -> int:
    """Steps per run: the same physical time for dt >= 0.3 dt_crit, twice as many steps at 0.05."""
    return base * (2 if fraction < 0.3 else 1)


def measure_point(point: dict) -> dict:
    """One cell of the grid (a module-level function so that scan workers can run it)."""
    scene = hdpe_melt(point["nm"], point["kt_rm"])
    model = KernelBDModel(scene.fluid, n_neighbors=point["nc"], cw=point["cw"])
    atm = 1 * unit.atmosphere
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction, pressure=atm)
    dt_crit = critical_timestep(model, probe)
    dynamics = BrownianDynamics(timestep=point["fraction"] * dt_crit, friction=scene.friction, pressure=atm,
                                barostat_interval=10, integrator=point["integrator"])
    n, steps, seed = point["particles"], point["steps"], point["seed"]
    started = time.process_time()
    slope = nvt_pressure_slope(model, dynamics, n, steps, seed=seed, platform_properties=PROPERTIES)
    simulation = model.create_simulation(n, dynamics, seed=seed + 1, platform_properties=PROPERTIES)
    with tempfile.TemporaryDirectory() as folder:
        npt = measure_run(model, dynamics, n, steps, folder, report_interval=10, frame_interval=max(10, steps // 40),
                          progress=False, plot=False, simulation=simulation)
    n_eos = npt.n_eos
    nvt_density = slope.equilibrium_density.ratio_to(n_eos)
    result = dict(
        dt_ps=dynamics.dt, dt_crit_ps=dt_crit.value_in_unit(unit.picosecond), kt_r=scene.fluid.reduced_compressibility,
        reduced_pressure=units.pressure(atm) / (scene.fluid.reference_number_density * scene.fluid.kT),
        density=npt.density_ratio.value, density_err=npt.density_ratio.error,
        density_nvt=nvt_density.value, density_nvt_err=nvt_density.error,
        kappa=slope.ratio.value, kappa_err=slope.ratio.error,
        diffusion=npt.diffusion_ratio.value if npt.diffusion else math.nan,
        diffusion_err=npt.diffusion_ratio.error if npt.diffusion else math.nan,
        cpu_s=time.process_time() - started,
    )
    return result


def grid_points(args) -> list[dict]:
    points = []
    # kt_rm outermost, both integrators at each: an interrupted grid has whole (kt_rm, integrator) blocks.
    for kt_rm in args.kt_rm:
        for integrator in args.integrators:
            for nc in args.nc:
                for fraction in args.fractions:
                    points.append(dict(figure="3-5", nm=32, kt_rm=kt_rm, nc=nc, fraction=fraction, integrator=integrator, cw=1.0,
                                       particles=particles_for(nc), steps=steps_for(fraction, args.steps), seed=args.seed))
    return points


def universality_points(args, cw_opt=None) -> list[dict]:
    """Figure 6 cells: Nc = 64, Euler, 0.3 dt_crit, same kt_r at every Nm; Cw_opt when given."""
    points = []
    for kt_rm32 in args.kt_rm:
        for nm in (32, *args.universality_nm):
            key = (nm, round(kt_rm32, 9))
            cw = 1.0 if cw_opt is None else cw_opt.get(key)
            if cw is None:
                continue
            # The Nm = 32, Cw = 1 cells are Figure 3-5 cells (run once, shared).
            figure = "3-5" if (nm == 32 and cw_opt is None) else "6"
            points.append(dict(figure=figure, nm=nm, kt_rm=kt_rm32 * nm / 32, nc=64, fraction=0.3, integrator="euler", cw=round(cw, 6),
                               particles=particles_for(64), steps=args.steps, seed=args.seed + (0 if cw_opt is None else 7)))
    return points


def scan(function, points, path):
    executor = process_pool(max_workers=1)
    try:
        return run_scan(function, points, path, executor=executor, progress=False)
    finally:
        executor.shutdown()


def rows_of(records):
    rows = []
    for record in records:
        row = dict(record["point"])
        if "result" in record:
            row.update(record["result"])
            row["error"] = ""
        else:
            row["error"] = record["error"].splitlines()[0][:120]
        rows.append(row)
    return rows


FIELDS = ("figure", "nm", "kt_rm", "nc", "fraction", "integrator", "cw", "particles", "steps", "dt_ps", "kt_r", "reduced_pressure",
          "density", "density_err", "density_nvt", "density_nvt_err", "kappa", "kappa_err", "diffusion", "diffusion_err", "cpu_s", "error")


#: The smallest box whose results the box-size study resolved no effect in (docs/pressure_curvature/README.md,
#: "Box size"); the builder warns below it (SmallBoxWarning). Cells below it are marked, not rerun.
CHECKED_BOX_RC = 2.2


def box_in_rc(row) -> float:
    """The box edge in kernel ranges at the cell's NVT density: (4 pi N / (3 Nc) x n_r/n_sim)^(1/3), with n_r ~ n_eos at 1 atm."""
    density = row.get("density_nvt") if not row.get("error") else None
    ratio = density if density and math.isfinite(density) else 1.0
    return (4.0 * math.pi * row["particles"] / (3.0 * row["nc"]) / ratio) ** (1.0 / 3.0)


def machine_line(out) -> str:
    """The machine the runs were made on: OUT/machine.txt, written when runs are made (a --report-only rerun elsewhere keeps it)."""
    path = Path(out) / "machine.txt"
    return path.read_text().strip() if path.exists() else describe_machine()


def cell(row, key, digits):
    if row.get("error"):
        return "blow-up" if "BlowUp" in row["error"] or "NaN" in row["error"] else "error"
    value, error = row.get(key, math.nan), row.get(key + "_err", math.nan)
    return f"{value:.{digits}f} ± {error:.{digits}f}"


def write_outputs(rows, args, out, command):
    with open(out / "results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, FIELDS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "# Figures 3-6: the HDPE melt over (kt_rm, Nc, dt, integrator) and over Nm", "",
        "Commands (in order; each resumes the same scan file): " + "; ".join(
            f"`{c}`" for c in dict.fromkeys((out / "commands.txt").read_text().split("\n")) if c) + "  ",
        f"Machine: {machine_line(out)}; platform CPU, numba backend, 1 thread, 1 scan worker, `nice -n 19`, shared with other work.  ",
        "N = max(300, 2.2 Nc); 'steps' per run (NPT run; NVT slope: that many at each of n(1 -+ 2 %) after the density search; "
        "twice the command's --steps at 0.05 dt_crit). dt_crit is the linear-stability estimate. Errors: one standard error "
        "(block averages; D from five particle groups). 'blow-up': the run failed (the guard or a NaN).  ",
        f"box/rc: the box edge in kernel ranges at the NVT density; * marks a box below {CHECKED_BOX_RC} rc, the smallest in "
        "which the box-size study (docs/pressure_curvature/README.md) resolved no effect on the density or kappa: those cells "
        "are not rerun, and the builder now warns for such boxes (SmallBoxWarning).", "",
        "| Fig | Nm | kt_rm | Nc | dt/dt_crit | integrator | Cw | N | box/rc | steps | n_sim/n_eos (NPT) | n_sim/n_eos (NVT slope) | kappa_sim/kappa_eos | D_sim/D_Einstein | CPU s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['figure']} | {row['nm']} | {row['kt_rm']:g} | {row['nc']:g} | {row['fraction']:g} | {row['integrator']} | {row['cw']:.4f} | {row['particles']} | "
            f"{box_in_rc(row):.3f}{' *' if box_in_rc(row) < CHECKED_BOX_RC else ''} | {row['steps']} | "
            f"{cell(row, 'density', 4)} | {cell(row, 'density_nvt', 4)} | {cell(row, 'kappa', 3)} | {cell(row, 'diffusion', 3)} | "
            f"{row.get('cpu_s', math.nan):.0f} |"
        )
    six = [r for r in rows if r["figure"] == "6" or (r["nm"] == 32 and _is_figure6_cell(r, args))]
    if six:
        lines += ["", "Figure 6 cells (Nc = 64, Euler, 0.3 dt_crit): kt_r = kt_rm/Nm, P~ = P/(n_r kT) at 1 atm; Cw_opt = n_sim/n_eos "
                  "of the Cw = 1 cell (NVT route, eq 38: 'one-shot'), then one secant step on n_sim(Cw) = n_eos ('secant', the Cw_opt "
                  "of the plots); C_zeta = D_sim/D_Einstein of the secant run; restored = D/D_Einstein of a "
                  "second-seed secant run divided by C_zeta (eqs 39-40).", "",
                  "| Nm | kt_r | P~ | Cw | Cw from | n_sim/n_eos (NPT) | n_sim/n_eos (NVT) | kappa_sim/kappa_eos | D_sim/D_E | restored D/D_E |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for r in sorted(six, key=lambda r: (r["kt_rm"] / r["nm"], r["nm"], r["stage"])):
            if r["error"]:
                continue
            restored = f"{r['restored']:.3f} ± {r['restored_err']:.3f}" if "restored" in r else "-"
            lines.append(f"| {r['nm']} | {r['kt_r']:.4g} | {r['reduced_pressure']:.3g} | {r['cw']:.4f} | {r['stage'] or 'Cw = 1'} | {cell(r, 'density', 4)} | "
                         f"{cell(r, 'density_nvt', 4)} | {cell(r, 'kappa', 3)} | {cell(r, 'diffusion', 3)} | {restored} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    plot_figures_3_5([r for r in rows if r["figure"] == "3-5"], out / "figures3-5.png")
    plot_figure_6([r for r in rows if r["figure"] == "6" or (r["nc"] == 64 and r["fraction"] == 0.3 and r["integrator"] == "euler"
                                                            and r["steps"] == args.steps)], out / "figure6.png")


def _ok(rows):
    return [r for r in rows if not r["error"]]


def plot_figures_3_5(rows, png):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    kts = sorted({r["kt_rm"] for r in rows})
    panels = (("density_nvt", "$n_{sim}/n_{eos}$ (NVT P(n) at 1 atm)"), ("kappa", r"$\kappa_{sim}/\kappa_{eos}$"), ("diffusion", r"$D_{sim}/D_{E}$"))
    figure = Figure(figsize=(11, 3.0 * max(1, len(kts))), constrained_layout=True)
    FigureCanvasAgg(figure)
    axes = figure.subplots(max(1, len(kts)), 3, squeeze=False)
    for i, kt in enumerate(kts):
        for j, (key, label) in enumerate(panels):
            ax = axes[i, j]
            for nc in sorted({r["nc"] for r in rows}):
                for integrator, style in (("euler", "-o"), ("leimkuhler-matthews", "--s")):
                    mine = sorted(_ok([r for r in rows if r["kt_rm"] == kt and r["nc"] == nc and r["integrator"] == integrator]),
                                  key=lambda r: r["fraction"])
                    if mine:
                        ax.errorbar([r["fraction"] for r in mine], [r[key] for r in mine], yerr=[r[key + "_err"] for r in mine],
                                    fmt=style, ms=3, capsize=2, color=f"C{NC.index(nc) if nc in NC else 0}",
                                    label=f"Nc={nc:g} {'LM' if integrator != 'euler' else 'Euler'}")
            ax.axhline(1.0, color="k", lw=0.7)
            if key == "kappa":
                ax.set_yscale("log")  # Nc = 32 reaches tens of times the EoS value
            ax.set_title(f"kt_rm = {kt:g}", fontsize=9)
            ax.set_xlabel(r"$\Delta t/\Delta t_{crit}$")
            ax.set_ylabel(label)
    axes[kts.index(1.0) if 1.0 in kts else 0, 0].legend(fontsize=6, ncol=2)  # the row with every Nc
    figure.savefig(png, dpi=110)


def plot_figure_6(rows, png):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not rows:
        return
    figure = Figure(figsize=(12, 3.4), constrained_layout=True)
    FigureCanvasAgg(figure)
    axes = figure.subplots(1, 4)
    markers = {32: "o", 128: "s", 512: "^"}
    for nm in sorted({r["nm"] for r in rows}):
        for calibrated, fill in ((False, "full"), (True, "none")):
            mine = sorted(_ok([r for r in rows if r["nm"] == nm and r["stage"] == ("secant" if calibrated else "")]),
                          key=lambda r: r["kt_r"])
            if not mine:
                continue
            kt = [r["kt_r"] for r in mine]
            label = f"Nm={nm} {'Cw_opt' if calibrated else 'Cw=1'}"
            for ax, key in zip(axes[:3], ("density_nvt", "kappa", "diffusion")):
                ax.errorbar(kt, [r[key] for r in mine], yerr=[r[key + "_err"] for r in mine], marker=markers.get(nm, "x"),
                            fillstyle=fill, ls="none", capsize=2, label=label, color="C1" if calibrated else "C0")
            if calibrated:
                for r in mine:
                    axes[0].annotate(f"{r['cw']:.3f}", (r["kt_r"], r["density_nvt"]), fontsize=6, xytext=(3, 3), textcoords="offset points")
                restored = [r for r in mine if "restored" in r]
                if restored:
                    axes[2].errorbar([r["kt_r"] for r in restored], [r["restored"] for r in restored],
                                     yerr=[r["restored_err"] for r in restored], marker=markers.get(nm, "x"), ls="none", color="C2",
                                     label=f"Nm={nm} friction restored")
            axes[3].plot(kt, [r["reduced_pressure"] for r in mine], marker=markers.get(nm, "x"), ls="none", color="k")
    for ax, label in zip(axes, ("$n_{sim}/n_{eos}$ (NVT P(n) at 1 atm); Cw_opt marked", r"$\kappa_{sim}/\kappa_{eos}$", r"$D_{sim}/D_E$", r"$\tilde P = P/(n_r kT)$ at 1 atm")):
        ax.set_xscale("log")
        ax.set_xlabel("$kt_r$")
        ax.set_ylabel(label)
        if ax is not axes[3]:
            ax.axhline(1.0, color="k", lw=0.7)
    axes[3].set_yscale("log")
    axes[0].legend(fontsize=6)
    axes[2].legend(fontsize=6)
    figure.savefig(png, dpi=110)


#: Seed offset of the second Cw_opt run from which the friction-restored D is measured.
SECOND_SEED = 100


def _cell_key(point):
    """A Figure 6 cell: (Nm, kt_rm of the Nm = 32 cell with the same kt_r)."""
    return point["nm"], round(point["kt_rm"] * 32 / point["nm"], 9)


def _is_figure6_cell(point, args):
    return point["nc"] == 64 and point["fraction"] == 0.3 and point["integrator"] == "euler" and point["steps"] == args.steps


def report_rows(path, args):
    """Rows from every record in the scan file; each Figure 6 Cw_opt row gets C_zeta and the
    friction-restored D/D_Einstein from its second-seed twin."""
    records, seen = [], set()
    for line in Path(path).read_text().splitlines():
        if line.strip():
            record = json.loads(line)
            # Nc 64 and 64.0 are different scan keys but the same run (same seed, same numbers): keep one.
            key = json.dumps(dict(record["point"], nc=float(record["point"]["nc"])), sort_keys=True)
            if key not in seen:
                seen.add(key)
                records.append(record)
    rows = [r for r in rows_of(records) if r["seed"] != args.seed + 7 + SECOND_SEED]
    twins = {(r["nm"], r["kt_rm"]): r for r in rows_of(records)
             if r["seed"] == args.seed + 7 + SECOND_SEED and r.get("stage") == "secant" and not r["error"]}
    for row in rows:
        row.setdefault("stage", "one-shot" if row["figure"] == "6" and row["cw"] != 1.0 else "")
        other = twins.get((row["nm"], row["kt_rm"]))
        if row["stage"] == "secant" and not row["error"] and other is not None:
            c_zeta = row["diffusion"]
            row["c_zeta"] = c_zeta
            row["restored"] = other["diffusion"] / c_zeta
            row["restored_err"] = row["restored"] * math.hypot(other["diffusion_err"] / other["diffusion"], row["diffusion_err"] / c_zeta)
    order = {kt: i for i, kt in enumerate(KT_RM)}
    return sorted(rows, key=lambda r: (r["figure"], r["integrator"], order.get(r["kt_rm"], 9), r["nm"], r["nc"], r["fraction"], r["cw"]))


def main(argv=None):
    parser = script_parser(__doc__, out="docs/grid", quick="kt_rm = 1, Nc = 64, dt 0.3, Euler, Nm = 32 and 128, 300 steps")
    parser.add_argument("--kt-rm", type=float, nargs="+", default=list(KT_RM))
    parser.add_argument("--nc", type=float, nargs="+", default=list(NC))
    parser.add_argument("--fractions", type=float, nargs="+", default=list(FRACTIONS))
    parser.add_argument("--integrators", nargs="+", default=list(INTEGRATORS), choices=INTEGRATORS)
    parser.add_argument("--universality-nm", type=int, nargs="*", default=list(UNIVERSALITY_NM))
    parser.add_argument("--steps", type=int, default=2000, help="steps per run at dt >= 0.3 dt_crit")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--skip-grid", action="store_true", help="Figure 6 cells only")
    parser.add_argument("--grid-only", action="store_true", help="Figures 3-5 cells only, no Figure 6 cells")
    parser.add_argument("--report-only", action="store_true", help="write the tables and plots from OUT/scan.jsonl, run nothing")
    args = parser.parse_args(argv)
    if args.quick:
        args.kt_rm, args.nc, args.fractions, args.integrators, args.universality_nm, args.steps = [1.0], [64], [0.3], ["euler"], [128], 300
    args.out.mkdir(parents=True, exist_ok=True)
    command = command_line(__file__, argv)
    this = sys.modules[__name__]
    if __name__ == "__main__":  # scan workers import the function by this module's file name
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import grid_figures as this
    path = args.out / "scan.jsonl"
    if not args.report_only:
        with open(args.out / "commands.txt", "a") as handle:  # every command that added points, for the tables
            handle.write(command + "\n")
        if not (args.out / "machine.txt").exists():
            (args.out / "machine.txt").write_text(describe_machine() + "\n")
        points = ([] if args.skip_grid else grid_points(args))
        plain = [] if args.grid_only else universality_points(args)
        if plain:  # Figure 6 first: its cells are cheap (Nc = 64, N = 300) and the grid may be cut short
            records = scan(this.measure_point, plain, path)
            first = {_cell_key(r["point"]): r["result"]["density_nvt"] for r in records if "result" in r}
            # Cw_opt: the one-shot eq 38 from the Cw = 1 cell, then one secant step on n_sim(Cw) = n_eos.
            one_shot = universality_points(args, first)
            shots = scan(this.measure_point, one_shot, path)
            secant_cw = {}
            for record in shots:
                if "result" in record:
                    key, cw1, n1 = _cell_key(record["point"]), record["point"]["cw"], record["result"]["density_nvt"]
                    secant_cw[key] = cw1 + (1.0 - n1) * (cw1 - 1.0) / (n1 - first[key])
            secant = [dict(p, stage="secant") for p in universality_points(args, secant_cw)]
            scan(this.measure_point, secant, path)
            # Friction-restored D (eqs 39-40): zeta' = C_zeta zeta and dt' = C_zeta dt keep dt/zeta, so a
            # run with them is the Cw_opt run's dynamics again; on the same seed D'/D_E would be 1 by
            # construction, so the restored point is measured on a second seed.
            scan(this.measure_point, [dict(p, seed=p["seed"] + SECOND_SEED) for p in secant], path)
        scan(this.measure_point, [p for p in points if p not in plain], path)
    rows = report_rows(path, args)
    write_outputs(rows, args, args.out, command)
    return rows


if __name__ == "__main__":
    main()
