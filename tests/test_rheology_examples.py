"""The --quick modes of examples/rouse_stress_relaxation.py and benchmarks/bench_stress_cost.py run and write what they promise."""

import json
import math

import numpy as np
from scripts import load_script



load = load_script


def test_rouse_stress_relaxation_quick(tmp_path):
    results = load("examples", "rouse_stress_relaxation").main(["--quick", "--no-progress", "--out", str(tmp_path)])
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["n_particles"] == 160 and len(saved["tau_ps"]) == 7
    assert all(math.isfinite(t) and e > 0 for t, e in saved["tau_ps"])
    assert np.all(np.isfinite(saved["G"])) and saved["G"][0] > 0
    # G(0) holds at least the Rouse part: (n_chains kT/V)(Nb - 1) and the fluid's own, each positive
    assert saved["G"][0] > 0.5 * saved["G_rouse"][0]
    assert (tmp_path / "g_of_t.png").stat().st_size > 0
    assert "| p | tau_p theory [ns] |" in (tmp_path / "results.md").read_text()
    assert results["blocks"] >= 2


def test_bench_stress_cost_quick(tmp_path):
    rows = load("benchmarks", "bench_stress_cost").main(["--quick", "--out", str(tmp_path)])
    assert [(r["route"], r["interval"]) for r in rows] == [(route, i) for route in ("fast", "numpy") for i in (1, 10, 100)]
    assert all(r["cpu_ms_per_step"] > 0 for r in rows)
    assert "| interval |" in (tmp_path / "stress_cost.md").read_text()
