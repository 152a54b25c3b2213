"""On paper: the HDPE melt at 10^8 particles in LAMMPS, domain-decomposed over P MPI ranks.

For Nc = 64, 128, 256 (Table 1 melt, Nm = 32, n = nr = 1.029 nm^-3, dt = 0.1
dt_crit, the neighbour skin ``write_lammps`` writes) and a number
of particles per rank, it works out

* the kernel range rc and the ghost cutoff g = rc + skin LAMMPS communicates;
* the sub-domain edge l = (N_rank / n)^(1/3) and the halo (ghost) volume per
  rank, (l + 2g)^3 - l^3, as a multiple of the rank's own volume;
* the ghost atoms per rank (the full shell of width g around its sub-domain)
  and the bytes each rank moves per step: eam/alloy with ``newton on`` does
  four exchanges every step, ghost positions received (3 doubles), ghost
  densities sent back to their owners (1 double), F'(rho) received (1 double)
  and ghost forces sent back (3 doubles): 64 bytes per ghost atom, sent plus
  received (neighbour-list rebuilds add atom migration, a small fraction);
* the memory per rank from LAMMPS's own ``Per MPI rank memory allocation`` at
  N = 128 000 on one rank (docs/lammps/scaling.csv, which holds its own and its
  ghosts' arrays), scaled by (local + ghost atoms) / 128 000 + ghosts there.

It writes projection.md to --out. Nothing here is a measurement except the
memory per atom it reads from scaling.csv.

    python benchmarks/lammps_projection.py --out docs/lammps
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import openmm.unit as u

from openmm_kernelbd import BrownianDynamics, KernelBDModel

from openmm_kernelbd.export import lammps
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import command_line, script_parser

TOTAL = 10**8
BYTES_PER_GHOST_PER_STEP = 8 * (3 + 1 + 1 + 3)  # x forward, rho reverse, fp forward, f reverse


def measured_memory(scaling_csv: Path) -> tuple[float, int, float]:
    """(MB per rank, particles, ghosts) of the largest one-rank LAMMPS run in scaling.csv."""
    rows = [r for r in csv.DictReader(open(scaling_csv)) if r["code"] == "lammps" and r["workers"] == "1"]
    row = max(rows, key=lambda r: int(r["N"]))
    return float(row["lammps_mb_per_rank"]), int(row["N"]), float(row["lammps_ghosts_per_rank"])


def main(argv=None) -> int:
    parser = script_parser(__doc__, out="docs/lammps", quick=None)
    parser.add_argument("--per-rank", type=int, nargs="+", default=[10**5, 10**6])
    args = parser.parse_args(argv)
    mb, n_measured, ghosts_measured = measured_memory(args.out / "scaling.csv")
    bytes_per_atom = mb * 1e6 / (n_measured + ghosts_measured)
    scene = hdpe_melt(32, 1.0)
    n = scene.fluid.reference_number_density
    command = command_line(__file__, argv)
    lines = [
        "# Projection to 10^8 particles (on paper)",
        "",
        f"Made by `{command.strip()}`. Table 1 HDPE melt (Nm = 32, kt_rm = 1), n = {n:.4f} nm^-3, "
        f"10^8 particles fill a cube of edge {(TOTAL / n) ** (1 / 3):.1f} nm. Memory per atom (local or ghost) "
        f"from LAMMPS's own report at N = {n_measured} on 1 rank (scaling.csv): {mb:.1f} MB for "
        f"{n_measured} atoms + {ghosts_measured:.0f} ghosts = {bytes_per_atom:.0f} bytes per atom at Nc = 128 "
        "(the neighbour list, about Nc/2 (1 + skin/rc)^3 ints per atom, is most of it).",
        "",
        "| Nc | rc nm | skin nm | ghost cutoff g nm | particles per rank | ranks for 10^8 | sub-domain edge l nm | halo volume / own volume | ghost atoms per rank | MB moved per rank per step | memory per rank GB (Nc = 128 rate) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for nc in (64, 128, 256):
        model = KernelBDModel(scene.fluid, n_neighbors=nc)
        probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
        dt = 0.1 * critical_timestep(model, probe).value_in_unit(u.picosecond)
        dynamics = BrownianDynamics(timestep=dt * u.picosecond, friction=scene.friction)
        skin = lammps.SKIN_ANGSTROM / lammps.ANGSTROM_PER_NM
        g = model.rc + skin
        for per_rank in args.per_rank:
            ranks = math.ceil(TOTAL / per_rank)
            edge = (per_rank / n) ** (1 / 3)
            halo = (edge + 2 * g) ** 3 - edge**3
            ghosts = n * halo
            sent = BYTES_PER_GHOST_PER_STEP * ghosts / 1e6
            memory = bytes_per_atom * (per_rank + ghosts) / 1e9
            lines.append(
                f"| {nc} | {model.rc:.3f} | {skin:.3f} | {g:.3f} | {per_rank:.0e} | {ranks} | {edge:.1f} | "
                f"{halo / edge**3:.2f} | {ghosts:.3g} | {sent:.2f} | {memory:.2f} |"
            )
    lines.append("")
    (args.out / "projection.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
