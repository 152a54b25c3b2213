"""Entropic springs and the random-walk start: numpy twins, platforms, statistics."""

import math

import numpy as np
import openmm
import openmm.unit as u
import pytest
from scipy.spatial import cKDTree

from openmm_kernelbd import chains

R_KJ = 8.31446261815324e-3  # kJ/mol/K
KT_450 = R_KJ * 450.0
# Reference is double precision: round-off only.
REFERENCE_RTOL = 1e-12
# CPU and OpenCL evaluate bonds in single precision (a few 1e-7 per bond);
# 1e-5 relative on sums of ~1000 bonds still catches a wrong k or a missing bond.
SINGLE_RTOL = 1e-5


def spring_twin(positions, chain_length, b, kT):
    """U = sum over bonds of 3 kT r^2/(2 b^2) and its forces, with no periodic images (chains whole)."""
    x = positions.reshape(-1, chain_length, 3)
    bond = x[:, 1:] - x[:, :-1]
    energy = 1.5 * kT / b**2 * np.sum(bond**2)
    forces = np.zeros_like(x)
    forces[:, :-1] += 3 * kT / b**2 * bond
    forces[:, 1:] -= 3 * kT / b**2 * bond
    return energy, forces.reshape(-1, 3)


def spring_energy_forces(positions, chain_length, b, kT, box, platform):
    system = openmm.System()
    system.setDefaultPeriodicBoxVectors(*(openmm.Vec3(*row) for row in np.eye(3) * box))
    for _ in range(len(positions)):
        system.addParticle(1.0)
    system.addForce(chains.entropic_spring_force(len(positions), chain_length, b, kT))
    context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName(platform))
    context.setPositions(positions)
    state = context.getState(getEnergy=True, getForces=True)
    return (state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole),
            state.getForces(asNumpy=True).value_in_unit(u.kilojoule_per_mole / u.nanometer))


def melt_start(n=600, chain_length=20, seed=4):
    b = chains.strand_bond_length(chains.polyethylene_r2_per_mass(450 * u.kelvin), 32 * 14.02658 * u.dalton)
    box = (n / 1.03) ** (1 / 3)  # nm, about the Table 1 melt's particle density
    return chains.random_walk_positions(n, chain_length, box, b.value_in_unit(u.nanometer), seed=seed), box, b.value_in_unit(u.nanometer)


def test_polyethylene_strand_at_450_K():
    # 1.25 A^2 mol/g at 413 K, exp(-1.1e-3 x 37) lower at 450 K, times 32 x 14.02658 g/mol.
    r2 = chains.polyethylene_r2_per_mass(450 * u.kelvin).value_in_unit(u.nanometer**2 / u.dalton)
    assert r2 == pytest.approx(1.25e-2 * math.exp(-1.1e-3 * 37.0), rel=1e-12)
    b = chains.strand_bond_length(r2 * u.nanometer**2 / u.dalton, 32 * 14.02658 * u.gram / u.mole)
    assert b.value_in_unit(u.angstrom) == pytest.approx(math.sqrt(1.2e0 * 448.85), rel=2e-3)  # 23.2 A
    with pytest.raises(TypeError):
        chains.strand_bond_length(0.012, 448.85 * u.dalton)


def test_springs_match_twin_on_reference():
    positions, box, b = melt_start()
    energy, forces = spring_energy_forces(positions, 20, b, KT_450, box, "Reference")
    ref_energy, ref_forces = spring_twin(positions, 20, b, KT_450)
    # Equipartition at the start: each of the 570 bonds holds 3/2 kT on average.
    assert ref_energy / (570 * 1.5 * KT_450) == pytest.approx(1.0, abs=4 * math.sqrt(2 / 3 / 570))
    assert energy == pytest.approx(ref_energy, rel=REFERENCE_RTOL)
    assert np.max(np.abs(forces - ref_forces)) <= REFERENCE_RTOL * np.max(np.abs(ref_forces))


def _has_platform(name):
    return name in [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]


@pytest.mark.parametrize("platform", ["CPU", pytest.param("OpenCL", marks=[pytest.mark.opencl, pytest.mark.skipif(
    not _has_platform("OpenCL"), reason="OpenMM's OpenCL platform is not available (install pocl-opencl-icd)")])])
def test_springs_on_other_platforms_match_reference(platform):
    positions, box, b = melt_start(seed=8)
    ref_energy, ref_forces = spring_energy_forces(positions, 20, b, KT_450, box, "Reference")
    energy, forces = spring_energy_forces(positions, 20, b, KT_450, box, platform)
    assert energy == pytest.approx(ref_energy, rel=SINGLE_RTOL)
    assert np.max(np.abs(forces - ref_forces)) <= 10 * SINGLE_RTOL * np.max(np.abs(ref_forces))


def test_bonds_are_not_periodic():
    # A bond longer than half the box must pull the pair together, not toward the image.
    box = 4.0
    positions = np.array([[0.5, 0.5, 0.5], [3.5, 0.5, 0.5]])
    energy, forces = spring_energy_forces(positions, 2, 1.0, KT_450, box, "Reference")
    assert energy == pytest.approx(1.5 * KT_450 * 9.0, rel=REFERENCE_RTOL)
    assert forces[0, 0] > 0 > forces[1, 0]


def test_random_walk_start_has_ideal_statistics_and_no_close_pairs():
    n, nb = 2000, 20
    ree, bonds = [], []
    for seed in range(1, 5):
        positions, box, b = melt_start(n, nb, seed)
        x = positions.reshape(-1, nb, 3)
        ree.append(np.sum((x[:, -1] - x[:, 0]) ** 2, axis=1) / ((nb - 1) * b**2))
        bonds.append(np.sum(np.diff(x, axis=1) ** 2, axis=2).ravel() / b**2)
        nearest, _ = cKDTree(positions % box, boxsize=box).query(positions % box, k=2)  # periodic nearest neighbour
        assert nearest[:, 1].min() >= chains.MIN_START_SEPARATION * (box**3 / n) ** (1 / 3)
    for sample in (np.concatenate(ree), np.concatenate(bonds)):
        assert abs(sample.mean() - 1.0) < 4 * sample.std() / math.sqrt(len(sample))


def test_chain_settings_are_checked():
    assert chains.check_chains(40, 1, None) is None
    assert chains.check_chains(40, 20, 2.0 * u.nanometer) == 2.0
    with pytest.raises(ValueError, match="chain_length=20 does not divide n_particles=50"):
        chains.check_chains(50, 20, 2.0 * u.nanometer)
    with pytest.raises(ValueError, match="needs a bond_length"):
        chains.check_chains(40, 20, None)
    with pytest.raises(TypeError):
        chains.check_chains(40, 20, 2.0)
    with pytest.raises(ValueError, match="chain_length is 1"):
        chains.check_chains(40, 1, 2.0 * u.nanometer)
    assert chains.bond_pairs(6, 3).tolist() == [[0, 1], [1, 2], [3, 4], [4, 5]]


# -- the builder with chains ---------------------------------------------------------

from openmm_kernelbd import BrownianDynamics, KernelBDModel  # noqa: E402
from openmm_kernelbd.scenes import hdpe_melt  # noqa: E402
from reference import HelfandTwin, KG_M3, PASCAL, energy_and_forces  # noqa: E402


def melt_model(nc=32, kt_rm=1.0):
    scene = hdpe_melt(32, kt_rm)
    return KernelBDModel(scene.fluid, n_neighbors=nc), scene


def system_energy_forces(system, positions, platform):
    context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName(platform))
    context.setPositions(positions)
    state = context.getState(getEnergy=True, getForces=True)
    return (state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole),
            state.getForces(asNumpy=True).value_in_unit(u.kilojoule_per_mole / u.nanometer))


def test_unbonded_default_is_unchanged():
    model, _ = melt_model()
    system = model.create_system(200, 6.0 * u.nanometer)
    assert not any(isinstance(f, openmm.HarmonicBondForce) for f in system.getForces())
    assert model.create_topology(200, 6.0 * u.nanometer).getNumBonds() == 0
    with pytest.raises(ValueError, match="chain_length=20 does not divide n_particles=210"):
        model.create_system(210, 6.0 * u.nanometer, chain_length=20, bond_length=2.3 * u.nanometer)


@pytest.mark.parametrize("backend,platform", [("customgb", "Reference"), ("numba", "Reference"), ("customgb", "CPU"), ("numba", "CPU"),
                                              pytest.param("customgb", "OpenCL", marks=[pytest.mark.opencl, pytest.mark.skipif(
                                                  not _has_platform("OpenCL"), reason="OpenMM's OpenCL platform is not available")])])
def test_melt_energy_is_kernel_twin_plus_spring_twin(backend, platform):
    # Bonded neighbours count in the kernel density: the kernel twin sees all pairs.
    model, scene = melt_model()
    positions, box, b = melt_start(n=400, seed=12)
    system = model.create_system(400, box * u.nanometer, backend=backend, chain_length=20, bond_length=b * u.nanometer)
    energy, forces = system_energy_forces(system, positions, platform)
    eos = HelfandTwin(766.947 * KG_M3 / scene.fluid.mass, 4.8881 * 1e-9 / PASCAL)
    kernel_energy, kernel_forces = energy_and_forces(positions, box, model.rc, 1.0, eos)
    spring_energy, spring_forces = spring_twin(positions, 20, b, scene.fluid.kT)
    ref_forces = kernel_forces + spring_forces
    rtol = REFERENCE_RTOL * 1e2 if platform == "Reference" else SINGLE_RTOL  # kernel sums of 400 particles
    assert energy == pytest.approx(kernel_energy + spring_energy, rel=rtol)
    assert np.max(np.abs(forces - ref_forces)) <= 20 * rtol * np.max(np.abs(ref_forces))


def test_simulation_topology_pdb_and_dcd_give_molecules(tmp_path):
    import mdtraj
    import openmm.app as app

    model, scene = melt_model()
    b = 2.32 * u.nanometer
    dynamics = BrownianDynamics(timestep=10 * u.picosecond, friction=scene.friction)
    simulation = model.create_simulation(200, dynamics, platform="Reference", backend="customgb", chain_length=20, bond_length=b)
    topology = simulation.topology
    assert topology.getNumChains() == 10 and topology.getNumBonds() == 190
    assert all(len(list(chain.atoms())) == 20 for chain in topology.chains())
    with open(tmp_path / "topology.pdb", "w") as pdb:
        app.PDBFile.writeFile(topology, simulation.context.getState(getPositions=True).getPositions(), pdb)
    simulation.reporters.append(app.DCDReporter(str(tmp_path / "t.dcd"), 5, enforcePeriodicBox=False))
    simulation.step(20)
    raw = simulation.context.getState(getPositions=True, enforcePeriodicBox=False).getPositions(asNumpy=True)
    del simulation
    traj = mdtraj.load(str(tmp_path / "t.dcd"), top=str(tmp_path / "topology.pdb"))
    assert traj.n_frames == 4 and traj.topology.n_chains == 10
    assert sorted(len(m) for m in traj.topology.find_molecules()) == [20] * 10
    # The frames hold the unwrapped positions the (non-periodic) springs act on: chains whole.
    assert np.allclose(traj.xyz[-1], raw.value_in_unit(u.nanometer), atol=1e-5)


def test_bond_bound_adds_to_the_kernel_bound():
    model, scene = melt_model(nc=64)
    dynamics = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    from openmm_kernelbd.stability import critical_timestep

    kernel = critical_timestep(model, dynamics).value_in_unit(u.picosecond)
    b = 2.3210  # nm
    springs = 2 * dynamics.zeta / (4 * 3 * scene.fluid.kT / b**2)  # 2 zeta / stiffest Rouse mode
    both = critical_timestep(model, dynamics, bond_length=b * u.nanometer).value_in_unit(u.picosecond)
    assert both == pytest.approx(1 / (1 / kernel + 1 / springs), rel=1e-12)
    assert springs == pytest.approx(1919, rel=1e-3)  # zeta b^2 / (6 kT), the Table 1 melt at Nm = 32 [ps]


def test_guard_catches_a_step_past_the_bond_bound():
    # A soft EoS (kt_rm = 10) and short springs (b = 0.7 nm): the springs' bound
    # (0.175 ns) is 6.8x below the kernel's (1.19 ns), so only the springs go unstable.
    from openmm_kernelbd.running.runner import run
    from openmm_kernelbd.stability.guard import SimulationBlowUp, StabilityGuard
    from openmm_kernelbd.stability import critical_timestep

    model, scene = melt_model(nc=32, kt_rm=10.0)
    b = 0.7 * u.nanometer
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    kernel = critical_timestep(model, probe)
    springs = 2 * probe.zeta / (12 * scene.fluid.kT / 0.7**2) * u.picosecond
    assert springs < kernel / 5

    def guarded(fraction, chained=True):
        dynamics = BrownianDynamics(timestep=fraction * springs, friction=scene.friction)
        bonds = {"chain_length": 20, "bond_length": b} if chained else {}
        simulation = model.create_simulation(200, dynamics, seed=3, platform="CPU", backend="customgb",
                                             platform_properties={"Threads": "1"}, **bonds)
        run(simulation, 600, StabilityGuard(model, dynamics, interval=50, bond_length=b if chained else None), progress=False)

    guarded(0.5)  # stable below the bound (by hand: 0.9 runs, 1.1 blows up within 50 steps)
    guarded(1.5, chained=False)  # the same step without springs is stable: the springs are what fail
    with pytest.raises(SimulationBlowUp, match="blow-up"):
        guarded(1.5)
