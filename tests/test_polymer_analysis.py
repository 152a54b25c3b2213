"""Chain analysis and the Rouse closed forms against chains simulated in numpy.

The simulated chains are the discrete Rouse model itself (springs k = 3 kT/b^2,
Euler-Maruyama in numpy, kT = zeta = b = 1), so the closed forms of ``rouse``
and the estimators of ``polymer_analysis`` are checked against each other
from two independent directions.
"""

import math

import mdtraj
import numpy as np
import openmm.app as app
import pytest

from openmm_kernelbd.analysis import polymers as polymer_analysis

from openmm_kernelbd.analysis import rouse
from openmm_kernelbd.chains import add_chain_topology

N_BEADS = 10
N_CHAINS = 100


def trajectory(xyz, chain_length):
    top = add_chain_topology(app.Topology(), xyz.shape[1], chain_length)
    return mdtraj.Trajectory(xyz.astype(np.float32), mdtraj.Topology.from_openmm(top))


def gaussian_chains(n_samples, n_beads, rng):
    """Ideal chains: cumulative sums of N(0, 1/3) steps, so <bond^2> = b^2 = 1."""
    steps = rng.normal(0.0, 1.0 / math.sqrt(3.0), (n_samples, n_beads - 1, 3))
    return np.concatenate([np.zeros((n_samples, 1, 3)), np.cumsum(steps, axis=1)], axis=1)


@pytest.fixture(scope="module")
def rouse_run():
    """100 Rouse chains of 10 beads, 27 000 Euler steps of dt = 0.005, a frame every 10 steps."""
    rng = np.random.default_rng(2024)
    dt, every, n_frames = 0.005, 10, 2700
    x = gaussian_chains(N_CHAINS, N_BEADS, rng)  # an equilibrium start
    frames = np.empty((n_frames, N_CHAINS * N_BEADS, 3))
    k = 3.0  # 3 kT/b^2
    for f in range(n_frames):
        for _ in range(every):
            bond = np.diff(x, axis=1)
            force = np.zeros_like(x)
            force[:, :-1] += k * bond
            force[:, 1:] -= k * bond
            x = x + dt * force + math.sqrt(2.0 * dt) * rng.normal(size=x.shape)
        frames[f] = x.reshape(-1, 3)
    return trajectory(frames, N_BEADS), dt * every, dt


def test_sizes_and_mode_amplitudes_of_ideal_chains():
    rng = np.random.default_rng(7)
    chains = gaussian_chains(20000, N_BEADS, rng)  # as 10 frames of 2000 independent chains
    traj = trajectory(chains.reshape(10, -1, 3), N_BEADS)
    ree2 = polymer_analysis.compute_end_to_end_squared(traj).ravel()
    rg2 = polymer_analysis.compute_gyration_squared(traj).ravel()
    for sample, exact in ((ree2, rouse.end_to_end_squared(N_BEADS, 1.0)), (rg2, rouse.gyration_squared(N_BEADS, 1.0))):
        assert abs(sample.mean() - exact) < 4 * sample.std() / math.sqrt(len(sample))
    p = np.arange(1, N_BEADS)
    x = polymer_analysis.compute_rouse_modes(traj, p).reshape(-1, len(p), 3)  # (samples, modes, 3)
    power = np.sum(x**2, axis=2)
    exact = rouse.mode_amplitude_squared(p, N_BEADS, 1.0)
    assert np.all(np.abs(power.mean(axis=0) - exact) < 4 * power.std(axis=0) / math.sqrt(len(power)))
    # Independent modes: their cross-correlation vanishes.
    assert abs(np.mean(np.sum(x[:, 0] * x[:, 1], axis=1))) < 4 * math.sqrt(exact[0] * exact[1] / len(x))


def test_centre_of_mass_is_mode_zero():
    rng = np.random.default_rng(3)
    traj = trajectory(rng.normal(size=(4, 6 * N_BEADS, 3)), N_BEADS)
    assert np.allclose(polymer_analysis.compute_rouse_modes(traj, [0])[:, :, 0], polymer_analysis.compute_center_of_mass(traj), atol=1e-6)


def test_rouse_relaxation_times_of_simulated_chains(rouse_run):
    traj, frame, dt = rouse_run
    modes = [1, 2, 3]
    measured = polymer_analysis.rouse_relaxation_times(traj, frame, modes)
    for p, estimate in zip(modes, measured):
        tau = rouse.relaxation_time(p, N_BEADS, 1.0, 1.0, 1.0)
        euler = -dt / math.log(1.0 - dt / tau)  # the decay time of the Euler-discretised mode
        assert 0 < estimate.error < 0.05 * tau
        assert abs(estimate.value - euler) < 4 * estimate.error, (p, estimate, euler)


def test_centre_of_mass_and_monomer_msd_of_simulated_chains(rouse_run):
    traj, frame, dt = rouse_run
    d = polymer_analysis.chain_diffusion(traj, frame)
    assert abs(d.value - rouse.center_of_mass_diffusion(N_BEADS, 1.0, 1.0)) < 4 * d.error
    lags, msd = polymer_analysis.chain_center_of_mass_msd(traj, frame)
    assert msd[200] == pytest.approx(6 * rouse.center_of_mass_diffusion(N_BEADS, 1.0, 1.0) * lags[200], rel=0.1)
    # Monomer MSD at lags inside tau_1 = 3.4: per-chain-group curves give the error.
    from openmm_kernelbd.analysis import mean_squared_displacement

    lags, msd = mean_squared_displacement(traj, frame)
    groups = np.array([mean_squared_displacement(traj.xyz[:, g], frame)[1]
                       for g in np.array_split(np.arange(traj.n_atoms), 10)])
    assert np.all(np.abs(msd[1:100] - euler_monomer_msd(lags[1:100], dt)) < 4 * groups[:, 1:100].std(axis=0, ddof=1) / math.sqrt(len(groups)))
    # rouse.monomer_msd is the dt -> 0 limit of the same sum (Euler's bias is O(dt/tau_(N-1))).
    assert rouse.monomer_msd(lags[1:100], N_BEADS, 1.0, 1.0, 1.0) == pytest.approx(euler_monomer_msd(lags[1:100], 1e-6), rel=1e-5)


def euler_monomer_msd(t, dt):
    """rouse.monomer_msd for Euler steps dt: mode p decays as (1 - a)^(t/dt), a = dt/tau_p, with
    its variance raised by 1/(1 - a/2); written out here, not taken from ``rouse``."""
    p = np.arange(1, N_BEADS)
    sin2 = np.sin(p * np.pi / (2 * N_BEADS)) ** 2
    a = dt * 12.0 * sin2  # dt/tau_p with kT = zeta = b = 1
    amplitude = 1.0 / (8 * N_BEADS * sin2) / (1 - a / 2)
    steps = np.round(np.asarray(t) / dt)[:, None]
    return 6.0 * t / N_BEADS + 4.0 * np.sum(amplitude * (1 - (1 - a) ** steps), axis=1)


def test_power_law_is_the_inner_limit_of_the_mode_sum():
    n = 2000  # a long chain: the t^(1/2) regime spans decades
    t = rouse.relaxation_time(1, n, 1.0, 1.0, 1.0) * np.array([1e-4, 1e-3])
    assert rouse.monomer_msd(t, n, 1.0, 1.0, 1.0) == pytest.approx(rouse.rouse_power_law(t, 1.0, 1.0, 1.0), rel=0.03)


def test_unequal_chains_are_refused_for_modes():
    top = app.Topology()
    add_chain_topology(top, 4, 4)
    add_chain_topology(top, 2, 2)
    traj = mdtraj.Trajectory(np.zeros((1, 6, 3), np.float32), mdtraj.Topology.from_openmm(top))
    assert polymer_analysis.compute_end_to_end_squared(traj).shape == (1, 2)
    with pytest.raises(ValueError, match="different lengths"):
        polymer_analysis.compute_rouse_modes(traj, [1])
