"""The wall's effect on the critical Euler step: the linear-stability estimate against measured onsets.

Table 1's HDPE melt (Nm = 32, kt_rm = 1, Nc = 32, unbonded) between the faces
of a ``forces.wall.FlatWall`` (the slab geometry of examples/wall_melt.py,
lattice start inside the melt slab), NVT. For several wall stiffnesses k_w
and affinities it bisects the time step at which the stability guard fires
within ``n_steps`` and compares it with ``stability.critical_timestep``,
whose wall part adds ``k_w + |affinity| kT max|W''|/rc^2`` to the per-particle
stiffness (``stability`` module docstring).

    nice -n 19 python examples/wall_critical_timestep.py --out docs/wall     # committed results
    python examples/wall_critical_timestep.py --quick --out /tmp/wall_dt     # smoke run
"""

from __future__ import annotations

import sys
import time

import numpy as np
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel, initial_positions
from openmm_kernelbd.forces.wall import FlatWall
from openmm_kernelbd.stability.guard import SimulationBlowUp, StabilityGuard
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.running.runner import run
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import script_parser, write_csv

#: (k_w in kT/rc^2, affinity); k_w = None is no wall at all (a cubic bulk box of the same N).
FULL = dict(walls=((None, 0.0), (100.0, 0.0), (1000.0, 0.0), (100.0, 10.0)), n_steps=1000, iterations=4, melt_rc=4.0)
QUICK = dict(walls=((1000.0, 0.0),), n_steps=300, iterations=1, melt_rc=2.2)


def unstable(model, scene, dt, positions, box, n_steps, seed=1):
    dynamics = BrownianDynamics(timestep=dt * unit.picosecond, friction=scene.friction)
    simulation = model.create_simulation(len(positions), dynamics, box_length=box * unit.nanometer, positions=positions * unit.nanometer, seed=seed,
                                         platform="CPU", platform_properties={"Threads": "1"})
    melt = box[2] - (2.0 * model.wall.h if model.wall else 0.0)
    guard = StabilityGuard(model, dynamics, interval=50, density_limit=1.2 * box[2] / melt)
    try:
        run(simulation, n_steps, guard, progress=False)
    except SimulationBlowUp:
        return True
    return False


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    parser = script_parser(__doc__, out="docs/wall")
    args = parser.parse_args(argv)
    settings = QUICK if args.quick else FULL
    args.out.mkdir(parents=True, exist_ok=True)
    scene = hdpe_melt(32, 1.0)
    base = KernelBDModel(scene.fluid, n_neighbors=32)
    rc, kT = base.rc, scene.fluid.kT
    lateral, melt = 4.0 * rc, settings["melt_rc"] * rc
    n_particles = int(round(scene.fluid.reference_number_density * lateral**2 * melt))
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    bulk_estimate = critical_timestep(base, probe).value_in_unit(unit.picosecond)
    started = time.perf_counter()
    rows = []
    for stiffness, affinity in settings["walls"]:
        if stiffness is None:
            model = base
            box = np.array([lateral, lateral, melt])
            positions = initial_positions(n_particles, box)
        else:
            wall = FlatWall(affinity=affinity, half_thickness=0.5 * rc * unit.nanometer,
                            stiffness=stiffness * kT / rc**2 * unit.kilojoule_per_mole / unit.nanometer**2)
            model = KernelBDModel(scene.fluid, n_neighbors=32, wall=wall)
            box = np.array([lateral, lateral, melt + 2.0 * wall.h])
            positions = initial_positions(n_particles, [lateral, lateral, melt]) + np.array([0.0, 0.0, wall.h])
        estimate = critical_timestep(model, probe).value_in_unit(unit.picosecond)
        # Bracket in ps: half the estimate with the wall, and twice the bulk estimate (the
        # bulk melt blows up at 1.1-1.2 x its estimate, docs/critical_timestep): a wall
        # cannot make the melt more stable than the bulk.
        low, high = 0.5 * estimate, 2.0 * bulk_estimate
        if unstable(model, scene, low, positions, box, settings["n_steps"]):
            raise SystemExit(f"half the estimate already blows up for k_w = {stiffness}, affinity {affinity}")
        if not unstable(model, scene, high, positions, box, settings["n_steps"]):
            raise SystemExit(f"twice the bulk estimate is stable for k_w = {stiffness}, affinity {affinity}")
        for _ in range(settings["iterations"]):
            middle = 0.5 * (low + high)
            if unstable(model, scene, middle, positions, box, settings["n_steps"]):
                high = middle
            else:
                low = middle
        rows.append({"stiffness_kT_per_rc2": "none" if stiffness is None else stiffness, "affinity": affinity, "estimate_ps": estimate,
                     "stable_ps": low, "unstable_ps": high, "measured_over_estimate": 0.5 * (low + high) / estimate,
                     "measured_over_bulk_estimate": 0.5 * (low + high) / bulk_estimate})
    write_csv(args.out / "stability.csv", rows)
    lines = [
        "# Critical Euler step with a wall: estimate against measured onset",
        "",
        f"Made by `python examples/wall_critical_timestep.py {' '.join(argv)}` ({time.perf_counter() - started:.0f} s, 1 thread) on {describe_machine()}.",
        "",
        f"HDPE (Table 1, Nm = 32, kt_r = 1/32), Nc = 32, {n_particles} unbonded particles in a melt slab of {melt:.2f} nm "
        f"between the wall's faces (solid |z| < rc/2), lateral {lateral:.2f} nm, NVT, lattice start, the guard over "
        f"{settings['n_steps']} steps, {settings['iterations']} bisections between 0.5 x the estimate and 2 x the bulk estimate "
        f"({bulk_estimate:.4g} ps); the first row has no wall "
        f"(a periodic box of the melt slab's size).",
        "",
        "| k_w [kT/rc^2] | affinity | estimate [ps] | stable [ps] | unstable [ps] | measured / estimate | measured / bulk estimate |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['stiffness_kT_per_rc2']} | {r['affinity']:g} | {r['estimate_ps']:.4g} | {r['stable_ps']:.4g} | "
                     f"{r['unstable_ps']:.4g} | {r['measured_over_estimate']:.3f} | {r['measured_over_bulk_estimate']:.3f} |")
    (args.out / "stability.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return rows


if __name__ == "__main__":
    main()
