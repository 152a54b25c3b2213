"""Lucy's kernel against its closed form, its normalisation and the Nc <-> rc relation."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from openmm_kernelbd import LUCY, cutoff_from_neighbors, neighbors_from_cutoff
from reference import lucy, lucy_d1, lucy_d2

RC = 2.7  # nm, any positive value
R = np.linspace(0.0, 1.2 * RC, 241)


# The package evaluates the expanded polynomial, the twin the factored form;
# near x = 1 the expanded form cancels to an absolute error of a few ulp of
# its largest term, so values are compared to round-off of the kernel's scale.
ROUNDOFF = 1e-14


def test_value_and_derivatives_match_closed_form():
    for package, twin in ((LUCY.value, lucy), (LUCY.derivative, lucy_d1), (LUCY.second_derivative, lucy_d2)):
        expected = twin(R, RC)
        assert np.allclose(package(R, RC), expected, rtol=ROUNDOFF, atol=ROUNDOFF * np.max(np.abs(expected)))


def test_normalised_to_one_in_3d():
    integral, _ = quad(lambda r: 4 * math.pi * r**2 * float(LUCY.value(r, RC)), 0, RC)
    assert integral == pytest.approx(1.0, rel=1e-12)
    assert LUCY.normalization == pytest.approx(105 / (16 * math.pi), rel=1e-15)


def test_derivatives_match_finite_differences():
    r, h = np.linspace(0.1, 0.95, 9) * RC, 1e-6
    numerical = (LUCY.value(r + h, RC) - LUCY.value(r - h, RC)) / (2 * h)
    assert np.allclose(numerical, LUCY.derivative(r, RC), rtol=1e-7)
    numerical2 = (LUCY.derivative(r + h, RC) - LUCY.derivative(r - h, RC)) / (2 * h)
    assert np.allclose(numerical2, LUCY.second_derivative(r, RC), rtol=1e-6, atol=1e-12)


def test_smooth_at_the_cutoff():
    # w, w' and w'' all vanish at rc (w'' linearly in 1 - x): no jump in forces or their Jacobian.
    for f in (LUCY.value, LUCY.derivative, LUCY.second_derivative):
        scale = np.max(np.abs(f(R, RC)))
        assert abs(float(f(RC * (1 - 1e-9), RC))) < 1e-8 * scale
        assert float(f(RC, RC)) == 0.0


def test_self_term_is_8_75_over_nc():
    # docs/theory.md eq 2.6: w(0)/n = 8.75/Nc.
    for nc in (32, 128, 256):
        n = 1.3
        rc = cutoff_from_neighbors(nc, n)
        assert LUCY.self_value(rc) / n == pytest.approx(8.75 / nc, rel=1e-12)


def test_neighbor_count_round_trip_and_paper_radii():
    assert neighbors_from_cutoff(cutoff_from_neighbors(128, 1.029), 1.029) == pytest.approx(128, rel=1e-14)
    # Figure 2: Nc = 256 water at 1000 kg/m^3 gives rc = 12.2, 26.3, 56.8 Angstrom for Nm = 1, 10, 100.
    for nm, rc_angstrom in ((1, 12.2), (10, 26.3), (100, 56.8)):
        n = 1000 * 6.02214076e23 / (nm * 18.01528e-3) / 1e27  # nm^-3
        assert 10 * cutoff_from_neighbors(256, n) == pytest.approx(rc_angstrom, abs=0.05)


def test_expression_constants_keep_full_precision():
    expression = LUCY.expression("r", 1.0 / 3.0)
    assert repr(1.0 / 3.0) in expression


@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_bad_kernel_sizes_raise(bad):
    with pytest.raises(ValueError, match="must be positive"):
        cutoff_from_neighbors(bad, 1.0)
    with pytest.raises(ValueError, match="must be positive"):
        neighbors_from_cutoff(bad, 1.0)
