"""StressReporter (running/stress.py): its rows are the whole System's pressure tensor.

Two checks independent of the virial algebra, on the Reference platform, for chains with every
other term (chi with species, square gradient, wall), on both backends:
- trace/3 of a row = N kT/V - dE/dV by volume scaling of the same state;
- P_xx - P_yy = -(1/V) dE/de under the volume-preserving stretch Lx -> Lx (1 + e),
  Ly -> Ly/(1 + e) of an orthorhombic box, positions affinely (dU/de = -sum (x F_x - y F_y)).
"""

import numpy as np
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel, StressReporter, critical_timestep, stress_relaxation
from openmm_kernelbd.forces import CW
from openmm_kernelbd.forces.square_gradient import KAPPA_UNIT
from openmm_kernelbd.forces.wall import FlatWall
from openmm_kernelbd.pressure import pressure_by_volume_scaling
from openmm_kernelbd.running.stress import COLUMNS, read_stress
from openmm_kernelbd.scenes import hdpe_melt

N, CHAIN = 240, 4
#: Central differences with relative step 1e-5: truncation ~1e-10, the energy's rounding ~1e-12/1e-5 relative.
FD_STEP = 1e-5
FD_TOLERANCE = 1e-6
ALL_TERMS = dict(chi=1.2, square_gradient=40.0 * KAPPA_UNIT, wall=FlatWall(affinity=1.5, half_thickness=2.0 * u.nanometer))


def _simulation(backend, terms=ALL_TERMS, seed=3):
    scene = hdpe_melt()
    model = KernelBDModel(scene.fluid, n_neighbors=32, **terms)
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    dt = 0.1 * critical_timestep(model, probe, bond_length=2 * u.nanometer)
    box = model.box_length_for(N)
    edges = [box, 1.1 * box, box + 2 * model.cutoff] if model.wall is not None else [box, 1.1 * box, 0.9 * box]
    simulation = model.create_simulation(N, BrownianDynamics(timestep=dt, friction=scene.friction), box_length=edges,
                                         platform="Reference", backend=backend, seed=seed, chain_length=CHAIN,
                                         bond_length=2.0 * u.nanometer, species=[0, 1] * (N // CHAIN // 2))
    return model, simulation


def _stretch_difference(context, e):
    """-(1/V) dE/de of the volume-preserving x/y stretch, by central differences; box and positions restored."""
    state = context.getState(getPositions=True)
    x = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    vectors = state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer)
    energies = []
    for sign in (+1, -1):
        scale = np.array([1 + sign * e, 1 / (1 + sign * e), 1.0])
        context.setPeriodicBoxVectors(*(vectors * scale[:, None]))
        context.setPositions(x * scale)
        energies.append(context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole))
    context.setPeriodicBoxVectors(*vectors)
    context.setPositions(x)
    # e -> (1+e, 1/(1+e)) is, to second order, the strain (+e - e^2/2 ...); the central difference removes the even part
    de = (energies[0] - energies[1]) / (2 * e)
    return -de / float(np.linalg.det(vectors))


class _Positions:
    """Keeps the positions of every step (asks for no energy, so it makes the Context evaluate nothing)."""

    def __init__(self):
        self.at = {}

    def describeNextReport(self, simulation):
        return {"steps": 1, "periodic": False, "include": ["positions"]}

    def report(self, simulation, state):
        self.at[state.getStepCount()] = state.getPositions(asNumpy=True)


@pytest.mark.parametrize("backend, fast, route, first", [("customgb", True, "numpy", 5), ("numba", True, "numba", 4),
                                                         ("numba", False, "numpy", 5)])
def test_rows_are_the_pressure_tensor_of_every_term(tmp_path, backend, fast, route, first):
    """Both routes: the numpy route's rows are the current step, the fast route's the step the last step started from."""
    model, simulation = _simulation(backend)
    simulation.context.setParameter(CW, 0.97)  # the Context's Cw, not the model's, enters every route
    reporter, positions = StressReporter(tmp_path / "stress.csv", 5, fast=fast), _Positions()
    simulation.reporters += [positions, reporter]
    simulation.step(20)
    reporter.close()
    assert reporter.route == route and reporter.samples[route] == 4
    steps, times, p = read_stress(tmp_path / "stress.csv")
    np.testing.assert_array_equal(steps, first + np.arange(4) * 5)
    np.testing.assert_allclose(times, steps * simulation.integrator.getStepSize().value_in_unit(u.picosecond))
    last = p[-1]
    simulation.context.setPositions(positions.at[steps[-1]])  # the labelled state
    trace = last[:3].mean()
    assert trace == pytest.approx(pressure_by_volume_scaling(simulation.context, model), rel=FD_TOLERANCE, abs=FD_TOLERANCE)
    stretch = _stretch_difference(simulation.context, FD_STEP)
    scale = max(1.0, abs(trace))
    assert last[0] - last[1] == pytest.approx(stretch, abs=FD_TOLERANCE * scale)
    assert abs(stretch) > 1e3 * FD_TOLERANCE * scale  # the difference is resolved, not zero by symmetry
    # the correlator got the same samples as the file
    assert reporter.correlators[0].samples == 4


def test_the_stretch_check_sees_each_terms_anisotropy():
    """Without the chain springs' or chi's virial in the sum, P_xx - P_yy misses the stretch by far more than the tolerance."""
    from openmm_kernelbd.pressure import pressure_tensor
    from openmm_kernelbd.terms import build_of

    model, simulation = _simulation("customgb")
    state = simulation.context.getState(getPositions=True)
    x = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
    build = build_of(simulation)
    full = pressure_tensor(build, x, box)
    stretch = _stretch_difference(simulation.context, FD_STEP)
    assert full[0, 0] - full[1, 1] == pytest.approx(stretch, abs=FD_TOLERANCE * max(1.0, abs(np.trace(full) / 3)))
    for term in build.terms:
        part = term.virial(build, x, box, model.cw)
        if term.name.startswith(("chain springs", "chi term", "square-gradient term")):
            assert abs(part[0, 0] - part[1, 1]) > 1e2 * FD_TOLERANCE * max(1.0, abs(np.trace(full) / 3)), term.name


def test_file_none_append_and_errors(tmp_path):
    model, simulation = _simulation("numba", terms={})
    with pytest.raises(ValueError, match="interval must be a positive int.*2.5"):
        StressReporter(None, 2.5)
    reporter = StressReporter(None, 2, block_samples=16)
    simulation.reporters.append(reporter)
    simulation.step(40)
    assert [c.samples for c in reporter.correlators] == [16, 4]
    path = tmp_path / "stress.csv"
    first = StressReporter(path, 4)
    simulation.reporters[:] = [first]
    simulation.step(8)
    first.close()
    second = StressReporter(path, 4, append=True)
    simulation.reporters[:] = [second]
    simulation.step(8)
    second.close()
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(COLUMNS) and "kj_mol_nm3" in lines[0] and len(lines) == 5
    assert [int(line.split(",")[0]) for line in lines[1:]] == [43, 47, 51, 55]  # the fast route: one step back
    # G(t) from the correlators fed on the fly equals G(t) of the file's series (one block each)
    both = StressReporter(tmp_path / "both.csv", 3)
    simulation.reporters[:] = [both]
    simulation.step(3 * 20)
    both.close()
    _, _, p = read_stress(tmp_path / "both.csv")
    volume = float(np.prod(np.diag(simulation.context.getState().getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))))
    args = (3 * simulation.integrator.getStepSize(), volume * u.nanometer**3, model.fluid.temperature)
    on_the_fly, from_file = stress_relaxation(both.correlators, *args), stress_relaxation(p, *args, blocks=1)
    np.testing.assert_allclose(on_the_fly.G, from_file.G, rtol=1e-12)
    np.testing.assert_allclose(on_the_fly.times[:16], np.arange(16) * 3 * simulation.integrator.getStepSize().value_in_unit(u.picosecond))
    assert np.all(np.isnan(on_the_fly.G_error))  # one block: no error


def test_a_killed_run_resumes_its_rows(tmp_path):
    """Rows past the checkpoint (and a half-written last row) are cut; the appended rows continue without gap or repeat."""
    from openmm_kernelbd.running.checkpoint import resume, save_checkpoint

    _, simulation = _simulation("numba", terms={})
    path, checkpoint = tmp_path / "stress.csv", tmp_path / "state.chk"
    reporter = StressReporter(path, 5)
    simulation.reporters.append(reporter)
    simulation.step(20)
    save_checkpoint(simulation, checkpoint)
    simulation.step(15)
    reporter.close()
    with open(path, "a") as handle:
        handle.write("40,1.0,2.0")  # killed mid-row
    simulation.reporters[:] = []
    assert resume(simulation, checkpoint, state_csv=path) == 20
    reporter = StressReporter(path, 5, append=True)
    simulation.reporters.append(reporter)
    simulation.step(10)
    reporter.close()
    steps, _, p = read_stress(path)
    np.testing.assert_array_equal(steps, [4, 9, 14, 19, 24, 29])  # the fast route: one step back
    assert np.all(np.isfinite(p))


def test_a_checkpoint_one_step_before_a_report_is_resumed_without_a_repeat(tmp_path):
    """The fast route's row of step 9 is written at step 10: cut back to a checkpoint of step 9, it stays, and is not written twice."""
    from openmm_kernelbd.running.checkpoint import resume, save_checkpoint

    _, simulation = _simulation("numba", terms={})
    path, checkpoint = tmp_path / "stress.csv", tmp_path / "state.chk"
    reporter = StressReporter(path, 5)
    simulation.reporters.append(reporter)
    simulation.step(9)
    save_checkpoint(simulation, checkpoint)
    simulation.step(6)
    reporter.close()
    simulation.reporters[:] = []
    assert resume(simulation, checkpoint, state_csv=path) == 9
    reporter = StressReporter(path, 5, append=True)
    simulation.reporters.append(reporter)
    simulation.step(6)
    reporter.close()
    steps, _, _ = read_stress(path)
    np.testing.assert_array_equal(steps, [4, 9, 14])
    assert reporter.samples["numba"] == 1  # step 14; the repeat of step 9 was skipped
