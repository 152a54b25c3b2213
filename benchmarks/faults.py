"""The fault table: bad inputs and faults, and what the package does with each (docs/faults.md).

Each case makes one mistake or one fault (through the API or ``kernelbd``) and
checks the documented outcome: a clear error (for the CLI: exit code 2, one
``kernelbd: error:`` line, no traceback) raised before the first step, or the
documented correct behaviour. Where a fault hits a running job (a kill, a
damaged checkpoint, a full disk) the case also checks that nothing is lost: the
run resumes and its outputs hold every row once. The small systems run on
OpenMM's Reference platform (200 particles, Nc = 32)::

    python benchmarks/faults.py --out docs/faults.md      # every case, a few minutes
    python benchmarks/faults.py --quick                    # the fast cases (tests/test_faults.py)

``python benchmarks/faults.py --kill-at STEP kernelbd-arguments...`` is the
helper the SIGKILL cases start: ``kernelbd`` that SIGKILLs itself at STEP.
"""

from __future__ import annotations

import contextlib
import io
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import openmm
import openmm.unit as unit

from openmm_kernelbd.scripting import script_parser
from openmm_kernelbd import BrownianDynamics, KernelBDModel, cli
from openmm_kernelbd.forces.wall import FlatWall
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.running.checkpoint import previous_path
from openmm_kernelbd.running.runner import run
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability.estimate import critical_timestep
from openmm_kernelbd.stability.guard import SimulationBlowUp, StabilityGuard
from openmm_kernelbd.workflows.measure import measure_run

#: The small system of every case: 200 particles of the Table 1 melt, Nc = 32.
N, NC = 200, 32
#: A ``kernelbd run`` of that system: 200 steps, checkpoints at 100 and 200.
NPT_RUN = ["run", "--particles", str(N), "--nc", str(NC), "--steps", "200", "--report", "10", "--frames", "20",
           "--platform", "Reference", "--no-progress", "--checkpoint-every", "100", "--kappa-steps", "0"]  # fmt: skip
RUN = [*NPT_RUN, "--nvt"]
#: Multiples of the linear-stability estimate run under the guard (fast ones first).
TIMESTEP_FACTORS = (100.0, 1e6, 2.0, 5.0, 10.0, 1e4, 1e9)
FAST_FACTORS = (100.0, 1e6)
#: Steps within which the guard must stop a run (issue 21).
GUARD_STEPS = 2000


@dataclass
class Outcome:
    ok: bool  # the documented behaviour happened
    text: str  # what happened, one line
    nothing_lost: str = ""  # where it holds: how the run's data survived


CASES: list[tuple[str, str, bool, object]] = []  # (group, probe, fast, function(work) -> Outcome)


def case(group: str, probe: str, fast: bool = True):
    def register(function):
        CASES.append((group, probe, fast, function))
        return function

    return register


# -- helpers --------------------------------------------------------------------


def kernelbd(*args) -> tuple[int, str, str]:
    """``kernelbd`` in this process: exit code, stdout, stderr (an escaped exception is a traceback)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main([str(a) for a in args])
        except SystemExit as exit_:  # argparse's own errors
            code = exit_.code
        except BaseException:  # noqa: BLE001 - the case reports it as a traceback
            traceback.print_exc()
            code = "traceback"
    return code, out.getvalue(), err.getvalue()


def clear_cli_error(args, *needles) -> Outcome:
    """Exit 2, exactly one error line naming ``needles``, no traceback."""
    code, _, err = kernelbd(*args)
    errors = [line for line in err.splitlines() if not line.startswith("kernelbd: warning:")]
    message = errors[0] if errors else "(nothing on stderr)"
    ok = code == 2 and len(errors) == 1 and "Traceback" not in err and all(n in message for n in needles)
    return Outcome(ok, f"exit {code}: {message}" if ok else f"exit {code}, stderr: {' | '.join(errors)[:300]}")


def clear_api_error(function, kind, *needles) -> Outcome:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            function()
    except kind as error:
        text = " ".join(str(error).split())
        return Outcome(all(n in text for n in needles), f"{type(error).__name__}: {text}")
    except Exception as error:  # noqa: BLE001
        return Outcome(False, f"the wrong error: {type(error).__name__}: {error}")
    return Outcome(False, "no error")


def melt(n_neighbors=NC, **model_options):
    scene = hdpe_melt(32, 1.0)
    return scene, KernelBDModel(scene.fluid, n_neighbors=n_neighbors, **model_options)


def small_simulation(factor: float = 0.1, pressure=None, **options):
    """The small melt at ``factor`` x the linear-stability estimate; (model, dynamics, simulation)."""
    scene, model = melt()
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction, pressure=pressure)
    dynamics = BrownianDynamics(timestep=factor * critical_timestep(model, probe), friction=scene.friction, pressure=pressure)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TimestepWarning of the large steps
        simulation = model.create_simulation(N, dynamics, platform="Reference", **options)
    return model, dynamics, simulation


def csv_steps(folder: Path) -> list[int]:
    return [int(line.split(",")[0]) for line in (folder / "state.csv").read_text().splitlines()[1:]]


def rows_once(folder: Path, last: int, every: int = 10) -> bool:
    return csv_steps(folder) == list(range(every, last + 1, every))


_BASE: dict[Path, Path] = {}


def finished_run(work: Path, name: str) -> Path:
    """A copy of one finished 200-step run with checkpoints at 100 and 200 (made once per work folder)."""
    if work not in _BASE:
        base = work / "base"
        code, _, err = kernelbd(*RUN, "--out", base)
        if code != 0:
            raise RuntimeError(f"the base run failed: {err}")
        _BASE[work] = base
    folder = work / name
    shutil.copytree(_BASE[work], folder)
    return folder


def damaged_checkpoint_resumes(work: Path, name: str, damage, needle: str) -> Outcome:
    folder = finished_run(work, name)
    damage(folder / "checkpoint.chk")
    refused = clear_cli_error([*RUN, "--steps", 300, "--resume", "--out", folder], needle, "previous")
    if not refused.ok:
        return refused
    code, out, err = kernelbd(*RUN, "--steps", 300, "--resume", "previous", "--out", folder)
    resumed = code == 0 and "resumed from step 100" in out and rows_once(folder, 300)
    lost = "nothing lost: `--resume previous` continued from step 100; state.csv has rows 10-300 once each" if resumed else ""
    return Outcome(resumed, refused.text + (" | then `--resume previous`: resumed from step 100" if resumed else f" | resume previous failed: {err}"), lost)


# -- checkpoints and kills ------------------------------------------------------


@case("checkpoint", "checkpoint truncated to 50 %")
def truncated_checkpoint(work):
    def truncate(path):
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])

    return damaged_checkpoint_resumes(work, "truncated", truncate, "size check")


@case("checkpoint", "one byte of the checkpoint flipped")
def flipped_checkpoint(work):
    def flip(path):
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0xFF
        path.write_bytes(bytes(data))

    return damaged_checkpoint_resumes(work, "flipped", flip, "checksum check")


@case("checkpoint", "checkpoint's manifest deleted")
def missing_manifest(work):
    return damaged_checkpoint_resumes(work, "no-manifest", lambda path: path.with_name(path.name + ".json").unlink(), "no manifest")


@case("checkpoint", "--resume with no checkpoint in the folder")
def resume_without_checkpoint(work):
    code, out, err = kernelbd(*RUN, "--resume", "--out", work / "fresh")
    ok = code == 0 and "no checkpoint" in out and "starting at step 0" in out
    return Outcome(ok, "exit 0: 'no checkpoint in ...: starting at step 0', then the whole run" if ok else f"exit {code}: {err}")


@case("checkpoint", "checkpoint path in a missing folder (API)")
def checkpoint_in_missing_folder(work):
    model, dynamics, simulation = small_simulation()
    return clear_api_error(lambda: run(simulation, 10, StabilityGuard(model, dynamics), progress=False,
                                       checkpoint=work / "missing" / "c.chk", checkpoint_interval=5),
                           ValueError, "does not exist")  # fmt: skip


def sigkill_then_resume(work: Path, name: str, extra: list) -> Outcome:
    folder = work / name
    args = [*NPT_RUN, "--steps", 300, "--checkpoint-every", 150, *extra, "--out", folder]
    killed = subprocess.run([sys.executable, __file__, "--kill-at", "230", *map(str, args)], capture_output=True, text=True)
    if killed.returncode != -signal.SIGKILL:
        return Outcome(False, f"the run did not die by SIGKILL (exit {killed.returncode}): {killed.stderr[-300:]}")
    code, out, err = kernelbd(*args, "--resume")
    ok = code == 0 and "resumed from step 150" in out and rows_once(folder, 300)
    text = "SIGKILL at step 230; `--resume` resumed from step 150 (its checkpoint), cut state.csv and the DCD back to it"
    detail = ""
    if ok and "--nvt" in extra:
        whole = work / f"{name}-whole"
        kernelbd(*NPT_RUN, "--steps", 300, "--checkpoint-every", 150, *extra, "--out", whole)
        same = (whole / "state.csv").read_text() == (folder / "state.csv").read_text()
        ok = ok and same
        detail = "; state.csv identical, digit for digit, to the uninterrupted run's"
    lost = f"nothing lost: state.csv rows 10-300 once each{detail}" if ok else ""
    return Outcome(ok, text if ok else f"exit {code}: {err[-300:]}", lost)


@case("kill", "SIGKILL in an NVT run", fast=False)
def sigkill_nvt(work):
    return sigkill_then_resume(work, "kill-nvt", ["--nvt"])


@case("kill", "SIGKILL in an NPT run", fast=False)
def sigkill_npt(work):
    return sigkill_then_resume(work, "kill-npt", ["--pressure", "1"])


def _file_size_limit(limit: int):
    def set_limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return set_limit


def full_disk(work: Path, name: str, limit: int, needle: str, resumable_from: int | None) -> Outcome:
    folder = work / name
    args = [*RUN, "--steps", 400, "--out", folder]
    command = [sys.executable, "-c", "import sys; from openmm_kernelbd.cli import main; sys.exit(main())", *map(str, args)]
    done = subprocess.run(command, capture_output=True, text=True, preexec_fn=_file_size_limit(limit))
    errors = [line for line in done.stderr.splitlines() if not line.startswith("kernelbd: warning:")]
    ok = done.returncode == 2 and len(errors) == 1 and needle in errors[0] and "Traceback" not in done.stderr
    text = f"exit {done.returncode}: {errors[0] if errors else done.stderr[-200:]}"
    if not ok or resumable_from is None:
        return Outcome(ok, text)
    code, out, err = kernelbd(*args, "--resume")
    resumed = code == 0 and f"resumed from step {resumable_from}" in out and rows_once(folder, 400)
    lost = f"nothing lost: the checkpoint of step {resumable_from} verifies; `--resume` finished the run, rows 10-400 once each"
    return Outcome(resumed, text + (f" | `--resume` on a disk with room: resumed from step {resumable_from}" if resumed else f" | {err}"),
                   lost if resumed else "")


@case("disk", "full disk while writing the trajectory (file-size limit 20 kB)", fast=False)
def full_disk_trajectory(work):
    # 200 particles: a 12 kB checkpoint, 2.4 kB per DCD frame: the 8th frame (step 160) fails, after the checkpoint at 100
    return full_disk(work, "full-dcd", 20_000, "File too large", 100)


@case("disk", "full disk from the start (file-size limit 10 kB)", fast=False)
def full_disk_start(work):
    # topology.pdb (16 kB) is the first file past the limit: written before the first step
    return full_disk(work, "full-start", 10_000, "File too large", None)


# -- the guard ------------------------------------------------------------------


def guarded(factor: float) -> Outcome:
    model, dynamics, simulation = small_simulation(factor)
    start = time.process_time()
    try:
        run(simulation, GUARD_STEPS, StabilityGuard(model, dynamics), progress=False)
    except SimulationBlowUp as error:
        step = int(str(error).split("step")[1].split(":")[0])
        cause = str(error).split(": ", 1)[1].split(". Time step")[0]
        return Outcome(step <= GUARD_STEPS, f"SimulationBlowUp at step {step} ({cause})")
    return Outcome(False, f"ran {GUARD_STEPS} steps without a word ({time.process_time() - start:.0f} s)")


for _factor in TIMESTEP_FACTORS:
    case("guard", f"dt = {_factor:g} x the estimate, guarded run of {GUARD_STEPS} steps", fast=_factor in FAST_FACTORS)(
        lambda work, f=_factor: guarded(f))


@case("guard", "NaN forces (an external force sqrt(-1) switched on)")
def nan_forces(work):
    model, dynamics, simulation = small_simulation()
    poison = openmm.CustomExternalForce("sqrt(-1 - x*x)")  # NaN energy and forces for every particle
    for i in range(N):
        poison.addParticle(i, [])
    simulation.system.addForce(poison)
    simulation.context.reinitialize(preserveState=True)
    return clear_api_error(lambda: run(simulation, 500, StabilityGuard(model, dynamics), progress=False), SimulationBlowUp, "NaN")


@case("guard", "guard=None (API)")
def unguarded(work):
    model, dynamics, simulation = small_simulation()
    run(simulation, 20, None, progress=False)
    bad = clear_api_error(lambda: run(simulation, 5, "a guard", progress=False), TypeError, "StabilityGuard or None")
    ok = simulation.currentStep == 20 and bad.ok
    return Outcome(ok, "runs unguarded (NaN checks only); any other non-guard: " + bad.text)


@case("guard", "P = -1000 atm (NPT, 0.1 of the estimate)")
def negative_pressure(work):
    return clear_cli_error(["run", "--particles", N, "--nc", NC, "--steps", 1000, "--platform", "Reference", "--no-progress",
                            "--pressure", -1000, "--kappa-steps", 0, "--out", work / "tension"],
                           "blow-up", "check the state point", "P = -1000 atm")  # fmt: skip


@case("guard", "box_length = 1e4 nm (API, CPU platform)", fast=False)
def huge_box(work):
    scene, model = melt()
    dynamics = BrownianDynamics(timestep=10 * unit.picosecond, friction=scene.friction)
    simulation = model.create_simulation(N, dynamics, box_length=1e4 * unit.nanometer, platform="CPU")
    return clear_api_error(lambda: run(simulation, 10, StabilityGuard(model, dynamics), progress=False), MemoryError, "allocate")


# -- bad inputs, API ------------------------------------------------------------


@case("input", "positions as a bare array (Å taken for nm)")
def bare_positions(work):
    scene, model = melt()
    dynamics = BrownianDynamics(timestep=10 * unit.picosecond, friction=scene.friction)
    x = np.random.default_rng(1).uniform(0, 60, (N, 3))  # Å
    return clear_api_error(lambda: model.create_simulation(N, dynamics, positions=x, platform="Reference"),
                           TypeError, "* unit.nanometer")


@case("input", "bond_length = 0 nm")
def zero_bond(work):
    scene, model = melt()
    dynamics = BrownianDynamics(timestep=10 * unit.picosecond, friction=scene.friction)
    return clear_api_error(lambda: model.create_simulation(N, dynamics, chain_length=10, bond_length=0 * unit.nanometer,
                                                           platform="Reference"), ValueError, "bond length must be positive")


@case("input", "n_neighbors = 0.5")
def half_neighbor(work):
    return clear_api_error(lambda: melt(n_neighbors=0.5), ValueError, "fewer than 1 ideal neighbour")


@case("input", "measure_run(steps=0)")
def zero_steps(work):
    scene, model = melt()
    dynamics = BrownianDynamics(timestep=10 * unit.picosecond, friction=scene.friction)
    return clear_api_error(lambda: measure_run(model, dynamics, N, 0, work / "zero", platform="Reference"), ValueError, "n_steps")


@case("input", "a wall with NPT")
def wall_npt(work):
    scene, base = melt()
    _, model = melt(wall=FlatWall(affinity=0.0, half_thickness=0.5 * base.rc * unit.nanometer))
    dynamics = BrownianDynamics(timestep=10 * unit.picosecond, friction=scene.friction, pressure=1 * unit.atmosphere)
    return clear_api_error(lambda: model.create_simulation(N, dynamics, platform="Reference"), ValueError, "NPT")


@case("input", "a wall's default (lattice) start")
def wall_start(work):
    scene, base = melt()
    wall = FlatWall(affinity=0.0, half_thickness=0.5 * base.rc * unit.nanometer)
    _, model = melt(wall=wall)
    dynamics = BrownianDynamics(timestep=10 * unit.picosecond, friction=scene.friction)
    box = (6 * base.rc, 6 * base.rc, 6 * base.rc) * unit.nanometer
    z = model.create_simulation(N, dynamics, box_length=box, platform="Reference").context.getState(
        getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)[:, 2]
    inside = float(np.mean((z < wall.h) | (z > 6 * base.rc - wall.h)))
    return Outcome(inside == 0.0, f"{100 * inside:.3g} % of the particles start inside the solid (|z| < h)")


@case("input", "a blend's topology in mdtraj (residue names, element)")
def blend_topology(work):
    import mdtraj

    from openmm_kernelbd.workflows.measure import write_topology_pdb

    scene, model = melt(chi=0.1)
    dynamics = BrownianDynamics(timestep=10 * unit.picosecond, friction=scene.friction)
    species = [0] * (N // 2) + [1] * (N // 2)
    simulation = model.create_simulation(N, dynamics, species=species, platform="Reference")
    write_topology_pdb(simulation, work / "blend.pdb")
    top = mdtraj.load(str(work / "blend.pdb")).topology
    a, b = len(top.select("resname A")), len(top.select("resname B"))
    elements = sorted({atom.element.name for atom in top.atoms})
    ok = a == b == N // 2 and "phosphorus" not in elements
    return Outcome(ok, f"resname A: {a} atoms, resname B: {b}; mdtraj reads the element as {', '.join(elements)}")


# -- bad inputs, CLI ------------------------------------------------------------

QUICK = ["run", "--quick", "--no-progress"]
for _args, _needles in (
    (["--frames", "0"], ["--frames must be a positive number, got 0"]),
    (["--report", "0"], ["--report must be a positive number, got 0"]),
    (["--frames", "1000", "--steps", "200", "--report", "10"], ["give 0 trajectory frames"]),
    (["--steps", "300", "--report", "50"], ["give 6 rows", "at least 20"]),
    (["--platform", "Bogus"], ["not available here", "Reference"]),
    (["--platform", "CUDA"] if "CUDA" not in cli.platform_names() else ["--platform", "Nope"], ["not available here"]),
    (["--out", "/proc/x"], ["cannot create the folder"]),
    (["--nvt", "--pressure", "500"], ["give one or the other"]),
    (["--nc", "0.5"], ["fewer than 1 ideal neighbour"]),
    (["--dt", "0"], ["time step must be positive"]),
    (["--particles", "-3"], ["--particles must be a positive number, got -3"]),
    (["--checkpoint-every", "0"], ["--checkpoint-every must be a positive number"]),
):
    case("cli", f"kernelbd run --quick {' '.join(_args)}")(
        lambda work, a=_args, n=_needles: clear_cli_error([*QUICK, *a, *([] if "--out" in a else ["--out", work / "q"])], *n))


@case("cli", "kernelbd run --out <an existing file>")
def out_is_a_file(work):
    (work / "a-file").write_text("")
    return clear_cli_error([*QUICK, "--out", work / "a-file"], "is a file, not a folder")


@case("cli", "kernelbd run --quick --steps 100 --particles 300 (explicit options win)")
def explicit_over_quick(work):
    code, out, err = kernelbd("run", "--quick", "--steps", 100, "--particles", 300, "--report", 5, "--frames", 5,
                              "--kappa-steps", 0, "--no-progress", "--platform", "Reference", "--nc", NC, "--out", work / "explicit")
    ok = code == 0 and "N = 300" in out and "100 steps" in out
    return Outcome(ok, "runs N = 300 for 100 steps, as asked" if ok else f"exit {code}: {out[:200]} {err[-200:]}")


@case("cli", "kernelbd advise --scene W100t (outside the chart)")
def advise_outside(work):
    code, out, err = kernelbd("advise", "--scene", "W100t")
    line = next((line for line in out.splitlines() if line.startswith("kt_r")), "")
    return Outcome(code == 0 and "outside the chart" in line and "48.9x below" in line, line or f"exit {code}: {err}")


@case("cli", "kernelbd run --quick: stdout", fast=False)
def quick_stdout(work):
    command = [sys.executable, "-c", "import sys; from openmm_kernelbd.cli import main; sys.exit(main())", *QUICK, "--out", str(work / "quick")]
    done = subprocess.run(command, capture_output=True, text=True)
    noise = [line for line in done.stdout.splitlines() if "dcdplugin" in line]
    sources = [line for line in done.stderr.splitlines() if line.startswith("  ") and not line.startswith("kernelbd")]
    ok = done.returncode == 0 and not noise and not sources and "Traceback" not in done.stderr
    return Outcome(ok, f"exit {done.returncode}; {len(noise)} dcdplugin lines on stdout; {len(sources)} source lines in the warnings")


# -- threads --------------------------------------------------------------------


@case("threads", "two threads where TBB cannot be loaded (the tbb wheel hidden)", fast=False)
def no_tbb(work):
    # A fresh process: numba fixes its layer when the first parallel function runs.
    code = (
        "import warnings\n"
        "from importlib import metadata\n"
        "found = metadata.files\n"
        "metadata.files = lambda name: [] if name == 'tbb' else found(name)\n"
        "import numba, numpy as np, openmm.unit as unit\n"
        "from openmm_kernelbd import KernelBDModel\n"
        "from openmm_kernelbd.scenes import hdpe_melt\n"
        "model = KernelBDModel(hdpe_melt(32, 1.0).fluid, n_neighbors=32)\n"
        "simulation = model.create_simulation(600, __import__('openmm_kernelbd').BrownianDynamics("
        "timestep=10 * unit.picosecond, friction=hdpe_melt(32, 1.0).friction), platform_properties={'Threads': '2'})\n"
        "simulation.step(20)\n"
        "print('layer', numba.threading_layer())\n"
    )
    environment = {k: v for k, v in os.environ.items() if k not in ("NUMBA_THREADING_LAYER", "LD_LIBRARY_PATH")}
    done = subprocess.run([sys.executable, "-c", code], env=environment, capture_output=True, text=True)
    layer = done.stdout.split()[-1] if done.stdout.split() else "?"
    warned = [line for line in done.stderr.splitlines() if "RuntimeWarning" in line]
    ok = done.returncode == 0 and (layer != "workqueue" or (len(warned) == 1 and "workqueue threading layer" in warned[0]))
    text = f"runs on numba's {layer}; " + (warned[0].split("RuntimeWarning: ")[-1] if warned else "no warning")
    return Outcome(ok, text)


# -- the table ------------------------------------------------------------------


def run_cases(work: Path, quick: bool, progress=print) -> list[tuple[str, str, bool, Outcome, float]]:
    rows = []
    for group, probe, fast, function in CASES:
        if quick and not fast:
            continue
        start = time.perf_counter()
        try:
            outcome = function(work)
        except Exception as error:  # noqa: BLE001 - a case that crashes is a failed row, not a crashed table
            outcome = Outcome(False, f"the case crashed: {type(error).__name__}: {error}")
        seconds = time.perf_counter() - start
        outcome.text = outcome.text.replace(str(work), "WORK")  # no paths of this machine in the table
        rows.append((group, probe, fast, outcome, seconds))
        progress(f"{'ok  ' if outcome.ok else 'FAIL'} [{seconds:5.1f} s] {group}: {probe}: {outcome.text[:160]}")
    return rows


def table(rows, command: str, load) -> str:
    lines = [
        "# Fault table",
        "",
        f"Command: `{command}`  ",
        f"Machine: {describe_machine()}; load average {load[0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the end "
        "(shared with other jobs: the times are indicative)  ",
        "WORK is the table's temporary folder.  ",
        "Generated by `benchmarks/faults.py`; `tests/test_faults.py` runs its fast cases. Each row makes one mistake or "
        "fault and checks the documented outcome: for the CLI, exit code 2, one `kernelbd: error:` line and no traceback, "
        "before the first step; for faults in a running job, that the run resumes with nothing lost. System: the Table 1 "
        f"melt, {N} particles, Nc = {NC}, Reference platform.",
        "",
        "| group | probe | outcome | nothing lost | as documented | s |",
        "|---|---|---|---|---|---|",
    ]
    for group, probe, _, outcome, seconds in rows:
        text = outcome.text.replace("|", "/")
        lines.append(f"| {group} | {probe} | {text} | {outcome.nothing_lost or '-'} | {'yes' if outcome.ok else '**no**'} | {seconds:.0f} |")
    return "\n".join(lines) + "\n"


def _kill_at(step: int, argv: list[str]) -> int:
    """``kernelbd argv`` whose Simulation SIGKILLs this process at ``step``: no clean-up, files as they are."""

    class KillSwitch:
        def describeNextReport(self, simulation):
            return {"steps": max(step - simulation.currentStep, 1), "periodic": None, "include": []}

        def report(self, simulation, state):
            if simulation.currentStep >= step:
                os.kill(os.getpid(), signal.SIGKILL)

    build = KernelBDModel.create_simulation

    def create_simulation(self, *args, **kwargs):
        simulation = build(self, *args, **kwargs)
        simulation.reporters.append(KillSwitch())
        return simulation

    KernelBDModel.create_simulation = create_simulation
    return cli.main(argv)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--kill-at"]:
        return _kill_at(int(argv[1]), argv[2:])
    parser = script_parser(__doc__, out_help="write the table here (markdown)", quick="only the fast cases")
    args = parser.parse_args(argv)
    load = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="kernelbd-faults-") as work:
        rows = run_cases(Path(work), args.quick)
    command = "python benchmarks/faults.py" + (" --quick" if args.quick else "") + (f" --out {args.out}" if args.out else "")
    text = table(rows, command, load)
    if args.out is not None:
        args.out.write_text(text)
    failed = [probe for _, probe, _, outcome, _ in rows if not outcome.ok]
    print(f"{len(rows) - len(failed)} of {len(rows)} cases as documented" + (f"; not: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
