"""The NVT pressure route's density root on a stiff, bent fluid agrees with NPT (issue 23).

W100t at Nc = 64 (kt_r = 6.4e-4): P(n) has a minimum (a spinodal) about 1.5 % below the
1 atm root, and bends so much across n (1 -+ 1 %) that the straight line through two
outer pressures puts the root 0.3-0.5 % low, 5-13 standard errors (docs/pressure_curvature).
300 particles (box 2.7 rc), 1000 steps per NVT density, 4000 NPT steps: 10 CPU s; the
delta-shrink wiring on the same fluid another 8.
"""

import math
import warnings

import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel, scenes
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.workflows.measure import SLOPE_DELTA, npt_compressibility, nvt_pressure_slope
import openmm.unit as unit

N_PARTICLES, NVT_STEPS, NPT_STEPS, SEED = 300, 1000, 4000, 1
THREADS = {"Threads": "1"}
# The two routes are independent estimates of the same density: three combined
# standard errors (checked on seeds 1-3: -2.1 to +1.7 for the quadratic root, -4.9 to
# -12.7 for the two-point root).
AGREEMENT_SIGMAS = 3.0


def w100t_case():
    scene = scenes.scene("W100t")
    model = KernelBDModel(scene.fluid, n_neighbors=64)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction, pressure=scene.pressure)
    dynamics = BrownianDynamics(timestep=0.3 * critical_timestep(model, probe), friction=scene.friction,
                                pressure=1 * unit.atmosphere, barostat_interval=10)
    return model, dynamics


@pytest.fixture(scope="module")
def w100t():
    model, dynamics = w100t_case()
    slope = nvt_pressure_slope(model, dynamics, N_PARTICLES, NVT_STEPS, seed=SEED, platform_properties=THREADS)
    npt = npt_compressibility(model, dynamics, N_PARTICLES, NPT_STEPS, seed=SEED + 100, platform_properties=THREADS)
    return slope, npt.number_density


def sigmas(a, b):
    return (a.value - b.value) / math.hypot(a.error, b.error)


def test_root_agrees_with_npt(w100t):
    # Only the public route (the same call before issue 23): with the two-point root of the
    # code before it this read -4.7 sigma.
    slope, npt_density = w100t
    assert abs(sigmas(slope.equilibrium_density, npt_density)) < AGREEMENT_SIGMAS


def test_the_fluid_is_bent_and_the_chord_would_miss(w100t):
    slope, npt_density = w100t
    assert slope.delta == pytest.approx(SLOPE_DELTA) and slope.first_pass is None  # no shrink by default
    assert abs(slope.curvature_term.value) > 3 * slope.curvature_term.error
    assert sigmas(slope.chord_equilibrium_density, npt_density) < -AGREEMENT_SIGMAS


def test_adapt_delta_shrinks_on_the_bent_fluid():
    # The wiring of shrunk_delta (its rule is tested in test_pressure_line): the outer runs
    # are repeated closer in and the 1 % curve is kept.
    model, dynamics = w100t_case()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the block-average warning of short runs
        slope = nvt_pressure_slope(model, dynamics, N_PARTICLES, NVT_STEPS, seed=SEED, adapt_delta=True, platform_properties=THREADS)
    first = slope.first_pass
    assert first is not None and abs(first.curvature_term.value) > 3 * first.curvature_term.error
    assert slope.delta < SLOPE_DELTA and slope.densities[1] == first.densities[1]
    assert slope.pressures[1] == first.pressures[1]  # the middle run is kept


def test_builder_warns_below_the_smallest_checked_box():
    import warnings

    from openmm_kernelbd.model import SMALLEST_CHECKED_BOX, SmallBoxWarning

    model = KernelBDModel(scenes.hdpe_melt(32, 1.0).fluid, n_neighbors=64)
    dynamics = BrownianDynamics(timestep=1 * unit.picosecond, friction=scenes.hdpe_melt(32, 1.0).friction)
    small = 2.1 * model.rc * unit.nanometer
    with pytest.warns(SmallBoxWarning, match=r"2\.10 rc"):
        model.create_simulation(150, dynamics, box_length=small)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SmallBoxWarning)
        model.create_simulation(150, dynamics, box_length=1.01 * SMALLEST_CHECKED_BOX * model.rc * unit.nanometer)
