"""``last_virial`` of the numba computations (EoS, square gradient, chi) against the numpy pressure tensors.

Each numba force pass sums W_ab = sum over pairs of d_a F_b (d = r_i - r_j,
minimum image; F the force on i from j) while it computes the forces; the
numpy routes (``pressure.virial_pressure``, ``square_gradient_virial``,
``chi_virial``) find the pairs with a k-d tree and form the same tensor
independently. The configurations are random, in a box with three different
edges, so that the off-diagonal elements are non-zero and the axes cannot be
mixed up unnoticed. The computations are called with a State from a
Reference-platform Context, as OpenMM calls them.
"""

import numba
import numpy as np
import openmm
import openmm.unit as u
import pytest

from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.forces.chi import chi_prefactor, chi_virial
from openmm_kernelbd.forces.chi_numba import ChiComputation
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.forces.square_gradient import KAPPA_UNIT, SquareGradientComputation, square_gradient_virial
from openmm_kernelbd.pressure import virial_pressure
from test_force import helfand_case
from test_square_gradient import kappa_scale

#: Both routes sum the same ~10^4 pair terms in double precision in different
#: orders; the off-diagonal elements are sums of terms of both signs, so the
#: error is measured against the largest element: 1e-10 leaves a factor
#: ~10^4 over the rounding (~1e-14 relative per element).
VIRIAL_RTOL = 1e-10

EDGES = np.array([1.0, 1.13, 0.91])  # times the cube edge at the reference density


def random_state(model, n_particles=500, seed=3, parameters=None):
    """Random positions [nm] in an orthorhombic box [nm], and a State of them from a Reference Context."""
    edge = (n_particles / model.fluid.reference_number_density) ** (1 / 3)
    box = edge * EDGES / np.prod(EDGES) ** (1 / 3)
    positions = np.random.default_rng(seed).uniform(0.0, 1.0, (n_particles, 3)) * box
    system = openmm.System()
    for _ in range(n_particles):
        system.addParticle(1.0)
    system.setDefaultPeriodicBoxVectors(*(np.diag(box) * u.nanometer))
    holder = openmm.CustomExternalForce("0")  # declares the global parameters the computations read
    for name, value in (parameters or {}).items():
        holder.addGlobalParameter(name, value)
    system.addForce(holder)
    context = openmm.Context(system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions * u.nanometer)
    return positions, box, context.getState(getPositions=True, getParameters=True)


def assert_tensor_close(tensor, reference):
    assert tensor.shape == (3, 3)
    assert np.max(np.abs(tensor - reference)) <= VIRIAL_RTOL * np.max(np.abs(reference))
    assert np.max(np.abs(reference - np.diag(np.diag(reference)))) > 1e-3 * np.max(np.abs(reference))  # off-diagonals tested


def test_eos_virial_matches_virial_pressure():
    fluid, _ = helfand_case()
    model = KernelBDModel(fluid, n_neighbors=48, cw=0.97)
    positions, box, state = random_state(model, parameters={"Cw": model.cw})
    computation = KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=1)
    assert computation.last_virial is None
    computation(state)
    volume = float(np.prod(box))
    ideal = np.eye(3) * len(positions) * model.fluid.kT
    assert_tensor_close((ideal + computation.last_virial) / volume, virial_pressure(model, positions, box))


def test_square_gradient_virial_matches_the_numpy_tensor():
    fluid, _ = helfand_case()
    model = KernelBDModel(fluid, n_neighbors=48, cw=0.97)
    positions, box, state = random_state(model, parameters={"Cw": model.cw})
    kappa = 0.3 * kappa_scale(model)
    computation = SquareGradientComputation(model.kernel, model.rc, kappa, threads=1)
    computation(state)
    reference = square_gradient_virial(model, kappa * KAPPA_UNIT, positions, box)
    assert_tensor_close(computation.last_virial / float(np.prod(box)), reference)


def test_chi_virial_matches_the_numpy_tensor():
    fluid, _ = helfand_case()
    model = KernelBDModel(fluid, n_neighbors=48, cw=0.97, chi=1.7)
    species = np.random.default_rng(5).integers(0, 2, 500)
    positions, box, state = random_state(model, parameters={"chi": model.chi, "Cw": model.cw})
    computation = ChiComputation(model.kernel, model.rc, species, chi_prefactor(model.fluid), threads=1)
    computation(state)
    reference = chi_virial(model, species, positions, box)
    assert_tensor_close(computation.last_virial / float(np.prod(box)), reference)


def test_nan_positions_give_a_nan_virial():
    fluid, _ = helfand_case()
    model = KernelBDModel(fluid, n_neighbors=48)
    positions, box, _ = random_state(model)
    positions[7, 1] = np.nan
    computation = KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=1)
    computation.energy_and_forces(positions, box, 1.0)
    assert computation.last_virial.shape == (3, 3) and np.isnan(computation.last_virial).all()


@pytest.mark.parametrize("threads", [1, 2])
def test_the_virial_does_not_depend_on_the_thread_count(threads):
    if threads > numba.config.NUMBA_NUM_THREADS:
        pytest.skip("numba has a single thread here")
    fluid, _ = helfand_case()
    model = KernelBDModel(fluid, n_neighbors=48)
    positions, box, _ = random_state(model)
    results = []
    for count in (1, threads):
        computation = KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=count)
        computation.energy_and_forces(positions, box, 1.0)
        results.append(computation.last_virial)
    assert np.array_equal(results[0], results[1])
