"""The Flory-Huggins chi term (forces/chi.py, forces/chi_numba.py) against a numpy twin, finite
differences, other platforms and the volume derivative of the energy.

The twin is written from the energy of docs/blend/README.md, not from the package:
``E_chi = (chi kT/n_r) Cw sum_{i in A, j in B} w(r_ij)`` over all pairs by minimum
image, Lucy's kernel in closed form (tests/reference.py).
"""

import numpy as np
import openmm
import openmm.unit as u
import pytest

from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.forces.chi import FORCE_NAME, chi_force, chi_virial, cross_densities, species_per_particle
from openmm_kernelbd.pressure import virial_pressure
from reference import energy_and_forces, lucy, lucy_d1, pair_geometry
from test_force import REFERENCE_RTOL, SINGLE_FORCE_RTOL, SINGLE_RTOL, _has_platform, configuration, helfand_case

# Central differences in ln L with relative step 1e-5 (as tests/test_pressure.py).
SCALING_RTOL = 1e-6
# Position central differences with h = 1e-5 nm: O(h^2) ~1e-10 relative, round-off ~1e-9.
FD_RTOL = 1e-6


def chi_twin(positions, box, rc, cw, chi, kT, n_r, species):
    """E_chi [kJ/mol] and its forces [kJ/mol/nm], brute force."""
    i, j, d, r = pair_geometry(positions, box)
    cross = species[i] != species[j]
    prefactor = chi * kT / n_r * cw
    energy = prefactor * float(np.sum(lucy(r[cross], rc)))
    with np.errstate(invalid="ignore", divide="ignore"):
        scalar = np.where(cross & (r > 0), -prefactor * lucy_d1(r, rc) / r, 0.0)
    forces = np.zeros_like(positions)
    np.add.at(forces, i, scalar[:, None] * d)
    np.add.at(forces, j, -scalar[:, None] * d)
    return energy, forces


def blend(nc=64, cw=0.98, chi=1.7):
    fluid, twin = helfand_case()
    return KernelBDModel(fluid, n_neighbors=nc, cw=cw, chi=chi), twin


def labels_for(n, seed=0):
    return np.random.default_rng(seed).integers(0, 2, n)


def evaluate(model, positions, box, species, platform="Reference", backend="customgb", threads=None):
    box = np.broadcast_to(np.asarray(box, dtype=float), (3,))
    system = model.create_system(len(positions), box * u.nanometer, backend=backend, threads=threads, species=species)
    context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName(platform))
    context.setPositions(positions)
    state = context.getState(getEnergy=True, getForces=True)
    return (state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole),
            state.getForces(asNumpy=True).value_in_unit(u.kilojoule_per_mole / u.nanometer), context)


def expected(model, twin, positions, box, species):
    box = np.broadcast_to(np.asarray(box, dtype=float), (3,))
    e_eos, f_eos = energy_and_forces(positions, box, model.rc, model.cw, twin)
    e_chi, f_chi = chi_twin(positions, box, model.rc, model.cw, model.chi, model.fluid.kT, twin.nr, species)
    return e_eos + e_chi, f_eos + f_chi, e_chi


@pytest.mark.parametrize("backend", ["customgb", "numba"])
def test_energy_and_forces_match_the_twin(backend):
    model, twin = blend()
    positions, box = configuration(model, 400, 1.0, seed=2)
    species = labels_for(400)
    energy, forces, _ = evaluate(model, positions, box, species, backend=backend, threads=1 if backend == "numba" else None)
    ref_energy, ref_forces, e_chi = expected(model, twin, positions, box, species)
    # The chi energy is a visible part of the total, so a wrong prefactor could not pass.
    assert abs(e_chi) > 1e3 * REFERENCE_RTOL * abs(ref_energy)
    assert energy == pytest.approx(ref_energy, rel=REFERENCE_RTOL)
    assert np.max(np.abs(forces - ref_forces)) <= REFERENCE_RTOL * np.max(np.abs(ref_forces))


def test_forces_are_minus_energy_gradient():
    model, _ = blend(nc=32, chi=4.0)
    positions, box = configuration(model, 300, 1.0, seed=3, jitter=0.25)
    species = labels_for(300, seed=1)
    _, forces, context = evaluate(model, positions, box, species)
    h = 1e-5
    rng = np.random.default_rng(0)
    for particle, axis in zip(rng.integers(0, len(positions), 6), rng.integers(0, 3, 6)):
        energies = []
        for sign in (+1, -1):
            moved = positions.copy()
            moved[particle, axis] += sign * h
            context.setPositions(moved)
            energies.append(context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole))
        numerical = -(energies[0] - energies[1]) / (2 * h)
        assert numerical == pytest.approx(forces[particle, axis], rel=FD_RTOL, abs=FD_RTOL * np.max(np.abs(forces)))


def test_pair_on_both_sides_of_the_cutoff_and_a_like_pair():
    model, twin = blend(nc=32, chi=2.5)
    rc, box = model.rc, 5 * model.rc
    for r in (1e-9, 0.5 * rc, rc * (1 - 1e-6), rc * (1 + 1e-6), 1.5 * rc):
        positions = np.array([[1.0, 1.0, 1.0], [1.0 + r, 1.0, 1.0]])
        for species in ([0, 1], [1, 1]):
            species = np.array(species)
            energy, forces, _ = evaluate(model, positions, box, species)
            ref_energy, ref_forces, _ = expected(model, twin, positions, box, species)
            assert energy == pytest.approx(ref_energy, rel=REFERENCE_RTOL)
            assert np.allclose(forces, ref_forces, rtol=REFERENCE_RTOL, atol=1e-12)


def test_chi_and_cw_change_in_a_live_context():
    model, twin = blend(chi=1.0)
    positions, box = configuration(model, 300, 1.0, seed=5)
    species = labels_for(300, seed=2)
    for backend in ("customgb", "numba"):
        _, _, context = evaluate(model, positions, box, species, backend=backend)
        context.setParameter("chi", 3.0)
        context.setParameter("Cw", 0.95)
        energy = context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole)
        changed = KernelBDModel(model.fluid, cutoff=model.cutoff, cw=0.95, chi=3.0)
        assert energy == pytest.approx(expected(changed, twin, positions, box, species)[0], rel=REFERENCE_RTOL)


def _compare_platform(platform):
    model, _ = blend(chi=2.0)
    positions, box = configuration(model, 500, 1.0, seed=11)
    species = labels_for(500, seed=3)
    ref_energy, ref_forces, _ = evaluate(model, positions, box, species)
    energy, forces, _ = evaluate(model, positions, box, species, platform)
    assert energy == pytest.approx(ref_energy, rel=SINGLE_RTOL)
    assert np.max(np.abs(forces - ref_forces)) <= SINGLE_FORCE_RTOL * np.max(np.abs(ref_forces))
    # The chi force alone (it is a few percent of the total here), against Reference.
    parts = []
    for name in ("Reference", platform):
        system = openmm.System()
        system.setDefaultPeriodicBoxVectors(*(openmm.Vec3(*row) for row in np.diag([box] * 3)))
        for _ in range(len(positions)):
            system.addParticle(model.fluid.mass)
        system.addForce(chi_force(model.fluid, model.kernel, model.rc, model.chi, species, model.cw))
        context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName(name))
        context.setPositions(positions)
        state = context.getState(getEnergy=True, getForces=True)
        parts.append((state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole), state.getForces(asNumpy=True)._value))
    assert parts[1][0] == pytest.approx(parts[0][0], rel=SINGLE_RTOL)
    assert np.max(np.abs(parts[1][1] - parts[0][1])) <= SINGLE_FORCE_RTOL * np.max(np.abs(parts[0][1]))


def test_cpu_platform_matches_reference():
    _compare_platform("CPU")


@pytest.mark.opencl
@pytest.mark.skipif(not _has_platform("OpenCL"), reason="OpenMM's OpenCL platform is not available (install pocl-opencl-icd)")
def test_opencl_platform_matches_reference():
    _compare_platform("OpenCL")


@pytest.mark.parametrize("backend", ["customgb", "numba"])
def test_pressure_tensor_is_the_box_derivative_of_the_energy(backend):
    # P_aa = N kT/V - (1/V) dE/d ln L_a, by central differences of the Context's
    # energy under an affine stretch of one edge; an anisotropic configuration
    # (a slab of A in B) so that the three components differ.
    model, _ = blend(chi=3.0)
    positions, box = configuration(model, 400, 1.0, seed=4, jitter=0.2)
    species = (np.mod(positions[:, 2], box) < 0.5 * box).astype(int)
    edges = np.array([box, box, box])
    _, _, context = evaluate(model, positions, edges, species, backend=backend)
    tensor = virial_pressure(model, positions, edges) + chi_virial(model, species, positions, edges)
    chi_part = chi_virial(model, species, positions, edges)
    assert abs(chi_part[2, 2] - chi_part[0, 0]) > 1e-3 * abs(tensor[2, 2])  # the chi term is anisotropic here
    volume = float(np.prod(edges))
    step = 1e-5
    for axis in range(3):
        energies = []
        for sign in (+1, -1):
            scale = np.ones(3)
            scale[axis] = 1 + sign * step
            context.setPeriodicBoxVectors(*(openmm.Vec3(*row) for row in np.diag(edges * scale)))
            context.setPositions(positions * scale)
            energies.append(context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole))
        by_scaling = len(positions) * model.fluid.kT / volume - (energies[0] - energies[1]) / (2 * step) / volume
        assert tensor[axis, axis] == pytest.approx(by_scaling, rel=SCALING_RTOL)


def test_cross_densities_sum_to_the_energy():
    model, twin = blend(chi=2.0)
    positions, box = configuration(model, 300, 1.0, seed=6)
    species = labels_for(300, seed=4)
    n_other = cross_densities(model, species, positions, [box] * 3)
    e_chi = chi_twin(positions, np.full(3, box), model.rc, model.cw, model.chi, model.fluid.kT, twin.nr, species)[0]
    assert model.chi * model.fluid.kT / twin.nr * n_other[species == 0].sum() == pytest.approx(e_chi, rel=1e-12)
    assert n_other[species == 1].sum() == pytest.approx(n_other[species == 0].sum(), rel=1e-12)


def test_the_term_is_added_only_when_asked():
    model, _ = blend(chi=0.0)
    names = [f.getName() for f in model.create_system(100, 10 * u.nanometer, species=labels_for(100)).getForces()]
    assert FORCE_NAME not in names
    names = [f.getName() for f in model.create_system(100, 10 * u.nanometer).getForces()]
    assert FORCE_NAME not in names
    model, _ = blend(chi=1.0)
    assert FORCE_NAME not in [f.getName() for f in model.create_system(100, 10 * u.nanometer, species=np.zeros(100, int)).getForces()]
    with pytest.raises(ValueError, match="chi term .*needs species"):
        model.create_system(100, 10 * u.nanometer)
    with pytest.raises(ValueError, match="0 \\(A\\) or 1 \\(B\\)"):
        model.create_system(100, 10 * u.nanometer, species=np.full(100, 2))
    with pytest.raises(ValueError, match="dimensionless"):
        KernelBDModel(model.fluid, n_neighbors=64, chi=1.0 * u.kelvin)


def test_species_per_chain():
    assert species_per_particle([0, 1, 1], 12, chain_length=4).tolist() == [0] * 4 + [1] * 8
    with pytest.raises(ValueError, match="one per chain"):
        species_per_particle([0, 1], 12, chain_length=4)
    model, _ = blend(nc=32, chi=1.5)
    system = model.create_system(40, 12 * u.nanometer, chain_length=4, bond_length=2 * u.nanometer, species=[0, 1] * 5)
    force = [f for f in system.getForces() if f.getName() == FORCE_NAME][0]
    group_a, group_b = force.getInteractionGroupParameters(0)
    assert sorted(group_a) == [k for k in range(40) if (k // 4) % 2 == 0]
    assert sorted(group_b) == [k for k in range(40) if (k // 4) % 2 == 1]
