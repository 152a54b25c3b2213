"""LAMMPS ``eam/alloy`` with a neighbour list that stays valid, against the numba backend, interleaved.

``bench_lammps.py`` reuses LAMMPS's neighbour list for 10 steps with a 3 A skin
(``neigh_modify every 10 delay 0 check no``). At 0.1 dt_crit a particle moves
about sigma = sqrt(2 kT dt/zeta) = 1.7 A per component per step, so within a
few steps some pairs closer than rc are missing from that list: LAMMPS then
computes a different (wrong) force and its times are optimistic. This script

1. **derives the skin**: it runs the numba backend a few steps and takes the
   largest single-step displacement d1 of any particle (beside the Gaussian
   prediction). With ``every 1 delay 0 check yes`` LAMMPS checks after every
   step and rebuilds once some particle has moved more than skin/2 since the
   last build; a build right after the previous one is counted as 'dangerous'
   (a particle crossed skin/2 in one step, so a check less often than every
   step would have missed pairs). A skin above 2 d1 keeps that count at 0.
2. **scans the neighbour settings** in LAMMPS (one instance each, the same
   configuration): the old one, the old one with ``check yes`` (its dangerous
   builds show how stale the list was), skins of ``--skin-factors`` x 2 d1 with
   ``every 1 check yes``, and a rebuild on every step (``every 1 check no``,
   exact by construction). CPU seconds per step, list builds, dangerous builds.
3. **times, interleaved in one process on one thread**, the numba backend's
   OpenMM step (CPU platform, ``Threads`` 1, BrownianIntegrator, dt = 0.1
   dt_crit) against LAMMPS (in-process through its Python module, 1 MPI rank,
   ``fix brownian``) with the fastest valid setting of step 2 (a dangerous count
   of 0, or the rebuild on every step), ``eam/alloy`` and ``eam/alloy/opt``:
   ``--repeats`` rounds, each code's ``k`` steps per round, CPU time
   (``time.process_time``) of each, medians and minima.

Run with ``NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1``::

    NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_lammps_fair.py --out docs/benchmarks/lammps_fair
    NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_lammps_fair.py --quick --out fair-quick

Writes ``lammps_fair.md`` and ``lammps_fair.csv`` to ``--out``.
"""

from __future__ import annotations

import ctypes
import datetime
import math
import os
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from openmm_kernelbd import units
from openmm_kernelbd.export import lammps as lammps_input
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scripting import command_line, script_parser, write_csv

HERE = Path(__file__).resolve().parent
KJ_PER_KCAL = 4.184
ANGSTROM_PER_NM = 10.0

#: The setting bench_lammps.py used (and docs/benchmarks/lammps.md reports).
OLD_SKIN_ANGSTROM, OLD_EVERY = 3.0, 10


def _load_lammps():
    """The ``lammps`` Python module, with the mpich wheel's libmpi loaded first.

    liblammps links libmpi.so.12, which the ``mpich`` wheel puts where the
    dynamic loader does not look (its ``lmp`` wrapper sets LD_LIBRARY_PATH for
    the executable); loading it by path with RTLD_GLOBAL lets liblammps find it.
    """
    try:
        from importlib import metadata

        # The versioned file (libmpi.so.12): its soname is the one liblammps asks for.
        libraries = [p for p in metadata.files("mpich") or [] if re.fullmatch(r"libmpi\.so\.\d+", p.name)]
        for library in libraries:
            ctypes.CDLL(str(library.locate()), mode=ctypes.RTLD_GLOBAL)
    except (metadata.PackageNotFoundError, OSError):
        pass  # a LAMMPS built without the wheel's MPI: let the import say what is missing
    import lammps

    return lammps


def scene(n_particles: int, nc: int, backend: str = "numba"):
    """The Simulation of a numba backend ('numba' or 'numba-mixed') on one thread and the model (bench_force.build)."""
    sys.path.insert(0, str(HERE))
    from bench_force import build

    return build(n_particles, nc, backend, 1)


def single_step_displacements(simulation, steps: int) -> np.ndarray:
    """Largest 3D displacement [nm] of any particle in each of ``steps`` single steps."""
    import openmm.unit as unit

    def positions():
        state = simulation.context.getState(getPositions=True)  # unwrapped: no enforcePeriodicBox
        return state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)

    largest = []
    before = positions()
    for _ in range(steps):
        simulation.step(1)
        after = positions()
        largest.append(float(np.sqrt(((after - before) ** 2).sum(axis=1)).max()))
        before = after
    return np.array(largest)


def expected_largest(sigma: float, n_samples: int) -> float:
    """The displacement a that one of ``n_samples`` 3D Gaussian steps (sigma per component) exceeds, on average.

    P(|r| > a) for a Maxwell (chi, 3 dof) variable, solved for P = 1/n_samples.
    """
    from scipy.special import gammaincc
    from scipy.optimize import brentq

    tail = lambda x: gammaincc(1.5, 0.5 * x * x) - 1.0 / n_samples  # noqa: E731
    return sigma * brentq(tail, 0.1, 20.0)


class Lammps:
    """One in-process LAMMPS instance on the benchmark configuration; ``step(k)`` runs k steps."""

    def __init__(self, module, folder: Path, skin: float, every: int, check: bool, dt_fs, gamma, kelvin, style_args=()):
        self.log = folder / f"log_{skin:.3f}_{every}_{int(check)}_{'_'.join(style_args) or 'plain'}.lammps"
        args = ["-log", str(self.log), "-screen", "none", "-nocite", *style_args]
        self.lmp = module.lammps(cmdargs=args)
        self.lmp.commands_string(
            f"units real\natom_style atomic\nboundary p p p\nread_data {folder / 'data.lmp'}\n"
            f"pair_style eam/alloy\npair_coeff * * {folder / 'model.eam.alloy'} P\n"
            f"neighbor {skin!r} bin\nneigh_modify every {every} delay 0 check {'yes' if check else 'no'}\n"
            f"timestep {dt_fs!r}\nfix bd all brownian {kelvin!r} 4928459 gamma_t {gamma!r}\n"
            "thermo_style custom step pe\nthermo 1000000\n"
        )
        self.runs = 0

    def step(self, k: int) -> None:
        self.lmp.command(f"run {k}")
        self.runs += 1

    def counts(self) -> tuple[int, int | None]:
        """(neighbour list builds, dangerous builds or None when not checked), summed over the runs."""
        text = self.log.read_text()
        builds = sum(int(x) for x in re.findall(r"^Neighbor list builds = (\d+)", text, re.M))
        danger = re.findall(r"^Dangerous builds = (\d+)", text, re.M)
        return builds, (sum(int(x) for x in danger) if danger else None)

    def close(self) -> None:
        self.lmp.close()


def cpu_per_step(step, k: int) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    step(k)
    return (time.process_time() - cpu) / k, (time.perf_counter() - wall) / k


def run_size(n_particles, nc, skin_factors, scan_steps, repeats, seconds, module, workroot, out=print, backend="numba"):
    import openmm.unit as unit

    from openmm_kernelbd.model import initial_positions

    rows = []
    model, simulation = scene(n_particles, nc, backend)
    box = simulation.topology.getPeriodicBoxVectors()[0][0].value_in_unit(unit.nanometer)
    positions = initial_positions(n_particles, box, method="random", seed=1)
    integrator = simulation.integrator
    dt_ps = integrator.getStepSize().value_in_unit(unit.picosecond)
    gamma_ps = integrator.getFriction().value_in_unit(unit.picosecond**-1)
    kt = units.R_KJ * model.fluid.kelvin  # kJ/mol, the constant the integrators use
    sigma = math.sqrt(2.0 * kt * dt_ps / (model.fluid.mass * gamma_ps))  # nm per component (zeta = m gamma)
    simulation.step(3)  # compile, size buffers
    largest = single_step_displacements(simulation, 10)
    d1 = float(largest.max())
    predicted = expected_largest(sigma, n_particles)
    # Over a longer run more particle-steps are drawn: the skin must cover the largest of them all.
    d1_run = expected_largest(sigma, n_particles * 2000)
    out(f"N = {n_particles}: sigma {10 * sigma:.3f} A/component, largest step {10 * d1:.2f} A "
        f"(predicted {10 * predicted:.2f} A per step, {10 * d1_run:.2f} A over 2000 steps)")

    folder = workroot / f"N{n_particles}"
    folder.mkdir(parents=True, exist_ok=True)
    lammps_input.write_setfl(folder / "model.eam.alloy", model)
    lammps_input.write_data(folder / "data.lmp", positions, box, model.fluid.mass)
    dt_fs = 1000.0 * dt_ps
    gamma = gamma_ps * model.fluid.mass / 1000.0  # g/mol/fs, fix brownian's gamma_t in units real
    lammps_args = (dt_fs, gamma, model.fluid.kelvin)

    base = 2.0 * ANGSTROM_PER_NM * max(d1_run, d1)  # the smallest skin with no dangerous build, A
    settings = [("old: skin 3 A, every 10, check no", OLD_SKIN_ANGSTROM, OLD_EVERY, False),
                ("old skin, every 10, check yes", OLD_SKIN_ANGSTROM, OLD_EVERY, True),
                ("rebuild every step: skin 1 A, every 1, check no", 1.0, 1, False),
                ("rebuild every step: skin 0.3 A, every 1, check no", 0.3, 1, False)]
    settings += [(f"skin {f:g} x 2 d1 = {f * base:.1f} A, every 1, check yes", f * base, 1, True) for f in skin_factors]
    scan = []
    load = os.getloadavg()[0]
    for label, skin, every, check in settings:
        instance = Lammps(module, folder, skin, every, check, *lammps_args)
        instance.step(every)  # set-up and warm-up
        start = time.process_time()
        instance.lmp.command("run 0")  # the set-up a run starts with, subtracted as below
        setup_cpu = time.process_time() - start
        cpu, wall = cpu_per_step(instance.step, scan_steps)
        cpu -= setup_cpu / scan_steps
        builds, danger = instance.counts()
        instance.close()
        record = {"N": n_particles, "Nc": nc, "phase": "scan", "code": "lammps_eam", "setting": label,
                  "skin_A": skin, "every": every, "check": check, "cpu_ms_median": 1e3 * cpu, "cpu_ms_min": 1e3 * cpu,
                  "wall_ms_median": 1e3 * wall, "steps": scan_steps + every, "setup_ms_median": 1e3 * setup_cpu, "neighbor_builds": builds,
                  "dangerous_builds": "not checked" if danger is None else danger,
                  "sigma_A": 10 * sigma, "d1_measured_A": 10 * d1, "d1_predicted_A": 10 * predicted,
                  "d1_run_predicted_A": 10 * d1_run, "load_before": load, "load_after": os.getloadavg()[0]}  # fmt: skip
        scan.append(record)
        out(f"  {label}: {1e3 * cpu:.2f} CPU ms/step, {builds} builds, dangerous {record['dangerous_builds']}")
    valid = [r for r in scan if r["dangerous_builds"] == 0 or (r["every"] == 1 and not r["check"])]
    best = min(valid, key=lambda r: r["cpu_ms_median"])
    out(f"  fastest valid setting: {best['setting']}")
    rows += scan

    # Interleaved: numba step, LAMMPS eam/alloy, LAMMPS eam/alloy/opt, in turn.
    codes = {"numba": simulation.step}
    lammps_instances = {}
    for name, style in (("lammps_eam", ()), ("lammps_eam_opt", ("-sf", "opt"))):
        instance = Lammps(module, folder, best["skin_A"], best["every"], best["check"], *lammps_args, style_args=style)
        instance.step(5)
        lammps_instances[name] = instance
        codes[name] = instance.step
    steps = {}
    for name, step in codes.items():
        one, _ = cpu_per_step(step, 2)
        steps[name] = max(10, round(seconds / one))  # >= 10: the set-up subtracted stays a small correction
    samples = {name: ([], []) for name in codes}
    # Every LAMMPS `run k` starts with a set-up (a list build and a force call) that
    # OpenMM's step(k) does not pay: its CPU time, from a `run 0` in each round, is
    # subtracted from that round's `run k`.
    setup = {name: [] for name in lammps_instances}
    load = os.getloadavg()[0]
    for _ in range(repeats):
        for name, step in codes.items():
            if name in lammps_instances:
                start = time.process_time()
                lammps_instances[name].lmp.command("run 0")
                setup[name].append(time.process_time() - start)
            cpu, wall = cpu_per_step(step, steps[name])
            if name in lammps_instances:
                cpu -= setup[name][-1] / steps[name]
            samples[name][0].append(cpu)
            samples[name][1].append(wall)
    load_after = os.getloadavg()[0]
    for name, (cpu, wall) in samples.items():
        builds, danger = lammps_instances[name].counts() if name in lammps_instances else (None, None)
        rows.append({"N": n_particles, "Nc": nc, "phase": "interleaved", "code": name,
                     "setting": best["setting"] if name != "numba" else "cell list rebuilt every step",
                     "skin_A": best["skin_A"] if name != "numba" else "", "every": best["every"] if name != "numba" else 1,
                     "check": best["check"] if name != "numba" else "",
                     "cpu_ms_median": 1e3 * statistics.median(cpu), "cpu_ms_min": 1e3 * min(cpu),
                     "wall_ms_median": 1e3 * statistics.median(wall), "steps": steps[name] * repeats,
                     "setup_ms_median": 1e3 * statistics.median(setup[name]) if name in setup else "",
                     "neighbor_builds": "" if builds is None else builds,
                     "dangerous_builds": "" if name == "numba" else ("not checked" if danger is None else danger),
                     "sigma_A": 10 * sigma, "d1_measured_A": 10 * d1, "d1_predicted_A": 10 * predicted,
                     "d1_run_predicted_A": 10 * d1_run, "load_before": load, "load_after": load_after})  # fmt: skip
        out(f"  {name}: {rows[-1]['cpu_ms_median']:.2f} CPU ms/step (min {rows[-1]['cpu_ms_min']:.2f})")
    for instance in lammps_instances.values():
        instance.close()
    return rows


def markdown(rows, command, machine, note, backend="numba") -> str:
    lines = [
        f"# LAMMPS eam/alloy with a valid neighbour list, against the {backend} backend",
        "",
        f"(The rows named `numba` are the `{backend}` backend's step.)" if backend != "numba" else "",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC.",
        "",
        f"Machine: {machine}. {note}",
        "",
        "Scene: Table 1 HDPE melt (Nm = 32, kt_rm = 1, 450 K), NVT at the reference density, the random "
        "start of seed 1, dt = 0.1 dt_crit, both codes on one thread (numba 1 thread, OpenMM CPU "
        "`Threads` 1; LAMMPS 1 MPI rank, in this process through its Python module). CPU time "
        "(`time.process_time`) per step; the numba step includes OpenMM's integrator and the "
        "PythonForce round trip, the LAMMPS step `fix brownian` and its neighbour builds.",
        "",
        "## The displacement and the skin",
        "",
        "| N | sigma per component [A] | largest single step, 10 steps measured [A] | predicted per step [A] | predicted over 2000 steps [A] |",
        "|---|---|---|---|---|",
    ]
    for n in sorted({r["N"] for r in rows}):
        r = next(r for r in rows if r["N"] == n)
        lines.append(f"| {n} | {r['sigma_A']:.3f} | {r['d1_measured_A']:.2f} | {r['d1_predicted_A']:.2f} | {r['d1_run_predicted_A']:.2f} |")
    lines += ["", "## Neighbour settings in LAMMPS eam/alloy (one instance each, consecutive, not interleaved)", "",
              "| N / Nc | setting | skin [A] | CPU ms/step (set-up subtracted) | set-up of a run, CPU ms | steps | list builds | dangerous builds | load before / after |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["phase"] == "scan":
            lines.append(f"| {r['N']} / {r['Nc']} | {r['setting']} | {r['skin_A']:.1f} | {r['cpu_ms_median']:.2f} | {r['setup_ms_median']:.2f} | {r['steps']} | "
                         f"{r['neighbor_builds']} | {r['dangerous_builds']} | {r['load_before']:.2f} / {r['load_after']:.2f} |")
    lines += ["", "## Interleaved, one thread: the numba backend against LAMMPS with the fastest valid setting", "",
              "| N / Nc | code | LAMMPS setting | CPU ms/step, median | CPU ms/step, min | wall ms/step, median | steps | set-up of a run, CPU ms (subtracted) | list builds | dangerous builds | numba / this (median) | numba / this (min) | load before / after |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["phase"] != "interleaved":
            continue
        numba = next(x for x in rows if x["phase"] == "interleaved" and x["N"] == r["N"] and x["code"] == "numba")
        ratio = "" if r["code"] == "numba" else f"{numba['cpu_ms_median'] / r['cpu_ms_median']:.2f}"
        ratio_min = "" if r["code"] == "numba" else f"{numba['cpu_ms_min'] / r['cpu_ms_min']:.2f}"
        lines.append(f"| {r['N']} / {r['Nc']} | {r['code']} | {r['setting']} | {r['cpu_ms_median']:.2f} | {r['cpu_ms_min']:.2f} | "
                     f"{r['wall_ms_median']:.2f} | {r['steps']} | {r['setup_ms_median'] if r['setup_ms_median'] == '' else format(r['setup_ms_median'], '.2f')} | {r['neighbor_builds']} | {r['dangerous_builds']} | {ratio} | {ratio_min} | "
                     f"{r['load_before']:.2f} / {r['load_after']:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = script_parser(__doc__, out=HERE.parent / "docs" / "benchmarks" / "lammps_fair", quick="N = 500, Nc = 32, few steps (seconds)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--nc", type=int, default=128)
    parser.add_argument("--skin-factors", type=float, nargs="+", default=[1.0, 1.5, 2.0],
                        help="skins to scan, in units of 2 d1 (d1 the largest single-step displacement)")
    parser.add_argument("--scan-steps", type=int, default=60, help="steps per setting in the scan")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=0.6, help="CPU seconds of one code's turn in a round")
    parser.add_argument("--load-note", default="", help="a sentence on the machine's load, for the report")
    parser.add_argument("--backend", default="numba", choices=["numba", "numba-mixed"], help="the package's backend to time")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.nc, args.scan_steps, args.repeats, args.seconds = [500], 32, 10, 3, 0.02
    module = _load_lammps()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_lammps_fair_") as tmp:
        for n in args.sizes:
            rows += run_size(n, args.nc, args.skin_factors, args.scan_steps, args.repeats, args.seconds, module, Path(tmp), backend=args.backend)
    note = f"1-min load average before / after each phase in the tables. {args.load_note}".strip()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "lammps_fair.md").write_text(markdown(rows, command_line(__file__, argv).strip(), describe_machine(), note, args.backend))
    write_csv(args.out / "lammps_fair.csv", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
