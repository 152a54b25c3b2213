"""The two compressibility routes of docs/theory.md section 11 agree on a simulated fluid.

A stiff (kt_r = 0.03, like the Table 1 melt), well-resolved (Nc = 128) Helfand
fluid in reduced units, NPT at P~ = 0 and P~ = 1 with independent seeds:
the finite difference of ln n between the two pressures (the paper's way)
measures the compressibility averaged over the interval, so it is compared
with the mean of the volume-fluctuation compressibilities at its two ends.
"""

import dataclasses
import math

import numpy as np
import openmm.unit as u

from openmm_kernelbd import KernelBDModel, analysis, units
from openmm_kernelbd.stability import critical_timestep

N_PARTICLES, STEPS, INTERVAL = 300, 16000, 10
# Three combined standard errors: the routes are independent estimates.
AGREEMENT_SIGMAS = 3.0
# kappa_sim/kappa_eos of this fluid by the NVT pressure slope (docs/grid, see the test).
REFERENCE_RATIO, REFERENCE_ERROR = 1.18, 0.03


def npt_run(pressure, seed):
    model, dynamics = KernelBDModel.from_reduced(compressibility=0.03, n_neighbors=128, timestep_over_friction=1.0, pressure=pressure)
    dynamics = dataclasses.replace(dynamics, timestep=0.2 * critical_timestep(model, dynamics), barostat_interval=INTERVAL)
    # Both start from the P~ = 0 box, so the second run has to find its own density.
    simulation = model.create_simulation(N_PARTICLES, dynamics, seed=seed, box_length=model.box_length_for(N_PARTICLES, 0.0 * dynamics.pressure))
    volumes = []
    for _ in range(STEPS // INTERVAL):
        simulation.step(INTERVAL)
        volumes.append(simulation.context.getState().getPeriodicBoxVolume().value_in_unit(u.nanometer**3))
    volumes = np.asarray(volumes)
    density = analysis.equilibrium_density(N_PARTICLES / volumes)
    kappa = analysis.compressibility_from_volume_fluctuations(volumes, model.fluid.kelvin)
    return model, units.pressure(dynamics.pressure), density, kappa


def test_two_pressures_and_volume_fluctuations_agree():
    model, p1, n1, kappa1 = npt_run(0.0, seed=3)
    _, p2, n2, kappa2 = npt_run(1.0, seed=4)
    finite_difference = analysis.compressibility_from_two_pressures(n1, n2, p1, p2)
    fluctuations = 0.5 * (kappa1.value + kappa2.value)
    fluctuations_error = 0.5 * math.hypot(kappa1.error, kappa2.error)
    combined = math.hypot(finite_difference.error, fluctuations_error)
    assert abs(finite_difference.value - fluctuations) <= AGREEMENT_SIGMAS * combined
    # Both resolve the compressibility to better than 10 % ...
    assert finite_difference.error < 0.1 * finite_difference.value and fluctuations_error < 0.1 * fluctuations
    # ... and the finite difference over the EoS chord equals what the NVT pressure-slope
    # route measured for the same fluid (kt_r = 0.03125, Nc = 128, N = 300) in the grid,
    # docs/grid/results.md: 1.232 ± 0.017 at 0.05 and 1.146 ± 0.023 at 0.3 dt_crit (Euler),
    # so 1.18 at this run's 0.2 dt_crit, taken as ± 0.03 (the dt interpolation and the
    # pressure range, P~ = 0-1 here against 1 atm there). Measured here: 1.19 ± 0.04.
    fluid = model.fluid
    chord = (math.log(fluid.equilibrium_number_density(p2)) - math.log(fluid.equilibrium_number_density(p1))) / (p2 - p1)
    ratio, ratio_error = finite_difference.value / chord, finite_difference.error / chord
    assert abs(ratio - REFERENCE_RATIO) < AGREEMENT_SIGMAS * math.hypot(ratio_error, REFERENCE_ERROR)
