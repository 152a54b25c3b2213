"""The GPU benchmark script runs (on OpenCL via PoCL where there is no GPU)."""

import importlib.util
from pathlib import Path

import openmm
import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_gpu.py"
PLATFORMS = [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]


@pytest.mark.opencl
@pytest.mark.skipif("OpenCL" not in PLATFORMS, reason="OpenMM's OpenCL platform is not available (install pocl-opencl-icd)")
def test_gpu_benchmark_quick_on_opencl(tmp_path):
    spec = importlib.util.spec_from_file_location("bench_gpu", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    rows = module.main(["--quick", "--platform", "OpenCL", "--precision", "single", "--out", str(tmp_path / "gpu.md")])
    assert rows[0]["N"] == 1000 and rows[0]["ms_per_step"] > 0
    assert rows[0]["device"].startswith("OpenCL")
    assert "| 1000 |" in (tmp_path / "gpu.md").read_text()
