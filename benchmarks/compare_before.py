"""How far this tree's numba EoS force call is from an earlier commit's, on the benchmark configurations.

For each N (Table 1 HDPE melt, Nc = 128, the random configuration of
``bench_pair_pass.scene``) the call of this tree and the one of ``--before``
(loaded from git as in bench_pair_pass.py) evaluate the same positions; the
script writes the relative energy difference and the largest force and virial
differences over the largest element. A change that only reorders or fuses
floating-point operations moves them by a few 1e-16 to 1e-15.

    python benchmarks/compare_before.py --before 1d52f71 --out docs/benchmarks/fma/agreement.md
"""

from __future__ import annotations

import datetime
import sys
from pathlib import Path

import numpy as np

from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scripting import command_line, script_parser

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pair_pass import load_before, scene  # noqa: E402


def main(argv=None) -> int:
    parser = script_parser(__doc__, out_required=True, quick="N = 600, Nc = 32")
    parser.add_argument("--before", required=True, help="a git commit (its cell_pass.py and numba_eos.py)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--nc", type=int, default=128)
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.nc = [600], 32
    before = load_before(args.before)
    lines = [
        f"# The numba EoS force call: this tree against {args.before}",
        "",
        f"Made by `{command_line(__file__, argv).strip()}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        "",
        f"Machine: {describe_machine()}.",
        "",
        "| N / Nc | energy, relative difference | max force difference / max force | max virial difference / max element |",
        "|---|---|---|---|",
    ]
    for n in args.sizes:
        model, positions, box = scene(n, args.nc)
        old = before(model.fluid, model.kernel, model.rc, threads=1)
        new = KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=1)
        e_old, f_old = old.energy_and_forces(positions, box, model.cw)
        e_new, f_new = new.energy_and_forces(positions, box, model.cw)
        lines.append(
            f"| {n} / {args.nc} | {abs(e_new - e_old) / abs(e_old):.1e} | {np.abs(f_new - f_old).max() / np.abs(f_old).max():.1e} | "
            f"{np.abs(new.last_virial - old.last_virial).max() / np.abs(old.last_virial).max():.1e} |"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
