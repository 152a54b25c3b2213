"""The advisor: Pareto front and the cheapest setting that meets a request, on a synthetic chart."""

import filecmp
from pathlib import Path

import openmm.unit as u
import pytest

from openmm_kernelbd.advisor import DEFAULT_CHART, Request, advise, pareto_front, read_chart, worst_error
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd import BrownianDynamics, KernelBDModel

ROOT = Path(__file__).resolve().parent.parent


def row(nc, dt_fraction, density, kappa, diffusion, cost, err=0.001, integrator="euler", scene="hdpe", kt_r=1 / 32):
    return {"scene": scene, "kt_r": kt_r, "nc": nc, "integrator": integrator, "dt_fraction": dt_fraction,
            "density_ratio": density, "density_ratio_err": err, "compressibility_ratio": kappa,
            "compressibility_ratio_err": err, "diffusion_ratio": diffusion, "diffusion_ratio_err": err, "cost": cost}


# A chart shaped like the measured one: longer kernels are more accurate and dearer.
CHART = [
    row(64, 0.3, 0.96, 1.30, 0.95, 1.0),
    row(128, 0.3, 0.975, 1.12, 0.97, 2.0),
    row(256, 0.3, 0.988, 1.04, 0.985, 4.0),
    row(256, 0.1, 0.989, 1.03, 0.99, 12.0),
    row(64, 0.3, 0.90, 2.00, 0.90, 0.5, scene="soft", kt_r=1.0),
]


def test_looser_request_gets_a_shorter_kernel():
    fluid, friction = hdpe_melt(32, 1.0).fluid, hdpe_melt(32, 1.0).friction
    tight = advise(fluid, friction, Request(compressibility=0.05), CHART)
    loose = advise(fluid, friction, Request(compressibility=0.35), CHART)
    assert tight.n_neighbors == 256 and tight.dt_fraction == 0.3  # the cheaper of the two Nc = 256 rows
    assert loose.n_neighbors == 64


def test_calibration_flags_and_refusal():
    scene = hdpe_melt(32, 1.0)
    advice = advise(scene.fluid, scene.friction, Request(compressibility=0.35), CHART)
    assert advice.needs_cw and advice.needs_c_zeta  # 4 % and 5 % off, fixable
    with pytest.raises(ValueError, match="no measured setting"):
        advise(scene.fluid, scene.friction, Request(compressibility=0.35, calibrate=False), CHART)
    with pytest.raises(ValueError, match="no measured setting"):
        advise(scene.fluid, scene.friction, Request(compressibility=0.01), CHART)


def test_time_step_is_the_fraction_of_the_fluids_own_prediction():
    scene = hdpe_melt(128, 1.0)  # kt_r = 1/128: still nearest to the hdpe scene of the chart
    advice = advise(scene.fluid, scene.friction, Request(compressibility=0.35), CHART)
    model = KernelBDModel(scene.fluid, n_neighbors=64)
    expected = 0.3 * critical_timestep(model, BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction))
    assert advice.timestep.value_in_unit(u.picosecond) == pytest.approx(expected.value_in_unit(u.picosecond), rel=1e-12)
    assert advice.chart_row["scene"] == "hdpe"
    assert any("calibration needed" in line for line in advice.lines())


def test_pareto_front_is_computed_per_scene():
    dominated = row(128, 0.1, 0.97, 1.20, 0.96, 3.0)  # dearer and worse than the Nc = 128, dt 0.3 row
    front = pareto_front(CHART + [dominated])
    assert [worst_error(r) for r in CHART[:4]] == pytest.approx([0.30, 0.12, 0.04, 0.03])
    assert all(r in front for r in CHART[:4])  # each dearer one is more accurate
    assert dominated not in front
    assert CHART[4] in front  # alone in its scene, although worse than all the others


def test_bad_tolerance_raises():
    with pytest.raises(ValueError, match="tolerance must be positive"):
        Request(density=0.0)


def test_packaged_chart_is_the_committed_measurement():
    assert filecmp.cmp(DEFAULT_CHART, ROOT / "docs" / "accuracy_speed" / "chart.csv", shallow=False)
    rows = read_chart()
    assert {r["integrator"] for r in rows} == {"euler", "leimkuhler-matthews"}
