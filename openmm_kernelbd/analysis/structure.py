"""Structure of configurations: g(r), the structure factor S(k) and the compressibility from S(k -> 0).

Plain floats in OpenMM's units (nm, K); see ``statistics`` for the table.
"""

import math

import numpy as np

from .statistics import Estimate, _default_block_length, _thermal_energy, statistical_inefficiency

RDF_MAX_DISTANCES_PER_CHUNK = 10_000_000
"""Distances mdtraj computes at once in :func:`radial_distribution` (40 MB of float32)."""


# ----------------------------------------------------------------------------------------
# Structure
# ----------------------------------------------------------------------------------------


def radial_distribution(trajectory, r_max_nm, n_bins):
    """Radial distribution function g(r) over all particle pairs, with mdtraj.

    ``g(r) = <hist(r)> / (N_pairs <1/V> 4 pi r^2 dr)`` as in ``mdtraj.compute_rdf``, over
    all N(N-1)/2 pairs under the minimum-image convention, so that g -> 1 at large r for
    an ideal gas. Frames are processed in chunks of at most
    ``RDF_MAX_DISTANCES_PER_CHUNK`` distances and recombined with mdtraj's weights.

    Parameters
    ----------
    trajectory : mdtraj.Trajectory
        With unit cell information (periodic box); positions in nm.
    r_max_nm : float
        Upper end of the range [0, r_max], nm; at most half the shortest box edge
        (orthorhombic boxes).
    n_bins : int
        Number of bins of width r_max/n_bins.

    Returns
    -------
    r : np.ndarray, shape (n_bins,)
        Bin centres, nm.
    g : np.ndarray, shape (n_bins,)
        g(r), dimensionless.
    """
    import mdtraj

    if trajectory.unitcell_lengths is None:
        raise ValueError("trajectory has no unit cell: g(r) needs a periodic box")
    if trajectory.n_frames < 1:
        raise ValueError("trajectory has no frames")
    if trajectory.n_atoms < 2:
        raise ValueError(f"g(r) needs at least 2 particles, got {trajectory.n_atoms}")
    r_max = float(r_max_nm)
    half_box = 0.5 * float(np.min(trajectory.unitcell_lengths))
    if not 0.0 < r_max <= half_box:
        raise ValueError(
            f"r_max_nm must be in (0, {half_box:.4g}], half the shortest box edge; got {r_max}"
        )
    n_bins = int(n_bins)
    if n_bins < 1:
        raise ValueError(f"n_bins must be a positive integer, got {n_bins}")

    pairs = np.column_stack(np.triu_indices(trajectory.n_atoms, k=1)).astype(np.int32)
    frames_per_chunk = max(1, RDF_MAX_DISTANCES_PER_CHUNK // len(pairs))
    weighted_g, total_weight = np.zeros(n_bins), 0.0
    for start in range(0, trajectory.n_frames, frames_per_chunk):
        chunk = trajectory[start : start + frames_per_chunk]
        r, g = mdtraj.compute_rdf(chunk, pairs, r_range=(0.0, r_max), n_bins=n_bins)
        weight = np.sum(1.0 / chunk.unitcell_volumes)  # mdtraj's normalization of the chunk
        weighted_g += weight * g
        total_weight += weight
    return r, weighted_g / total_weight


def structure_factor(positions, box_lengths, max_index=3):
    """S(k) = <|sum_j exp(i k.r_j)|^2>/N on the box's reciprocal lattice, by shells.

    k = 2 pi (nx/Lx, ny/Ly, nz/Lz) with integer n, 0 < |n|^2 <= max_index^2, one of each
    +-k pair; values are averaged over the vectors of equal |k| (to 1e-9 relative).

    Parameters
    ----------
    positions : array_like, shape (n_frames, N, 3) or (N, 3)
        Positions, nm (wrapped or not).
    box_lengths : array_like, shape (n_frames, 3) or (3,)
        Orthorhombic box edges of each frame, nm.
    max_index : int
        Largest |n| of the lattice vectors used.

    Returns
    -------
    k : np.ndarray, shape (n_shells,)
        |k| of each shell (of the first frame's box), 1/nm.
    s : np.ndarray, shape (n_frames, n_shells)
        S(k) of each frame, shell-averaged.
    """
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim == 2:
        x = x[None]
    box = np.broadcast_to(np.asarray(box_lengths, dtype=np.float64), (x.shape[0], 3))
    m = int(max_index)
    grid = np.array([(a, b, c) for a in range(0, m + 1) for b in range(-m, m + 1) for c in range(-m, m + 1)
                     if (a, b, c) > (0, 0, 0) and a * a + b * b + c * c <= m * m], dtype=float)
    k0 = np.linalg.norm(2.0 * np.pi * grid / box[0], axis=1)
    shells, inverse = np.unique(np.round(k0, 9), return_inverse=True)
    counts = np.bincount(inverse)
    s = np.empty((x.shape[0], shells.size))
    for f in range(x.shape[0]):
        phases = x[f] @ (2.0 * np.pi * grid / box[f]).T
        rho = np.abs(np.exp(1j * phases).sum(axis=0)) ** 2 / x.shape[1]
        s[f] = np.bincount(inverse, weights=rho) / counts
    return shells, s


def compressibility_from_structure_factor(k, s_frames, kernel_transform, number_density, temperature_K, *, n_blocks=None):
    """kappa = S(0)/(n kT), S(0) extrapolated with the mean-field form of the kernel model.

    For a free energy ``sum_i f(n_i)`` of kernel densities ``n_i = sum_j w(r_ij)`` the
    random-phase (mean-field) structure factor is ``1/S(k) = 1 + b w^(k) + c w^(k)^2``,
    with ``b = 2 P_ex/(n kT)`` and ``b + c = 1/(n kT kappa_ex)`` (``w^`` the 3D Fourier
    transform of the kernel, 1 at k = 0). A box only a few kernel ranges long has its
    smallest k at ``k rc ~ 1.5``, where w^ is far from 1, so S(0) is found by fitting b
    and c (weighted least squares on 1/S over the shells, both free: the self term and the
    correlation hole move them off their mean-field values) and taking
    ``S(0) = 1/(1 + b + c)``. The error is a block jackknife over frames.

    Parameters
    ----------
    k : array_like, shape (n_shells,)
        |k| of the shells, 1/nm (from :func:`structure_factor`).
    s_frames : array_like, shape (n_frames, n_shells)
        S(k) per frame.
    kernel_transform : array_like, shape (n_shells,)
        w^(k) at the shells.
    number_density : float
        Mean number density, nm^-3.
    temperature_K : float
        Temperature, K.
    n_blocks : int, optional
        Jackknife blocks over frames (default: from the statistical inefficiency of the
        smallest-k S, as in :func:`block_average`).

    Returns
    -------
    Estimate
        kappa and its standard error, nm^3 mol/kJ.
    """
    s_frames = np.asarray(s_frames, dtype=float)
    w = np.asarray(kernel_transform, dtype=float)
    kT = _thermal_energy(temperature_K)
    n = float(number_density)

    def kappa_of(mean_s):
        design = np.column_stack([w, w**2])
        y = 1.0 / mean_s - 1.0
        weights = mean_s  # var(1/S) ~ 1/S^2 for a roughly exponential |rho_k|^2
        coefficients, *_ = np.linalg.lstsq(design * weights[:, None], y * weights, rcond=None)
        return 1.0 / (1.0 + coefficients.sum()) / (n * kT)

    kappa = kappa_of(s_frames.mean(axis=0))
    if n_blocks is None:
        g = statistical_inefficiency(s_frames[:, 0])
        n_blocks = s_frames.shape[0] // _default_block_length(g, s_frames.shape[0], stacklevel=3)
    n_blocks = max(2, int(n_blocks))
    length = s_frames.shape[0] // n_blocks
    blocks = s_frames[s_frames.shape[0] - n_blocks * length:].reshape(n_blocks, length, -1).mean(axis=1)
    loo = np.array([kappa_of(np.delete(blocks, b, axis=0).mean(axis=0)) for b in range(n_blocks)])
    error = math.sqrt((n_blocks - 1) / n_blocks * np.sum((loo - loo.mean()) ** 2))
    return Estimate(kappa, error)
