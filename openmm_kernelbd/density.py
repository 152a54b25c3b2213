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
    wrapped = np.mod(positions, box)
    wrapped[wrapped >= box] = 0.0  # mod can round up to exactly the box length
    tree = cKDTree(wrapped, boxsize=box)
    pairs = tree.query_pairs(cutoff, output_type="ndarray")
    d = wrapped[pairs[:, 0]] - wrapped[pairs[:, 1]]
    d -= box * np.round(d / box)
    w = kernel.value(np.linalg.norm(d, axis=1), cutoff)
    n = np.full(len(positions), kernel.self_value(cutoff))
    np.add.at(n, pairs[:, 0], w)
    np.add.at(n, pairs[:, 1], w)
    return cw * n
