"""How much of a chain particle's kernel density comes from its own chain (issue 23).

The chain melt of docs/chains (Table 1 HDPE, Nm = 32, kt_rm = 1, Nc = 64, Nb = 20, PE's b)
and the unbonded fluid, NVT at the same density and time step (0.1 of the kernel-and-
springs critical step), N particles, from a random-walk start (chains) and a lattice
(fluid). Over the second half of each run: the mean kernel density per particle
n_k = w(0) + sum_j w(r_kj) (Cw = 1) over n, split for the chains into the part from the
particle's own chain and from other chains; and the pressure N kT/V - dE/dV. At equal n,
a higher mean n_k means a higher excess pressure, so the chain melt's own density would
move the other way by about -Delta P kappa_sim.

Writes chain_kernel_density.md and .json to --out.

    nice -n 19 python benchmarks/chain_kernel_density.py --out docs/pressure_curvature
    python benchmarks/chain_kernel_density.py --quick --out /tmp/ckd
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import openmm.unit as unit
from scipy.spatial import cKDTree

from openmm_kernelbd.scripting import script_parser
from openmm_kernelbd import BrownianDynamics, KernelBDModel, analysis, units
from openmm_kernelbd.chains import polyethylene_r2_per_mass, strand_bond_length
from openmm_kernelbd.pressure import pressure_by_volume_scaling
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep

NB, SAMPLE, FRAME = 20, 10, 200


def kernel_densities(x, box, model, chain_of):
    """Per-particle (total, own chain) kernel density [nm^-3] of one frame."""
    tree = cKDTree(np.mod(x, box), boxsize=box)
    pairs = tree.query_pairs(model.rc, output_type="ndarray")
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    d -= box * np.round(d / box)
    w = model.kernel.value(np.sqrt(np.sum(d * d, axis=1)), model.rc)
    total = np.full(len(x), float(model.kernel.value(np.zeros(1), model.rc)[0]))
    own = np.zeros(len(x))
    np.add.at(total, pairs[:, 0], w)
    np.add.at(total, pairs[:, 1], w)
    same = chain_of[pairs[:, 0]] == chain_of[pairs[:, 1]]
    np.add.at(own, pairs[same, 0], w[same])
    np.add.at(own, pairs[same, 1], w[same])
    return total, own


def one_run(model, dynamics, n_particles, density, steps, seed, chains):
    box = (n_particles / density) ** (1 / 3)
    simulation = model.create_simulation(n_particles, dynamics, box_length=box * unit.nanometer, seed=seed,
                                         platform_properties={"Threads": "1"}, **chains)
    chain_of = np.arange(n_particles) // (chains.get("chain_length", 1))
    pressures, totals, owns = [], [], []
    for step in range(SAMPLE, steps + 1, SAMPLE):
        simulation.step(SAMPLE)
        pressures.append(pressure_by_volume_scaling(simulation.context, model, 1e-4))
        if step > steps // 2 and step % FRAME == 0:
            x = simulation.context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
            total, own = kernel_densities(x, np.full(3, box), model, chain_of)
            totals.append(total.mean())
            owns.append(own.mean())
    pressures = np.asarray(pressures)
    p = analysis.block_average(pressures[analysis.detect_equilibration(pressures):])
    to_bar = units.as_pressure(1.0).value_in_unit(unit.bar)
    totals, owns = np.asarray(totals) / density, np.asarray(owns) / density
    sem = lambda a: float(a.std(ddof=1) / np.sqrt(len(a)))  # frames FRAME steps apart
    return {"pressure_bar": [p.value * to_bar, p.error * to_bar], "kernel_density_over_n": [float(totals.mean()), sem(totals)],
            "own_chain_over_n": [float(owns.mean()), sem(owns)], "frames": len(totals)}


def main(argv=None):
    parser = script_parser(__doc__, out_required=True, quick="200 particles, 800 steps")
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--density", type=float, default=0.93, help="n/n_ref of both runs")
    args = parser.parse_args(argv)
    if args.quick:
        args.particles, args.steps = 200, 800
    args.out.mkdir(parents=True, exist_ok=True)
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=64)
    b = strand_bond_length(polyethylene_r2_per_mass(scene.fluid.temperature), scene.fluid.particle_mass)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe, bond_length=b), friction=scene.friction)
    n = args.density * model.fluid.reference_number_density
    result = {"chains": one_run(model, dynamics, args.particles, n, args.steps, 7, {"chain_length": NB, "bond_length": b}),
              "fluid": one_run(model, dynamics, args.particles, n, args.steps, 7, {}),
              "particles": args.particles, "steps": args.steps, "n_over_nref": args.density, "rc_nm": model.rc,
              "b_nm": b.value_in_unit(unit.nanometer), "machine": describe_machine(), "loadavg": list(os.getloadavg()),
              "command": "python benchmarks/chain_kernel_density.py " + " ".join(sys.argv[1:] if argv is None else argv)}
    (args.out / "chain_kernel_density.json").write_text(json.dumps(result, indent=1))
    c, f = result["chains"], result["fluid"]
    fmt = lambda p, d=4: f"{p[0]:.{d}f} ± {p[1]:.{d}f}"
    lines = ["# The chain melt's kernel density: own-chain share (issue 23)", "",
             f"Command: `{result['command']}`  ", f"Machine: {result['machine']}; CPU platform, numba, 1 thread; shared.", "",
             f"Table 1 melt (Nm 32, kt_rm 1), Nc 64 (rc {model.rc:.3f} nm), b {result['b_nm']:.3f} nm, Nb {NB}, N {args.particles}, "
             f"NVT at n = {args.density} n_ref, 0.1 dt_crit (kernel and springs), {args.steps} steps; second half, one standard error "
             "(kernel densities: frames taken as independent).", "",
             "| system | P [bar] | mean n_k / n | own chain / n |", "|---|---|---|---|",
             f"| chains | {fmt(c['pressure_bar'], 1)} | {fmt(c['kernel_density_over_n'])} | {fmt(c['own_chain_over_n'])} |",
             f"| fluid | {fmt(f['pressure_bar'], 1)} | {fmt(f['kernel_density_over_n'])} | - |"]
    (args.out / "chain_kernel_density.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
