"""Leimkuhler-Matthews' cost per step over Euler on the numba backend (or ``--backend numba-mixed``), and what bounds it.

For each N (Table 1 HDPE melt, Nm = 32, kt_rm = 1, Nc = 128, NVT, dt = 0.1
dt_crit, OpenMM CPU platform with ``Threads`` 1 and one numba thread) the script
times, interleaved in one process (``--repeats`` rounds, each variant ``k`` steps
per round, CPU time ``time.process_time``):

* ``euler``: the model's Simulation with ``integrator="euler"`` (OpenMM's BrownianIntegrator);
* ``leimkuhler-matthews``: the same with ``integrator="leimkuhler-matthews"``, which on
  the CPU platform is a 0 K BrownianIntegrator plus LM's noise force (``integrators``);
* ``LM CustomIntegrator``: the same System stepped by the package's LM CustomIntegrator
  (what ``leimkuhler-matthews`` was on the CPU before the noise force; still the GPU route);
* ``BrownianIntegrator, zero force`` and ``LM, zero force``: the two integrators
  alone on the same N particles (a ``CustomExternalForce("0")``), so that their
  difference is the CustomIntegrator's own per-DOF cost;
* ``numpy: 3N Gaussians``: ``Generator.standard_normal`` into a kept (N, 3)
  array, what the noise force drew until session 14 (on a PCG64 stream advanced to the step);
* ``package: 3N keyed Gaussians``: ``gaussians.keyed_normals`` into a kept (N, 3) array,
  what the noise force draws now;
* ``noise force's call, no OpenMM``: the noise force's whole call, those Gaussians and its
  arithmetic, without the PythonForce round trip.

The tax is LM/Euler for each route. For the CustomIntegrator the bound is the
zero-force difference: it evaluates the force once per step like Euler, so what
it costs beyond Euler is its per-DOF expression evaluation, which the zero-force
pair isolates. For the noise force it is the keyed Gaussians' row plus one PythonForce
round trip.
Run with ``NUMBA_NUM_THREADS=1``::

    NUMBA_NUM_THREADS=1 python benchmarks/bench_lm_tax.py --repeats 301 --seconds 0.03 --out docs/benchmarks/lm_tax
    NUMBA_NUM_THREADS=1 python benchmarks/bench_lm_tax.py --backend numba-mixed --repeats 301 --seconds 0.03 --out docs/benchmarks/lm_tax/numba_mixed
    NUMBA_NUM_THREADS=1 python benchmarks/bench_lm_tax.py --quick --out lm-tax-quick

On a machine whose speed switches for seconds at a time, short turns and many rounds keep a
round's Euler and LM turns in one spell (docs/benchmarks/lm_tax/lm_tax.md, notes).

Writes ``lm_tax.md`` and ``lm_tax.csv`` to ``--out``.
"""

from __future__ import annotations

import datetime
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import openmm
import openmm.app as app
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel, critical_timestep
from openmm_kernelbd.gaussians import keyed_normals
from openmm_kernelbd.integrators import LeimkuhlerMatthewsNoise, euler_maruyama_integrator, leimkuhler_matthews_integrator
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.scripting import command_line, script_parser, write_results

HERE = Path(__file__).resolve().parent


def model_simulation(n_particles: int, nc: int, integrator: str, backend: str = "numba"):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dt = 0.1 * critical_timestep(model, probe)
    dynamics = BrownianDynamics(timestep=dt, friction=scene.friction, integrator=integrator)
    simulation = model.create_simulation(
        n_particles, dynamics, platform="CPU", platform_properties={"Threads": "1"},
        positions="random", seed=1, backend=backend,
    )  # fmt: skip
    return simulation


def zero_force_context(n_particles: int, integrator: openmm.Integrator, box_nm: float):
    """N particles of the melt's mass with a zero force, on the CPU platform, one thread."""
    system = openmm.System()
    mass = hdpe_melt(32, 1.0).fluid.mass
    for _ in range(n_particles):
        system.addParticle(mass)
    system.setDefaultPeriodicBoxVectors(*(np.eye(3) * box_nm))
    system.addForce(openmm.CustomExternalForce("0"))
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("CPU"), {"Threads": "1"})
    context.setPositions(np.random.default_rng(1).uniform(0.0, box_nm, (n_particles, 3)))
    return context


class _Gaussians:
    """``step(k)``: k draws of 3N standard Gaussians into a kept array."""

    def __init__(self, n_particles):
        self.rng, self.out = np.random.default_rng(1), np.empty((n_particles, 3))

    def step(self, k):
        for _ in range(k):
            self.rng.standard_normal(out=self.out)


class _KeyedGaussians:
    """``step(k)``: k draws of 3N keyed standard normals (``gaussians.keyed_normals``) into a kept array."""

    def __init__(self, n_particles):
        self.out, self.step_count = np.empty((n_particles, 3)), 0

    def step(self, k):
        for _ in range(k):
            self.step_count += 1
            keyed_normals(1, self.step_count, self.out)


class _NoiseCalls:
    """``step(k)``: k steps of the LM noise force's own call (``LeimkuhlerMatthewsNoise``), without OpenMM:
    its Gaussians and its arithmetic, less the PythonForce round trip."""

    def __init__(self, n_particles):
        self.noise = LeimkuhlerMatthewsNoise(np.full(n_particles, hdpe_melt(32, 1.0).fluid.mass), 450.0, 1.0, 0.1, 1)
        self.step_count = 0

    def getStepCount(self):  # the one State method the noise force reads
        return self.step_count

    def step(self, k):
        for _ in range(k):
            self.step_count += 1
            self.noise(self)


def run_size(n_particles, nc, repeats, seconds, out=print, backend="numba"):
    euler = model_simulation(n_particles, nc, "euler", backend)
    lm = model_simulation(n_particles, nc, "leimkuhler-matthews", backend)
    box = euler.topology.getPeriodicBoxVectors()[0][0].value_in_unit(unit.nanometer)
    integrator = euler.integrator
    settings = (integrator.getTemperature(), integrator.getFriction(), integrator.getStepSize())
    custom = app.Simulation(euler.topology, euler.system, leimkuhler_matthews_integrator(*settings),
                            openmm.Platform.getPlatformByName("CPU"), {"Threads": "1"})
    custom.context.setPositions(euler.context.getState(getPositions=True).getPositions())
    zero_euler = zero_force_context(n_particles, euler_maruyama_integrator(*settings), box)
    zero_lm = zero_force_context(n_particles, leimkuhler_matthews_integrator(*settings), box)
    variants = {
        "euler": euler.step,
        "leimkuhler-matthews": lm.step,
        "LM CustomIntegrator": custom.step,
        "BrownianIntegrator, zero force": zero_euler.getIntegrator().step,
        "LM, zero force": zero_lm.getIntegrator().step,
        "numpy: 3N Gaussians": _Gaussians(n_particles).step,
        "package: 3N keyed Gaussians": _KeyedGaussians(n_particles).step,
        "noise force's call, no OpenMM": _NoiseCalls(n_particles).step,
    }
    steps = {}
    for name, step in variants.items():
        step(3)  # compile, size buffers, draw R_0
        start = time.process_time()
        step(3)
        steps[name] = max(3, round(seconds / max((time.process_time() - start) / 3, 1e-7)))
    samples = {name: [] for name in variants}
    load = os.getloadavg()[0]
    for _ in range(repeats):
        for name, step in variants.items():
            start = time.process_time()
            step(steps[name])
            samples[name].append((time.process_time() - start) / steps[name])
    load_after = os.getloadavg()[0]
    rows = []
    for name, s in samples.items():
        # each round's time over that round's Euler time: a drift of the machine's speed cancels
        per_round = sorted(a / e for a, e in zip(s, samples["euler"]))
        quartiles = statistics.quantiles(per_round, n=4) if len(per_round) > 1 else per_round * 3
        rows.append({"N": n_particles, "Nc": nc, "variant": name, "cpu_ms_median": 1e3 * statistics.median(s),
                     "cpu_ms_min": 1e3 * min(s), "steps": steps[name] * repeats, "repeats": repeats,
                     "per_round_ratio_median": statistics.median(per_round), "per_round_ratio_q1": quartiles[0],
                     "per_round_ratio_q3": quartiles[2], "load_before": load, "load_after": load_after})  # fmt: skip
        out(f"N = {n_particles}: {name}: {rows[-1]['cpu_ms_median']:.3f} CPU ms/step (min {rows[-1]['cpu_ms_min']:.3f}), load {load:.1f}")
    return rows


def markdown(rows, command, machine, backend="numba") -> str:
    get = {(r["N"], r["variant"]): r for r in rows}
    lines = [
        f"# Leimkuhler-Matthews over Euler on the {backend} backend",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        "",
        f"Machine: {machine}; 1-min load average before / after each size in the table.",
        "",
        "Table 1 HDPE melt (Nm = 32, kt_rm = 1), Nc = 128, NVT, dt = 0.1 dt_crit, OpenMM CPU platform, "
        "`Threads` 1, one numba thread. CPU ms per step (`time.process_time`), the variants interleaved; "
        "'per round / Euler' is each round's time over the same round's Euler time, median [quartiles] over the rounds.",
        "",
        "| N | variant | CPU ms/step, median | CPU ms/step, min | per round / Euler | steps | load before / after |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['N']} | {r['variant']} | {r['cpu_ms_median']:.3f} | {r['cpu_ms_min']:.3f} | "
                     f"{r['per_round_ratio_median']:.3f} [{r['per_round_ratio_q1']:.3f}, {r['per_round_ratio_q3']:.3f}] | "
                     f"{r['steps']} | {r['load_before']:.1f} / {r['load_after']:.1f} |")
    lines += ["", "| N | LM / Euler (median) | LM / Euler (min) | LM - Euler, ms (median) | "
              "CustomIntegrator / Euler (median) | CustomIntegrator / Euler (min) | "
              "zero-force CustomIntegrator - Brownian, ms (median) | numpy 3N Gaussians, ms (median) | "
              "keyed 3N Gaussians, ms (median) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for n in sorted({r["N"] for r in rows}):
        e, m, c = get[(n, "euler")], get[(n, "leimkuhler-matthews")], get[(n, "LM CustomIntegrator")]
        ze, zm = get[(n, "BrownianIntegrator, zero force")], get[(n, "LM, zero force")]
        g, keyed = get[(n, "numpy: 3N Gaussians")], get[(n, "package: 3N keyed Gaussians")]
        lines.append(f"| {n} | {m['cpu_ms_median'] / e['cpu_ms_median']:.3f} | {m['cpu_ms_min'] / e['cpu_ms_min']:.3f} | "
                     f"{m['cpu_ms_median'] - e['cpu_ms_median']:.3f} | {c['cpu_ms_median'] / e['cpu_ms_median']:.3f} | "
                     f"{c['cpu_ms_min'] / e['cpu_ms_min']:.3f} | {zm['cpu_ms_median'] - ze['cpu_ms_median']:.3f} | "
                     f"{g['cpu_ms_median']:.3f} | {keyed['cpu_ms_median']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=HERE.parent / "docs" / "benchmarks" / "lm_tax", quick="N = 600, Nc = 32, 3 repeats")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--nc", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--seconds", type=float, default=0.3, help="CPU seconds of one variant's turn in a round")
    parser.add_argument("--backend", default="numba", help="the force backend of both Simulations (numba or numba-mixed)")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.nc, args.repeats, args.seconds = [600], 32, 3, 0.02
    rows = []
    for n in args.sizes:
        rows += run_size(n, args.nc, args.repeats, args.seconds, backend=args.backend)
    write_results(args.out, "lm_tax", markdown(rows, command_line(__file__, argv).strip(), describe_machine(), args.backend), rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
