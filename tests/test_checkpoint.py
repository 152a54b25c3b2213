"""Checkpoint and resume: a run killed with SIGKILL and resumed equals one that was never killed.

The kill test runs ``kernelbd run`` in a subprocess (tests/kill_at_step.py)
that SIGKILLs itself mid-run, after its checkpoint and after it has written
CSV rows and DCD frames past it, then resumes it with ``--resume``.
"""

import json
import struct
import subprocess
import sys
import warnings
from pathlib import Path

import mdtraj
import numpy as np
import openmm.app as app
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel, cli
from openmm_kernelbd.gaussians import GENERATOR
from openmm_kernelbd.running.checkpoint import (
    CheckpointError,
    check_record,
    dcd_layout,
    load_checkpoint,
    manifest_path,
    save_checkpoint,
    truncate_csv,
    truncate_dcd,
)
from openmm_kernelbd.running.runner import run
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability.guard import StabilityGuard

KILL_AT_STEP = Path(__file__).with_name("kill_at_step.py")
#: 2S = 300 steps, the checkpoint at S = 150 (a multiple of the barostat interval 25), killed at 230.
RUN = ["run", "--particles", "200", "--nc", "32", "--steps", "300", "--report", "10", "--frames", "20",
       "--platform", "Reference", "--no-progress", "--checkpoint-every", "150"]  # fmt: skip
KILL_STEP = 230


def _killed_then_resumed(out: Path, extra: list[str]) -> None:
    done = subprocess.run([sys.executable, str(KILL_AT_STEP), str(KILL_STEP), *RUN, *extra, "--out", str(out)], capture_output=True, text=True)
    assert done.returncode == -9, f"the run was meant to die by SIGKILL:\n{done.stdout}\n{done.stderr}"
    rows = (out / "state.csv").read_text().splitlines()
    assert int(rows[-1].split(",")[0]) > 150, "the killed run should have written rows past its checkpoint"
    assert dcd_layout(out / "trajectory.dcd")["frames"] > 150 // 20
    assert cli.main([*RUN, *extra, "--out", str(out), "--resume"]) == 0


def _frames(path: Path) -> np.ndarray:
    layout = dcd_layout(path)
    raw = path.read_bytes()[layout["header"] :]
    assert len(raw) == layout["frames"] * layout["frame"], "the header's frame count must match the frames in the file"
    return np.frombuffer(raw, dtype=np.uint8).reshape(layout["frames"], layout["frame"])


@pytest.mark.parametrize("integrator", ["euler", "leimkuhler-matthews"])
def test_a_killed_and_resumed_nvt_run_equals_an_uninterrupted_one(tmp_path, integrator):
    # LM on the Reference platform is the 0 K BrownianIntegrator with its noise force, whose
    # noise is keyed on the step count: the resumed run must draw the same R_n
    extra = ["--nvt", "--integrator", integrator]
    assert cli.main([*RUN, *extra, "--out", str(tmp_path / "whole")]) == 0
    _killed_then_resumed(tmp_path / "resumed", extra)
    whole, resumed = tmp_path / "whole", tmp_path / "resumed"
    assert (resumed / "state.csv").read_text() == (whole / "state.csv").read_text()  # every column, every digit
    np.testing.assert_array_equal(_frames(resumed / "trajectory.dcd"), _frames(whole / "trajectory.dcd"))
    assert len(_frames(whole / "trajectory.dcd")) == 300 // 20
    # the final positions, in double precision, from the checkpoints both runs wrote at step 300
    positions = []
    for folder in (whole, resumed):
        simulation = _cli_simulation(integrator)
        assert load_checkpoint(simulation, folder / "checkpoint.chk") == 300
        positions.append(simulation.context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(u.nanometer))
    np.testing.assert_array_equal(positions[0], positions[1])


def test_a_killed_and_resumed_npt_run_has_every_row_and_frame_once(tmp_path):
    """NPT continues without repeated or missing rows; not bitwise equal (OpenMM keeps the
    barostat's adaptive volume step out of its checkpoints, see docs/checkpoint.md). The NVT
    compressibility runs that follow the NPT run are skipped (--kappa-steps 0): they are not
    what resumes, and they took two thirds of this test's time."""
    _killed_then_resumed(tmp_path, ["--kappa-steps", "0"])
    steps = np.loadtxt(tmp_path / "state.csv", delimiter=",", skiprows=1)[:, 0]
    np.testing.assert_array_equal(steps, np.arange(10, 301, 10))
    frames = mdtraj.load_dcd(str(tmp_path / "trajectory.dcd"), top=mdtraj.Topology.from_openmm(_cli_simulation().topology))
    assert frames.n_frames == 15
    header = (tmp_path / "trajectory.dcd").read_bytes()[:24]
    assert struct.unpack("<4i", header[8:24]) == (15, 20, 20, 300)  # frames, first step, interval, last step


def _cli_simulation(integrator="euler"):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=32)
    dynamics = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction, integrator=integrator)
    return model.create_simulation(200, dynamics, platform="Reference")


def _small_simulation(pressure=None, integrator="euler"):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=32)
    dynamics = BrownianDynamics(timestep=10 * u.picosecond, friction=scene.friction, pressure=pressure, integrator=integrator)
    return model, dynamics, model.create_simulation(200, dynamics, platform="Reference")


def test_an_lm_checkpoint_names_its_noise_generator_and_a_resume_checks_it(tmp_path):
    _, _, simulation = _small_simulation(integrator="leimkuhler-matthews")
    path = tmp_path / "c.chk"
    save_checkpoint(simulation, path)
    manifest = manifest_path(path)
    record = json.loads(manifest.read_text())
    assert record["simulation"]["noise"] == GENERATOR
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_record(simulation, path)  # the same generator: silent
    del record["simulation"]["noise"]  # as written before the record named it (numpy's PCG64 then)
    manifest.write_text(json.dumps(record))
    with pytest.warns(RuntimeWarning, match="numpy's PCG64; it resumes with keyed_normals 1"):
        check_record(simulation, path)
    record["simulation"]["noise"] = "another generator"
    manifest.write_text(json.dumps(record))
    with pytest.raises(CheckpointError, match=r"changed: noise keyed_normals 1 .* \(was another generator\)"):
        check_record(simulation, path)
    _, _, euler = _small_simulation()
    save_checkpoint(euler, path)
    assert "noise" not in json.loads(manifest.read_text())["simulation"]  # Euler's noise is OpenMM's own


def test_run_saves_checkpoints_on_multiples_of_the_interval_and_at_the_end(tmp_path, monkeypatch):
    model, dynamics, simulation = _small_simulation()
    saved = []
    monkeypatch.setattr("openmm_kernelbd.running.runner.save_checkpoint", lambda sim, path: saved.append(sim.currentStep))
    run(simulation, 47, StabilityGuard(model, dynamics, interval=7), progress=False, checkpoint=tmp_path / "c.chk", checkpoint_interval=20)
    assert saved == [20, 40, 47]
    with pytest.raises(ValueError, match="both"):
        run(simulation, 5, StabilityGuard(model, dynamics), progress=False, checkpoint=tmp_path / "c.chk")


def test_npt_checkpoints_must_fall_on_barostat_steps(tmp_path):
    model, dynamics, simulation = _small_simulation(pressure=1 * u.atmosphere)
    with pytest.raises(ValueError, match="multiple of the barostat interval 25"):
        run(simulation, 10, StabilityGuard(model, dynamics), progress=False, checkpoint=tmp_path / "c.chk", checkpoint_interval=30)


def test_save_checkpoint_keeps_the_old_file_when_writing_fails(tmp_path):
    _, _, simulation = _small_simulation()
    path = tmp_path / "c.chk"
    save_checkpoint(simulation, path)
    good = path.read_bytes()
    simulation.step(3)

    class Broken:
        def __getattr__(self, name):
            return getattr(simulation, name)

        def saveCheckpoint(self, handle):
            handle.write(b"half a checkpoint")
            raise OSError("disk full")

    with pytest.raises(OSError):
        save_checkpoint(Broken(), path)
    assert path.read_bytes() == good
    assert load_checkpoint(simulation, path) == 0
    save_checkpoint(simulation, path)
    assert not path.with_name("c.chk.tmp").exists()  # renamed onto c.chk


def test_truncate_csv_drops_later_rows_and_a_half_written_line(tmp_path):
    path = tmp_path / "state.csv"
    path.write_text("step,x\n10,1.0\n20,2.0\n30,3.0\n40,4.")
    assert truncate_csv(path, 20) == 2
    assert path.read_text() == "step,x\n10,1.0\n20,2.0\n"
    path.write_text("step,x\n10,1.0\n20,2.0\n30,3.0\n40,4.")
    assert truncate_csv(path, 35) == 3  # the cut-off row 40 goes even though 40 > 35 anyway
    path.write_text("step,x\n10,1.0\n2")
    assert truncate_csv(path, 100) == 1


def test_truncate_dcd_then_append_continues_the_trajectory(tmp_path):
    """Frames written with OpenMM's DCDReporter, cut back and appended to, read back by mdtraj in order."""
    n, every = 5, 3
    topology = app.Topology()
    residue = topology.addResidue("X", topology.addChain())
    for _ in range(n):
        topology.addAtom("P", None, residue)
    topology.setPeriodicBoxVectors(np.eye(3) * 2.0 * u.nanometer)

    class Fake:  # what DCDReporter.report reads from a Simulation and a State
        def __init__(self):
            self.topology, self.integrator, self.currentStep = topology, type("I", (), {"getStepSize": lambda s: 1 * u.picosecond})(), 0

    class State:
        def __init__(self, x):
            self.x = x

        def getPositions(self, asNumpy=True):
            return self.x * u.nanometer

        def getPeriodicBoxVectors(self):
            return np.eye(3) * 2.0 * u.nanometer

    def positions(step):
        return np.full((n, 3), 0.01 * step) + np.arange(n)[:, None] * 0.1

    path, fake = tmp_path / "t.dcd", Fake()
    reporter = app.DCDReporter(str(path), every)
    for step in range(every, 10 * every + 1, every):  # frames at steps 3..30, 10 of them
        fake.currentStep = step
        reporter.report(fake, State(positions(step)))
    del reporter
    assert truncate_dcd(path, 13) == 4  # steps 3, 6, 9, 12 stay
    reporter = app.DCDReporter(str(path), every, append=True)
    for step in range(15, 22, every):  # steps 15, 18, 21
        fake.currentStep = step
        reporter.report(fake, State(positions(step)))
    del reporter
    frames = mdtraj.load_dcd(str(path), top=mdtraj.Topology.from_openmm(topology))
    expected = np.array([positions(s) for s in range(every, 22, every)], dtype=np.float32)
    np.testing.assert_allclose(frames.xyz, expected, atol=1e-6)
    assert dcd_layout(path)["frames"] == 7
    assert struct.unpack("<i", path.read_bytes()[20:24])[0] == 21  # last step in the header


def test_resume_refuses_other_options(tmp_path, capsys):
    out = ["--out", str(tmp_path)]
    assert cli.main([*RUN, "--nvt", "--steps", "300", "--checkpoint-every", "300", *out]) == 0
    assert cli.main([*RUN, "--nvt", "--steps", "300", "--seed", "2", "--resume", *out]) == 2
    assert "--seed 2 (was 1)" in capsys.readouterr().err
