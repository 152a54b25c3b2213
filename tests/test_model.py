"""Tests of the builder, openmm_kernelbd.model: reduced-unit invariance, free Brownian
motion against Einstein's D = kT/zeta, unit conversion of the energy against the numpy
twin, what the built System/Simulation holds, DCD output through mdtraj, and bad input.

Every expected number is computed here, from SI constants or openmm.unit, never read
back from the package.
"""

import dataclasses
import math

import mdtraj
import numpy as np
import openmm
import openmm.app as app
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, Fluid, Helfand, KernelBDModel, ReducedUnits, initial_positions
from reference import AVOGADRO, KG_M3, PASCAL, R_KJ, HelfandTwin, energy_and_forces, pair_geometry

# SI constants for the independent computations below.
K_B = 1.380649e-23  # J/K
# Two mappings of one reduced state start from the same reduced positions and the
# same Gaussian numbers, so their reduced trajectories differ only by round-off
# (~1e-16 relative, different in each unit scaling) amplified by a short chaotic
# run; 40 Euler steps amplify it to ~1e-14 sigma_r. 1e-8 sigma_r leaves six orders
# of margin, yet a parameter mis-scaled by 1e-5 moves particles by ~1e-6 sigma_r.
INVARIANCE_ATOL = 1e-8  # in units of sigma_r
# Reduced numbers derived by the package from real ones: round-off only.
DERIVED_RTOL = 1e-10
# Reference platform energies vs the numpy twin: double precision, summation order.
REFERENCE_RTOL = 1e-10
# Free-particle MSD over N particles: each |dr|^2 is sigma^2 chi^2_3, relative std
# sqrt(2/3), so the N-particle mean has relative std sqrt(2/(3N)); allow 4 of them.
MSD_SIGMAS = 4.0
# DCD stores float32 Angstrom: 2^-24 relative; 1e-6 of the coordinate scale.
DCD_RTOL = 1e-6

# HDPE of Table 1 (docs/theory.md section 1).
MONOMER_MASS = 14.02658  # g/mol
HDPE_RHO = 766.947  # kg/m^3
HDPE_KAPPA = 4.8881  # 1/GPa
HDPE_ZETA_M = 4.15e-13  # kg/s


def particle_kg(dalton):
    return dalton * 1e-3 / AVOGADRO


def positions_nm(simulation):
    state = simulation.context.getState(getPositions=True, enforcePeriodicBox=False)
    box = state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer)
    return np.asarray(state.getPositions(asNumpy=True).value_in_unit(u.nanometer)), np.diag(box)


def forces_of_type(system, cls):
    return [f for f in system.getForces() if isinstance(f, cls)]


def in_bar(pressure):
    """A pressure Quantity in bar, through openmm.unit (molar units divided by N_A)."""
    if pressure.unit.is_compatible(u.bar):
        return pressure.in_units_of(u.bar)
    return (pressure / u.AVOGADRO_CONSTANT_NA).in_units_of(u.bar)


def hdpe_model(n_neighbors=32, temperature=450.0):
    fluid = Fluid(
        Helfand(density=HDPE_RHO * u.kilogram / u.meter**3, compressibility=HDPE_KAPPA / u.gigapascal),
        particle_mass=32 * MONOMER_MASS * u.dalton,
        temperature=temperature * u.kelvin,
    )
    return KernelBDModel(fluid, n_neighbors=n_neighbors)


# ================================================================ 1. reduced-unit invariance

KT_R, NC, DT_OVER_ZETA, P_RED = 0.5, 24, 0.005, 3.0
N_INVARIANCE = 300
STEPS_INVARIANCE = 40
# (mapping, reduced friction zeta~): different m, nr, T and zeta~, same dt~/zeta~.
MAPPINGS = [
    (ReducedUnits(mass=100.0, number_density=1.0, temperature=300.0), 1.0),
    (ReducedUnits(mass=32 * MONOMER_MASS, number_density=2.7, temperature=450.0), 7.3),
]


def reduced_scales(mapping):
    """sigma_r [nm], kT [kJ/mol], tau_r [ps] from docs/theory.md section 1 (nm sqrt(Da mol/kJ) = ps)."""
    sigma = mapping.number_density ** (-1.0 / 3.0)
    kt = R_KJ * mapping.temperature
    return sigma, kt, sigma * math.sqrt(mapping.mass / kt)


def reduced_run(model, dynamics, sigma, seed=7, steps=STEPS_INVARIANCE):
    """Positions and box edge in units of sigma after ``steps`` steps on Reference.

    Each simulation is built and run to the end before the next one exists, so the
    Reference platform's random stream belongs to it alone.
    """
    simulation = model.create_simulation(N_INVARIANCE, dynamics, platform="Reference", seed=seed, positions="random")
    start, start_box = positions_nm(simulation)
    simulation.step(steps)
    x, box = positions_nm(simulation)
    return start / sigma, start_box[0] / sigma, x / sigma, box[0] / sigma


def test_from_reduced_gives_the_requested_reduced_numbers_and_different_real_ones():
    built = []
    for mapping, zeta_red in MAPPINGS:
        model, dynamics = KernelBDModel.from_reduced(
            compressibility=KT_R, n_neighbors=NC, timestep_over_friction=DT_OVER_ZETA,
            pressure=P_RED, mapping=mapping, friction=zeta_red,
        )
        sigma, kt, tau = reduced_scales(mapping)
        ru = model.reduced_units
        assert model.fluid.reduced_compressibility == pytest.approx(KT_R, rel=DERIVED_RTOL)
        assert model.n_neighbors == pytest.approx(NC, rel=DERIVED_RTOL)
        assert ru.to_reduced("pressure", dynamics.pressure) == pytest.approx(P_RED, rel=DERIVED_RTOL)
        dt_red = ru.to_reduced("time", dynamics.timestep)
        zeta_got = ru.to_reduced("friction", dynamics.friction)
        assert zeta_got == pytest.approx(zeta_red, rel=DERIVED_RTOL)
        assert dt_red / zeta_got == pytest.approx(DT_OVER_ZETA, rel=DERIVED_RTOL)
        # The same numbers from the real values, computed here (docs/theory.md section 1).
        dt = dynamics.timestep.value_in_unit(u.picosecond)
        zeta = dynamics.friction.value_in_unit(u.dalton / u.picosecond)
        assert (dt / tau) / (zeta * tau / mapping.mass) == pytest.approx(DT_OVER_ZETA, rel=DERIVED_RTOL)
        p_pa = in_bar(dynamics.pressure).value_in_unit(u.bar) * 1e5
        p_red = p_pa * (sigma * 1e-9) ** 3 / (K_B * mapping.temperature)
        assert p_red == pytest.approx(P_RED, rel=1e-8)  # SI constants vs CODATA in openmm.unit
        rc_sigma = (3 * NC / (4 * math.pi)) ** (1 / 3)
        assert model.rc == pytest.approx(rc_sigma * sigma, rel=DERIVED_RTOL)
        built.append((model, dynamics))
    (m1, d1), (m2, d2) = built
    # The real parameter sets really differ, each by far more than round-off.
    for a, b in [
        (m1.fluid.mass, m2.fluid.mass), (m1.fluid.kelvin, m2.fluid.kelvin), (m1.rc, m2.rc),
        (m1.fluid.reference_number_density, m2.fluid.reference_number_density),
        (d1.dt, d2.dt), (d1.zeta, d2.zeta),
        (in_bar(d1.pressure)._value, in_bar(d2.pressure)._value),
    ]:
        assert abs(a - b) > 0.1 * max(abs(a), abs(b))


def test_nvt_trajectory_in_reduced_units_does_not_depend_on_the_mapping():
    runs = []
    for mapping, zeta_red in MAPPINGS:
        model, dynamics = KernelBDModel.from_reduced(
            compressibility=KT_R, n_neighbors=NC, timestep_over_friction=DT_OVER_ZETA,
            pressure=None, mapping=mapping, friction=zeta_red,
        )
        assert dynamics.pressure is None
        runs.append(reduced_run(model, dynamics, reduced_scales(mapping)[0]))
    (s1, b1, x1, _), (s2, b2, x2, _) = runs
    assert b1 == pytest.approx(b2, rel=1e-12)
    assert np.max(np.abs(s1 - s2)) < INVARIANCE_ATOL
    assert np.max(np.abs(x1 - x2)) < INVARIANCE_ATOL
    assert np.sqrt(np.mean((x1 - s1) ** 2)) > 0.05  # the particles moved (sqrt(2 dt~/zeta~ * 40) = 0.63)

    # The comparison has teeth: a 1e-4 change of kt_r is seen far above the tolerance.
    mapping, zeta_red = MAPPINGS[0]
    model, dynamics = KernelBDModel.from_reduced(
        compressibility=KT_R * (1 + 1e-4), n_neighbors=NC, timestep_over_friction=DT_OVER_ZETA,
        pressure=None, mapping=mapping, friction=zeta_red,
    )
    _, _, x3, _ = reduced_run(model, dynamics, reduced_scales(mapping)[0])
    assert np.max(np.abs(x3 - x1)) > 100 * INVARIANCE_ATOL


def test_npt_trajectory_and_box_in_reduced_units_do_not_depend_on_the_mapping():
    # A volume move every 5 steps so that the 40-step runs see the barostat act.
    runs = []
    for mapping, zeta_red in MAPPINGS:
        model, dynamics = KernelBDModel.from_reduced(
            compressibility=KT_R, n_neighbors=NC, timestep_over_friction=DT_OVER_ZETA,
            pressure=P_RED, mapping=mapping, friction=zeta_red,
        )
        dynamics = dataclasses.replace(dynamics, barostat_interval=5)
        runs.append(reduced_run(model, dynamics, reduced_scales(mapping)[0]))
    (s1, b1, x1, box1), (s2, b2, x2, box2) = runs
    # Initial box from the EoS at P~ (docs/theory.md eq 4.4, reduced closed form).
    n_eos = -KT_R + math.sqrt(KT_R**2 + 2 * KT_R * P_RED + 1)
    assert b1 == pytest.approx((N_INVARIANCE / n_eos) ** (1 / 3), rel=1e-10)
    assert b2 == pytest.approx(b1, rel=1e-12)
    assert abs(box1 - b1) > 1e-4 * b1  # the barostat did change the volume...
    assert abs(box1 - box2) < INVARIANCE_ATOL  # ...identically in both mappings
    assert np.max(np.abs(x1 - x2)) < INVARIANCE_ATOL


def test_npt_simulation_straight_from_reduced_parameters():
    mapping, zeta_red = MAPPINGS[1]
    model, dynamics = KernelBDModel.from_reduced(
        compressibility=KT_R, n_neighbors=NC, timestep_over_friction=DT_OVER_ZETA,
        pressure=P_RED, mapping=mapping, friction=zeta_red,
    )
    simulation = model.create_simulation(N_INVARIANCE, dynamics, platform="Reference")
    (barostat,) = forces_of_type(simulation.system, openmm.MonteCarloBarostat)
    sigma_m = mapping.number_density ** (-1 / 3) * 1e-9
    expected_bar = P_RED * K_B * mapping.temperature / sigma_m**3 / 1e5
    assert barostat.getDefaultPressure().value_in_unit(u.bar) == pytest.approx(expected_bar, rel=1e-8)


def hdpe_like(nm, temperature, rho_r, zeta_m, *, kt_r, p_red, dt_over_zeta, pressure_unit, kappa_unit, time_unit):
    """Explicit real parameters (SI arithmetic here) of a Helfand fluid with given kt_r,
    P~ and dt~/zeta~: kt_r = kappa nr kT, P~ = P/(nr kT), dt~/zeta~ = dt kT/(zeta sigma^2)."""
    m = particle_kg(nm * MONOMER_MASS)
    nr = rho_r / m  # m^-3
    kt = K_B * temperature  # J
    zeta = nm * zeta_m  # kg/s
    kappa = kt_r / (nr * kt)  # 1/Pa
    pressure = p_red * nr * kt  # Pa
    dt = dt_over_zeta * zeta * nr ** (-2 / 3) / kt  # s
    fluid = Fluid(
        Helfand(density=rho_r * u.kilogram / u.meter**3, compressibility=(kappa * u.pascal**-1).in_units_of(kappa_unit)),
        particle_mass=m * u.kilogram,
        temperature=temperature * u.kelvin,
    )
    dynamics = BrownianDynamics(
        timestep=(dt * u.second).in_units_of(time_unit),
        friction=zeta * u.kilogram / u.second,
        pressure=(pressure * u.pascal).in_units_of(pressure_unit),
        barostat_interval=5,
    )
    return KernelBDModel(fluid, n_neighbors=NC), dynamics, nr ** (-1 / 3) * 1e9  # sigma in nm


@pytest.mark.parametrize("ensemble", ["nvt", "npt"])
def test_two_explicit_hdpe_like_parameter_sets_give_the_same_reduced_trajectory(ensemble):
    # kt_r = 1/32 is HDPE's Nm = 32 value (kt_rm = 1); dt~/zeta~ ~ 0.1 of its Euler limit.
    common = dict(kt_r=1 / 32, p_red=0.05, dt_over_zeta=0.005)
    sets = [
        hdpe_like(32, 450.0, HDPE_RHO, HDPE_ZETA_M, **common,
                  pressure_unit=u.atmosphere, kappa_unit=u.gigapascal**-1, time_unit=u.picosecond),
        hdpe_like(64, 520.0, 735.0, 1.2e-13, **common,
                  pressure_unit=u.bar, kappa_unit=u.bar**-1, time_unit=u.femtosecond),
    ]
    runs = []
    for model, dynamics, sigma in sets:
        if ensemble == "nvt":
            dynamics = dataclasses.replace(dynamics, pressure=None)
        else:
            assert model.reduced_units.to_reduced("pressure", dynamics.pressure) == pytest.approx(0.05, rel=1e-8)
        assert model.fluid.reduced_compressibility == pytest.approx(1 / 32, rel=DERIVED_RTOL)
        runs.append(reduced_run(model, dynamics, sigma))
    (m1, d1, _), (m2, d2, _) = sets
    assert abs(d1.dt - d2.dt) > 0.1 * d1.dt and abs(d1.zeta - d2.zeta) > 0.1 * d1.zeta
    assert abs(m1.rc - m2.rc) > 0.05 * m1.rc
    (s1, b1, x1, box1), (s2, b2, x2, box2) = runs
    assert np.max(np.abs(s1 - s2)) < INVARIANCE_ATOL
    assert np.max(np.abs(x1 - x2)) < INVARIANCE_ATOL
    assert abs(box1 - box2) < INVARIANCE_ATOL
    if ensemble == "npt":
        assert abs(box1 - b1) > 1e-5 * b1


# ================================================================ 2. free Brownian motion

N_FREE = 2000
STEPS_FREE = 40


def msd_check(simulation, diffusion, dt, steps):
    """Mean-squared and mean displacement of unwrapped positions against 6 D t."""
    start, _ = positions_nm(simulation)
    simulation.step(steps)
    end, box = positions_nm(simulation)
    displacement = end - start
    n = len(start)
    expected = 6.0 * diffusion * dt * steps
    msd = np.mean(np.sum(displacement**2, axis=1))
    assert abs(msd / expected - 1) < MSD_SIGMAS * math.sqrt(2.0 / (3.0 * n))
    # No drift: each component's mean has std sqrt(2 D t/N).
    assert np.all(np.abs(displacement.mean(axis=0)) < MSD_SIGMAS * math.sqrt(2 * diffusion * dt * steps / n))
    # Unwrapped positions: some particles have left the box (wrapped ones would not).
    assert np.any((end < 0) | (end > box))


def test_free_brownian_motion_matches_einstein_in_real_units():
    temperature = 450.0  # K
    zeta_kg_s = 32 * HDPE_ZETA_M
    dt_fs = 500.0
    # kappa_r = 1e9/GPa makes the EoS force ~5e-9 of HDPE's (4.9/GPa): free particles.
    fluid = Fluid(
        Helfand(density=HDPE_RHO * u.kilogram / u.meter**3, compressibility=1e9 / u.gigapascal),
        particle_mass=32 * MONOMER_MASS * u.gram / u.mole,
        temperature=temperature * u.kelvin,
    )
    model = KernelBDModel(fluid, n_neighbors=8)
    dynamics = BrownianDynamics(timestep=dt_fs * u.femtosecond, friction=zeta_kg_s * u.kilogram / u.second)
    simulation = model.create_simulation(N_FREE, dynamics, platform="Reference", seed=11, positions="random")
    kb = u.BOLTZMANN_CONSTANT_kB
    diffusion = (kb * temperature * u.kelvin / (zeta_kg_s * u.kilogram / u.second)).value_in_unit(
        u.nanometer**2 / u.picosecond
    )
    dt = dt_fs * 1e-3  # ps
    # The EoS drift per step, D dt F/kT, is negligible next to the noise sqrt(2 D dt).
    forces = simulation.context.getState(getForces=True).getForces(asNumpy=True)
    f_max = np.max(np.abs(forces.value_in_unit(u.kilojoule_per_mole / u.nanometer)))
    assert diffusion * dt * f_max / (R_KJ * temperature) < 1e-6 * math.sqrt(2 * diffusion * dt)
    msd_check(simulation, diffusion, dt, STEPS_FREE)


def test_free_brownian_motion_matches_einstein_in_reduced_units():
    # D~ = 1/zeta~ (eq 35): MSD~ = 6 steps dt~/zeta~ whatever the mapping.
    mapping = ReducedUnits(mass=250.0, number_density=1.7, temperature=350.0)
    model, dynamics = KernelBDModel.from_reduced(
        compressibility=1e12, n_neighbors=8, timestep_over_friction=0.01, pressure=None, mapping=mapping, friction=3.0
    )
    simulation = model.create_simulation(N_FREE, dynamics, platform="Reference", seed=5, positions="random")
    sigma, _, tau = reduced_scales(mapping)
    dt_red = 0.01 * 3.0
    # In nm^2/ps: D = sigma^2/(zeta~ tau), dt = dt~ tau.
    msd_check(simulation, sigma**2 / (3.0 * tau), dt_red * tau, STEPS_FREE)


# ================================================================ 3. units of the energy


def test_energy_is_in_kj_per_mol_with_unusual_input_units():
    m_dalton = 32 * MONOMER_MASS
    m_kg = particle_kg(m_dalton)
    rho_g_cm3, kappa_per_bar, rc_angstrom, temperature = 0.766947, 4.8881e-4, 14.0, 450.0
    fluid = Fluid(
        Helfand(density=rho_g_cm3 * u.gram / u.centimeter**3, compressibility=kappa_per_bar / u.bar),
        particle_mass=m_kg * u.kilogram,
        temperature=temperature * u.kelvin,
    )
    model = KernelBDModel(fluid, cutoff=rc_angstrom * u.angstrom)
    # The twin's parameters in nm, dalton, kJ/mol from plain arithmetic.
    nr = rho_g_cm3 * 1e3 * KG_M3 / m_dalton  # nm^-3
    kappa = kappa_per_bar * 1e-5 / PASCAL  # nm^3 mol/kJ
    rc = rc_angstrom / 10.0
    assert model.rc == pytest.approx(rc, rel=1e-14)
    assert model.n_neighbors == pytest.approx(4 * math.pi / 3 * rc**3 * nr, rel=1e-10)
    n_particles = 150
    box = (n_particles / nr) ** (1 / 3)
    positions = np.random.default_rng(42).uniform(0.0, box, (n_particles, 3))
    system = model.create_system(n_particles, box * u.nanometer)
    context = openmm.Context(system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions * u.nanometer)
    state = context.getState(getEnergy=True, getForces=True)
    ref_energy, ref_forces = energy_and_forces(positions, box, rc, 1.0, HelfandTwin(nr, kappa))
    assert ref_energy > 1.0  # a random configuration is far from uniform density
    assert state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole) == pytest.approx(ref_energy, rel=REFERENCE_RTOL)
    forces = np.asarray(state.getForces(asNumpy=True).value_in_unit(u.kilojoule_per_mole / u.nanometer))
    assert np.max(np.abs(forces - ref_forces)) <= REFERENCE_RTOL * np.max(np.abs(ref_forces))


# ================================================================ 4. builder behaviour


@pytest.fixture
def hdpe():
    return hdpe_model()


def test_create_system_is_fresh_and_does_not_mutate_the_model(hdpe):
    before = dict(vars(hdpe))
    box = 6.0 * u.nanometer
    first = hdpe.create_system(200, box)
    second = hdpe.create_system(200, box)
    assert first is not second
    assert openmm.XmlSerializer.serialize(first) == openmm.XmlSerializer.serialize(second)
    first.addForce(openmm.CMMotionRemover())
    first.setParticleMass(0, 1.0)
    assert second.getNumForces() == 1 and hdpe.create_system(200, box).getNumForces() == 1
    context = openmm.Context(first, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference"))
    context.setParameter("Cw", 0.9)
    assert vars(hdpe) == before
    assert hdpe.cw == 1.0


def test_system_contents():
    m_dalton = 32 * MONOMER_MASS
    fluid = Fluid(
        Helfand(density=HDPE_RHO * u.kilogram / u.meter**3, compressibility=HDPE_KAPPA / u.gigapascal),
        particle_mass=particle_kg(m_dalton) * u.kilogram,
        temperature=450.0 * u.kelvin,
    )
    model = KernelBDModel(fluid, n_neighbors=40, cw=0.97)
    nr = HDPE_RHO * KG_M3 / m_dalton
    rc = (3 * 40 / (4 * math.pi * nr)) ** (1 / 3)
    box_angstrom = 61.5
    system = model.create_system(123, box_angstrom * u.angstrom)
    assert system.getNumParticles() == 123
    for i in (0, 61, 122):
        assert system.getParticleMass(i).value_in_unit(u.dalton) == pytest.approx(m_dalton, rel=1e-12)
    vectors = np.array([v.value_in_unit(u.nanometer) for v in system.getDefaultPeriodicBoxVectors()])
    assert np.allclose(vectors, np.eye(3) * box_angstrom / 10, rtol=1e-14, atol=0)
    (force,) = system.getForces()
    assert isinstance(force, openmm.CustomGBForce)
    assert force.getNumParticles() == 123
    assert force.getNonbondedMethod() == openmm.CustomGBForce.CutoffPeriodic
    assert force.usesPeriodicBoundaryConditions()
    assert force.getCutoffDistance().value_in_unit(u.nanometer) == pytest.approx(rc, rel=1e-12)
    assert force.getNumGlobalParameters() == 1
    assert force.getGlobalParameterName(0) == "Cw"
    assert force.getGlobalParameterDefaultValue(0) == 0.97


def test_nvt_and_npt_simulations(hdpe):
    zeta_kg_s, dt_fs, temperature = 32 * HDPE_ZETA_M, 2000.0, 450.0
    m_kg = particle_kg(32 * MONOMER_MASS)
    nvt = BrownianDynamics(timestep=dt_fs * u.femtosecond, friction=zeta_kg_s * u.kilogram / u.second)
    npt = BrownianDynamics(
        timestep=dt_fs * u.femtosecond, friction=zeta_kg_s * u.kilogram / u.second,
        pressure=2.0 * u.atmosphere, barostat_interval=13,
    )
    box = 6.0 * u.nanometer
    sim_nvt = hdpe.create_simulation(200, nvt, box_length=box, platform="Reference")
    sim_npt = hdpe.create_simulation(200, npt, box_length=box, platform="Reference")
    assert forces_of_type(sim_nvt.system, openmm.MonteCarloBarostat) == []
    (barostat,) = forces_of_type(sim_npt.system, openmm.MonteCarloBarostat)
    assert barostat.getDefaultPressure().value_in_unit(u.bar) == pytest.approx(2 * 1.01325, rel=1e-12)
    assert barostat.getDefaultTemperature().value_in_unit(u.kelvin) == pytest.approx(temperature, rel=1e-12)
    assert barostat.getFrequency() == 13
    for simulation in (sim_nvt, sim_npt):
        integrator = simulation.integrator
        assert isinstance(integrator, openmm.BrownianIntegrator)
        # OpenMM's gamma = zeta/m: (kg/s)/kg = 1/s = 1e-12/ps.
        assert integrator.getFriction().value_in_unit(u.picosecond**-1) == pytest.approx(zeta_kg_s / m_kg * 1e-12, rel=1e-12)
        assert integrator.getTemperature().value_in_unit(u.kelvin) == pytest.approx(temperature, rel=1e-12)
        assert integrator.getStepSize().value_in_unit(u.picosecond) == pytest.approx(dt_fs * 1e-3, rel=1e-12)
        assert simulation.topology.getNumAtoms() == 200
        assert simulation.system.getNumParticles() == 200


def test_default_box_comes_from_the_eos_density(hdpe):
    n_particles = 250
    m_kg = particle_kg(32 * MONOMER_MASS)
    friction = 32 * HDPE_ZETA_M * u.kilogram / u.second
    pressure = 500.0 * u.bar
    npt = BrownianDynamics(timestep=1.0 * u.picosecond, friction=friction, pressure=pressure)
    nvt = BrownianDynamics(timestep=1.0 * u.picosecond, friction=friction)
    rho_eos = hdpe.fluid.equilibrium_density(pressure).value_in_unit(u.kilogram / u.meter**3)
    # docs/theory.md eq 4.4 closed form, SI arithmetic: n~ = -kt + sqrt(kt^2 + 2 kt P~ + 1).
    nr = HDPE_RHO / m_kg
    kt = K_B * 450.0
    kt_r = HDPE_KAPPA * 1e-9 * nr * kt
    p_red = 500e5 / (nr * kt)
    n_eos = nr * (-kt_r + math.sqrt(kt_r**2 + 2 * kt_r * p_red + 1))
    assert rho_eos == pytest.approx(n_eos * m_kg, rel=1e-8)
    assert rho_eos > HDPE_RHO  # compressed by 500 bar
    for dynamics, number_density in ((npt, n_eos), (nvt, nr)):
        simulation = hdpe.create_simulation(n_particles, dynamics, platform="Reference")
        expected_nm = (n_particles / number_density) ** (1 / 3) * 1e9
        _, box = positions_nm(simulation)
        assert np.allclose(box, expected_nm, rtol=1e-8, atol=0)
        top_box = simulation.topology.getPeriodicBoxVectors().value_in_unit(u.nanometer)
        assert np.allclose(np.diag(np.array(top_box)), expected_nm, rtol=1e-8, atol=0)
    npt_box = hdpe.create_simulation(n_particles, npt, platform="Reference").context.getState().getPeriodicBoxVectors()
    assert npt_box[0][0].value_in_unit(u.nanometer) == pytest.approx(
        (n_particles * m_kg / rho_eos) ** (1 / 3) * 1e9, rel=1e-12
    )


@pytest.mark.parametrize("n_particles", [200, 216])
def test_lattice_positions(hdpe, n_particles):
    dynamics = BrownianDynamics(timestep=1.0 * u.picosecond, friction=1e-11 * u.kilogram / u.second)
    box = 6.3
    simulation = hdpe.create_simulation(n_particles, dynamics, box_length=box * u.nanometer, platform="Reference")
    x, _ = positions_nm(simulation)
    assert x.shape == (n_particles, 3)
    assert np.all((x > 0) & (x < box))
    spacing = box / math.ceil(round(n_particles ** (1 / 3), 9))  # 6 sites per edge for both
    _, _, _, r = pair_geometry(x, box)
    assert r.min() == pytest.approx(spacing, rel=1e-9)
    assert len(np.unique(np.round(x / spacing, 6), axis=0)) == n_particles  # no two on one site


def test_random_positions_are_seeded_and_inside_the_box(hdpe):
    dynamics = BrownianDynamics(timestep=1.0 * u.picosecond, friction=1e-11 * u.kilogram / u.second)
    box = 6.3

    def start(seed):
        simulation = hdpe.create_simulation(
            300, dynamics, box_length=box * u.nanometer, platform="Reference", seed=seed, positions="random"
        )
        return positions_nm(simulation)[0]

    a, b, c = start(3), start(3), start(4)
    assert np.array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1.0
    assert np.all((a >= 0) & (a < box))
    # Uniform: the mean coordinate is box/2 within 4 standard errors (box/sqrt(12*900)).
    assert abs(a.mean() - box / 2) < 4 * box / math.sqrt(12 * a.size)
    assert np.array_equal(a, initial_positions(300, box, method="random", seed=3))


@pytest.mark.parametrize("seed", [1, 12345])
def test_same_seed_gives_the_same_trajectory(seed):
    model, dynamics = KernelBDModel.from_reduced(
        compressibility=KT_R, n_neighbors=16, timestep_over_friction=DT_OVER_ZETA, pressure=None
    )

    def run():
        simulation = model.create_simulation(100, dynamics, platform="Reference", seed=seed)
        simulation.step(3)
        return positions_nm(simulation)[0]

    assert np.array_equal(run(), run())


def test_seed_zero_is_rejected():
    # OpenMM takes seed 0 to mean "pick a new one", which would silently break reproducibility.
    model, dynamics = KernelBDModel.from_reduced(
        compressibility=KT_R, n_neighbors=16, timestep_over_friction=DT_OVER_ZETA, pressure=None
    )
    with pytest.raises(ValueError, match="seed must be a positive int"):
        model.create_simulation(100, dynamics, platform="Reference", seed=0)


# ================================================================ 5. topology and mdtraj


def test_dcd_loads_in_mdtraj_with_the_state_positions(tmp_path):
    model, dynamics = KernelBDModel.from_reduced(
        compressibility=KT_R, n_neighbors=16, timestep_over_friction=0.05, pressure=None
    )
    n_particles, steps, interval = 120, 10, 2
    simulation = model.create_simulation(n_particles, dynamics, platform="Reference", positions="random", seed=2)
    path = str(tmp_path / "run.dcd")
    simulation.reporters.append(app.DCDReporter(path, interval, enforcePeriodicBox=False))
    simulation.step(steps)
    simulation.reporters.clear()  # flush and close
    x, box = positions_nm(simulation)
    traj = mdtraj.load_dcd(path, top=mdtraj.Topology.from_openmm(simulation.topology))
    assert traj.n_atoms == n_particles
    assert traj.n_frames == steps // interval
    assert np.allclose(traj.xyz[-1], x, rtol=0, atol=DCD_RTOL * np.max(np.abs(x)))
    assert np.any((x < 0) | (x > box))  # some particle left the box: the frame is unwrapped
    assert np.allclose(traj.unitcell_lengths[-1], box, rtol=DCD_RTOL)


# ================================================================ 6. bad input


def test_bad_model_arguments(hdpe):
    fluid = hdpe.fluid
    with pytest.raises(ValueError, match="exactly one of n_neighbors"):
        KernelBDModel(fluid, n_neighbors=32, cutoff=1.5 * u.nanometer)
    with pytest.raises(ValueError, match="exactly one of n_neighbors"):
        KernelBDModel(fluid)
    with pytest.raises(TypeError, match="n_neighbors is a plain number"):
        KernelBDModel(fluid, n_neighbors=32 * u.nanometer)
    for bad in (-4, float("inf"), float("nan"), True):
        with pytest.raises(ValueError, match="Nc must be positive and finite"):
            KernelBDModel(fluid, n_neighbors=bad)
    with pytest.raises(ValueError, match="Nc must be positive and finite, got '128'"):
        KernelBDModel(fluid, n_neighbors="128")
    with pytest.raises(TypeError, match="cutoff must be an openmm.unit Quantity"):
        KernelBDModel(fluid, cutoff=1.5)
    for cw in (-1.0, 0.0, float("nan")):
        with pytest.raises(ValueError, match="cw must be a positive number"):
            KernelBDModel(fluid, n_neighbors=32, cw=cw)
    with pytest.raises(TypeError, match="fluid must be a Fluid"):
        KernelBDModel(fluid.eos, n_neighbors=32)


def test_cutoff_at_or_beyond_half_the_box():
    model = KernelBDModel(hdpe_model().fluid, cutoff=1.5 * u.nanometer)
    model.create_system(10, 3.001 * u.nanometer)  # just above 2 rc: fine
    for box in (3.0 * u.nanometer, 30.0 * u.angstrom, 2.0 * u.nanometer):
        with pytest.raises(ValueError, match="below half the box"):
            model.create_system(10, box)
    dynamics = BrownianDynamics(timestep=1.0 * u.picosecond, friction=1e-11 * u.kilogram / u.second)
    with pytest.raises(ValueError, match="below half the box"):
        model.create_simulation(10, dynamics, platform="Reference")  # 10 particles: box ~ 2.1 nm


def test_bare_floats_and_non_positive_values(hdpe):
    friction = 1e-11 * u.kilogram / u.second
    dynamics = BrownianDynamics(timestep=1.0 * u.picosecond, friction=friction)
    with pytest.raises(TypeError, match="box_length must be an openmm.unit Quantity"):
        hdpe.create_system(100, 6.0)
    with pytest.raises(TypeError, match="box_length must be an openmm.unit Quantity"):
        hdpe.create_simulation(100, dynamics, box_length=6.0, platform="Reference")
    with pytest.raises(TypeError, match="box_length has unit"):
        hdpe.create_system(100, 6.0 * u.picosecond)
    with pytest.raises(TypeError, match="timestep must be an openmm.unit Quantity"):
        BrownianDynamics(timestep=0.002, friction=friction)
    with pytest.raises(TypeError, match="friction must be an openmm.unit Quantity"):
        BrownianDynamics(timestep=1.0 * u.picosecond, friction=1e-11)
    with pytest.raises(TypeError, match="friction has unit"):
        BrownianDynamics(timestep=1.0 * u.picosecond, friction=1e-11 * u.kilogram)
    for value in (0.0, -1.0):
        with pytest.raises(ValueError, match="time step must be positive"):
            BrownianDynamics(timestep=value * u.picosecond, friction=friction)
        with pytest.raises(ValueError, match="friction must be positive"):
            BrownianDynamics(timestep=1.0 * u.picosecond, friction=value * friction)
    with pytest.raises(ValueError, match="box length must be positive"):
        hdpe.create_system(100, -6.0 * u.nanometer)
    with pytest.raises(TypeError, match="pressure must be an openmm.unit Quantity"):
        BrownianDynamics(timestep=1.0 * u.picosecond, friction=friction, pressure=1.0)
    with pytest.raises(ValueError, match="barostat_interval must be a positive int"):
        BrownianDynamics(timestep=1.0 * u.picosecond, friction=friction, pressure=1 * u.bar, barostat_interval=0)
    with pytest.raises(ValueError, match="pressure must be finite, got nan atm"):
        BrownianDynamics(timestep=1.0 * u.picosecond, friction=friction, pressure=float("nan") * u.atmosphere)


def test_errors_quote_the_users_value_and_unit():
    # Internal units (nm^3 mol/kJ, dalton/ps, ...) must not leak into messages.
    with pytest.raises(ValueError, match=r"compressibility must be positive and finite, got -1.0 /GPa"):
        Helfand(density=766.947 * u.kilogram / u.meter**3, compressibility=-1.0 / u.gigapascal)
    with pytest.raises(ValueError, match=r"friction must be positive and finite, got -1e-11 kg/s"):
        BrownianDynamics(timestep=1.0 * u.picosecond, friction=-1e-11 * u.kilogram / u.second)
    with pytest.raises(ValueError, match=r"time step must be positive and finite, got -2.0 fs"):
        BrownianDynamics(timestep=-2.0 * u.femtosecond, friction=1e-11 * u.kilogram / u.second)


def test_orthorhombic_boxes_and_triclinic_rejected(hdpe):
    edges = (6.0, 6.5, 13.0) * u.nanometer
    system = hdpe.create_system(100, edges)

    def vectors(system):
        return np.array([v.value_in_unit(u.nanometer) for v in system.getDefaultPeriodicBoxVectors()])

    assert np.array_equal(vectors(system), np.diag([6.0, 6.5, 13.0]))
    same = hdpe.create_system(100, [6.0 * u.nanometer, 6.5 * u.nanometer, 130 * u.angstrom])
    assert np.allclose(vectors(same), np.diag([6.0, 6.5, 13.0]), rtol=1e-15)
    x = initial_positions(100, np.array([6.0, 6.5, 13.0]))
    assert np.all((x > 0) & (x < [6.0, 6.5, 13.0]))
    dynamics = BrownianDynamics(timestep=1.0 * u.picosecond, friction=1e-11 * u.kilogram / u.second)
    simulation = hdpe.create_simulation(100, dynamics, box_length=edges, platform="Reference")
    state = simulation.context.getState(getPositions=True)
    assert np.allclose(np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer)), [6.0, 6.5, 13.0])
    assert np.allclose(simulation.topology.getUnitCellDimensions().value_in_unit(u.nanometer), [6.0, 6.5, 13.0])
    triclinic = [[6.0, 0, 0], [1.0, 6.0, 0], [0, 0, 6.0]] * u.nanometer
    with pytest.raises(ValueError, match="triclinic"):
        hdpe.create_system(100, triclinic)
    # A triclinic box set on a live Context is refused where the box is read.
    from openmm_kernelbd.box import state_edges

    simulation.context.setPeriodicBoxVectors(*[openmm.Vec3(*row) for row in [[6.0, 0, 0], [1.0, 6.5, 0], [0, 0, 13.0]]])
    with pytest.raises(ValueError, match="triclinic"):
        state_edges(simulation.context.getState())
    with pytest.raises(ValueError, match="one length or three edge lengths"):
        hdpe.create_system(100, (6.0, 6.0) * u.nanometer)
    with pytest.raises(ValueError, match="below half the box along every edge"):
        hdpe.create_system(100, (6.0, 6.0, 2.0) * u.nanometer)


def test_explicit_starting_positions(hdpe):
    dynamics = BrownianDynamics(timestep=1.0 * u.picosecond, friction=1e-11 * u.kilogram / u.second)
    box = hdpe.box_length_for(150).value_in_unit(u.nanometer)
    x = np.random.default_rng(3).uniform(0, box, (150, 3))
    simulation = hdpe.create_simulation(150, dynamics, positions=x * u.nanometer, platform="Reference")
    got = simulation.context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(u.nanometer)
    assert np.allclose(got, x, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match=r"shape \(150, 3\)"):
        hdpe.create_simulation(150, dynamics, positions=x[:10] * u.nanometer, platform="Reference")


@pytest.mark.parametrize("n_particles", [0, -5, 10.0])
def test_non_positive_or_non_integer_particle_count(hdpe, n_particles):
    dynamics = BrownianDynamics(timestep=1.0 * u.picosecond, friction=1e-11 * u.kilogram / u.second)
    with pytest.raises(ValueError, match="n_particles must be a positive int"):
        hdpe.create_system(n_particles, 6.0 * u.nanometer)
    with pytest.raises(ValueError, match="n_particles must be a positive int"):
        hdpe.create_simulation(n_particles, dynamics, box_length=6.0 * u.nanometer, platform="Reference")
    with pytest.raises(ValueError, match="n_particles must be a positive int"):
        hdpe.box_length_for(n_particles)


def test_unknown_positions_method_and_wrong_dynamics(hdpe):
    dynamics = BrownianDynamics(timestep=1.0 * u.picosecond, friction=1e-11 * u.kilogram / u.second)
    with pytest.raises(ValueError, match="'lattice' or 'random'"):
        hdpe.create_simulation(100, dynamics, box_length=6.0 * u.nanometer, platform="Reference", positions="fcc")
    with pytest.raises(TypeError, match="dynamics must be a BrownianDynamics"):
        hdpe.create_simulation(100, openmm.BrownianIntegrator(450, 1.0, 0.001), platform="Reference")
    with pytest.raises(TypeError, match="dynamics must be a BrownianDynamics"):
        hdpe.create_simulation(100, {"timestep": 1.0 * u.picosecond}, platform="Reference")


def test_from_reduced_rejects_quantities_and_non_positive_numbers():
    good = dict(compressibility=0.5, n_neighbors=16, timestep_over_friction=0.01)
    for name in ("compressibility", "timestep_over_friction", "friction"):
        with pytest.raises(TypeError, match=f"{name} is a reduced"):
            KernelBDModel.from_reduced(**{**good, name: 1.0 * u.nanometer})
        with pytest.raises(ValueError, match="must be positive"):
            KernelBDModel.from_reduced(**{**good, name: -1.0})
