"""Each example's --quick mode runs and writes what it promises."""

import csv
import importlib.util
import math
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_hdpe_measurements_quick(tmp_path):
    load("hdpe_measurements").main(["--quick", "--no-progress", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert len(rows) == 1
    for key in ("density_ratio", "kappa_fd_ratio", "kappa_fluct_ratio", "diffusion_ratio"):
        assert math.isfinite(float(rows[0][key])) and float(rows[0][key + "_err"]) > 0
    assert (tmp_path / "ratios.png").stat().st_size > 0
    assert "| 64 |" in (tmp_path / "results.md").read_text()
