"""The CustomGBForce on a GPU platform: ns/day and particle-steps per second against N.

Runs the Table 1 HDPE melt (Nm = 32, kt_rm = 1, NVT at the EoS density,
dt = 0.1 of the estimated dt_crit) at each N on the chosen platform (CUDA by
default, OpenCL also works, PoCL included) and times steps after a warm-up.
Prints a markdown table and writes it to --out with the GPU's name.

    python benchmarks/bench_gpu.py --platform CUDA --out docs/benchmarks/gpu.md
    python benchmarks/bench_gpu.py --quick --platform OpenCL     # smoke run (tests)

CUDA needs OpenMM's CUDA plugin: `pip install "openmm[cuda12]"` (or the
wheel matching the driver's CUDA version).
"""

from __future__ import annotations

import statistics
import time

import openmm
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import arguments_text, script_parser


def device_name(context) -> str:
    platform = context.getPlatform()
    for key in ("DeviceName", "OpenCLPlatformName", "CudaDeviceIndex"):
        try:
            return f"{platform.getName()}: {platform.getPropertyValue(context, key)}"
        except openmm.OpenMMException:
            continue
    return platform.getName()


def time_one(n_particles, nc, platform, precision, steps, repeats) -> dict:
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe), friction=scene.friction)
    properties = {"Precision": precision} if platform in ("CUDA", "OpenCL") else {}
    simulation = model.create_simulation(n_particles, dynamics, platform=platform, platform_properties=properties)
    simulation.step(max(10, steps // 5))  # warm-up: kernels compiled, neighbour list sized
    simulation.context.getState(getEnergy=True)
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        simulation.step(steps)
        simulation.context.getState(getEnergy=True)  # waits for the device
        seconds.append((time.perf_counter() - start) / steps)
    per_step = statistics.median(seconds)
    dt_ns = dynamics.dt / 1000.0
    return {"N": n_particles, "Nc": nc, "ms_per_step": 1e3 * per_step, "ns_per_day": dt_ns * 86400 / per_step,
            "particle_steps_per_s": n_particles / per_step, "device": device_name(simulation.context)}


def main(argv=None) -> list[dict]:
    parser = script_parser(__doc__, quick="N = 1000, Nc = 32, 10 steps")
    parser.add_argument("--platform", default="CUDA")
    parser.add_argument("--precision", default="mixed", help="CUDA/OpenCL precision: single, mixed, double")
    parser.add_argument("--particles", type=int, nargs="+", default=[10_000, 30_000, 100_000, 300_000, 1_000_000])
    parser.add_argument("--nc", type=float, default=128)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    if args.quick:
        args.particles, args.nc, args.steps, args.repeats = [1000], 32, 10, 1
    rows = [time_one(n, args.nc, args.platform, args.precision, args.steps, args.repeats) for n in args.particles]
    lines = [f"Device: {rows[0]['device']}, precision {args.precision}; command: `python benchmarks/bench_gpu.py "
             f"{arguments_text(argv)}`; median of {args.repeats} x {args.steps} steps.", "",
             "| N | Nc | ms/step | ns/day | particle-steps/s |", "|---|---|---|---|---|"]
    lines += [f"| {r['N']} | {r['Nc']:g} | {r['ms_per_step']:.3f} | {r['ns_per_day']:.1f} | {r['particle_steps_per_s']:.3g} |" for r in rows]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return rows


if __name__ == "__main__":
    main()
