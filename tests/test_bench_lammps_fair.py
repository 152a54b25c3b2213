"""benchmarks/bench_lammps_fair.py derives LAMMPS's skin from the displacement and keeps its list valid.

Runs LAMMPS in this process through its Python module, so it is skipped where
the ``lammps`` extra (with the mpich wheel) is not installed.
"""

import math

import openmm.unit as unit
import pytest
from scipy.special import gammaincc

from openmm_kernelbd import BrownianDynamics, KernelBDModel, critical_timestep
from openmm_kernelbd.scenes import hdpe_melt
from scripts import load_script

N_PARTICLES, NC = 500, 32
MEASURED_STEPS = 10  # single steps whose largest displacement the script takes (single_step_displacements)


bench = load_script("benchmarks", "bench_lammps_fair")
try:
    LAMMPS = bench._load_lammps()
except (ImportError, OSError):
    LAMMPS = None


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    if LAMMPS is None:
        pytest.skip("no LAMMPS Python module: install the 'lammps' extra")
    folder = tmp_path_factory.mktemp("fair")
    return bench.run_size(N_PARTICLES, NC, [1.0, 1.5], scan_steps=10, repeats=2, seconds=0.01,
                          module=LAMMPS, workroot=folder, out=lambda *_: None)  # fmt: skip


def sigma_nm() -> float:
    """sqrt(2 kT dt/zeta) per component [nm], from the scene's friction (not the integrator's m gamma)."""
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=NC)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dt = 0.1 * critical_timestep(model, probe)
    kt = unit.BOLTZMANN_CONSTANT_kB * scene.fluid.kelvin * unit.kelvin
    return math.sqrt((2 * kt * dt / scene.friction).value_in_unit(unit.nanometer**2))


def test_sigma_is_the_brownian_step_of_the_scene(rows):
    # Two routes to the same number (m gamma against the scene's zeta): rounding only.
    assert rows[0]["sigma_A"] == pytest.approx(10 * sigma_nm(), rel=1e-9)


def test_largest_measured_step_is_the_gaussian_extreme(rows):
    # The largest of M = 10 N three-dimensional Gaussian steps is Gumbel-distributed about
    # a_M (P(|r| > a_M) = 1/M) with scale beta = (1/M)/f(a_M), f the Maxwell density;
    # [a_M - 3 beta, a_M + 6 beta] holds it with probability 0.997. The drift
    # dt F/zeta is small beside the noise at 0.1 dt_crit and moves it less than beta.
    sigma = sigma_nm()
    m = MEASURED_STEPS * N_PARTICLES
    a = bench.expected_largest(sigma, m)
    assert gammaincc(1.5, 0.5 * (a / sigma) ** 2) == pytest.approx(1 / m, rel=1e-6)
    density = math.sqrt(2 / math.pi) * a**2 / sigma**3 * math.exp(-0.5 * (a / sigma) ** 2)
    beta = (1 / m) / density
    measured = rows[0]["d1_measured_A"] / 10
    assert a - 3 * beta < measured < a + 6 * beta


def test_the_old_list_goes_stale_and_the_derived_skins_do_not(rows):
    scan = {r["setting"]: r for r in rows if r["phase"] == "scan"}
    stale = scan["old skin, every 10, check yes"]
    assert stale["dangerous_builds"] >= 1  # some particle crossed skin/2 within the 10 steps
    checked = [r for r in scan.values() if r["every"] == 1 and r["check"]]
    assert len(checked) == 2
    for r in checked:
        assert r["skin_A"] >= 2 * r["d1_measured_A"]
        assert r["dangerous_builds"] == 0
        assert isinstance(r["neighbor_builds"], int)  # parsed from the log
    # The stale list was rebuilt as often as it was scheduled (every 10 steps), each time too late.
    assert stale["dangerous_builds"] == stale["neighbor_builds"]


def test_the_interleaved_lammps_runs_use_a_valid_list(rows):
    timed = [r for r in rows if r["phase"] == "interleaved"]
    assert {r["code"] for r in timed} == {"numba", "lammps_eam", "lammps_eam_opt"}
    for r in timed:
        if r["code"] != "numba":
            assert r["dangerous_builds"] == 0 or (r["every"] == 1 and not r["check"])
            assert r["cpu_ms_median"] > 0
