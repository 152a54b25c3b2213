"""A pure-Python twin of ``openmm_kernelbd.gaussians``, written from the algorithms' papers, not from the package.

SplitMix64 (Steele, Lea & Flood 2014) and xoshiro256** (Blackman & Vigna 2021) on
Python integers masked to 64 bits, and Marsaglia & Tsang's ziggurat (2000) with its
table found by scipy's brentq instead of the package's bisection. Slow: for a few
thousand numbers.
"""

import math

from scipy.optimize import brentq
from scipy.special import erfc

MASK = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15


def mix(z):
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def rotate(v, k):
    return ((v << k) | (v >> (64 - k))) & MASK


class Xoshiro256StarStar:
    def __init__(self, seed, step):
        key = mix((seed * GOLDEN) & MASK) ^ mix((step + GOLDEN) & MASK)
        self.s = []
        for _ in range(4):
            key = (key + GOLDEN) & MASK
            self.s.append(mix(key))

    def next(self):
        s = self.s
        word = (rotate((s[1] * 5) & MASK, 7) * 9) & MASK
        t = (s[1] << 17) & MASK
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = rotate(s[3], 45)
        return word


def table(layers=256):
    """x_0 .. x_layers of the ziggurat of ``layers`` equal-area layers under exp(-x^2/2)."""
    f = lambda x: math.exp(-0.5 * x * x)  # noqa: E731

    def edges(r):
        v = r * f(r) + math.sqrt(math.pi / 2) * erfc(r / math.sqrt(2))
        x = [v / f(r), r]
        for _ in range(layers - 2):
            y = f(x[-1]) + v / x[-1]
            if y >= 1:  # r too small: the layers reach the top too soon
                return v, None
            x.append(math.sqrt(-2 * math.log(y)))
        return v, x

    def excess(r):  # the top layer's area less v (-v where the layers overshoot the top)
        v, x = edges(r)
        return -v if x is None else x[-1] * (1 - f(x[-1])) - v

    r = brentq(excess, 3.0, 4.5, xtol=1e-15, rtol=1e-15)
    return r, edges(r)[1] + [0.0]


R, X = table()


def normals(seed, step, count):
    """``count`` standard normals keyed by (seed, step), as the package's docstring describes them."""
    bits = Xoshiro256StarStar(seed, step)
    f = lambda x: math.exp(-0.5 * x * x)  # noqa: E731
    unit = 2.0**-53
    out = []
    while len(out) < count:
        word = bits.next()
        layer, negative, j = word & 255, (word >> 8) & 1, word >> 11
        z = j * (X[layer] * unit)
        if j * unit * X[layer] < X[layer + 1]:  # inside the layer's part under the density
            pass
        elif layer == 0:
            u1, u2 = (bits.next() >> 11) * unit, (bits.next() >> 11) * unit
            a, b = -math.log(1 - u1) / R, -math.log(1 - u2)
            if not 2 * b > a * a:
                continue
            z = R + a
        else:
            u = (bits.next() >> 11) * unit
            if not f(X[layer]) + u * (f(X[layer + 1]) - f(X[layer])) < f(z):
                continue
        out.append(-z if negative else z)
    return out
