"""The two CPU backends of the force, timed in one run: CustomGBForce against numba.

Runs the Table 1 HDPE melt (Nm = 32, kt_rm = 1, NVT at the reference density,
random start, dt = 0.1 of the estimated dt_crit) on OpenMM's CPU platform for
each N and Nc, with the CustomGBForce (``backend="customgb"``; the platform's
'Threads' property) and with the numba PythonForce (``backend="numba"``; the
same property sets the numba threads), and reports the median ms per step over
repeats. Then it profiles the numba backend: the median time of each phase of
one force call (``KernelDensityComputation.profile``) against the time of a
whole step; the difference is OpenMM's integrator and the PythonForce's
overhead (State, positions to numpy, forces back).

Writes ``bench_force.md`` (table, profile, command, machine) and
``bench_force.csv`` to --output (docs/benchmarks by default)::

    python benchmarks/bench_force.py                 # the full run, a few minutes
    python benchmarks/bench_force.py --quick --output /tmp/bench   # smoke run (tests)
"""

from __future__ import annotations

import datetime
import os
import platform as platform_module
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np
import openmm
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.scripting import command_line, script_parser, write_csv

PHASES = ("cell_list", "density_pass", "eos", "force_pass", "reduce")


def machine() -> dict:
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "nproc": os.cpu_count(),
        "cpu": model,
        "python": platform_module.python_version(),
        "openmm": openmm.__version__,
        "numba": numba.__version__,
        "numpy": np.__version__,
        "numba_threading_layer": _threading_layer(),
    }


def _threading_layer() -> str:
    try:
        return numba.threading_layer()  # the layer in use, once a parallel function ran
    except ValueError:
        return f"not started (asked for {numba.config.THREADING_LAYER!r})"


def build(n_particles: int, nc: int, backend: str, threads: int, seed: int = 1):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe), friction=scene.friction)
    simulation = model.create_simulation(
        n_particles, dynamics, platform="CPU", platform_properties={"Threads": str(threads)},
        positions="random", seed=seed, backend=backend,
    )  # fmt: skip
    return model, simulation


def time_steps(step, seconds_per_repeat: float, repeats: int) -> tuple[float, int]:
    """Median seconds per step of ``step(k)`` over ``repeats`` and the steps k in each repeat."""
    step(3)  # warm-up: first force call, buffers sized
    start = time.perf_counter()
    step(2)
    one = (time.perf_counter() - start) / 2
    steps = max(1, round(seconds_per_repeat / one))
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        step(steps)
        samples.append((time.perf_counter() - start) / steps)
    return statistics.median(samples), steps


class _NullForce:
    """A PythonForce computation that reads the State as the numba backend does and returns zero forces."""

    def __init__(self, n_particles):
        self.zeros = np.zeros((n_particles, 3))

    def __call__(self, state):
        state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        state.getPeriodicBoxVectors(asNumpy=True)
        state.getParameters()
        return 0.0, self.zeros


def overhead_per_step(simulation, threads: int, seconds_per_repeat: float, repeats: int) -> float:
    """Seconds per step of the same System with the EoS force replaced by a null PythonForce:
    OpenMM's integrator and the PythonForce round trip, without the force's own work."""
    system = openmm.XmlSerializer.deserialize(openmm.XmlSerializer.serialize(simulation.system))
    n_particles = system.getNumParticles()
    for index in reversed(range(system.getNumForces())):
        system.removeForce(index)
    force = openmm.PythonForce(_NullForce(n_particles), {"Cw": 1.0})
    force.setUsesPeriodicBoundaryConditions(True)
    system.addForce(force)
    integrator = openmm.XmlSerializer.deserialize(openmm.XmlSerializer.serialize(simulation.integrator))
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("CPU"), {"Threads": str(threads)})
    context.setPositions(simulation.context.getState(getPositions=True).getPositions())
    return time_steps(integrator.step, seconds_per_repeat, repeats)[0]


def profile(model, simulation, threads: int, repeats: int) -> dict:
    state = simulation.context.getState(getPositions=True)
    positions = state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)
    box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(unit.nanometer))
    computation = KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=threads)
    computation.energy_and_forces(positions, box, model.cw)  # warm-up
    return computation.profile(positions, box, model.cw, repeats=repeats)


def run(sizes, neighbors, threads, seconds_per_repeat, repeats, out=print):
    rows, profiles = [], []
    for n_particles in sizes:
        for nc in neighbors:
            for backend in ("customgb", "numba"):
                for t in threads:
                    model, simulation = build(n_particles, nc, backend, t)
                    per_step, steps = time_steps(simulation.step, seconds_per_repeat, repeats)
                    row = {"N": n_particles, "Nc": nc, "backend": backend, "threads": t,
                           "ms_per_step": 1e3 * per_step, "particle_steps_per_s": n_particles / per_step,
                           "steps_per_repeat": steps, "repeats": repeats}  # fmt: skip
                    rows.append(row)
                    out(f"N={n_particles:6d} Nc={nc:4d} {backend:8s} threads={t}: {row['ms_per_step']:9.3f} ms/step")
                    if backend == "numba":
                        phases = profile(model, simulation, t, 20 if n_particles <= 4000 else 8)
                        other = overhead_per_step(simulation, t, seconds_per_repeat, repeats)
                        profiles.append({"N": n_particles, "Nc": nc, "threads": t, "step": per_step, "other": other, **phases})
                    del simulation
    return rows, profiles


def _ms(row_lookup, key):
    value = row_lookup.get(key)
    return f"{value:.2f}" if value is not None else "-"


def markdown(rows, profiles, info, command, threads, load_before, load_after, quick) -> str:
    by_key = {(r["N"], r["Nc"], r["backend"], r["threads"]): r["ms_per_step"] for r in rows}
    cases = sorted({(r["N"], r["Nc"]) for r in rows})
    lines = [
        "# CPU force backends: CustomGBForce and numba",
        "",
        f"Made by `{command}` on {datetime.date.today().isoformat()}"
        + (" (quick smoke run, not a measurement)." if quick else "."),
        "",
        f"Machine: nproc = {info['nproc']}, CPU: {info['cpu']}; Python {info['python']}, OpenMM "
        f"{info['openmm']}, numba {info['numba']} (threading layer {info['numba_threading_layer']}), "
        f"numpy {info['numpy']}. Load average (1 min) {load_before:.2f} before the run and "
        f"{load_after:.2f} after.",
        "",
        "Timings were taken on a shared 2-core machine where another engineer may have been running "
        "work at the same time: expect 5-15 % run-to-run spread for one thread, more for two (a "
        "second thread that has to wait for a core costs a scheduler time slice per parallel region).",
        "",
        "Scene: Table 1 HDPE melt (Nm = 32, kt_rm = 1, 450 K), NVT at the reference density "
        "n = 1.029 nm^-3, random start, Euler step 0.1 dt_crit, OpenMM CPU platform. Median "
        "ms per step over repeats of `simulation.step(k)`; a step includes OpenMM's "
        "BrownianIntegrator.",
        "",
    ]
    header = "| N / Nc |"
    rule = "|---|"
    for backend in ("customgb", "numba"):
        for t in threads:
            header += f" {backend}, {t} thread{'s' if t > 1 else ''} |"
            rule += "---|"
    for t in threads:
        header += f" customgb / numba, {t} thr |"
        rule += "---|"
    lines += [header, rule]
    for n, nc in cases:
        line = f"| {n} / {nc} |"
        for backend in ("customgb", "numba"):
            for t in threads:
                line += f" {_ms(by_key, (n, nc, backend, t))} |"
        for t in threads:
            gb, nb = by_key.get((n, nc, "customgb", t)), by_key.get((n, nc, "numba", t))
            line += f" {gb / nb:.1f} |" if gb and nb else " - |"
        lines.append(line)
    lines += [
        "",
        "LAMMPS on the same model, timed in the same run as both backends: "
        "`benchmarks/bench_lammps.py`, docs/benchmarks/lammps.md.",
        "",
        "## Where the numba backend's time goes",
        "",
        "Median ms of each phase of one force call (`KernelDensityComputation.profile` on the "
        "run's final configuration) beside the whole step. `cell_list`: wrap and counting-sort "
        "into cells of edge >= rc/2; `density_pass`: pass 1 (gather each cell's neighbours, "
        "distances, kernel sums, pair cache) and the sum of the chunks; `eos`: numpy f_ex and "
        "df/dn of the Fluid; `force_pass`: pass 2 over the pair cache; `reduce`: the chunks' "
        "forces summed back in particle order; `force call`: the whole call. `OpenMM + "
        "PythonForce`: ms per step of the same System with a null PythonForce (reads the State "
        "the same way, returns zero forces), i.e. OpenMM's BrownianIntegrator on the CPU platform "
        "and the PythonForce round trip. `sum` should be close to the measured `step`; the "
        "phases were timed a few seconds after the step, so load changes show up as a gap.",
        "",
        "| N / Nc | threads | " + " | ".join(PHASES) + " | force call | OpenMM + PythonForce | sum | step |",
        "|---|---|" + "---|" * (len(PHASES) + 4),
    ]
    for p in profiles:
        cells = " | ".join(f"{1e3 * p[name]:.3f}" for name in PHASES)
        lines.append(
            f"| {p['N']} / {p['Nc']} | {p['threads']} | {cells} | {1e3 * p['total']:.3f} | "
            f"{1e3 * p['other']:.3f} | {1e3 * (p['total'] + p['other']):.3f} | {1e3 * p['step']:.3f} |"
        )
    lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = script_parser(__doc__, out="docs/benchmarks", out_flag="--output", out_help="folder for the .md and .csv", quick="tiny smoke run (seconds), for the tests")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--neighbors", type=int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=0.6, help="wall time of one repeat")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.neighbors, args.threads, args.repeats, args.seconds = [300], [32], [1], 2, 0.02
    threads = [t for t in args.threads if t <= numba.config.NUMBA_NUM_THREADS]
    load_before = os.getloadavg()[0]
    rows, profiles = run(args.sizes, args.neighbors, threads, args.seconds, args.repeats)
    load_after = os.getloadavg()[0]
    command = command_line(__file__, argv)
    args.output.mkdir(parents=True, exist_ok=True)
    text = markdown(rows, profiles, machine(), command.strip(), threads, load_before, load_after, args.quick)
    (args.output / "bench_force.md").write_text(text)
    write_csv(args.output / "bench_force.csv", rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
