"""The NVT pressure route's finite difference on each backend, against the double-precision virial (docs/precision.md).

``pressure.pressure_by_volume_scaling`` takes the pressure from the Context's energy
at volumes scaled by 1 +- ``workflows.measure.PRESSURE_RELATIVE_STEP``. A backend whose
energy is rounded (the CustomGBForce on the CPU platform, single precision; the
numba-mixed backend, float32 pairs) adds that rounding over the step to the pressure.
For uniform random configurations of the Table 1 melt this prints the relative
difference between that pressure and ``pressure.pressure_tensor``'s (double
precision, from positions) on the CPU platform, one thread.

    python benchmarks/pressure_rounding.py --out docs/benchmarks/mixed_pass
    python benchmarks/pressure_rounding.py --quick --out /tmp/pressure_rounding      # smoke run (tests)

Writes ``pressure_rounding.md`` to ``--out``.
"""

from __future__ import annotations

import datetime
import sys
from pathlib import Path

import numpy as np
import openmm
import openmm.unit as u

from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.pressure import pressure_by_volume_scaling, pressure_tensor
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.scripting import script_parser
from openmm_kernelbd.workflows.measure import PRESSURE_RELATIVE_STEP

REPOSITORY = Path(__file__).resolve().parents[1]
BACKENDS = ("numba", "numba-mixed", "customgb")


def differences(n_particles, nc, configurations):
    """Per backend: (P_scaling - P_virial)/P_virial on each configuration."""
    model = KernelBDModel(hdpe_melt(32, 1.0).fluid, n_neighbors=nc)
    edge = model.box_length_for(n_particles).value_in_unit(u.nanometer)
    result = {}
    for backend in BACKENDS:
        system = model.create_system(n_particles, edge * u.nanometer, backend=backend, threads=None if backend == "customgb" else 1)
        properties = {"Threads": "1"} if backend == "customgb" else {}
        context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName("CPU"), properties)
        values = []
        for seed in range(configurations):
            positions = np.random.default_rng(seed).uniform(0.0, edge, (n_particles, 3))
            context.setPositions(positions * u.nanometer)
            by_scaling = pressure_by_volume_scaling(context, model, PRESSURE_RELATIVE_STEP)
            by_virial = np.trace(pressure_tensor(system.kernelbd_build, positions, np.full(3, edge), model.cw)) / 3.0
            values.append((by_scaling - by_virial) / by_virial)
        result[backend] = np.array(values)
    return result


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=REPOSITORY / "docs" / "benchmarks" / "mixed_pass", quick="N = 600, Nc = 32, 2 configurations")
    parser.add_argument("--particles", type=int, default=2000)
    parser.add_argument("--nc", type=int, default=128)
    parser.add_argument("--configurations", type=int, default=10)
    args = parser.parse_args(argv)
    if args.quick:
        args.particles, args.nc, args.configurations = 600, 32, 2
    command = "python benchmarks/pressure_rounding.py " + " ".join(argv if argv is not None else sys.argv[1:])
    result = differences(args.particles, args.nc, args.configurations)
    lines = [
        "# The volume-scaling pressure on each backend against the double-precision virial",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        f"Machine: {describe_machine()}. CPU platform, one thread.",
        "",
        f"N = {args.particles}, Nc = {args.nc}, {args.configurations} uniform random configurations at the reference density"
        f" (seeds 0 to {args.configurations - 1}); relative volume step {PRESSURE_RELATIVE_STEP:g} (`workflows.measure`);"
        " (P by volume scaling - P from `pressure_tensor`)/P from `pressure_tensor`.",
        "",
        "| backend | mean | standard deviation | smallest | largest |",
        "|---|---|---|---|---|",
        *[f"| {name} | {v.mean():.2e} | {v.std(ddof=1) if len(v) > 1 else 0.0:.2e} | {v.min():.2e} | {v.max():.2e} |" for name, v in result.items()],
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "pressure_rounding.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
