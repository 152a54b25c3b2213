"""The fault table's fast cases (benchmarks/faults.py, docs/faults.md), and the pieces behind them."""

import hashlib
import json
import sys
import warnings
from pathlib import Path

import mdtraj
import numpy as np
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel, scenes
from openmm_kernelbd.analysis.polymers import rouse_relaxation_times
from openmm_kernelbd.running.checkpoint import (
    CheckpointError, load_checkpoint, manifest_path, previous_path, resume, save_checkpoint,
)  # fmt: skip
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.workflows.advisor import chart_position, outside_chart, read_chart

sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))
import faults  # noqa: E402


def test_the_fast_cases_of_the_fault_table_behave_as_documented(tmp_path):
    rows = faults.run_cases(tmp_path, quick=True, progress=lambda line: None)
    assert len(rows) >= 30
    failed = [f"{probe}: {outcome.text}" for _, probe, _, outcome, _ in rows if not outcome.ok]
    assert not failed, "\n".join(failed)
    lost = {probe: outcome.nothing_lost for _, probe, _, outcome, _ in rows}
    assert lost["checkpoint truncated to 50 %"].startswith("nothing lost")
    assert lost["one byte of the checkpoint flipped"].startswith("nothing lost")


def _simulation(dt_ps=10.0, integrator="euler"):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=32)
    dynamics = BrownianDynamics(timestep=dt_ps * u.picosecond, friction=scene.friction, integrator=integrator)
    return model.create_simulation(200, dynamics, platform="Reference")


def test_the_manifest_describes_the_checkpoint_and_the_previous_one_is_kept(tmp_path):
    simulation, path = _simulation(), tmp_path / "c.chk"
    save_checkpoint(simulation, path)
    first = path.read_bytes()
    simulation.step(3)
    save_checkpoint(simulation, path)
    manifest = json.loads(manifest_path(path).read_text())
    data = path.read_bytes()
    assert (manifest["step"], manifest["bytes"], manifest["sha256"]) == (3, len(data), hashlib.sha256(data).hexdigest())
    assert manifest["simulation"]["particles"] == 200
    assert previous_path(path).read_bytes() == first
    assert json.loads(manifest_path(previous_path(path)).read_text())["step"] == 0
    # a damaged latest checkpoint is not rotated over the good previous one
    path.write_bytes(data[:100])
    simulation.step(2)
    save_checkpoint(simulation, path)
    assert previous_path(path).read_bytes() == first
    assert load_checkpoint(simulation, path) == 5


@pytest.mark.parametrize("damage, check", [
    (lambda b: b[: len(b) // 2], "size check"),
    (lambda b: b[:1000] + bytes([b[1000] ^ 1]) + b[1001:], "checksum check"),  # one bit
])  # fmt: skip
def test_a_damaged_checkpoint_is_refused_by_name_and_the_previous_offered(tmp_path, damage, check):
    simulation, path = _simulation(), tmp_path / "c.chk"
    save_checkpoint(simulation, path)
    simulation.step(4)
    save_checkpoint(simulation, path)
    path.write_bytes(damage(path.read_bytes()))
    with pytest.raises(CheckpointError, match=check):
        load_checkpoint(simulation, path)
    with pytest.raises(CheckpointError, match=rf"{check}.*previous checkpoint c.chk.prev \(step 0\) verifies"):
        resume(simulation, path)
    assert resume(simulation, path, previous=True) == 0


def test_resume_refuses_a_checkpoint_of_another_kind_of_simulation(tmp_path):
    path = tmp_path / "c.chk"
    save_checkpoint(_simulation(10.0), path)
    with pytest.raises(CheckpointError, match=r"timestep_ps 20.0 \(was 10.0\)"):
        resume(_simulation(20.0), path)
    assert resume(_simulation(10.0), tmp_path / "none.chk") is None  # no checkpoint at all: start at step 0
    # on the Reference platform both schemes are a BrownianIntegrator (LM at 0 K with its noise force):
    # the record's scheme tells them apart
    with pytest.raises(CheckpointError, match=r"scheme leimkuhler-matthews \(was euler\).*temperature_k 0.0 \(was 450.0\)"):
        resume(_simulation(10.0, "leimkuhler-matthews"), path)


def test_topology_names_species_and_chains_and_no_real_element(tmp_path):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=32, chi=0.1)
    topology = model.create_topology(40, 5.0 * u.nanometer, chain_length=10, species=[0, 1, 1, 0])
    top = mdtraj.Topology.from_openmm(topology)
    assert top.n_chains == 4 and top.n_bonds == 36
    assert top.select("resname B").tolist() == list(range(10, 30))
    assert top.select("resname A").tolist() == list(range(10)) + list(range(30, 40))
    assert {atom.element.symbol for atom in top.atoms} == {"VS"}  # mdtraj's virtual site, not a real atom


def test_the_advice_says_how_far_outside_the_chart_a_fluid_lies():
    chart = read_chart()
    chart_kt_r = chart[0]["kt_r"]
    assert {row["kt_r"] for row in chart} == {chart_kt_r}
    w100t = scenes.scene("W100t").fluid.reduced_compressibility
    line = chart_position(w100t, chart)[0]
    assert f"{chart_kt_r / w100t:.3g}x below" in line and outside_chart([line])
    assert not outside_chart(chart_position(hdpe_melt(32, 1.0).fluid.reduced_compressibility, chart, n_neighbors=128, dt_fraction=0.3))
    assert "4x above the chart's measured Nc" in chart_position(chart_kt_r, chart, n_neighbors=1024)[1]


def _shrinking_chains(tau_frames: float, n_frames: int = 40, n_chains: int = 4, beads: int = 8):
    """Straight chains whose first Rouse mode decays as exp(-t/tau) (times in frames of 1 ps)."""
    rng = np.random.default_rng(0)
    t = np.arange(n_frames)[:, None, None, None]
    directions = rng.normal(size=(1, n_chains, 1, 3))
    offsets = 5.0 * rng.uniform(size=(1, n_chains, 1, 3))
    beads_along = (np.arange(beads) - (beads - 1) / 2)[None, None, :, None]
    xyz = offsets + 0.3 * beads_along * directions * np.exp(-t / tau_frames)
    topology = mdtraj.Topology()
    for _ in range(n_chains):
        chain = topology.add_chain()
        for _ in range(beads):
            topology.add_atom("X", mdtraj.element.virtual, topology.add_residue("KBD", chain))
    return mdtraj.Trajectory(xyz.reshape(n_frames, -1, 3), topology)


def test_a_rouse_time_beyond_the_trajectory_is_warned_about():
    with pytest.warns(UserWarning, match=r"Rouse time of mode 1 is fitted .* the trajectory's 39 ps"):
        rouse_relaxation_times(_shrinking_chains(tau_frames=400.0), 1.0, [1])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rouse_relaxation_times(_shrinking_chains(tau_frames=8.0), 1.0, [1])
