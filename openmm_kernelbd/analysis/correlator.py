"""The multiple-tau correlator: time autocorrelations on the fly, at logarithmically spaced lags.

After Ramirez, Sukumaran, Vorselaars and Likhtman, J. Chem. Phys. 133,
154103 (2010) (the scheme behind LAMMPS ``fix ave/correlate/long``). The
correlator keeps ``levels`` buffers of the ``points`` latest values. Level 0
holds the samples themselves; every ``averaging`` values that reach level k
are averaged into one value for level k+1. A value pushed into level k is
multiplied with the values of that buffer j = 0 .. points-1 places back,
which gives the correlation at lag ``j * averaging**k`` samples. Level 0
reports lags 0 .. points-1; a level k >= 1 reports only its lags
``j >= points / averaging``, because the smaller ones are those of a lower
level, measured there with less averaging.

Memory and work per sample are ``O(points * levels)``, however long the
run: a run of n samples reaches lags up to about
``points * averaging**(levels-1)`` without storing the series.

The price is known exactly. At level k the correlator estimates
``<A_bar(t + L) A_bar(t)>`` of the block means ``A_bar`` over
``w = averaging**k`` consecutive samples, so its expectation is the true
autocorrelation C smoothed by a triangle,
``sum_{d=-(w-1)}^{w-1} (w - |d|) C(L + d) / w^2``
(Ramirez et al., their Eq. 14); level 0 (w = 1) is exact.
``smoothed_exponential`` gives that expectation for C = exp(-|t|/tau).
Means are not subtracted (the stresses this is fed with have mean zero).
"""

from __future__ import annotations

import numpy as np

#: Ramirez et al. recommend p = 16, m = 2 (their systematic error is then below 1e-3 of C(0)
#: for exponential decays, their Fig. 2); LAMMPS ave/correlate/long has the same defaults.
DEFAULT_POINTS = 16
DEFAULT_AVERAGING = 2
#: Levels enough for 16 * 2^29 ~ 1e10 samples of lag: never the limit in practice.
DEFAULT_LEVELS = 30


class MultipleTauCorrelator:
    """Autocorrelations of ``channels`` series fed one sample at a time (module docstring).

    Parameters
    ----------
    channels : int
        Number of series correlated side by side (each with itself).
    points : int
        Values kept per level, p (even, divisible by ``averaging``).
    averaging : int
        Values averaged into one of the next level, m (>= 2).
    levels : int
        Number of levels.
    """

    def __init__(self, channels: int, points: int = DEFAULT_POINTS, averaging: int = DEFAULT_AVERAGING,
                 levels: int = DEFAULT_LEVELS):
        for name, value, low in (("channels", channels, 1), ("points", points, 2), ("averaging", averaging, 2),
                                 ("levels", levels, 1)):
            if not (isinstance(value, (int, np.integer)) and value >= low):
                raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
        if points % averaging:
            raise ValueError(f"points ({points}) must be a multiple of averaging ({averaging})")
        self.channels, self.points, self.averaging, self.levels = int(channels), int(points), int(averaging), int(levels)
        self._buffer = np.zeros((levels, points, channels))  # newest value at index 0
        self._filled = np.zeros(levels, dtype=np.int64)
        self._sum = np.zeros((levels, points, channels))
        self._count = np.zeros((levels, points), dtype=np.int64)
        self._accumulator = np.zeros((levels, channels))
        self._accumulated = np.zeros(levels, dtype=np.int64)
        self.samples = 0

    def add(self, values) -> None:
        """Feed one sample: an array of ``channels`` values."""
        value = np.asarray(values, dtype=float).reshape(self.channels)
        self.samples += 1
        level = 0
        while level < self.levels:
            buffer = self._buffer[level]
            buffer[1:] = buffer[:-1].copy()
            buffer[0] = value
            filled = self._filled[level] = min(self._filled[level] + 1, self.points)
            self._sum[level, :filled] += value * buffer[:filled]
            self._count[level, :filled] += 1
            self._accumulator[level] += value
            self._accumulated[level] += 1
            if self._accumulated[level] < self.averaging:
                break
            value = self._accumulator[level] / self.averaging
            self._accumulator[level] = 0.0
            self._accumulated[level] = 0
            level += 1

    def add_series(self, series) -> "MultipleTauCorrelator":
        """Feed every row of a (n_samples, channels) array, in order; returns self."""
        series = np.asarray(series, dtype=float)
        if series.ndim == 1 and self.channels == 1:
            series = series[:, None]
        if series.ndim != 2 or series.shape[1] != self.channels:
            raise ValueError(f"series must have shape (n_samples, {self.channels}), got {series.shape}")
        for row in series:
            self.add(row)
        return self

    def _reported(self):
        """(level, j) of every reported lag, in increasing lag order."""
        first = self.points // self.averaging
        return [(0, j) for j in range(self.points)] + [(k, j) for k in range(1, self.levels) for j in range(first, self.points)]

    def lags(self) -> np.ndarray:
        """Lags [samples] of the reported correlations that have at least one product."""
        return np.array([j * self.averaging**k for k, j in self._reported() if self._count[k, j] > 0], dtype=np.int64)

    def correlation(self) -> np.ndarray:
        """Autocorrelation per channel at ``lags()``, shape (n_lags, channels): the mean product at each lag."""
        rows = [self._sum[k, j] / self._count[k, j] for k, j in self._reported() if self._count[k, j] > 0]
        return np.array(rows).reshape(-1, self.channels)

    def counts(self) -> np.ndarray:
        """Number of products behind each reported lag, (n_lags,)."""
        return np.array([self._count[k, j] for k, j in self._reported() if self._count[k, j] > 0], dtype=np.int64)

    def block_widths(self) -> np.ndarray:
        """Samples averaged into each value behind each reported lag, averaging**level, (n_lags,)."""
        return np.array([self.averaging**k for k, j in self._reported() if self._count[k, j] > 0], dtype=np.int64)


def smoothed_exponential(lags, tau: float, width) -> np.ndarray:
    """The correlator's expectation for C(t) = exp(-|t|/tau) at lags [samples] >= width - 1, with block width ``width``.

    ``sum_{a,b=0}^{w-1} exp(-(L + a - b)/tau) / w^2 = exp(-L/tau) (sinh(w/(2 tau)) / (w sinh(1/(2 tau))))^2``.
    """
    lags, width = np.asarray(lags, dtype=float), np.asarray(width, dtype=float)
    factor = (np.sinh(width / (2.0 * tau)) / (width * np.sinh(1.0 / (2.0 * tau)))) ** 2
    return np.exp(-lags / tau) * factor
