"""write_lammps: LAMMPS (1 and 2 MPI ranks) computes the numba backend's energy and forces, and its dynamics.

LAMMPS comes from the ``lammps`` extra (``pip install -e '.[test,lammps]'``,
which scripts/test.sh does). Without it these tests skip, except under CI
(``CI=true``), where a missing LAMMPS is a failure.
"""

import math
import os

import numpy as np
import openmm
import openmm.unit as u
import pytest

from openmm_kernelbd import BrownianDynamics, KernelBDModel

from openmm_kernelbd.export import lammps
from openmm_kernelbd.scenes import hdpe_melt

HAVE_LAMMPS = lammps.lammps_executable() is not None and lammps.mpirun_executable() is not None
if not HAVE_LAMMPS and os.environ.get("CI") == "true":
    raise RuntimeError("CI runs the LAMMPS tests: install the 'lammps' extra (scripts/test.sh does)")
needs_lammps = pytest.mark.skipif(not HAVE_LAMMPS, reason="LAMMPS not installed: pip install -e '.[lammps]'")

#: The issue's tolerances: relative energy, and force difference over the largest force.
ENERGY_RTOL = 1e-8
FORCE_RTOL = 1e-6


def _scene(n_neighbors=32, pressure=None, cw=1.0):
    scene = hdpe_melt(32, 1.0)
    model = KernelBDModel(scene.fluid, n_neighbors=n_neighbors, cw=cw)
    dynamics = BrownianDynamics(timestep=10 * u.picosecond, friction=scene.friction, pressure=pressure)
    return model, dynamics


def _openmm_energy_forces(simulation):
    state = simulation.context.getState(getEnergy=True, getForces=True, getPositions=True)
    return (
        state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole),
        state.getForces(asNumpy=True).value_in_unit(u.kilojoule_per_mole / u.nanometer),
        state.getPositions(asNumpy=True).value_in_unit(u.nanometer),
        np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(u.nanometer)),
    )


@needs_lammps
@pytest.mark.parametrize("ranks", [1, 2])
def test_lammps_energy_and_forces_equal_the_numba_backend(tmp_path, ranks):
    """Random start (close pairs included), Cw != 1 set live in the Context: the table must carry it."""
    model, dynamics = _scene(cw=1.0)
    simulation = model.create_simulation(500, dynamics, platform="Reference", backend="numba", positions="random", seed=3)
    simulation.context.setParameter("Cw", 1.07)
    written = lammps.write_lammps(simulation, model, dynamics, tmp_path)
    output = lammps.run_lammps(tmp_path, steps=0, ranks=ranks)
    assert f"on {ranks} procs" in output
    energy, forces = lammps.read_energy_forces(tmp_path, output)
    e_ref, f_ref, positions, box = _openmm_energy_forces(simulation)
    assert energy == pytest.approx(e_ref, rel=ENERGY_RTOL)
    difference = np.abs(forces - f_ref).max(axis=1)
    assert difference.max() < FORCE_RTOL * np.abs(f_ref).max()
    # and below the bound the interpolation errors give, particle by particle
    bound = lammps.force_error_bound(model, positions, box, written["errors"], cw=1.07)
    assert np.all(difference <= bound)
    assert bound.max() < FORCE_RTOL * np.abs(f_ref).max()


@needs_lammps
def test_bonds_go_to_lammps_with_the_kernel_between_bonded_pairs(tmp_path):
    """A HarmonicBondForce (k/2 (r - r0)^2) on top of the kernel force: LAMMPS bond_style harmonic, no exclusions."""
    model, dynamics = _scene()
    simulation = model.create_simulation(300, dynamics, platform="Reference", backend="numba", positions="random", seed=5)
    x = simulation.context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(u.nanometer)
    x[1::2] = x[::2] + np.random.default_rng(2).normal(0.0, 0.4, (150, 3))  # bonded partners near, some across the box edge
    simulation.context.setPositions(x)
    bonds = openmm.HarmonicBondForce()  # OpenMM bonds are not periodic: LAMMPS must get the unwrapped positions
    for i in range(0, 300, 2):
        bonds.addBond(i, i + 1, 0.0 if i % 4 else 0.3, 20.0 if i % 4 else 35.0)  # two bond types
    simulation.system.addForce(bonds)
    simulation.context.reinitialize(preserveState=True)
    lammps.write_lammps(simulation, model, dynamics, tmp_path)
    assert "Bonds" in (tmp_path / lammps.DATA).read_text()
    energy, forces = lammps.read_energy_forces(tmp_path, lammps.run_lammps(tmp_path, steps=0))
    e_ref, f_ref, _, _ = _openmm_energy_forces(simulation)
    assert energy == pytest.approx(e_ref, rel=ENERGY_RTOL)
    assert np.abs(forces - f_ref).max() < FORCE_RTOL * np.abs(f_ref).max()


def test_the_spline_twin_meets_the_closed_form_hermite_error():
    """Inside the table, Lucy's kernel (degree 4) has the exact Hermite error |w''''| h^4/384, slope h^3 sqrt(3)/216 |w''''|."""
    model, _ = _scene(n_neighbors=64)
    n_r = 200
    errors = lammps.table_errors(model, n_r=n_r, n_rho=500, samples=60)
    h = model.rc / (n_r - 1)
    x = np.linspace(0.2, 0.8, 5) * model.rc
    step = 0.05 * model.rc
    fourth = np.array([model.kernel.value(x + k * step, model.rc) for k in (-2, -1, 0, 1, 2)])
    w4 = abs(fourth[0] - 4 * fourth[1] + 6 * fourth[2] - 4 * fourth[3] + fourth[4]).mean() / step**4  # exact for degree 4
    inner = slice(3, -3)
    assert errors["w"][inner].max() == pytest.approx(w4 * h**4 / 384, rel=0.02)
    assert errors["dw"][inner].max() == pytest.approx(w4 * h**3 * math.sqrt(3) / 216, rel=0.02)


def test_default_grid_keeps_table_errors_below_the_force_scale():
    model, _ = _scene(n_neighbors=128)
    errors = lammps.table_errors(model)
    assert errors["max_dw"] < 1e-9 * errors["max_abs_dw"]
    n = np.linspace(0.5, 2.0, 301) * model.fluid.reference_number_density
    slope = np.abs(model.fluid.p_ex(n) / n**2).max()  # the largest F' a melt visits
    assert errors["max_dF"] < 1e-6 * slope


def test_write_lammps_refuses_what_lammps_input_cannot_say(tmp_path):
    model, dynamics = _scene()
    simulation = model.create_simulation(300, dynamics, platform="Reference")
    lm = BrownianDynamics(timestep=10 * u.picosecond, friction=dynamics.friction, integrator="leimkuhler-matthews")
    with pytest.raises(ValueError, match="leimkuhler-matthews"):
        lammps.write_lammps(simulation, model, lm, tmp_path)
    simulation.system.addForce(openmm.CustomExternalForce("x"))
    with pytest.raises(ValueError, match="CustomExternalForce"):
        lammps.write_lammps(simulation, model, dynamics, tmp_path)


def test_input_has_the_dynamics_and_the_barostat(tmp_path):
    model, dynamics = _scene(pressure=1 * u.atmosphere)
    simulation = model.create_simulation(300, dynamics, platform="Reference")
    lammps.write_lammps(simulation, model, dynamics, tmp_path, frame_interval=7, thermo_interval=3)
    text = (tmp_path / lammps.INPUT).read_text()
    assert f"timestep {dynamics.dt * 1000!r}" in text
    assert f"gamma_t {dynamics.zeta / 1000!r}" in text and "rng gaussian" in text
    assert "press/berendsen iso 1.0 1.0" in text
    assert "dump trajectory all custom 7 " in text and "thermo 3" in text


@needs_lammps
def test_lammps_scene_quick_gives_the_openmm_density_and_diffusion(tmp_path):
    """examples/lammps_scene.py --quick (2 MPI ranks): LAMMPS and OpenMM agree within 5 standard errors.

    A smoke-sized run (the full one is docs/lammps/results.md); 5 sigma still
    catches a wrong friction (checked: twice the friction fails on D). The
    pressure that drives the barostat is checked exactly by the two tests above.
    """
    import csv
    import importlib
    import sys
    from pathlib import Path

    examples = Path(__file__).resolve().parent.parent / "examples"
    sys.path.insert(0, str(examples))
    try:
        importlib.import_module("lammps_scene").main(["--quick", "--no-progress", "--out", str(tmp_path)])
    finally:
        sys.path.remove(str(examples))
    rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert [r["code"] for r in rows] == ["LAMMPS", "OpenMM (numba, CPU)"] and rows[0]["ranks"] == "2"
    lmp, omm = ({k: float(v) for k, v in r.items() if k not in ("code",)} for r in rows)
    for key in ("n_ratio", "d_ratio"):
        sigma = math.hypot(lmp[key + "_err"], omm[key + "_err"])
        assert sigma > 0 and abs(lmp[key] - omm[key]) < 5 * sigma, key


def _read_dump(path, n_particles, columns=3):
    """Unwrapped positions [nm] (and any further columns, unconverted) of every frame of a LAMMPS 'id type xu yu zu ...' dump, by id."""
    lines = path.read_text().splitlines()
    frames, k = [], 0
    while k < len(lines):
        assert lines[k].startswith("ITEM: TIMESTEP")
        block = np.array([row.split() for row in lines[k + 9 : k + 9 + n_particles]], dtype=float)
        block = block[np.argsort(block[:, 0]), 2 : 2 + columns]
        block[:, :3] /= lammps.ANGSTROM_PER_NM
        frames.append(block)
        k += 9 + n_particles
    return frames


@needs_lammps
def test_the_pressure_lammps_reports_is_the_virial_plus_n_kt_over_v(tmp_path):
    """NVT: thermo press (thermo_press) against pressure.virial_pressure on the dumped frames."""
    from openmm_kernelbd.pressure import virial_pressure
    from openmm_kernelbd import units

    model, dynamics = _scene()
    simulation = model.create_simulation(400, dynamics, platform="Reference")
    lammps.write_lammps(simulation, model, dynamics, tmp_path, frame_interval=1, thermo_interval=1)
    thermo = lammps.read_thermo(lammps.run_lammps(tmp_path, steps=3, seed=7))
    frames = _read_dump(tmp_path / lammps.TRAJECTORY, 400)
    assert len(frames) == 4 and list(thermo["step"]) == [0, 1, 2, 3]
    box = np.full(3, (thermo["volume_a3"][0] / 1000.0) ** (1 / 3))
    ideal = units.as_pressure(400 * model.fluid.kT / box.prod()).value_in_unit(u.atmosphere)
    for step in (0, 1, 2, 3):  # step 0 is reported before any velocity is set: no kinetic part yet
        expected = units.as_pressure(np.trace(virial_pressure(model, frames[step], box)) / 3).value_in_unit(u.atmosphere)
        expected -= ideal if step == 0 else 0.0
        assert thermo["press_atm"][step] == pytest.approx(expected, abs=1e-6 * ideal)


@needs_lammps
def test_the_barostat_moves_the_volume_by_the_berendsen_rule_on_that_pressure(tmp_path):
    """NPT: V_k / V_(k-1) = 1 - (dt/tau) (P_target - P) / K, P the pressure before the step's dilation.

    LAMMPS reports that step's virial over the dilated volume, so P = P_reported V_k / V_(k-1),
    which makes the ratio r = (1 - P_target/(tau K/dt)) / (1 - P_reported/(tau K/dt)).
    """
    model, dynamics = _scene(pressure=1 * u.atmosphere)
    simulation = model.create_simulation(400, dynamics, platform="Reference")
    lammps.write_lammps(simulation, model, dynamics, tmp_path, thermo_interval=1)
    text = (tmp_path / lammps.INPUT).read_text()
    modulus = float(text.split(" modulus ")[1].split()[0])
    thermo = lammps.read_thermo(lammps.run_lammps(tmp_path, steps=5, seed=7))
    ratio = thermo["volume_a3"][1:] / thermo["volume_a3"][:-1]
    scale = lammps.PRESSURE_DAMPING_STEPS * modulus  # tau K / dt, atm
    expected = (1.0 - 1.0 / scale) / (1.0 - thermo["press_atm"][1:] / scale)
    np.testing.assert_allclose(ratio, expected, rtol=1e-12)


@needs_lammps
def test_lammps_steps_are_brownian_integrator_steps(tmp_path):
    """dx = dt F / zeta + sqrt(2 kT dt / zeta) xi: regress 20 LAMMPS steps on the forces they started from.

    The slope must be dt/zeta and the residual variance 2 kT dt/zeta, each within
    4 of its standard errors over the 20 x 3N = 120 000 components (0.4 % for the
    variance); OpenMM's BrownianIntegrator takes the same step with gamma = zeta/m.
    """
    model, dynamics = _scene()
    simulation = model.create_simulation(2000, dynamics, platform="Reference", backend="numba", positions="random", seed=9)
    lammps.write_lammps(simulation, model, dynamics, tmp_path, frame_interval=1, thermo_interval=1)
    script = tmp_path / lammps.INPUT
    script.write_text(script.read_text().replace("id type xu yu zu", "id type xu yu zu fx fy fz"))  # forces too, for the test
    lammps.run_lammps(tmp_path, steps=20, seed=11)
    frames = _read_dump(tmp_path / lammps.TRAJECTORY, 2000, columns=6)
    dx = np.concatenate([(b[:, :3] - a[:, :3]).ravel() for a, b in zip(frames, frames[1:])])
    f = np.concatenate([a[:, 3:].ravel() for a in frames[:-1]]) * lammps.KJ_PER_KCAL * lammps.ANGSTROM_PER_NM  # kcal/mol/A to kJ/mol/nm
    slope = (dx @ f) / (f @ f)
    noise = dx - slope * f
    expected_slope, expected_var = dynamics.dt / dynamics.zeta, 2 * model.fluid.kT * dynamics.dt / dynamics.zeta
    assert slope == pytest.approx(expected_slope, abs=4 * math.sqrt(expected_var / (f @ f)))
    assert noise.var() == pytest.approx(expected_var, rel=4 * math.sqrt(2 / len(dx)))
    assert abs(noise.mean()) < 4 * math.sqrt(expected_var / len(dx))
