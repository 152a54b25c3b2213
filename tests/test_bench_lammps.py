"""The LAMMPS yardstick of benchmarks/bench_lammps.py computes this package's model.

The setfl-table test needs only numpy. The agreement test runs LAMMPS, so it
runs only where the ``lammps`` extra is installed (scripts/test.sh does) or
``benchmarks/.venv-lammps`` exists (made by ``python benchmarks/bench_lammps.py``);
it never installs LAMMPS.
"""


import numpy as np
import pytest

from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.scenes import hdpe_melt
from scripts import load_script



bench = load_script("benchmarks", "bench_lammps")
LMP = bench.lmp_executable(create=False)


def test_setfl_table_is_the_kernel_and_the_free_energy(tmp_path):
    model = KernelBDModel(hdpe_melt(32, 1.0).fluid, n_neighbors=32, cw=1.05)
    rho_max = bench.write_setfl(tmp_path / "t.eam.alloy", model, n_r=101, n_rho=201)
    lines = (tmp_path / "t.eam.alloy").read_text().splitlines()
    n_rho, drho, n_r, dr, cutoff = lines[4].split()
    assert (int(n_rho), int(n_r)) == (201, 101)
    assert float(cutoff) == pytest.approx(10 * model.rc) and float(dr) * 100 == pytest.approx(10 * model.rc)
    assert float(drho) * 200 == pytest.approx(rho_max)
    values = np.array(lines[6:], dtype=float)
    embedding, density, pair = values[:201], values[201:302], values[302:]
    rho = np.arange(201) * float(drho)
    expected = model.fluid.f_ex(model.cw * (rho + model.kernel.self_value(model.rc))) / 4.184
    np.testing.assert_allclose(embedding, expected, rtol=1e-15)
    r_nm = np.arange(101) * float(dr) / 10
    np.testing.assert_allclose(density, model.kernel.value(r_nm, model.rc), rtol=1e-12, atol=1e-12 * density[0])
    assert density[-1] == 0.0 and density[0] == pytest.approx(model.kernel.self_value(model.rc))
    assert len(pair) == 101 and not pair.any()


@pytest.mark.skipif(
    LMP is None,
    reason="no LAMMPS: install the 'lammps' extra, or run `python benchmarks/bench_lammps.py --check-only --quick`",
)
def test_lammps_energy_and_forces_equal_the_numba_backend(tmp_path):
    """Quick-mode configuration (N = 500, Nc = 32, random start): the tabulated model agrees to ~1e-13 in energy."""
    check = bench.check_case(500, 32, LMP, tmp_path)
    assert check["max_density"] < check["rho_max"]
    assert check["energy_lammps"] == pytest.approx(check["energy_numba"], rel=bench.ENERGY_RTOL)
    assert check["force_rel_diff"] < bench.FORCE_RTOL
