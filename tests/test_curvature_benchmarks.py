"""The issue-23 measurement scripts run in their --quick modes and write their tables."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("script,log", [
    ("pressure_root_vs_npt.py", "roots.jsonl"),
    ("pressure_curve_scan.py", "scan.jsonl"),
    ("box_size.py", "box_size.jsonl"),
])
def test_quick_mode_writes_rows(tmp_path, script, log):
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), "--quick", "--out", str(tmp_path)], check=True, capture_output=True)
    rows = [json.loads(line) for line in (tmp_path / log).read_text().splitlines()]
    assert rows and all(r["box_over_rc"] > 2.0 for r in rows)
    assert (tmp_path / log.replace(".jsonl", ".md")).read_text().count("\n|") >= len(rows) + 1


def test_sg_determinism_quick(tmp_path):
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "sg_determinism.py"), "--quick", "--out", str(tmp_path)],
                   check=True, capture_output=True)
    result = json.loads((tmp_path / "sg_determinism.json").read_text())
    assert result["identical_repeat"] and result["force"]["max_force_difference_repeat"] == 0.0


def test_joint_calibration_compare(tmp_path):
    for name in ("results_two_point_root.csv", "results.csv"):
        shutil.copy(ROOT / "docs" / "joint_calibration" / name, tmp_path / name)
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "joint_calibration_compare.py"), "--dir", str(tmp_path)],
                   check=True, capture_output=True)
    assert "| W100t |" in (tmp_path / "compare.md").read_text()


def test_chain_kernel_density_quick(tmp_path):
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "chain_kernel_density.py"), "--quick", "--out", str(tmp_path)],
                   check=True, capture_output=True)
    result = json.loads((tmp_path / "chain_kernel_density.json").read_text())
    # the own-chain part is a positive share of the total, which includes the self term w(0)
    chains = result["chains"]
    assert 0.0 < chains["own_chain_over_n"][0] < chains["kernel_density_over_n"][0]
