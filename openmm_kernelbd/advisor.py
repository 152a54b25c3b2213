"""Advice: the cheapest kernel, integrator and time step that meet a requested accuracy.

It reads the measured accuracy-against-speed chart (``examples/accuracy_speed.py``,
committed under ``docs/accuracy_speed/`` and shipped as ``data/chart.csv``):
for each scene, Nc, integrator and dt/dt_crit, the measured n_sim/n_eos,
kappa_sim/kappa_eos and D_sim/D_Einstein with errors, and the cost. Outcomes
depend on the reduced compressibility kt_r, Nc and dt/dt_crit (MODEL.md
section 1), so a user's fluid is matched to the chart scene of nearest kt_r,
and the time step is that fraction of the fluid's own predicted dt_crit.

A chart entry meets a request when, for each quantity, the measured error
plus one standard error is within the tolerance. The density can instead be
fixed by calibrating Cw and the diffusion by C_zeta (``calibration``), so with
``calibrate=True`` those only need fixing, and the advice says which; the
compressibility cannot be calibrated and must be met as measured. Among the
entries that meet the request the cheapest is chosen: a looser request never
gets a longer kernel than it needs.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import openmm.unit as u

from .model import BrownianDynamics, KernelBDModel
from .stability import critical_timestep

#: The columns of a chart file.
CHART_FIELDS = (
    "scene", "kt_r", "nc", "integrator", "dt_fraction", "dt_ps",
    "density_ratio", "density_ratio_err", "compressibility_ratio", "compressibility_ratio_err",
    "diffusion_ratio", "diffusion_ratio_err", "ms_per_step", "cost", "particles", "steps",
)
#: The chart measured by examples/accuracy_speed.py (a copy of docs/accuracy_speed/chart.csv).
DEFAULT_CHART = Path(__file__).parent / "data" / "chart.csv"
_QUANTITIES = ("density", "compressibility", "diffusion")
#: Time steps above this fraction of the predicted dt_crit get a stability note.
CAUTIOUS_FRACTION = 0.6


def read_chart(path=DEFAULT_CHART) -> list[dict]:
    """Rows of a chart CSV, numbers as floats."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        raise ValueError(f"the chart {path} has no rows")
    text = {"scene", "integrator"}
    return [{k: (v if k in text else float(v)) for k, v in row.items()} for row in rows]


def worst_error(row) -> float:
    """The largest |ratio - 1| of density, compressibility and diffusion."""
    return max(abs(row[f"{q}_ratio"] - 1.0) for q in _QUANTITIES)


def pareto_front(rows) -> list[dict]:
    """Rows no other row of the same scene beats in both cost and worst error."""
    def beaten(r):
        return any(o is not r and o["scene"] == r["scene"] and o["cost"] <= r["cost"]
                   and worst_error(o) <= worst_error(r) and (o["cost"] < r["cost"] or worst_error(o) < worst_error(r))
                   for o in rows)
    return [r for r in rows if not beaten(r)]


@dataclass(frozen=True)
class Request:
    """Tolerances on |ratio - 1|, and whether Cw and C_zeta calibration is acceptable."""

    density: float = 0.005
    compressibility: float = 0.10
    diffusion: float = 0.02
    calibrate: bool = True

    def __post_init__(self):
        for q in _QUANTITIES:
            if not getattr(self, q) > 0:
                raise ValueError(f"the {q} tolerance must be positive, got {getattr(self, q)!r}")


@dataclass(frozen=True)
class Advice:
    n_neighbors: float
    integrator: str
    dt_fraction: float
    timestep: object  # Quantity, ps
    needs_cw: bool
    needs_c_zeta: bool
    chart_row: dict

    def lines(self) -> list[str]:
        r = self.chart_row
        calibrations = [name for name, needed in (("Cw", self.needs_cw), ("C_zeta", self.needs_c_zeta)) if needed]
        margin = []
        if self.dt_fraction > CAUTIOUS_FRACTION:
            margin = [f"note: {self.dt_fraction:g} of dt_crit is close to the measured blow-up (1.01-1.16 x the prediction, "
                      "docs/critical_timestep); run it with the StabilityGuard, which stops a run that fails"]
        return margin + [
            f"Nc = {self.n_neighbors:g}, integrator {self.integrator}, dt = {self.timestep.value_in_unit(u.picosecond):.4g} ps "
            f"({self.dt_fraction:g} of the predicted dt_crit)",
            f"calibration needed: {', '.join(calibrations) if calibrations else 'none'}",
            f"measured on chart scene {r['scene']} (kt_r = {r['kt_r']:.3g}): n/n_eos = {r['density_ratio']:.4f} ± {r['density_ratio_err']:.4f}, "
            f"kappa/kappa_eos = {r['compressibility_ratio']:.3f} ± {r['compressibility_ratio_err']:.3f}, "
            f"D/D_E = {r['diffusion_ratio']:.3f} ± {r['diffusion_ratio_err']:.3f}, cost {r['cost']:.3g} s per reduced time per particle",
        ]


def _meets(row, request: Request):
    """(meets, needs_cw, needs_c_zeta) for one chart row."""
    def within(q):
        return abs(row[f"{q}_ratio"] - 1.0) + row[f"{q}_ratio_err"] <= getattr(request, q)

    def fixable(q):  # calibration makes the mean exact; its error must still be resolved
        return request.calibrate and row[f"{q}_ratio_err"] <= getattr(request, q)

    if not within("compressibility"):
        return False, False, False
    needs = {}
    for q in ("density", "diffusion"):
        if within(q):
            needs[q] = False
        elif fixable(q):
            needs[q] = True
        else:
            return False, False, False
    return True, needs["density"], needs["diffusion"]


def advise(fluid, friction, request: Request = Request(), chart: list[dict] | None = None) -> Advice:
    """The cheapest chart entry for ``fluid`` (with particle ``friction``) that meets ``request``."""
    rows = read_chart() if chart is None else chart
    kt_r = fluid.reduced_compressibility
    nearest = min({r["scene"]: r["kt_r"] for r in rows}.items(), key=lambda item: abs(math.log(item[1] / kt_r)))[0]
    candidates = []
    for row in rows:
        if row["scene"] != nearest:
            continue
        meets, needs_cw, needs_c_zeta = _meets(row, request)
        if meets:
            candidates.append((row["cost"], row, needs_cw, needs_c_zeta))
    if not candidates:
        raise ValueError(
            f"no measured setting of chart scene {nearest!r} meets {request}: loosen the request "
            f"(the compressibility cannot be calibrated) or extend the chart to longer kernels"
        )
    _, row, needs_cw, needs_c_zeta = min(candidates, key=lambda c: c[0])
    model = KernelBDModel(fluid, n_neighbors=row["nc"])
    estimate = critical_timestep(model, BrownianDynamics(timestep=1 * u.picosecond, friction=friction))
    return Advice(row["nc"], row["integrator"], row["dt_fraction"], row["dt_fraction"] * estimate, needs_cw, needs_c_zeta, row)

