"""NPT with the MonteCarloBarostat on the numba and numba-mixed backends: density and volume fluctuations (docs/precision.md).

The barostat accepts volume moves on energy differences, which numba-mixed rounds
(float32 pairs). For the Table 1 melt at 1 atm this runs each backend from the
same start with the same seeds, one thread on the CPU platform. It reports the
equilibrium density (equilibration cut, block error) and the compressibility from
the volume fluctuations, both against the EoS, per seed and pooled over seeds
(mean and standard error of the seeds' values).

    NUMBA_NUM_THREADS=1 python benchmarks/npt_backends.py --out docs/benchmarks/mixed_pass
    python benchmarks/npt_backends.py --quick --out /tmp/npt_backends      # smoke run (tests)

Writes ``npt_backends.md`` to ``--out``.
"""

from __future__ import annotations

import datetime
import sys
import time
from pathlib import Path

import numpy as np
import openmm.unit as u

from openmm_kernelbd import BrownianDynamics, KernelBDModel, analysis, critical_timestep, units
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.scripting import script_parser

REPOSITORY = Path(__file__).resolve().parents[1]
BACKENDS = ("numba", "numba-mixed")


def one_run(backend, n_particles, nc, steps, seed, sample_interval=25):
    """(density / n_EoS, its error, kappa / kappa_EoS, its error, CPU s) of one NPT run."""
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction, pressure=1 * u.atmosphere)
    dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe), friction=scene.friction,
                                pressure=1 * u.atmosphere)  # fmt: skip
    simulation = model.create_simulation(n_particles, dynamics, backend=backend, platform="CPU",
                                         platform_properties={"Threads": "1"}, seed=seed)  # fmt: skip
    clock = time.process_time()
    volumes = []
    for _ in range(steps // sample_interval):
        simulation.step(sample_interval)
        volumes.append(simulation.context.getState().getPeriodicBoxVolume().value_in_unit(u.nanometer**3))
    volumes = np.asarray(volumes)
    start = analysis.detect_equilibration(volumes)
    density = analysis.equilibrium_density(n_particles / volumes, equilibration_start=start)
    n_eos = model.fluid.equilibrium_number_density(units.pressure(1 * u.atmosphere, "pressure"))  # nm^-3
    kappa_eos = 1.0 / float(model.fluid.inverse_compressibility(density.value))
    kappa = analysis.compressibility_from_volume_fluctuations(volumes, model.fluid.kelvin, equilibration_start=start).ratio_to(kappa_eos)
    return density.value / n_eos, density.error / n_eos, kappa.value, kappa.error, time.process_time() - clock


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=REPOSITORY / "docs" / "benchmarks" / "mixed_pass", quick="N = 300, Nc = 32, 500 steps, one seed")
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--nc", type=int, default=64)
    parser.add_argument("--steps", type=int, default=40000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    args = parser.parse_args(argv)
    if args.quick:
        args.particles, args.nc, args.steps, args.seeds = 300, 32, 500, [1]
    command = "python benchmarks/npt_backends.py " + " ".join(argv if argv is not None else sys.argv[1:])
    rows = {backend: [one_run(backend, args.particles, args.nc, args.steps, seed) for seed in args.seeds] for backend in BACKENDS}
    lines = [
        "# NPT on the numba and numba-mixed backends: density and volume-fluctuation compressibility",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        f"Machine: {describe_machine()}. CPU platform, one thread.",
        "",
        f"Table 1 HDPE melt (Nm = 32, kt_rm = 1, 450 K), N = {args.particles}, Nc = {args.nc}, 1 atm, dt = 0.1 dt_crit,"
        f" MonteCarloBarostat every 25 steps, {args.steps} steps per run, the volume every 25 steps; seeds {args.seeds}"
        " (the same seeds on both backends). Density against the EoS's at 1 atm; compressibility against the EoS's at"
        " the run's density.",
        "",
        "| backend | seed | n / n_EoS | error | kappa / kappa_EoS | error | CPU s |",
        "|---|---|---|---|---|---|---|",
    ]
    for backend, results in rows.items():
        for seed, (n, dn, k, dk, cpu) in zip(args.seeds, results):
            lines.append(f"| {backend} | {seed} | {n:.5f} | {dn:.5f} | {k:.3f} | {dk:.3f} | {cpu:.1f} |")
    lines += ["", "Pooled over the seeds (mean, standard error of the mean of the seeds' values; one seed: its own error):", "",
              "| backend | n / n_EoS | error | kappa / kappa_EoS | error |", "|---|---|---|---|---|"]  # fmt: skip
    for backend, results in rows.items():
        values = np.array(results)
        if len(values) > 1:
            dn, dk = values[:, 0].std(ddof=1) / np.sqrt(len(values)), values[:, 2].std(ddof=1) / np.sqrt(len(values))
        else:
            dn, dk = values[0, 1], values[0, 3]
        lines.append(f"| {backend} | {values[:, 0].mean():.5f} | {dn:.5f} | {values[:, 2].mean():.3f} | {dk:.3f} |")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "npt_backends.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
