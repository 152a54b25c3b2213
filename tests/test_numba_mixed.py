"""The mixed-precision backend (forces/numba_mixed.py) against the double-precision one, at the bound of docs/precision.md.

The bound is evaluated per particle from the configuration in numpy (pairs from a
k-d tree, the kernel's polynomials from ``kernels.LUCY``), not from the code under
test. A structural mistake moves a density by a whole pair's w, far above it:
checked by hand to fail on a mask that counts a particle with itself (``pk >= ki``),
on a left-boundary key that lets the own row's pairs through (counted twice), and on
a virial that leaves out the box shift of the pairs met through the x boundary.
"""

import math

import numba
import numpy as np
import openmm
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel, StressReporter
from openmm_kernelbd.density import periodic_pairs
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from openmm_kernelbd.forces.numba_mixed import MIN_CELLS, PAD, MixedPrecisionComputation
from openmm_kernelbd.kernels import PolynomialKernel
from openmm_kernelbd.pressure import pressure_tensor
from openmm_kernelbd.running.stress import read_stress
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.terms import build_of

U = 2.0**-24  # float32 rounding


def melt(nc=32):
    return KernelBDModel(hdpe_melt(32, 1.0).fluid, n_neighbors=nc)


def configuration(model, cells, seed, clustered=False):
    """Uniform positions in a box of ``cells`` cells of edge 0.51 rc per axis, at the model's density;
    ``clustered``: a quarter packed into a corner and five particles at one point, the rest spread."""
    rc = model.rc
    box = np.array(cells) * 0.51 * rc
    n = int(np.prod(box) * model.fluid.reference_number_density)  # nm^-3
    positions = np.random.default_rng(seed).uniform(0.0, 1.0, (n, 3)) * box
    if clustered:
        positions[: n // 4] *= 0.3
        positions[n // 4 : n // 4 + 5] = positions[0]
    return positions, box


def bounds(model, positions, box, fprime, fprime_slope):
    """Per-particle bounds on |delta n|, |delta F| and the bound on max |delta W_ab| (docs/precision.md)."""
    kernel, rc, cw = model.kernel, model.rc, model.cw
    n = len(positions)
    i, j, d, r = periodic_pairs(positions, box, rc)
    a = np.array([kernel.normalization * c / rc ** (3 + m) for m, c in enumerate(kernel.coefficients)])
    w = np.polynomial.Polynomial(a)
    g = np.polynomial.Polynomial([(m + 2) * a[m + 2] for m in range(len(a) - 2)])  # w'/r, Lucy: no 1/r term
    abs_w = np.polynomial.Polynomial(np.abs(a))
    abs_g = np.polynomial.Polynomial(np.abs(g.coef))
    x_extent = box[0] + 2 * rc
    D = U * (2 * x_extent + 13 * rc)
    edges = box / np.floor(2 * box / rc)
    cell = np.floor(np.mod(positions, box) / edges).astype(int)
    c_max = np.unique(cell, axis=0, return_counts=True)[1].max()
    sums = 5 * 13 * c_max + 2 * (PAD - 1) + 1 + 5 * c_max  # K + M; K counts the padding's zeros in a particle's two loops
    dr = D + 2.5 * U * r

    def per_particle(values):
        return np.bincount(i, values, n) + np.bincount(j, values, n)

    pair_dn = np.abs(w.deriv()(r)) * dr + 9 * U * abs_w(r)
    dn = cw * (per_particle(pair_dn) + sums * U * per_particle(w(r)))
    dfp = np.abs(fprime_slope) * dn + U * np.abs(fprime)
    fsum = np.abs(fprime[i] + fprime[j])
    s = fsum * np.abs(g(r))
    pair_df = s * D + fsum * (9 * U * abs_g(r) + np.abs(g.deriv()(r)) * dr) * r + 5 * U * s * r + (dfp[i] + dfp[j]) * np.abs(g(r)) * r
    df = per_particle(pair_df) + sums * U * per_particle(s * r)
    dw = np.sum(rc * pair_df + D * s * r) + 2 * (x_extent + 4 * rc) * sums * U * np.sum(s * r)  # each pair in two slots
    return dn, df, dw


def fprime_and_slope(model, density):
    """f' = Cw df/dn at each density (as the force uses it) and d f'/dn by a central difference."""

    def fprime(n):
        return model.cw * model.fluid.p_ex(n) / n**2

    h = 1e-5 * density
    return fprime(density), (fprime(density + h) - fprime(density - h)) / (2 * h)


def compare(model, positions, box, threads=1):
    double = KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=threads)
    mixed = MixedPrecisionComputation(model.fluid, model.kernel, model.rc, threads=threads)
    n0, n1 = (c.kernel_density(positions, box, model.cw) for c in (double, mixed))
    (e0, f0), (e1, f1) = (c.energy_and_forces(positions, box, model.cw) for c in (double, mixed))
    fp, slope = fprime_and_slope(model, n0)
    dn, df, dw = bounds(model, np.mod(positions, box), box, fp, slope)
    assert np.all(np.abs(n1 - n0) <= dn)
    assert np.all(np.linalg.norm(f1 - f0, axis=1) <= df)
    assert np.max(np.abs(mixed.last_virial - double.last_virial)) <= dw
    # E = sum f_ex(n): to first order sum |df/dn| |delta n|, df/dn = f'/Cw
    assert abs(e1 - e0) <= np.sum(np.abs(fp / model.cw) * dn)
    return (n0, n1, dn), (f0, f1, df)


@pytest.mark.parametrize(
    "cells, clustered, seed",
    [((8, 8, 8), False, 1), ((5, 6, 7), True, 2), ((12, 7, 5), True, 3), ((5, 5, 5), False, 4)],
)
def test_density_forces_virial_and_energy_within_the_bound(cells, clustered, seed):
    model = melt()
    positions, box = configuration(model, cells, seed, clustered)
    # unwrapped input, several boxes away: the backend wraps
    (n0, n1, dn), _ = compare(model, positions + np.array([3.0, -2.0, 7.0]) * box, box)
    # and the bound is not vacuous: a whole pair at half the range is far above it
    assert model.kernel.value(0.5 * model.rc, model.rc) * model.cw > 10 * dn.max()
    assert np.max(np.abs(n1 - n0)) > 0  # float32 really is used


def test_a_box_under_five_cells_per_axis_is_computed_in_double():
    model = melt()
    positions, box = configuration(model, (4, 8, 8), 5)
    assert int(2 * box[0] / model.rc) < MIN_CELLS
    double = KernelDensityComputation(model.fluid, model.kernel, model.rc, threads=1)
    mixed = MixedPrecisionComputation(model.fluid, model.kernel, model.rc, threads=1)
    (e0, f0), (e1, f1) = (c.energy_and_forces(positions, box, model.cw) for c in (double, mixed))
    assert e1 == e0
    np.testing.assert_array_equal(f1, f0)
    np.testing.assert_array_equal(mixed.last_virial, double.last_virial)
    # and the next call, in a box large enough, goes back to float32
    positions, box = configuration(model, (6, 6, 6), 6)
    assert mixed.energy_and_forces(positions, box, model.cw)[0] != double.energy_and_forces(positions, box, model.cw)[0]


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs NUMBA_NUM_THREADS >= 2")
def test_the_result_does_not_depend_on_the_thread_count():
    model = melt()
    positions, box = configuration(model, (8, 9, 10), 7, clustered=True)
    one, two = (MixedPrecisionComputation(model.fluid, model.kernel, model.rc, threads=t) for t in (1, 2))
    (e1, f1), (e2, f2) = (c.energy_and_forces(positions, box, model.cw) for c in (one, two))
    assert e1 == e2
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(one.last_virial, two.last_virial)


def test_nan_positions_give_nan_and_a_kernel_other_than_lucys_is_refused():
    model = melt()
    positions, box = configuration(model, (6, 6, 6), 8)
    positions[3, 1] = math.nan
    energy, forces = MixedPrecisionComputation(model.fluid, model.kernel, model.rc, threads=1).energy_and_forces(positions, box, model.cw)
    assert math.isnan(energy) and np.isnan(forces).all()
    cone = PolynomialKernel("cone", (1.0, -1.0))  # w linear in r: w'/r has a 1/r term
    with pytest.raises(ValueError, match="'cone'.*'numba' backend"):
        MixedPrecisionComputation(model.fluid, cone, model.rc)
    # a smooth kernel without a linear term: the backend still computes Lucy's alone (its coefficients are compiled in)
    quartic = PolynomialKernel("quartic", (1.0, 0.0, -2.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="'quartic'.*not Lucy's.*'numba' backend"):
        MixedPrecisionComputation(model.fluid, quartic, model.rc)


def test_the_backend_in_an_openmm_system_on_the_reference_platform():
    model = melt()
    positions, box = configuration(model, (7, 7, 7), 9)
    energies, forces = {}, {}
    for backend in ("numba", "numba-mixed"):
        system = model.create_system(len(positions), box[0] * u.nanometer, backend=backend, threads=1)
        context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName("Reference"))
        context.setPositions(positions * u.nanometer)
        state = context.getState(getEnergy=True, getForces=True)
        energies[backend] = state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole)
        forces[backend] = state.getForces(asNumpy=True).value_in_unit(u.kilojoule_per_mole / u.nanometer)
    density = KernelDensityComputation(model.fluid, model.kernel, model.rc).kernel_density(positions, box, model.cw)
    fp, slope = fprime_and_slope(model, density)
    dn, df, _ = bounds(model, positions, box, fp, slope)
    assert abs(energies["numba-mixed"] - energies["numba"]) <= np.sum(np.abs(fp / model.cw) * dn)
    assert np.all(np.linalg.norm(forces["numba-mixed"] - forces["numba"], axis=1) <= df)
    assert energies["numba-mixed"] != energies["numba"]


def test_a_run_with_the_stress_reporter_takes_the_fast_route(tmp_path):
    """A short CPU-platform run: the reporter reads the backend's own virial, within the bound of the numpy tensor."""
    scene = hdpe_melt()
    model = KernelBDModel(scene.fluid, n_neighbors=32)
    dynamics = BrownianDynamics(timestep=5 * u.picosecond, friction=scene.friction)
    simulation = model.create_simulation(400, dynamics, backend="numba-mixed", platform="CPU",
                                         platform_properties={"Threads": "1"}, seed=2)  # fmt: skip
    positions = {}

    class Keep:
        def describeNextReport(self, simulation):
            return {"steps": 1, "periodic": False, "include": ["positions"]}

        def report(self, simulation, state):
            positions[state.getStepCount()] = state.getPositions(asNumpy=True).value_in_unit(u.nanometer).copy()

    stress = StressReporter(tmp_path / "s.csv", 4)
    simulation.reporters[:] = [Keep(), stress]
    simulation.step(8)
    stress.close()
    assert stress.route == "numba" and stress.reason is None
    steps, _, rows = read_stress(tmp_path / "s.csv")[:3]
    box = np.diag(simulation.context.getState().getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer))
    volume = np.prod(box)
    for step, row in zip(steps, rows):
        reference = pressure_tensor(build_of(simulation), positions[step], box, model.cw)[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
        density = KernelDensityComputation(model.fluid, model.kernel, model.rc).kernel_density(positions[step], box, model.cw)
        fp, slope = fprime_and_slope(model, density)
        dw = bounds(model, np.mod(positions[step], box), box, fp, slope)[2]
        assert np.max(np.abs(row - reference)) <= dw / volume + 1e-9 * np.max(np.abs(reference))
