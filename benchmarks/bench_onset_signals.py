"""Cost of one check of each candidate onset signal, against one step.

    flock /tmp/kbd-timing.lock nice -n 19 python benchmarks/bench_onset_signals.py --out docs/critical_timestep/signal_cost.md

HDPE melt (Nm = 32, kt_rm = 1), numba backend on 1 thread, at 0.5x the
estimate; each signal timed in interleaved repeats, medians reported.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.box import state_edges
from openmm_kernelbd.density import kernel_densities
from openmm_kernelbd.stability.onset import amplification, band_power, band_wavevectors, density_modes, force_stiffness
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import script_parser


def signals(simulation, model, dynamics):
    context = simulation.context

    def positions():
        state = context.getState(getPositions=True, enforcePeriodicBox=False)
        return state.getPositions(asNumpy=True).value_in_unit(unit.nanometer), state_edges(state)

    def structure():
        x, box = positions()
        band_power(x, box, model.kernel, model.rc)

    def energy():
        context.getState(getEnergy=True).getPotentialEnergy()

    def density():
        x, box = positions()
        kernel_densities(x, box, model.kernel, model.rc, model.cw)

    def lag():
        states = []
        for i in range(3):
            if i:
                simulation.step(1)
            states.append(positions())
        m = np.concatenate(band_wavevectors(states[0][1], model.kernel, model.rc))
        amplification([density_modes(x, box, m) for x, box in states])

    def forces():
        state = context.getState(getPositions=True, getForces=True, enforcePeriodicBox=False)
        x = state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        f = state.getForces(asNumpy=True).value_in_unit(unit.kilojoule_per_mole / unit.nanometer)
        box = state_edges(state)
        force_stiffness(x, f, box, np.concatenate(band_wavevectors(box, model.kernel, model.rc)), dynamics.dt / dynamics.zeta)

    def step():
        simulation.step(1)

    return {"one step": step, "S(k) on the stiff band (the guard)": structure, "energy": energy,
            "kernel-density spread": density, "lag-1 a_hat (3 states, 2 extra steps)": lag, "force stiffness x_F": forces}


def main(argv=None):
    parser = script_parser(__doc__, out="docs/critical_timestep/signal_cost.md", quick=None)
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args(argv)
    lines = ["# Cost of one check of each onset signal", "",
             "Command: `flock /tmp/kbd-timing.lock nice -n 19 python benchmarks/bench_onset_signals.py`  ",
             f"Machine: {describe_machine()}; load before: {open('/proc/loadavg').read().split()[:3]}.  ",
             f"HDPE Nm = 32, kt_rm = 1, at 0.5x the estimate, numba backend, 1 thread; median of {args.repeats} interleaved repeats.", "",
             "| N | Nc | signal | ms per check | overhead at interval 50 [% of the run] |", "|---|---|---|---|---|"]
    for n_particles, nc in ((1000, 64), (1500, 128)):
        scene = hdpe_melt(32, 1.0)
        model = KernelBDModel(scene.fluid, n_neighbors=nc)
        estimate = critical_timestep(model, BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction))
        dynamics = BrownianDynamics(timestep=0.5 * estimate, friction=scene.friction)
        simulation = model.create_simulation(n_particles, dynamics, platform_properties={"Threads": "1"})
        simulation.step(20)  # compile and settle
        jobs = signals(simulation, model, dynamics)
        times = {name: [] for name in jobs}
        for _ in range(args.repeats):
            for name, job in jobs.items():
                started = time.perf_counter()
                job()
                times[name].append(time.perf_counter() - started)
        step = statistics.median(times["one step"])
        for name, samples in times.items():
            ms = 1e3 * statistics.median(samples)
            overhead = "-" if name == "one step" else f"{100 * ms / 1e3 / (50 * step):.2g}"
            lines.append(f"| {n_particles} | {nc} | {name} | {ms:.3g} | {overhead} |")
    lines.append("")
    lines.append(f"Load after: {open('/proc/loadavg').read().split()[:3]}.")
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
