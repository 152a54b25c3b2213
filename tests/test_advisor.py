"""The advisor: Pareto front and the cheapest setting that meets a request, on a synthetic chart."""

import filecmp
from pathlib import Path

import openmm.unit as u
import pytest

from openmm_kernelbd.workflows.advisor import DEFAULT_CHART, Request, advise, cost, pareto_front, read_chart, worst_error
from openmm_kernelbd.scenes import hdpe_melt
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd import BrownianDynamics, KernelBDModel, scenes

ROOT = Path(__file__).resolve().parent.parent


def row(nc, dt_fraction, density, kappa, diffusion, cost, err=0.001, integrator="euler", scene="hdpe", kt_r=1 / 32,
        kappa_cal=None, cost_err=None):
    """A chart row; after calibration the density is exact to its error and kappa is as given (default: raw)."""
    return {"scene": scene, "kt_r": kt_r, "nc": nc, "integrator": integrator, "dt_fraction": dt_fraction,
            "density_ratio": density, "density_ratio_err": err, "compressibility_ratio": kappa,
            "compressibility_ratio_err": err, "diffusion_ratio": diffusion, "diffusion_ratio_err": err,
            "cw": density, "density_cal_ratio": 1.0, "density_cal_ratio_err": err,
            "compressibility_cal_ratio": kappa if kappa_cal is None else kappa_cal, "compressibility_cal_ratio_err": err,
            "cost_particles": 2000, "ms_per_step": 2.0, "ms_per_step_err": 0.1,
            "cost": cost, "cost_err": 0.0 if cost_err is None else cost_err,
            "cost_cal": cost / diffusion, "cost_cal_err": 0.0 if cost_err is None else cost_err / diffusion}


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
    assert [worst_error(r).value for r in CHART[:4]] == pytest.approx([0.30, 0.12, 0.04, 0.03])
    assert all(r in front for r in CHART[:4])  # each dearer one is more accurate
    assert dominated not in front
    assert CHART[4] in front  # alone in its scene, although worse than all the others


def test_a_point_is_dominated_only_beyond_the_errors():
    best = row(128, 0.3, 0.975, 1.10, 0.97, 1.0, err=0.01, cost_err=0.05)
    # Worse in kappa by 0.01 and dearer by 0.05: both within the combined errors (0.014, 0.07).
    close = row(128, 0.1, 0.975, 1.11, 0.97, 1.05, err=0.01, cost_err=0.05)
    # Worse by 0.05 and dearer by 1.0: beyond the errors on both axes.
    far = row(64, 0.1, 0.975, 1.15, 0.97, 2.0, err=0.01, cost_err=0.05)
    front = pareto_front([best, close, far])
    assert best in front and close in front and far not in front
    # An error bar on one axis alone keeps a point on the front.
    noisy_cost = row(64, 0.1, 0.975, 1.15, 0.97, 2.0, err=0.01, cost_err=2.0)
    assert noisy_cost in pareto_front([best, noisy_cost])


def test_calibrated_accuracy_is_what_remains_after_cw_and_c_zeta():
    # Raw: density 4 % off; after calibration only kappa (not calibratable) is left.
    r = row(128, 0.3, 0.96, 1.08, 0.95, 1.0, kappa_cal=1.06)
    assert worst_error(r).value == pytest.approx(0.08)
    assert worst_error(r, calibrated=True).value == pytest.approx(0.06)
    assert cost(r, calibrated=True).value == pytest.approx(1.0 / 0.95)  # the step is C_zeta dt


def test_bad_tolerance_raises():
    with pytest.raises(ValueError, match="tolerance must be positive"):
        Request(density=0.0)


def test_packaged_chart_is_the_committed_measurement():
    assert filecmp.cmp(DEFAULT_CHART, ROOT / "docs" / "accuracy_speed" / "chart.csv", shallow=False)
    rows = read_chart()
    assert {r["integrator"] for r in rows} == {"euler", "leimkuhler-matthews"}
    assert all(r["compressibility_ratio_err"] > 0 and r["cost_err"] > 0 for r in rows)  # errors on both axes


def test_advise_command_takes_a_paper_system_or_an_eos(capsys):
    from openmm_kernelbd.cli import main

    loose = ["--compressibility-tol", "0.5", "--density-tol", "0.05", "--diffusion-tol", "0.1"]
    assert main(["advise", "--scene", "W1t", *loose]) == 0
    by_name = capsys.readouterr().out
    assert by_name.startswith("W1t: kt_r = 0.06405")
    # The same water as a Helfand EoS on the command line (W1t's Table 2 row: rho_r 1066.05 kg/m^3,
    # kappa_r 0.470 1/GPa, 18.01528 g/mol, 277 K, friction 3.0328e-12 kg/s) gets the same advice.
    rho_r, kappa_r = (str(scenes.TABLE_2["W1t"][k]) for k in ("rho_r", "kappa_r"))
    assert main(["advise", "--helfand", rho_r, kappa_r, "--mass", "18.01528", "--temperature", "277",
                 "--friction", "3.0328e-12", *loose]) == 0
    by_eos = capsys.readouterr().out
    assert by_eos.split("\n", 1)[1].split("dt =")[0] == by_name.split("\n", 1)[1].split("dt =")[0]
    assert main(["advise", "--helfand", rho_r, kappa_r, "--mass", "18.01528"]) == 2
    assert "--temperature" in capsys.readouterr().err


def test_the_time_step_includes_the_models_terms():
    """Slip-springs (and chain springs) stiffen the model: the advised dt is the same fraction of the smaller dt_crit."""
    from openmm_kernelbd import SlipSprings

    scene = hdpe_melt(32, 1.0)
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=scene.friction)
    b = 2.0 * u.nanometer
    plain = advise(scene.fluid, scene.friction, Request(compressibility=0.35), CHART)
    springs = advise(scene.fluid, scene.friction, Request(compressibility=0.35), CHART, terms=(SlipSprings(),), bond_length=b)
    assert (springs.n_neighbors, springs.dt_fraction) == (plain.n_neighbors, plain.dt_fraction)  # the same chart row
    model = KernelBDModel(scene.fluid, n_neighbors=plain.n_neighbors, slip_springs=SlipSprings())
    expected = plain.dt_fraction * critical_timestep(model, probe, bond_length=b)
    assert springs.timestep.value_in_unit(u.picosecond) == pytest.approx(expected.value_in_unit(u.picosecond), rel=1e-12)
    # resolved: the terms lower the step by far more than the comparison's tolerance
    assert springs.timestep < 0.9 * plain.timestep
    assert any("slip-springs" in line and "plain melt" in line for line in springs.lines())


def test_a_term_without_a_stiffness_bound_is_refused_by_name():
    from openmm_kernelbd.terms import Term, TermNotSupported

    class Unbounded(Term):
        name = "unbounded test term"

    scene = hdpe_melt(32, 1.0)
    with pytest.raises(TermNotSupported, match="advise cannot honour the model's unbounded test term"):
        advise(scene.fluid, scene.friction, Request(compressibility=0.35), CHART, terms=(Unbounded(),))


def test_the_timestep_bias_note_compares_the_fluid_with_the_chart_scene():
    """The note's numbers are sampling_bias of the fluid at the advised dt and of the chart scene at its measured dt."""
    import re

    from openmm_kernelbd.scenes import scene
    from openmm_kernelbd.stability.bias import sampling_bias
    from openmm_kernelbd.workflows.advisor import read_chart, timestep_bias_note

    row = next(r for r in read_chart() if r["integrator"] == "euler" and r["nc"] == 64 and r["dt_fraction"] >= 0.3)
    hdpe = scene(row["scene"])

    def numbers(line):
        return [float(x) for x in re.findall(r"([+-][0-9.e+-]+) %", line)]

    same = numbers(timestep_bias_note(hdpe.fluid, hdpe.friction, row, row["dt_ps"] * u.picosecond)[0])
    assert same[:2] == same[2:]  # the chart scene at its own step: the same prediction on both sides
    water = scene("W100t")
    dt = 0.5 * row["dt_ps"] * u.picosecond
    line = timestep_bias_note(water.fluid, water.friction, row, dt)[0]
    direct = sampling_bias(KernelBDModel(water.fluid, n_neighbors=row["nc"]),
                           BrownianDynamics(timestep=dt, friction=water.friction, integrator=row["integrator"]), int(row["particles"]))
    assert numbers(line)[:2] == pytest.approx([100 * direct.energy_error, 100 * direct.variance_error], rel=2e-3)
    assert ("larger here" in line) == (abs(numbers(line)[1]) > abs(numbers(line)[3]))
