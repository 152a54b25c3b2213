"""Tests of openmm_kernelbd.integrators: free diffusion and a harmonic well's variance
against closed forms for both schemes, the factory, and create_simulation with each scheme.

Every expected number is computed here from openmm.unit constants and the algebra in
the docstrings, never read back from the package. Tolerances are statistical: each
is a number of standard deviations of the estimator, derived below.

The closed forms, with a = dt k/zeta, c = 1 - a, kT/k = 1 (so x is in units of
sqrt(kT/k)), one degree of freedom:

Euler-Maruyama, x' = c x + sqrt(2a) xi: the stationary variance solves
V = c^2 V + 2a, so V = 2a/(1 - (1-a)^2) = 2a/(a(2 - a)) = 1/(1 - a/2); the lag-L
autocorrelation is c^L.

Leimkuhler-Matthews, x_{n+1} = c x_n + s (R_n + R_{n+1}), s^2 = a/2: x_n depends on
R_0..R_n, so E[x_n R_n] = s (only the last term of x_n holds R_n) and R_{n+1} is
independent of both. Then V = c^2 V + 2 s^2 + 2 c s E[x_n R_n] = c^2 V + 2 s^2 (1 + c),
V = 2 s^2 (1 + c)/(1 - c^2) = 2 s^2/(1 - c) = a/a = 1: exactly kT/k at every stable a
in (0, 2). Lag 1: E[x_{n+1} x_n] = c V + s E[R_n x_n] = c + a/2 = 1 - a/2; for L >= 2,
R_{n+L-1} is independent of x_n, so the lag-L autocorrelation is c^(L-1) (1 - a/2).

Free particle (a = 0): Euler's n-step displacement is sqrt(2 D dt) times a sum of n
Gaussians, variance 2 D t per dimension. LM's noise telescopes to
s' (R_0 + 2 R_1 + ... + 2 R_{n-1} + R_n), s'^2 = D dt/2, variance
(D dt/2)(4n - 2) = 2 D (t - dt/2) per dimension: one step has D dt (half Euler's),
and the MSD slope is Einstein's 2 D per dimension.
"""

import dataclasses
import math

import numpy as np
import openmm
import openmm.unit as u
import pytest

import gaussian_twin
from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.integrators import (
    INTEGRATORS,
    NOISE_FORCE_GROUP,
    euler_maruyama_integrator,
    integration_scheme,
    leimkuhler_matthews_by_noise_force,
    leimkuhler_matthews_integrator,
    make_integrator,
    physical_force_groups,
)

TEMPERATURE = 300.0  # K
MASS = 10.0  # dalton
GAMMA = 5.0  # 1/ps, so zeta = m gamma = 50 dalton/ps
ZETA = MASS * GAMMA
KT = (u.MOLAR_GAS_CONSTANT_R * TEMPERATURE * u.kelvin).value_in_unit(u.kilojoule_per_mole)
D = KT / ZETA  # nm^2/ps
SPRING = 100.0  # kJ/mol/nm^2; kT/k = 0.0249 nm^2

# Each test asserts within this many standard deviations of its estimator: with seeds
# fixed a pass is deterministic, and a 4-sigma miss of a correct integrator has odds
# ~6e-5 per assert if the seeds are changed.
SIGMAS = 4.0

# The sampling checks run on every way the package builds a scheme: LM also as a 0 K
# BrownianIntegrator plus its noise force (the CPU route), against the same closed forms.
NOISE_ROUTE = "leimkuhler-matthews/noise-force"
ROUTES = (*INTEGRATORS, NOISE_ROUTE)


def _scheme(route):
    return route.split("/")[0]


def _integrator(route, system, temperature, gamma, dt, seed):
    """The route's integrator for ``system`` (the noise route adds its force to it)."""
    if route == NOISE_ROUTE:
        return leimkuhler_matthews_by_noise_force(system, temperature, gamma, dt, seed)
    return make_integrator(route, temperature, gamma, dt)


N_FREE = 2000
FREE_STEPS = 50
N_WELL = 2000
# Reduced steps a = dt k/zeta: 0.02 is small (Euler's variance is 1 % high), 1.0 is
# large but stable for both (Euler doubles the variance there, LM stays exact).
SMALL_A, LARGE_A = 0.02, 1.0
# Samples of <x^2> per run and the steps between them, at each a; the estimator's
# error (see _std_of_mean_square) is then 0.1-0.25 % of the variance.
SAMPLING = {SMALL_A: (300, 10), LARGE_A: (200, 2)}


def _system(n, spring=None, masses=None):
    system = openmm.System()
    for mass in masses if masses is not None else [MASS] * n:
        system.addParticle(mass)
    if spring is not None:
        well = openmm.CustomExternalForce("0.5*k*(x^2 + y^2 + z^2)")
        well.addGlobalParameter("k", spring)
        for i in range(n):
            well.addParticle(i, [])
        system.addForce(well)
    return system


def _context(system, integrator, positions, seed, platform="CPU"):
    integrator.setRandomNumberSeed(seed)
    properties = {"Threads": "1"} if platform == "CPU" else {}
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName(platform), properties)
    context.setPositions(positions)
    return context


def _positions(context):
    return context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(u.nanometer)


# ================================================================ free diffusion


@pytest.mark.parametrize("route", ROUTES)
def test_free_diffusion_msd_matches_einstein(route):
    dt = 0.01  # ps; no forces, so any step
    name, system = _scheme(route), _system(N_FREE)
    integrator = _integrator(route, system, TEMPERATURE * u.kelvin, GAMMA / u.picosecond, dt * u.picosecond, seed=7)
    context = _context(system, integrator, np.zeros((N_FREE, 3)), seed=7)
    integrator.step(1)
    one_step = np.mean(np.sum(_positions(context) ** 2, axis=1))
    integrator.step(FREE_STEPS - 1)
    many_steps = np.mean(np.sum(_positions(context) ** 2, axis=1))
    t = FREE_STEPS * dt
    if name == "euler":
        expected_one, expected_many = 6 * D * dt, 6 * D * t
    else:  # half the noise in one step, Einstein's slope over many (module docstring)
        expected_one, expected_many = 3 * D * dt, 6 * D * (t - dt / 2)
    # Each |dr|^2 is (its mean/3) chi^2_3: relative std sqrt(2/3) per particle. The
    # 4-sigma band (7 % wide) cannot mistake LM's one-step 3 D dt for Euler's 6 D dt.
    relative_std = math.sqrt(2 / (3 * N_FREE))
    assert one_step == pytest.approx(expected_one, rel=SIGMAS * relative_std)
    assert many_steps == pytest.approx(expected_many, rel=SIGMAS * relative_std)


# ================================================================ harmonic well


def _autocorrelation(name, a, lag):
    """Lag-``lag`` autocorrelation of x in the well (module docstring)."""
    c = 1.0 - a
    if name == "euler":
        return c**lag
    return np.where(lag == 0, 1.0, c ** np.maximum(lag - 1, 0) * (1.0 - a / 2))


def _std_of_mean_square(name, a, variance, n_samples, spacing, n_dof):
    """Standard deviation of the mean of x^2 over ``n_samples`` samples ``spacing`` steps
    apart and ``n_dof`` independent degrees of freedom. For a Gaussian process
    Cov(x_i^2, x_j^2) = 2 Cov(x_i, x_j)^2, so
    Var = 2 V^2/(n N) (1 + 2 sum_{j=1}^{n-1} (1 - j/n) rho(j spacing)^2)."""
    j = np.arange(1, n_samples)
    factor = 1.0 + 2.0 * np.sum((1.0 - j / n_samples) * _autocorrelation(name, a, j * spacing) ** 2)
    return variance * math.sqrt(2.0 * factor / (n_samples * n_dof))


def _stationary_variance(name, a):
    return KT / SPRING / (1.0 - a / 2) if name == "euler" else KT / SPRING


def _measured_variance(route, a, seed):
    name, dt, system = _scheme(route), a * ZETA / SPRING, _system(N_WELL, spring=SPRING)
    n_samples, spacing = SAMPLING[a]
    integrator = _integrator(route, system, TEMPERATURE, GAMMA, dt, seed)  # plain floats in OpenMM units
    start = np.random.default_rng(seed).normal(0.0, math.sqrt(KT / SPRING), size=(N_WELL, 3))
    context = _context(system, integrator, start, seed)
    # Burn-in: the variance relaxes as c^(2n), LM's E[x R] as c^n; 5/a steps is e^-5 or less.
    integrator.step(max(20, math.ceil(5 / a)))
    squares = []
    for _ in range(n_samples):
        integrator.step(spacing)
        squares.append(np.mean(_positions(context) ** 2))
    std = _std_of_mean_square(name, a, _stationary_variance(name, a), n_samples, spacing, 3 * N_WELL)
    return float(np.mean(squares)), std


@pytest.mark.parametrize("a", [SMALL_A, LARGE_A])
@pytest.mark.parametrize("route", ROUTES)
def test_harmonic_well_variance_matches_closed_form(route, a):
    name = _scheme(route)
    measured, std = _measured_variance(route, a, seed=3)
    expected = _stationary_variance(name, a)
    print(f"{route} a={a}: <x^2> = {measured:.6g} nm^2, closed form {expected:.6g} (kT/k {KT / SPRING:.6g}), std {std:.2g}")
    assert abs(measured - expected) < SIGMAS * std
    if a == LARGE_A and name == "euler":
        # ...and it is not kT/k: Euler doubles the variance at a = 1.
        assert abs(measured - KT / SPRING) > 100 * std


# ================================================================ the integrators themselves


def test_leimkuhler_matthews_reuses_each_gaussian_in_two_steps():
    dt = 0.01
    integrator = leimkuhler_matthews_integrator(TEMPERATURE, GAMMA, dt)
    context = _context(_system(3), integrator, np.zeros((3, 3)), seed=1, platform="Reference")
    assert integrator.getGlobalVariableByName("initialized") == 0
    integrator.step(1)  # draws R_0 (once) and R_1
    assert integrator.getGlobalVariableByName("initialized") == 1
    r1 = np.array(integrator.getPerDofVariableByName("R"))
    x1 = _positions(context)
    integrator.step(1)  # no force: x2 - x1 = sqrt(kT dt/(2 zeta)) (R_1 + R_2)
    r2 = np.array(integrator.getPerDofVariableByName("R"))
    assert np.all(r1 != r2)
    assert _positions(context) - x1 == pytest.approx(math.sqrt(KT * dt / (2 * ZETA)) * (r1 + r2), rel=1e-12)


def _noise_route(n, dt, seed, masses=None, platform="Reference"):
    system = _system(n, masses=masses)
    integrator = leimkuhler_matthews_by_noise_force(system, TEMPERATURE, GAMMA, dt, seed)
    noise = next(f for f in system.getForces() if f.getForceGroup() == NOISE_FORCE_GROUP)
    return system, integrator, noise


def _gaussians(seed, k, n):
    """R_k as LeimkuhlerMatthewsNoise's docstring defines it, drawn by the pure-Python twin of gaussians.py."""
    return np.array(gaussian_twin.normals(seed, k, 3 * n)).reshape(n, 3)


def test_noise_route_steps_by_r_n_plus_r_next_and_reuses_each_gaussian():
    dt, seed = 0.01, 11
    system, integrator, _ = _noise_route(3, dt, seed)
    context = _context(system, integrator, np.zeros((3, 3)), seed=seed, platform="Reference")
    s = math.sqrt(KT * dt / (2 * ZETA))
    r = [_gaussians(seed, k, 3) for k in range(4)]
    for k in range(3):  # no force: x_{k+1} - x_k = s (R_k + R_{k+1})
        x = _positions(context)
        integrator.step(1)
        assert _positions(context) - x == pytest.approx(s * (r[k] + r[k + 1]), rel=1e-12, abs=1e-15)
    assert isinstance(integrator, openmm.BrownianIntegrator) and integrator.getTemperature().value_in_unit(u.kelvin) == 0


def test_noise_route_gives_one_noise_per_step_however_often_it_is_evaluated():
    dt, seed, n = 0.01, 5, 50
    start = np.random.default_rng(0).normal(size=(n, 3))

    def run(read_between):
        system, integrator, _ = _noise_route(n, dt, seed)
        context = _context(system, integrator, start, seed=seed, platform="Reference")
        for _ in range(6):
            if read_between:  # a reporter's or the guard's evaluation between steps
                first = context.getState(getForces=True).getForces(asNumpy=True)
                again = context.getState(getForces=True, getEnergy=True).getForces(asNumpy=True)
                assert np.array_equal(first, again)
            integrator.step(1)
        return _positions(context)

    assert np.array_equal(run(False), run(True))


def test_physical_force_groups_leave_the_noise_out_and_it_has_no_energy():
    system, integrator, noise = _noise_route(20, 0.01, 3)
    well = openmm.CustomExternalForce("0.5*k*(x^2 + y^2 + z^2)")
    well.addGlobalParameter("k", SPRING)
    for i in range(20):
        well.addParticle(i, [])
    system.addForce(well)
    x = np.random.default_rng(1).normal(size=(20, 3))
    context = _context(system, integrator, x, seed=3, platform="Reference")
    physical = context.getState(getForces=True, getEnergy=True, groups=physical_force_groups(system))
    assert physical.getForces(asNumpy=True).value_in_unit(u.kilojoule_per_mole / u.nanometer) == pytest.approx(-SPRING * x, rel=1e-12)
    everything = context.getState(getForces=True, getEnergy=True)
    assert everything.getPotentialEnergy() == physical.getPotentialEnergy()  # the noise adds no energy
    assert not np.allclose(everything.getForces(asNumpy=True), physical.getForces(asNumpy=True))
    assert physical_force_groups(_system(2)) == set(range(32))  # without the noise force, every group


def test_noise_route_refuses_a_second_noise_force_and_a_taken_group():
    system, _, _ = _noise_route(2, 0.01, 1)
    with pytest.raises(ValueError, match="already has a 'Leimkuhler-Matthews noise' force"):
        leimkuhler_matthews_by_noise_force(system, TEMPERATURE, GAMMA, 0.01, 1)
    other = _system(2, spring=SPRING)
    other.getForce(0).setForceGroup(NOISE_FORCE_GROUP)
    with pytest.raises(ValueError, match="force group 31 is taken"):
        leimkuhler_matthews_by_noise_force(other, TEMPERATURE, GAMMA, 0.01, 1)
    with pytest.raises(ValueError, match="seed must be a positive int, got 0"):
        leimkuhler_matthews_by_noise_force(_system(2), TEMPERATURE, GAMMA, 0.01, 0)


@pytest.mark.parametrize("route", ["custom", "noise"])
def test_massless_particles_stay_put_and_velocities_are_displacement_over_dt(route):
    dt = 0.01
    if route == "custom":
        system, integrator = _system(2, masses=[MASS, 0.0]), leimkuhler_matthews_integrator(TEMPERATURE, GAMMA, dt)
    else:
        system, integrator, _ = _noise_route(2, dt, 2, masses=[MASS, 0.0])
    start = np.ones((2, 3))
    context = _context(system, integrator, start, seed=2, platform="Reference")
    integrator.step(1)
    x = _positions(context)
    assert np.all(x[1] == start[1]) and np.all(np.isfinite(x))
    v = context.getState(getVelocities=True).getVelocities(asNumpy=True).value_in_unit(u.nanometer / u.picosecond)
    assert v == pytest.approx((x - start) / dt, rel=1e-12)


@pytest.mark.parametrize("name", INTEGRATORS)
def test_same_seed_same_trajectory_other_seed_another(name):
    def run(seed):
        integrator = make_integrator(name, TEMPERATURE, GAMMA, 0.01)
        context = _context(_system(5), integrator, np.zeros((5, 3)), seed=seed, platform="Reference")
        integrator.step(10)
        return _positions(context)

    assert np.array_equal(run(4), run(4))
    assert not np.allclose(run(4), run(5))


def test_quantities_and_openmm_unit_floats_agree():
    from_quantities = leimkuhler_matthews_integrator(
        300.0 * u.kelvin, 5e12 / u.second, 10.0 * u.femtosecond
    )
    from_floats = leimkuhler_matthews_integrator(TEMPERATURE, GAMMA, 0.01)
    for name in ("kT", "gamma"):
        assert from_quantities.getGlobalVariableByName(name) == pytest.approx(from_floats.getGlobalVariableByName(name), rel=1e-12)
    assert from_quantities.getStepSize().value_in_unit(u.picosecond) == pytest.approx(0.01, rel=1e-12)
    assert from_floats.getGlobalVariableByName("kT") == pytest.approx(KT, rel=1e-12)
    euler = euler_maruyama_integrator(300.0 * u.kelvin, 5.0 / u.picosecond, 0.01)
    assert isinstance(euler, openmm.BrownianIntegrator)
    assert euler.getFriction().value_in_unit(u.picosecond**-1) == pytest.approx(GAMMA)
    assert euler.getTemperature().value_in_unit(u.kelvin) == pytest.approx(TEMPERATURE)


def test_bad_settings_raise():
    with pytest.raises(ValueError, match="unknown integrator 'verlet'.*'euler', 'leimkuhler-matthews'"):
        make_integrator("verlet", TEMPERATURE, GAMMA, 0.01)
    with pytest.raises(TypeError, match="timestep has unit nanometer"):
        make_integrator("leimkuhler-matthews", TEMPERATURE, GAMMA, 0.01 * u.nanometer)
    with pytest.raises(ValueError, match="friction_gamma must be positive"):
        make_integrator("euler", TEMPERATURE, -1.0, 0.01)


# ================================================================ the Simulation helper


def _small_model(pressure):
    return KernelBDModel.from_reduced(compressibility=1.0, n_neighbors=16, timestep_over_friction=0.01, pressure=pressure)


def test_create_simulation_builds_the_named_integrator():
    model, dynamics = _small_model(1.0)
    euler = model.create_simulation(100, dynamics, seed=3, platform="Reference")
    assert isinstance(euler.integrator, openmm.BrownianIntegrator)
    assert integration_scheme(euler) == "euler"
    lm_dynamics = dataclasses.replace(dynamics, integrator="leimkuhler-matthews")
    simulation = model.create_simulation(100, lm_dynamics, seed=3, platform="Reference")
    # on the CPU and Reference platforms LM is the 0 K BrownianIntegrator with its noise force
    assert isinstance(simulation.integrator, openmm.BrownianIntegrator) and integration_scheme(simulation) == "leimkuhler-matthews"
    assert simulation.integrator.getFriction().value_in_unit(u.picosecond**-1) == pytest.approx(dynamics.zeta / model.fluid.mass, rel=1e-12)
    assert [f.getName() for f in simulation.system.getForces() if f.getForceGroup() == NOISE_FORCE_GROUP] == ["Leimkuhler-Matthews noise"]
    (barostat,) = [f for f in simulation.system.getForces() if isinstance(f, openmm.MonteCarloBarostat)]
    assert barostat.getDefaultPressure().unit == u.bar
    box0 = simulation.context.getState().getPeriodicBoxVolume()
    simulation.step(100)  # four barostat moves; without addUpdateContextState none is ever tried
    state = simulation.context.getState(getPositions=True, getEnergy=True)
    assert np.all(np.isfinite(state.getPositions(asNumpy=True).value_in_unit(u.nanometer)))
    assert state.getPeriodicBoxVolume() != box0  # the barostat moved
    with pytest.raises(ValueError, match="unknown integrator"):
        dataclasses.replace(dynamics, integrator="lm")
