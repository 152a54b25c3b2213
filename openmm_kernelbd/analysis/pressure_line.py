"""The NVT pressure curve P(n) through three measured points, and what follows from it.

A pure function of the measurements (``measure.nvt_pressure_slope`` runs the
simulations): the quadratic

    P(n) = c0 + c1 x + c2 x^2,    x = n - n_1 (the middle density)

through three (n_i, P_i ± s_i) with independent errors, its root P(n*) = P_target
on the mechanically stable branch (dP/dn > 0), the slope and the isothermal
compressibility kappa = 1/(n dP/dn) anywhere, and first-order error propagation
of all of them from the s_i (the root's error enters kappa at the root).

Why three points: the kernel fluid's P(n) bends strongly near a spinodal (W100t at
Nc = 64: the slope changes 2.3x across n (1 -+ 1 %), issue 23), and a straight line
through two outer points then misses the root by many standard errors, while its
slope at the middle is unaffected (for equal spacing the chord slope equals the
quadratic's slope at the middle).

Units: whatever the caller uses (``measure`` uses nm^-3 and kJ/mol/nm^3).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .statistics import Estimate


@dataclasses.dataclass(frozen=True)
class PressureCurve:
    """The quadratic through three (density, pressure Estimate) points, densities increasing."""

    densities: tuple
    pressures: tuple  # Estimate per density

    def __post_init__(self):
        n = np.asarray(self.densities, dtype=float)
        if n.shape != (3,) or len(self.pressures) != 3:
            raise ValueError(f"a pressure curve needs exactly three densities and pressures, got {len(self.densities)} and {len(self.pressures)}")
        if not np.all(np.diff(n) > 0):
            raise ValueError(f"the densities must increase, got {tuple(self.densities)}")

    @property
    def _x(self) -> np.ndarray:
        return np.asarray(self.densities, dtype=float) - self.densities[1]

    @property
    def _inverse_vandermonde(self) -> np.ndarray:
        # coefficients (c0, c1, c2) = V^-1 P, V[i] = (1, x_i, x_i^2)
        return np.linalg.inv(np.vander(self._x, 3, increasing=True))

    @property
    def coefficients(self) -> np.ndarray:
        """(c0, c1, c2) of P = c0 + c1 x + c2 x^2, x = n - densities[1]."""
        return self._inverse_vandermonde @ np.array([p.value for p in self.pressures])

    @property
    def _covariance(self) -> np.ndarray:
        a = self._inverse_vandermonde
        return a @ np.diag([p.error**2 for p in self.pressures]) @ a.T

    def _estimate(self, value: float, gradient) -> Estimate:
        """value with the error of a function of the coefficients whose gradient is given."""
        g = np.asarray(gradient, dtype=float)
        return Estimate(value, math.sqrt(max(float(g @ self._covariance @ g), 0.0)))

    def pressure(self, n: float) -> Estimate:
        x = n - self.densities[1]
        return self._estimate(float(self.coefficients @ (1.0, x, x * x)), (1.0, x, x * x))

    def slope(self, n: float) -> Estimate:
        """dP/dn at ``n``."""
        c0, c1, c2 = self.coefficients
        x = n - self.densities[1]
        return self._estimate(c1 + 2.0 * c2 * x, (0.0, 1.0, 2.0 * x))

    def compressibility(self, n: float) -> Estimate:
        """kappa = 1/(n dP/dn) at ``n`` (negative where the fit falls: reported as measured)."""
        s = self.slope(n)
        kappa = 1.0 / (n * s.value)
        return Estimate(kappa, abs(kappa) * s.error / abs(s.value))

    @property
    def curvature_term(self) -> Estimate:
        """P at the middle density minus the chord through the outer two, there:
        c2 (x_0 x_2) for any spacing, -c2 (n delta)^2 for equal spacing n (1 -+ delta).
        Its size against its error says whether a straight line is good enough."""
        n0, n1, n2 = self.densities
        weight = (n1 - n0) / (n2 - n0)
        low, mid, high = self.pressures
        value = mid.value - ((1.0 - weight) * low.value + weight * high.value)
        error = math.sqrt(mid.error**2 + ((1.0 - weight) * low.error) ** 2 + (weight * high.error) ** 2)
        return Estimate(value, error)

    def _root_x(self, target: float) -> float:
        c0, c1, c2 = self.coefficients
        # Roots of c2 x^2 + c1 x + (c0 - target) on the stable branch (c1 + 2 c2 x > 0); the
        # one nearest the middle. The stable root is unique: -b/(2a) splits the branches.
        if c2 == 0.0 or abs(c2) * max(abs(v) for v in self._x) < 1e-12 * abs(c1):
            candidates = [-(c0 - target) / c1] if c1 != 0.0 else []
        else:
            disc = c1 * c1 - 4.0 * c2 * (c0 - target)
            candidates = [] if disc < 0 else [(-c1 + sign * math.sqrt(disc)) / (2.0 * c2) for sign in (1.0, -1.0)]
        stable = [x for x in candidates if c1 + 2.0 * c2 * x > 0.0]
        if not stable:
            raise ValueError(
                f"the pressure curve through {self._describe()} does not reach the target {target:.6g} on a branch where "
                "the pressure rises with density: the fluid is mechanically unstable there (a spinodal), or the "
                "densities are too far from the root")
        return min(stable, key=abs)

    def root(self, target: float) -> Estimate:
        """n* with P(n*) = ``target`` on the stable branch; error from dx*/dc = -(1, x*, x*^2)/P'(n*)."""
        x = self._root_x(target)
        s = self.slope(self.densities[1] + x).value
        return self._estimate(self.densities[1] + x, np.array([1.0, x, x * x]) / -s)

    def compressibility_at_root(self, target: float) -> Estimate:
        """kappa = 1/(n* P'(n*)) at the root, its error including the root's own."""
        c0, c1, c2 = self.coefficients
        x = self._root_x(target)
        n = self.densities[1] + x
        s = c1 + 2.0 * c2 * x
        dx = np.array([1.0, x, x * x]) / -s  # d x*/dc
        d_ns = s * dx + n * (np.array([0.0, 1.0, 2.0 * x]) + 2.0 * c2 * dx)  # d(n* P'(n*))/dc
        kappa = 1.0 / (n * s)
        return self._estimate(kappa, -kappa * kappa * d_ns)

    def recentred(self, target: float, max_relative_move: float) -> float | None:
        """None when the stable root lies within the outer densities; otherwise a new middle
        density: a Newton step from the end nearer ``target`` (with the fit's slope there, the
        chord's where that is not positive), moving the middle by at most
        ``max_relative_move`` of itself."""
        n0, n1, n2 = self.densities
        try:
            if n0 <= self._root_x(target) + n1 <= n2:
                return None
        except ValueError:
            pass
        low, _, high = self.pressures
        end, p_end = (n0, low.value) if abs(low.value - target) < abs(high.value - target) else (n2, high.value)
        slope = self.slope(end).value
        if not slope > 0.0:
            slope = (high.value - low.value) / (n2 - n0)
        if not slope > 0.0:
            raise ValueError(f"the pressure falls with density across {self._describe()}: no stable root to search for")
        move = float(np.clip(end + (target - p_end) / slope - n1, -max_relative_move * n1, max_relative_move * n1))
        return n1 + move

    def chord_root(self, target: float) -> Estimate:
        """Where the straight line through the outer two points meets ``target`` (the two-point
        route before issue 23; biased where P(n) bends, kept to show by how much)."""
        (n0, _, n2), (low, _, high) = self.densities, self.pressures
        slope = (high.value - low.value) / (n2 - n0)
        mean_p, centre = 0.5 * (low.value + high.value), 0.5 * (n0 + n2)
        return Estimate(centre - (mean_p - target) / slope, 0.5 * math.hypot(low.error, high.error) / abs(slope))

    def _describe(self) -> str:
        return ", ".join(f"({n:.6g}, {p.value:.6g} ± {p.error:.2g})" for n, p in zip(self.densities, self.pressures))
