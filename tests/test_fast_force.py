"""The numba backend (forces/numba_eos.py) against the CustomGBForce, the numpy twin and finite differences."""

import json
import os
import pickle
import platform
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import openmm
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel, forces
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation, kernel_density_python_force
from reference import energy_and_forces
from test_force import (
    CASES,
    REFERENCE_RTOL,
    SINGLE_FORCE_RTOL,
    SINGLE_RTOL,
    SL_DENSITY_FACTOR,
    build,
    configuration,
    openmm_energy_forces,
)

REPO = Path(__file__).resolve().parents[1]


def numba_energy_forces(model, positions, box, platform="Reference", cw=None, threads=None):
    """test_force.openmm_energy_forces with the numba backend."""
    return openmm_energy_forces(model, positions, box, platform, cw, backend="numba", threads=threads)


def computation(model, threads=None):
    return KernelDensityComputation(model.fluid, model.kernel, model.rc, threads)


def assert_forces_close(forces, reference, rtol=REFERENCE_RTOL):
    assert np.max(np.abs(forces - reference)) <= rtol * np.max(np.abs(reference))


# -- agreement --------------------------------------------------------------------------


@pytest.mark.parametrize("kind,nc,cw,jitter", CASES)
def test_matches_customgb_on_reference_and_the_numpy_twin(kind, nc, cw, jitter):
    # 400 particles: boxes of 2.4-3.7 rc, the grid path that picks images per pair.
    model, twin = build(kind, nc, cw)
    positions, box = configuration(model, 400, SL_DENSITY_FACTOR if jitter else 1.0, seed=nc, jitter=jitter)
    energy, forces, _ = numba_energy_forces(model, positions, box)
    gb_energy, gb_forces, _ = openmm_energy_forces(model, positions, box)
    ref_energy, ref_forces = energy_and_forces(positions, box, model.rc, cw, twin)
    assert energy == pytest.approx(gb_energy, rel=REFERENCE_RTOL)
    assert energy == pytest.approx(ref_energy, rel=REFERENCE_RTOL)
    assert_forces_close(forces, gb_forces)
    assert_forces_close(forces, ref_forces)


@pytest.mark.parametrize("kind,nc,cw,jitter", [CASES[1], CASES[4]])
def test_matches_the_twin_in_a_large_box(kind, nc, cw, jitter):
    # 2000 particles: 4-6 rc per edge, the grid path with one image per neighbour cell.
    model, twin = build(kind, nc, cw)
    positions, box = configuration(model, 2000, SL_DENSITY_FACTOR if jitter else 1.0, seed=2, jitter=jitter)
    energy, forces = computation(model).energy_and_forces(positions, [box] * 3, cw)
    ref_energy, ref_forces = energy_and_forces(positions, box, model.rc, cw, twin)
    assert energy == pytest.approx(ref_energy, rel=REFERENCE_RTOL)
    assert_forces_close(forces, ref_forces)


def test_orthorhombic_box_matches_customgb():
    model, twin = build("helfand", 32, 1.02)
    positions, box = configuration(model, 600, 1.0, seed=4)
    edges = box * np.array([0.8, 1.0, 1.25])  # every edge still above 2 rc
    assert np.all(edges > 2 * model.rc)
    positions = positions * edges / box
    energy, forces, _ = numba_energy_forces(model, positions, edges)
    ref_energy, ref_forces = energy_and_forces(positions, edges, model.rc, 1.02, twin)
    system = model.create_system(len(positions), float(edges.max()) * u.nanometer)
    context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName("Reference"))
    context.setPeriodicBoxVectors(*(openmm.Vec3(*row) for row in np.diag(edges)))
    context.setPositions(positions)
    gb_energy = context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole)
    assert energy == pytest.approx(ref_energy, rel=REFERENCE_RTOL)
    assert energy == pytest.approx(gb_energy, rel=REFERENCE_RTOL)
    assert_forces_close(forces, ref_forces)


def test_a_clumped_configuration_grows_the_pair_cache():
    # The cache is sized from the box density; particles packed into an eighth
    # of the box have 8x the pairs, so pass 1 must grow the cache and rerun.
    model, twin = build("helfand", 32, 1.0)
    positions, box = configuration(model, 500, 1.0, seed=6)
    positions = np.mod(positions, box) * 0.5
    calc = computation(model)
    energy, forces = calc.energy_and_forces(positions, [box] * 3, 1.0)
    ref_energy, ref_forces = energy_and_forces(positions, box, model.rc, 1.0, twin)
    assert energy == pytest.approx(ref_energy, rel=REFERENCE_RTOL)
    assert_forces_close(forces, ref_forces)


def test_coincident_particles_get_finite_forces():
    # Where the CustomGBForce gives NaN (w'(0) 0/0, force.py), the kernel's
    # w'(r)/r is a polynomial and the pair simply contributes nothing.
    model, twin = build("helfand", 32, 1.0)
    box = 5 * model.rc
    positions = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [1.5, 1.0, 1.0]])
    energy, forces = computation(model).energy_and_forces(positions, [box] * 3, 1.0)
    ref_energy, ref_forces = energy_and_forces(positions, box, model.rc, 1.0, twin)
    assert energy == pytest.approx(ref_energy, rel=REFERENCE_RTOL)
    assert np.all(np.isfinite(forces))
    assert_forces_close(forces, ref_forces)


@pytest.mark.parametrize("kind", ["helfand", "sanchez-lacombe"])
def test_forces_are_minus_energy_gradient(kind):
    model, _ = build(kind, 64, 0.99)
    positions, box = configuration(model, 300, SL_DENSITY_FACTOR, seed=3, jitter=0.25)
    calc = computation(model)
    _, forces = calc.energy_and_forces(positions, [box] * 3, 0.99)
    h = 1e-5  # nm; central differences have O(h^2) error ~1e-10 relative here
    rng = np.random.default_rng(0)
    for particle, axis in zip(rng.integers(0, len(positions), 6), rng.integers(0, 3, 6)):
        energies = []
        for sign in (+1, -1):
            moved = positions.copy()
            moved[particle, axis] += sign * h
            energies.append(calc.energy_and_forces(moved, [box] * 3, 0.99)[0])
        numerical = -(energies[0] - energies[1]) / (2 * h)
        assert numerical == pytest.approx(forces[particle, axis], rel=1e-6, abs=1e-6 * np.max(np.abs(forces)))


def test_total_force_is_zero():
    model, _ = build("helfand", 64, 1.0)
    positions, box = configuration(model, 400, 1.0, seed=5)
    _, forces = computation(model).energy_and_forces(positions, [box] * 3, 1.0)
    assert np.max(np.abs(forces.sum(axis=0))) <= 1e-10 * np.max(np.abs(forces)) * len(positions)


def test_cw_changes_in_a_live_context():
    model, twin = build("helfand", 64, 1.0)
    positions, box = configuration(model, 400, 1.0, seed=9)
    energy, forces, context = numba_energy_forces(model, positions, box, cw=0.95)
    gb_energy, gb_forces, _ = openmm_energy_forces(model, positions, box, cw=0.95)
    ref_energy, _ = energy_and_forces(positions, box, model.rc, 0.95, twin)
    assert context.getParameter("Cw") == 0.95
    assert energy == pytest.approx(gb_energy, rel=REFERENCE_RTOL)
    assert energy == pytest.approx(ref_energy, rel=REFERENCE_RTOL)
    assert_forces_close(forces, gb_forces)
    context.setParameter("Cw", 1.0)
    back = context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole)
    assert back == pytest.approx(energy_and_forces(positions, box, model.rc, 1.0, twin)[0], rel=REFERENCE_RTOL)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba has a single thread here")
def test_one_and_two_threads_give_identical_results():
    model, _ = build("helfand", 64, 1.01)
    positions, box = configuration(model, 1500, 1.0, seed=8)
    one = computation(model, threads=1).energy_and_forces(positions, [box] * 3, 1.01)
    two = computation(model, threads=2).energy_and_forces(positions, [box] * 3, 1.01)
    assert one[0] == two[0]
    assert np.array_equal(one[1], two[1])


def two_thread_call_in_a_fresh_process(hide_tbb: bool):
    """(the layer numba ran on, the warnings' messages) for two two-thread force calls in a fresh process,
    with the tbb wheel hidden from the package if asked."""
    environment = {k: v for k, v in os.environ.items() if k not in ("NUMBA_THREADING_LAYER", "LD_LIBRARY_PATH")}
    code = (
        "import json, warnings\n"
        "from importlib import metadata\n"
        f"if {hide_tbb}:\n"
        "    found = metadata.files\n"
        "    metadata.files = lambda name: [] if name == 'tbb' else found(name)\n"
        "import numba, numpy as np, openmm.unit as unit\n"
        "from openmm_kernelbd import KernelBDModel\n"
        "from openmm_kernelbd.forces.numba_eos import KernelDensityComputation\n"
        "from openmm_kernelbd.scenes import hdpe_melt\n"
        "model = KernelBDModel(hdpe_melt(32, 1.0).fluid, n_neighbors=32)\n"
        "edge = model.box_length_for(600).value_in_unit(unit.nanometer)\n"
        "positions = np.random.default_rng(1).uniform(0.0, edge, (600, 3))\n"
        "computation = KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=2)\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        "    warnings.simplefilter('always')\n"
        "    for _ in range(2):\n"
        "        computation.energy_and_forces(positions, [edge] * 3, model.cw)\n"
        "print(json.dumps([numba.threading_layer(), [str(w.message) for w in caught]]))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], env=environment, capture_output=True, text=True, check=True)
    layer, messages = json.loads(result.stdout.strip().splitlines()[-1])
    return layer, messages


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba has a single thread here")
@pytest.mark.skipif(not (sys.platform == "linux" and platform.machine() == "x86_64"), reason="the tbb wheel is a dependency on Linux x86_64 only")
def test_two_threads_run_on_the_tbb_wheel():
    """pip puts the tbb wheel's libtbb where the dynamic loader does not look, and without it numba
    falls back to its workqueue, whose two-thread calls were slower than one thread in the median
    (docs/benchmarks/threading_layer/). cell_pass loads the library, so a fresh process runs on TBB."""
    assert two_thread_call_in_a_fresh_process(hide_tbb=False) == ("tbb", [])


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba has a single thread here")
def test_a_fallback_to_the_workqueue_is_announced_once():
    layer, messages = two_thread_call_in_a_fresh_process(hide_tbb=True)
    if layer != "workqueue":
        pytest.skip(f"numba found a TBB of its own here ({layer})")
    assert len(messages) == 1  # once, not on every call
    assert "workqueue threading layer" in messages[0] and "pip install 'tbb>=2021.6'" in messages[0]


def test_the_computation_survives_pickling_and_xml_serialization():
    model, _ = build("helfand", 32, 1.0)
    positions, box = configuration(model, 300, 1.0, seed=1)
    calc = computation(model, threads=1)
    energy, forces = calc.energy_and_forces(positions, [box] * 3, 1.0)
    copy = pickle.loads(pickle.dumps(calc))
    assert copy.threads == 1
    assert copy.energy_and_forces(positions, [box] * 3, 1.0)[0] == energy
    system = openmm.XmlSerializer.deserialize(
        openmm.XmlSerializer.serialize(model.create_system(len(positions), box * u.nanometer, backend="numba"))
    )
    context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    assert context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole) == energy


# -- dynamics -----------------------------------------------------------------------------


def hdpe_model(nc=32):
    from openmm_kernelbd.scenes import hdpe_melt

    scene = hdpe_melt(32, 1.0)
    return KernelBDModel(scene.fluid, n_neighbors=nc), scene.friction


def test_npt_run_with_the_barostat_changes_the_box_and_reads_it_every_call():
    model, friction = hdpe_model()
    # Start 5 % too dilute at 1 atm: the barostat must compress.
    dynamics = BrownianDynamics(timestep=5 * u.picosecond, friction=friction, pressure=1 * u.atmosphere, barostat_interval=2)
    box = 1.05 * model.box_length_for(300, dynamics.pressure)
    simulation = model.create_simulation(
        300, dynamics, box_length=box, backend="numba", platform="CPU", platform_properties={"Threads": "1"}, seed=3
    )
    simulation.step(200)
    state = simulation.context.getState(getEnergy=True, getPositions=True)
    edges = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
    assert not np.allclose(edges, box.value_in_unit(u.nanometer), rtol=1e-6, atol=0)
    # The energy in the moved box is the CustomGBForce's for that box.
    positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    gb_energy, _, _ = openmm_energy_forces(model, positions, edges[0])
    energy = state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole)
    assert energy == pytest.approx(gb_energy, rel=REFERENCE_RTOL)


def test_numba_and_customgb_on_the_cpu_platform_agree():
    # Same seed, same start: the trajectories differ only by the CustomGBForce's
    # single-precision rounding, so the energies stay together over a short run.
    # NVT: a barostat's accept/reject could go either way on a 1e-7 difference.
    model, friction = hdpe_model(64)
    dynamics = BrownianDynamics(timestep=10 * u.picosecond, friction=friction)
    energies = {}
    for backend in ("numba", "customgb"):
        simulation = model.create_simulation(
            500, dynamics, backend=backend, platform="CPU", platform_properties={"Threads": "1"}, seed=7, positions="random"
        )
        series = []
        for _ in range(5):
            series.append(simulation.context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole))
            simulation.step(20)
        energies[backend] = np.array(series)
    # Measured: 1e-7 to 5e-7 apart over the run, the CustomGBForce's rounding.
    assert np.allclose(energies["numba"], energies["customgb"], rtol=SINGLE_RTOL, atol=0)


def test_numba_on_cpu_matches_customgb_on_cpu_to_single_precision():
    model, _ = build("sanchez-lacombe", 128, 0.98)
    positions, box = configuration(model, 500, SL_DENSITY_FACTOR, seed=11, jitter=0.25)
    energy, forces, _ = numba_energy_forces(model, positions, box, platform="CPU")
    gb_energy, gb_forces, _ = openmm_energy_forces(model, positions, box, platform="CPU")
    assert energy == pytest.approx(gb_energy, rel=SINGLE_RTOL)
    assert_forces_close(forces, gb_forces, rtol=SINGLE_FORCE_RTOL)


# -- errors and the builder -------------------------------------------------------------------


def test_cutoff_at_half_the_box_raises():
    model, _ = build("helfand", 32, 1.0)
    positions, box = configuration(model, 300, 1.0, seed=1)
    calc = computation(model)
    with pytest.raises(ValueError, match="below half the box"):
        calc.energy_and_forces(positions, [box, box, 1.999 * model.rc], 1.0)
    # Inside a Context, OpenMM re-raises the ValueError as an OpenMMException with its message.
    _, _, context = numba_energy_forces(model, positions, box)
    context.setPeriodicBoxVectors(openmm.Vec3(box, 0, 0), openmm.Vec3(0, box, 0), openmm.Vec3(0, 0, 2 * model.rc))
    with pytest.raises(openmm.OpenMMException, match="below half the box"):
        context.getState(getEnergy=True)


def test_bad_arguments_raise():
    model, _ = build("helfand", 32, 1.0)
    for threads in (0, numba.config.NUMBA_NUM_THREADS + 1, 1.5, True):
        with pytest.raises(ValueError, match="threads"):
            computation(model, threads=threads)
    with pytest.raises(ValueError, match="cutoff"):
        KernelDensityComputation(model.fluid, model.kernel, model.cutoff)  # a Quantity, not nm
    with pytest.raises(ValueError, match="cw"):
        kernel_density_python_force(model.fluid, model.kernel, model.rc, cw=-1.0)


def _eos_force(simulation):
    (force,) = [f for f in simulation.system.getForces() if f.getName() == "KernelDensityEoS"]
    return force


def test_auto_backend_picks_numba_on_cpu_and_customgb_elsewhere(monkeypatch):
    model, friction = hdpe_model()
    dynamics = BrownianDynamics(timestep=1 * u.picosecond, friction=friction)
    on_cpu = model.create_simulation(200, dynamics, platform="CPU", platform_properties={"Threads": "1"})
    assert isinstance(_eos_force(on_cpu), openmm.PythonForce)
    assert _eos_force(on_cpu).getGlobalParameters()["Cw"] == model.cw
    on_reference = model.create_simulation(200, dynamics, platform="Reference")
    assert isinstance(_eos_force(on_reference), openmm.CustomGBForce)
    assert isinstance(_eos_force(model.create_simulation(200, dynamics, backend="customgb")), openmm.CustomGBForce)
    # Without numba, auto falls back to the CustomGBForce.
    monkeypatch.setattr(forces, "numba_available", lambda: False)
    assert isinstance(_eos_force(model.create_simulation(200, dynamics, platform="CPU")), openmm.CustomGBForce)


def test_create_system_defaults_to_customgb_and_rejects_unknown_backends():
    model, friction = hdpe_model()
    box = model.box_length_for(200)
    (force,) = model.create_system(200, box).getForces()
    assert isinstance(force, openmm.CustomGBForce)
    with pytest.raises(ValueError, match="unknown backend 'cuda'; choose one of 'customgb', 'numba'"):
        model.create_system(200, box, backend="cuda")
    with pytest.raises(ValueError, match="unknown backend"):
        model.create_simulation(200, BrownianDynamics(timestep=1 * u.picosecond, friction=friction), backend="gpu")
    with pytest.raises(ValueError, match="threads"):
        model.create_system(200, box, threads=2)


def test_the_package_imports_without_numba():
    code = (
        "import sys; sys.modules['numba'] = None\n"  # makes 'import numba' fail
        "import openmm_kernelbd, openmm.unit as u\n"
        "from openmm_kernelbd import forces\n"
        "assert not forces.numba_available()\n"
        "from openmm_kernelbd.scenes import hdpe_melt\n"
        "scene = hdpe_melt(32, 1.0)\n"
        "m = openmm_kernelbd.KernelBDModel(scene.fluid, n_neighbors=32)\n"
        "d = openmm_kernelbd.BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)\n"
        "s = m.create_simulation(100, d, platform='CPU')\n"
        "assert s.system.getForce(0).__class__.__name__ == 'CustomGBForce'\n"
        "s.step(2)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


def test_benchmark_quick_mode(tmp_path):
    result = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "bench_force.py"), "--quick", "--output", str(tmp_path)],
        check=True, capture_output=True, text=True, cwd=REPO, timeout=120,
    )  # fmt: skip
    table = (tmp_path / "bench_force.md").read_text()
    assert "numba" in table and "customgb" in table and "nproc" in table
    assert (tmp_path / "bench_force.csv").read_text().count("\n") >= 3


def test_a_density_beyond_the_eos_range_gives_nan_like_customgb():
    # Sanchez-Lacombe diverges at rho*: both backends return NaN (OpenMM then
    # stops on NaN coordinates, which runner.run reports as a blow-up).
    model, _ = build("sanchez-lacombe", 32, 1.0)
    positions, box = configuration(model, 300, 1.0, seed=2)
    positions = np.mod(positions, box) * 0.3  # 37x the density: far beyond rho*
    energy, forces, _ = numba_energy_forces(model, positions, box)
    gb_energy, _, _ = openmm_energy_forces(model, positions, box)
    assert np.isnan(energy) and np.isnan(gb_energy)
    assert np.all(np.isnan(forces))


def test_the_cell_sort_wraps_coordinates_outside_the_box_into_it():
    """sort_into_cells against numpy's floor modulo, for coordinates boxes away and at the box's edges."""
    from openmm_kernelbd.forces.cell_pass import all_finite, sort_into_cells

    rng = np.random.default_rng(5)
    box = np.array([3.0, 4.0, 5.0])
    n_cells = np.array([6, 8, 10])
    inside = rng.uniform(0.0, box, (400, 3))
    moved = inside + box * rng.integers(-6, 7, inside.shape)
    # at the edges: exactly 0, L, -L, 3L, and a rounding below 0 (which wraps to L itself)
    edges = np.array([[0.0, 4.0, -5.0], [3.0, -4.0, 15.0], [-1e-17, 8.0, 5.0 * (1 - 1e-16)]])
    positions = np.concatenate([moved, edges])
    xs, ys, zs, order, cell_start = sort_into_cells(positions, box, n_cells)
    wrapped = np.stack([xs, ys, zs], axis=1)
    assert np.all((wrapped >= 0.0) & (wrapped < box))
    # the same point as numpy's floor modulo, up to rounding (and to one box length at the edge)
    difference = wrapped - np.mod(positions[order], box)
    assert np.all(np.abs(difference - box * np.round(difference / box)) < 1e-12)
    # every particle sits in the cell its wrapped coordinates give (x fastest)
    cells = np.minimum((wrapped * n_cells / box).astype(int), n_cells - 1)
    flat = (cells[:, 2] * n_cells[1] + cells[:, 1]) * n_cells[0] + cells[:, 0]
    assert np.all(np.diff(flat) >= 0) and np.array_equal(np.searchsorted(flat, np.arange(len(cell_start)), "left"), cell_start)
    assert all_finite(positions) and not all_finite(np.concatenate([positions, [[0.0, np.inf, 0.0]]]))


def test_nan_positions_give_nan_not_a_crash():
    model, _ = build("helfand", 32, 1.0)
    positions, box = configuration(model, 300, 1.0, seed=2)
    positions[7, 1] = np.nan
    energy, forces = computation(model).energy_and_forces(positions, [box] * 3, 1.0)
    assert np.isnan(energy) and np.all(np.isnan(forces))
    # and the kernel density alone: NaN, not the density of a particle moved to the origin
    assert np.all(np.isnan(computation(model).kernel_density(positions, [box] * 3, 1.0)))
