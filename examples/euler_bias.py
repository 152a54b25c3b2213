"""Euler's and Leimkuhler-Matthews' bias below the onset: predicted (``bias``) against measured.

For each case and fraction f of the linear-stability estimate, one NVT run
from a lattice; the energy per particle and the mean and variance of the
kernel density over the run's second half are compared with the RPA mode sum
of ``openmm_kernelbd.stability.bias.sampling_bias`` (same N, same box).

    nice -n 19 python examples/euler_bias.py --out docs/critical_timestep   # committed results (bias.md)
    python examples/euler_bias.py --quick --out /tmp/euler_bias             # smoke run
"""

from __future__ import annotations

import csv
import time
import warnings

import numpy as np
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.stability.bias import sampling_bias
from openmm_kernelbd.density import kernel_densities
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.workflows.scan import process_pool, run_scan
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import TimestepWarning, critical_timestep
from openmm_kernelbd.scripting import arguments_text, script_parser

FRACTIONS = [0.05, 0.3, 0.6, 0.8, 0.9]
#: (Nm, kt_rm, Nc, integrators)
CASES = [(32, 1.0, 64, ("euler", "leimkuhler-matthews")), (16, 10.0, 64, ("euler",)), (128, 1.0, 256, ("euler",))]
N_PARTICLES = {64: 1000, 256: 1100}
#: Fractions of the estimate in the predicted cost table.
COST_FRACTIONS = [0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9]


def measure_point(point: dict) -> dict:
    scene = hdpe_melt(point["nm"], point["kt_rm"])
    model = KernelBDModel(scene.fluid, n_neighbors=point["nc"])
    estimate = critical_timestep(model, BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction))
    dynamics = BrownianDynamics(timestep=point["fraction"] * estimate, friction=scene.friction, integrator=point["integrator"])
    n = point["n_particles"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimestepWarning)
        simulation = model.create_simulation(n, dynamics, platform_properties={"Threads": "1"})
    started = time.perf_counter()
    simulation.step(point["steps"] // 2)
    energy, mean, variance = [], [], []
    for _ in range(point["steps"] // 2 // point["every"]):
        simulation.step(point["every"])
        state = simulation.context.getState(getPositions=True, getEnergy=True)
        x = state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(unit.nanometer))
        densities = kernel_densities(x, box, model.kernel, model.rc, model.cw)
        energy.append(state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole) / n / model.fluid.kT)
        mean.append(densities.mean())
        variance.append(densities.var())
    predicted = sampling_bias(model, dynamics, n)
    blocks = np.array_split(np.array(energy), 8)  # block averages for an error bar
    return {"energy_kT": float(np.mean(energy)), "energy_err": float(np.std([b.mean() for b in blocks]) / np.sqrt(len(blocks))),
            "variance": float(np.mean(variance)), "variance_err": float(np.std([b.mean() for b in np.array_split(np.array(variance), 8)]) / np.sqrt(8)),
            "mean_density": float(np.mean(mean)),
            "predicted_energy_kT": predicted.energy_kT, "predicted_energy_exact_kT": predicted.energy_kT_exact,
            "predicted_variance": predicted.density_variance, "predicted_variance_exact": predicted.density_variance_exact,
            "kt_r": scene.fluid.reduced_compressibility, "wall_s": time.perf_counter() - started}


def main(argv=None) -> None:
    parser = script_parser(__doc__, out="docs/critical_timestep", quick="one case, two fractions, 400 steps")
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args(argv)
    argv_text = arguments_text(argv)
    cases, fractions = CASES, FRACTIONS
    if args.quick:
        cases, fractions, args.steps = [(32, 1.0, 64, ("euler",))], [0.2, 0.8], 400
    points = [{"nm": nm, "kt_rm": kt, "nc": nc, "integrator": integrator, "fraction": f, "steps": args.steps, "every": 20,
               "n_particles": N_PARTICLES[nc]}
              for nm, kt, nc, integrators in cases for integrator in integrators for f in fractions]
    args.out.mkdir(parents=True, exist_ok=True)
    with process_pool(max_workers=1) as executor:
        records = run_scan(measure_point, points, args.out / "bias_scan.jsonl", executor=executor)
    rows = [{**r["point"], **r["result"]} for r in records if "result" in r]
    with open(args.out / "bias.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = ["# Sampling bias below the onset: RPA prediction against runs", "",
             f"Command: `nice -n 19 python examples/euler_bias.py {argv_text}`  ",
             f"Machine: {describe_machine()}; platform CPU, numba backend, 1 thread. HDPE melt (Table 1), NVT from a lattice, "
             f"{args.steps} steps, averages over the second half (every 20 steps); errors are 8-block standard errors. "
             "Prediction: `openmm_kernelbd.stability.bias.sampling_bias` (same N and box).", "",
             "| Nm | kt_rm | Nc | N | scheme | dt / estimate | E/N [kT] measured | predicted | dt->0 predicted "
             "| Var n_i measured [nm^-6] | predicted | dt->0 predicted |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['nm']} | {r['kt_rm']:g} | {r['nc']:g} | {r['n_particles']} | {r['integrator']} | {r['fraction']:g} "
                     f"| {r['energy_kT']:.4f} +- {r['energy_err']:.4f} | {r['predicted_energy_kT']:.4f} | {r['predicted_energy_exact_kT']:.4f} "
                     f"| {r['variance']:.4g} +- {r['variance_err']:.2g} | {r['predicted_variance']:.4g} | {r['predicted_variance_exact']:.4g} |")
    lines += ["", "## What each step costs (prediction, Euler; Leimkuhler-Matthews is unbiased to this order)", "",
              "Relative error of the energy per particle and of the kernel-density variance, "
              "`sampling_bias(model, dynamics, N).energy_error` and `.variance_error`, against dt / estimate.", "",
              "| Nm | kt_rm | kt_r | Nc | N | " + " | ".join(f"{f:g}" for f in COST_FRACTIONS) + " |",
              "|---|---|---|---|---|" + "---|" * len(COST_FRACTIONS)]
    for nm, kt, nc, _ in cases:
        scene = hdpe_melt(nm, kt)
        model = KernelBDModel(scene.fluid, n_neighbors=nc)
        estimate = critical_timestep(model, BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction))
        cells = []
        for f in COST_FRACTIONS:
            b = sampling_bias(model, BrownianDynamics(timestep=f * estimate, friction=scene.friction), N_PARTICLES[nc])
            cells.append(f"{100 * b.energy_error:.3g} % / {100 * b.variance_error:.3g} %")
        lines.append(f"| {nm} | {kt:g} | {scene.fluid.reduced_compressibility:.3g} | {nc} | {N_PARTICLES[nc]} | " + " | ".join(cells) + " |")
    (args.out / "bias.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
