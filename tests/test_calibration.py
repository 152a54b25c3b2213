"""Calibration of Cw and C_zeta: the iteration rule and one real, small calibration."""

import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.analysis import Estimate
from openmm_kernelbd.workflows.calibration import _next_cw, calibrate, replace_dynamics
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep


def test_first_step_is_the_mean_field_fixed_point():
    # Eq 28: Cw_new = Cw n_sim(Cw)/n_eos.
    assert _next_cw(1.0, 0.97, None, 1.0) == pytest.approx(0.97)


def test_secant_solves_a_linear_response_in_one_step():
    def n_sim(cw):  # any decreasing straight line
        return 2.0 - 1.03 * cw

    n_eos = 1.0
    cw0, cw1 = 1.0, 0.9
    cw2 = _next_cw(cw1, n_sim(cw1), (cw0, Estimate(n_sim(cw0), 0.0)), n_eos)
    assert n_sim(cw2) == pytest.approx(n_eos, rel=1e-12)


def test_noisy_wrong_sign_slope_falls_back_to_mean_field():
    # Density went up with Cw (0.97 -> 1.0 gave 0.99 -> 1.0): noise, not physics.
    assert _next_cw(0.97, 0.99, (1.0, Estimate(1.0, 0.01)), 1.0) == pytest.approx(0.97 * 0.99)


def test_diffusion_restoration_keeps_dt_over_zeta():
    scene = hdpe_melt(32, 1.0)
    dynamics = BrownianDynamics(timestep=10 * u.picosecond, friction=scene.friction, pressure=1 * u.atmosphere)
    scaled = replace_dynamics(dynamics, 0.95)
    assert scaled.dt / scaled.zeta == pytest.approx(dynamics.dt / dynamics.zeta, rel=1e-14)
    assert scaled.zeta == pytest.approx(0.95 * dynamics.zeta, rel=1e-14)
    assert scaled.pressure == dynamics.pressure


def test_nvt_dynamics_are_refused(tmp_path):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=64)
    dynamics = BrownianDynamics(timestep=10 * u.picosecond, friction=scene.friction)
    with pytest.raises(ValueError, match="give the dynamics a pressure"):
        calibrate(model, dynamics, 300, 100, tmp_path)


def test_calibration_makes_density_and_diffusion_exact(tmp_path):
    # A small HDPE melt (N = 400, Nc = 64): the uncalibrated density is several
    # percent low; after calibration it must sit on the EoS within the stopping
    # rule (2 standard errors), and the restored diffusion on Einstein's within
    # 3 standard errors.
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=64)
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(
        timestep=0.1 * critical_timestep(model, probe), friction=scene.friction,
        pressure=1 * u.atmosphere, barostat_interval=10,
    )
    calibrated_model, calibrated_dynamics, report = calibrate(
        model, dynamics, 400, 2500, tmp_path, progress=False, frame_interval=50, max_iterations=4
    )
    before = report.before.density_ratio
    assert before.value < 1 - 5 * before.error  # the bias that calibration removes
    # The confirming run (the C_zeta stage, steps the stopping rule never read) measures
    # the density again; the last Cw run's ratio meets the stopping rule by construction.
    confirmed = report.after.density_ratio
    assert abs(confirmed.value - 1) <= 3 * confirmed.error
    assert calibrated_model.cw == report.cw < 1
    assert calibrated_model.rc == model.rc
    restored = report.after.diffusion.ratio_to(report.d_target)
    assert abs(restored.value - 1) <= 3 * restored.error
    assert calibrated_dynamics.dt / calibrated_dynamics.zeta == pytest.approx(dynamics.dt / dynamics.zeta)
    assert any("Cw =" in line for line in report.lines())
