"""Joint calibration of Cw and the EoS stiffness: the EoS retargeting, the update step
against synthetic responses, and one small real calibration on the numba backend."""

import math

import numpy as np
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel, units
from openmm_kernelbd.workflows.calibration import (
    COMPRESSIBILITY_TOLERANCE, DENSITY_TOLERANCE, MAX_LOG_STEP, MIN_COMPRESSIBILITY_RESPONSE, PRIOR_JACOBIAN, calibrate,
    joint_step, measured_jacobian, retarget_eos,
)
from openmm_kernelbd.eos import Helfand, SanchezLacombe
from openmm_kernelbd.fluid import Fluid
from openmm_kernelbd.workflows.measure import nvt_pressure_slope
from openmm_kernelbd.scenes import hdpe_melt, polymer, water
from openmm_kernelbd.stability import critical_timestep

ATM = units.pressure(1 * u.atmosphere)


def _own_state(fluid, eos):
    """The EoS's own density at 1 atm and total compressibility there, by the Fluid's closed forms."""
    new = Fluid(eos, particle_mass=fluid.particle_mass, temperature=fluid.temperature)
    n = new.equilibrium_number_density(ATM)
    return n, 1.0 / float(new.inverse_compressibility(n))


@pytest.mark.parametrize("scene", [water("W1t"), hdpe_melt(32, 1.0), polymer("PDMS"), polymer("PS")], ids=lambda s: s.name)
def test_retargeted_eos_has_the_asked_density_and_compressibility(scene):
    fluid = scene.fluid
    n0 = fluid.equilibrium_number_density(ATM)
    kappa0 = 1.0 / float(fluid.inverse_compressibility(n0))
    for density_factor, kappa_factor in [(1.0, 1.0), (1.02, 0.6), (0.97, 1.3)]:
        eos = retarget_eos(fluid, density_factor * n0, kappa_factor * kappa0, ATM)
        assert type(eos) is type(fluid.eos)
        n, kappa = _own_state(fluid, eos)
        assert n == pytest.approx(density_factor * n0, rel=1e-10)
        assert kappa == pytest.approx(kappa_factor * kappa0, rel=1e-10)
    if isinstance(fluid.eos, SanchezLacombe):
        assert eos._t_star == fluid.eos._t_star  # T* (the shape) is kept


def test_retargeting_to_the_own_state_gives_back_the_coefficients():
    fluid = hdpe_melt(32, 1.0).fluid
    n0 = fluid.equilibrium_number_density(ATM)
    eos = retarget_eos(fluid, n0, 1.0 / float(fluid.inverse_compressibility(n0)), ATM)
    assert isinstance(eos, Helfand)
    assert eos._rho_r == pytest.approx(fluid.eos._rho_r, rel=1e-12)
    assert eos._kappa_r == pytest.approx(fluid.eos._kappa_r, rel=1e-12)


def test_compressibility_above_the_ideal_gas_is_refused():
    fluid = hdpe_melt(32, 1.0).fluid
    n0 = fluid.equilibrium_number_density(ATM)
    with pytest.raises(ValueError, match="ideal gas"):
        retarget_eos(fluid, n0, 1.01 / (n0 * fluid.kT), ATM)


class _LinearResponse:
    """A synthetic fluid: (ln n_sim, ln kappa_sim) affine in (ln Cw, ln kappa_eos')."""

    def __init__(self, jacobian, offset):
        self.jacobian, self.offset = np.asarray(jacobian, float), np.asarray(offset, float)

    def __call__(self, cw, kappa):
        return np.exp(self.offset + self.jacobian @ np.log([cw, kappa]))


def _iterate(response, n_t, kappa_t, start, steps):
    points = [(*start, *response(*start))]
    for _ in range(steps):
        cw, kappa = joint_step(points, n_t, kappa_t)
        points.append((cw, kappa, *response(cw, kappa)))
    return points


def _residual(point, n_t, kappa_t):
    return max(abs(math.log(point[2] / n_t)), abs(math.log(point[3] / kappa_t)))


def test_step_with_an_exact_prior_lands_on_the_root():
    # The response is the prior itself: one Newton step is exact.
    response = _LinearResponse(PRIOR_JACOBIAN, [math.log(0.93), math.log(1.6)])
    points = _iterate(response, 1.0, 1.0, (1.0, 1.0), 1)
    assert _residual(points[-1], 1.0, 1.0) < 1e-12


def test_broyden_steps_solve_a_coupled_response():
    # Density also answers to the EoS stiffness and kappa to Cw, with slopes unlike the
    # prior's: the measured secants must take over (with the prior alone the
    # residual is 3e-3 after 4 steps and 8e-5 after 8; checked by hand).
    response = _LinearResponse([[-0.8, 0.05], [0.6, 0.55]], [math.log(0.93), math.log(1.6)])
    points = _iterate(response, 1.0, 1.0, (1.0, 1.0), 8)
    assert _residual(points[-1], 1.0, 1.0) < 1e-8
    assert _residual(points[4], 1.0, 1.0) < 1e-3  # within the tolerances in 4 steps


def test_broyden_steps_solve_a_response_linear_in_the_raw_parameters():
    def response(cw, kappa):
        return np.array([1.9 - 0.97 * cw + 0.02 * kappa, 0.7 * kappa + 0.3 * (1.0 - cw) + 0.55])

    points = _iterate(response, 1.0, 1.0, (1.0, 1.0), 6)
    assert abs(points[-1][2] - 1.0) < DENSITY_TOLERANCE / 10
    assert abs(points[-1][3] - 1.0) < COMPRESSIBILITY_TOLERANCE / 10


def test_a_noisy_secant_with_the_wrong_sign_falls_back_to_the_prior():
    # Cw went up and so did the density (noise): the prior step is taken instead.
    points = [(1.0, 1.0, 0.95, 1.5), (1.01, 1.0, 0.96, 1.5)]
    prior_only = joint_step(points[-1:], 1.0, 1.0)
    assert joint_step(points, 1.0, 1.0) == pytest.approx(prior_only, rel=1e-12)


def test_steps_are_capped():
    cw, kappa = joint_step([(1.0, 1.0, 0.5, 10.0)], 1.0, 1.0)
    assert cw == pytest.approx(math.exp(-MAX_LOG_STEP)) and kappa == pytest.approx(math.exp(-MAX_LOG_STEP))


def test_joint_targets_need_the_joint_mode(tmp_path):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=64)
    dynamics = BrownianDynamics(timestep=10 * u.picosecond, friction=scene.friction, pressure=1 * u.atmosphere)
    with pytest.raises(ValueError, match="compressibility=True"):
        calibrate(model, dynamics, 300, 100, tmp_path, target_compressibility=1 / u.gigapascal)


def test_joint_calibration_meets_both_targets(tmp_path):
    # A small stiff melt (kt_rm = 0.1, Nc = 64, N = 300): before, the density is 3 % low
    # and kappa about 2x too large (measured: 0.967, 2.19). After, the stopping rule holds on the calibration's own
    # last measurement, and an independent measurement (other seed) of the returned model
    # agrees with the targets within the tolerances plus 3 of its standard errors.
    scene = hdpe_melt(32, 0.1)
    model = KernelBDModel(scene.fluid, n_neighbors=64)
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction, pressure=1 * u.atmosphere)
    dynamics = BrownianDynamics(timestep=0.3 * critical_timestep(model, probe), friction=scene.friction, pressure=1 * u.atmosphere)
    properties = {"Threads": "1"}
    new_model, new_dynamics, report = calibrate(model, dynamics, 300, STEPS, tmp_path, compressibility=True,
                                                restore_diffusion=False, progress=False, platform_properties=properties)
    first = report.history[0]
    assert abs(first.density.value / report.target_density - 1) > 10 * DENSITY_TOLERANCE
    assert abs(first.compressibility.value / report.target_compressibility - 1) > 5 * COMPRESSIBILITY_TOLERANCE
    # converged: within the tolerances, or within 2 errors of a measurement too coarse for them (then said so)
    assert report.converged, report.lines()
    assert report.resolved or "run more steps" in report.reason
    assert isinstance(new_model.fluid.eos, Helfand) and new_model.rc == model.rc and new_model.cw == report.cw
    assert new_dynamics == dynamics
    check = nvt_pressure_slope(new_model, dynamics, 300, STEPS, seed=101, platform_properties=properties)
    density = check.equilibrium_density.ratio_to(report.target_density)
    kappa = check.equilibrium_compressibility.ratio_to(report.target_compressibility)  # at the root, as the calibration measures it
    assert abs(density.value - 1) <= DENSITY_TOLERANCE + 3 * density.error
    assert abs(kappa.value - 1) <= COMPRESSIBILITY_TOLERANCE + 3 * kappa.error


#: Steps per density of the end-to-end case (about 2.25x that per measurement).
STEPS = 3000


def test_measured_jacobian_recovers_a_linear_response():
    # After steps along two independent directions of an affine response (in logs),
    # the Broyden-updated Jacobian reproduces the response along the last step exactly,
    # and its kappa-kappa element is the measured secant when the step moves kappa only.
    response = _LinearResponse([[-0.9, 0.1], [0.2, 0.05]], [0.0, 0.8])
    points = [(c, k, *response(c, k)) for c, k in [(1.0, 1.0), (1.0, 0.5)]]
    jacobian = measured_jacobian(points)
    assert jacobian[1, 1] == pytest.approx(0.05, rel=1e-10)  # the flat response that stops the iteration
    assert jacobian[1, 1] < MIN_COMPRESSIBILITY_RESPONSE
