"""The default scene (``kernelbd run``) in its quick mode, and the state reporter."""

import mdtraj
import numpy as np
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.cli import main
from openmm_kernelbd.running.reporters import COLUMNS, KernelStateReporter
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.workflows.measure import read_state
from reference import KG_M3, densities


def test_quick_default_scene_writes_its_outputs(tmp_path, capfd):
    assert main(["run", "--quick", "--no-progress", "--out", str(tmp_path)]) == 0
    captured = capfd.readouterr()  # file descriptors 1 and 2: what C code prints too
    printed = captured.out
    assert "dcdplugin" not in printed  # mdtraj's DCD reader prints these lines from C
    assert "Traceback" not in captured.err
    assert all(line.startswith("kernelbd: warning: ") for line in captured.err.splitlines())  # one line each, no source
    for name in ("state.csv", "trajectory.dcd", "topology.pdb", "summary.png", "summary.txt"):
        assert (tmp_path / name).stat().st_size > 0
    # The README's way to load the run: the PDB gives the topology and the box.
    traj = mdtraj.load(str(tmp_path / "trajectory.dcd"), top=str(tmp_path / "topology.pdb"))
    assert traj.n_atoms == 500 and traj.n_frames == 600 // 20
    for ratio in ("n_sim/n_eos", "kappa_sim/kappa_eos", "D_sim/D_Einstein"):
        assert ratio in printed
    state = read_state(tmp_path / "state.csv")
    assert list(state) == list(COLUMNS)
    assert state["step"][-1] == 600
    # The density column is N m / V: recompute it from the volume column.
    mass = 32 * 14.02658  # dalton, Nm = 32
    assert np.allclose(state["density_kg_m3"], 500 * mass / state["volume_nm3"] / KG_M3, rtol=1e-12)
    # NPT: the barostat moved the box.
    assert np.ptp(state["volume_nm3"]) > 0
    # Measured ratios are printed as "value ± error". The density agrees with the long run of
    # docs/hdpe/results.md (Nc = 128, 0.1 dt_crit, N = 2000, 20 000 steps: 0.9748 ± 0.0003)
    # within 4 of the quick run's own errors, inflated by 2 because 18 samples give 4 short
    # blocks (the run warns that its error is underestimated). Checked: without the self
    # term w(0) this run gives 1.035 ± 0.006, far outside.
    density_line = next(line for line in printed.splitlines() if line.startswith("n_sim/n_eos"))
    value, error = (float(x) for x in density_line.split("=")[1].split("±"))
    assert abs(value - 0.9748) < 4 * (2 * error + 0.0003)


def test_help_explains_the_knobs_in_the_papers_terms(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = capsys.readouterr().out
    for term in ("Nm", "Nc", "kt_rm", "dt_crit", "Table 1"):
        assert term in text


def test_bad_input_exits_with_a_message(tmp_path, capsys):
    # Nc = 5000 with 500 particles: the kernel reaches beyond half the box.
    assert main(["run", "--quick", "--nc", "5000", "--no-progress", "--out", str(tmp_path)]) == 2
    assert "below half the box" in capsys.readouterr().err
    assert main(["run", "--quick", "--kappa", "-1", "--no-progress", "--out", str(tmp_path)]) == 2
    assert "kt_rm must be a positive finite number, got -1.0" in capsys.readouterr().err


def test_blow_up_exits_with_a_message(tmp_path, capsys):
    assert main(["run", "--quick", "--nvt", "--nc", "64", "--dt", "2000", "--no-progress", "--out", str(tmp_path)]) == 2
    assert "blow-up" in capsys.readouterr().err


def test_reporter_densities_match_the_numpy_twin(tmp_path):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=64, cw=0.98)
    dynamics = BrownianDynamics(timestep=20 * u.picosecond, friction=scene.friction)
    simulation = model.create_simulation(400, dynamics, platform="Reference", positions="random")
    reporter = KernelStateReporter(tmp_path / "s.csv", 5, model)
    simulation.reporters.append(reporter)
    simulation.step(10)
    reporter.close()
    state = simulation.context.getState(getPositions=True, getEnergy=True)
    positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    box = state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer)[0][0]
    n = densities(positions, box, model.rc, 0.98)
    row = read_state(tmp_path / "s.csv")
    assert row["step"].tolist() == [5, 10]
    assert row["mean_kernel_density_nm3"][-1] == pytest.approx(n.mean(), rel=1e-12)
    assert row["max_kernel_density_nm3"][-1] == pytest.approx(n.max(), rel=1e-12)
    energy = state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole) / 400
    assert row["energy_per_particle_kj_mol"][-1] == pytest.approx(energy, rel=1e-12)


def test_advise_reads_the_committed_chart(capsys):
    # docs/accuracy_speed/chart.md: kappa within 10 % (kappa cannot be calibrated) is met only
    # with Cw and C_zeta calibration at the default density and diffusion tolerances; without
    # calibration only rows whose raw D is within 2 % (Leimkuhler-Matthews) remain.
    assert main(["advise"]) == 0
    tight = capsys.readouterr().out
    assert "calibration needed: Cw, C_zeta" in tight and "after calibration (Cw = " in tight
    assert main(["advise", "--compressibility-tol", "0.5", "--density-tol", "0.05", "--no-calibration"]) == 0
    loose = capsys.readouterr().out
    assert "calibration needed: none" in loose and "integrator leimkuhler-matthews" in loose
    assert main(["advise", "--compressibility-tol", "0.01"]) == 2
    assert "no measured setting" in capsys.readouterr().err

def test_advise_with_slip_springs_gives_the_stiffer_models_step(capsys):
    import re

    def dt(arguments):
        assert main(["advise", *arguments]) == 0
        out = capsys.readouterr().out
        return float(re.search(r"dt = ([0-9.e+-]+) ps", out).group(1)), out

    plain, _ = dt([])
    springs, out = dt(["--slip-springs", "--bond-length", "2.0"])
    assert springs < 0.9 * plain and "slip-springs" in out and "plain melt" in out
    assert main(["advise", "--bond-length", "-1"]) == 2
    assert "--bond-length must be a positive length in nm, got -1.0" in capsys.readouterr().err
