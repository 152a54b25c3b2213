"""The numba computations sort particles by cell inside every call; what they return is in the caller's order.

Permuting the input permutes the forces the same way and leaves the energy
and the virial unchanged (to rounding: the order of the sums inside a cell
follows the input order). The permutation is compared with the cell order the
computation itself uses, so a result returned in cell order would fail.
"""

import numpy as np
import pytest

from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.forces.cell_pass import sort_into_cells
from openmm_kernelbd.forces.chi import chi_prefactor
from openmm_kernelbd.forces.chi_numba import ChiComputation
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.forces.square_gradient import SquareGradientComputation
from test_force import helfand_case
from test_square_gradient import kappa_scale

#: The same pair sums taken in another order: a few ulps of the largest term.
ORDER_RTOL = 1e-12

N_PARTICLES = 400


def cases():
    fluid, _ = helfand_case()
    model = KernelBDModel(fluid, n_neighbors=40, cw=0.97)
    species = np.random.default_rng(4).integers(0, 2, N_PARTICLES)
    return model, {
        "eos": (lambda s: KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=1), lambda c, p, b, s: c.energy_and_forces(p, b, model.cw)),
        "square gradient": (lambda s: SquareGradientComputation(model.kernel, model.rc, 0.3 * kappa_scale(model), threads=1), lambda c, p, b, s: c.energy_and_forces(p, b, model.cw)),
        "chi": (lambda s: ChiComputation(model.kernel, model.rc, s, chi_prefactor(model.fluid), threads=1), lambda c, p, b, s: c.energy_and_forces(p, b, 1.3, model.cw)),
    }, species


@pytest.mark.parametrize("term", ["eos", "square gradient", "chi"])
def test_permuted_input_gives_permuted_forces(term):
    model, builders, species = cases()
    make, evaluate = builders[term]
    edge = (N_PARTICLES / model.fluid.reference_number_density) ** (1 / 3)
    box = np.full(3, edge)
    positions = np.random.default_rng(2).uniform(-0.5, 1.5, (N_PARTICLES, 3)) * edge  # some outside the box
    permutation = np.random.default_rng(3).permutation(N_PARTICLES)

    first = make(species)
    energy, forces = evaluate(first, positions, box, species)
    cell_order = sort_into_cells(positions, box, first._cells(box))[3]
    assert not np.array_equal(cell_order, np.arange(N_PARTICLES))  # the sort does reorder here
    assert np.max(np.abs(forces[cell_order] - forces)) > 0.1 * np.max(np.abs(forces))  # and order matters

    second = make(species[permutation])
    permuted_energy, permuted_forces = evaluate(second, positions[permutation], box, species[permutation])
    scale = np.max(np.abs(forces))
    assert np.max(np.abs(permuted_forces - forces[permutation])) <= ORDER_RTOL * scale
    assert permuted_energy == pytest.approx(energy, rel=ORDER_RTOL)
    assert np.max(np.abs(second.last_virial - first.last_virial)) <= ORDER_RTOL * np.max(np.abs(first.last_virial))


def test_the_state_is_read_in_particle_order_into_the_kept_buffer():
    import openmm.unit as u

    from openmm_kernelbd.forces.cell_pass import state_positions_and_edges
    from test_numba_virial import random_state

    model, _, _ = cases()
    positions, box, state = random_state(model, n_particles=50)
    buffer = np.zeros((50, 3))
    kept, edges = state_positions_and_edges(state, buffer)
    public, public_edges = state_positions_and_edges(state)  # without a buffer: OpenMM's public route
    assert kept is buffer
    assert np.array_equal(kept, state.getPositions(asNumpy=True).value_in_unit(u.nanometer))
    assert np.array_equal(public, kept) and np.allclose(kept, positions, rtol=0, atol=1e-12)
    assert np.array_equal(edges, public_edges) and np.allclose(edges, box, rtol=1e-15)
