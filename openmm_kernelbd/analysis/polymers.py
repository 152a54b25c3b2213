"""Analysis of chain trajectories: size, Rouse modes, centre-of-mass motion.

Plain functions in the style of ``mdtraj.compute_*`` on an ``mdtraj.Trajectory``
whose topology has one chain per polymer (``mdtraj.load(dcd, top=pdb)`` of a
``kernelbd`` run). Positions must be UNWRAPPED, with every chain whole, as
the run's DCD holds them. All beads have the same mass, so centres are plain
means. Units: nm, ps; the theory to compare with is in ``rouse``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from . import transport
from .statistics import Estimate

#: The relaxation time is fitted to ln C(t) = -t/tau over the lags before the
#: normalised autocorrelation C first drops below exp(-FIT_DECAY): two decay
#: times, where C is still well above its noise.
FIT_DECAY = 2.0
#: Fewest lags in that window; fewer means frames too sparse for this mode.
MIN_FIT_LAGS = 3


def chain_atom_indices(topology) -> list[np.ndarray]:
    """Atom indices of each chain of an mdtraj (or OpenMM) topology, in order."""
    return [np.array([atom.index for atom in chain.atoms]) for chain in topology.chains]


def _chain_table(trajectory) -> np.ndarray:
    """(n_chains, chain_length) atom indices; all chains must be equally long."""
    chains = chain_atom_indices(trajectory.topology)
    lengths = {len(c) for c in chains}
    if len(lengths) != 1:
        raise ValueError(f"chains of different lengths {sorted(lengths)}: Rouse modes need equal chains")
    return np.stack(chains)


def compute_end_to_end_squared(trajectory) -> np.ndarray:
    """R_ee^2 = |r_last - r_first|^2 of each chain, shape (n_frames, n_chains), nm^2."""
    xyz = trajectory.xyz.astype(np.float64)
    chains = chain_atom_indices(trajectory.topology)
    ends = xyz[:, [c[-1] for c in chains]] - xyz[:, [c[0] for c in chains]]
    return np.sum(ends**2, axis=2)


def compute_gyration_squared(trajectory) -> np.ndarray:
    """R_g^2 = mean_n |r_n - r_cm|^2 of each chain (equal masses), shape (n_frames, n_chains), nm^2."""
    xyz = trajectory.xyz.astype(np.float64)
    out = np.empty((trajectory.n_frames, trajectory.topology.n_chains))
    for k, chain in enumerate(chain_atom_indices(trajectory.topology)):
        r = xyz[:, chain]
        out[:, k] = np.mean(np.sum((r - r.mean(axis=1, keepdims=True)) ** 2, axis=2), axis=1)
    return out


def compute_center_of_mass(trajectory) -> np.ndarray:
    """Centre of each chain (equal masses), shape (n_frames, n_chains, 3), nm."""
    xyz = trajectory.xyz.astype(np.float64)
    return np.stack([xyz[:, chain].mean(axis=1) for chain in chain_atom_indices(trajectory.topology)], axis=1)


def compute_rouse_modes(trajectory, modes) -> np.ndarray:
    """Rouse amplitudes X_p = (1/N) sum_n r_n cos(p pi (n - 1/2)/N), shape (n_frames, n_chains, n_modes, 3), nm.

    ``modes`` are the p to compute (0 is the centre of mass, 1..N-1 internal).
    """
    table = _chain_table(trajectory)
    n = table.shape[1]
    p = np.atleast_1d(np.asarray(modes))
    if np.any(p < 0) or np.any(p > n - 1) or not np.issubdtype(p.dtype, np.integer):
        raise ValueError(f"modes must be integers from 0 to chain_length - 1 = {n - 1}, got {modes!r}")
    weights = np.cos(np.outer(p, np.arange(1, n + 1) - 0.5) * math.pi / n) / n  # (n_modes, N)
    xyz = trajectory.xyz.astype(np.float64)[:, table]  # (frames, chains, N, 3)
    return np.einsum("mn,fcnd->fcmd", weights, xyz)


def _time_correlation(x: np.ndarray) -> np.ndarray:
    """sum over the last axis of <x(t0) . x(t0 + lag)>_(t0), for every lag; x is (frames, ..., 3)."""
    n_frames = x.shape[0]
    spectrum = np.fft.rfft(x, n=2 * n_frames, axis=0)
    correlation = np.fft.irfft(spectrum * np.conj(spectrum), n=2 * n_frames, axis=0)[:n_frames]
    origins = (n_frames - np.arange(n_frames)).reshape((-1,) + (1,) * (x.ndim - 1))
    return np.sum(correlation / origins, axis=-1)


def rouse_mode_autocorrelation(trajectory, timestep_ps: float, modes):
    """Normalised autocorrelations C_p(t) = <X_p(t) . X_p(0)> / <X_p . X_p>, averaged over chains.

    Returns ``(lag_times [ps], C)`` with C of shape (n_frames, n_modes);
    ``timestep_ps`` is the time between frames.
    """
    correlation = _time_correlation(compute_rouse_modes(trajectory, modes)).mean(axis=1)  # (lags, modes)
    return np.arange(trajectory.n_frames) * float(timestep_ps), correlation / correlation[0]


def _fit_decay(lags: np.ndarray, c: np.ndarray) -> float:
    below = np.nonzero(c < math.exp(-FIT_DECAY))[0]
    end = below[0] if below.size else len(c)
    if end < MIN_FIT_LAGS:
        raise ValueError(f"the autocorrelation fell below exp(-{FIT_DECAY}) within {end} frames: save frames more often")
    t, y = lags[:end], np.log(c[:end])
    return -float(np.dot(t, t) / np.dot(t, y))  # least squares of ln C = -t/tau through the origin


def rouse_relaxation_times(trajectory, timestep_ps: float, modes) -> list[Estimate]:
    """tau_p [ps] of each mode: ln C_p(t) = -t/tau fitted while C_p > exp(-FIT_DECAY).

    The error is the jackknife over chains (each left out once), which
    treats chains as independent samples. A tau longer than the trajectory
    is warned about: the fit then extrapolates a decay the run never saw.
    """
    per_chain = _time_correlation(compute_rouse_modes(trajectory, modes))  # (lags, chains, modes)
    n_chains = per_chain.shape[1]
    if n_chains < 2:
        raise ValueError("the jackknife error needs at least 2 chains")
    lags = np.arange(trajectory.n_frames) * float(timestep_ps)
    total = per_chain.sum(axis=1)
    estimates = []
    for m in range(per_chain.shape[2]):
        tau = _fit_decay(lags, total[:, m] / total[0, m])
        leave_one_out = np.array([_fit_decay(lags, (total[:, m] - per_chain[:, k, m]) / (total[0, m] - per_chain[0, k, m]))
                                  for k in range(n_chains)])
        error = math.sqrt((n_chains - 1) / n_chains * np.sum((leave_one_out - leave_one_out.mean()) ** 2))
        estimates.append(Estimate(tau, error))
        if tau > lags[-1]:
            warnings.warn(f"the Rouse time of mode {list(np.atleast_1d(modes))[m]} is fitted at {tau:.4g} ps, "
                          f"{tau / lags[-1]:.3g}x the trajectory's {lags[-1]:.4g} ps: the fit extrapolates a decay "
                          f"the run never saw; run several tau long", stacklevel=2)
    return estimates


def chain_center_of_mass_msd(trajectory, timestep_ps: float):
    """MSD of the chain centres over chains and time origins: ``(lag_times [ps], msd [nm^2])``."""
    return transport.mean_squared_displacement(compute_center_of_mass(trajectory), timestep_ps)


def chain_diffusion(trajectory, timestep_ps: float, **fit) -> Estimate:
    """Centre-of-mass diffusion coefficient [nm^2/ps], ``analysis.self_diffusion`` on the chain centres."""
    return transport.self_diffusion(compute_center_of_mass(trajectory), timestep_ps, **fit)
