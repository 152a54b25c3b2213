"""Is a square-gradient run reproducible at a fixed thread count (issue 23)?

The point of docs/critical_timestep/far.md whose guard outcome changed on a rerun: the
Table 1 melt (Nm = 32, kt_rm = 1), Nc = 64, SG 0.1 kappa*, Euler, NVT, from a lattice,
1000 particles, at 1.2734 x the linear-stability estimate. Three checks:

1. the SG force (numba) on one random configuration, called twice on 1 thread and once
   on 2: the largest difference of energy and forces;
2. ``--steps`` steps of that run (seed 1, with the guard as it is now), twice on
   1 thread and once on 2: are the final positions bit for bit equal, and does the guard
   fire at the same step?

Writes sg_determinism.md and .json to --out.

    nice -n 19 python benchmarks/sg_determinism.py --out docs/pressure_curvature
    python benchmarks/sg_determinism.py --quick --out /tmp/sg
"""

from __future__ import annotations

import json
import os
import sys
import warnings

import numba
import numpy as np
import openmm.unit as unit

from openmm_kernelbd.scripting import script_parser
from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.forces.square_gradient import SquareGradientComputation
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.running.runner import run
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import TimestepWarning, critical_timestep
from openmm_kernelbd.stability.guard import SimulationBlowUp, StabilityGuard

FRACTION, SG, NC, N = 1.2734375, 0.1, 64, 1000


def build():
    scene = hdpe_melt(32, 1.0)
    fluid = scene.fluid
    plain = KernelBDModel(fluid, n_neighbors=NC)
    kappa_star = plain.rc**2 / (fluid.eos.reference_compressibility(fluid.kelvin) * fluid.reference_number_density**2)
    model = KernelBDModel(fluid, n_neighbors=NC, square_gradient=SG * kappa_star * unit.kilojoule_per_mole * unit.nanometer**5)
    estimate = critical_timestep(model, BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction))
    return model, BrownianDynamics(timestep=FRACTION * estimate, friction=scene.friction)


def force_check(model, n):
    box = model.box_length_for(n, None).value_in_unit(unit.nanometer)
    positions = np.random.default_rng(3).uniform(0, box, (n, 3))
    kappa = model.square_gradient.value_in_unit(unit.kilojoule_per_mole * unit.nanometer**5)
    calls = []
    for threads in (1, 1, min(2, numba.config.NUMBA_NUM_THREADS)):
        calls.append(SquareGradientComputation(model.kernel, model.rc, kappa, threads).energy_and_forces(positions, np.full(3, box), 1.0))
    return {"threads": [1, 1, min(2, numba.config.NUMBA_NUM_THREADS)],
            "energy_kj_mol": [c[0] for c in calls],
            "max_force_difference_repeat": float(np.max(np.abs(calls[0][1] - calls[1][1]))),
            "max_force_difference_threads": float(np.max(np.abs(calls[0][1] - calls[2][1]))),
            "energy_difference_threads": calls[0][0] - calls[2][0]}


def trajectory(model, dynamics, n, steps, threads):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimestepWarning)
        simulation = model.create_simulation(n, dynamics, seed=1, platform_properties={"Threads": str(threads)})
    fired = None
    try:
        run(simulation, steps, StabilityGuard(model, dynamics, interval=50), progress=False)
    except SimulationBlowUp as error:
        fired = {"step": simulation.currentStep, "cause": str(error)[:200]}
    positions = simulation.context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
    return positions, fired


def main(argv=None):
    parser = script_parser(__doc__, out_required=True, quick="300 particles, 50 steps")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--particles", type=int, default=N)
    args = parser.parse_args(argv)
    if args.quick:
        args.particles, args.steps = 300, 50
    args.out.mkdir(parents=True, exist_ok=True)
    model, dynamics = build()
    result = {"force": force_check(model, args.particles), "particles": args.particles, "steps": args.steps, "runs": []}
    positions = []
    for threads in (1, 1, min(2, numba.config.NUMBA_NUM_THREADS)):
        x, fired = trajectory(model, dynamics, args.particles, args.steps, threads)
        positions.append(x)
        result["runs"].append({"threads": threads, "guard": fired})
    result["identical_repeat"] = bool(np.array_equal(positions[0], positions[1]))
    result["identical_threads"] = bool(np.array_equal(positions[0], positions[2]))
    result["max_position_difference_threads_nm"] = float(np.max(np.abs(positions[0] - positions[2])))
    result["machine"], result["loadavg"] = describe_machine(), list(os.getloadavg())
    result["command"] = "python benchmarks/sg_determinism.py " + " ".join(sys.argv[1:] if argv is None else argv)
    (args.out / "sg_determinism.json").write_text(json.dumps(result, indent=1))
    f = result["force"]
    lines = ["# Square-gradient determinism at a fixed thread count (issue 23)", "",
             f"Command: `{result['command']}`  ", f"Machine: {result['machine']}; shared (load {result['loadavg'][0]:.1f}).", "",
             f"Point: Table 1 melt (Nm 32, kt_rm 1), Nc {NC}, SG {SG} kappa*, Euler NVT, N {args.particles}, {FRACTION} x the estimate, seed 1.", "",
             f"- SG force on one random configuration: repeat on 1 thread differs by {f['max_force_difference_repeat']:.3g} kJ/mol/nm at most; "
             f"1 against {f['threads'][2]} threads by {f['max_force_difference_threads']:.3g} (energy {f['energy_difference_threads']:.3g} kJ/mol).",
             f"- {args.steps} steps with the guard: final positions identical on a repeat (1 thread): {result['identical_repeat']}; "
             f"1 against {f['threads'][2]} threads: {result['identical_threads']} (largest difference {result['max_position_difference_threads_nm']:.3g} nm).",
             "- guard outcome per run: " + "; ".join(f"{r['threads']} thread(s): " + ("silent" if r["guard"] is None else f"fired at step {r['guard']['step']}")
                                                   for r in result["runs"])]
    (args.out / "sg_determinism.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
