"""The cost model: its fit, its shipped coefficients, and the benchmark that measures it."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from openmm_kernelbd.workflows.cost_model import DEFAULT_FIT, CostModel, fit, write_fit

ROOT = Path(__file__).resolve().parents[1]


def synthetic_rows(a, b, c, noise, seed=1):
    rng = np.random.default_rng(seed)
    rows = []
    for n in (500, 1000, 2000, 4000):
        for nc in (32, 64, 128, 256):
            ms = (a + b * n + c * n * nc) * (1.0 + noise * rng.standard_normal())
            rows.append({"backend": "numba", "integrator": "euler", "threads": 1, "particles": n, "nc": nc, "ms_min": ms})
    return rows


def test_fit_recovers_known_coefficients_and_scatter(tmp_path):
    exact = fit(synthetic_rows(0.2, 4e-4, 6e-6, 0.0))[0]
    assert (exact.a_ms, exact.b_ms, exact.c_ms) == pytest.approx((0.2, 4e-4, 6e-6), rel=1e-9)
    assert exact.relative_scatter < 1e-9
    noisy = fit(synthetic_rows(0.2, 4e-4, 6e-6, 0.05))[0]
    # The rms relative residual of 16 points with 3 fitted parameters estimates the 5 %
    # noise to within its own sampling error (~ 5 % / sqrt(2 * 13) = 1 %, three of them).
    assert abs(noisy.relative_scatter - 0.05) < 0.03
    path = tmp_path / "fit.csv"
    write_fit([noisy], path)
    cost = CostModel.load(path).ms_per_step(2000, 128)
    assert cost.value == pytest.approx(noisy.a_ms + noisy.b_ms * 2000 + noisy.c_ms * 2000 * 128)
    assert cost.error == pytest.approx(noisy.relative_scatter * cost.value)
    with pytest.raises(ValueError, match="no measured cost"):
        CostModel.load(path).ms_per_step(2000, 128, backend="customgb")


#: The measurements the shipped model was fitted to (benchmarks/bench_cost_model.py).
MEASURED = ROOT / "docs" / "benchmarks" / "cost_model.csv"


def test_shipped_model_is_the_fit_of_the_committed_timings():
    """The shipped coefficients predict the committed timings with the scatter they state.

    Replaces a check that costs grow with N and Nc, which non-negative least squares makes
    true by construction. This one fails on a stale ``data/cost_model.csv`` (timings
    re-measured, fit not shipped), on columns read into the wrong coefficient, and on an
    error bar that is not the fit's relative scatter.
    """
    with open(MEASURED, newline="") as handle:
        rows = [{**r, "threads": int(r["threads"]), "particles": int(r["particles"]), "nc": int(r["nc"]),
                 "ms_min": float(r["ms_min"])} for r in csv.DictReader(handle)]
    model = CostModel.load(DEFAULT_FIT)
    refit = {(f.backend, f.integrator, f.threads): f for f in fit(rows)}
    assert set(model.settings) == set(refit)
    for setting, expected in refit.items():
        measured = [r for r in rows if (r["backend"], r["integrator"], r["threads"]) == setting]
        predicted = [model.ms_per_step(r["particles"], r["nc"], setting[1], setting[0], setting[2]) for r in measured]
        residual = np.array([p.value / r["ms_min"] - 1.0 for p, r in zip(predicted, measured)])
        # rms over the points' degrees of freedom (3 fitted coefficients), as ``fit`` defines it
        rms = float(np.sqrt(np.sum(residual**2) / (len(measured) - 3)))
        assert rms == pytest.approx(expected.relative_scatter, rel=1e-9), setting
        assert all(p.error == pytest.approx(expected.relative_scatter * p.value, rel=1e-9) for p in predicted)


def test_benchmark_quick_mode_runs(tmp_path):
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_cost_model.py"), "--quick", "--output", str(tmp_path),
                    "--fit", str(tmp_path / "fit.csv")], check=True, capture_output=True)
    assert len(CostModel.load(tmp_path / "fit.csv").settings) == 2
    assert "Leimkuhler-Matthews over Euler" in (tmp_path / "cost_model.md").read_text()
