"""P(n), S(k) and g(r) of the kernel fluid across the bend of its pressure curve (issue 23).

For each (scene, Nc) and each n/n_ref, one NVT run from a uniform random start
(N particles, dt = --dt-fraction of the estimated critical step, Euler, numba, one
thread): the pressure N kT/V - dE/dV every 10 steps (equilibration cut, block error),
and over the run's second half S(k) on the box's reciprocal lattice (largest |n| 7:
k rc up to about 11) and g(r) to 1.5 rc (or half the box). Reported per run: P, S at the box's smallest k,
the height and place (k rc) of the S(k) maximum, the height and place (r/rc) of the g(r)
maximum, g(0.05 rc) (the correlation hole) and the mean kernel density over n_ref.

Rows go to scan.jsonl as they finish (a rerun skips them); scan.md is rewritten at the end.

    nice -n 19 python benchmarks/pressure_curve_scan.py --out docs/pressure_curvature
    python benchmarks/pressure_curve_scan.py --quick --out /tmp/scan
"""

from __future__ import annotations

import json
import os
import sys
import time

import mdtraj
import numpy as np
import openmm.unit as unit

from openmm_kernelbd.scripting import script_parser
from openmm_kernelbd import BrownianDynamics, KernelBDModel, analysis, scenes, units
from openmm_kernelbd.pressure import pressure_by_volume_scaling
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.stability import critical_timestep

SETS = {  # name: (scene, Nc, densities over n_ref)
    "W100t-nc64": ("W100t", 64, (0.955, 0.965, 0.975, 0.985, 0.995, 1.005)),
    "W10t-nc64": ("W10t", 64, (0.890, 0.910, 0.920, 0.935, 0.950, 0.965, 0.980, 0.995)),
    "W100t-nc128": ("W100t", 128, (0.970, 0.980, 0.990, 1.000)),
}
SAMPLE, FRAME, MAX_INDEX = 10, 100, 7


def sample_nvt(model, dynamics, n_particles, ratio, steps, seed, max_index=MAX_INDEX):
    """One NVT run at n = ratio x n_ref from a uniform random start: (box edge [nm], P Estimate [kJ/mol/nm^3]
    after the equilibration cut, the frames of the second half, and their S(k) up to Miller index ``max_index``:
    k [1/nm], S per frame). P is sampled every SAMPLE steps, frames every FRAME."""
    box = (n_particles / (ratio * model.fluid.reference_number_density)) ** (1 / 3)
    simulation = model.create_simulation(n_particles, dynamics, box_length=box * unit.nanometer, seed=seed, positions="random",
                                         platform_properties={"Threads": "1"})
    pressures, frames = [], []
    for step in range(SAMPLE, steps + 1, SAMPLE):
        simulation.step(SAMPLE)
        pressures.append(pressure_by_volume_scaling(simulation.context, model, 1e-4))
        if step > steps // 2 and step % FRAME == 0:
            frames.append(simulation.context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer))
    pressures = np.asarray(pressures)
    p = analysis.block_average(pressures[analysis.detect_equilibration(pressures):])
    frames = np.asarray(frames)
    k, s = analysis.structure_factor(frames, np.full(3, box), max_index)
    return box, p, frames, k, s


def one_run(scene_name, nc, ratio, n_particles, steps, fraction, seed):
    scene = scenes.scene(scene_name)
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=fraction * critical_timestep(model, probe), friction=scene.friction)
    box, p, frames, k, s = sample_nvt(model, dynamics, n_particles, ratio, steps, seed)
    s_mean = s.mean(axis=0)
    top = int(np.argmax(s_mean))
    traj = mdtraj.Trajectory(frames, mdtraj.Topology.from_openmm(model.create_topology(n_particles, box * unit.nanometer)),
                             unitcell_lengths=np.full((len(frames), 3), box), unitcell_angles=np.full((len(frames), 3), 90.0))
    r, g = analysis.radial_distribution(traj, min(1.5 * model.rc, 0.499 * box), 60)
    peak = int(np.argmax(g))
    to_bar = units.as_pressure(1.0).value_in_unit(unit.bar)
    return dict(scene=scene_name, nc=nc, n_over_nref=ratio, particles=n_particles, steps=steps, dt_fraction=fraction, seed=seed,
                box_over_rc=box / model.rc, pressure_bar=[p.value * to_bar, p.error * to_bar],
                s_kmin=float(s_mean[0]), k_min_rc=float(k[0] * model.rc), s_peak=float(s_mean[top]), k_peak_rc=float(k[top] * model.rc),
                g_peak=float(g[peak]), r_peak_rc=float(r[peak] / model.rc), g_hole=float(g[0]), r_hole_rc=float(r[0] / model.rc),
                k_rc=(k * model.rc).tolist(), s=s_mean.tolist(), r_rc=(r / model.rc).tolist(), g=g.tolist(), loadavg=list(os.getloadavg()))


def write_md(rows, out, command):
    lines = ["# The kernel fluid's pressure curve, S(k) and g(r) across its bend (issue 23)", "",
             f"Command: `{command}`  ", f"Machine: {describe_machine()}; CPU platform, numba, 1 thread; shared with other work.", "",
             "NVT from a uniform random start; P over the run after the equilibration cut (block error, one standard error); S(k) and "
             "g(r) over the second half. S(k_min): the box's smallest k; g_hole: g in the first bin (r < 0.025 rc).", "",
             "| scene | Nc | N | box/rc | n/n_ref | P [bar] | S(k_min) | S max | at k rc | g max | at r/rc | g_hole |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['nc']} | {r['particles']} | {r['box_over_rc']:.2f} | {r['n_over_nref']:.3f} | "
                     f"{r['pressure_bar'][0]:.1f} ± {r['pressure_bar'][1]:.1f} | {r['s_kmin']:.3g} | {r['s_peak']:.3g} | {r['k_peak_rc']:.2f} | "
                     f"{r['g_peak']:.3f} | {r['r_peak_rc']:.2f} | {r['g_hole']:.3f} |")
    (out / "scan.md").write_text("\n".join(lines) + "\n")


def main(argv=None):
    parser = script_parser(__doc__, out_required=True, quick="W100t at Nc 64, two densities, 300 particles, 400 steps")
    parser.add_argument("--sets", nargs="+", default=list(SETS), choices=list(SETS))
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--dt-fraction", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args(argv)
    sets = {name: SETS[name] for name in args.sets}
    if args.quick:
        sets, args.particles, args.steps = {"W100t-nc64": ("W100t", 64, (0.965, 0.995))}, 300, 400
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "scan.jsonl"
    rows = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    command = "python benchmarks/pressure_curve_scan.py " + " ".join(sys.argv[1:] if argv is None else argv)
    for scene_name, nc, ratios in sets.values():
        for ratio in ratios:
            if any(r["scene"] == scene_name and r["nc"] == nc and r["n_over_nref"] == ratio and r["particles"] == args.particles for r in rows):
                continue
            start = time.time()
            row = one_run(scene_name, nc, ratio, args.particles, args.steps, args.dt_fraction, args.seed)
            row["wall_s"], row["command"] = time.time() - start, command
            rows.append(row)
            with log.open("a") as handle:
                handle.write(json.dumps(row) + "\n")
            print(f"{scene_name} Nc {nc} n/n_ref {ratio}: P {row['pressure_bar'][0]:.1f} ± {row['pressure_bar'][1]:.1f} bar, "
                  f"S(kmin) {row['s_kmin']:.3g}, S max {row['s_peak']:.3g} at k rc {row['k_peak_rc']:.2f}, g max {row['g_peak']:.3f}", flush=True)
    write_md(rows, args.out, command)


if __name__ == "__main__":
    main()
