"""The blend-interface example: its pressure tensor (EoS + chi + springs) and its --quick run."""

import csv

import numpy as np
import openmm
import openmm.unit as u
import pytest

from openmm_kernelbd import KernelBDModel
from openmm_kernelbd.chains import random_walk_positions
from test_force import helfand_case
from scripts import load_script

# Central differences in ln L_a with relative step 1e-5, double precision (as tests/test_pressure.py).
SCALING_RTOL = 1e-6


def load(name):
    return load_script("examples", name)


def test_pressure_tensor_with_springs_and_chi_is_the_box_derivative_of_the_energy():
    # The tension of the example comes from this tensor: each diagonal element must be
    # N kT/V - (1/V) dE/d ln L_a of the full System (EoS, chi and springs), on Reference.
    example = load("blend_interface")
    fluid, _ = helfand_case()
    model = KernelBDModel(fluid, n_neighbors=32, chi=2.0)
    nb, b, n_chains = 4, 2.3, 80
    box = np.full(3, (nb * n_chains / fluid.reference_number_density) ** (1 / 3))
    positions = random_walk_positions(nb * n_chains, nb, box, b, seed=3)
    chain_species = (positions.reshape(n_chains, nb, 3)[:, 0, 2] % box[2] < 0.5 * box[2]).astype(int)
    system = model.create_system(len(positions), box * u.nanometer, chain_length=nb, bond_length=b * u.nanometer, species=chain_species)
    context = openmm.Context(system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    tensor = example.pressure_tensor(model, np.repeat(chain_species, nb), positions, box, nb, b)
    volume = float(np.prod(box))
    for axis in range(3):
        energies = []
        for sign in (+1, -1):
            scale = np.ones(3)
            scale[axis] = 1 + sign * 1e-5
            context.setPeriodicBoxVectors(*(openmm.Vec3(*row) for row in np.diag(box * scale)))
            context.setPositions(positions * scale)
            energies.append(context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(u.kilojoule_per_mole))
        expected = len(positions) * fluid.kT / volume - (energies[0] - energies[1]) / (2e-5 * volume)
        assert tensor[axis, axis] == pytest.approx(expected, rel=SCALING_RTOL)


def test_blend_interface_quick(tmp_path):
    load("blend_interface").main(["--quick", "--no-progress", "--out", str(tmp_path)])
    rows = list(csv.DictReader(open(tmp_path / "blend.csv")))
    assert [float(r["chi"]) for r in rows] == [1.0, 4.0]
    widths = [float(r["width_nm"]) for r in rows]
    errors = [float(r["width_err_nm"]) for r in rows]
    # A fourfold chi halves the Helfand-Tagami width; the quick run resolves that.
    assert widths[1] + 3 * errors[1] < widths[0] - 3 * errors[0]
    assert all(float(r["gamma_err_mN_m"]) > 0 for r in rows)
    assert float(rows[1]["gamma_mN_m"]) > float(rows[0]["gamma_mN_m"])
    assert (tmp_path / "blend.png").stat().st_size > 0
    assert "| 4 | 20 |" in (tmp_path / "results.md").read_text()


def test_chi_critical_timestep_quick(tmp_path):
    rows = load("chi_critical_timestep").main(["--quick", "--out", str(tmp_path)])
    assert [r["chi"] for r in rows] == [0.0, 64.0]
    # chi = 64 at kt_r = 1/32 doubles the density-mode stiffness bound and more.
    assert rows[1]["estimate_over_chi0"] < 0.5
    # The chi runs blow up at a step where the chi-free fluid is stable (below 0.8 of its
    # estimate: test_stability's quiet guard): without the chi force in them, they would not.
    assert rows[1]["unstable_ps"] < 0.8 * rows[0]["estimate_ps"]
    assert (tmp_path / "chi_stability.md").exists()
