"""Compressibility and density root of the kernel fluid against the box edge in rc (issue 23).

The grid's melt cell (Table 1 HDPE, Nm = 32, kt_rm = 1), Nc = 64, dt = 0.3 of the
estimated critical step, Euler, numba, one thread, 1 atm: ``measure.nvt_pressure_slope``
(density search, then n and n (1 -+ 1 %), delta kept fixed so that every N measures the
same finite difference) at each N. Reported: the box edge over rc at the root, the root
over n_ref, kappa_sim/kappa_eos at the root.

Rows go to box_size.jsonl as they finish (a rerun skips them); box_size.md is rewritten.

    nice -n 19 python benchmarks/box_size.py --out docs/pressure_curvature
    python benchmarks/box_size.py --quick --out /tmp/box
"""

from __future__ import annotations

import json
import os
import sys
import time

import openmm.unit as unit

from openmm_kernelbd.scripting import script_parser
from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.workflows.measure import nvt_pressure_slope

PARTICLES = (150, 200, 300, 500, 1000)


def measure(n, steps, seed):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=64)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=0.3 * critical_timestep(model, probe), friction=scene.friction, pressure=1 * unit.atmosphere)
    slope = nvt_pressure_slope(model, dynamics, n, steps, seed=seed, adapt_delta=False, platform_properties={"Threads": "1"})
    root = slope.equilibrium_density
    n_ref = model.fluid.reference_number_density
    kappa_eos = 1.0 / float(model.fluid.inverse_compressibility(root.value))
    kappa = slope.equilibrium_compressibility
    return dict(particles=n, steps=steps, seed=seed, box_over_rc=(n / root.value) ** (1 / 3) / model.rc,
                root=[root.value / n_ref, root.error / n_ref], kappa_ratio=[kappa.value / kappa_eos, kappa.error / kappa_eos],
                curvature_sigmas=slope.curvature_term.value / slope.curvature_term.error, cpu_s=slope.cpu_seconds,
                loadavg=list(os.getloadavg()))


def main(argv=None):
    parser = script_parser(__doc__, out_required=True, quick="N = 150 and 300, 400 steps")
    parser.add_argument("--particles", type=int, nargs="+", default=list(PARTICLES))
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args(argv)
    if args.quick:
        args.particles, args.steps = [150, 300], 400
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "box_size.jsonl"
    rows = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    command = "python benchmarks/box_size.py " + " ".join(sys.argv[1:] if argv is None else argv)
    for n in args.particles:
        if any(r["particles"] == n and r["steps"] == args.steps for r in rows):
            continue
        start = time.time()
        row = measure(n, args.steps, args.seed)
        row["wall_s"], row["command"] = time.time() - start, command
        rows.append(row)
        with log.open("a") as handle:
            handle.write(json.dumps(row) + "\n")
        print(f"N {n}: box {row['box_over_rc']:.2f} rc, root {row['root'][0]:.5f} ± {row['root'][1]:.5f}, "
              f"kappa/kappa_eos {row['kappa_ratio'][0]:.3f} ± {row['kappa_ratio'][1]:.3f}", flush=True)
    lines = ["# Box size: the melt's compressibility and density root against the box edge (issue 23)", "",
             f"Command: `{command}`  ", f"Machine: {describe_machine()}; CPU platform, numba, 1 thread; shared with other work.", "",
             "Table 1 melt (Nm 32, kt_rm 1), Nc 64, 0.3 dt_crit, Euler, 1 atm; NVT route with delta fixed at 1 %. One standard error.", "",
             "| N | steps per density | box/rc | n*/n_ref | kappa/kappa_eos at n* | curvature term [sigma] | CPU s |", "|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["steps"], r["particles"])):
        lines.append(f"| {r['particles']} | {r['steps']} | {r['box_over_rc']:.2f} | {r['root'][0]:.5f} ± {r['root'][1]:.5f} | "
                     f"{r['kappa_ratio'][0]:.3f} ± {r['kappa_ratio'][1]:.3f} | {r['curvature_sigmas']:+.1f} | {r['cpu_s']:.0f} |")
    (args.out / "box_size.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
