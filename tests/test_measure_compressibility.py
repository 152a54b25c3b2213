"""measure_compressibility: the NVT pressure-slope estimator and its error bar."""

import dataclasses
import math

import numpy as np
import openmm.unit as u
import pytest
from scipy import stats

from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.analysis import Estimate
from openmm_kernelbd.workflows.measure import measure_compressibility, nvt_pressure_slope
from openmm_kernelbd.stability import critical_timestep

# A cheap, strongly non-ideal case: kt_r = 0.05, Nc = 64, 200 particles (box 2.4 rc),
# dt = 0.1 of the predicted critical step, as in production. The scatter test samples the
# pressure every 2 steps, where its statistical inefficiency is g ~ 6: an error bar that
# ignored the correlation would be 2.4x too small (checked: chi2 ~ 50 then).
N_PARTICLES, STEPS, N_SEEDS, DENSE_INTERVAL = 200, 1000, 10, 2
# Two-sided 99.8 % acceptance region of chi-square with N_SEEDS - 1 degrees of freedom:
# a correct error bar fails 1 run in 500; one half the true size gives chi2 ~ 4 (N_SEEDS - 1)
# = 36, beyond the upper bound of 27.9.
CHI2_LOW, CHI2_HIGH = stats.chi2.ppf([0.001, 0.999], N_SEEDS - 1)


def cheap_case(kt_r=0.05, pressure=0.0):
    model, dynamics = KernelBDModel.from_reduced(compressibility=kt_r, n_neighbors=64, timestep_over_friction=1.0, pressure=pressure)
    return model, dataclasses.replace(dynamics, timestep=0.1 * critical_timestep(model, dynamics))


def test_repeated_seeds_scatter_as_the_error_says():
    model, dynamics = cheap_case()
    # The inverse ratio (a bulk modulus) is linear in the two mean pressures, so its
    # seed-to-seed scatter is Gaussian to the order the error propagation assumes.
    # At a fixed density (no search), so that every seed measures the same slope.
    centre = model.fluid.reference_number_density * u.nanometer**-3
    values, errors = [], []
    for seed in range(1, N_SEEDS + 1):
        ratio = measure_compressibility(model, dynamics, N_PARTICLES, STEPS, seed=seed, number_density=centre,
                                        sample_interval=DENSE_INTERVAL, platform_properties={"Threads": "1"})
        values.append(1.0 / ratio.value)
        errors.append(ratio.error / ratio.value**2)
    values, weights = np.array(values), 1.0 / np.array(errors) ** 2
    mean = np.sum(weights * values) / np.sum(weights)
    chi2 = float(np.sum(weights * (values - mean) ** 2))
    assert CHI2_LOW < chi2 < CHI2_HIGH, f"chi2 = {chi2:.2f} over {N_SEEDS - 1} degrees of freedom"


def test_ideal_gas_is_exact():
    # kt_r = 1e9: no excess pressure, P = n kT exactly, so kappa_sim = kappa_eos = 1/(n kT)
    # with no noise. Leaving out the ideal term would give a zero slope.
    model, dynamics = cheap_case(kt_r=1e9)
    slope = nvt_pressure_slope(model, dynamics, N_PARTICLES, 200, number_density=0.9 * model.fluid.reference_number_density * u.nanometer**-3)
    assert slope.number_density == pytest.approx(0.9 * model.fluid.reference_number_density, rel=1e-12)
    assert slope.ratio.value == pytest.approx(1.0, abs=1e-6)
    assert slope.compressibility.value == pytest.approx(1.0 / (slope.number_density * model.fluid.kT), rel=1e-6)


def test_default_density_is_the_simulated_equilibrium_density():
    # The pressure line meets the target within a Newton step of where it was measured.
    model, dynamics = cheap_case()
    slope = nvt_pressure_slope(model, dynamics, N_PARTICLES, STEPS, seed=3)
    root = slope.equilibrium_density
    n_eos = model.fluid.equilibrium_number_density(0.0)
    assert abs(root.value - n_eos) > 0.05 * n_eos  # Nc = 64: the kernel fluid is well off the EoS ...
    assert abs(slope.number_density - root.value) < 0.2 * abs(root.value - n_eos)  # ... the centre is near its root


def test_bad_arguments_raise():
    model, dynamics = cheap_case()
    with pytest.raises(TypeError, match="Quantity"):
        measure_compressibility(model, dynamics, N_PARTICLES, STEPS, number_density=1.0)
    with pytest.raises(ValueError, match="steps"):
        measure_compressibility(model, dynamics, N_PARTICLES, 100)


def test_estimate_propagation():
    from openmm_kernelbd.workflows.measure import PressureSlope

    # A straight line P = 3 + 100 (n - 1) through three points: the slope, kappa and root
    # by hand, the errors propagated from the three pressures.
    pressures = (Estimate(1.0, 0.03), Estimate(3.0, 0.02), Estimate(5.0, 0.04))
    slope = PressureSlope(1.0, (0.98, 1.0, 1.02), pressures, kappa_eos=0.01, target_pressure=3.0, cpu_seconds=0.0)
    assert slope.delta == pytest.approx(0.02)
    assert slope.slope.value == pytest.approx(100.0) and slope.slope.error == pytest.approx(0.05 / 0.04)
    assert slope.compressibility.value == pytest.approx(0.01)
    assert slope.ratio.error == pytest.approx(0.05 / 0.04 / 100.0)
    # at the middle the root's error is the middle pressure's over the slope
    assert slope.equilibrium_density.value == pytest.approx(1.0) and slope.equilibrium_density.error == pytest.approx(0.02 / 100.0)
    assert slope.chord_equilibrium_density.value == pytest.approx(1.0)
    assert slope.equilibrium_compressibility.value == pytest.approx(0.01)
    assert math.isclose(slope.ratio.value, 1.0)
    # A noisy soft fluid can measure a falling pressure: a negative kappa, still with a
    # positive error (the grid's kt_rm = 0.1, Nc = 32 point raised here before).
    falling = dataclasses.replace(slope, pressures=(Estimate(5.0, 0.04), Estimate(3.0, 0.02), Estimate(1.0, 0.03)))
    assert falling.compressibility.value == pytest.approx(-0.01)
    assert falling.compressibility.error == pytest.approx(0.01 * (0.05 / 0.04) / 100.0)


def test_importing_measure_leaves_the_matplotlib_backend_alone():
    import subprocess
    import sys

    code = "import matplotlib; import openmm_kernelbd.workflows.measure, openmm_kernelbd.cli; print(matplotlib.get_backend())"
    env = {**__import__("os").environ, "MPLBACKEND": "svg"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.strip().lower() == "svg"
