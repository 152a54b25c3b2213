"""The compiled EoS step (forces/eos_loop.py) against the EoS's own numpy methods.

The loop repeats the numpy methods' operations in their order, so f' is expected to the
last bit where both use the same functions (Helfand's arithmetic) and to a few roundings
where a libm function may differ (Sanchez-Lacombe's log1p). The energy is a sum in another
order: a sequential float64 sum of N terms is within (N - 1) u sum |terms| of the exact
sum, and numpy's pairwise sum is inside that bound too, so they differ by at most twice it.
"""

import numpy as np
import openmm.unit as u
import pytest

from openmm_kernelbd import Fluid
from openmm_kernelbd.eos import Helfand
from openmm_kernelbd.forces.eos_loop import eos_step
from openmm_kernelbd.forces.numba_eos import KernelDensityComputation
from test_force import build, configuration

U = np.finfo(float).eps / 2


def numpy_step(fluid, nsum, self_value, cw):
    """What numba_eos computed before the loop: the Fluid's f_ex and p_ex on n."""
    n = (nsum + self_value) * cw
    return float(fluid.f_ex(n).sum()), cw * fluid.p_ex(n) / (n * n)


def kernel_sums(model, low, high, count=5000, seed=3):
    """Kernel sums whose densities n = Cw (nsum + w(0)) span low .. high x the reference density."""
    n = model.fluid.reference_number_density * np.random.default_rng(seed).uniform(low, high, count)
    return n / model.cw - model.kernel.self_value(model.rc)


@pytest.mark.parametrize("kind,ulps", [("helfand", 0), ("sanchez-lacombe", 4)])
def test_the_loop_gives_the_numpy_methods_energy_and_fprime(kind, ulps):
    model, _ = build(kind, 64, 0.97)
    eos = model.fluid.eos
    # densities from 0.3 x the reference to twice it, or to 0.999 rho* for Sanchez-Lacombe
    low, high = 0.3, min(2.0, 0.999 * eos.max_density / eos.reference_density(model.fluid.kelvin))
    step = eos_step(model.fluid)
    assert step is not None
    self_value = model.kernel.self_value(model.rc)
    nsum = kernel_sums(model, low, high)
    energy, fprime = step(nsum.copy(), self_value, model.cw)
    ref_energy, ref_fprime = numpy_step(model.fluid, nsum, self_value, model.cw)
    n = (nsum + self_value) * model.cw
    terms = np.abs(model.fluid.f_ex(n))
    assert abs(energy - ref_energy) <= 2 * (len(n) - 1) * U * terms.sum()
    # ulps roundings of f' (0: the same bits); Sanchez-Lacombe's f' changes sign at its
    # reference density, so its roundings are counted on the size of its largest term
    scale = np.abs(ref_fprime) if ulps == 0 else np.abs(model.cw * model.fluid.eos._p_star / (n * n))
    assert np.all(np.abs(fprime - ref_fprime) <= 2 * ulps * U * scale)


def test_sanchez_lacombe_at_rho_star_is_refused_as_by_numpy():
    model, _ = build("sanchez-lacombe", 64, 1.0)
    step = eos_step(model.fluid)
    self_value = model.kernel.self_value(model.rc)
    rho_star_n = model.fluid.eos._rho_star / model.fluid.mass
    nsum = kernel_sums(model, 0.5, 0.9, count=100)
    nsum[57] = rho_star_n / model.cw - self_value  # exactly at rho*
    with pytest.raises(ValueError, match="SanchezLacombe"):
        step(nsum, self_value, model.cw)
    with pytest.raises(ValueError):
        numpy_step(model.fluid, nsum, self_value, model.cw)


class ShiftedHelfand(Helfand):
    """A user's EoS: Helfand's plus a constant per mass, so f_ex and the energy change but not P_ex."""

    def free_energy_per_mass(self, rho, temperature):
        return super().free_energy_per_mass(rho, temperature) + 0.25


def test_any_other_eos_runs_through_its_own_numpy_methods():
    model, _ = build("helfand", 64, 1.0)
    eos = model.fluid.eos
    fluid = Fluid(ShiftedHelfand(density=eos.density, compressibility=eos.compressibility), 32 * 14.02658 * u.dalton, 450 * u.kelvin)
    assert eos_step(fluid) is None  # a subclass may override any method: no compiled loop
    positions, box = configuration(model, 400, 1.0, seed=5)
    shifted = KernelDensityComputation(fluid, model.kernel, model.rc, threads=1)
    plain = KernelDensityComputation(Fluid(eos, 32 * 14.02658 * u.dalton, 450 * u.kelvin), model.kernel, model.rc, threads=1)
    energy, forces = shifted.energy_and_forces(positions, [box] * 3, 1.0)
    plain_energy, plain_forces = plain.energy_and_forces(positions, [box] * 3, 1.0)
    assert energy - plain_energy == pytest.approx(400 * fluid.mass * 0.25, rel=1e-9)
    np.testing.assert_array_equal(forces, plain_forces)
