"""LAMMPS ``pair_style eam/alloy`` as a yardstick, timed in one run with the numba backend and the CustomGBForce.

The kernel-density model is exactly the structure of an embedded-atom potential
(a density pass, one embedding function per particle, a force pass over a
half neighbour list), so LAMMPS computes the same model from a setfl table:

* density function ``rho(r) = w(r)``, Lucy's kernel of range rc, in nm^-3
  (tabulated against r in Angstrom, so LAMMPS's density is in nm^-3 too);
* pair term ``r phi(r) = 0``;
* embedding ``F(rho) = f_ex(Cw (rho + w(0)))`` in kcal/mol: the per-particle
  free energy of the Fluid with the self term a constant shift of the density
  (LAMMPS sums ``j != i`` only).

LAMMPS runs in ``units real`` (kcal/mol, Angstrom, fs, g/mol): energies in
kJ/mol are divided by 4.184, lengths in nm multiplied by 10. The script first
proves the yardstick computes the same model: energy and forces of LAMMPS
(``run 0``) against the numba backend in an OpenMM Context on the Reference
platform, on the benchmark configuration (``energy_rel_diff``, ``force_max_diff``).

Then, per N and Nc, on the same random configuration at the reference density
(Table 1 HDPE melt, Nm = 32, kt_rm = 1, 450 K; the positions of
``create_simulation(..., positions="random", seed=1)``), it times

* the CustomGBForce and the numba backend on OpenMM's CPU platform, 1 and 2
  threads (``build`` from bench_force.py: BrownianIntegrator, dt = 0.1 dt_crit),
  median ms per ``simulation.step(k)`` over repeats, the four taken round-robin;
* LAMMPS ``lmp -in in.time``, 1 MPI rank: ``eam/alloy``, ``eam/alloy/opt``, and
  ``eam/alloy/omp`` with 2 OpenMP threads (``-sf omp -pk omp 2``), integrator
  ``fix brownian`` (overdamped Euler-Maruyama, the same dt and friction), neighbour
  list rebuilt on every step with a 1 Angstrom skin (``neigh_modify every 1 delay 0 check no``,
  see SKIN_ANGSTROM for why):
  median of the ``Loop time`` of repeated ``run k`` commands after a warm-up run.

The table writer is ``openmm_kernelbd.export.lammps`` (``write_setfl``). LAMMPS is the
package's optional ``lammps`` extra (``pip install -e '.[lammps]'``); without it
the script makes its own virtual environment ``benchmarks/.venv-lammps``
(git-ignored through a ``.gitignore`` inside it)::

    python benchmarks/bench_lammps.py            # the full run, about 3 minutes
    python benchmarks/bench_lammps.py --quick --output /tmp/bench   # N = 500, Nc = 32
    python benchmarks/bench_lammps.py --check-only --quick           # agreement only

Writes ``lammps.md`` and ``lammps.csv`` to --output (docs/benchmarks by default).
"""

from __future__ import annotations

import datetime
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from openmm_kernelbd.export import lammps as lammps_input
from openmm_kernelbd.scripting import command_line, script_parser, write_csv

HERE = Path(__file__).resolve().parent
VENV = HERE / ".venv-lammps"
LAMMPS_REQUIREMENT = "lammps[mpi]==2025.7.22.4.0"

KJ_PER_KCAL = 4.184  # LAMMPS units real: kcal/mol (thermochemical calorie)
ANGSTROM_PER_NM = 10.0
#: LAMMPS's neighbour list: rebuilt on every step, so that it is exact whatever the skin.
#: At 0.1 dt_crit a particle moves 1.7 A per component per step and the largest single
#: step of 2000-16 000 particles is 7-10 A: the list this script used before (skin 3 A,
#: every 10 steps, check no) went stale within a step (LAMMPS counted every build as
#: dangerous), and a skin that covers the displacement (>= 2 x 10 A, checked every step)
#: holds 4-6 times the pairs and was slower than rebuilding every step
#: (docs/benchmarks/lammps_fair/, benchmarks/bench_lammps_fair.py).
SKIN_ANGSTROM = 1.0
NEIGH_EVERY = 1

#: setfl grid (openmm_kernelbd.export.lammps): Nr points for w(r) on [0, rc], Nrho points for F on
#: [0, RHO_MAX_FACTOR nr]: with these the LAMMPS energy matches the numba backend to 2e-13 - 1.4e-12
#: relative and the forces to <= 7e-8 of the largest force (docs/benchmarks/lammps.md);
#: even Nr = 100, Nrho = 200 gives 6e-8 in energy and 4e-5 in force at N = 500, Nc = 32.
N_R, N_RHO, RHO_MAX_FACTOR = lammps_input.N_R, lammps_input.N_RHO, lammps_input.RHO_MAX_FACTOR

#: Tolerances the agreement test asserts, with a wide margin over the measured agreement.
ENERGY_RTOL = 1e-9
FORCE_RTOL = 1e-6  # max |F_lammps - F_numba| over max |F_numba|

LAMMPS_STYLES = (
    # label, extra lmp arguments, OMP_NUM_THREADS
    ("lammps_eam", [], 1),
    ("lammps_eam_opt", ["-sf", "opt"], 1),
    ("lammps_eam_omp", ["-sf", "omp", "-pk", "omp", "2"], 2),
)


# -- the LAMMPS environment ------------------------------------------------------
def lmp_executable(create: bool = True) -> Path | None:
    """The 'lammps' extra's ``lmp`` if installed, else ``benchmarks/.venv-lammps/bin/lmp``; with
    ``create``, make that venv and install LAMMPS if missing."""
    installed = lammps_input.lammps_executable()  # the package's 'lammps' extra, when installed
    if installed is not None:
        return installed
    lmp = VENV / "bin" / "lmp"
    if lmp.exists() or not create:
        return lmp if lmp.exists() else None
    print(f"creating {VENV} and installing {LAMMPS_REQUIREMENT} (once) ...", flush=True)
    subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
    (VENV / ".gitignore").write_text("*\n")  # keep the venv out of git without touching .gitignore
    subprocess.run([str(VENV / "bin" / "pip"), "install", "--quiet", LAMMPS_REQUIREMENT, "numpy"], check=True)
    if not lmp.exists():
        raise RuntimeError(f"{LAMMPS_REQUIREMENT} installed but {lmp} is missing")
    return lmp


def lammps_version(lmp: Path) -> str:
    out = subprocess.run([str(lmp), "-h"], capture_output=True, text=True).stdout
    match = re.search(r"Large-scale Atomic/Molecular Massively Parallel Simulator - (.+)", out)
    return match.group(1).strip() if match else "unknown"


# -- the model as LAMMPS input (the table writer lives in openmm_kernelbd.export.lammps) ----------
setfl_tables = lammps_input.setfl_tables
write_setfl = lammps_input.write_setfl


def write_data(path: Path, positions_nm: np.ndarray, box_nm: float, mass: float) -> None:
    lammps_input.write_data(path, positions_nm, box_nm, mass)


HEADER = """units real
atom_style atomic
boundary p p p
read_data data.lmp
pair_style eam/alloy
pair_coeff * * model.eam.alloy P
neighbor {skin} bin
neigh_modify every {every} delay 0 check no
"""


def run_lmp(lmp: Path, workdir: Path, script: str, extra=(), threads: int = 1) -> str:
    (workdir / "in.lmp").write_text(script)
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    done = subprocess.run(
        [str(lmp), "-in", "in.lmp", "-log", "none", "-nocite", *extra],
        cwd=workdir, env=env, capture_output=True, text=True,
    )  # fmt: skip
    if done.returncode != 0 or "ERROR" in done.stdout:
        raise RuntimeError(f"lmp failed ({done.returncode}):\n{done.stdout[-3000:]}\n{done.stderr[-2000:]}")
    return done.stdout


def lammps_energy_forces(lmp: Path, workdir: Path, n_particles: int):
    """Potential energy [kJ/mol] and forces [kJ/mol/nm] of data.lmp with model.eam.alloy (LAMMPS run 0)."""
    script = HEADER.format(skin=SKIN_ANGSTROM, every=NEIGH_EVERY) + (
        "thermo_style custom step pe\n"
        "run 0\n"
        'print "PE_KCAL $(pe:%.17g)"\n'
        "write_dump all custom forces.dump id fx fy fz modify sort id format float %.17g\n"
    )
    out = run_lmp(lmp, workdir, script)
    energy = float(re.search(r"^PE_KCAL (\S+)", out, re.M).group(1)) * KJ_PER_KCAL
    table = np.loadtxt(workdir / "forces.dump", skiprows=9)
    if len(table) != n_particles:
        raise RuntimeError("LAMMPS lost particles")
    return energy, table[:, 1:4] * (KJ_PER_KCAL * ANGSTROM_PER_NM)


def numba_energy_forces(model, positions_nm, box_nm):
    """The numba backend's energy [kJ/mol] and forces [kJ/mol/nm] in a Reference-platform Context."""
    import openmm
    import openmm.unit as unit

    system = model.create_system(len(positions_nm), box_nm * unit.nanometer, backend="numba")
    context = openmm.Context(system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions_nm)
    state = context.getState(getEnergy=True, getForces=True)
    energy = state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole)
    forces = state.getForces(asNumpy=True).value_in_unit(unit.kilojoule_per_mole / unit.nanometer)
    return energy, np.asarray(forces)


def max_density(model, positions_nm, box_nm) -> float:
    """Largest kernel density sum_{j != i} w(r_ij) [nm^-3], to check it lies inside the F table."""
    from scipy.spatial import cKDTree

    positions = np.mod(np.asarray(positions_nm, dtype=float), box_nm)
    pairs = cKDTree(positions, boxsize=box_nm).query_pairs(model.rc, output_type="ndarray")
    d = positions[pairs[:, 0]] - positions[pairs[:, 1]]
    d -= box_nm * np.round(d / box_nm)
    w = model.kernel.value(np.sqrt((d * d).sum(1)), model.rc)
    sums = np.bincount(pairs[:, 0], w, len(positions)) + np.bincount(pairs[:, 1], w, len(positions))
    return float(sums.max())


def agreement(model, positions_nm, box_nm, lmp: Path, workdir: Path, n_r: int = N_R, n_rho: int = N_RHO) -> dict:
    """LAMMPS (setfl table) against the numba backend (Reference platform) on one configuration."""
    workdir.mkdir(parents=True, exist_ok=True)
    rho_max = write_setfl(workdir / "model.eam.alloy", model, n_r, n_rho)
    write_data(workdir / "data.lmp", positions_nm, box_nm, model.fluid.mass)
    densest = max_density(model, positions_nm, box_nm)
    if densest >= rho_max:
        raise RuntimeError(f"a kernel density {densest:.4g} nm^-3 lies beyond the table's rho_max {rho_max:.4g}")
    e_lmp, f_lmp = lammps_energy_forces(lmp, workdir, len(positions_nm))
    e_nb, f_nb = numba_energy_forces(model, positions_nm, box_nm)
    df = np.abs(f_lmp - f_nb).max()
    return {
        "N": len(positions_nm), "Nc": round(model.n_neighbors), "n_r": n_r, "n_rho": n_rho,
        "energy_lammps": e_lmp, "energy_numba": e_nb,
        "energy_rel_diff": abs(e_lmp - e_nb) / abs(e_nb),
        "force_max_diff": float(df), "force_max": float(np.abs(f_nb).max()),
        "force_rel_diff": float(df / np.abs(f_nb).max()),
        "max_density": densest, "rho_max": rho_max,
    }  # fmt: skip


# -- timing ----------------------------------------------------------------------------
LOOP = re.compile(r"^Loop time of (\S+) on (\d+) procs for (\d+) steps with (\d+) atoms", re.M)
SECTION = re.compile(r"^(Pair|Neigh|Comm|Modify|Output|Other)\s*\|([^|]*)\|([^|]*)\|", re.M)  # name | min | avg |


def time_lammps(lmp: Path, workdir: Path, extra, threads: int, dt_fs: float, gamma: float, kelvin: float,
                steps: int, repeats: int, warmup: int) -> dict:  # fmt: skip
    """Median ms/step over ``repeats`` LAMMPS ``run steps`` commands after a warm-up run, and the breakdown."""
    script = HEADER.format(skin=SKIN_ANGSTROM, every=NEIGH_EVERY) + (
        f"timestep {dt_fs!r}\n"
        f"fix bd all brownian {kelvin!r} 4928459 gamma_t {gamma!r}\n"
        "thermo_style custom step pe\n"
        "thermo_modify format float %.10g\n"
        f"run {warmup}\n" + f"run {steps}\n" * repeats
    )
    out = run_lmp(lmp, workdir, script, extra, threads)
    loops = [(float(t), int(s)) for t, _, s, _ in LOOP.findall(out)]
    if len(loops) != repeats + 1:
        raise RuntimeError(f"expected {repeats + 1} Loop time lines:\n{out[-3000:]}")
    samples = [t / s for t, s in loops[1:]]
    last = out[out.rfind("Loop time of") :]
    breakdown = {name.lower(): float(avg) / steps for name, _, avg in SECTION.findall(last) if avg.strip()}
    energies = re.findall(r"^\s+\d+\s+(\S+)\s*$", out, re.M)  # thermo lines: step pe
    return {"per_step": statistics.median(samples), "samples": samples, "steps": steps,
            "breakdown": breakdown, "final_pe_kcal": float(energies[-1]) if energies else math.nan}  # fmt: skip


def _calibrate(step, seconds: float) -> int:
    step(3)  # warm-up: first force call, JIT, buffers
    start = time.perf_counter()
    step(2)
    one = (time.perf_counter() - start) / 2
    return max(2, round(seconds / one))


def time_openmm_round_robin(simulations: dict, seconds: float, repeats: int) -> dict:
    """Median s/step of each simulation, the repeats taken in turn so load changes hit all alike."""
    steps = {key: _calibrate(sim.step, seconds) for key, sim in simulations.items()}
    samples = {key: [] for key in simulations}
    for _ in range(repeats):
        for key, sim in simulations.items():
            start = time.perf_counter()
            sim.step(steps[key])
            samples[key].append((time.perf_counter() - start) / steps[key])
    return {key: (statistics.median(s), steps[key], s) for key, s in samples.items()}


def run_case(n_particles, nc, threads, seconds, repeats, lmp, workroot, out=print):
    import openmm.unit as unit

    from bench_force import build
    from openmm_kernelbd.model import initial_positions

    rows = []
    load_before = os.getloadavg()[0]
    busy_before = other_processes()
    cpu_before, wall_before = cpu_snapshot(), time.perf_counter()
    simulations, model = {}, None
    for backend in ("customgb", "numba"):
        for t in threads:
            model, simulations[(backend, t)] = build(n_particles, nc, backend, t)
    simulation = next(iter(simulations.values()))
    box = simulation.topology.getPeriodicBoxVectors()[0][0].value_in_unit(unit.nanometer)
    positions = initial_positions(n_particles, box, method="random", seed=1)  # what build() set
    for sim in simulations.values():  # every code starts from this configuration
        start = sim.context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        if not np.allclose(start, positions, atol=1e-5):
            raise RuntimeError("the OpenMM simulations do not start from the benchmark configuration")
    workdir = workroot / f"N{n_particles}_Nc{nc}"
    check = agreement(model, positions, box, lmp, workdir)
    out(f"N={n_particles} Nc={nc}: E_lammps={check['energy_lammps']:.10g} E_numba={check['energy_numba']:.10g} "
        f"kJ/mol, rel diff {check['energy_rel_diff']:.2e}; max |dF| {check['force_max_diff']:.2e} kJ/mol/nm "
        f"({check['force_rel_diff']:.2e} of max |F|)")  # fmt: skip

    integrator = simulation.integrator
    dt_fs = integrator.getStepSize().value_in_unit(unit.femtosecond)
    gamma = integrator.getFriction().value_in_unit(unit.picosecond**-1) * model.fluid.mass / 1000.0  # g/mol/fs
    for t in threads:  # the numba force call alone, without OpenMM (same configuration, not moving)
        simulations[("numba_call", t)] = _ForceCall(model, positions, box, t)
    timed = time_openmm_round_robin(simulations, seconds, repeats)
    for (backend, t), (per_step, steps, samples) in timed.items():
        rows.append(_row(n_particles, nc, backend, t, per_step, steps, samples))
        out(f"N={n_particles:6d} Nc={nc:4d} {backend:15s} threads={t}: {1e3 * per_step:9.3f} ms/step")
    state = simulations[("numba", threads[0])].context.getState(getEnergy=True)
    check["pe_after_numba"] = state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole) / n_particles
    check["steps_numba"] = simulations[("numba", threads[0])].currentStep
    guess = timed[("numba", 1)][0]
    steps = max(NEIGH_EVERY, NEIGH_EVERY * round(seconds / guess / NEIGH_EVERY))
    breakdowns = {}
    for label, extra, t in LAMMPS_STYLES:
        if t not in threads:
            continue
        result = time_lammps(lmp, workdir, extra, t, dt_fs, gamma, model.fluid.kelvin, steps, repeats, warmup=NEIGH_EVERY * 2)
        rows.append(_row(n_particles, nc, label, t, result["per_step"], steps, result["samples"]))
        breakdowns[label] = result
        check.setdefault("pe_after_lammps", result["final_pe_kcal"] * KJ_PER_KCAL / n_particles)
        check.setdefault("steps_lammps", NEIGH_EVERY * 2 + steps * repeats)
        out(f"N={n_particles:6d} Nc={nc:4d} {label:15s} threads={t}: {1e3 * result['per_step']:9.3f} ms/step "
            f"(final pe {result['final_pe_kcal'] * KJ_PER_KCAL / n_particles:.4g} kJ/mol per particle)")  # fmt: skip
    busy = sorted(set(busy_before) | set(other_processes()))
    cpu_after, wall = cpu_snapshot(), time.perf_counter() - wall_before
    other_cores = (cpu_after[0] - cpu_before[0] - (cpu_after[1] - cpu_before[1])) / wall
    steal_cores = (cpu_after[2] - cpu_before[2]) / wall
    for row in rows:
        row["other_cores_busy"], row["steal_cores"] = other_cores, steal_cores
        row["load_before"], row["load_after"] = load_before, os.getloadavg()[0]
        row["other_busy_processes"] = "; ".join(busy)
    return rows, check, breakdowns


def cpu_snapshot() -> tuple[float, float, float]:
    """(all CPU seconds used on the machine, this process's and its finished children's, steal seconds)."""
    try:
        fields = [float(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except OSError:
        return math.nan, math.nan, math.nan
    tick = os.sysconf("SC_CLK_TCK")
    user, nice, system, _idle, _iowait, irq, softirq, steal = fields[:8]
    t = os.times()
    return (user + nice + system + irq + softirq) / tick, t.user + t.system + t.children_user + t.children_system, steal / tick


def other_processes(threshold: float = 20.0) -> list[str]:
    """Other processes using more than ``threshold`` % CPU now (what else competes for the cores)."""
    try:
        out = subprocess.run(["ps", "-eo", "pid,ppid,pcpu,args"], capture_output=True, text=True).stdout
    except OSError:
        return []
    mine = {os.getpid()}
    busy = []
    for line in out.splitlines()[1:]:
        pid, ppid, pcpu, args = line.split(None, 3)
        if int(pid) in mine or int(ppid) in mine or float(pcpu) < threshold:
            continue
        busy.append(" ".join(args.split()[:3])[:80])
    return busy


class _ForceCall:
    """``step(k)``: k calls of the numba backend's force on a fixed configuration, outside OpenMM."""

    def __init__(self, model, positions, box, threads):
        from openmm_kernelbd.forces.numba_eos import KernelDensityComputation

        self.computation = KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=threads)
        self.positions, self.box, self.cw = np.ascontiguousarray(positions), np.full(3, box), model.cw

    def step(self, k):
        for _ in range(k):
            self.computation.energy_and_forces(self.positions, self.box, self.cw)


def _row(n, nc, code, threads, per_step, steps, samples):
    return {"N": n, "Nc": nc, "code": code, "threads": threads, "ms_per_step": 1e3 * per_step,
            "ms_min": 1e3 * min(samples), "ms_max": 1e3 * max(samples),
            "particle_steps_per_s": n / per_step, "steps_per_repeat": steps, "repeats": len(samples)}  # fmt: skip


# -- report ---------------------------------------------------------------------------
CODES = [("customgb", 1), ("customgb", 2), ("numba", 1), ("numba", 2), ("numba_call", 1), ("numba_call", 2),
         ("lammps_eam", 1), ("lammps_eam_opt", 1), ("lammps_eam_omp", 2)]  # fmt: skip
TITLES = {"customgb": "CustomGBForce", "numba": "numba", "numba_call": "numba force call only", "lammps_eam": "LAMMPS eam/alloy",
          "lammps_eam_opt": "LAMMPS eam/alloy/opt", "lammps_eam_omp": "LAMMPS eam/alloy/omp"}  # fmt: skip


def markdown(rows, checks, breakdowns, info, command, quick, elapsed) -> str:
    ms = {(r["N"], r["Nc"], r["code"], r["threads"]): r["ms_per_step"] for r in rows}
    cases = sorted({(r["N"], r["Nc"]) for r in rows})
    codes = [c for c in CODES if any((n, nc, *c) in ms for n, nc in cases)]
    loads = {(r["N"], r["Nc"]): (r["load_before"], r["load_after"]) for r in rows}
    busy = {(r["N"], r["Nc"]): r["other_busy_processes"] for r in rows if r["other_busy_processes"]}
    others = {(r["N"], r["Nc"]): (r["other_cores_busy"], r["steal_cores"]) for r in rows}
    lines = [
        "# LAMMPS eam/alloy yardstick, timed beside the numba backend and the CustomGBForce",
        "",
        f"Made by `{command}` on {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC"
        + (" (quick smoke run, not a measurement)." if quick else f" ({elapsed:.0f} s wall)."),
        "",
        f"Machine: nproc = {info['nproc']}, CPU: {info['cpu']}; Python {info['python']}, OpenMM {info['openmm']}, "
        f"numba {info['numba']} (threading layer {info['numba_threading_layer']}), numpy {info['numpy']}; "
        f"LAMMPS {info['lammps']} (PyPI `{LAMMPS_REQUIREMENT}`, in `benchmarks/.venv-lammps`).",
        "",
        "Load average (1 min) before / after each case: "
        + ", ".join(f"{n}/{nc}: {a:.2f}/{b:.2f}" for (n, nc), (a, b) in sorted(loads.items()))
        + ". " + info.get("load_note", ""),
        "",
        "CPU used by everything but this benchmark during each case (machine CPU seconds from /proc/stat "
        "less this process's and its LAMMPS children's, per wall second; 1.0 = one core kept busy) and "
        "hypervisor steal: "
        + ", ".join(f"{n}/{nc}: {o:.2f} (steal {st:.2f})" for (n, nc), (o, st) in sorted(others.items())) + ". "
        "Other processes seen above 20 % CPU at the start or end of a case: "
        + ("; ".join(f"{n}/{nc}: {b}" for (n, nc), b in sorted(busy.items())) if busy else "none") + ".",
        "",
        "Scene: Table 1 HDPE melt (Nm = 32, kt_rm = 1, 450 K), NVT at the reference density "
        "n = 1.029 nm^-3, the same random start (seed 1) for every code. OpenMM: CPU platform, "
        "BrownianIntegrator, dt = 0.1 dt_crit, median ms per `simulation.step(k)`, the four OpenMM "
        "timings taken round-robin; 'threads' is the platform's 'Threads' (and the numba thread count). "
        "LAMMPS: `lmp -in` on 1 MPI rank, `units real`, the setfl table below, `fix brownian` "
        f"(overdamped Euler, same dt and friction), neighbour skin {SKIN_ANGSTROM:g} A rebuilt every {NEIGH_EVERY} step(s) "
        f"(`neigh_modify every {NEIGH_EVERY} delay 0 check no`), median of the `Loop time` of repeated `run k` "
        "after a warm-up run; /omp with `-sf omp -pk omp 2`. Both step times include the integrator; "
        "the numba step also includes OpenMM's PythonForce round trip (0.3-0.4 ms at N = 2000, "
        "1.2-1.4 ms at 16000, see bench_force.md).",
        "",
        "## Same model: LAMMPS against the numba backend",
        "",
        f"setfl table: Nr = {N_R} points for w(r) on [0, rc], Nrho = {N_RHO} points for F on "
        f"[0, {RHO_MAX_FACTOR:g} nr]; LAMMPS interpolates both with its cubic splines. Energy of the "
        "benchmark configuration from LAMMPS `run 0` and from the numba backend in an OpenMM Context "
        "on the Reference platform (double precision); forces compared particle by particle.",
        "",
        "| N / Nc | E numba [kJ/mol] | E LAMMPS [kJ/mol] | relative diff | max abs force diff [kJ/mol/nm] | max abs force | force diff / max force | max kernel density / table rho_max |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in checks:
        lines.append(
            f"| {c['N']} / {c['Nc']} | {c['energy_numba']:.10g} | {c['energy_lammps']:.10g} | {c['energy_rel_diff']:.1e} | "
            f"{c['force_max_diff']:.1e} | {c['force_max']:.4g} | {c['force_rel_diff']:.1e} | "
            f"{c['max_density']:.3f} / {c['rho_max']:.3f} |"
        )
    lines += ["", "## Time per step, ms (median; min-max of the repeats in the CSV)", ""]
    header = "| N / Nc |" + "".join(f" {TITLES[c]}, {t} thr |" for c, t in codes)
    header += (" numba / LAMMPS eam, 1 thr | numba / LAMMPS eam/opt, 1 thr | numba 2 thr / LAMMPS omp 2 thr |"
               " numba force call / LAMMPS eam, 1 thr | CustomGB / numba, 1 thr |")  # fmt: skip
    lines += [header, "|---|" + "---|" * (len(codes) + 5)]

    def ratio(a, b):
        return f"{a / b:.2f}" if a and b else "-"

    for n, nc in cases:
        line = f"| {n} / {nc} |" + "".join(
            f" {ms[(n, nc, c, t)]:.2f} |" if (n, nc, c, t) in ms else " - |" for c, t in codes
        )
        get = lambda c, t: ms.get((n, nc, c, t))  # noqa: E731
        line += f" {ratio(get('numba', 1), get('lammps_eam', 1))} | {ratio(get('numba', 1), get('lammps_eam_opt', 1))} |"
        line += f" {ratio(get('numba', 2), get('lammps_eam_omp', 2))} | {ratio(get('numba_call', 1), get('lammps_eam', 1))} |"
        line += f" {ratio(get('customgb', 1), get('numba', 1))} |"
        lines.append(line)
    best = {(r["N"], r["Nc"], r["code"], r["threads"]): r["ms_min"] for r in rows}
    lines += [
        "",
        "Best of the repeats (the least disturbed by other work on a shared machine), ms and ratios:",
        "",
        "| N / Nc | numba, 1 thr | LAMMPS eam, 1 thr | LAMMPS eam/opt, 1 thr | numba / LAMMPS eam, 1 thr | numba / LAMMPS eam/opt, 1 thr | numba, 2 thr | LAMMPS omp, 2 thr | numba 2 thr / LAMMPS omp 2 thr | CustomGB, 1 thr | CustomGB / numba, 1 thr |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n, nc in cases:
        b = lambda c, t: best.get((n, nc, c, t))  # noqa: E731
        f = lambda v: f"{v:.2f}" if v else "-"  # noqa: E731
        lines.append(
            f"| {n} / {nc} | {f(b('numba', 1))} | {f(b('lammps_eam', 1))} | {f(b('lammps_eam_opt', 1))} | "
            f"{ratio(b('numba', 1), b('lammps_eam', 1))} | {ratio(b('numba', 1), b('lammps_eam_opt', 1))} | "
            f"{f(b('numba', 2))} | {f(b('lammps_eam_omp', 2))} | {ratio(b('numba', 2), b('lammps_eam_omp', 2))} | "
            f"{f(b('customgb', 1))} | {ratio(b('customgb', 1), b('numba', 1))} |"
        )
    lines += [
        "",
        "'numba force call only': `KernelDensityComputation.energy_and_forces` on the fixed start "
        "configuration, outside OpenMM (no integrator, no PythonForce round trip, cell list rebuilt "
        "every call), to set beside LAMMPS's Pair + Neigh below. Particle-steps per second are in "
        "the CSV (`particle_steps_per_s`).",
        "",
        "Sanity of the dynamics (both start from the same random configuration and relax): "
        "potential energy per particle at the end of the timing, kJ/mol: "
        + ", ".join(
            f"{c['N']}/{c['Nc']}: OpenMM numba {c['pe_after_numba']:.4g} after {c['steps_numba']} steps, "
            f"LAMMPS {c['pe_after_lammps']:.4g} after {c['steps_lammps']}"
            for c in checks if "pe_after_lammps" in c
        ) + ".",
        "",
    ]
    if breakdowns:
        lines += [
            "## Where LAMMPS spends its step (last repeat, ms per step, from the MPI task timing breakdown)",
            "",
            "| N / Nc | style | Pair (both passes) | Neigh (list builds) | Comm (ghosts) | Modify (fix brownian) | Other |",
            "|---|---|---|---|---|---|---|",
        ]
        for (n, nc), per_style in sorted(breakdowns.items()):
            for label, result in per_style.items():
                b = result["breakdown"]
                cells = " | ".join(f"{1e3 * b.get(k, 0.0):.3f}" for k in ("pair", "neigh", "comm", "modify", "other"))
                lines.append(f"| {n} / {nc} | {TITLES[label]} | {cells} |")
        lines.append("")
    lines.append("")
    return "\n".join(lines)


def machine_info(lmp) -> dict:
    from bench_force import machine

    info = machine()
    info["lammps"] = lammps_version(lmp)
    return info


def main(argv=None) -> int:
    parser = script_parser(__doc__, out="docs/benchmarks", out_flag="--output", out_help="folder for lammps.md and lammps.csv", quick="N = 500, Nc = 32, one thread, few steps (seconds)")
    parser.add_argument("--check-only", action="store_true", help="only the LAMMPS/numba agreement, no timing")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--neighbors", type=int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=0.5, help="wall time of one repeat")
    parser.add_argument("--load-note", default="", help="a sentence on the machine's load, for the report")
    args = parser.parse_args(argv)
    if args.quick:
        args.sizes, args.neighbors, args.threads, args.repeats, args.seconds = [500], [32], [1], 3, 0.05
    sys.path.insert(0, str(HERE))  # bench_force
    lmp = lmp_executable(create=True)
    command = command_line(__file__, argv)
    start = time.perf_counter()
    rows, checks, breakdowns = [], [], {}
    with tempfile.TemporaryDirectory(prefix="bench_lammps_") as tmp:
        for n_particles in args.sizes:
            for nc in args.neighbors:
                if args.check_only:
                    checks.append(check_case(n_particles, nc, lmp, Path(tmp)))
                    print(checks[-1])
                    continue
                case_rows, check, breakdown = run_case(n_particles, nc, args.threads, args.seconds, args.repeats, lmp, Path(tmp))
                rows += case_rows
                checks.append(check)
                breakdowns[(n_particles, nc)] = breakdown
    if args.check_only:
        return 0
    info = machine_info(lmp)
    info["load_note"] = args.load_note
    text = markdown(rows, checks, breakdowns, info, command.strip(), args.quick, time.perf_counter() - start)
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / "lammps.md").write_text(text)
    write_csv(args.output / "lammps.csv", rows)
    print(text)
    return 0


def check_case(n_particles: int, nc: int, lmp: Path, workroot: Path, n_r: int = N_R, n_rho: int = N_RHO) -> dict:
    """The agreement check alone, on the benchmark configuration of (N, Nc)."""
    from openmm_kernelbd import KernelBDModel
    from openmm_kernelbd.model import initial_positions
    from openmm_kernelbd.scenes import hdpe_melt

    model = KernelBDModel(hdpe_melt(32, 1.0).fluid, n_neighbors=nc)
    box = model.box_length_for(n_particles).value_in_unit(model.cutoff.unit)
    positions = initial_positions(n_particles, box, method="random", seed=1)
    return agreement(model, positions, box, lmp, workroot / f"check_N{n_particles}_Nc{nc}", n_r, n_rho)


if __name__ == "__main__":
    sys.exit(main())
