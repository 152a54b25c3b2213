"""Joint calibration (beyond the paper): Cw and the EoS stiffness together, so that the
density and the compressibility of the kernel fluid both meet their targets.

Systems: the Table 1 HDPE melt (Nm = 32, kt_rm = 1), the Table 2 water systems and the
eight Table 3 polymers; NPT at 1 atm, Euler at ``--dt-fraction`` of the estimated
critical step of the original EoS. For each system:

1. a "before" NPT run of the original model (Cw = 1): n_sim/n_eos, D_sim/D_Einstein, g(r);
2. ``calibrate(..., compressibility=True)``: NVT pressure slopes at each (Cw, kappa_eos')
   until the measured n_sim is within 0.1 % of the target and kappa_sim within 2 %;
3. an "after" NPT run of the calibrated model (the calibration's own check): n_sim a
   second way, D_sim/D_Einstein, g(r).

Targets: the water rows take the experiment (1000 kg/m^3, 0.50 GPa^-1); with the EoS
pinned to that density, W1 and W1t (W10 and W10t, W100 and W100t) start from the same
EoS and are one computation, so only the corrected rows are run. The melt and the
polymers take their own EoS's density and compressibility at 1 atm.

Each system's results are written to ``OUT/runs/<name>/result.json`` as soon as it is
done; a rerun skips systems that have one (an interrupted run resumes).

    nice -n 19 python examples/joint_calibration.py --out docs/joint_calibration   # committed
    python examples/joint_calibration.py --quick --out /tmp/joint                   # smoke run
"""

from __future__ import annotations

import csv
import json
import time

import mdtraj
import numpy as np
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel, analysis, scenes, units
from openmm_kernelbd.workflows.calibration import calibrate
from openmm_kernelbd.stability.guard import SimulationBlowUp
from openmm_kernelbd.workflows.measure import measure_run
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import command_line, script_parser

KG_M3 = unit.kilogram / unit.meter**3
WATER_TARGET = dict(target_density=1000 * KG_M3, target_compressibility=0.5 / unit.gigapascal)
SYSTEMS = ("hdpe", "W1t", "W10t", "W100t", *scenes.TABLE_3)
#: Steps per density of each slope measurement; the melt and W1t (kt_r ~ 0.03-0.06) have
#: the largest pressure fluctuations relative to their slope and need the longest runs.
STEPS = {"hdpe": 8000, "W1t": 8000}
DEFAULT_STEPS = 3000
#: dt over the estimated critical step: 0.3 for the Helfand systems; 0.1 (the paper's
#: protocol) for Sanchez-Lacombe, whose stiffness grows steeply with the kernel density
#: (PDMS, N = 300, NVT at its EoS density: NaN within 400 steps at 0.3, stable at 0.1).
DT_FRACTION = {"Helfand": 0.3, "SanchezLacombe": 0.1}


def scene_of(name):
    return scenes.hdpe_melt(32, 1.0) if name == "hdpe" else scenes.scene(name)


def rdf(folder, rc):
    """g(r) over the second half of a run's frames, out to 1.5 rc or the half box."""
    frames = mdtraj.load_dcd(str(folder / "trajectory.dcd"), top=str(folder / "topology.pdb"))
    frames = frames[frames.n_frames // 2:]
    r_max = min(1.5 * rc, 0.5 * float(np.min(frames.unitcell_lengths)))
    return analysis.radial_distribution(frames, r_max, 40)


def folder_name(name, args):
    """runs/<name>, tagged with Nc, N and dt/dt_crit where they differ from the defaults."""
    tags = [f"nc{args.nc:g}" if args.nc != 64 else "", f"n{args.particles}" if args.particles != 500 else "",
            f"dt{args.dt_fraction:g}" if args.dt_fraction else ""]
    return "-".join([name, *[t for t in tags if t]])


def run_system(name, args, out):
    result_file = out / "runs" / folder_name(name, args) / "result.json"
    if result_file.exists():
        return json.loads(result_file.read_text())
    scene = scene_of(name)
    model = KernelBDModel(scene.fluid, n_neighbors=args.nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction, pressure=scene.pressure)
    fraction = args.dt_fraction or DT_FRACTION[type(scene.fluid.eos).__name__]
    dynamics = BrownianDynamics(timestep=fraction * critical_timestep(model, probe), friction=scene.friction,
                                pressure=scene.pressure, barostat_interval=10)
    steps = args.steps or STEPS.get(name, DEFAULT_STEPS)
    folder = result_file.parent
    start = time.process_time()
    simulation = model.create_simulation(args.particles, dynamics, platform_properties={"Threads": "1"})
    before = measure_run(model, dynamics, args.particles, steps, folder / "before", frame_interval=args.frame_interval, report_interval=10,
                         progress=args.progress, simulation=simulation)
    targets = WATER_TARGET if name.startswith("W") else {}
    new_model, _, report = calibrate(model, dynamics, args.particles, steps, folder, compressibility=True, progress=args.progress, report_interval=10,
                                     max_iterations=args.max_iterations, frame_interval=args.frame_interval,
                                     platform_properties={"Threads": "1"}, **targets)
    after = report.after
    r_before, g_before = rdf(folder / "before", model.rc)
    r_after, g_after = rdf(folder / "joint", model.rc)
    per_gpa = units.as_compressibility(1.0).value_in_unit(unit.gigapascal**-1)
    last = report.history[-1]
    result = dict(
        system=name, run=folder.name, nc=args.nc, particles=args.particles, steps=steps, dt_ps=dynamics.dt, dt_fraction=fraction,
        target_density_kg_m3=report.target_density * model.fluid.mass * 1.66053906660,
        target_compressibility_gpa=report.target_compressibility * per_gpa,
        before_density=[before.density.value / report.target_density, before.density.error / report.target_density],
        before_diffusion=[before.diffusion_ratio.value, before.diffusion_ratio.error] if before.diffusion else None,
        iterations=len(report.history), converged=report.converged, reason=report.reason,
        first_density=[report.history[0].density.value / report.target_density, report.history[0].density.error / report.target_density],
        first_kappa=[report.history[0].compressibility.value / report.target_compressibility,
                     report.history[0].compressibility.error / report.target_compressibility],
        density=[report.density_ratio.value, report.density_ratio.error],
        kappa=[report.compressibility_ratio.value, report.compressibility_ratio.error],
        cw=report.cw, kappa_parameter_gpa=last.kappa_parameter * per_gpa, dt_ratio=last.dt_ratio,
        eos=repr(report.eos), npt_density=[after.density.value / report.target_density, after.density.error / report.target_density],
        after_diffusion=[after.diffusion_ratio.value, after.diffusion_ratio.error] if after.diffusion else None,
        rc_nm=model.rc, r_before_nm=r_before.tolist(), g_before=g_before.tolist(), r_after_nm=r_after.tolist(), g_after=g_after.tolist(),
        lines=report.lines(), cpu_seconds=time.process_time() - start, command=args.command,
    )
    result_file.parent.mkdir(parents=True, exist_ok=True)
    result_file.write_text(json.dumps(result, indent=1))
    return result


def fmt(pair, digits=4):
    if pair is None:
        return "-"
    return f"{pair[0]:.{digits}f} ± {pair[1]:.{digits}f}"


def write_outputs(results, args, out, command):
    columns = ["run", "system", "nc", "particles", "dt_fraction", "iterations", "converged", "cw", "kappa_parameter_gpa", "dt_ratio", "first_density", "first_kappa",
               "density", "kappa", "npt_density", "before_density", "before_diffusion", "after_diffusion", "eos", "reason",
               "steps", "cpu_seconds"]
    with open(out / "results.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        for res in results:
            writer.writerow([json.dumps(res[c]) if isinstance(res[c], list) else res[c] for c in columns])
    lines = [
        "# Joint calibration of Cw and the EoS stiffness",
        "",
        "Commands (each run's own is in its result.json): " + "; ".join(
            f"`{c}`" for c in dict.fromkeys(res.get("command", command) for res in results)) + "  ",
        f"Machine: {describe_machine()}; platform CPU (numba backend, 1 thread), under `nice -n 19`, shared with other work.",
        "Every run is in `runs/<system>[-nc<Nc>][-n<N>][-dt<dt/dt_crit>]` (defaults: Nc = 64, N = 500, dt/dt_crit 0.3 for Helfand and "
        "0.1 for Sanchez-Lacombe); the table gathers all of them. Euler; dt is a fraction of the original EoS's estimated critical step, "
        "NPT at 1 atm for the before/after runs (barostat every 10 steps); each slope measurement runs `steps` steps at "
        "each of n and n(1 -+ 1 %) after a search for the fluid's own density (about 3.25 `steps` in all); n_sim is the "
        "root of the quadratic through the three, kappa_sim from its slope there (issue 23). Errors: one standard error.",
        "",
        "Ratios are to the targets (water: 1000 kg/m^3 and 0.50 GPa^-1; others: the original EoS at 1 atm). "
        "'first' is the first slope measurement (Cw = 1, the EoS pinned to the target), 'final' the calibration's last; "
        "'NPT after' is the density of an NPT run of the calibrated model (a second route), 'D before/after' D_sim/D_Einstein "
        "of the NPT runs before (Cw = 1, original EoS) and after.",
        "",
        "| run | Nc | N | dt/dt_crit (original) | iterations | converged | Cw | kappa_eos' [1/GPa] | dt/dt_crit | n/n_t first | kappa/kappa_t first | n/n_t final | kappa/kappa_t final | n/n_t NPT after | n/n_t NPT before | D before | D after |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for res in results:
        lines.append(
            f"| {res['run']} | {res['nc']:g} | {res['particles']} | {res['dt_fraction']:g} | {res['iterations']} | {'yes' if res['converged'] else 'no'} | {res['cw']:.4f} | "
            f"{res['kappa_parameter_gpa']:.4g} | {res['dt_ratio']:.2f} | {fmt(res['first_density'])} | {fmt(res['first_kappa'], 3)} | "
            f"{fmt(res['density'])} | {fmt(res['kappa'], 3)} | {fmt(res['npt_density'])} | {fmt(res['before_density'])} | "
            f"{fmt(res['before_diffusion'], 3)} | {fmt(res['after_diffusion'], 3)} |"
        )
    lines += ["", "Stopping reasons and the calibrated EoS:", ""]
    lines += [f"- {res['run']}: {res['reason']}; {res['eos']}; {res['steps']} steps per density, {res['cpu_seconds']:.0f} CPU s" for res in results]
    lines += ["", "Iterations (Cw, kappa_eos', dt/dt_crit -> measured ratios):", ""]
    for res in results:
        lines.append(f"**{res['run']}**")
        lines.append("")
        lines += [f"    {line}" for line in res["lines"]]
        lines.append("")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    plot(results, out / "gr.png")


def plot(results, png):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    columns = min(4, len(results))
    rows = -(-len(results) // columns)
    figure = Figure(figsize=(3.2 * columns, 2.6 * rows), constrained_layout=True)
    FigureCanvasAgg(figure)
    axes = np.atleast_1d(figure.subplots(rows, columns, squeeze=False)).ravel()
    for ax, res in zip(axes, results):
        ax.plot(np.asarray(res["r_before_nm"]) / res["rc_nm"], res["g_before"], label="before (Cw = 1)")
        ax.plot(np.asarray(res["r_after_nm"]) / res["rc_nm"], res["g_after"], label="joint calibration")
        ax.axhline(1.0, color="k", lw=0.5)
        ax.set_title(res["run"], fontsize=9)
        ax.set_xlabel("r / rc")
        ax.set_ylabel("g(r)")
    for ax in axes[len(results):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7)
    figure.savefig(png, dpi=110)


def main(argv=None):
    parser = script_parser(__doc__, out="docs/joint_calibration", quick="PDMS only, 300 particles, 400 steps, 2 measurements")
    parser.add_argument("--systems", nargs="+", default=list(SYSTEMS), choices=SYSTEMS)
    parser.add_argument("--nc", type=float, default=64.0)
    parser.add_argument("--particles", type=int, default=500)
    parser.add_argument("--steps", type=int, default=None, help="steps per density (default: per system, see STEPS)")
    parser.add_argument("--dt-fraction", type=float, default=None, help="dt/dt_crit (default: DT_FRACTION per EoS)")
    parser.add_argument("--max-iterations", type=int, default=5)
    parser.add_argument("--frame-interval", type=int, default=100)
    parser.add_argument("--progress", action="store_true")
    args = parser.parse_args(argv)
    if args.quick:
        args.systems, args.particles, args.steps, args.max_iterations, args.frame_interval = ["PDMS"], 300, 400, 2, 20
    args.out.mkdir(parents=True, exist_ok=True)
    command = command_line(__file__, argv)
    args.command = command
    results = []
    for name in args.systems:
        try:
            results.append(run_system(name, args, args.out))
        except SimulationBlowUp as error:  # recorded, the other systems go on
            failure = args.out / "runs" / folder_name(name, args) / "failed.txt"
            failure.parent.mkdir(parents=True, exist_ok=True)
            failure.write_text(f"{error}\n")
            print(f"{name}: {error}", flush=True)
            continue
        print("\n".join([name] + results[-1]["lines"]), flush=True)
        write_outputs(gather(args.out), args, args.out, command)
    return results


def gather(out):
    """Every finished run under out/runs, in SYSTEMS order, then by folder name."""
    found = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*/result.json"))]
    for res in found:
        res.setdefault("run", res["system"])
        res.setdefault("dt_fraction", DT_FRACTION["SanchezLacombe" if res["system"] in scenes.TABLE_3 else "Helfand"])
    return sorted(found, key=lambda res: (SYSTEMS.index(res["system"]), res["run"]))


if __name__ == "__main__":
    main()
