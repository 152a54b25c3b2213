"""analysis.pressure_line: the quadratic through three pressures, against numpy and sampling."""

import math

import numpy as np
import pytest

from openmm_kernelbd.analysis import Estimate
from openmm_kernelbd.analysis.pressure_line import PressureCurve
from openmm_kernelbd.workflows.measure import CURVATURE_SIGMAS, MIN_DELTA_FACTOR, shrunk_delta

# A bent P(n) like W100t at Nc = 64 (issue 23): P = a (n - n_s)^2 + p_s, a minimum (a
# spinodal) at n_s below the root. Units arbitrary.
N_S, P_S, A = 0.97, -3.0, 4.0e4
TARGET = 0.06


def bent(n):
    return A * (n - N_S) ** 2 + P_S


def curve_at(centre, delta, errors=(0.05, 0.05, 0.05), pressure=bent):
    n = (centre * (1 - delta), centre, centre * (1 + delta))
    return PressureCurve(n, tuple(Estimate(pressure(x), e) for x, e in zip(n, errors)))


def test_exact_on_a_quadratic_and_equal_to_numpy():
    curve = curve_at(0.985, 0.01)
    exact_root = N_S + math.sqrt((TARGET - P_S) / A)  # the stable (rising) branch
    assert curve.root(TARGET).value == pytest.approx(exact_root, rel=1e-12)
    fit = np.polynomial.Polynomial.fit(curve.densities, [p.value for p in curve.pressures], 2)
    assert curve.slope(exact_root).value == pytest.approx(fit.deriv()(exact_root), rel=1e-9)
    kappa = 1.0 / (exact_root * 2 * A * (exact_root - N_S))
    assert curve.compressibility_at_root(TARGET).value == pytest.approx(kappa, rel=1e-9)
    # equal spacing: the middle's distance from the chord is -P'' (n delta)^2 / 2
    assert curve.curvature_term.value == pytest.approx(-A * (0.985 * 0.01) ** 2, rel=1e-9)
    # the chord through the outer two lies A (h^2 - x^2) above the curve at x = n - 0.985
    # (h = 0.985 delta), so it meets the target that much over the chord's slope too early
    h, x = 0.985 * 0.01, exact_root - 0.985
    chord_slope = (bent(0.985 + h) - bent(0.985 - h)) / (2 * h)
    assert exact_root - curve.chord_root(TARGET).value == pytest.approx(A * (h * h - x * x) / chord_slope, rel=1e-9)


def test_a_straight_line_is_fitted_as_one():
    line = curve_at(1.0, 0.01, pressure=lambda n: 50.0 * (n - 1.0) + TARGET)
    assert line.root(TARGET).value == pytest.approx(1.0, abs=1e-12)
    assert line.chord_root(TARGET).value == pytest.approx(1.0, abs=1e-12)
    assert abs(line.curvature_term.value) < 1e-12


def test_errors_match_the_scatter_of_resampled_pressures():
    # Independent reference: draw the three pressures from their Gaussians, refit, and take
    # the standard deviation of the root and of kappa at the root. 2000 draws give the
    # standard deviation to 1.6 % (1/sqrt(2 (2000 - 1))); 5 % (3 of those) allows for that and
    # for the second-order terms the linear propagation leaves out (errors 0.2 % of the pressures).
    rng = np.random.default_rng(7)
    curve = curve_at(0.985, 0.01, errors=(0.3, 0.1, 0.2))
    roots, kappas = [], []
    for _ in range(2000):
        drawn = tuple(Estimate(p.value + p.error * rng.standard_normal(), p.error) for p in curve.pressures)
        sample = PressureCurve(curve.densities, drawn)
        roots.append(sample.root(TARGET).value)
        kappas.append(sample.compressibility_at_root(TARGET).value)
    assert curve.root(TARGET).error == pytest.approx(np.std(roots, ddof=1), rel=0.05)
    assert curve.compressibility_at_root(TARGET).error == pytest.approx(np.std(kappas, ddof=1), rel=0.05)
    middle = curve.densities[1]
    assert curve.slope(middle).error == pytest.approx(math.hypot(0.3, 0.2) / (curve.densities[2] - curve.densities[0]), rel=1e-9)


def test_no_stable_root_says_so():
    # All three pressures above the target on a curve whose minimum is above it too.
    with pytest.raises(ValueError, match="mechanically unstable"):
        curve_at(0.985, 0.01, pressure=lambda n: bent(n) + 10.0).root(TARGET)


def test_recentred_moves_towards_a_root_outside_the_points():
    inside = curve_at(0.985, 0.01)
    assert inside.recentred(TARGET, 0.03) is None
    above = curve_at(1.00, 0.005)  # root at 0.9792, below all three
    moved = above.recentred(TARGET, 0.03)
    assert 0.97 < moved < 0.995 and abs(moved - 0.9792) < abs(1.00 - 0.9792)


def test_delta_shrinks_only_when_the_curvature_term_is_resolved():
    # Straight within its errors: keep delta.
    assert shrunk_delta(curve_at(0.985, 0.01, pressure=lambda n: 80.0 * n), 0.01) is None
    # Bent at CURVATURE_SIGMAS and a bit: the term is brought to about one error.
    delta = 0.01
    term = A * (0.985 * delta) ** 2
    error = term / (1.1 * CURVATURE_SIGMAS) / math.sqrt(1.5)  # the term's error is sqrt(1.5) of the pressures'
    curve = curve_at(0.985, delta, errors=(error,) * 3)
    assert curve.curvature_term.error == pytest.approx(term / (1.1 * CURVATURE_SIGMAS), rel=1e-9)
    assert shrunk_delta(curve, delta) == pytest.approx(delta / math.sqrt(1.1 * CURVATURE_SIGMAS), rel=1e-9)
    # Far beyond: at most a factor MIN_DELTA_FACTOR per step.
    assert shrunk_delta(curve_at(0.985, delta, errors=(1e-4,) * 3), delta) == pytest.approx(MIN_DELTA_FACTOR * delta)
