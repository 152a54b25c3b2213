"""The Rouse references of examples/entangled_melt.py (analysis.rouse) against an independent eigen-decomposition, its fits, and --quick."""

import json
import math

import numpy as np
import openmm.unit as u
import pytest

from openmm_kernelbd.analysis import rouse
from openmm_kernelbd.scenes import entangled_polyethylene
from scripts import load_script

B, ZETA, KT = 2.3, 5.0e4, 3.74


def example():
    return load_script("examples", "entangled_melt")


def rouse_eigenmodes(nb):
    """The free-ended discrete Rouse chain by numerical diagonalisation: rates k lambda/zeta and unit eigenvectors."""
    laplacian = np.diag(np.r_[1.0, 2.0 * np.ones(nb - 2), 1.0]) - np.eye(nb, k=1) - np.eye(nb, k=-1)
    values, vectors = np.linalg.eigh(laplacian)
    k = 3.0 * KT / B**2
    return k * values[1:] / ZETA, vectors[:, 1:], k * values[1:]  # drop the centre-of-mass mode (lambda = 0)


@pytest.mark.parametrize("nb", [4, 9, 20])
def test_end_to_end_correlation_matches_the_eigenmodes(nb):
    rates, vectors, stiffness = rouse_eigenmodes(nb)
    c = np.zeros(nb)
    c[-1], c[0] = 1.0, -1.0  # R = x_N - x_1
    weights = 3.0 * KT * (c @ vectors) ** 2 / stiffness  # <(c.x)^2> per mode, three dimensions
    t = np.array([0.0, 1e2, 1e3, 1e4, 1e5])
    expected = np.sum(weights * np.exp(-t[:, None] * rates), axis=1) / weights.sum()
    assert np.sum(weights) == pytest.approx((nb - 1) * B**2, rel=1e-12)  # <R^2> = (N - 1) b^2
    np.testing.assert_allclose(rouse.end_to_end_correlation(t, nb, B, ZETA, KT), expected, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("nb", [5, 10, 21])
def test_middle_bead_msd_matches_the_eigenmodes(nb):
    rates, vectors, stiffness = rouse_eigenmodes(nb)
    n = nb // 2
    t = np.array([0.0, 1e2, 1e3, 1e4, 1e5])
    internal = np.sum(6.0 * KT * vectors[n] ** 2 / stiffness * -np.expm1(-t[:, None] * rates), axis=1)
    expected = 6.0 * KT / (nb * ZETA) * t + internal
    np.testing.assert_allclose(rouse.bead_msd(t, n + 1, nb, B, ZETA, KT), expected, rtol=1e-10, atol=1e-12)


def test_log_slope_and_power_law_fit_recover_exponents():
    module = example()
    t = np.arange(2000) * 3.0
    mid, slope, error = module.log_slope(t, 5.0 * t**0.25, 0.01 * t**0.25)
    assert len(mid) > 8 and np.allclose(slope, 0.25, atol=1e-12) and np.all(error > 0)
    m = np.array([2e3, 4e3, 9e3, 1.8e4])
    rng = np.random.default_rng(3)
    fits = [module.power_law_fit(m, 7.0 * m**-2.1 * (1 + 0.05 * rng.standard_normal(4)), 0.05 * 7.0 * m**-2.1)
            for _ in range(400)]
    values = np.array([f.value for f in fits])
    # the stated error is the scatter of the fitted exponent over repeats (to the sampling error of a std, ~4 %)
    assert abs(values.mean() + 2.1) < 4 * values.std() / math.sqrt(len(values))
    assert np.median([f.error for f in fits]) == pytest.approx(values.std(), rel=0.15)


def test_the_scene_is_polyethylene_with_its_tube():
    scene = entangled_polyethylene()
    term = scene.slip_springs
    mass = scene.model.fluid.mass
    # a^2 = M_e <R^2>/M and b^2 = m <R^2>/M, so a^2/b^2 = M_e/m whatever <R^2>/M is
    assert term.a2 / scene.bond_length.value_in_unit(u.nanometer) ** 2 == pytest.approx(term.entanglement_mass / mass, rel=1e-3)
    assert scene.dynamics.friction == scene.melt.friction and scene.model.n_neighbors == 64


def test_the_example_runs_quick(tmp_path, capsys):
    with pytest.warns(UserWarning):  # block averages of a smoke run are short, and say so
        summary = example().main(["--quick", "--no-progress", "--out", str(tmp_path)])
    for nb in (5, 10):
        r = json.loads((tmp_path / f"Nb{nb}.json").read_text())
        assert r["springs_per_chain"][0] > 0 and r["kmc_counts"]["hops"] > 0
        assert r["d_cm_nm2_ps"][1] > 0 and math.isfinite(r["d_cm_nm2_ps"][0])
        # G(0) holds at least the Rouse part (n_chains kT/V)(Nb - 1) of the same chains
        assert r["G"][0] > 0.5 * r["G_rouse"][0]
        assert len(r["storage"]) == len(r["omega_per_ps"]) == 16
    assert "D_cm_exponent_all" in summary
    text = (tmp_path / "results.md").read_text()
    assert "| Nb | M [g/mol] |" in text and "D_cm ~ M^a" in text and "## Against experiment" in text
    for png in ("gt.png", "g1.png", "d_of_m.png"):
        assert (tmp_path / png).stat().st_size > 0
    # a rerun with the same options reads what is done instead of running it again
    capsys.readouterr()
    again = example().main(["--quick", "--no-progress", "--out", str(tmp_path)])
    assert capsys.readouterr().out.count("done earlier") == 2
    assert json.dumps(again, default=str) == json.dumps(summary, default=str)


def test_window_slope_and_plateau_on_known_curves():
    """A t^(1/4) g1 and a flat G(t) come back as 1/4 and the flat value, over the windows fixed in the example."""
    module, scene = example(), entangled_polyethylene()
    t = np.arange(4000) * 1.6e3  # ps
    r = {"lags_ps": t, "g1": (3.0 * t**0.25, 0.01 * t**0.25 + 1e-9), "g1_rouse": 2.0 * t**0.5, "tau1_ps": 6.2e5,
         "zeta": 2.0e4, "b_nm": 2.32, "kT": 3.74, "g_times_ps": t, "G": np.full(len(t), 0.9), "G_error": np.full(len(t), 0.1),
         "G_rouse": np.full(len(t), 0.3), "tau_d_ps": [7.0e5, 1.0]}
    window = module.g1_window_slope(scene, r)
    tau_e = module.entanglement_time(scene, r)
    assert window["from_ns"] * 1e3 >= 10 * tau_e and window["to_ns"] * 1e3 <= 6.2e5 / 3
    assert window["slope"][0] == pytest.approx(0.25, abs=1e-12) and window["rouse_slope"] == pytest.approx(0.5, abs=1e-12)
    assert window["slope"][1] == pytest.approx(math.sqrt(2) * 0.01 / 3.0 / math.log(window["to_ns"] / window["from_ns"]), rel=1e-6)
    flat = module.plateau(scene, r)
    assert flat["G"].value == pytest.approx(0.9 * module.MPA) and flat["G_rouse"] == pytest.approx(0.3 * module.MPA)
    assert flat["to_ns"] * 1e3 <= 7.0e5 / 3 and flat["from_ns"] * 1e3 >= 3 * tau_e
    assert flat["slope"].value == pytest.approx(0.0, abs=1e-12) and flat["rouse_slope"] == pytest.approx(0.0, abs=1e-12)
    # a power law G ~ t^-1/2 (Rouse's intermediate regime) on log-spaced lags, as the multiple-tau correlator
    # gives them, comes back close to -1/2: the halves' means of a power law differ from its values at the
    # halves' geometric mean lags by a factor that is nearly the same in both halves
    lags = np.geomspace(1e2, 6.4e6, 200)
    tail = dict(r, g_times_ps=lags, G=0.9 * lags**-0.5, G_error=0.1 * lags**-0.5, G_rouse=0.3 * lags**-0.5)
    steep = module.plateau(scene, tail)
    assert steep["slope"].value == pytest.approx(-0.5, abs=0.03) and steep["rouse_slope"] == pytest.approx(steep["slope"].value)
    inside = np.log(lags[(lags >= 3 * tau_e) & (lags <= 7.0e5 / 3)])
    half = len(inside) // 2
    span = inside[half:].mean() - inside[:half].mean()  # ln(t2/t1) of the halves' geometric means
    assert steep["slope"].value == pytest.approx(-0.5, abs=0.01)
    assert steep["slope"].error == pytest.approx(math.hypot(1 / 9, 1 / 9) / span, rel=1e-9)  # each half's e/G is 1/9
    r["tau1_ps"] = 10 * tau_e  # a chain too short for the window
    assert module.g1_window_slope(scene, r) is None
    assert flat["network"] is None  # no springs in r


def test_spring_renewal_by_hand():
    """6 springs over 1000 steps making 600 hops: h = 0.1 per spring per step, D_s = 0.025 beads^2 per step, and on a
    chain of 10 beads tau_s = 100/(pi^2 0.025) = 405.3 steps; 20 destroyed: a mean lifetime of 6000/20 = 300 steps."""
    module = example()
    r = {"springs_per_chain": (3.0, 0.1), "chains": 2, "steps": 1000, "dt_ps": 2.0, "chain_length": 10, "tau1_ps": 100.0,
         "tau_d_ps": (1621.2, 10.0), "kmc_counts": {"hops": 600, "created": 20, "destroyed": 20, "capped": 0}}
    row = module.spring_renewal(r)
    assert row["hops_per_spring_step"] == pytest.approx(0.1)
    assert row["tau_s_ps"] == pytest.approx(2.0 * 100.0 / (math.pi**2 * 0.025))
    assert row["tau_s_over_tau1"] == pytest.approx(row["tau_s_ps"] / 100.0) and row["tau_d_over_tau_s"] == pytest.approx(2.0, rel=1e-3)
    assert row["mean_lifetime_ps"] == pytest.approx(600.0)
    assert module.spring_renewal({**r, "springs_per_chain": (0.0, 0.0)}) is None
    assert module.spring_renewal({**r, "kmc_counts": {**r["kmc_counts"], "destroyed": 0}})["mean_lifetime_ps"] is None


def test_phantom_network_modulus_is_the_cycle_rank_times_kt_over_v():
    """10 chains with 5 springs each: 50 springs close 50 - 10 + 1 = 41 independent cycles of the bead graph."""
    module = example()
    r = {"springs_per_chain": (5.0, 0.1), "chains": 10, "kT": 3.74, "volume_nm3": 1000.0}
    g = module.phantom_network_modulus(r)
    mpa_per_kj_mol_nm3 = 1e3 / 6.02214076e23 / 1e-27 / 1e6  # kJ/mol/nm^3 -> MPa, from the constants
    assert g.value == pytest.approx(41 * 3.74 / 1000.0 * mpa_per_kj_mol_nm3, rel=1e-4)
    assert g.error == pytest.approx(10 * 0.1 * 3.74 / 1000.0 * mpa_per_kj_mol_nm3, rel=1e-4)
    # the cycle rank E - V + C of an explicit graph: 3 chains of 4 beads, springs (0, 4), (4, 8), (1, 9)
    edges = [(c * 4 + k, c * 4 + k + 1) for c in range(3) for k in range(3)] + [(0, 4), (4, 8), (1, 9)]
    parent = list(range(12))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i, j in edges:
        parent[root(i)] = root(j)
    components = len({root(i) for i in range(12)})
    assert len(edges) - 12 + components == 3 - 3 + 1  # M - n_chains + 1
    assert module.phantom_network_modulus({"springs_per_chain": (1.0, 0.0), "chains": 3, "kT": 1.0, "volume_nm3": 1.0}).value \
        == pytest.approx(1 * module.MPA)


def test_a_killed_run_resumes_from_its_last_save_and_ends_as_an_unkilled_one(tmp_path, monkeypatch):
    """--quick at Nb = 5 (40 frames), saving every 8 frames; the first try dies after its third save."""
    module = example()
    options = ["--quick", "--chain-lengths", "5", "--no-progress", "--save-every", "8", "--out"]
    with pytest.warns(UserWarning):
        module.main([*options, str(tmp_path / "whole")])
    save, saves = module._save_partial, []

    def save_then_die(*a, **k):
        save(*a, **k)
        saves.append(1)
        if len(saves) == 3:
            raise KeyboardInterrupt("killed after its third save")

    monkeypatch.setattr(module, "_save_partial", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        module.main([*options, str(tmp_path / "cut")])
    partial = tmp_path / "cut" / "Nb5.partial"
    assert json.loads((partial / "progress.json").read_text())["frames"] == 24 and not (tmp_path / "cut" / "Nb5.json").exists()
    monkeypatch.setattr(module, "_save_partial", save)
    with pytest.warns(UserWarning):
        module.main([*options, str(tmp_path / "cut")])
    assert not partial.exists()  # the results hold it all now
    whole, cut = (json.loads((tmp_path / f / "Nb5.json").read_text()) for f in ("whole", "cut"))
    bookkeeping = {"cpu_s", "wall_s", "load_average", "cpu_s_before_resume", "key", "command"}
    assert cut["cpu_s_before_resume"] > 0 and whole["cpu_s_before_resume"] == 0
    for name in sorted(set(whole) - bookkeeping):
        assert cut[name] == whole[name], name  # every frame, spring count and correlator, bit for bit


def test_hop_barrier_and_entanglement_mass_options_set_the_springs():
    module = example()
    default = module.build_scene(module.parse(["--quick"]))
    assert default.slip_springs.hop_rate is None  # the term reads kT/(zeta b^2) from the integrator
    scene = module.build_scene(module.parse(["--quick", "--hop-barrier", "2.3", "--entanglement-mass", "414"]))
    # nu = exp(-A_0) kT/(m gamma b^2), every factor from the melt's own definitions
    melt, b = scene.melt, scene.bond_length.value_in_unit(u.nanometer)
    zeta = (melt.friction * u.AVOGADRO_CONSTANT_NA).value_in_unit(u.gram / u.mole / u.picosecond)  # dalton/ps
    kT = (u.MOLAR_GAS_CONSTANT_R * melt.fluid.temperature).value_in_unit(u.kilojoule_per_mole)
    assert scene.slip_springs.hop_rate == pytest.approx(math.exp(-2.3) * kT / (zeta * b**2), rel=1e-12)
    assert scene.slip_springs.entanglement_mass == pytest.approx(414.0)
    assert "nu=" in scene.slip_springs.describe() and "/ps" in scene.slip_springs.describe()


def test_spring_density_calibration_recovers_a_linear_modulus(tmp_path):
    """G = 0.3 + 0.25 s MPa at every lag: the fit returns both, and 2.6 MPa needs s = 9.2 springs, M_e = M/18.4."""
    module = load_script("examples", "spring_density")
    t = np.geomspace(100.0, 2e5, 60)  # ps
    folders = []
    for k, s in enumerate([5.3, 10.4, 16.1]):
        folder = tmp_path / f"run{k}"
        folder.mkdir()
        g = (0.3 + 0.25 * s) / module.MPA
        run = {"g_times_ps": t.tolist(), "G": [g] * len(t), "G_error": [0.1 * g] * len(t), "springs_per_chain": [s, 0.01],
               "target_springs_per_chain": s, "molar_mass": 8977.0,
               "steps": 60000, "dt_ps": 15.84, "tau1_ps": 1.56e5}
        (folder / "Nb20.json").write_text(json.dumps(run))
        folders.append(str(folder))
    result = module.main([*folders, "--out", str(tmp_path / "out")])
    assert result["intercept_MPa"][0] == pytest.approx(0.3, abs=1e-9)
    assert result["slope_MPa_per_spring"][0] == pytest.approx(0.25, rel=1e-9)
    assert result["springs_per_chain_at_target"][0] == pytest.approx(9.2, rel=1e-9)
    assert result["entanglement_mass_at_target"][0] == pytest.approx(8977.0 / 18.4, rel=1e-9)
    assert result["entanglement_mass_input"] == pytest.approx([8977.0 / (2 * s) for s in (5.3, 10.4, 16.1)])
    assert "entanglement_mass=" in (tmp_path / "out" / "spring_density.md").read_text()
    with pytest.raises(ValueError, match="fewer than two lags"):
        module.window_mean(json.loads((tmp_path / "run0" / "Nb20.json").read_text()), (1e4, 2e4))


def test_hop_barrier_comparison_reads_each_run_and_compares_with_the_network(tmp_path):
    """Two synthetic runs: one flat at its network's modulus, one t^(-1/2); A_0 and the kMC traffic from each run's own record."""
    module = load_script("examples", "hop_barrier_plateau")
    mpa = module.entangled_melt.MPA
    t = np.geomspace(100.0, 1e6, 80)  # ps
    chains, kT, volume, springs = 60, 3.74, 2353.0, 10.0
    network = (chains * (springs - 1) + 1) * kT / volume  # kJ/mol/nm^3: cycle rank M - n_chains + 1
    folders = []
    for k, (barrier, g) in enumerate([(6.9, np.full(len(t), network)), (0.0, network * (t / 1e4) ** -0.5)]):
        run = {"command": "python examples/entangled_melt.py" + (f" --hop-barrier {barrier}" if barrier else ""),
               "chain_length": 40, "g_times_ps": t.tolist(), "G": g.tolist(), "G_error": (0.05 * g).tolist(),
               "G_rouse": (0.3 * g).tolist(), "springs_per_chain": [springs, 0.0], "chains": chains, "kT": kT,
               "volume_nm3": volume, "steps": 1000, "dt_ps": 15.84, "kmc_counts": {"hops": 1200, "created": 30, "destroyed": 50},
               "d_cm_nm2_ps": [1e-5, 1e-6], "d_rouse_nm2_ps": 1e-4, "lags_ps": t.tolist(), "g3": [(6e-5 * t).tolist(), None]}
        folder = tmp_path / f"run{k}"
        folder.mkdir()
        (folder / "Nb40.json").write_text(json.dumps(run))
        folders.append(str(folder))
    assert module.main([*folders, "--window", "5", "400", "--out", str(tmp_path / "out")]) == 0
    rows = json.loads((tmp_path / "out" / "hop_barrier_plateau.json").read_text())["rows"]
    assert [row["hop_barrier_kT"] for row in rows] == [0.0, 6.9]  # sorted by the barrier each command gave
    steep, flat = rows
    assert flat["network_MPa"][0] == pytest.approx(network * mpa, rel=1e-12)
    assert flat["slope"][0] == pytest.approx(0.0, abs=1e-12) and flat["late_minus_network_sigma"] == pytest.approx(0.0, abs=1e-9)
    assert steep["slope"][0] == pytest.approx(-0.5, abs=0.03)
    assert flat["hops_per_spring_step"] == pytest.approx(1200 / (springs * chains * 1000))
    assert flat["renewals_per_spring_step"] == pytest.approx(40 / (springs * chains * 1000))
    assert flat["window_ns"][0] >= 5 and flat["window_ns"][1] <= 400
    assert flat["g3_slope"] == pytest.approx(1.0, abs=1e-12)
    assert (tmp_path / "out" / "hop_barrier_plateau.png").stat().st_size > 0
    with pytest.raises(ValueError, match="fewer than four lags"):
        module.main([*folders, "--window", "5", "5.01", "--out", str(tmp_path / "out")])


def test_d_cm_is_fitted_only_where_g3_is_diffusive():
    """g3 = 6 D t at three lengths with D ~ M^-1 and a fourth whose g3 ~ t^0.6: the fit keeps the three and returns -1."""
    module, scene = example(), entangled_polyethylene()
    lags = np.arange(1, 401) * 100.0  # ps
    t = np.geomspace(100.0, 4e4, 30)
    results = []
    for nb, power in ((5, 1.0), (10, 1.0), (20, 1.0), (40, 0.6)):
        d = 1e-3 / nb
        g3 = 6 * d * lags**power
        results.append({
            "chain_length": nb, "molar_mass": 448.9 * nb, "lags_ps": lags, "g3": (g3, 0.01 * g3),
            "g1": (g3, 0.01 * g3), "g1_rouse": g3, "tau1_ps": 1e3 * nb**2, "zeta": 2.0e4, "b_nm": 2.32, "kT": 3.74,
            "d_cm_nm2_ps": [d if power == 1.0 else 0.01 * d, 0.01 * d], "tau_d_ps": [1e3, 10.0], "tau_d_reached": False,
            "viscosity_kj_mol_nm3_ps": [1.0, 0.1], "g_times_ps": t, "G": np.full(len(t), 0.5), "G_error": np.full(len(t), 0.05),
            "G_rouse": np.full(len(t), 0.2), "springs_per_chain": (0.0, 0.0), "chains": 10, "volume_nm3": 1e3,
        })  # fmt: skip
    assert module.g3_fit_slope(results[0]) == pytest.approx(1.0, abs=1e-12)
    assert module.g3_fit_slope(results[-1]) == pytest.approx(0.6, abs=1e-12)
    summary = module.summarise(scene, results)
    assert summary["diffusive_chain_lengths"] == [5, 10, 20]
    assert summary["D_cm_exponent_all"][0] == pytest.approx(-1.0, abs=1e-9)  # the sub-diffusive run's D (100x low) left out


def test_frozen_network_modulus_of_springs_in_series_round_the_box():
    """Two beads joined twice, once directly and once through the periodic image along x: springs in series
    round the box, so a shear with gradient x costs k1 k2/(k1 + k2) (gamma L)^2 / 2, G_x = L^2 k1 k2/(k1 + k2)/V."""
    module = load_script("examples", "frozen_network")
    box, k1, k2 = 5.0, 2.0, 3.0
    i, j = np.array([0, 1]), np.array([1, 0])
    k = np.array([k1, k2])
    image = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    g = module.exact_modulus(2, box, i, j, k, image)
    assert g[0] == pytest.approx(box**2 * k1 * k2 / (k1 + k2) / box**3, rel=1e-12)
    assert g[1] == pytest.approx(0.0, abs=1e-12) and g[2] == pytest.approx(0.0, abs=1e-12)  # no winding along y, z


def test_frozen_network_quick(tmp_path):
    """--quick: the three routes run, and frozen springs do not move (the loading Simulation's own hop rate)."""
    module = load_script("examples", "frozen_network")
    assert module.main(["--quick", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "frozen_network.json").read_text())
    assert result["kmc_moves_while_frozen"] == 0 and result["springs"] > 0
    assert len(result["exact_modulus_MPa"]) == 3 and all(v > 0 for v in result["exact_modulus_MPa"])
    assert result["harmonic_late_MPa"] is not None and result["model_late_MPa"] is not None
    assert (tmp_path / "frozen_network.png").exists()


def test_step_strain_melt_quick_resumes_its_replicas_and_combines_runs(tmp_path):
    """--quick: replicas are saved one by one and a rerun reads them back; --combine merges two runs' replicas."""
    module = load_script("examples", "step_strain_melt")
    first, second = tmp_path / "seed1", tmp_path / "seed2"
    assert module.main(["--quick", "--out", str(first)]) == 0
    kept = json.loads((first / "replica_1.json").read_text())
    (first / "replica_1.json").write_text(json.dumps({**kept, "G_MPa": [7.0] * len(kept["G_MPa"])}))  # marks a saved replica
    assert module.main(["--quick", "--out", str(first)]) == 0  # the rerun measures nothing again
    assert json.loads((first / "run.json").read_text())["replicas"][1]["G_MPa"][0] == 7.0
    assert module.main(["--quick", "--seed", "2", "--out", str(second)]) == 0
    merged = tmp_path / "merged"
    assert module.main(["--combine", str(first), str(second), "--out", str(merged)]) == 0
    result = json.loads((merged / "step_strain.json").read_text())
    assert result["n_replicas"] == 4 and len(result["runs"]) == 2
    assert result["t_ps"][0] == 0.0 and all(np.isfinite(result["G_MPa"])) and result["G_MPa"][0] > 0
    assert result["network_MPa"] > 0 and (merged / "step_strain.png").exists()
    assert "| window [ns] | G [MPa] | log-slope from the window before |" in (merged / "step_strain.md").read_text()
    assert module.main(["--table", str(merged), "--out", str(tmp_path / "table")]) == 0
    table = json.loads((tmp_path / "table" / "viscosity.json").read_text())
    assert table["rows"][0]["eta0_Pa_s"]["value"] > 0 and table["exponent"] is None  # one chain length: no power law


def test_elongation_modulus_of_a_frozen_network_against_its_strained_minimum_energy():
    """A random periodic harmonic network: the paired step strain read from the minimum energy of the strained
    network (least squares over the node positions, box and winding images scaled) equals elongation_modulus of
    exact_modulus, along each axis. Independent of both: no Laplacian, no closed form of the stress."""
    module = load_script("examples", "step_strain_melt")
    frozen = load_script("examples", "frozen_network")
    rng = np.random.default_rng(4)
    n, box = 12, np.array([5.0, 6.0, 7.0])
    i, j = rng.integers(0, n, 40), rng.integers(0, n, 40)
    keep = i != j
    i, j = i[keep], j[keep]
    k = rng.uniform(1.0, 3.0, len(i))
    image = rng.integers(-1, 2, (len(i), 3)).astype(float)
    volume = float(np.prod(box))

    def minimum_energy(scale):
        # E = sum_e k_e |x_i - x_j + L n_e|^2 / 2 at the best x, per axis a linear least-squares problem
        total = 0.0
        for a in range(3):
            rows = np.zeros((len(i), n))
            rows[np.arange(len(i)), i], rows[np.arange(len(i)), j] = 1.0, -1.0
            target = -scale[a] * box[a] * image[:, a]
            x = np.linalg.lstsq(rows * np.sqrt(k)[:, None], target * np.sqrt(k), rcond=None)[0]
            total += 0.5 * np.sum(k * (rows @ x - target) ** 2)
        return total

    def normal_difference(axis, eps, h=1e-5):
        scale = np.full(3, np.exp(-eps / 2))
        scale[axis] = np.exp(eps)
        sigma = []
        for a in range(3):  # sigma_aa = lambda_a dE/dlambda_a / V
            up, down = scale.copy(), scale.copy()
            up[a] *= 1 + h
            down[a] *= 1 - h
            sigma.append((minimum_energy(up) - minimum_energy(down)) / (2 * h) / volume)
        across = [b for b in range(3) if b != axis]
        return sigma[axis] - (sigma[across[0]] + sigma[across[1]]) / 2

    g_axes = frozen.exact_modulus(n, box, i, j, k, image)
    eps = 1e-3
    for axis in range(3):
        read = (normal_difference(axis, eps) - normal_difference(axis, -eps)) / (6 * eps)
        assert read == pytest.approx(module.elongation_modulus(g_axes, axis), rel=1e-5)


def test_spring_image_changes_quick(tmp_path):
    """--quick: frozen springs make no kMC move, and the count of minimum-image jumps is written."""
    module = load_script("examples", "spring_image_changes")
    assert module.main(["--quick", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "spring_images.json").read_text())
    assert result["kmc_moves_while_frozen"] == 0 and result["springs"] > 0 and result["minimum_image_jumps"] >= 0
    assert "minimum image would have made" in (tmp_path / "spring_images.md").read_text()


def _two_exponential_run(times_steps, dt, a=3.0, tau_fast=30.0, b=1.5, tau_slow=4000.0):
    """An entangled_melt.py record whose G(t) = a exp(-t/tau_fast) + b exp(-t/tau_slow) at the given lags (steps)."""
    t = np.asarray(times_steps, float) * dt
    g = a * np.exp(-t / tau_fast) + b * np.exp(-t / tau_slow)
    eta = a * tau_fast + b * tau_slow
    return {"chain_length": 5, "steps": 40000, "dt_ps": dt, "g_times_ps": t.tolist(), "G": g.tolist(), "G_error": (0.02 * g).tolist(),
            "viscosity_kj_mol_nm3_ps": [eta, 0.1 * eta], "d_cm_nm2_ps": [6e-5, 3e-6], "tau_d_ps": [1.2e4, 130.0],
            "machine": "test", "cpu_s": 1.0}


def test_stress_interval_check_measures_the_coarse_trapezoids_error(tmp_path):
    """G = 3 e^(-t/30 ps) + 1.5 e^(-t/4 ns), dt = 1 ps: the coarse (50-step) trapezoids' excess over the exact
    integral, interval by interval, in closed form; the fine lags (every step to 16, then doubling) resolve it."""
    module = load_script("examples", "stress_interval")
    dt, a, tau_f, b, tau_s = 1.0, 3.0, 30.0, 1.5, 4000.0
    fine_steps = np.r_[np.arange(16), np.concatenate([np.arange(16, 32, 2) * 2**k for k in range(8)])]
    # with the coarse lags among the fine ones, so that the trapezoid's ends are G itself, not interpolated
    fine = _two_exponential_run(np.unique(np.r_[fine_steps, np.arange(0, 2000, 50)]), dt)
    coarse = _two_exponential_run(np.arange(0, 2000, 50), dt)
    paths = [tmp_path / "fine.json", tmp_path / "coarse.json"]
    for run, path in zip((fine, coarse), paths):
        path.write_text(json.dumps(run))
    result = module.main(["--fine", str(paths[0]), "--coarse", str(paths[1]), "--out", str(tmp_path / "out")])
    rows = result["intervals"]
    # resolved while the fine lags have a point strictly inside the 50-step interval: spacing 2^k x 2 < 50 up to 512 steps
    assert [r["from_ps"] for r in rows] == [50.0 * k for k in range(len(rows))] and rows[-1]["to_ps"] > 500

    def exact(lo, hi):
        return a * tau_f * (math.exp(-lo / tau_f) - math.exp(-hi / tau_f)) + b * tau_s * (math.exp(-lo / tau_s) - math.exp(-hi / tau_s))

    def g(t):
        return a * math.exp(-t / tau_f) + b * math.exp(-t / tau_s)

    for r in rows:
        lo, hi = r["from_ps"], r["to_ps"]
        assert r["trapezoid"] == pytest.approx(0.5 * (hi - lo) * (g(lo) + g(hi)), rel=1e-12)
        # the fine trapezoids' own error: (hi - lo) h^2 max|G''| / 12, h the largest fine spacing inside
        h = max(np.diff(sorted({lo, hi, *[t for t in fine["g_times_ps"] if lo < t < hi]})))
        curvature = a / tau_f**2 * math.exp(-lo / tau_f) + b / tau_s**2 * math.exp(-lo / tau_s)
        assert abs(r["resolved"] - exact(lo, hi)) <= (hi - lo) * h**2 * curvature / 12 * (1 + 1e-9)
    # the first interval, by hand: 25 (a (1 + e^-5/3) + b (1 + e^-1/80)) = 163.700 against 90 (1 - e^-5/3)
    # + 6000 (1 - e^-1/80) = 73.001 + 74.533: an excess of 16.17, 11 % of the interval, most of the total
    first = rows[0]["trapezoid"] - exact(0.0, 50.0)
    assert first == pytest.approx(16.17, abs=0.01) and first > 0.6 * result["difference_total"] > 0
    assert result["same_trajectory"] and result["stress_intervals"] == [1, 50]
    assert (tmp_path / "out" / "short_times.png").stat().st_size > 0
    assert "+- " in (tmp_path / "out" / "quadrature.md").read_text()
    coarse["tau_d_ps"] = [1.3e4, 130.0]  # another trajectory
    paths[1].write_text(json.dumps(coarse))
    assert not module.main(["--fine", str(paths[0]), "--coarse", str(paths[1]), "--out", str(tmp_path / "out")])["same_trajectory"]
    with pytest.raises(ValueError, match="every 50 steps, --coarse every 1"):
        module.main(["--fine", str(paths[1]), "--coarse", str(paths[0]), "--out", str(tmp_path / "out")])


def test_the_summary_names_each_machine_with_its_chain_lengths():
    module = example()
    same = [{"machine": "A", "chain_length": 5}, {"machine": "A", "chain_length": 10}]
    assert module.machine_line(same) == "Machine: A"
    mixed = same + [{"machine": "B", "chain_length": 40}]
    assert module.machine_line(mixed) == "Machines: A (Nb = 5, 10); B (Nb = 40)"
