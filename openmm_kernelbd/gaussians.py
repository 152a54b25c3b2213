"""Standard normal numbers keyed by (seed, step): what Leimkuhler-Matthews' noise force draws each step.

``keyed_normals(seed, step, out)`` fills ``out`` with independent standard normals
that depend on the pair (seed, step) alone, so that any evaluation at one step, a
resumed checkpoint included, draws the same numbers without replaying the steps before.

How (docs/theory.md section 6.1):

- **The key.** SplitMix64 (Steele, Lea & Flood, OOPSLA 2014) mixes the seed and the step
  into one 64-bit word; for one seed, distinct steps give distinct words (the mix is a
  bijection of 64-bit words). Four more SplitMix64 outputs from that word seed the
  generator, as xoshiro's authors advise for seeding it.
- **The bits.** xoshiro256** (Blackman & Vigna, ACM TOMS 2021): 256 bits of state, period
  2^256 - 1, every output bit usable. Each step's stream starts at its own point of that
  period, so the 3N-odd words of two steps' streams do not overlap in any run.
- **The normals.** Marsaglia & Tsang's ziggurat (J. Stat. Softw. 5(8), 2000) with 256
  layers and 53-bit uniforms, so every value is a double-precision normal. One 64-bit word
  gives the layer (its lowest 8 bits), the sign (bit 8) and the uniform (the top 53 bits);
  98.5 % of draws end at the first comparison (the mean of x_{i+1}/x_i over the layers). The rest test the wedge under the
  density, or draw from the tail beyond r by Marsaglia's exponential method, with further
  words of the same stream. The table is built here from its two defining conditions
  (``ziggurat_table``) and checked against the paper's r in tests/test_gaussians.py.

numpy's ``Generator.standard_normal`` on a PCG64 stream advanced to the step costs about 3x
as much per number on this package's test machine (docs/benchmarks/lm_tax/session15/).
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba
except ImportError:  # the package runs without numba (the CustomGBForce backend): the same code, in Python
    numba = None


def _compiled(inline: str = "never"):
    """numba's ``njit`` (cached on disk where it can be) or, without numba, the plain function.

    In Python the same code gives the same numbers, far more slowly.
    """

    def decorate(function):
        if numba is None:
            return function
        try:
            return numba.njit(cache=True, inline=inline)(function)
        except RuntimeError:  # no writable cache directory
            return numba.njit(inline=inline)(function)

    return decorate


#: The generator's name, kept in checkpoints of LM runs (running/checkpoint.py): a run resumed
#: under another generator continues correctly in law, but not with the numbers it would have drawn.
GENERATOR = "keyed_normals 1 (SplitMix64-keyed xoshiro256**, 256-layer ziggurat)"
#: Layers of the ziggurat: the lowest 8 bits of a word pick one.
LAYERS = 256
#: 2^-53: a 53-bit integer times this is a uniform number in [0, 1).
_UNIT = 1.0 / 9007199254740992.0

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


def _density(x: float) -> float:
    return math.exp(-0.5 * x * x)


def _inverse_density(y: float) -> float:
    return math.sqrt(-2.0 * math.log(y))


def _tail_area(r: float) -> float:
    """The area under exp(-x^2/2) beyond r."""
    return math.sqrt(0.5 * math.pi) * math.erfc(r / math.sqrt(2.0))


def ziggurat_table(layers: int = LAYERS) -> tuple[float, float, np.ndarray]:
    """(r, v, x): the ziggurat of ``layers`` layers of area v under f(x) = exp(-x^2/2), x >= 0.

    The base layer is the strip [0, r] x [0, f(r)] with the tail beyond r, of area
    v = r f(r) + (tail area); each layer above is a rectangle [0, x_i] x [f(x_i), f(x_{i+1})]
    of the same area, so x_{i+1} = f^-1(f(x_i) + v / x_i); the top one ends at f = 1.
    r solves that the top layer's area is v too (bisection). ``x`` holds x_0 = v / f(r)
    (the base layer's width as a rectangle of area v), x_1 = r, ..., x_{layers - 1} and
    x_layers = 0.
    """

    def top_excess(r):
        """The area the top layer lacks to be v (> 0: r too small)."""
        v = r * _density(r) + _tail_area(r)
        x = r
        for _ in range(layers - 2):
            y = _density(x) + v / x
            if y >= 1.0:  # the layers reach the top before there are enough of them
                return 1.0
            x = _inverse_density(y)
        return v - x * (1.0 - _density(x))

    low, high = 1.0, 10.0
    for _ in range(64):  # the bracket shrinks to 9 / 2^64, below a double's resolution at r
        middle = 0.5 * (low + high)
        if top_excess(middle) > 0.0:
            low = middle
        else:
            high = middle
    r = 0.5 * (low + high)
    v = r * _density(r) + _tail_area(r)
    x = np.empty(layers + 1)
    x[0], x[1] = v / _density(r), r
    for i in range(1, layers - 1):
        x[i + 1] = _inverse_density(_density(x[i]) + v / x[i])
    x[layers] = 0.0
    return r, v, x


_R, _, _X = ziggurat_table()
#: Per layer: a 53-bit uniform j gives |z| = j * _WIDTH[i] ...
_WIDTH = _X[:-1] * _UNIT
#: ... which lies under the density wherever j < _INSIDE[i] (|z| < x_{i+1}).
_INSIDE = np.floor(_X[1:] / _X[:-1] * 2.0**53).astype(np.uint64)
#: f(x_i): the heights of the layers' edges.
_HEIGHT = np.exp(-0.5 * _X**2)


@_compiled(inline="always")
def _mix(z):
    """SplitMix64's output function: a bijection of 64-bit words."""
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@_compiled(inline="always")
def _rotate(v, k):
    return (v << np.uint64(k)) | (v >> np.uint64(64 - k))


@_compiled(inline="always")
def _next(s0, s1, s2, s3):
    """xoshiro256**: one output word and the next state."""
    word = _rotate(s1 * np.uint64(5), 7) * np.uint64(9)
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotate(s3, 45)
    return word, s0, s1, s2, s3


@_compiled()
def _fill(seed, step, out, width, inside, height, r):
    key = _mix(np.uint64(seed) * _GOLDEN) ^ _mix(np.uint64(step) + _GOLDEN)
    key += _GOLDEN
    s0 = _mix(key)
    key += _GOLDEN
    s1 = _mix(key)
    key += _GOLDEN
    s2 = _mix(key)
    key += _GOLDEN
    s3 = _mix(key)
    for n in range(out.shape[0]):
        while True:
            word, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
            layer = np.int64(word & np.uint64(LAYERS - 1))
            j = word >> np.uint64(11)
            z = np.float64(np.int64(j)) * width[layer]  # j < 2^53: the signed conversion is exact (and one instruction)
            if j < inside[layer]:
                break
            extra, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
            if layer == 0:  # beyond r: Marsaglia's tail method (z = r + a, a exponential at rate r, accepted with exp(-a^2/2))
                second, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                a = -math.log(1.0 - np.float64(np.int64(extra >> np.uint64(11))) * _UNIT) / r
                b = -math.log(1.0 - np.float64(np.int64(second >> np.uint64(11))) * _UNIT)
                if 2.0 * b > a * a:
                    z = r + a
                    break
            elif height[layer] + np.float64(np.int64(extra >> np.uint64(11))) * _UNIT * (height[layer + 1] - height[layer]) < math.exp(-0.5 * z * z):
                break  # under the density in the wedge
            # rejected: draw again from the start
        # the sign by a multiply by +-1 (exact), not a branch that a random bit mispredicts half the time
        out[n] = z * (1.0 - 2.0 * np.float64(np.int64((word >> np.uint64(8)) & np.uint64(1))))


def keyed_normals(seed: int, step: int, out: np.ndarray) -> np.ndarray:
    """Fill ``out`` (a C-contiguous float64 array, any shape) with standard normals keyed by
    (``seed``, ``step``), both non-negative ints below 2^64; returns ``out``."""
    if not (out.dtype == np.float64 and out.flags.c_contiguous):
        raise ValueError(f"out must be a C-contiguous float64 array, got {out.dtype} (contiguous: {out.flags.c_contiguous})")
    for name, value in (("seed", seed), ("step", step)):
        if not (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 0 <= value < 2**64):
            raise ValueError(f"{name} must be an int in [0, 2^64), got {value!r}")
    arguments = (np.uint64(seed), np.uint64(step), out.reshape(out.size), _WIDTH, _INSIDE, _HEIGHT, _R)
    if numba is None:
        with np.errstate(over="ignore"):  # numpy's uint64 scalars wrap as the generator means them to
            _fill(*arguments)
    else:  # compiled integers wrap: no errstate, whose set-up costs microseconds every step
        _fill(*arguments)
    return out
