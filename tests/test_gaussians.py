"""The keyed standard normals of LM's noise (openmm_kernelbd/gaussians.py): the table, the bits, the law.

The statistical checks use fixed keys, so each gives the same verdict on every run; each
bound is five standard errors of its statistic (or a chi-square p-value of 1e-4), so a
correct generator passes with room, and the mutants named beside each test fail it.
"""

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

import gaussian_twin
from openmm_kernelbd.gaussians import LAYERS, keyed_normals, ziggurat_table

#: Marsaglia & Tsang (J. Stat. Softw. 5(8), 2000), the 256-layer normal ziggurat: r and v.
PAPER_R, PAPER_V = 3.6541528853610088, 0.00492867323399
#: Draws for the law's checks: 4e6 (30 ms), so that the wedges' share (1.5 % of draws reach
#: them) is measured to a few per cent.
DRAWS = 4_000_000


def test_the_ziggurat_table_has_equal_layers_and_the_papers_r():
    r, v, x = ziggurat_table()
    assert r == pytest.approx(PAPER_R, rel=1e-15)
    assert v == pytest.approx(PAPER_V, rel=1e-11)  # the paper prints v to 12 significant digits
    f = np.exp(-0.5 * x**2)
    assert len(x) == LAYERS + 1 and x[1] == r and x[-1] == 0.0
    assert x[0] * f[1] == pytest.approx(v, rel=1e-14)  # the base layer as a rectangle of area v
    assert x[1:-1] * (f[2:] - f[1:-1]) == pytest.approx(np.full(LAYERS - 1, v), rel=1e-10)  # every layer, the top one to f = 1


def test_keyed_normals_match_a_python_twin_on_every_path():
    # 30 000 numbers: about 450 draws go past the first comparison (1.5 %), 8 of them into the
    # tail beyond r: both slow paths are compared
    got = keyed_normals(9, 41, np.empty(30_000))
    twin = np.array(gaussian_twin.normals(9, 41, 30_000))
    assert np.sum(np.abs(twin) > gaussian_twin.R) >= 3  # the tail path ran
    assert got == pytest.approx(twin, rel=1e-13, abs=0)


def test_keyed_normals_follow_the_standard_normal_law():
    # Mutants that fail here: the wedge accepted without its test (chi-square), the tail
    # without its acceptance loop (the share beyond 4), a layer's width off by one layer.
    z = keyed_normals(123, 7, np.empty(DRAWS))
    n = len(z)
    assert abs(z.mean()) < 5 / math.sqrt(n)
    assert abs(z.var() - 1) < 5 * math.sqrt(2 / n)
    assert abs(stats.kurtosis(z)) < 5 * math.sqrt(24 / n)
    # 400 bins of equal probability under the normal law (each wedge of the ziggurat spans about one)
    edges = stats.norm.ppf(np.linspace(0, 1, 401))
    counts = np.histogram(z, bins=edges)[0]
    assert stats.chisquare(counts).pvalue > 1e-4
    for beyond in (3.0, gaussian_twin.R, 4.0, 4.5):  # the tail's share, binomial errors
        p = 2 * stats.norm.sf(beyond)
        assert abs(np.mean(np.abs(z) > beyond) - p) < 5 * math.sqrt(p * (1 - p) / n), beyond


def test_the_tail_beyond_r_follows_the_normal_law():
    # The draws beyond r come from Marsaglia's tail method alone: about 10 000 of them in 4e7
    # draws (ten keys), against the normal law's tail, P(Z > r + a | Z > r) = Q(r + a) / Q(r).
    # Mutant that fails: the tail's exponential accepted without its test.
    r = gaussian_twin.R
    beyond = np.concatenate([np.abs(z[np.abs(z) > r]) for z in (keyed_normals(77, k, np.empty(DRAWS)) for k in range(10))])
    assert len(beyond) > 9000
    tail_cdf = lambda value: 1 - stats.norm.sf(value) / stats.norm.sf(r)  # noqa: E731
    assert stats.kstest(beyond, tail_cdf).pvalue > 1e-4


def test_streams_of_different_steps_and_seeds_are_uncorrelated():
    # Mutant that fails: a key that ignores the step (the same stream at every step).
    n = 1_000_000
    a, b = keyed_normals(5, 10, np.empty(n)), keyed_normals(5, 11, np.empty(n))
    c = keyed_normals(6, 10, np.empty(n))
    bound = 5 / math.sqrt(n)
    for x, y in ((a, b), (a, c), (b, c), (a[:-1], a[1:])):  # across steps, seeds, and lag 1 in one stream
        assert abs(np.corrcoef(x, y)[0, 1]) < bound


def test_one_key_gives_the_same_numbers_in_any_shape_and_bad_input_is_refused():
    flat = keyed_normals(3, 8, np.empty(12))
    assert np.array_equal(keyed_normals(3, 8, np.empty((4, 3))).reshape(12), flat)
    assert not np.array_equal(keyed_normals(3, 9, np.empty(12)), flat)
    assert np.array_equal(keyed_normals(3, 8, np.empty(20))[:12], flat)  # a longer stream starts the same
    with pytest.raises(ValueError, match="C-contiguous float64 array, got float32"):
        keyed_normals(3, 8, np.empty(12, dtype=np.float32))
    with pytest.raises(ValueError, match="contiguous: False"):
        keyed_normals(3, 8, np.empty((4, 6))[:, ::2])
    with pytest.raises(ValueError, match=r"seed must be an int in \[0, 2\^64\), got -1"):
        keyed_normals(-1, 8, np.empty(12))
    with pytest.raises(ValueError, match="step must be an int"):
        keyed_normals(3, 2.0, np.empty(12))


def test_without_numba_the_same_code_gives_the_same_numbers():
    # The package imports and runs without numba (the CustomGBForce backend); LM's noise then
    # runs gaussians.py's kernels as plain Python, which must give the same bits.
    code = (
        "import sys; sys.modules['numba'] = None\n"  # makes 'import numba' fail
        "import numpy as np\n"
        "from openmm_kernelbd.gaussians import keyed_normals\n"
        "print(keyed_normals(9, 41, np.empty(3000)).tobytes().hex())\n"
    )
    result = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=120)
    assert bytes.fromhex(result.stdout.strip()) == keyed_normals(9, 41, np.empty(3000)).tobytes()


def test_importing_the_package_does_not_load_numba():
    # forces/__init__.py: numba is imported only when a numba force or term is built, or, here,
    # when LM's noise first draws. The integrators and the checkpoints import gaussians.py lazily.
    code = (
        "import sys\n"
        "import openmm_kernelbd, openmm_kernelbd.integrators, openmm_kernelbd.running.checkpoint, openmm_kernelbd.cli\n"
        "assert 'numba' not in sys.modules, 'numba was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
