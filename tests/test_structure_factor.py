"""S(k) on the box's reciprocal lattice and the k -> 0 extrapolation of the kernel model."""

import numpy as np
import pytest

from openmm_kernelbd import analysis
from openmm_kernelbd.kernels import LUCY
from openmm_kernelbd.kernels import kernel_transform
from openmm_kernelbd.units import R_KJ


def test_structure_factor_matches_a_direct_sum():
    rng = np.random.default_rng(3)
    box = np.array([3.0, 3.5, 4.0])
    x = rng.uniform(0, box, (50, 3))
    k, s = analysis.structure_factor(x, box, max_index=2)
    # Direct twin: every integer vector with 0 < |n| <= 2 (both signs), grouped by |k|.
    values = {}
    for a in range(-2, 3):
        for b in range(-2, 3):
            for c in range(-2, 3):
                if 0 < a * a + b * b + c * c <= 4:
                    kv = 2 * np.pi * np.array([a, b, c]) / box
                    values.setdefault(round(float(np.linalg.norm(kv)), 9), []).append(abs(np.exp(1j * x @ kv).sum()) ** 2 / 50)
    assert k == pytest.approx(sorted(values))
    assert s[0] == pytest.approx([np.mean(values[key]) for key in sorted(values)], rel=1e-10)


def test_kernel_transform_is_one_at_zero_and_matches_quadrature():
    assert kernel_transform(LUCY, 0.0)[0] == pytest.approx(1.0, abs=1e-12)
    # Lucy's transform by brute-force radial integration at q = k rc = 2.
    r = np.linspace(0, 1, 200001)
    w = 105 / (16 * np.pi) * (1 + 3 * r) * (1 - r) ** 3
    expected = np.trapezoid(4 * np.pi * r**2 * w * np.sinc(2 * r / np.pi), r)
    assert kernel_transform(LUCY, 2.0)[0] == pytest.approx(expected, rel=1e-8)


def test_extrapolation_recovers_the_mean_field_s0():
    # Synthetic frames drawn around the mean-field S(k) = 1/(1 + b w + c w^2): the fit must
    # return S(0) = 1/(1 + b + c), i.e. kappa = S(0)/(n kT), within its own error.
    k = np.linspace(1.5, 6.0, 12)
    w = kernel_transform(LUCY, k)
    b, c = -2.0, 34.0
    exact = 1.0 / (1.0 + b * w + c * w**2)
    rng = np.random.default_rng(1)
    frames = exact * rng.exponential(1.0, (400, k.size))  # |rho_k|^2/N is exponential about S(k)
    n, temperature = 1.0, 450.0
    estimate = analysis.compressibility_from_structure_factor(k, frames, w, n, temperature)
    expected = 1.0 / (1.0 + b + c) / (n * R_KJ * temperature)
    assert abs(estimate.value - expected) < 4 * estimate.error
    assert estimate.error < 0.1 * expected
