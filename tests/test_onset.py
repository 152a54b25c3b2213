"""The onset signal's pure pieces: modes, the stiff band, the Gamma test, the lag-1 closed forms."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from openmm_kernelbd import LUCY
from openmm_kernelbd.stability.onset import (
    amplification,
    band_power,
    band_wavevectors,
    density_modes,
    overshoot_threshold,
    stiff_band,
    stiffest_wavenumber,
)


def test_modes_match_a_loop_and_ignore_an_affine_rescaling():
    rng = np.random.default_rng(3)
    box = np.array([4.0, 5.0, 6.0])
    x = rng.uniform(0, 1, (50, 3)) * box
    m = np.array([[1, 0, 0], [1, 2, -1], [0, 3, 2]])
    loop = [sum(np.exp(2j * math.pi * np.dot(v, xi / box)) for xi in x) for v in m]
    assert np.allclose(density_modes(x, box, m), loop, rtol=1e-12, atol=1e-10)
    scale = np.array([1.03, 0.98, 1.01])  # a barostat move
    assert np.allclose(density_modes(x * scale, box * scale, m), loop, rtol=1e-12, atol=1e-10)
    # unwrapped positions give the same modes
    assert np.allclose(density_modes(x + box * np.array([2, -1, 3]), box, m), loop, rtol=1e-10, atol=1e-9)


def _lucy_transform(q):
    """w^(q) of Lucy's kernel (rc = 1) by adaptive quadrature, independent of the package's grid."""
    radial = lambda x: 105 / 16 * 4 * x**2 * (1 + 3 * x) * (1 - x) ** 3  # 4 pi x^2 w(x), w = 105/(16 pi) p(x)
    return quad(lambda x: radial(x) * np.sinc(q * x / math.pi), 0, 1)[0]


def test_lucy_band_holds_the_stiffest_wavenumbers_of_both_terms():
    q_low, q_high = stiff_band(LUCY)
    assert stiffest_wavenumber(LUCY) == pytest.approx(3.35, abs=0.01)  # docs/theory.md section 8
    q = np.linspace(0.05, 12.0, 2400)
    w = np.array([_lucy_transform(v) for v in q])
    eos, sg = q**2 * w**2, q**4 * w**2
    lobe = q < q[np.argmax(w <= 0)]
    # the band edges are where the EoS curve (low side) and the SG curve (high side) fall to 0.8 of their peaks
    assert q_low**2 * _lucy_transform(q_low) ** 2 == pytest.approx(0.8 * eos[lobe].max(), rel=2e-3)
    assert q_high**4 * _lucy_transform(q_high) ** 2 == pytest.approx(0.8 * sg[lobe].max(), rel=2e-3)


def test_band_bins_cover_the_band_and_hold_each_pair_once():
    box = np.full(3, 12.0)
    bins = band_wavevectors(box, LUCY, 2.0)
    q_low, q_high = stiff_band(LUCY)
    allm = np.concatenate(bins)
    q = np.linalg.norm(2 * math.pi * allm / box, axis=1) * 2.0
    assert q.min() >= q_low - 1e-12 and q.max() < q_high
    keys = {tuple(v) for v in allm}
    assert len(keys) == len(allm) and not any(tuple(-v) in keys for v in allm)


def test_an_ideal_gas_has_structure_factor_one_on_the_band():
    # Uniform random positions: |rho_k|^2/N is exponential with mean 1 for every k != 0.
    rng = np.random.default_rng(5)
    box, rc = np.full(3, 10.0), 2.0
    total, count = 0.0, 0
    for _ in range(40):
        power, modes = band_power(rng.uniform(0, 10.0, (800, 3)), box, LUCY, rc)
        total += power.sum()
        count += modes.sum()
    # the mean of `count` unit exponentials has standard error 1/sqrt(count)
    assert total / count == pytest.approx(1.0, abs=4 / math.sqrt(count))


def test_gamma_threshold_has_the_stated_false_alarm_rate():
    rng = np.random.default_rng(7)
    n_modes, p, trials = 24, 0.01, 40000
    sums = rng.exponential(1.0, (trials, n_modes)).sum(axis=1)
    rate = np.mean(sums > overshoot_threshold(n_modes, p))
    assert rate == pytest.approx(p, abs=4 * math.sqrt(p * (1 - p) / trials))


def _chain(a, noise, steps, rng, shared):
    """Scalar mode: y_{n+1} = a y_n + noise; Euler draws fresh noise, LM reuses R_n (R_n + R_{n+1})."""
    r = rng.standard_normal(steps + 1)
    kicks = noise * (r[:-1] + r[1:]) if shared else noise * r[1:]
    y = np.empty(steps)
    value = 0.0
    for n in range(steps):
        value = a * value + kicks[n]
        y[n] = value
    return y[1000:]


@pytest.mark.parametrize("x", [0.5, 1.5])
def test_lag1_regression_reads_1_minus_x_for_euler_and_1_minus_x_over_2_for_lm(x):
    # Harmonic mode of stiffness K, x = dt K/zeta: Euler's noise variance per step is
    # 2 kT dt/zeta, LM's kT dt/(2 zeta) for each of R_n, R_{n+1}. With kT/K = 1:
    # Euler stationary variance 1/(1 - x/2), LM exactly 1.
    rng = np.random.default_rng(11)
    steps = 200_000
    euler = _chain(1 - x, math.sqrt(2 * x), steps, rng, shared=False)
    lm = _chain(1 - x, math.sqrt(x / 2), steps, rng, shared=True)
    # lag-1 regression standard error ~ sqrt((1 - a^2)/n) times a correlation factor < 3
    tolerance = 3 * 3 / math.sqrt(len(euler))
    assert amplification([euler[:-1], euler[1:]]) == pytest.approx(1 - x, abs=tolerance)
    assert amplification([lm[:-1], lm[1:]]) == pytest.approx(1 - x / 2, abs=tolerance)
