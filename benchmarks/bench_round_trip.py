"""What the PythonForce round trip costs per step, apart from the force's own work.

N particles in a periodic box, OpenMM's CPU platform on one thread,
BrownianIntegrator, timed in interleaved repeats (median and best CPU ms per
step, ``time.process_time``: on a shared machine the wall clock also counts
the time the process waited for a core):

- ``no force``: the System with no force at all (the integrator alone);
- ``PythonForce, nothing read``: a PythonForce whose computation returns
  zero forces without touching the State (OpenMM's call into Python, the State
  it builds, the copy of the returned array back);
- ``PythonForce, reads as before``: the same, but reading positions, box and
  parameters as the numba computations did before
  (``getPositions(asNumpy=True).value_in_unit(nm)``, ``state_edges``,
  ``getParameters``);
- ``PythonForce, reads as the backend now``: reading them as they do now
  (``cell_pass.state_positions_and_edges``: the positions copied into an
  array kept between calls, no unit conversion of arrays in nm already).

The differences are the round trip's two parts. Beside them, the State reads
timed alone on a State (``getPositions(asNumpy=True)`` with and without the
unit conversion). Writes ``round_trip.md`` to --out::

    python benchmarks/bench_round_trip.py
    python benchmarks/bench_round_trip.py --quick --out /tmp/round_trip
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import openmm
import openmm.unit as u

from openmm_kernelbd.scripting import script_parser
from openmm_kernelbd.box import state_edges
from openmm_kernelbd.forces.cell_pass import state_positions_and_edges
from openmm_kernelbd.provenance import describe_machine


class _Zero:
    def __init__(self, n, read):
        self.zeros, self.read, self.buffer = np.zeros((n, 3)), read, np.zeros((n, 3))

    def __call__(self, state):
        if self.read == "unit conversions":
            state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
            state_edges(state)
            state.getParameters()
        elif self.read == "no copies":
            state_positions_and_edges(state, self.buffer)
            state.getParameters()
        return 0.0, self.zeros


def context(n: int, kind: str, seed: int = 1) -> openmm.Context:
    edge = (n / 1.0) ** (1 / 3)  # 1 particle per nm^3; the round trip does not depend on it
    system = openmm.System()
    for _ in range(n):
        system.addParticle(1.0)
    system.setDefaultPeriodicBoxVectors(openmm.Vec3(edge, 0, 0), openmm.Vec3(0, edge, 0), openmm.Vec3(0, 0, edge))
    if kind != "no force":
        read = {"PythonForce, reads as before": "unit conversions", "PythonForce, reads as the backend now": "no copies"}.get(kind)
        force = openmm.PythonForce(_Zero(n, read), {"Cw": 1.0})
        force.setUsesPeriodicBoundaryConditions(True)
        system.addForce(force)
    integrator = openmm.BrownianIntegrator(450.0, 10.0, 1e-4)
    result = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("CPU"), {"Threads": "1"})
    result.setPositions(np.random.default_rng(seed).uniform(0, edge, (n, 3)))
    return result


KINDS = ("no force", "PythonForce, nothing read", "PythonForce, reads as before", "PythonForce, reads as the backend now")


def run(sizes, repeats, seconds):
    rows = []
    for n in sizes:
        contexts = {kind: context(n, kind) for kind in KINDS}
        steps = {}
        for kind, ctx in contexts.items():
            ctx.getIntegrator().step(3)
            start = time.process_time()
            ctx.getIntegrator().step(3)
            steps[kind] = max(2, round(seconds / max(1e-6, (time.process_time() - start) / 3)))
        samples = {kind: [] for kind in KINDS}
        load = os.getloadavg()[0]
        for _ in range(repeats):
            for kind, ctx in contexts.items():
                start = time.process_time()
                ctx.getIntegrator().step(steps[kind])
                samples[kind].append((time.process_time() - start) / steps[kind])
        state = contexts["no force"].getState(getPositions=True)
        reads = {
            "getPositions(asNumpy=True)": lambda: state.getPositions(asNumpy=True),
            "getPositions(asNumpy=True).value_in_unit(nm)": lambda: state.getPositions(asNumpy=True).value_in_unit(u.nanometer),
            "getState(getPositions=True)": lambda: contexts["no force"].getState(getPositions=True),
        }
        read_times = {}
        for name, read in reads.items():
            times = []
            for _ in range(max(5, repeats)):
                start = time.process_time()
                read()
                times.append(time.process_time() - start)
            read_times[name] = statistics.median(times)
        rows.append({"n": n, "load": load, "load_after": os.getloadavg()[0],
                     **{kind: (statistics.median(v), min(v)) for kind, v in samples.items()}, "reads": read_times})
        print(n, {k: round(1e3 * statistics.median(v), 4) for k, v in samples.items()}, flush=True)
    return rows


def markdown(rows, command) -> str:
    lines = [
        "# The PythonForce round trip per step",
        "",
        f"Made by `{command}`. Machine: {describe_machine()}; a shared machine (load below).",
        "",
        "OpenMM CPU platform, 1 thread, BrownianIntegrator; CPU ms per step (`time.process_time`), median (best) of interleaved repeats.",
        "",
        "| N | " + " | ".join(KINDS) + " | round trip, before / now | of which the State reads, before / now | load before / after |",
        "|---|" + "---|" * len(KINDS) + "---|---|---|",
    ]
    for row in rows:
        base, empty, before, now = (row[k][0] * 1e3 for k in KINDS)
        cells = " | ".join(f"{row[k][0] * 1e3:.3f} ({row[k][1] * 1e3:.3f})" for k in KINDS)
        lines.append(f"| {row['n']} | {cells} | {before - base:.3f} / {now - base:.3f} | {before - empty:.3f} / {now - empty:.3f} | "
                     f"{row['load']:.1f} / {row['load_after']:.1f} |")
    lines += ["", "State reads alone, CPU ms (median):", "", "| N | " + " | ".join(rows[0]["reads"]) + " |", "|---|" + "---|" * len(rows[0]["reads"])]
    for row in rows:
        lines.append(f"| {row['n']} | " + " | ".join(f"{v * 1e3:.4f}" for v in row["reads"].values()) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=Path(__file__).resolve().parents[1] / "docs" / "benchmarks", quick="N = 500, 3 short repeats")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000, 128000])
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--seconds", type=float, default=0.3, help="wall seconds per repeat")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.repeats, args.seconds = [500], 3, 0.02
    command = "python benchmarks/bench_round_trip.py " + " ".join(argv if argv is not None else sys.argv[1:])
    rows = run(args.sizes, args.repeats, args.seconds)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "round_trip.md").write_text(markdown(rows, command))
    return 0


if __name__ == "__main__":
    sys.exit(main())
