"""Weighting kernels w(r) that turn particle positions into a density.

A kernel here is a polynomial in ``x = r/rc`` on ``0 <= x < 1`` and zero beyond,
normalised so that its integral over 3D space is 1 (docs/theory.md eq 2.1). The
polynomial coefficients are the single definition from which both the numpy
functions (value, first and second derivative) and the OpenMM expression are
generated, so the two cannot drift apart.

Lucy's kernel (docs/theory.md eq 2.2)::

    w(r) = 105/(16 pi rc^3) (1 + 3 r/rc) (1 - r/rc)^3
         = 105/(16 pi rc^3) (1 - 6 x^2 + 8 x^3 - 3 x^4)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


def cutoff_from_neighbors(n_neighbors: float, number_density: float) -> float:
    """Kernel range rc [nm] holding ``Nc = (4 pi/3) rc^3 n`` ideal neighbours (eq 26)."""
    if not n_neighbors > 0:
        raise ValueError(f"the neighbour count Nc must be positive, got {n_neighbors!r}")
    if not number_density > 0:
        raise ValueError(f"the number density must be positive, got {number_density!r}")
    return (3.0 * n_neighbors / (4.0 * math.pi * number_density)) ** (1.0 / 3.0)


def neighbors_from_cutoff(cutoff: float, number_density: float) -> float:
    """Ideal neighbour count ``Nc = (4 pi/3) rc^3 n`` within the kernel range."""
    if not cutoff > 0:
        raise ValueError(f"the kernel cutoff must be positive, got {cutoff!r}")
    return 4.0 * math.pi / 3.0 * cutoff**3 * number_density


@dataclass(frozen=True)
class PolynomialKernel:
    """A compact kernel ``w(r) = A/rc^3 * p(r/rc)`` for r < rc, with p a polynomial.

    ``coefficients`` are those of p in increasing powers of x; the normalisation
    A is computed so that the 3D integral of w is 1.
    """

    name: str
    coefficients: tuple[float, ...]

    @property
    def normalization(self) -> float:
        """A in ``w = A/rc^3 p(x)``: 1/(4 pi int_0^1 x^2 p(x) dx)."""
        moment = sum(c / (k + 3) for k, c in enumerate(self.coefficients))
        return 1.0 / (4.0 * math.pi * moment)

    def _poly(self, derivative: int) -> np.polynomial.Polynomial:
        return np.polynomial.Polynomial(self.coefficients).deriv(derivative)

    def _evaluate(self, r, cutoff: float, derivative: int):
        x = np.asarray(r, dtype=float) / cutoff
        scale = self.normalization / cutoff ** (3 + derivative)
        return np.where(x < 1.0, scale * self._poly(derivative)(x), 0.0)

    def value(self, r, cutoff: float):
        """w(r) [nm^-3] for distances r [nm]."""
        return self._evaluate(r, cutoff, 0)

    def derivative(self, r, cutoff: float):
        """dw/dr [nm^-4]."""
        return self._evaluate(r, cutoff, 1)

    def second_derivative(self, r, cutoff: float):
        """d2w/dr2 [nm^-5]."""
        return self._evaluate(r, cutoff, 2)

    def self_value(self, cutoff: float) -> float:
        """w(0) [nm^-3], the self term of every particle's density (eq 13)."""
        return float(self.value(0.0, cutoff))

    def expression(self, distance: str, cutoff: float) -> str:
        """OpenMM expression for w(distance), valid for distance < cutoff.

        The force's own cutoff removes pairs beyond rc; the polynomial and its
        first two derivatives vanish there for Lucy's kernel, so nothing jumps.
        Constants are written with ``repr`` so no digits are lost.
        """
        scale = self.normalization / cutoff**3
        horner = repr(float(self.coefficients[-1]))
        for c in reversed(self.coefficients[:-1]):
            horner = f"{float(c)!r} + x*({horner})"
        return f"{scale!r}*({horner}); x = {distance}/{float(cutoff)!r}"


#: Lucy's kernel (1 + 3x)(1 - x)^3 = 1 - 6x^2 + 8x^3 - 3x^4, A = 105/(16 pi).
LUCY = PolynomialKernel("lucy", (1.0, 0.0, -6.0, 8.0, -3.0))


def kernel_transform(kernel: PolynomialKernel, q) -> np.ndarray:
    """The 3D Fourier transform ``w^(q)`` of a normalised kernel at ``q = k rc`` (1 at q = 0).

    ``w^(q) = int_0^1 4 pi A x^2 p(x) sin(q x)/(q x) dx`` at rc = 1 (A the
    normalisation, p the polynomial), by 200-point Gauss-Legendre quadrature,
    exact to round-off for a polynomial times a smooth sinc at q <~ 30.
    """
    x, weights = np.polynomial.legendre.leggauss(200)
    x, weights = 0.5 * (x + 1.0), 0.5 * weights
    radial = 4.0 * math.pi * kernel.normalization * x**2 * np.polynomial.Polynomial(kernel.coefficients)(x)
    return (np.sinc(np.outer(np.atleast_1d(np.asarray(q, dtype=float)), x) / math.pi) * radial) @ weights


#: The grid of ``transform_grid``: q = k rc from (almost) 0 to 30 in steps of 1e-3.
TRANSFORM_GRID = np.linspace(1e-6, 30.0, 30001)


@lru_cache(maxsize=None)
def transform_grid(kernel: PolynomialKernel) -> tuple[np.ndarray, np.ndarray]:
    """``(q, w^(q))`` on ``TRANSFORM_GRID``, cached: where maxima over q are read (stiffness, stiff band)."""
    return TRANSFORM_GRID, kernel_transform(kernel, TRANSFORM_GRID)
