"""Each example's --quick mode runs and writes what it promises."""

import csv
import math

import numpy as np
import pytest
from scripts import load_script



def load(name):
    return load_script("examples", name)


def test_hdpe_measurements_quick(tmp_path):
    load("hdpe_measurements").main(["--quick", "--no-progress", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert len(rows) == 1
    row = {key: float(value) for key, value in rows[0].items()}
    # What the plain kernel (Cw = 1) does to the Table 1 melt at Nc = 64 (docs/hdpe): the self
    # term makes the density low (0.93-0.94 in the full runs) and the fluid softer than its EoS
    # (kappa 2.06x); diffusion stays Einstein's (0.96-0.98). A dropped self term, a kappa or a
    # diffusion off by a unit factor, fail these (each 3 standard errors of the quick run).
    assert row["density_ratio"] < 1 - 3 * row["density_ratio_err"]
    assert row["kappa_slope_ratio"] > 1 + 3 * row["kappa_slope_ratio_err"]
    assert abs(row["diffusion_ratio"] - 1) < 3 * row["diffusion_ratio_err"]
    assert math.isfinite(row["kappa_fluct_ratio"]) and row["kappa_fluct_ratio_err"] > 0  # 40 % error at --quick
    assert (tmp_path / "ratios.png").stat().st_size > 0
    assert "| 64 |" in (tmp_path / "results.md").read_text()


def test_water_table2_quick(tmp_path):
    load("water_table2").main(["--quick", "--no-progress", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "table2.csv")))
    assert [r["system"] for r in rows] == ["W1t"]
    # The Nm-corrected EoS hits the experimental state exactly (eqs 44-46).
    assert float(rows[0]["rho_eos"]) == pytest.approx(1000.0, abs=0.05)
    # Calibration's contract, measured: with Cw = 1 the quick run resolves the self term's
    # density deficit, and after calibration the density is the EoS's within 4 errors (each
    # doubled: the quick run's blocks are short and it warns its errors are underestimated).
    # A calibration that leaves Cw at 1 fails the second assertion.
    row = {key: float(value) for key, value in rows[0].items() if key != "system"}
    assert abs(row["rho_sim_before"] - row["rho_eos"]) > 4 * 2 * row["rho_sim_before_err"]
    assert abs(row["rho_sim_after"] - row["rho_eos"]) < 4 * 2 * row["rho_sim_after_err"]
    assert row["cw"] < 1 and row["c_zeta"] > 0
    assert (tmp_path / "figure7.png").stat().st_size > 0


def test_polymers_table3_quick(tmp_path):
    load("polymers_table3").main(["--quick", "--no-progress", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "table3.csv")))
    assert [r["polymer"] for r in rows] == ["PDMS"]
    assert float(rows[0]["rho_eos"]) == pytest.approx(943.8, abs=0.05)  # Table 3
    assert (tmp_path / "figure9.png").stat().st_size > 0


def test_water_pressure_density_quick(tmp_path):
    load("water_pressure_density").main(["--quick", "--no-progress", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "figure8.csv")))
    assert len(rows) == 4  # two densities, Cw = 1 and the one-shot Cw
    pressures = [float(r["pressure_bar"]) for r in rows[:2]]
    assert pressures[1] > pressures[0]  # denser is stiffer
    assert (tmp_path / "figure8.png").stat().st_size > 0


def test_critical_timestep_quick(tmp_path):
    load("critical_timestep").main(["--quick", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "critical_timestep.csv")))
    assert len(rows) == 1
    stable, unstable = float(rows[0]["stable_over_estimate"]), float(rows[0]["unstable_over_estimate"])
    # The bracket's width is the bisection's; where it lies is the measurement: for this stiff
    # fluid (kt_r = 1/32) the onset is at 1.03-1.14 x the estimate in the full runs
    # (docs/critical_timestep). A wrong estimate or a deaf guard moves it out of 0.9-1.2.
    assert 0.9 <= stable and unstable <= 1.2
    # The long reference runs: below the onset the stiff modes are less structured than an
    # ideal gas (S < 1), past it more (``onset``).
    assert float(rows[0]["reference_below_S"]) < 1 < float(rows[0]["reference_above_S"])
    # the reference runs are made at unstable/1.1 and stable/0.8
    assert float(rows[0]["reference_below_fraction"]) == pytest.approx(unstable / 1.1)
    assert float(rows[0]["reference_above_fraction"]) == pytest.approx(stable / 0.8)
    # The scan file lets a stopped run resume: one finished point recorded.
    assert len((tmp_path / "scan.jsonl").read_text().splitlines()) == 1


def test_euler_bias_quick(tmp_path):
    load("euler_bias").main(["--quick", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "bias.csv")))
    assert [float(r["fraction"]) for r in rows] == [0.2, 0.8]
    for r in rows:  # the prediction at dt exceeds its dt -> 0 limit (Euler inflates the modes)
        assert float(r["predicted_energy_kT"]) > float(r["predicted_energy_exact_kT"]) > 0
        assert float(r["energy_err"]) > 0
    assert "| 0.8 |" in (tmp_path / "bias.md").read_text()


def test_accuracy_speed_quick(tmp_path):
    load("accuracy_speed").main(["--quick", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "chart.csv")))
    assert {r["integrator"] for r in rows} == {"euler", "leimkuhler-matthews"}
    for r in rows:  # errors on both axes, raw and calibrated
        for key in ("density_ratio", "compressibility_ratio", "compressibility_cal_ratio", "density_cal_ratio", "ms_per_step", "cost"):
            assert math.isfinite(float(r[key])) and float(r[key + "_err"]) > 0
        # The one-shot Cw (eq 38) removes most of the self term's density deficit: the calibrated
        # density is closer to the EoS than the raw one by more than both errors (3 each).
        raw, cal = float(r["density_ratio"]), float(r["density_cal_ratio"])
        assert abs(cal - 1) + 3 * float(r["density_cal_ratio_err"]) < abs(raw - 1) - 3 * float(r["density_ratio_err"])
    assert (tmp_path / "accuracy_speed.png").stat().st_size > 0
    text = (tmp_path / "chart.md").read_text()
    assert "R" in text.split("| front |")[1]  # at least one point on the raw Pareto front


def test_chain_melt_quick(tmp_path):
    import json

    load("chain_melt").main(["--quick", "--no-progress", "--out", str(tmp_path)])
    results = json.loads((tmp_path / "results.json").read_text())
    for key in ("ree2_ratio", "rg2_ratio", "d_cm_ratio", "density_melt_ratio", "kappa_melt_ratio"):
        value, error = results[key]
        assert math.isfinite(value) and error > 0, key
    # The springs: <r^2> of a bond is b^2 up to the kernel's 3 % stretch (docs/chains/results.md);
    # a spring constant other than 3 kT/b^2 fails this (4 errors of the quick run).
    bond2, bond2_err = results["bond2_ratio"]
    assert abs(bond2 - 1.03) < 4 * bond2_err
    # Chains pack the melt denser than the unbonded fluid (5.3 % in the full run).
    ratio, ratio_err = results["density_melt_over_fluid"]
    assert ratio > 1 + 4 * ratio_err
    assert len(results["tau_ratio"]) == 5 and all(e > 0 for _, e in results["tau_ratio"])
    assert (tmp_path / "rouse.png").stat().st_size > 0
    assert (tmp_path / "run" / "melt" / "topology.pdb").exists()
    assert "| 1 | 64 |" in (tmp_path / "results.md").read_text()  # the stability-bound table


def test_bench_chains_quick(tmp_path):
    rows = load_script("benchmarks", "bench_chains").main(["--quick", "--output", str(tmp_path)])
    assert [r[0] for r in rows] == ["numba", "customgb"] and all(r[1] > 0 and r[2] > 0 and r[6] > 0 for r in rows)
    assert "springs' share" in (tmp_path / "bench_chains.md").read_text()


def test_figure2_quick(tmp_path):
    rows = load("figure2_gr").main(["--quick", "--no-progress", "--out", str(tmp_path)])
    plain = next(r for r in rows if r["cw"] == 1.0)
    # Two routes to the same integral w(0) + n int g w: the g(r) histogram (bins of rc/8 here)
    # and the mean kernel density the reporter records. They agree to the binning error.
    assert plain["cw28_from_gr"] == pytest.approx(plain["cw28_from_kernel_density"], rel=0.01)
    # g(r) of a repulsive kernel fluid: a correlation hole below 1 at contact, 1 far away.
    g = np.array(plain["g"])
    assert g[0] < 0.9 and abs(np.mean(g[-5:]) - 1) < 0.05
    assert (tmp_path / "figure2.png").stat().st_size > 0 and "| W1t |" in (tmp_path / "figure2.md").read_text()


def test_joint_calibration_quick(tmp_path):
    (result,) = load("joint_calibration").main(["--quick", "--out", str(tmp_path)])
    assert result["system"] == "PDMS" and result["iterations"] == 2
    # The first measurement (Cw = 1) resolves the density deficit; one joint step moves
    # both ratios towards 1 (the full run, docs/joint_calibration, iterates to the targets).
    first, last = result["first_density"], result["density"]
    assert first[0] < 1 - 5 * first[1]
    assert abs(last[0] - 1) < abs(first[0] - 1)
    assert abs(result["kappa"][0] - 1) < abs(result["first_kappa"][0] - 1)
    assert result["eos"].startswith("SanchezLacombe(temperature=476 K")  # T* kept
    assert (tmp_path / "gr.png").stat().st_size > 0 and "| PDMS-n300 |" in (tmp_path / "results.md").read_text()


def test_grid_figures_quick(tmp_path):
    rows = load("grid_figures").main(["--quick", "--out", str(tmp_path)])
    assert not any(r["error"] for r in rows)
    plain = {r["nm"]: r for r in rows if r["stage"] == ""}
    one_shot = {r["nm"]: r for r in rows if r["stage"] == "one-shot"}
    calibrated = {r["nm"]: r for r in rows if r["stage"] == "secant"}
    assert set(plain) == set(one_shot) == set(calibrated) == {32, 128}
    for nm in plain:
        # Eq 38's one-shot Cw and the secant step after it remove most of the density
        # deficit (NVT-slope route; a 6 % deficit at Cw = 1).
        for done in (one_shot[nm], calibrated[nm]):
            assert abs(done["density_nvt"] - 1) < abs(plain[nm]["density_nvt"] - 1) / 3
        # Friction restored on a second seed: D/D_Einstein is 1 within its error.
        assert abs(calibrated[nm]["restored"] - 1) < 4 * calibrated[nm]["restored_err"]
    # Same kt_r at Nm = 32 and 128: the compressibility ratios agree within their errors.
    a, b = plain[32], plain[128]
    assert abs(a["kappa"] - b["kappa"]) < 4 * math.hypot(a["kappa_err"], b["kappa_err"])
    for name in ("figures3-5.png", "figure6.png", "results.csv", "scan.jsonl"):
        assert (tmp_path / name).stat().st_size > 0
