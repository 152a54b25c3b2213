"""The RPA prediction of a finite step's sampling bias (openmm_kernelbd.stability.bias)."""

import math

import numpy as np
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.stability.bias import sampling_bias, stationary_structure_factor
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep


def test_euler_mode_tends_to_the_rpa_value_and_its_small_step_inflation():
    beta = np.array([0.1, 1.0, 30.0])
    c = 1e-9  # x = c beta <= 3e-8: the inflation is below 1e-7
    assert stationary_structure_factor(beta, c) == pytest.approx(1 / (1 + beta), rel=1e-5)
    # small c at finite x = c beta: the excess part's variance is inflated by 1/(1 - x/2)
    c = 1e-4
    beta = np.array([5e3, 1.5e4])
    x = c * beta
    expected = 1 / (1 + beta * (1 - x / 2))
    assert stationary_structure_factor(beta, c) == pytest.approx(expected, rel=1e-3)


def test_euler_mode_exceeds_the_ideal_gas_exactly_when_the_drift_overshoots():
    c = np.array([0.01, 0.3, 3.0])
    for x in (0.5, 1.9, 2.1, 4.0):
        s = stationary_structure_factor(x / c, c)
        assert np.all((s > 1) == (x > 2)), (x, s)


def test_euler_mode_grows_where_the_amplification_passes_one():
    c, x = 0.2, 1 + math.exp(0.2) + 1e-3  # e^{-c} (x - 1) just above 1
    assert np.isinf(stationary_structure_factor(x / c, c))
    assert np.isfinite(stationary_structure_factor((x - 2e-3) / c, c))


def test_lm_samples_the_modes_exactly_up_to_its_onset():
    beta, c = np.array([0.5, 20.0]), 0.05
    assert stationary_structure_factor(beta, c, "leimkuhler-matthews") == pytest.approx(1 / (1 + beta))
    assert np.isinf(stationary_structure_factor(np.array([2.1 / c]), c, "leimkuhler-matthews")).all()


def test_bias_grows_with_the_step_and_vanishes_as_it_goes_to_zero():
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=64)
    estimate = critical_timestep(model, BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction))
    errors = [sampling_bias(model, BrownianDynamics(timestep=f * estimate, friction=scene.friction), 1000).energy_error
              for f in (1e-4, 0.3, 0.6, 0.9)]
    assert abs(errors[0]) < 1e-3 and 0 < errors[1] < errors[2] < errors[3]
    lm = sampling_bias(model, BrownianDynamics(timestep=0.9 * estimate, friction=scene.friction, integrator="leimkuhler-matthews"), 1000)
    assert lm.energy_error == pytest.approx(0.0, abs=1e-12) and lm.stable
