"""The flat wall (forces/wall.py) against a twin by quadrature, finite differences and other platforms."""

import csv
import importlib
import math
import sys
from pathlib import Path

import numpy as np
import openmm
import openmm.unit as u
import pytest
from scipy.integrate import quad

from openmm_kernelbd import BrownianDynamics, KernelBDModel
from openmm_kernelbd.forces.wall import FORCE_NAME, FlatWall
from openmm_kernelbd.stability import critical_timestep
from reference import lucy
from test_force import REFERENCE_RTOL, SINGLE_FORCE_RTOL, SINGLE_RTOL, _has_platform, helfand_case

# The twin's W(t) is a nested adaptive quadrature (error ~1e-12 of W <= 1/2).
QUADRATURE_RTOL = 1e-9
FD_RTOL = 1e-6


def twin_overlap(t, rc):
    """Fraction of Lucy's kernel beyond a plane at distance t: int_t^rc du 2 pi int_u^rc w(r) r dr."""
    t = min(max(t, 0.0), rc)
    projected = lambda s: 2 * math.pi * quad(lambda r: float(lucy(np.array(r), rc)) * r, s, rc, epsabs=1e-14)[0]
    return quad(projected, t, rc, epsabs=1e-14)[0]


def twin_energy(z, box_z, h, k, affinity, kT, rc):
    total = 0.0
    for zk in z:
        image = zk - box_z * round(zk / box_z)
        t = abs(image) - h
        total += 0.5 * k * min(t, 0.0) ** 2 - affinity * kT * twin_overlap(t, rc)
    return total


def wall_case(affinity=4.0):
    fluid, _ = helfand_case()
    model = KernelBDModel(fluid, n_neighbors=32, wall=FlatWall(affinity=affinity, half_thickness=1.2 * u.nanometer))
    box = np.array([8.0, 8.0, 12.0])
    rng = np.random.default_rng(7)
    positions = rng.uniform(0.0, 1.0, (120, 3)) * box
    positions[:10, 2] = rng.uniform(-1.5, 1.5, 10)  # inside the solid and across z = 0
    positions[10:20, 2] = box[2] + rng.uniform(-3.5, 0.5, 10)  # near the other face, some beyond Lz
    return model, box, positions


def wall_only(model, box, positions, platform="Reference"):
    system = model.create_system(len(positions), box * u.nanometer)
    for force in system.getForces():
        force.setForceGroup(1 if force.getName() == FORCE_NAME else 0)
    context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName(platform))
    context.setPositions(positions)
    state = context.getState(getEnergy=True, getForces=True, groups={1})
    return (state.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole),
            state.getForces(asNumpy=True).value_in_unit(u.kilojoule_per_mole / u.nanometer), context)


def test_energy_matches_the_quadrature_twin():
    model, box, positions = wall_case()
    energy, forces, _ = wall_only(model, box, positions)
    k = model.wall.stiffness_value(model.fluid.kT, model.rc)
    expected = twin_energy(positions[:, 2], box[2], model.wall.h, k, 4.0, model.fluid.kT, model.rc)
    assert energy == pytest.approx(expected, rel=QUADRATURE_RTOL)
    assert np.all(forces[:, :2] == 0)  # a flat wall pushes along z only
    # Half the kernel inside the solid at contact: W(0) = 1/2.
    assert twin_overlap(0.0, model.rc) == pytest.approx(0.5, rel=1e-10)


def test_forces_are_minus_energy_gradient():
    model, box, positions = wall_case()
    _, forces, context = wall_only(model, box, positions)
    h = 1e-5
    for particle in (0, 3, 12, 40, 77):
        energies = []
        for sign in (+1, -1):
            moved = positions.copy()
            moved[particle, 2] += sign * h
            context.setPositions(moved)
            energies.append(context.getState(getEnergy=True, groups={1}).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole))
        numerical = -(energies[0] - energies[1]) / (2 * h)
        assert numerical == pytest.approx(forces[particle, 2], rel=FD_RTOL, abs=FD_RTOL * np.max(np.abs(forces)))


def _compare_platform(platform):
    model, box, positions = wall_case()
    ref_energy, ref_forces, _ = wall_only(model, box, positions)
    energy, forces, _ = wall_only(model, box, positions, platform)
    assert energy == pytest.approx(ref_energy, rel=SINGLE_RTOL)
    assert np.max(np.abs(forces - ref_forces)) <= SINGLE_FORCE_RTOL * np.max(np.abs(ref_forces))


def test_cpu_platform_matches_reference():
    _compare_platform("CPU")


@pytest.mark.opencl
@pytest.mark.skipif(not _has_platform("OpenCL"), reason="OpenMM's OpenCL platform is not available (install pocl-opencl-icd)")
def test_opencl_platform_matches_reference():
    _compare_platform("OpenCL")


def test_the_wall_is_added_only_when_asked_and_checked():
    fluid, _ = helfand_case()
    plain = KernelBDModel(fluid, n_neighbors=32)
    assert FORCE_NAME not in [f.getName() for f in plain.create_system(100, 10 * u.nanometer).getForces()]
    with pytest.raises(ValueError, match="thickness 2h"):
        KernelBDModel(fluid, n_neighbors=32, wall=FlatWall(half_thickness=0.5 * u.nanometer))
    with pytest.raises(ValueError, match="dimensionless"):
        FlatWall(affinity=1 * u.kilojoule_per_mole, half_thickness=1 * u.nanometer)
    walled = KernelBDModel(fluid, n_neighbors=32, wall=FlatWall(half_thickness=1.0 * u.nanometer))
    with pytest.raises(ValueError, match="z edge"):
        walled.create_system(100, [10, 10, 5.0] * u.nanometer)
    # The wall's stiffness adds to the kernel's in the stability bound, 1/dt = 1/dt_plain + K_w/(2 zeta)
    # with K_w = k_w + |affinity| kT max|W''|/rc^2 and, for Lucy's kernel, W''(x) = 2 pi x w(x) at rc = 1
    # (W the kernel's fraction beyond a plane at x, w the normalised kernel), written out here.
    zeta = 1e4  # dalton/ps
    probe = BrownianDynamics(timestep=1 * u.picosecond, friction=zeta * u.dalton / u.picosecond)
    k_w, affinity = 500.0, -2.0  # kJ/mol/nm^2, kT per unit overlap
    attractive = KernelBDModel(fluid, n_neighbors=32, wall=FlatWall(
        half_thickness=1.0 * u.nanometer, affinity=affinity, stiffness=k_w * u.kilojoule_per_mole / u.nanometer**2))
    x = np.linspace(0.0, 1.0, 100001)
    curvature = np.max(2 * math.pi * x * 105 / (16 * math.pi) * (1 + 3 * x) * (1 - x) ** 3)
    k_wall = k_w + abs(affinity) * fluid.kT * curvature / attractive.rc**2
    plain_dt = critical_timestep(plain, probe).value_in_unit(u.picosecond)
    expected = 1.0 / (1.0 / plain_dt + k_wall / (2.0 * zeta))
    # rel 1e-5: the package reads max|W''| on a 1001-point grid, 1e-6 below the peak.
    assert critical_timestep(attractive, probe).value_in_unit(u.picosecond) == pytest.approx(expected, rel=1e-5)


def test_wall_melt_quick(tmp_path):
    examples = str(Path(__file__).resolve().parent.parent / "examples")
    if examples not in sys.path:
        sys.path.insert(0, examples)
    importlib.import_module("wall_melt").main(["--quick", "--no-progress", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "wall.csv")))
    assert [(float(r["kappa_over_kappa_star"]), float(r["affinity"])) for r in rows] == [(0.0, 0.0), (0.3, 0.0)]
    profiles = np.loadtxt(tmp_path / "profiles.csv", delimiter=",", skiprows=1)
    for column, row in enumerate(rows, start=1):
        # The repulsion keeps the centres out of the solid: the deepest bin (t < -0.1 rc) is nearly empty.
        assert profiles[0, column] < 0.1 * float(row["n_bulk_nm3"])
        assert float(row["gamma_ads_err"]) > 0 and float(row["n_bulk_err"]) > 0
    assert np.isfinite(float(rows[1]["theory_n_contact_nm3"]))  # Cahn's theory has a layer at kappa > 0
    assert (tmp_path / "profiles.png").stat().st_size > 0
