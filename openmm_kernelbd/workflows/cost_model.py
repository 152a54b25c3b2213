"""What a step costs: ms/step from N, Nc, integrator, backend and threads.

The model is fitted once to timings measured by ``benchmarks/bench_cost_model.py``
(interleaved passes, fastest pass per setting, load recorded; the raw table is
``docs/benchmarks/cost_model.csv``, the fit ``data/cost_model.csv``). For each
(backend, integrator, threads) it is

    ms/step = a + b N + c N Nc,

the fixed per-step overhead, the per-particle work (integrator, cell list, the
PythonForce round trip) and the pair work (each particle has about Nc
neighbours inside rc). The relative scatter of the measured medians about the
fit is the model's error (``Estimate.error``); a chart or the advisor that ranks
settings by cost compares differences against it.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..analysis import Estimate

#: The fitted coefficients shipped with the package.
DEFAULT_FIT = Path(__file__).parent.parent / "data" / "cost_model.csv"
FIT_FIELDS = ("backend", "integrator", "threads", "a_ms", "b_ms", "c_ms", "relative_scatter", "points")


def design(n_particles, n_neighbors) -> np.ndarray:
    """Columns 1, N, N Nc of the linear model."""
    n = np.asarray(n_particles, dtype=float)
    nc = np.asarray(n_neighbors, dtype=float)
    return np.column_stack([np.ones_like(n), n, n * nc])


@dataclass(frozen=True)
class StepCost:
    """ms/step = a + b N + c N Nc for one backend, integrator and thread count."""

    backend: str
    integrator: str
    threads: int
    a_ms: float
    b_ms: float
    c_ms: float
    relative_scatter: float
    points: int

    def ms_per_step(self, n_particles, n_neighbors) -> Estimate:
        value = float(design([n_particles], [n_neighbors])[0] @ (self.a_ms, self.b_ms, self.c_ms))
        return Estimate(value, self.relative_scatter * value)


def fit(rows, statistic: str = "ms_min") -> list[StepCost]:
    """Fit the model to measured rows (dicts with backend, integrator, threads,
    particles, nc and the ``statistic`` column, ms/step), one fit per (backend,
    integrator, threads).

    The default statistic is the fastest of the interleaved passes: on a shared
    machine other jobs only ever add time, so the minimum is the closest to the
    step's own cost. Non-negative least squares on the relative residuals
    (weights 1/ms), so small and large systems count alike and no term goes
    negative; the scatter is the rms relative residual with the three fitted
    parameters taken off the degrees of freedom.
    """
    from scipy.optimize import nnls

    groups = {}
    for row in rows:
        groups.setdefault((row["backend"], row["integrator"], int(row["threads"])), []).append(row)
    fits = []
    for (backend, integrator, threads), group in sorted(groups.items()):
        if len(group) < 4:
            raise ValueError(f"{backend}/{integrator}/{threads} thread(s): {len(group)} points, need at least 4 to fit 3 parameters")
        ms = np.array([float(r[statistic]) for r in group])
        x = design([r["particles"] for r in group], [r["nc"] for r in group])
        scale = np.array([1.0, 1e-3, 1e-5])  # columns of similar size for the solver
        coefficients = nnls(x * scale / ms[:, None], np.ones_like(ms))[0] * scale
        residual = x @ coefficients / ms - 1.0
        scatter = math.sqrt(float(np.sum(residual**2)) / (len(ms) - 3))
        fits.append(StepCost(backend, integrator, threads, *map(float, coefficients), scatter, len(ms)))
    return fits


def write_fit(fits, path) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIT_FIELDS)
        writer.writeheader()
        for f in fits:
            writer.writerow({name: getattr(f, name) for name in FIT_FIELDS})


class CostModel:
    """The fitted step costs; ``ms_per_step(N, Nc, integrator, backend, threads)``."""

    def __init__(self, fits):
        self._fits = {(f.backend, f.integrator, f.threads): f for f in fits}

    @classmethod
    def load(cls, path=DEFAULT_FIT) -> "CostModel":
        with open(path, newline="") as handle:
            rows = list(csv.DictReader(handle))
        return cls([StepCost(r["backend"], r["integrator"], int(r["threads"]), float(r["a_ms"]), float(r["b_ms"]),
                             float(r["c_ms"]), float(r["relative_scatter"]), int(r["points"])) for r in rows])

    @property
    def settings(self) -> list[tuple]:
        return sorted(self._fits)

    def ms_per_step(self, n_particles, n_neighbors, integrator: str = "euler", backend: str = "numba", threads: int = 1) -> Estimate:
        """Predicted ms/step with its error (the fit's relative scatter)."""
        key = (backend, integrator, int(threads))
        if key not in self._fits:
            known = ", ".join("/".join(map(str, k)) for k in self.settings)
            raise ValueError(f"no measured cost for backend {backend!r}, integrator {integrator!r}, {threads} thread(s); measured: {known}")
        return self._fits[key].ms_per_step(n_particles, n_neighbors)
