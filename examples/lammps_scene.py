"""The default scene (Table 1 HDPE melt, NPT at 1 atm) run by LAMMPS and by OpenMM: the same density and D.

``kernelbd run``'s scene (Nm = 32, kt_rm = 1, Nc = 128, 450 K, 1 atm,
dt = 0.1 of the linear-stability estimate) is built once; ``write_lammps``
turns its starting Simulation into LAMMPS input, LAMMPS runs it with
``fix brownian`` and ``fix press/berendsen`` (MPI ranks as asked), and
``measure.measure_run`` runs the same Simulation in OpenMM (MonteCarloBarostat).
Both are measured the same way (``analysis.equilibrium_density`` on N/V after
the equilibration cut, ``analysis.self_diffusion`` on the unwrapped frames)
and compared: n_sim/n_eos and D_sim/D_Einstein, and the LAMMPS-OpenMM
difference in units of its standard error. The Berendsen barostat is not an
ensemble barostat (it damps the volume fluctuations), so the compressibility
is not compared.

    python examples/lammps_scene.py --out docs/lammps            # the committed numbers
    python examples/lammps_scene.py --quick --out /tmp/lammps     # a smoke run (seconds)
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import mdtraj
import numpy as np
import openmm.unit as u

from openmm_kernelbd import BrownianDynamics, KernelBDModel, analysis, units

from openmm_kernelbd.export import lammps
from openmm_kernelbd.workflows.measure import measure_run
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import command_line, script_parser

FIELDS = ("code", "ranks", "n_ratio", "n_ratio_err", "d_ratio", "d_ratio_err", "wall_s")


def lammps_measurement(folder: Path, model, dynamics, n_particles: int, steps: int, thermo: int, frames: int, seed: int, ranks: int):
    start = time.perf_counter()
    output = lammps.run_lammps(folder, steps, seed, ranks=ranks)
    wall = time.perf_counter() - start
    thermo_table = lammps.read_thermo(output)
    keep = thermo_table["step"] > 0
    volume_nm3 = thermo_table["volume_a3"][keep] / lammps.ANGSTROM_PER_NM**3
    density = analysis.equilibrium_density(n_particles / volume_nm3)
    topology = mdtraj.Topology.from_openmm(model.create_topology(n_particles, volume_nm3[0] ** (1 / 3) * u.nanometer))
    trajectory = mdtraj.load_lammpstrj(str(folder / lammps.TRAJECTORY), top=topology)
    diffusion = analysis.self_diffusion(trajectory, frames * dynamics.dt)
    return density, diffusion, wall, len(volume_nm3), trajectory.n_frames


def main(argv=None) -> int:
    parser = script_parser(__doc__, out="docs/lammps", quick="500 particles, Nc = 32, 1200 steps, 2 ranks (seconds)")
    parser.add_argument("--particles", type=int, default=2000)
    parser.add_argument("--nc", type=float, default=128)
    parser.add_argument("--steps", type=int, default=30000)
    parser.add_argument("--thermo", type=int, default=50, help="steps between volume samples (both codes)")
    parser.add_argument("--frames", type=int, default=100, help="steps between trajectory frames (both codes)")
    parser.add_argument("--ranks", type=int, nargs="+", default=[1, 2], help="LAMMPS MPI ranks, one run each")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.quick:
        args.particles, args.nc, args.steps, args.thermo, args.frames, args.ranks = 500, 32, 1200, 10, 20, [2]
    command = command_line(__file__, argv)
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=args.nc)
    pressure = 1.0 * u.atmosphere
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction, pressure=pressure)
    dt = 0.1 * critical_timestep(model, probe).value_in_unit(u.picosecond)
    dynamics = BrownianDynamics(timestep=dt * u.picosecond, friction=scene.friction, pressure=pressure)
    n_eos = model.fluid.equilibrium_number_density(units.pressure(pressure))
    d_einstein = analysis.einstein_diffusion(model.fluid.kelvin, dynamics.zeta)
    args.out.mkdir(parents=True, exist_ok=True)

    simulation = model.create_simulation(args.particles, dynamics, seed=args.seed, platform="CPU", platform_properties={"Threads": "1"})
    rows = []
    for ranks in args.ranks:
        folder = args.out / "runs" / f"lammps_{ranks}rank"
        written = lammps.write_lammps(simulation, model, dynamics, folder, frame_interval=args.frames, thermo_interval=args.thermo)
        density, diffusion, wall, samples, frames = lammps_measurement(
            folder, model, dynamics, args.particles, args.steps, args.thermo, args.frames, args.seed, ranks
        )
        for name in (lammps.TRAJECTORY, lammps.DATA, lammps.TABLE):
            (folder / name).unlink()  # large and re-made by the command; in.kernelbd stays as the record
        rows.append({"code": "LAMMPS", "ranks": ranks, "density": density, "diffusion": diffusion, "wall_s": wall})
        print(f"LAMMPS {ranks} rank(s): n/n_eos {density.ratio_to(n_eos)}, D/D_E {diffusion.ratio_to(d_einstein)}, {wall:.0f} s")
    start = time.perf_counter()
    measured = measure_run(model, dynamics, args.particles, args.steps, args.out / "runs" / "openmm", report_interval=args.thermo,
                           frame_interval=args.frames, seed=args.seed, simulation=simulation, progress=not args.no_progress, plot=False)  # fmt: skip
    (args.out / "runs" / "openmm" / "trajectory.dcd").unlink()
    rows.append({"code": "OpenMM (numba, CPU)", "ranks": 1, "density": measured.density, "diffusion": measured.diffusion,
                 "wall_s": time.perf_counter() - start})  # fmt: skip
    print(f"OpenMM: n/n_eos {measured.density_ratio}, D/D_E {measured.diffusion_ratio}")

    table = []
    for row in rows:
        n, d = row["density"].ratio_to(n_eos), row["diffusion"].ratio_to(d_einstein)
        table.append({"code": row["code"], "ranks": row["ranks"], "n_ratio": n.value, "n_ratio_err": n.error,
                      "d_ratio": d.value, "d_ratio_err": d.error, "wall_s": row["wall_s"]})  # fmt: skip
    with open(args.out / "results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(table)
    reference = table[-1]

    def z(row, key):
        return (row[key] - reference[key]) / math.hypot(row[key + "_err"], reference[key + "_err"])

    lines = [
        "# The default scene in LAMMPS and in OpenMM",
        "",
        f"Made by `{command.strip()}`" + (" (quick smoke run, not a measurement)." if args.quick else "."),
        f"Machine: {describe_machine()}; LAMMPS from PyPI `lammps[mpi]==2025.7.22.4.0`.",
        "",
        f"Scene: Table 1 HDPE melt, Nm = 32, kt_rm = 1, Nc = {args.nc:g} (rc = {model.rc:.4g} nm), 450 K, NPT at 1 atm, "
        f"N = {args.particles}, dt = {dt:.4g} ps (0.1 of the estimated dt_crit), {args.steps} steps from the same lattice start; "
        f"volume every {args.thermo} steps, frames every {args.frames}. OpenMM: BrownianIntegrator, MonteCarloBarostat "
        "(every 25 steps), numba backend on the CPU platform, 1 thread. LAMMPS: `write_lammps` input, `fix brownian` "
        f"(Gaussian noise), `fix press/berendsen` (relaxation {lammps.PRESSURE_DAMPING_STEPS} steps, modulus = EoS bulk modulus) "
        "on the true pressure (`fix temp/rescale` makes the kinetic part N kT/V). Both measured with "
        "`analysis.equilibrium_density` (N/V after the equilibration cut, block error) and `analysis.self_diffusion`.",
        "",
        f"n_eos = {n_eos:.6g} nm^-3, D_Einstein = {d_einstein:.4g} nm^2/ps.",
        "",
        "| code | MPI ranks | n_sim/n_eos | D_sim/D_Einstein | (LAMMPS - OpenMM)/sigma, n | (LAMMPS - OpenMM)/sigma, D | wall s |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in table:
        z_n = "-" if row is reference else f"{z(row, 'n_ratio'):+.2f}"
        z_d = "-" if row is reference else f"{z(row, 'd_ratio'):+.2f}"
        lines.append(
            f"| {row['code']} | {row['ranks']} | {row['n_ratio']:.5f} ± {row['n_ratio_err']:.5f} | "
            f"{row['d_ratio']:.4f} ± {row['d_ratio_err']:.4f} | {z_n} | {z_d} | {row['wall_s']:.0f} |"
        )
    lines += ["", f"Table interpolation: largest interior error of w' {written['errors']['max_dw']:.2g} nm^-4 "
              f"(steepest |w'| {written['errors']['max_abs_dw']:.3g}), of F' {written['errors']['max_dF']:.2g} kJ/mol nm^3.", ""]  # fmt: skip
    (args.out / "results.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
