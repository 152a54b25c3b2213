"""Accuracy against speed: the three ratios against the cost of each (Nc, dt, integrator).

For each scene (the Table 1 HDPE melt and the water W1t case), kernel range
Nc, time step (a fraction of the linear-stability estimate of dt_crit) and
integrator (Euler-Maruyama, the paper's, or Leimkuhler-Matthews), one NPT
run at 1 atm measures n_sim/n_eos, kappa_sim/kappa_eos (volume fluctuations)
and D_sim/D_Einstein, and a timed stretch of plain steps gives the cost in
wall seconds per unit of reduced time per particle on this machine. The
figure plots the worst of the three errors against the cost with the Pareto
front marked; ``chart.csv`` is what ``openmm_kernelbd.advisor`` reads.

    python examples/accuracy_speed.py --out docs/accuracy_speed           # committed results
    python examples/accuracy_speed.py --quick --out /tmp/accuracy_speed   # smoke run
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import tempfile
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import openmm.unit as unit  # noqa: E402

from openmm_kernelbd import BrownianDynamics, Fluid, Helfand, KernelBDModel  # noqa: E402
from openmm_kernelbd.advisor import CHART_FIELDS, pareto_front, worst_error  # noqa: E402
from openmm_kernelbd.provenance import describe_machine  # noqa: E402
from openmm_kernelbd.measure import measure_run  # noqa: E402
from openmm_kernelbd.scan import run_scan  # noqa: E402
from openmm_kernelbd.scenes import hdpe_melt  # noqa: E402
from openmm_kernelbd.stability import critical_timestep  # noqa: E402

WATER_FRICTION = 3.0328e-12 * unit.kilogram / unit.second  # kT/D_exp per molecule (Table 2)


def scene(name: str):
    """(fluid, friction) of a named scene."""
    if name == "hdpe":
        melt = hdpe_melt(32, 1.0)
        return melt.fluid, melt.friction
    if name == "water-W1t":
        mass, temperature = 18.01528 * unit.dalton, 277 * unit.kelvin
        eos = Helfand.for_target(1000 * unit.kilogram / unit.meter**3, 0.5 / unit.gigapascal, particle_mass=mass,
                                 temperature=temperature, pressure=1 * unit.atmosphere)
        return Fluid(eos, particle_mass=mass, temperature=temperature), WATER_FRICTION
    raise ValueError(f"unknown scene {name!r}")


def _setup(point: dict, n_particles: int | None = None):
    fluid, friction = scene(point["scene"])
    model = KernelBDModel(fluid, n_neighbors=point["nc"])
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=friction, pressure=1 * unit.atmosphere)
    dynamics = BrownianDynamics(timestep=point["dt_fraction"] * critical_timestep(model, probe), friction=friction,
                                pressure=1 * unit.atmosphere, barostat_interval=10, integrator=point["integrator"])
    simulation = model.create_simulation(n_particles or point["particles"], dynamics, seed=point["seed"], platform="CPU")
    return model, dynamics, simulation


def measure_point(point: dict) -> dict:
    """The accuracy of one chart point (picklable, for the scan's worker processes)."""
    model, dynamics, simulation = _setup(point)
    with tempfile.TemporaryDirectory() as folder:
        # 80 frames for the MSD: every 100 steps in the committed 8000-step runs.
        m = measure_run(model, dynamics, point["particles"], point["steps"], folder, report_interval=25,
                        frame_interval=max(1, point["steps"] // 80), progress=False, plot=False, simulation=simulation)
    return {
        "kt_r": model.fluid.reduced_compressibility,
        "dt_ps": dynamics.dt,
        "density_ratio": m.density_ratio.value, "density_ratio_err": m.density_ratio.error,
        "compressibility_ratio": m.compressibility_ratio.value, "compressibility_ratio_err": m.compressibility_ratio.error,
        "diffusion_ratio": m.diffusion_ratio.value, "diffusion_ratio_err": m.diffusion_ratio.error,
    }


def time_point(point: dict, n_particles: int) -> dict:
    """The cost of one chart point: plain NPT steps of ``n_particles`` after a warm-up, timed.

    All points are timed one after the other in one pass, after the accuracy
    scan, so that their costs are measured under the same conditions. The
    accuracy ratios are intensive and measured on fewer particles; the cost is
    timed at a production size, where the kernel sums, not the fixed cost of a
    step, dominate (at N = 1000 the fixed cost would favour long kernels).
    """
    model, dynamics, simulation = _setup(point, n_particles)
    simulation.step(50)  # warm-up: numba compile, neighbour structures
    started = time.perf_counter()
    simulation.step(point["timed_steps"])
    seconds_per_step = (time.perf_counter() - started) / point["timed_steps"]
    tau = model.reduced_units.tau
    # wall seconds per unit of reduced time per particle
    return {"ms_per_step": 1e3 * seconds_per_step, "cost": seconds_per_step / (dynamics.dt / tau) / n_particles}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--scenes", nargs="+", default=["hdpe", "water-W1t"])
    parser.add_argument("--nc", type=float, nargs="+", default=[64, 128, 256])
    parser.add_argument("--dt-fractions", type=float, nargs="+", default=[0.1, 0.3, 0.6, 0.9])
    parser.add_argument("--integrators", nargs="+", default=["euler", "leimkuhler-matthews"])
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=8000, help="steps of each measured NPT run")
    parser.add_argument("--timed-steps", type=int, default=300)
    parser.add_argument("--timing-particles", type=int, default=16000, help="N of the timed runs that give the cost")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("docs/accuracy_speed"))
    parser.add_argument("--quick", action="store_true", help="HDPE, Nc = 64, one dt, both integrators, 300 particles, 600 steps")
    args = parser.parse_args(argv)
    argv_text = " ".join(list(argv) if argv is not None else sys.argv[1:])
    if args.quick:
        args.scenes, args.nc, args.dt_fractions, args.particles, args.steps, args.timed_steps = ["hdpe"], [64], [0.3], 300, 600, 50
        args.timing_particles = 300
    args.out.mkdir(parents=True, exist_ok=True)
    points = [{"scene": s, "nc": nc, "dt_fraction": f, "integrator": i, "particles": args.particles, "steps": args.steps,
               "timed_steps": args.timed_steps, "seed": args.seed}
              for s in args.scenes for nc in args.nc for f in args.dt_fractions for i in args.integrators]
    # One worker: the cost column is a timing, and two runs at once would share the cores.
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=1) as executor:
        records = run_scan(measure_point, points, args.out / "scan.jsonl", executor=executor)
    load_before = os.getloadavg()[0]
    rows = [{**r["point"], **r["result"], **time_point(r["point"], args.timing_particles)} for r in records if "result" in r]
    load_after = os.getloadavg()[0]
    with open(args.out / "chart.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, CHART_FIELDS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)

    front = pareto_front(rows)
    lines = ["# Accuracy against speed", "",
             f"Command: `python examples/accuracy_speed.py {argv_text}`  ",
             f"Machine: {describe_machine()} (shared); OpenMM CPU platform with the "
             f"numba backend; N = {args.particles}, NPT at 1 atm, {args.steps} steps per point; cost = wall seconds per "
             f"unit of reduced time per particle (plain steps, all points timed in one pass after the scan; 1-min load "
             f"average {load_before:.2f} before and {load_after:.2f} after it). Errors: one standard error. "
             "Pareto front (no other point both cheaper and more accurate in the worst of the three errors) marked *.", "",
             "| scene | Nc | integrator | dt/dt_crit,est | n/n_eos | kappa/kappa_eos | D/D_E | ms/step | cost | front |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['nc']:g} | {r['integrator']} | {r['dt_fraction']:g} "
                     f"| {r['density_ratio']:.4f} ± {r['density_ratio_err']:.4f} "
                     f"| {r['compressibility_ratio']:.3f} ± {r['compressibility_ratio_err']:.3f} "
                     f"| {r['diffusion_ratio']:.3f} ± {r['diffusion_ratio_err']:.3f} | {r['ms_per_step']:.2f} "
                     f"| {r['cost']:.3g} | {'*' if r in front else ''} |")
    (args.out / "chart.md").write_text("\n".join(lines) + "\n")

    figure, axes = plt.subplots(1, len(args.scenes), figsize=(6 * len(args.scenes), 4.5), constrained_layout=True, squeeze=False)
    for axis, name in zip(axes[0], args.scenes):
        mine = [r for r in rows if r["scene"] == name]
        for integrator, marker in zip(args.integrators, "os^"):
            for nc, color in zip(args.nc, ("C0", "C1", "C2", "C3")):
                sel = [r for r in mine if r["integrator"] == integrator and r["nc"] == nc]
                axis.scatter([r["cost"] for r in sel], [worst_error(r) for r in sel], marker=marker, color=color,
                             label=f"{integrator}, Nc = {nc:g}")
        best = sorted((r for r in front if r["scene"] == name), key=lambda r: r["cost"])
        axis.plot([r["cost"] for r in best], [worst_error(r) for r in best], "k--", lw=1, label="Pareto front")
        axis.set_xscale("log")
        axis.set_yscale("log")
        axis.set_xlabel("cost [wall s per reduced time per particle]")
        axis.set_ylabel("worst |ratio - 1| of density, compressibility, diffusion")
        axis.set_title(name)
        axis.legend(fontsize=7)
    figure.savefig(args.out / "accuracy_speed.png", dpi=110)
    plt.close(figure)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
