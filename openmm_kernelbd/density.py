"""Per-particle kernel densities of a configuration, outside OpenMM.

The force keeps its densities inside the CustomGBForce, where Python cannot
read them; reporters and the stability guard need them, so they are
recomputed here with a periodic k-d tree (same kernel object, same self term
and Cw as the force). Cost: O(N Nc), milliseconds for thousands of particles.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .kernels import PolynomialKernel


def kernel_densities(positions, box_lengths, kernel: PolynomialKernel, cutoff: float, cw: float = 1.0) -> np.ndarray:
    """``n_k = Cw sum_j w(r_jk)`` with j = k included [nm^-3], periodic orthorhombic box.

    Parameters
    ----------
    positions : array (N, 3) [nm], wrapped or not
    box_lengths : array (3,) [nm]
    cutoff : float [nm], below half of every box length
    """
    positions = np.asarray(positions, dtype=float)
    box = np.asarray(box_lengths, dtype=float)
    if not np.all(np.isfinite(positions)):
        raise ValueError("positions contain NaN or infinity")
    if np.any(cutoff >= 0.5 * box):
        raise ValueError(f"the kernel cutoff {cutoff:.4g} nm must be below half the box {box}")
    i, j, _, r = periodic_pairs(positions, box, cutoff)
    w = kernel.value(r, cutoff)
    n = np.full(len(positions), kernel.self_value(cutoff))
    np.add.at(n, i, w)
    np.add.at(n, j, w)
    return cw * n


def periodic_pairs(positions, box, cutoff: float):
    """All pairs closer than ``cutoff`` [nm] in an orthorhombic periodic box [nm].

    Returns ``(i, j, d, r)``: index arrays with i < j, the minimum-image
    separations ``d = r_i - r_j`` (M, 3) and their lengths (M,).
    """
    box = np.asarray(box, dtype=float)
    wrapped = np.mod(np.asarray(positions, dtype=float), box)
    wrapped[wrapped >= box] = 0.0  # mod can round up to exactly the box length
    pairs = cKDTree(wrapped, boxsize=box).query_pairs(cutoff, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    d = wrapped[i] - wrapped[j]
    d -= box * np.round(d / box)
    return i, j, d, np.linalg.norm(d, axis=1)
