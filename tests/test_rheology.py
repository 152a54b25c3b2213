"""The multiple-tau correlator and G(t), eta_0, G', G'' (analysis/correlator.py, analysis/rheology.py).

Against independent references: a direct numpy autocorrelation of the block means (the
correlator's exact twin), an Ornstein-Uhlenbeck series whose autocorrelation is known in closed
form (within Bartlett's statistical error of an autocorrelation estimate), LAMMPS's own
multiple-tau correlator (``fix ave/correlate/long``) on the same series, the isotropic average
on a synthetic stress tensor of known G(t), and the Maxwell model's G', G'' and eta_0.
"""

import math
import os
import subprocess

import numpy as np
import openmm.unit as u
import pytest

from openmm_kernelbd import stress_relaxation
from openmm_kernelbd.analysis.correlator import MultipleTauCorrelator, smoothed_exponential
from openmm_kernelbd.analysis.rheology import PASCAL_PER_KJ_MOL_NM3, StressRelaxation
from openmm_kernelbd.units import R_KJ

#: Sums of the same products in another order: rounding only.
ROUNDING = 1e-10
#: Standard errors allowed per lag (about 100 lags are checked; a 4.5 sigma miss has p ~ 7e-6 each).
SIGMAS = 4.5


def ornstein_uhlenbeck(n, tau, channels=1, seed=0):
    """Unit-variance OU samples, shape (n, channels), with autocorrelation exp(-lag/tau) exactly (lag in samples)."""
    rng = np.random.default_rng(seed)
    a = math.exp(-1.0 / tau)
    noise = rng.normal(size=(n, channels)) * math.sqrt(1.0 - a * a)
    x = np.empty((n, channels))
    x[0] = rng.normal(size=channels)
    for t in range(1, n):
        x[t] = a * x[t - 1] + noise[t]
    return x


def block_mean_correlation(x, points, averaging, levels):
    """The twin: (lags, correlations) from the complete block means of each level, lags as the correlator reports them."""
    lags, values = [], []
    for k in range(levels):
        w = averaging**k
        n_blocks = len(x) // w
        means = x[: n_blocks * w].reshape(n_blocks, w, -1).mean(axis=1)
        for j in range(0 if k == 0 else points // averaging, points):
            if j < n_blocks:
                lags.append(j * w)
                values.append(np.mean(means[j:] * means[: n_blocks - j], axis=0))
    return np.array(lags), np.array(values)


def test_correlator_is_the_autocorrelation_of_block_means():
    """Exact (to rounding) at every lag against numpy; at level 0 that is the plain autocorrelation."""
    x = np.random.default_rng(1).normal(size=(3000, 2)) + [0.3, -1.0]
    correlator = MultipleTauCorrelator(2, points=8, averaging=2, levels=12).add_series(x)
    lags, expected = block_mean_correlation(x, 8, 2, 12)
    np.testing.assert_array_equal(correlator.lags(), lags)
    np.testing.assert_allclose(correlator.correlation(), expected, rtol=ROUNDING)
    direct = np.array([np.mean(x[j:] * x[: len(x) - j], axis=0) for j in range(8)])
    np.testing.assert_allclose(correlator.correlation()[:8], direct, rtol=ROUNDING)
    # another spacing: m = 4
    correlator = MultipleTauCorrelator(2, points=16, averaging=4, levels=6).add_series(x)
    lags, expected = block_mean_correlation(x, 16, 4, 6)
    np.testing.assert_array_equal(correlator.lags(), lags)
    np.testing.assert_allclose(correlator.correlation(), expected, rtol=ROUNDING)


def bartlett_error(lag, tau, n_pairs):
    """Standard error of the mean-product estimate of an OU autocorrelation at ``lag`` (samples) from ``n_pairs`` products.

    Bartlett (1946): var = (1/n) sum_k [rho(k)^2 + rho(k + L) rho(k - L)], rho(k) = a^|k|, a = exp(-1/tau).
    """
    a2 = math.exp(-2.0 / tau)
    lag = np.asarray(lag, dtype=float)
    total = (1 + a2) / (1 - a2) + (2 * lag + 1) * a2**lag + 2 * a2 ** (lag + 1) / (1 - a2)
    return np.sqrt(total / n_pairs)


LAMMPS_CORRELATE = """units lj
atom_style atomic
region box block 0 1 0 1 0 1
create_box 1 box
create_atoms 1 single 0.5 0.5 0.5
mass 1 1.0
pair_style zero 1.0
pair_coeff * *
variable a equal sin(0.37*step)+0.5*cos(1.91*step)+0.3*sin(0.013*step)
variable b equal cos(0.071*step)*sin(2.3*step)
fix c all ave/correlate/long 1 4096 v_a v_b type auto file corr.txt ncorr 12 nlen 16 ncount 2
thermo 0
run 4096
"""


def test_correlator_matches_lammps_ave_correlate_long(tmp_path):
    """The same two deterministic series (LAMMPS samples steps 0-4096) through LAMMPS's multiple-tau
    correlator (p = 16, m = 2, 12 levels) and ours: the same 80 lags, and every value equal to the
    6 significant digits LAMMPS prints (half a unit of the 6th digit is at most 5e-6 of a value)."""
    from openmm_kernelbd.export.lammps import lammps_executable

    lmp = lammps_executable()
    if lmp is None:
        if os.environ.get("CI") == "true":
            raise RuntimeError("CI runs the LAMMPS comparison: install the 'lammps' extra (scripts/test.sh does)")
        pytest.skip("LAMMPS not installed: pip install -e '.[lammps]'")
    (tmp_path / "in.corr").write_text(LAMMPS_CORRELATE)
    subprocess.run([str(lmp), "-in", "in.corr", "-log", "none", "-screen", "none"], cwd=tmp_path, check=True, timeout=120)
    last = (tmp_path / "corr.txt").read_text().split("# Timestep: 4096")[1].split("#")[0]
    table = np.array([[float(v) for v in line.split()] for line in last.strip().splitlines()])
    step = np.arange(4097)
    a = np.sin(0.37 * step) + 0.5 * np.cos(1.91 * step) + 0.3 * np.sin(0.013 * step)
    b = np.cos(0.071 * step) * np.sin(2.3 * step)
    correlator = MultipleTauCorrelator(2, points=16, averaging=2, levels=12).add_series(np.c_[a, b])
    np.testing.assert_allclose(table[:, 0] / 0.005, correlator.lags(), rtol=1e-12)  # LAMMPS prints lag x dt (lj: 0.005)
    assert len(table) == 80
    np.testing.assert_allclose(table[:, 1:], correlator.correlation(), rtol=5e-6, atol=0)


def test_correlator_on_an_ornstein_uhlenbeck_series():
    tau, n = 20.0, 2**15
    x = ornstein_uhlenbeck(n, tau, channels=2)
    correlator = MultipleTauCorrelator(2).add_series(x)
    lags, counts, widths = correlator.lags(), correlator.counts(), correlator.block_widths()
    keep = counts * widths > 50 * tau  # lags with many correlation times of pairs
    expected = smoothed_exponential(lags, tau, widths)[keep]
    error = bartlett_error(lags[keep], tau, counts[keep] * widths[keep])
    for channel in range(2):
        deviation = (correlator.correlation()[keep, channel] - expected) / error
        assert np.all(np.abs(deviation) < SIGMAS), (lags[keep][np.abs(deviation) >= SIGMAS], deviation)
    assert lags[keep].max() > 20 * tau  # the check reached well into the decay
    # the closed form's smoothing factor: exact for a level, against the twin's direct sum
    w, lag = 64, 512
    direct = sum(math.exp(-(lag + a - b) / tau) for a in range(w) for b in range(w)) / w**2
    assert smoothed_exponential(lag, tau, w) == pytest.approx(direct, rel=1e-12)


def isotropic_stress(n, tau, scale, seed):
    """A symmetric traceless tensor from a 3x3 of independent OU entries; components xx yy zz xy xz yz.

    Each shear channel and each half normal difference then has autocorrelation (scale^2/2) exp(-t/tau).
    """
    a = ornstein_uhlenbeck(n, tau, channels=9, seed=seed).reshape(n, 3, 3) * scale
    s = (a + a.transpose(0, 2, 1)) / 2
    s -= np.trace(s, axis1=1, axis2=2)[:, None, None] * np.eye(3) / 3
    return s[:, [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]] + 5.0 * np.array([1, 1, 1, 0, 0, 0])  # plus a mean pressure


def test_stress_relaxation_weights_and_units():
    """G(t) = V/kT (scale^2/2) exp(-t/tau) for the synthetic isotropic tensor: the weights sum to one channel's G."""
    tau, scale, n, blocks = 10.0, 2.0, 2**15, 16  # 16 blocks: a block error good to ~20 %
    dt, volume, temperature = 0.5 * u.picosecond, 1000.0 * u.nanometer**3, 450.0 * u.kelvin
    stress = isotropic_stress(n, tau, scale, seed=2)
    result = stress_relaxation(stress, dt, volume, temperature, blocks=blocks)
    kT = R_KJ * 450.0
    g0 = 1000.0 / kT * scale**2 / 2
    widths = MultipleTauCorrelator(6).add_series(np.zeros((n // blocks, 6))).block_widths()[: len(result.times)]
    expected = g0 * smoothed_exponential(result.times / 0.5, tau, widths)
    short = result.times <= 3 * tau * 0.5  # where G is well above its noise
    assert np.all(np.abs(result.G[short] - expected[short]) < SIGMAS * result.G_error[short])
    assert result.G[0] == pytest.approx(g0, rel=SIGMAS * result.G_error[0] / g0)
    np.testing.assert_allclose(result.G_pascal, result.G * PASCAL_PER_KJ_MOL_NM3)
    assert PASCAL_PER_KJ_MOL_NM3 == pytest.approx(1e3 / 6.02214076e23 / 1e-27, rel=1e-9)
    eta = result.viscosity(t_max=15 * tau * 0.5 * u.picosecond)
    # integral of the discrete exponential by trapezoids: g0 dt (1/2)(1 + a)/(1 - a), a = exp(-1/tau)
    a = math.exp(-1 / tau)
    assert abs(eta.value - g0 * 0.5 * 0.5 * (1 + a) / (1 - a)) < SIGMAS * eta.error
    # the bias of the normal stress differences' mean is gone: the mean pressure 5 is not in G
    assert abs(result.G[-1]) < SIGMAS * result.G_error[-1] + 1e-3 * g0


def test_storage_and_loss_moduli_of_a_maxwell_fluid():
    """G = G0 exp(-t/tau): G' = G0 (w tau)^2/(1 + (w tau)^2), G'' = G0 w tau/(1 + (w tau)^2), eta_0 = G0 tau."""
    g0, tau = 3.0, 50.0
    lags = np.array(list(range(16)) + [j * 2**k for k in range(1, 13) for j in range(8, 16)])  # p = 16, m = 2 spacing
    t = lags * 0.1  # ps, to 1e3 tau
    g = g0 * np.exp(-t / tau)
    result = StressRelaxation(times=t, per_block=np.array([g, g]), counts=np.ones_like(lags))
    omega = np.logspace(-3, 1, 9) / tau
    storage, loss, storage_error, _ = result.storage_loss(omega / u.picosecond)
    wt = omega * tau
    # piecewise-linear interpolation of exp(-t/tau) between lags spaced by <= t/8: error ~ (1/8)^2/8 of G
    interpolation = 2e-3 * g0
    np.testing.assert_allclose(storage, g0 * wt**2 / (1 + wt**2), atol=interpolation)
    np.testing.assert_allclose(loss, g0 * wt / (1 + wt**2), atol=interpolation)
    np.testing.assert_array_equal(storage_error, 0.0)
    assert result.viscosity().value == pytest.approx(g0 * tau, rel=2e-3)


def test_public_inputs_are_quantities_with_clear_errors():
    stress = np.zeros((400, 6))
    with pytest.raises(TypeError, match="dt must be an openmm.unit Quantity.*0.5"):
        stress_relaxation(stress, 0.5, 1 * u.nanometer**3, 300 * u.kelvin)
    with pytest.raises(TypeError, match="volume must be a volume Quantity.*nm"):
        stress_relaxation(stress, 1 * u.picosecond, 10 * u.nanometer, 300 * u.kelvin)
    with pytest.raises(ValueError, match="temperature must be positive.*-3"):
        stress_relaxation(stress, 1 * u.picosecond, 1 * u.nanometer**3, -3 * u.kelvin)
    with pytest.raises(ValueError, match=r"shape \(n_samples, 6\).*\(400, 3\)"):
        stress_relaxation(np.zeros((400, 3)), 1 * u.picosecond, 1 * u.nanometer**3, 300 * u.kelvin)
    with pytest.raises(ValueError, match="400 stress samples are too few for 30 blocks"):
        stress_relaxation(stress, 1 * u.picosecond, 1 * u.nanometer**3, 300 * u.kelvin, blocks=30)
    result = stress_relaxation(stress, 1 * u.picosecond, 1 * u.nanometer**3, 300 * u.kelvin)
    with pytest.raises(TypeError, match="omega must be an openmm.unit Quantity"):
        result.storage_loss(0.1)


def test_the_isotropic_average_is_rotation_invariant():
    """With the weights of the module docstring, G(t) of a rotated tensor series R P R^T is G(t) of P, for any series.

    sum_ab <s_ab(t) s_ab(0)> of the traceless part is a rotation invariant; other weights of the six channels are not.
    """
    rng = np.random.default_rng(4)
    p = ornstein_uhlenbeck(4096, 5.0, channels=6, seed=5) * [1.0, 2.0, 0.5, 1.5, 0.7, 1.1]  # anisotropic on purpose
    tensor = np.empty((len(p), 3, 3))
    for (a, b), column in zip([(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)], p.T):
        tensor[:, a, b] = tensor[:, b, a] = column
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rotated = np.einsum("ab,nbc,dc->nad", q, tensor, q)[:, [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    args = (1 * u.picosecond, 100 * u.nanometer**3, 300 * u.kelvin)
    np.testing.assert_allclose(stress_relaxation(rotated, *args, blocks=2).per_block,
                               stress_relaxation(p, *args, blocks=2).per_block, rtol=1e-9, atol=1e-12)


def test_a_cut_off_last_block_is_left_out():
    """StressReporter starts a new correlator every block; the run's last one, a few samples long, must not cut the lags."""
    x = isotropic_stress(3 * 512 + 3, 5.0, 1.0, seed=6)
    from openmm_kernelbd.analysis.rheology import new_correlator, stress_channels

    channels = stress_channels(x)
    correlators = [new_correlator().add_series(channels[i:i + 512]) for i in range(0, len(channels), 512)]
    assert [c.samples for c in correlators] == [512, 512, 512, 3]
    args = (1 * u.picosecond, 100 * u.nanometer**3, 300 * u.kelvin)
    result = stress_relaxation(correlators, *args)
    assert result.n_blocks == 3 and result.times[-1] >= 100
    np.testing.assert_allclose(result.per_block, stress_relaxation(correlators[:3], *args).per_block)
