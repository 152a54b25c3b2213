"""The stability estimate and the run-time blow-up guard."""

import math
import warnings

import numpy as np
import openmm.unit as u
import pytest

from openmm_kernelbd import LUCY, BrownianDynamics, Fluid, KernelBDModel, SanchezLacombe
from openmm_kernelbd.running.runner import run
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability.guard import SimulationBlowUp, StabilityGuard
from openmm_kernelbd.stability import TimestepWarning, critical_timestep, kernel_stiffness
from openmm_kernelbd.workflows.critical_step import measure_critical_timestep

# The guard is tested on a small fast case: 500 HDPE particles, Nc = 64 (Nm = 32, kt_rm = 1).
N_SMALL, NC_SMALL = 500, 64
# 0.8x the estimate: below every measured onset of the stiff fluids (0.95-1.05x,
# docs/critical_timestep); 1.2x: above all of them.
QUIET_FRACTION, LOUD_FRACTION = 0.8, 1.2


def test_lucy_stiffness_matches_model_md():
    # docs/theory.md eq 8.3: max_k k^2 w^(k)^2 = 4.2755/rc^2, peak at k rc = 3.35.
    assert kernel_stiffness(LUCY) == pytest.approx(4.2755, abs=1e-4)


def test_critical_timestep_matches_reduced_formula():
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=128)
    dynamics = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    # Independent reduced-unit evaluation of dt~ < 0.468 zeta~ kt_r rc~^2 (NVT, n = nr).
    kT = 8.31446261815324e-3 * 450  # kJ/mol
    mass = 32 * 14.02658  # dalton
    nr = 766.947 * 1e3 * 6.02214076e23 / 1e27 / mass  # kg/m^3 -> dalton/nm^3 -> nm^-3
    sigma = nr ** (-1 / 3)
    tau = sigma * math.sqrt(mass / kT)  # ps
    zeta = 32 * 4.15e-13 * 6.02214076e23 * 1e3 / 1e12  # kg/s -> dalton/ps
    kt_r = 4.8881e-9 * (766.947 / (mass * 1e-3)) * 8.31446261815324 * 450
    rc_reduced = (3 * 128 / (4 * math.pi)) ** (1 / 3)
    expected = 2 / 4.2755 * (zeta * tau / mass) * kt_r * rc_reduced**2 * tau
    assert critical_timestep(model, dynamics).value_in_unit(u.picosecond) == pytest.approx(expected, rel=1e-4)


def _guarded_run(fraction, steps, **guard_options):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=NC_SMALL)
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    dt = fraction * critical_timestep(model, probe)
    dynamics = BrownianDynamics(timestep=dt, friction=scene.friction)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimestepWarning)
        simulation = model.create_simulation(N_SMALL, dynamics, platform_properties={"Threads": "1"})
    run(simulation, steps, StabilityGuard(model, dynamics, interval=50, **guard_options), progress=False)
    return simulation


def test_guard_stays_quiet_at_0p8_of_the_estimate():
    simulation = _guarded_run(QUIET_FRACTION, 2000)
    assert simulation.currentStep == 2000


def test_guard_stays_quiet_on_a_soft_fluid_whose_modes_sit_at_the_ideal_gas():
    # kt_r = 0.625 (Nm = 16, kt_rm = 10) at 2x the estimate: one step diffuses a particle
    # across the kernel, the stiff modes are erased every step and S stays at 1.00 +- 0.02
    # with no blow-up (docs/critical_timestep). A threshold without the Gamma margin fires here.
    scene = hdpe_melt(16, 10.0)
    model = KernelBDModel(scene.fluid, n_neighbors=NC_SMALL)
    estimate = critical_timestep(model, BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction))
    dynamics = BrownianDynamics(timestep=2.0 * estimate, friction=scene.friction)
    with pytest.warns(TimestepWarning):
        simulation = model.create_simulation(N_SMALL, dynamics, platform_properties={"Threads": "1"})
    run(simulation, 2000, StabilityGuard(model, dynamics, interval=50), progress=False)
    assert simulation.currentStep == 2000


def test_guard_catches_the_overshoot_at_1p2_of_the_estimate():
    # The stiff-mode test, not a NaN and not the clumping backstop (switched off).
    with pytest.raises(SimulationBlowUp, match=r"blow-up detected at step \d+: the stiff density modes .* overshoot.*"
                                               r"Time step .* ps; the linear-stability estimate .* is \d"):
        _guarded_run(LOUD_FRACTION, 2000, density_limit=None)


def test_guard_catches_a_scrambled_run_far_past_the_onset():
    # At 10x the estimate every step scrambles the stiff modes and S falls back to ~1
    # (the structure test alone stays silent); the drift read from the forces still grows.
    with pytest.raises(SimulationBlowUp, match=r"the stiff density modes grow by .*x per step"):
        _guarded_run(10.0, 600, density_limit=None)


def test_nan_is_reported_as_a_blow_up():
    # Sanchez-Lacombe's log(1 - rho/rho*) turns NaN once a clump passes rho*. Only
    # the NaN test is on, so the message must come from it (guard or runner).
    eos = SanchezLacombe(temperature=476 * u.kelvin, pressure=302e6 * u.pascal, density=1104 * u.kilogram / u.meter**3)
    fluid = Fluid(eos, particle_mass=1000 * u.dalton, temperature=320 * u.kelvin)
    model = KernelBDModel(fluid, n_neighbors=32)
    friction = 1000 / 14.02658 * 4.15e-13 * u.kilogram / u.second
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=friction)
    dynamics = BrownianDynamics(timestep=20 * critical_timestep(model, probe), friction=friction)
    with pytest.warns(TimestepWarning):
        simulation = model.create_simulation(300, dynamics)
    guard = StabilityGuard(model, dynamics, interval=50, structure_test=False, drift_test=False, density_limit=None)
    with pytest.raises(SimulationBlowUp, match="became NaN"):
        run(simulation, 1000, guard, progress=False)


def test_guard_rejects_a_tiny_interval():
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=64)
    dynamics = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    with pytest.raises(ValueError, match="interval must be an int >= 2"):
        StabilityGuard(model, dynamics, interval=1)


def test_a_step_above_0p8_of_the_estimate_warns_before_the_run():
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=64)
    estimate = critical_timestep(model, BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction))
    with warnings.catch_warnings():
        warnings.simplefilter("error", TimestepWarning)
        model.create_simulation(200, BrownianDynamics(timestep=0.79 * estimate, friction=scene.friction))
    with pytest.warns(TimestepWarning, match=r"0.81 x the linear-stability estimate"):
        model.create_simulation(200, BrownianDynamics(timestep=0.81 * estimate, friction=scene.friction))


def test_measured_onset_is_within_5_percent_of_the_estimate():
    # 500 HDPE particles, Nc = 32, kt_r = 1/32: the detector's onset, bisected to a
    # 2 % bracket in 1000-step trials, lies within 5 % of the linear-stability
    # estimate (docs/critical_timestep: 0.98-1.0x at N = 1000, 2000 steps).
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=32)
    estimate, (stable, unstable) = measure_critical_timestep(
        model, scene.friction, 500, n_steps=1000, low=0.9, high=1.1, width=0.02, platform_properties={"Threads": "1"})
    assert 0.95 <= stable / estimate and unstable / estimate <= 1.05
