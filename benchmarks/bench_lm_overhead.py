"""Where Leimkuhler-Matthews' extra cost per step comes from: integrator variants timed alone.

N particles with a zero force (``CustomExternalForce("0")``), OpenMM's CPU platform,
one thread: OpenMM's BrownianIntegrator against the package's Leimkuhler-Matthews
CustomIntegrator and variants of it that differ in how many per-DOF expressions they
evaluate (no velocity, no barostat hook, R and R_next swapped by parity instead of
copied, constant noise instead of Gaussians). Interleaved passes, median per
integrator, load recorded. Writes lm_overhead.md to --output.

    flock /tmp/kbd-timing.lock python benchmarks/bench_lm_overhead.py
    python benchmarks/bench_lm_overhead.py --quick --output /tmp/lm
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np
import openmm

from openmm_kernelbd import units
from openmm_kernelbd.integrators import leimkuhler_matthews_integrator
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scripting import script_parser

ROOT = Path(__file__).resolve().parents[1]
TEMPERATURE, GAMMA, DT = 450.0, 10.0, 0.01
STEP = "select(m, f/(m*gamma) + sqrt(kT/(2*m*gamma*dt))*(R + R_next), 0)"


def variant(kind: str) -> openmm.Integrator:
    if kind == "BrownianIntegrator":
        return openmm.BrownianIntegrator(TEMPERATURE, GAMMA, DT)
    if kind == "LM (package)":
        return leimkuhler_matthews_integrator(TEMPERATURE, GAMMA, DT)
    i = openmm.CustomIntegrator(DT)
    i.addGlobalVariable("kT", units.R_KJ * TEMPERATURE)
    i.addGlobalVariable("gamma", GAMMA)
    i.addPerDofVariable("R", 0.0)
    i.addPerDofVariable("R_next", 0.0)
    if kind == "LM, x only (no v)":
        i.addComputePerDof("R_next", "gaussian")
        i.addComputePerDof("x", f"x + dt*{STEP}")
        i.addComputePerDof("R", "R_next")
    elif kind == "LM, barostat hook, no first-step block":
        i.addUpdateContextState()
        i.addComputePerDof("R_next", "gaussian")
        i.addComputePerDof("v", STEP)
        i.addComputePerDof("x", "x + dt*v")
        i.addComputePerDof("R", "R_next")
    elif kind == "LM, no barostat hook":
        i.addComputePerDof("R_next", "gaussian")
        i.addComputePerDof("v", STEP)
        i.addComputePerDof("x", "x + dt*v")
        i.addComputePerDof("R", "R_next")
    elif kind == "LM, parity swap":
        i.addGlobalVariable("odd", 0.0)
        for parity, drawn in ((0, "R_next"), (1, "R")):
            i.beginIfBlock(f"odd = {parity}")
            i.addComputePerDof(drawn, "gaussian")
            i.addComputePerDof("v", STEP)
            i.endBlock()
        i.addComputePerDof("x", "x + dt*v")
        i.addComputeGlobal("odd", "1 - odd")
    elif kind == "LM, constant noise":
        i.addComputePerDof("R_next", "0.5")
        i.addComputePerDof("v", STEP)
        i.addComputePerDof("x", "x + dt*v")
        i.addComputePerDof("R", "R_next")
    elif kind == "Gaussians only":
        i.addComputePerDof("R_next", "gaussian")
    else:
        raise ValueError(kind)
    return i


KINDS = ("BrownianIntegrator", "LM (package)", "LM, barostat hook, no first-step block", "LM, x only (no v)", "LM, no barostat hook", "LM, parity swap",
         "LM, constant noise", "Gaussians only")


def main(argv=None):
    parser = script_parser(__doc__, out=ROOT / "docs" / "benchmarks", out_flag="--output")
    parser.add_argument("--particles", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--passes", type=int, default=7)
    args = parser.parse_args(argv)
    if args.quick:
        args.particles, args.passes = [300], 2
    load_before = " ".join(Path("/proc/loadavg").read_text().split()[:3])
    contexts = {}
    for n in args.particles:
        for kind in KINDS:
            system = openmm.System()
            for _ in range(n):
                system.addParticle(100.0)
            edge = (n / 1.0) ** (1 / 3)
            system.setDefaultPeriodicBoxVectors(openmm.Vec3(edge, 0, 0), openmm.Vec3(0, edge, 0), openmm.Vec3(0, 0, edge))
            force = openmm.CustomExternalForce("0")
            for k in range(n):
                force.addParticle(k, [])
            system.addForce(force)
            integrator = variant(kind)
            context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("CPU"), {"Threads": "1"})
            context.setPositions(np.random.default_rng(1).uniform(0, edge, (n, 3)))
            integrator.step(5)
            contexts[(n, kind)] = (context, integrator)
    times = {key: [] for key in contexts}
    for _ in range(args.passes):
        for key, (_, integrator) in contexts.items():
            steps = max(10, 400000 // key[0])
            started = time.perf_counter()
            integrator.step(steps)
            times[key].append((time.perf_counter() - started) / steps * 1e3)
    load_after = " ".join(Path("/proc/loadavg").read_text().split()[:3])
    lines = ["# Leimkuhler-Matthews: the integrator's own cost per step", "",
             f"Command: `flock /tmp/kbd-timing.lock python benchmarks/bench_lm_overhead.py{' --quick' if args.quick else ''}`",
             f"Machine: {describe_machine()}. Load average {load_before} before, {load_after} after (shared machine).",
             f"Zero force, CPU platform, 1 thread, {args.passes} interleaved passes, median ms/step.", "",
             "| integrator | " + " | ".join(f"N = {n}" for n in args.particles) + " |", "|---|" + "---:|" * len(args.particles)]
    for kind in KINDS:
        lines.append(f"| {kind} | " + " | ".join(f"{statistics.median(times[(n, kind)]):.3f}" for n in args.particles) + " |")
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / "lm_overhead.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
