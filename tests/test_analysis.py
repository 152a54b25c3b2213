"""Tests of openmm_kernelbd.analysis: each estimator against a naive loop on seeded data
and against analytic cases (AR(1) series, ideal-gas NPT volumes, free Brownian motion,
uniformly random points)."""

import math

import mdtraj
import numpy as np
import openmm.unit as u
import pytest
from scipy.signal import lfilter

from openmm_kernelbd import analysis
from openmm_kernelbd.analysis import Estimate

EXACT = 1e-10  # relative tolerance where fast and naive paths do the same arithmetic
Z_MAX = 3.0  # a seeded estimate must lie within 3 of its own standard errors of the truth
REL_PHYSICS = 0.05  # ...and within 5 % of it: the brief's bar for D and kappa
REL_G = 0.20  # statistical inefficiency from 1e5 AR(1) samples: its own scatter is ~3 %
RDF_FLAT = 0.05  # g(r) of random points beyond 0.5 nm: counting noise per bin is <= 1 %


def ar1(rng, phi, n, replicas=None):
    """Stationary AR(1) series x_t = phi x_(t-1) + e_t, e ~ N(0, 1); var = 1/(1 - phi^2)."""
    noise = rng.standard_normal(n if replicas is None else (replicas, n))
    noise[..., 0] /= math.sqrt(1.0 - phi**2)  # start in the stationary distribution
    return lfilter([1.0], [1.0, -phi], noise, axis=-1)


def ar1_inefficiency(phi):
    return (1.0 + phi) / (1.0 - phi)


def make_trajectory(xyz, box_nm, time_ps):
    """mdtraj Trajectory of unbonded argon atoms in a cubic box."""
    topology = mdtraj.Topology()
    residue = topology.add_residue("AR", topology.add_chain())
    for _ in range(xyz.shape[1]):
        topology.add_atom("Ar", mdtraj.element.argon, residue)
    n_frames = xyz.shape[0]
    return mdtraj.Trajectory(
        xyz,
        topology,
        time=time_ps,
        unitcell_lengths=np.full((n_frames, 3), box_nm),
        unitcell_angles=np.full((n_frames, 3), 90.0),
    )


def brownian_positions(rng, n_frames, n_atoms, diffusion, dt):
    """Free Brownian motion x += sqrt(2 D dt) xi, shape (n_frames, n_atoms, 3), nm."""
    steps = math.sqrt(2.0 * diffusion * dt) * rng.standard_normal((n_frames - 1, n_atoms, 3))
    start = rng.uniform(0.0, 3.0, (1, n_atoms, 3))
    return np.concatenate([start, start + np.cumsum(steps, axis=0)])


# ---------------------------------------------------------------- constants and Estimate


def test_bar_conversion_matches_openmm_units():
    pressure = 1.0 * u.kilojoule_per_mole / u.nanometer**3 / u.AVOGADRO_CONSTANT_NA
    assert analysis.BAR_PER_KJ_MOL_NM3 == pytest.approx(pressure.value_in_unit(u.bar), rel=1e-12)
    assert round(analysis.BAR_PER_KJ_MOL_NM3, 4) == 16.6054


def test_gas_constant_matches_openmm_units():
    r = (u.BOLTZMANN_CONSTANT_kB * u.AVOGADRO_CONSTANT_NA).value_in_unit(
        u.kilojoule_per_mole / u.kelvin
    )
    assert analysis.MOLAR_GAS_CONSTANT == pytest.approx(r, rel=1e-12)


def test_estimate_str_rounds_to_two_digits_of_error():
    assert str(Estimate(1.02341, 0.00123)) == "1.0234 ± 0.0012"
    assert str(Estimate(123456.0, 560.0)) == "(1.2346 ± 0.0056)e+05"
    assert str(Estimate(2.5, 0.0)) == "2.5 ± 0"


def test_estimate_ratio_scales_error():
    ratio = Estimate(10.0, 0.5).ratio_to(-4.0)
    assert (ratio.value, ratio.error) == (-2.5, 0.125)
    with pytest.raises(ValueError, match="non-zero"):
        Estimate(1.0, 0.1).ratio_to(0.0)


def test_estimate_rejects_negative_error():
    with pytest.raises(ValueError, match="non-negative"):
        Estimate(1.0, -0.1)


# ---------------------------------------------------------------- time series


def naive_inefficiency(x):
    """g = 1 + 2 sum_t (1 - t/N) C(t) by explicit loops, stopped at the first C(t) <= 0."""
    n = len(x)
    dx = [v - sum(x) / n for v in x]
    variance = sum(d * d for d in dx) / n
    g = 1.0
    for t in range(1, n):
        c = sum(dx[i] * dx[i + t] for i in range(n - t)) / (n - t) / variance
        if c <= 0.0:
            break
        g += 2.0 * (1.0 - t / n) * c
    return max(1.0, g)


def test_statistical_inefficiency_matches_naive_loop():
    x = ar1(np.random.default_rng(0), 0.7, 200)
    assert analysis.statistical_inefficiency(x) == pytest.approx(naive_inefficiency(x), rel=EXACT)


def test_statistical_inefficiency_of_ar1_and_special_cases():
    rng = np.random.default_rng(1)
    for phi in (0.5, 0.8):
        g = analysis.statistical_inefficiency(ar1(rng, phi, 100_000))
        assert g == pytest.approx(ar1_inefficiency(phi), rel=REL_G)
    assert analysis.statistical_inefficiency(rng.standard_normal(10_000)) < 1.2
    assert analysis.statistical_inefficiency(np.full(50, 3.0)) == 1.0


def test_block_average_matches_naive_blocks():
    x = np.random.default_rng(2).standard_normal(103)
    n_blocks, length = 7, 103 // 7
    kept = x[103 - n_blocks * length :]  # the leftover is dropped from the start
    means = [kept[b * length : (b + 1) * length].mean() for b in range(n_blocks)]
    expected_error = np.std(means, ddof=1) / math.sqrt(n_blocks)
    result = analysis.block_average(x, n_blocks=n_blocks)
    assert result.value == pytest.approx(np.mean(means), rel=EXACT)
    assert result.error == pytest.approx(expected_error, rel=EXACT)


def test_block_average_error_covers_truth_for_ar1():
    """Over 300 seeded AR(1) replicas the 2-sigma interval covers the true mean (0) about
    95 % of the time, and the mean error bar is close to the exact standard error."""
    phi, n = 0.8, 20_000
    series = ar1(np.random.default_rng(3), phi, n, replicas=300)
    estimates = [analysis.block_average(x) for x in series]
    values = np.array([e.value for e in estimates])
    errors = np.array([e.error for e in estimates])
    exact_sem = math.sqrt(ar1_inefficiency(phi) / (1.0 - phi**2) / n)
    coverage = np.mean(np.abs(values) < 2.0 * errors)
    assert 0.88 < coverage < 0.99  # nominal 0.954; binomial scatter ~0.012
    assert 0.85 < errors.mean() / exact_sem < 1.10  # blocks of 4 g: ~6 % low by design


def test_block_average_warns_when_too_short_for_blocks():
    x = ar1(np.random.default_rng(4), 0.95, 100)
    with pytest.warns(UserWarning, match="too short"):
        result = analysis.block_average(x)
    assert result.error > 0.0


def transient_series(rng, n=5000, amplitude=10.0, decay=100.0):
    """Exponential transient amplitude*exp(-t/decay) on top of AR(1) noise (phi = 0.5)."""
    return amplitude * np.exp(-np.arange(n) / decay) + ar1(rng, 0.5, n)


def test_detect_equilibration_finds_end_of_transient():
    x = transient_series(np.random.default_rng(5))
    t0 = analysis.detect_equilibration(x)
    # The transient falls below the noise (std 1.15) at t ~ 230 and below 1 % of its
    # amplitude at t ~ 460; N_eff maximization cuts near there, not at 0 nor late.
    assert 150 <= t0 <= 1000
    kept = analysis.block_average(x[t0:])
    assert abs(kept.value) < Z_MAX * kept.error
    assert analysis.detect_equilibration(ar1(np.random.default_rng(6), 0.5, 5000)) < 500


def test_equilibrium_density_removes_transient_bias():
    n_true = 33.0  # nm^-3; a start 0.5 nm^-3 too dense relaxing over 300 frames, noise 0.06
    density = n_true + transient_series(np.random.default_rng(7), amplitude=10.0, decay=300.0) / 20
    result = analysis.equilibrium_density(density)
    assert abs(result.value - n_true) < Z_MAX * result.error
    with pytest.warns(UserWarning, match="too short"):  # the transient inflates g
        uncut = analysis.equilibrium_density(density, equilibration_start=0)
    assert abs(uncut.value - n_true) > Z_MAX * result.error  # the cut is what fixes it


# ---------------------------------------------------------------- compressibility


def ideal_gas_volumes(rng, n_particles, temperature, pressure, n_samples):
    """NPT ideal-gas volumes: p(V) ~ V^N exp(-P V/kT), i.e. Gamma(N + 1, scale = kT/P)."""
    kT = analysis.MOLAR_GAS_CONSTANT * temperature
    return rng.gamma(n_particles + 1, kT / pressure, n_samples)


def test_ideal_gas_volume_fluctuations_give_one_over_pressure():
    temperature = 300.0
    pressure = 1.0 / analysis.BAR_PER_KJ_MOL_NM3  # 1 bar in kJ/mol/nm^3
    n_samples = 20_000
    volumes = ideal_gas_volumes(np.random.default_rng(8), 1000, temperature, pressure, n_samples)
    kappa = analysis.compressibility_from_volume_fluctuations(volumes, temperature)
    exact = 1.0 / pressure  # 1/(n kT) for the ideal gas
    assert abs(kappa.value - exact) < Z_MAX * kappa.error
    assert kappa.value == pytest.approx(exact, rel=REL_PHYSICS)
    # relative error of a variance from M independent near-normal samples: sqrt(2/M)
    assert kappa.error / exact == pytest.approx(math.sqrt(2.0 / n_samples), rel=0.25)


def test_volume_fluctuations_match_naive_jackknife():
    temperature = 450.0
    kT = analysis.MOLAR_GAS_CONSTANT * temperature
    volumes = ideal_gas_volumes(np.random.default_rng(9), 100, temperature, 0.06, 53)
    kappa = analysis.compressibility_from_volume_fluctuations(
        volumes, temperature, equilibration_start=0, n_blocks=5
    )
    assert kappa.value == pytest.approx(np.var(volumes, ddof=1) / (kT * volumes.mean()), rel=EXACT)
    kept = volumes[53 - 5 * 10 :].reshape(5, 10)
    leave_one_out = []
    for b in range(5):
        rest = np.delete(kept, b, axis=0).ravel()
        leave_one_out.append(np.var(rest, ddof=1) / (kT * rest.mean()))
    spread = np.sum((np.array(leave_one_out) - np.mean(leave_one_out)) ** 2)
    assert kappa.error == pytest.approx(math.sqrt(4 / 5 * spread), rel=EXACT)


def test_two_pressures_recover_exponential_density():
    n0, kappa = 33.0, 4.888e-4  # nm^-3; nm^3 mol/kJ (HDPE-like kappa_r = 4.888 GPa^-1)
    atm = 1.01325 / analysis.BAR_PER_KJ_MOL_NM3
    p1, p2 = 1.0 * atm, 5.0 * atm
    n1 = Estimate(n0 * math.exp(kappa * p1), 0.01)
    n2 = Estimate(n0 * math.exp(kappa * p2), 0.02)
    result = analysis.compressibility_from_two_pressures(n1, n2, p1, p2)
    assert result.value == pytest.approx(kappa, rel=EXACT)
    # first-order propagation against the Monte Carlo spread of the same formula
    rng = np.random.default_rng(10)
    s1 = rng.normal(n1.value, n1.error, 50_000)
    s2 = rng.normal(n2.value, n2.error, 50_000)
    spread = np.std((np.log(s2) - np.log(s1)) / (p2 - p1))
    assert result.error == pytest.approx(spread, rel=0.02)  # MC scatter ~0.3 %


# ---------------------------------------------------------------- diffusion


def naive_msd(positions):
    n_frames, n_atoms, _ = positions.shape
    msd = np.zeros(n_frames)
    for lag in range(1, n_frames):
        total = 0.0
        for t in range(n_frames - lag):
            for i in range(n_atoms):
                total += np.sum((positions[t + lag, i] - positions[t, i]) ** 2)
        msd[lag] = total / ((n_frames - lag) * n_atoms)
    return msd


def test_msd_matches_naive_double_loop():
    positions = np.random.default_rng(11).normal(size=(9, 4, 3))
    lags, msd = analysis.mean_squared_displacement(positions, timestep_ps=0.5)
    np.testing.assert_allclose(lags, 0.5 * np.arange(9))
    np.testing.assert_allclose(msd, naive_msd(positions), rtol=EXACT, atol=1e-12)


def test_free_brownian_particles_give_input_diffusion():
    diffusion, dt = 0.05, 0.1  # nm^2/ps, ps between frames
    positions = brownian_positions(np.random.default_rng(12), 400, 2000, diffusion, dt)
    result = analysis.self_diffusion(positions, dt)
    assert abs(result.value - diffusion) < Z_MAX * result.error
    assert result.value == pytest.approx(diffusion, rel=REL_PHYSICS)

    trajectory = make_trajectory(positions.astype(np.float32), 100.0, dt * np.arange(400))
    from_trajectory = analysis.self_diffusion(trajectory)  # frame interval from traj.time
    assert from_trajectory.value == pytest.approx(result.value, rel=1e-4)  # float32 storage


def test_einstein_diffusion_units():
    temperature, mass, gamma = 450.0, 448.85, 2.5  # K, amu, 1/ps
    expected = (u.MOLAR_GAS_CONSTANT_R * temperature * u.kelvin) / (
        mass * u.amu * gamma / u.picosecond
    )
    d = analysis.einstein_diffusion(temperature, mass * gamma)
    assert d == pytest.approx(expected.value_in_unit(u.nanometer**2 / u.picosecond), rel=1e-12)


# ---------------------------------------------------------------- g(r)


def test_rdf_of_random_points_is_flat_and_matches_naive_histogram():
    rng = np.random.default_rng(13)
    box, n_atoms, n_frames, r_max, n_bins = 3.0, 300, 20, 1.4, 14
    xyz = rng.uniform(0.0, box, (n_frames, n_atoms, 3)).astype(np.float32)
    trajectory = make_trajectory(xyz, box, np.arange(n_frames))
    r, g = analysis.radial_distribution(trajectory, r_max, n_bins)
    np.testing.assert_allclose(r, (np.arange(n_bins) + 0.5) * r_max / n_bins, rtol=1e-12)
    assert np.all(np.abs(g[r > 0.5] - 1.0) < RDF_FLAT)

    i, j = np.triu_indices(n_atoms, k=1)
    d = xyz[:, i].astype(np.float64) - xyz[:, j]
    d -= box * np.round(d / box)  # minimum image
    counts, edges = np.histogram(np.linalg.norm(d, axis=2), bins=n_bins, range=(0.0, r_max))
    shells = 4.0 / 3.0 * np.pi * np.diff(edges**3)
    naive = counts / (n_frames * len(i) / box**3 * shells)
    np.testing.assert_allclose(g, naive, rtol=1e-3)  # float32 distances at bin edges


def test_rdf_chunks_give_the_same_answer(monkeypatch):
    rng = np.random.default_rng(14)
    xyz = rng.uniform(0.0, 2.0, (6, 50, 3)).astype(np.float32)
    trajectory = make_trajectory(xyz, 2.0, np.arange(6))
    trajectory.unitcell_lengths[3:] = 2.2  # volumes differ between chunks
    _, whole = analysis.radial_distribution(trajectory, 1.0, 10)
    monkeypatch.setattr(analysis.structure, "RDF_MAX_DISTANCES_PER_CHUNK", 2 * 50 * 49 // 2)
    _, chunked = analysis.radial_distribution(trajectory, 1.0, 10)
    np.testing.assert_allclose(chunked, whole, rtol=EXACT)


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: analysis.statistical_inefficiency(np.ones(5)), "too short"),
        (lambda: analysis.block_average(np.ones((10, 2))), "one-dimensional"),
        (lambda: analysis.block_average([1.0] * 9 + [np.nan]), "NaN"),
        (lambda: analysis.block_average(np.ones(20), n_blocks=1), "at least 2"),
        (lambda: analysis.detect_equilibration(np.ones(15)), "too short to detect"),
        (lambda: analysis.equilibrium_density(-np.ones(20)), "positive"),
        (lambda: analysis.equilibrium_density(np.ones(20), equilibration_start=15), "leave"),
        (
            lambda: analysis.compressibility_from_volume_fluctuations(np.ones(20), 0.0),
            "temperature_K",
        ),
        (
            lambda: analysis.compressibility_from_two_pressures(
                Estimate(1.0, 0.1), Estimate(1.1, 0.1), 2.0, 2.0
            ),
            "must differ",
        ),
        (
            lambda: analysis.compressibility_from_two_pressures(1.0, Estimate(1.1, 0.1), 1.0, 2.0),
            "must be an Estimate",
        ),
        (
            lambda: analysis.mean_squared_displacement(np.zeros((10, 3)), 1.0),
            r"\(n_frames, n_atoms, 3\)",
        ),
        (lambda: analysis.mean_squared_displacement(np.zeros((10, 2, 3))), "timestep_ps"),
        (lambda: analysis.self_diffusion(np.zeros((5, 10, 3)), 1.0), "fit window"),
        (lambda: analysis.self_diffusion(np.zeros((50, 3, 3)), 1.0), "n_groups"),
        (
            lambda: analysis.self_diffusion(np.zeros((50, 10, 3)), 1.0, fit_start_fraction=0.6),
            "fit_start_fraction < fit_end_fraction",
        ),
        (lambda: analysis.einstein_diffusion(300.0, -1.0), "friction"),
    ],
)
def test_bad_input_raises_clear_error(call, message):
    with pytest.raises((ValueError, TypeError), match=message):
        call()


def test_wrapped_trajectory_is_rejected():
    box = 2.0
    positions = brownian_positions(np.random.default_rng(15), 50, 20, 0.5, 1.0)
    wrapped = np.mod(positions, box).astype(np.float32)
    with pytest.raises(ValueError, match="look wrapped"):
        analysis.self_diffusion(make_trajectory(wrapped, box, np.arange(50.0)))


def test_rdf_rejects_range_beyond_half_box_and_missing_cell():
    xyz = np.zeros((1, 2, 3), dtype=np.float32)
    trajectory = make_trajectory(xyz, 2.0, [0.0])
    with pytest.raises(ValueError, match="half the shortest box edge"):
        analysis.radial_distribution(trajectory, 1.5, 10)
    trajectory.unitcell_vectors = None
    with pytest.raises(ValueError, match="no unit cell"):
        analysis.radial_distribution(trajectory, 0.5, 10)
