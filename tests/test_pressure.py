"""The configurational pressure: pair virial, volume scaling, ideal gas and the EoS."""

import math

import numpy as np
import openmm
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel, units
from openmm_kernelbd.workflows.measure import sample_pressure
from openmm_kernelbd.pressure import pressure_by_volume_scaling, virial_pressure
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from test_force import build, configuration

# Central differences in volume with relative step 1e-5 on the double-precision
# Reference platform: truncation ~1e-10, round-off ~1e-16/1e-5 of the energy.
SCALING_RTOL = 1e-6


@pytest.mark.parametrize("kind,nc,cw,jitter", [("helfand", 64, 0.98, None), ("sanchez-lacombe", 32, 1.0, 0.25)])
def test_virial_equals_volume_derivative_of_the_energy(kind, nc, cw, jitter):
    model, _ = build(kind, nc, cw)
    positions, box = configuration(model, 400, 0.75 if jitter else 1.0, seed=4, jitter=jitter)
    system = model.create_system(len(positions), box * u.nanometer)
    context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    tensor = virial_pressure(model, positions, [box] * 3)
    assert np.trace(tensor) / 3 == pytest.approx(pressure_by_volume_scaling(context, model), rel=SCALING_RTOL)
    assert np.allclose(tensor, tensor.T, rtol=1e-12, atol=1e-12 * np.abs(tensor).max())
    # The Context is left as it was.
    state = context.getState(getPositions=True)
    assert np.array_equal(state.getPositions(asNumpy=True).value_in_unit(u.nanometer), positions)


def test_ideal_gas_limit():
    # kt_r = 1e9: the EoS force is negligible and P = n kT.
    model, _ = KernelBDModel.from_reduced(compressibility=1e9, n_neighbors=32, timestep_over_friction=0.01, pressure=None)
    positions, box = configuration(model, 300, 1.0, seed=1)
    tensor = virial_pressure(model, positions, [box] * 3)
    ideal = 300 * model.fluid.kT / box**3
    assert np.allclose(tensor, np.eye(3) * ideal, rtol=1e-7, atol=1e-7 * ideal)


def test_nvt_pressure_of_a_well_resolved_melt_is_the_eos_pressure():
    # HDPE at the EoS density for 1 atm, Nc = 256, Cw = 1. The self term makes the
    # simulated fluid's NPT density low by 1 - 0.9891 ± 0.0004 (docs/accuracy_speed/chart.md,
    # Nc = 256, Euler, 0.1 dt_crit) with a compressibility of 0.990 ± 0.073 kappa_eos, so
    # at the EoS density its NVT pressure exceeds the EoS's by
    # (1 - n_sim/n_eos) (kappa_eos/kappa_sim) = 0.0110 ± 0.0008 bulk moduli. The measured
    # offset must agree within 4 combined standard errors (a missing self term would give
    # about zero, a doubled one about twice).
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=256)
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(model, probe), friction=scene.friction)
    p_target = units.pressure(1 * u.atmosphere)
    n_eos = scene.fluid.equilibrium_number_density(p_target)
    n_particles = 600
    box = (n_particles / n_eos) ** (1 / 3)
    simulation = model.create_simulation(n_particles, dynamics, box_length=box * u.nanometer)
    simulation.step(300)
    pressure, _ = sample_pressure(simulation, model, dynamics, 480, sample_interval=20)
    bulk_modulus = scene.fluid.inverse_compressibility(n_eos)
    offset, error = (pressure.value - p_target) / bulk_modulus, pressure.error / bulk_modulus
    expected, expected_error = (1 - 0.9891) / 0.990, 0.0008
    assert error < 0.003  # resolves the offset, else the test says nothing
    assert abs(offset - expected) < 4 * math.hypot(error, expected_error)
