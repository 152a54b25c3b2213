"""StressReporter's fast route (running/live_virial.py) against its numpy route on the same states.

The fast route reads the virial the numba passes summed in the Context's own
force evaluation, which was at the positions the last step started from; the
numpy route (``pressure.pressure_tensor``) recomputes everything from
positions. A reporter that records every step's positions (it asks for no
energy, so it triggers no evaluation) gives the state each fast row names,
and the numpy tensor of that state is the reference.
"""


import numpy as np
import openmm
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel, SlipSprings, StressReporter, critical_timestep
from openmm_kernelbd.forces import CW, live
from openmm_kernelbd.forces.square_gradient import KAPPA_UNIT
from openmm_kernelbd.forces.wall import FlatWall
from openmm_kernelbd.pressure import pressure_tensor
from openmm_kernelbd.running.stress import read_stress
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.terms import build_of

N, CHAIN, BOND = 240, 4, 2.0 * u.nanometer
#: Both routes sum the same ~10^4 pair terms in double precision in different orders (1e-14
#: relative to the largest element is typical); 1e-9 is the issue's bar, 10^5 above that.
ROUTES_RTOL = 1e-9
EVERY_TERM = dict(chi=1.2, square_gradient=40.0 * KAPPA_UNIT, wall=FlatWall(affinity=1.5, half_thickness=2.0 * u.nanometer),
                  slip_springs=SlipSprings(seed=4))


class PositionsEveryStep:
    """Records the positions and box of every step (no energy asked for: it makes the Context evaluate nothing)."""

    def __init__(self):
        self.positions, self.boxes = {}, {}

    def describeNextReport(self, simulation):
        return {"steps": 1, "periodic": False, "include": ["positions"]}

    def report(self, simulation, state):
        self.record(state)

    def record(self, state):
        self.positions[state.getStepCount()] = state.getPositions(asNumpy=True).value_in_unit(u.nanometer).copy()
        self.boxes[state.getStepCount()] = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))


class EnergyEvery:
    """Asks for the energy every ``interval`` steps: the Context then evaluates at the current positions."""

    def __init__(self, interval):
        self.interval = interval

    def describeNextReport(self, simulation):
        return {"steps": self.interval - simulation.currentStep % self.interval, "periodic": False, "include": ["energy"]}

    def report(self, simulation, state):
        pass


def _simulation(terms=EVERY_TERM, backend="numba", seed=3, integrator="euler", platform="Reference"):
    scene = hdpe_melt()
    model = KernelBDModel(scene.fluid, n_neighbors=32, **terms)
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    dt = 0.1 * critical_timestep(model, probe, bond_length=BOND)
    box = model.box_length_for(N)
    edges = [box, 1.1 * box, box + 2 * model.cutoff] if model.wall is not None else [box, 1.1 * box, 0.9 * box]
    dynamics = BrownianDynamics(timestep=dt, friction=scene.friction, integrator=integrator)
    return model.create_simulation(N, dynamics, box_length=edges, platform=platform, backend=backend, seed=seed,
                                   chain_length=CHAIN, bond_length=BOND, species=[0, 1] * (N // CHAIN // 2))


def _run(simulation, path, interval, steps, *extra):
    keep, stress = PositionsEveryStep(), StressReporter(path, interval)
    simulation.reporters[:] = [keep, *extra, stress]
    keep.record(simulation.context.getState(getPositions=True))  # reporters see the later steps only; a row may be this one
    simulation.step(steps)
    stress.close()
    return keep, stress, read_stress(path)


def _edges(simulation):
    return np.diag(simulation.context.getState().getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))


def _assert_rows_are_the_numpy_tensor(simulation, keep, rows, cw=None):
    build = build_of(simulation)
    for step, row in zip(rows[0], rows[2]):
        full = pressure_tensor(build, keep.positions[step], _edges(simulation), cw)
        reference = full[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
        assert np.max(np.abs(row - reference)) <= ROUTES_RTOL * np.max(np.abs(reference)), step


def test_the_fast_route_is_the_numpy_tensor_of_the_step_the_last_step_started_from(tmp_path):
    """Every term (EoS, SG, chi by their passes; chain springs, slip-springs, wall in numpy), the Context's Cw."""
    simulation = _simulation()
    simulation.context.setParameter(CW, 0.97)
    keep, stress, rows = _run(simulation, tmp_path / "s.csv", 3, 12)
    assert stress.route == "numba" and stress.samples == {"numba": 4, "numpy": 0} and stress.reason is None
    np.testing.assert_array_equal(rows[0], [2, 5, 8, 11])
    dt = simulation.integrator.getStepSize().value_in_unit(u.picosecond)
    np.testing.assert_allclose(rows[1], rows[0] * dt, rtol=1e-12)
    _assert_rows_are_the_numpy_tensor(simulation, keep, rows, cw=0.97)
    # the Cw is resolved: at the model's Cw = 1 the tensor differs by far more than the tolerance
    other = pressure_tensor(build_of(simulation), keep.positions[11], _edges(simulation), 1.0)
    assert np.max(np.abs(other[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]] - rows[2][-1])) > 1e6 * ROUTES_RTOL * np.max(np.abs(other))
    # and each numpy-route term is resolved too: leaving one out moves the tensor by far more than the tolerance
    build = build_of(simulation)
    for term in build.terms:
        if term.cheap_virial:
            part = term.virial(build, keep.positions[11], _edges(simulation), 0.97)
            assert np.max(np.abs(part)) > 1e3 * ROUTES_RTOL * np.max(np.abs(rows[2][-1])), term.name


@pytest.mark.parametrize("integrator", ["euler", "leimkuhler-matthews"])
def test_rows_stay_evenly_spaced_when_another_reporter_evaluates_the_context(tmp_path, integrator):
    """An energy report at the current positions every other step: the rows are still every step, all fast, all right."""
    simulation = _simulation(terms={}, integrator=integrator)
    keep, stress, rows = _run(simulation, tmp_path / "s.csv", 1, 8, EnergyEvery(2))
    assert stress.samples == {"numba": 8, "numpy": 0}
    np.testing.assert_array_equal(rows[0], np.arange(8))
    _assert_rows_are_the_numpy_tensor(simulation, keep, rows)


def test_two_simulations_of_one_model_read_their_own_virials(tmp_path):
    first, second = _simulation(terms={}, seed=3), _simulation(terms={}, seed=4)
    results = []
    for k, simulation in enumerate((first, second, first)):  # interleaved: each step() evaluates the other's last
        results.append((simulation, *_run(simulation, tmp_path / f"s{k}.csv", 2, 6)))
    for simulation, keep, stress, rows in results:
        assert stress.samples["numba"] == 3
        _assert_rows_are_the_numpy_tensor(simulation, keep, rows)
    assert not np.allclose(results[0][3][2], results[1][3][2])  # different states, different rows


def test_the_fast_route_follows_a_checkpoint_and_a_reinitialised_context(tmp_path):
    from openmm_kernelbd.running.checkpoint import load_checkpoint, save_checkpoint

    simulation = _simulation(terms={"square_gradient": 40.0 * KAPPA_UNIT})
    _run(simulation, tmp_path / "a.csv", 2, 4)
    save_checkpoint(simulation, tmp_path / "state.chk")
    _run(simulation, tmp_path / "b.csv", 2, 6)
    assert load_checkpoint(simulation, tmp_path / "state.chk") == 4
    keep, stress, rows = _run(simulation, tmp_path / "c.csv", 2, 4)
    np.testing.assert_array_equal(rows[0], [5, 7])  # steps 5 and 7 of the resumed run, not of the one it replaced
    assert stress.samples["numba"] == 2
    _assert_rows_are_the_numpy_tensor(simulation, keep, rows)
    simulation.context.reinitialize(preserveState=True)  # a new ContextImpl, the same System
    keep, stress, rows = _run(simulation, tmp_path / "d.csv", 2, 4)
    assert stress.samples["numba"] == 2
    _assert_rows_are_the_numpy_tensor(simulation, keep, rows)
    for token in build_of(simulation).live_tokens.values():
        assert len(live.copies(token)) == 1  # OpenMM 8.6 makes no copy here: every Context calls the System's object


def test_the_numpy_route_where_no_live_virial_serves(tmp_path):
    simulation = _simulation(terms={}, backend="customgb")
    _, stress, rows = _run(simulation, tmp_path / "s.csv", 2, 4)
    assert stress.route == "numpy" and stress.samples == {"numba": 0, "numpy": 2} and "customgb" in stress.reason
    np.testing.assert_array_equal(rows[0], [2, 4])  # the numpy route's rows are the current steps
    chi = _simulation(terms={"chi": 1.2}, backend="customgb")  # a term without a pass on this backend
    from openmm_kernelbd.running.live_virial import LiveVirial

    assert LiveVirial(build_of(chi), "Reference").reason is not None
    assert LiveVirial(build_of(_simulation(terms={})), "OpenCL").reason.startswith("the OpenCL platform")


class EvaluateOther:
    """A reporter that evaluates another Context (a copy of the System, a step count of its own) at each report."""

    def __init__(self, context):
        self.context = context

    def describeNextReport(self, simulation):
        return {"steps": 1, "periodic": False, "include": []}

    def report(self, simulation, state):
        self.context.getState(getEnergy=True)


def test_copies_of_the_system_in_other_contexts(tmp_path):
    """A copied System pickles the computations (same token): the rows use the copy that ran last, the stepping Context's;
    where another Context evaluated between a step and its report, that sample takes the numpy route, with a warning."""
    import copy

    simulation = _simulation(terms={})
    other = openmm.Context(copy.deepcopy(simulation.system), openmm.BrownianIntegrator(450, 1, 0.001),
                           openmm.Platform.getPlatformByName("Reference"))
    state = simulation.context.getState(getPositions=True)
    other.setPositions(state.getPositions(asNumpy=True)[::-1])  # another configuration
    other.setStepCount(50)
    keep, stress = PositionsEveryStep(), StressReporter(tmp_path / "s.csv", 1)
    keep.positions[0] = state.getPositions(asNumpy=True).value_in_unit(u.nanometer).copy()
    simulation.reporters[:] = [keep, stress]
    for _ in range(3):  # the copy steps between this run's steps
        other.getIntegrator().step(1)
        simulation.step(1)
    assert len(live.copies(next(iter(build_of(simulation).live_tokens.values())))) == 2
    assert stress.samples == {"numba": 3, "numpy": 0}
    simulation.reporters[:] = [keep, EvaluateOther(other), stress]
    with pytest.warns(RuntimeWarning, match="numpy route.*last force evaluation is at step 53"):
        simulation.step(1)
    assert stress.route == "numpy" and stress.samples == {"numba": 3, "numpy": 1} and "step 53" in stress.reason
    stress.close()
    rows = read_stress(tmp_path / "s.csv")
    np.testing.assert_array_equal(rows[0], [0, 1, 2, 4])  # the numpy sample is the current step's
    _assert_rows_are_the_numpy_tensor(simulation, keep, rows)


def test_a_second_context_of_the_same_system_does_not_leak_into_the_rows(tmp_path):
    """One System in two Contexts: OpenMM calls one computation object from both; each row is still this run's."""
    simulation = _simulation(terms={})
    other = openmm.Context(simulation.system, openmm.BrownianIntegrator(450, 1, 0.001), openmm.Platform.getPlatformByName("Reference"))
    state = simulation.context.getState(getPositions=True)
    other.setPositions(state.getPositions(asNumpy=True)[::-1])  # another configuration of the same System
    other.setStepCount(3)
    keep, stress = PositionsEveryStep(), StressReporter(tmp_path / "s.csv", 1)
    keep.positions[0] = state.getPositions(asNumpy=True).value_in_unit(u.nanometer).copy()
    simulation.reporters[:] = [keep, stress]
    for _ in range(4):  # the other Context steps between this run's steps, evaluating the shared object
        other.getIntegrator().step(1)
        simulation.step(1)
    stress.close()
    rows = read_stress(tmp_path / "s.csv")
    np.testing.assert_array_equal(rows[0], [0, 1, 2, 3])
    assert stress.samples["numba"] == 4
    _assert_rows_are_the_numpy_tensor(simulation, keep, rows)


@pytest.mark.parametrize("integrator", ["euler", "leimkuhler-matthews"])
def test_under_a_barostat_each_row_is_the_configuration_the_move_started_from(tmp_path, integrator):
    """NPT: the barostat moves at the start of a step, before the force evaluation, so a fast row of step s - 1 is the
    state of step s - 1 scaled into the box of step s (single particles: x b_s/b_{s-1}), not the state a reporter saw."""
    scene = hdpe_melt()
    model = KernelBDModel(scene.fluid, n_neighbors=32)
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe), friction=scene.friction,
                                pressure=1 * u.atmosphere, barostat_interval=1, integrator=integrator)
    simulation = model.create_simulation(N, dynamics, platform="Reference", backend="numba", seed=2)
    keep, stress, rows = _run(simulation, tmp_path / "s.csv", 1, 20)
    assert stress.samples == {"numba": 20, "numpy": 0}
    build = build_of(simulation)
    moved = 0
    for step, row in zip(rows[0], rows[2]):
        before, after = keep.boxes[step], keep.boxes[step + 1]
        moved += not np.array_equal(before, after)
        full = pressure_tensor(build, keep.positions[step] * (after / before), after)
        reference = full[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
        assert np.max(np.abs(row - reference)) <= ROUTES_RTOL * np.max(np.abs(reference)), step
    assert moved >= 3  # the barostat moved the box during the run, so the scaling was tested
