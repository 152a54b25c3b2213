"""Advice: the cheapest kernel, integrator and time step that meet a requested accuracy.

It reads the measured accuracy-against-speed chart (``examples/accuracy_speed.py``,
committed under ``docs/accuracy_speed/`` and shipped as ``data/chart.csv``). Each
chart row is one scene, Nc, integrator and dt/dt_crit with, all with standard errors:

- raw accuracy (Cw = 1): n_sim/n_eos (where the NVT pressure line meets the target
  pressure), kappa_sim/kappa_eos (``measure.nvt_pressure_slope``) and D_sim/D_Einstein;
- after calibration: Cw from eq 38 (Cw = n_sim/n_eos) and a second pressure slope at
  n_eos with that Cw, giving the density that remains off and kappa_sim/kappa_eos
  with Cw; C_zeta = D_sim/D_Einstein makes the diffusion exact up to its error. The
  density bias is calibrated away; the compressibility bias is not;
- cost: ms/step from the cost model (``cost_model``, measured once), as wall seconds
  per unit of reduced time per particle, with the model's error.

Outcomes depend on the reduced compressibility kt_r, Nc and dt/dt_crit (docs/theory.md
section 1), so a user's fluid is matched to the chart scene of nearest kt_r, and the
time step is that fraction of the fluid's own predicted dt_crit: ``critical_timestep``
of the model at the chart's Nc with the model's terms (``terms=``: slip-springs, a
wall, the square gradient, ... each adds its ``stiffness_bound``; chains by
``bond_length``), so a stiffer model gets a smaller step. A term that cannot bound
its stiffness is refused by name (``terms.TermNotSupported``). The chart's accuracy
columns are the plain melt's; the advice says so when the model has terms.

The chart was measured at a few kt_r, Nc and dt/dt_crit only. ``chart_position``
places a fluid (and, optionally, a setting) among them; the advice says when the
fluid's kt_r lies outside the measured range, and by what factor, since its
numbers are then an extrapolation.

A chart row meets a request when, for each quantity, |ratio - 1| plus one standard
error is within the tolerance: raw values with ``calibrate=False``, calibrated ones
otherwise (the advice then says which calibration the raw values needed). Among the
rows that meet the request the cheapest is chosen.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import openmm.unit as u

from ..analysis import Estimate
from ..eos import Helfand
from ..model import BrownianDynamics, KernelBDModel
from ..spinodal import SPINODAL_MARGIN, spinodal_margin
from ..stability.bias import sampling_bias
from ..stability.estimate import critical_timestep
from ..terms import require

#: The columns of a chart file.
CHART_FIELDS = (
    "scene", "kt_r", "nc", "integrator", "dt_fraction", "dt_ps", "particles", "steps",
    "density_ratio", "density_ratio_err", "compressibility_ratio", "compressibility_ratio_err",
    "diffusion_ratio", "diffusion_ratio_err",
    "cw", "density_cal_ratio", "density_cal_ratio_err", "compressibility_cal_ratio", "compressibility_cal_ratio_err",
    "cost_particles", "ms_per_step", "ms_per_step_err", "cost", "cost_err", "cost_cal", "cost_cal_err",
)
#: The chart measured by examples/accuracy_speed.py (a copy of docs/accuracy_speed/chart.csv).
DEFAULT_CHART = Path(__file__).parent.parent / "data" / "chart.csv"
_QUANTITIES = ("density", "compressibility", "diffusion")
#: Relative distance within which a value counts as on a measured chart value
#: (the chart's kt_r carries the EoS constants' rounding).
ON_CHART = 0.01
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


def accuracy(row, quantity: str, calibrated: bool = False) -> Estimate:
    """|ratio - 1| of ``quantity`` with its standard error, raw or after calibration."""
    if calibrated and quantity == "diffusion":  # C_zeta makes it exact up to the error of D
        return Estimate(0.0, row["diffusion_ratio_err"])
    key = f"{quantity}_cal_ratio" if calibrated else f"{quantity}_ratio"
    return Estimate(abs(row[key] - 1.0), row[f"{key}_err"])


def worst_error(row, calibrated: bool = False) -> Estimate:
    """The largest |ratio - 1| of density, compressibility and diffusion, with its error."""
    return max((accuracy(row, q, calibrated) for q in _QUANTITIES), key=lambda e: e.value)


def cost(row, calibrated: bool = False) -> Estimate:
    """Wall seconds per unit of reduced time per particle, with the cost model's error."""
    return Estimate(row["cost_cal"], row["cost_cal_err"]) if calibrated else Estimate(row["cost"], row["cost_err"])


def _worse_beyond_errors(a: Estimate, b: Estimate) -> bool:
    """Whether a exceeds b by more than their combined standard error."""
    return a.value - b.value > math.hypot(a.error, b.error)


def pareto_front(rows, calibrated: bool = False) -> list[dict]:
    """Rows of each scene that no other row of the scene dominates.

    A row is dominated only when another is both cheaper and more accurate (worst
    error) by more than their combined standard errors; rows whose differences are
    within the errors all stay on the front.
    """
    def dominated(r):
        return any(o is not r and o["scene"] == r["scene"]
                   and _worse_beyond_errors(cost(r, calibrated), cost(o, calibrated))
                   and _worse_beyond_errors(worst_error(r, calibrated), worst_error(o, calibrated))
                   for o in rows)
    return [r for r in rows if not dominated(r)]


def _place(name: str, value: float, measured) -> str:
    low, high = min(measured), max(measured)
    values = ", ".join(f"{v:.3g}" for v in sorted(set(measured)))
    if low * (1 - ON_CHART) <= value <= high * (1 + ON_CHART):
        return f"{name} = {value:.3g} lies within the chart's measured {name} ({values})"
    side, factor = ("below", low / value) if value < low else ("above", value / high)
    return f"{name} = {value:.3g} lies {factor:.3g}x {side} the chart's measured {name} ({values}): outside the chart"


def chart_position(kt_r: float, chart=None, *, n_neighbors: float | None = None, dt_fraction: float | None = None) -> list[str]:
    """Where a fluid of reduced compressibility ``kt_r`` (and a setting's Nc and dt/dt_crit) lies
    relative to the chart's measured rows: one line per parameter, saying 'outside the chart'
    and by what factor where it lies beyond the measured range."""
    rows = read_chart() if chart is None else chart
    lines = [_place("kt_r", kt_r, [r["kt_r"] for r in rows])]
    if n_neighbors is not None:
        lines.append(_place("Nc", n_neighbors, [r["nc"] for r in rows]))
    if dt_fraction is not None:
        lines.append(_place("dt/dt_crit", dt_fraction, [r["dt_fraction"] for r in rows]))
    return lines


def outside_chart(lines) -> bool:
    """Whether any line of ``chart_position`` places a value outside the chart."""
    return any("outside the chart" in line for line in lines)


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
    position: tuple = ()  # chart_position of the fluid's kt_r
    terms: tuple = ()  # the model's terms, whose stiffness is in the time step

    def lines(self) -> list[str]:
        r = self.chart_row
        position = list(self.position)
        if outside_chart(position):
            position.append("warning: the fluid lies outside the measured chart; the advice below extrapolates "
                            "its nearest scene's measurements (extend the chart: examples/accuracy_speed.py)")
        calibrated = self.needs_cw or self.needs_c_zeta
        calibrations = [name for name, needed in (("Cw", self.needs_cw), ("C_zeta", self.needs_c_zeta)) if needed]
        margin = []
        if self.dt_fraction > CAUTIOUS_FRACTION:
            margin = [f"note: {self.dt_fraction:g} of the predicted dt_crit; the prediction is an estimate "
                      "(docs/critical_timestep measures the blow-up), so run it with the StabilityGuard"]

        def ratio(key):
            return f"{r[key]:.4f} ± {r[key + '_err']:.4f}"

        measured = (f"measured on chart scene {r['scene']} (kt_r = {r['kt_r']:.3g}), Cw = 1: n/n_eos = {ratio('density_ratio')}, "
                    f"kappa/kappa_eos = {ratio('compressibility_ratio')}, D/D_E = {ratio('diffusion_ratio')}")
        if self.terms:
            margin.append(f"note: dt_crit includes the stiffness of the model's {', '.join(t.name for t in self.terms)}; "
                          "the chart's accuracy below was measured on the plain melt, without them")
        lines = position + margin + [
            f"Nc = {self.n_neighbors:g}, integrator {self.integrator}, dt = {self.timestep.value_in_unit(u.picosecond):.4g} ps "
            f"({self.dt_fraction:g} of the predicted dt_crit)",
            f"calibration needed: {', '.join(calibrations) if calibrations else 'none'}",
            measured,
        ]
        if calibrated:
            lines.append(f"after calibration (Cw = {r['cw']:.4f}): n/n_eos = {ratio('density_cal_ratio')}, "
                         f"kappa/kappa_eos = {ratio('compressibility_cal_ratio')}")
        c = cost(r, calibrated)
        lines.append(f"cost {c.value:.3g} ± {c.error:.2g} wall s per reduced time per particle "
                     f"({r['ms_per_step']:.3g} ± {r['ms_per_step_err']:.2g} ms/step at N = {r['cost_particles']:g}, cost model)")
        return lines


def _within(estimate: Estimate, tolerance: float) -> bool:
    return estimate.value + estimate.error <= tolerance


def _meets(row, request: Request):
    """(meets, needs_cw, needs_c_zeta) for one chart row."""
    raw_ok = {q: _within(accuracy(row, q), getattr(request, q)) for q in _QUANTITIES}
    if all(raw_ok.values()):
        return True, False, False
    if not request.calibrate:
        return False, False, False
    if not all(_within(accuracy(row, q, calibrated=True), getattr(request, q)) for q in _QUANTITIES):
        return False, False, False
    return True, not raw_ok["density"] or not raw_ok["compressibility"], not raw_ok["diffusion"]


def advise(fluid, friction, request: Request = Request(), chart: list[dict] | None = None, *, terms=(),
           bond_length=None) -> Advice:
    """The cheapest chart entry for ``fluid`` (with particle ``friction``) that meets ``request``.

    ``terms`` are the model's terms beside the EoS (``model.terms``) and
    ``bond_length`` (Quantity [length]) the chains' bond length, if any: the
    time step is the chart row's fraction of ``critical_timestep`` with them.
    """
    terms = tuple(terms)
    require(terms, "stiffness_bound", "advise", "the time step could not include its stiffness")
    rows = read_chart() if chart is None else chart
    kt_r = fluid.reduced_compressibility
    nearest = min({r["scene"]: r["kt_r"] for r in rows}.items(), key=lambda item: abs(math.log(item[1] / kt_r)))[0]
    candidates = []
    for row in rows:
        if row["scene"] != nearest:
            continue
        meets, needs_cw, needs_c_zeta = _meets(row, request)
        if meets:
            candidates.append((cost(row, needs_cw or needs_c_zeta).value, row, needs_cw, needs_c_zeta))
    if not candidates:
        raise ValueError(
            f"no measured setting of chart scene {nearest!r} meets {request}: loosen the request "
            f"(the compressibility cannot be calibrated) or extend the chart to longer kernels"
        )
    _, row, needs_cw, needs_c_zeta = min(candidates, key=lambda c: c[0])
    model = KernelBDModel(fluid, n_neighbors=row["nc"])
    estimate = critical_timestep(model, BrownianDynamics(timestep=1 * u.picosecond, friction=friction), terms=terms,
                                 bond_length=bond_length)
    return Advice(row["nc"], row["integrator"], row["dt_fraction"], row["dt_fraction"] * estimate, needs_cw, needs_c_zeta, row,
                  tuple(chart_position(kt_r, rows)) + tuple(spinodal_note(fluid, row["nc"]))
                  + tuple(timestep_bias_note(fluid, friction, row, row["dt_fraction"] * estimate)), terms)


def timestep_bias_note(fluid, friction, row: dict, timestep) -> list[str]:
    """The time-step part of the error for ``fluid`` at the advised step, next to the chart scene's at its measured step.

    Both from ``stability.bias.sampling_bias`` (the linear-response prediction of Euler's or
    LM's stationary bias, docs/theory.md section 13), for the plain fluid at the chart row's
    Nc, integrator and particle number: the chart's accuracy holds the chart scene's time-step
    bias, so where the fluid's predicted bias is larger, that part of its error is larger too.
    """
    from ..scenes import NAMES, scene

    if any(key not in row for key in ("dt_ps", "particles")) or row.get("scene") not in NAMES:
        return []  # a chart without the measured step, size or a named scene: nothing to compare with

    def bias(f, zeta_friction, dt):
        model = KernelBDModel(f, n_neighbors=row["nc"])
        dynamics = BrownianDynamics(timestep=dt, friction=zeta_friction, integrator=row["integrator"])
        return sampling_bias(model, dynamics, int(row["particles"]))

    chart = scene(row["scene"])
    yours, theirs = bias(fluid, friction, timestep), bias(chart.fluid, chart.friction, row["dt_ps"] * u.picosecond)
    return [f"time-step bias predicted by bias.sampling_bias at this dt: energy {100 * yours.energy_error:+.3g} %, "
            f"kernel-density variance {100 * yours.variance_error:+.3g} %; the chart scene {row['scene']} at its measured dt: "
            f"{100 * theirs.energy_error:+.3g} % and {100 * theirs.variance_error:+.3g} %"
            + ("" if abs(yours.variance_error) <= abs(theirs.variance_error) else
               " (larger here: the chart's accuracy understates the time-step part of this fluid's error)")]


def spinodal_note(fluid, n_neighbors: float) -> list[str]:
    """What a user should know when the fluid's 1 atm state lies near the kernel fluid's cavitation
    spinodal (``spinodal.SpinodalWarning``, docs/pressure_curvature/spinodal_map.md); no line elsewhere."""
    if not isinstance(fluid.eos, Helfand):  # the map holds Helfand fluids only
        return []
    margin, _, _ = spinodal_margin(fluid.reduced_compressibility, n_neighbors)
    if margin >= SPINODAL_MARGIN:
        return []
    return [f"caution: at kt_r = {fluid.reduced_compressibility:.3g}, Nc = {n_neighbors:g} the NVT pressure has its minimum (a "
            f"cavitation spinodal) about {100 * margin:.1f} % in density below the 1 atm state "
            "(docs/pressure_curvature/spinodal_map.md). The 1 atm state itself is stable: run NPT at the target pressure, "
            "not NVT below it, and no target pressure below the tensile limit. kappa varies fast with density there, so "
            "measure it at the density you run (the NVT slope's window is +-1 %). A softer EoS (larger kt_r) moves the "
            "spinodal away; a longer kernel stands more tension but not more stretch"]
