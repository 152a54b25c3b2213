"""The terms protocol (openmm_kernelbd/terms.py): every workflow honours every term, or refuses it by name.

The pressure of every term against -dE/dV of the Context (finite differences of the whole
System's energy, independent of the virial algebra); the builder, calibration, pressure
sampling, the stability estimate, the bias and the LAMMPS export over the model's terms; and a
term defined here, outside the package, to show that a new term needs no change to the core.
"""

import numpy as np
import openmm
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel, critical_timestep
from openmm_kernelbd.chains import ChainSprings
from openmm_kernelbd.export import lammps
from openmm_kernelbd.forces.chi import Chi
from openmm_kernelbd.forces.square_gradient import KAPPA_UNIT, SquareGradient
from openmm_kernelbd.forces.wall import FlatWall
from openmm_kernelbd.pressure import pressure_by_volume_scaling, pressure_tensor
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability.bias import sampling_bias
from openmm_kernelbd.terms import Term, TermNotSupported, build_of
from openmm_kernelbd.workflows.calibration import calibrate
from openmm_kernelbd.workflows.measure import npt_compressibility, nvt_pressure_slope, sample_pressure

N = 240
CHAIN = 4


def _melt(**terms):
    scene = hdpe_melt()
    model = KernelBDModel(scene.fluid, n_neighbors=32, **terms)
    dt = 0.1 * critical_timestep(model, BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction), bond_length=2 * u.nanometer)
    return model, BrownianDynamics(timestep=dt, friction=scene.friction), scene


def _simulation(model, dynamics, backend, *, chains=True, species=True, platform="Reference"):
    options = dict(chain_length=CHAIN, bond_length=2.0 * u.nanometer) if chains else {}
    if species:
        options["species"] = [0, 1] * (N // CHAIN // 2) if chains else [0, 1] * (N // 2)
    box = model.box_length_for(N)
    edges = [box, box, box + 2 * model.cutoff] if model.wall is not None else box
    simulation = model.create_simulation(N, dynamics, box_length=edges, platform=platform, backend=backend, seed=3,
                                         positions="random-walk" if chains else "random", **options)
    return simulation


def _tensor(simulation):
    state = simulation.context.getState(getPositions=True, getParameters=True)
    x = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
    return pressure_tensor(build_of(simulation), x, box)


WALL = FlatWall(affinity=1.5, half_thickness=2.0 * u.nanometer)


@pytest.mark.parametrize("backend", ["customgb", "numba"])
@pytest.mark.parametrize("terms", [
    {},  # chain springs only
    {"chi": 1.2},
    {"square_gradient": 40.0 * KAPPA_UNIT},
    {"wall": WALL},
    {"chi": 1.2, "square_gradient": 40.0 * KAPPA_UNIT, "wall": WALL},
], ids=["springs", "chi", "sg", "wall", "all"])
def test_the_pressure_tensor_has_every_term(terms, backend):
    """trace/3 of pressure_tensor = -dE/dV + NkT/V of the whole System, term by term and all together.

    The finite difference has a relative error ~(1e-5)^2 and the energy's rounding; a term left
    out of the virial moves the trace by its own part, which is checked to be far larger.
    """
    model, dynamics, _ = _melt(**terms)
    simulation = _simulation(model, dynamics, backend)
    tensor = _tensor(simulation)
    reference = pressure_by_volume_scaling(simulation.context, model)
    build = build_of(simulation)
    assert np.trace(tensor) / 3.0 == pytest.approx(reference, rel=1e-6, abs=1e-6)
    state = simulation.context.getState(getPositions=True)
    x = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
    for term in build.terms:  # each term's own part is resolved by the check above
        part = np.trace(term.virial(build, x, box, model.cw)) / 3.0
        assert abs(part) > 1e3 * 1e-6 * max(1.0, abs(reference)), term.name


def test_sample_pressure_on_chains_with_chi_agrees_with_volume_scaling():
    """The issue's case: sample_pressure's samples are the whole System's pressure (its last one, same state)."""
    model, dynamics, _ = _melt(chi=1.2)
    simulation = _simulation(model, dynamics, "numba", platform="CPU")
    _, samples = sample_pressure(simulation, model, dynamics, 400, sample_interval=20)
    assert samples[-1] == pytest.approx(pressure_by_volume_scaling(simulation.context, model), rel=1e-6)


def test_calibrate_keeps_every_term(tmp_path):
    """calibrate returns a model with the square-gradient (and chi) terms it was given, and builds them."""
    model, dynamics, scene = _melt(square_gradient=40.0 * KAPPA_UNIT, chi=0.5)
    npt = BrownianDynamics(timestep=dynamics.timestep, friction=scene.friction, pressure=1 * u.atmosphere)
    with pytest.raises(ValueError, match="chi term .*needs species.*calibrate"):
        calibrate(model, npt, N, 100, tmp_path, max_iterations=1, restore_diffusion=False, progress=False)
    calibrated, _, _ = calibrate(model, npt, N, 200, tmp_path, max_iterations=1, restore_diffusion=False,
                                 progress=False, species=[0, 1] * (N // 2), frame_interval=50, report_interval=10)
    assert [type(t) for t in calibrated.terms] == [type(t) for t in model.terms]
    assert calibrated.term("square_gradient").kappa == model.term("square_gradient").kappa
    assert calibrated.chi == 0.5
    names = [f.getName() for f in calibrated.create_system(N, model.box_length_for(N), species=[0, 1] * (N // 2)).getForces()]
    assert "SquareGradient" in names and "FloryHugginsChi" in names


@pytest.mark.parametrize("terms,name", [
    ({"square_gradient": 40.0 * KAPPA_UNIT}, "square-gradient term"),
    ({"chi": 1.2}, "chi term"),
    ({"wall": WALL}, "flat wall"),
])
def test_write_lammps_refuses_what_it_cannot_export(tmp_path, terms, name):
    model, dynamics, _ = _melt(**terms)
    simulation = _simulation(model, dynamics, "numba", chains=False, species="chi" in terms)
    with pytest.raises(TermNotSupported, match=f"write_lammps cannot honour the model's {name}"):
        lammps.write_lammps(simulation, model, dynamics, tmp_path)
    assert not (tmp_path / lammps.INPUT).exists()


def test_write_lammps_exports_the_chain_springs(tmp_path):
    model, dynamics, _ = _melt()
    simulation = _simulation(model, dynamics, "numba", species=False)
    lammps.write_lammps(simulation, model, dynamics, tmp_path)
    data = (tmp_path / lammps.DATA).read_text()
    assert f"{N - N // CHAIN} bonds" in data


def test_workflows_refuse_by_name_before_running():
    chi_model, dynamics, scene = _melt(chi=1.2)
    with pytest.raises(ValueError, match="chi term .*needs species.*nvt_pressure_slope"):
        nvt_pressure_slope(chi_model, dynamics, N, 400)
    with pytest.raises(TermNotSupported, match="sampling_bias cannot honour the model's chi term"):
        sampling_bias(chi_model, dynamics, N)
    wall_model, _, _ = _melt(wall=WALL)
    with pytest.raises(TermNotSupported, match="sampling_bias cannot honour the model's flat wall"):
        sampling_bias(wall_model, dynamics, N)
    sg_model, _, _ = _melt(square_gradient=40.0 * KAPPA_UNIT)
    npt = BrownianDynamics(timestep=dynamics.timestep, friction=scene.friction, pressure=1 * u.atmosphere)
    with pytest.raises(TermNotSupported, match="npt_compressibility cannot honour the model's square-gradient term"):
        npt_compressibility(sg_model, npt, N, 100)


def test_the_bias_counts_the_square_gradient():
    """sampling_bias with an SG term: its modes are stiffer, so the variance at dt -> 0 is smaller."""
    model, dynamics, _ = _melt()
    sg_model, _, _ = _melt(square_gradient=400.0 * KAPPA_UNIT)
    assert sampling_bias(sg_model, dynamics, N).density_variance_exact < sampling_bias(model, dynamics, N).density_variance_exact


def test_model_keywords_and_term_objects_are_the_same():
    scene = hdpe_melt()
    by_keyword = KernelBDModel(scene.fluid, n_neighbors=32, chi=0.7, square_gradient=10.0 * KAPPA_UNIT, wall=WALL)
    by_object = KernelBDModel(scene.fluid, n_neighbors=32, terms=(Chi(0.7), SquareGradient(10.0 * KAPPA_UNIT), WALL))
    assert [type(t) for t in by_keyword.terms] == [type(t) for t in by_object.terms]
    assert by_keyword.chi == by_object.chi == 0.7 and by_keyword.wall is WALL
    plain = KernelBDModel(scene.fluid, n_neighbors=32, chi=0.0, square_gradient=0.0 * KAPPA_UNIT)
    assert plain.terms == () and plain.chi == 0.0 and plain.wall is None and plain.square_gradient is None
    with pytest.raises(TypeError, match="unknown keyword.*slip_sprigs"):
        KernelBDModel(scene.fluid, n_neighbors=32, slip_sprigs=1)
    with pytest.raises(ValueError, match="chi term .* twice"):
        KernelBDModel(scene.fluid, n_neighbors=32, chi=0.7, terms=(Chi(0.3),))


class Tether(Term):
    """A term defined outside the package: each particle tied to the box centre in z by a harmonic spring."""

    name = "z tether (a test's own term)"

    def __init__(self, k):
        self.k = k

    def forces(self, build):
        force = openmm.CustomExternalForce(f"{self.k}*0.5*(z - {build.edges[2] / 2})^2")
        for i in range(build.n_particles):
            force.addParticle(i, [])
        return [force]

    def stiffness_bound(self, model, number_density, k, w_hat):
        return 0.0, self.k

    def virial(self, build, positions, box, cw):
        # U depends on z itself about a fixed centre c (a number in the expression): dU/d(strain) = k (z - c) z
        z = positions[:, 2]
        tensor = np.zeros((3, 3))
        tensor[2, 2] = -self.k * float(np.sum((z - build.edges[2] / 2) * z)) / float(np.prod(box))
        return tensor


def test_a_new_term_needs_no_change_to_the_core(tmp_path):
    """The builder builds a term it has never heard of, the estimate and the pressure count it,
    and a workflow it does not support (LAMMPS) names it."""
    scene = hdpe_melt()
    base = KernelBDModel(scene.fluid, n_neighbors=32)
    model = KernelBDModel(scene.fluid, n_neighbors=32, terms=(Tether(50.0),))
    dynamics = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    assert critical_timestep(model, dynamics) < critical_timestep(base, dynamics)
    assert ChainSprings not in [type(t) for t in model.terms]
    simulation = model.create_simulation(N, dynamics, platform="Reference", positions="random", backend="customgb")
    assert len(simulation.system.getForces()) == 2
    assert np.trace(_tensor(simulation)) / 3 == pytest.approx(pressure_by_volume_scaling(simulation.context, model), rel=1e-6)
    with pytest.raises(TermNotSupported, match="write_lammps cannot honour the model's z tether"):
        lammps.write_lammps(simulation, model, dynamics, tmp_path)
