"""LAMMPS (write_lammps input, 1 and 2 MPI ranks) against the numba backend: energy, forces and the error bound.

The configuration of tests/test_lammps.py: the Table 1 melt (Nm = 32, kt_rm = 1),
N = 500, Nc = 32, a random start (close pairs included), Cw = 1.07 set live in
the Context. The numba backend's energy and forces come from OpenMM's Reference
platform; LAMMPS's from ``lmp -in in.kernelbd -var steps 0``. Writes agreement.md.

    python benchmarks/lammps_agreement.py --out docs/lammps
"""

from __future__ import annotations

import sys
import tempfile

import numpy as np
import openmm.unit as u

from openmm_kernelbd import BrownianDynamics, KernelBDModel

from openmm_kernelbd.export import lammps
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.scripting import command_line, script_parser


def main(argv=None) -> int:
    parser = script_parser(__doc__, out="docs/lammps", quick=None)
    args = parser.parse_args(argv)
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=32)
    dynamics = BrownianDynamics(timestep=10 * u.picosecond, friction=scene.friction)
    simulation = model.create_simulation(500, dynamics, platform="Reference", backend="numba", positions="random", seed=3)
    simulation.context.setParameter("Cw", 1.07)
    state = simulation.context.getState(getEnergy=True, getForces=True, getPositions=True)
    energy = state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole)
    forces = state.getForces(asNumpy=True).value_in_unit(u.kilojoule_per_mole / u.nanometer)
    positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
    command = command_line(__file__, argv)
    lines = [
        "# LAMMPS against the numba backend on the write_lammps input",
        "",
        f"Made by `{command.strip()}`. Machine: {describe_machine()}; LAMMPS from PyPI `lammps[mpi]==2025.7.22.4.0`.",
        "",
        "Table 1 melt (Nm = 32, kt_rm = 1), N = 500, Nc = 32, random start (seed 3), Cw = 1.07 set in the Context; "
        f"numba backend on OpenMM's Reference platform: E = {energy!r} kJ/mol, largest |F| = {np.abs(forces).max():.6g} kJ/mol/nm.",
        "",
        "| MPI ranks | E LAMMPS [kJ/mol] | relative energy difference | max force difference / largest force | error bound / largest force | max over particles of difference / bound |",
        "|---|---|---|---|---|---|",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        written = lammps.write_lammps(simulation, model, dynamics, tmp)
        bound = lammps.force_error_bound(model, positions, box, written["errors"], cw=1.07)
        for ranks in (1, 2):
            e, f = lammps.read_energy_forces(tmp, lammps.run_lammps(tmp, steps=0, ranks=ranks))
            difference = np.abs(f - forces).max(axis=1)
            lines.append(
                f"| {ranks} | {e!r} | {abs(e - energy) / abs(energy):.2e} | {difference.max() / np.abs(forces).max():.2e} | "
                f"{bound.max() / np.abs(forces).max():.2e} | {(difference / bound).max():.2f} |"
            )
    lines.append("")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "agreement.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
