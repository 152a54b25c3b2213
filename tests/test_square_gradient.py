"""The square-gradient term (square_gradient.py) against a numpy twin, finite differences and box scaling.

The twin below is written from docs/theory.md section 9.1, not from the package:
all pairs by minimum image, Lucy's kernel in closed form, and forces by
complex-step differentiation of the twin's energy (exact to round-off and
independent of the chain-rule algebra of the package).
"""

import importlib
import pickle
import sys
from pathlib import Path

import numpy as np
import openmm
import openmm.unit as u
import pytest

from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.pressure import virial_pressure
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.forces.square_gradient import (
    FORCE_NAME,
    KAPPA_UNIT,
    SquareGradientComputation,
    add_square_gradient,
    kappa_sg_value,
    kernel_density_gradients,
    square_gradient_virial,
)
from test_force import build, configuration

# Double precision everywhere; the package and the twin differ by summation
# order only (and the complex step is exact to round-off).
REFERENCE_RTOL = 1e-10
# Central differences with h = 1e-5 nm: O(h^2) error ~1e-10 relative, round-off ~1e-9.
FD_RTOL = 1e-6
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


# -- the twin ------------------------------------------------------------------------------


def _lucy(r, rc):
    x = r / rc
    inside = np.real(x) < 1
    return np.where(inside, 105.0 / (16 * np.pi * rc**3) * (1 + 3 * x) * (1 - x) ** 3, 0.0)


def _lucy_d1_over_r(r, rc):
    """w'(r)/r = -315/(4 pi rc^5) (1 - r/rc)^2, finite at r = 0."""
    x = r / rc
    return np.where(np.real(x) < 1, -315.0 / (4 * np.pi * rc**5) * (1 - x) ** 2, 0.0)


def twin_energy(positions, box, rc, cw, kappa):
    """A_SG = sum_k (kappa/2)|grad n_k|^2/n_k, grad n_k = Cw sum_j w'(r_jk)(r_k - r_j)/r_jk (works on complex positions)."""
    n_particles = len(positions)
    i, j = np.triu_indices(n_particles, k=1)
    d = positions[i] - positions[j]
    d = d - box * np.round(np.real(d) / box)
    r = np.sqrt(np.sum(d * d, axis=1))  # not abs(): stays analytic for the complex step
    w = _lucy(r, rc)
    n = np.full(n_particles, 105.0 / (16 * np.pi * rc**3), dtype=positions.dtype)
    np.add.at(n, i, w)
    np.add.at(n, j, w)
    n = cw * n
    u_pair = _lucy_d1_over_r(r, rc)[:, None] * d
    grad = np.zeros_like(positions)
    np.add.at(grad, i, u_pair)
    np.add.at(grad, j, -u_pair)
    grad = cw * grad
    return np.sum(0.5 * kappa * np.sum(grad * grad, axis=1) / n)


def twin_forces(positions, box, rc, cw, kappa, coordinates):
    """-dA/dx for the (particle, axis) pairs given, by complex step (h = 1e-30 nm)."""
    h = 1e-30
    out = []
    for particle, axis in coordinates:
        moved = positions.astype(complex)
        moved[particle, axis] += 1j * h
        out.append(-np.imag(twin_energy(moved, box, rc, cw, kappa)) / h)
    return np.array(out)


# -- helpers ----------------------------------------------------------------------------------


def kappa_scale(model):
    """kappa* = rc^2/(kappa_r nr^2) [kJ/mol nm^5]: the SG coefficient whose width is ~rc."""
    fluid = model.fluid
    n_r = fluid.reference_number_density
    return model.rc**2 / (fluid.eos.reference_compressibility(fluid.kelvin) * n_r**2)


def sg_context(model, positions, box, kappa, cw=None, platform="Reference"):
    """A Context with the EoS force (group 0) and the SG force (group 1)."""
    system = model.create_system(len(positions), float(np.max(box)) * u.nanometer)
    index = add_square_gradient(system, model, kappa * KAPPA_UNIT)
    system.getForce(index).setForceGroup(1)
    context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName(platform))
    edges = np.broadcast_to(np.asarray(box, dtype=float), (3,))
    context.setPeriodicBoxVectors(*(openmm.Vec3(*row) for row in np.diag(edges)))
    context.setPositions(positions)
    if cw is not None:
        context.setParameter("Cw", cw)
    return context


def group_energy_forces(context, group):
    state = context.getState(getEnergy=True, getForces=True, groups={group})
    return (
        state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole),
        np.asarray(state.getForces(asNumpy=True).value_in_unit(u.kilojoule_per_mole / u.nanometer)),
    )


# -- energy and forces -----------------------------------------------------------------------

CASES = [(32, 1.0, 200), (64, 0.97, 220), (128, 1.03, 300)]  # (Nc, Cw, N): boxes 2.1-3.0 rc


@pytest.mark.parametrize("nc,cw,n_particles", CASES)
def test_energy_and_forces_match_the_twin(nc, cw, n_particles):
    model, _ = build("helfand", nc, cw)
    positions, box = configuration(model, n_particles, 1.0, seed=nc)
    kappa = 0.3 * kappa_scale(model)
    context = sg_context(model, positions, box, kappa)
    energy, forces = group_energy_forces(context, 1)
    ref_energy = twin_energy(positions, np.full(3, box), model.rc, cw, kappa)
    assert ref_energy > 0
    assert energy == pytest.approx(ref_energy, rel=REFERENCE_RTOL)
    rng = np.random.default_rng(nc)
    coordinates = list(zip(rng.integers(0, n_particles, 40), rng.integers(0, 3, 40)))
    ref = twin_forces(positions, np.full(3, box), model.rc, cw, kappa, coordinates)
    got = np.array([forces[p, a] for p, a in coordinates])
    assert np.max(np.abs(got - ref)) <= REFERENCE_RTOL * np.max(np.abs(forces))


def test_forces_are_minus_energy_gradient_and_sum_to_zero():
    model, _ = build("helfand", 64, 0.99)
    positions, box = configuration(model, 400, 1.0, seed=3, jitter=0.3)
    calc = SquareGradientComputation(model.kernel, model.rc, kappa_scale(model))
    edges = [box] * 3
    _, forces = calc.energy_and_forces(positions, edges, 0.99)
    assert np.max(np.abs(forces.sum(axis=0))) <= 1e-10 * np.max(np.abs(forces)) * len(positions)
    h = 1e-5
    rng = np.random.default_rng(0)
    for particle, axis in zip(rng.integers(0, len(positions), 6), rng.integers(0, 3, 6)):
        energies = []
        for sign in (+1, -1):
            moved = positions.copy()
            moved[particle, axis] += sign * h
            energies.append(calc.energy_and_forces(moved, edges, 0.99)[0])
        numerical = -(energies[0] - energies[1]) / (2 * h)
        assert numerical == pytest.approx(forces[particle, axis], rel=FD_RTOL, abs=FD_RTOL * np.max(np.abs(forces)))


def test_large_box_and_coincident_particles():
    # 1500 particles (4+ rc per edge: one image per neighbour cell) and two particles
    # at the same spot (H(0) = w''(0) I, finite): against the twin.
    model, _ = build("helfand", 32, 1.0)
    positions, box = configuration(model, 1500, 1.0, seed=2)
    positions[1] = positions[0]
    kappa = kappa_scale(model)
    energy, forces = SquareGradientComputation(model.kernel, model.rc, kappa).energy_and_forces(positions, [box] * 3, 1.0)
    assert energy == pytest.approx(twin_energy(positions, np.full(3, box), model.rc, 1.0, kappa), rel=REFERENCE_RTOL)
    coordinates = [(0, 0), (1, 2), (7, 1), (1200, 0)]
    ref = twin_forces(positions, np.full(3, box), model.rc, 1.0, kappa, coordinates)
    assert np.allclose([forces[p, a] for p, a in coordinates], ref, rtol=0, atol=REFERENCE_RTOL * np.max(np.abs(forces)))


def test_a_uniform_lattice_has_no_gradient_energy():
    model, _ = build("helfand", 64, 1.0)
    per_edge = 8
    box = per_edge / model.fluid.reference_number_density ** (1 / 3)
    grid = (np.arange(per_edge) + 0.5) * box / per_edge
    lattice = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), axis=-1).reshape(-1, 3)
    calc = SquareGradientComputation(model.kernel, model.rc, kappa_scale(model))
    energy, forces = calc.energy_and_forces(lattice, [box] * 3, 1.0)
    disordered = calc.energy_and_forces(configuration(model, len(lattice), 1.0, seed=1)[0], [box] * 3, 1.0)[0]
    assert abs(energy) <= 1e-20 * disordered
    jittered = lattice + np.random.default_rng(0).normal(0, 0.05, lattice.shape)
    assert np.max(np.abs(forces)) <= 1e-10 * np.max(np.abs(calc.energy_and_forces(jittered, [box] * 3, 1.0)[1]))


def test_cw_is_shared_with_the_eos_force_in_a_live_context():
    model, _ = build("helfand", 64, 0.97)
    positions, box = configuration(model, 300, 1.0, seed=9)
    kappa = kappa_scale(model)
    context = sg_context(model, positions, box, kappa)
    assert context.getParameter("Cw") == 0.97
    context.setParameter("Cw", 1.02)
    energy, _ = group_energy_forces(context, 1)
    assert energy == pytest.approx(twin_energy(positions, np.full(3, box), model.rc, 1.02, kappa), rel=REFERENCE_RTOL)
    # The EoS force follows the same parameter.
    eos_energy, _ = group_energy_forces(context, 0)
    expected = KernelDensityComputation(model.fluid, model.kernel, model.rc).energy_and_forces(positions, [box] * 3, 1.02)[0]
    assert eos_energy == pytest.approx(expected, rel=REFERENCE_RTOL)


def _has_platform(name):
    return name in [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]


@pytest.mark.parametrize("platform", ["CPU", pytest.param("OpenCL", marks=[pytest.mark.opencl, pytest.mark.skipif(not _has_platform("OpenCL"), reason="no OpenCL platform")])])
def test_other_platforms_match_reference(platform):
    # The PythonForce computes on the host in double precision on every platform;
    # the platform only stores the result (single precision on CPU/OpenCL forces).
    model, _ = build("helfand", 32, 1.0)
    positions, box = configuration(model, 200, 1.0, seed=6)
    kappa = kappa_scale(model)
    energy, forces = group_energy_forces(sg_context(model, positions, box, kappa), 1)
    other_energy, other_forces = group_energy_forces(sg_context(model, positions, box, kappa, platform=platform), 1)
    assert other_energy == pytest.approx(energy, rel=1e-6)
    assert np.max(np.abs(other_forces - forces)) <= 1e-5 * np.max(np.abs(forces))


# -- the builder hook --------------------------------------------------------------------------


def test_kappa_zero_adds_nothing_and_units_are_checked():
    model, _ = build("helfand", 32, 1.0)
    system = model.create_system(200, model.box_length_for(200))
    count = system.getNumForces()
    assert add_square_gradient(system, model, 0.0 * KAPPA_UNIT) is None
    assert add_square_gradient(system, model, 0.0 * u.joule * u.meter**5) is None
    assert system.getNumForces() == count
    with pytest.raises(TypeError, match="Quantity"):
        add_square_gradient(system, model, 1.0)  # a bare float
    with pytest.raises(TypeError, match="unit"):
        add_square_gradient(system, model, 1.0 * u.joule)  # not energy x length^5
    with pytest.raises(ValueError, match="positive"):
        add_square_gradient(system, model, -1.0 * KAPPA_UNIT)
    assert system.getNumForces() == count
    # Per molecule (J m^5) and molar (kJ/mol nm^5) agree: 1e-63 J m^5 = 1e-63 * N_A * 1e42 kJ/mol nm^5.
    assert kappa_sg_value(1e-63 * u.joule * u.meter**5) == pytest.approx(1e-63 * 6.02214076e23 * 1e45 / 1e3, rel=1e-12)
    index = add_square_gradient(system, model, 1.0 * KAPPA_UNIT)
    assert system.getNumForces() == count + 1 and system.getForce(index).getName() == FORCE_NAME


def test_adding_to_a_simulation_then_reinitializing():
    from openmm_kernelbd import BrownianDynamics
    from openmm_kernelbd.scenes import hdpe_melt

    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=32)
    dynamics = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    simulation = model.create_simulation(200, dynamics, platform="Reference", positions="random", backend="customgb")
    before = simulation.context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole)
    kappa = kappa_scale(model)
    add_square_gradient(simulation.system, model, kappa * KAPPA_UNIT)
    simulation.context.reinitialize(preserveState=True)
    state = simulation.context.getState(getEnergy=True, getPositions=True)
    positions = state.getPositions(asNumpy=True).value_in_unit(u.nanometer)
    box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
    after = state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole)
    assert after - before == pytest.approx(twin_energy(positions, box, model.rc, 1.0, kappa), rel=REFERENCE_RTOL)
    simulation.step(3)


def test_the_computation_pickles():
    model, _ = build("helfand", 32, 1.0)
    positions, box = configuration(model, 200, 1.0, seed=1)
    calc = SquareGradientComputation(model.kernel, model.rc, 5.0, threads=1)
    copy = pickle.loads(pickle.dumps(calc))
    assert copy.kappa_sg == 5.0 and copy.threads == 1
    assert copy.energy_and_forces(positions, [box] * 3, 1.0)[0] == calc.energy_and_forces(positions, [box] * 3, 1.0)[0]


# -- the pressure tensor -------------------------------------------------------------------------


def _scaled_energy(energy_of, positions, box, axis, strain):
    scale = np.ones(3)
    scale[axis] += strain
    return energy_of(positions * scale, box * scale)


def test_pressure_tensor_matches_box_scaling_finite_differences():
    # P_aa = N kT/V - (1/V) dA/d(ln L_a), the box and positions scaled along one axis.
    model, _ = build("helfand", 64, 0.98)
    positions, box = configuration(model, 500, 1.0, seed=4, jitter=0.35)
    edges = box * np.array([1.0, 1.1, 1.3])
    positions = np.mod(positions, box) * edges / box
    kappa = 0.5 * kappa_scale(model)
    sg = SquareGradientComputation(model.kernel, model.rc, kappa)
    eos = KernelDensityComputation(model.fluid, model.kernel, model.rc)

    def sg_energy(x, b):
        return sg.energy_and_forces(x, b, model.cw)[0]

    def total_energy(x, b):
        return sg_energy(x, b) + eos.energy_and_forces(x, b, model.cw)[0]

    volume = np.prod(edges)
    sg_tensor = square_gradient_virial(model, kappa * KAPPA_UNIT, positions, edges)
    full_tensor = virial_pressure(model, positions, edges) + sg_tensor
    assert np.allclose(sg_tensor, sg_tensor.T, rtol=0, atol=1e-10 * np.max(np.abs(sg_tensor)))
    e = 1e-6
    for axis in range(3):
        sg_fd = -(_scaled_energy(sg_energy, positions, edges, axis, e) - _scaled_energy(sg_energy, positions, edges, axis, -e)) / (2 * e * volume)
        total_fd = -(_scaled_energy(total_energy, positions, edges, axis, e) - _scaled_energy(total_energy, positions, edges, axis, -e)) / (2 * e * volume)
        total_fd += len(positions) * model.fluid.kT / volume
        assert sg_tensor[axis, axis] == pytest.approx(sg_fd, rel=FD_RTOL)
        assert full_tensor[axis, axis] == pytest.approx(total_fd, rel=FD_RTOL)
    # The tensor is anisotropic in this box: the test would see a wrong component.
    assert np.ptp(np.diag(sg_tensor)) > 1e-3 * np.max(np.abs(np.diag(sg_tensor)))
    assert np.all(square_gradient_virial(model, 0.0 * KAPPA_UNIT, positions, edges) == 0)


def test_kernel_density_gradients_give_the_energy():
    model, _ = build("helfand", 64, 1.03)
    positions, box = configuration(model, 300, 1.0, seed=12)
    n, grad = kernel_density_gradients(model, positions, [box] * 3)
    kappa = kappa_scale(model)
    assert n.shape == (300,) and grad.shape == (300, 3)
    assert np.sum(0.5 * kappa * np.sum(grad**2, axis=1) / n) == pytest.approx(
        twin_energy(positions, np.full(3, box), model.rc, 1.03, kappa), rel=REFERENCE_RTOL
    )


# -- the free-film example ---------------------------------------------------------------------------


def test_free_film_quick(tmp_path):
    if str(EXAMPLES) not in sys.path:
        sys.path.insert(0, str(EXAMPLES))
    free_film = importlib.import_module("free_film")
    free_film.main(["--quick", "--no-progress", "--out", str(tmp_path)])
    import csv

    rows = list(csv.DictReader(open(tmp_path / "film.csv")))
    assert len(rows) == 3
    assert float(rows[0]["kappa_over_kappa_star"]) == 0.0
    for row in rows:
        assert float(row["liquid_density_nm3"]) > 0 and float(row["width_nm"]) > 0
        assert np.isfinite(float(row["gamma_mN_m"]))
    assert float(rows[1]["theory_gamma_mN_m"]) > 0
    assert (tmp_path / "profiles.png").stat().st_size > 0
