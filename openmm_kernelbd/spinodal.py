"""The kernel fluid's cavitation spinodal, measured on the kt_r-Nc plane, and the builder's warning near it.

The map is docs/pressure_curvature/spinodal_map.md (benchmarks/spinodal_map.py);
``KernelBDModel.create_simulation`` calls ``warn_near_spinodal`` and the advisor
``spinodal_margin``.
"""

from __future__ import annotations

import math
import warnings

import openmm.unit as u

from . import units
from .eos import Helfand


class SpinodalWarning(UserWarning):
    """The fluid's 1 atm state lies within ``SPINODAL_MARGIN`` in density of the kernel fluid's cavitation spinodal."""


#: The cavitation spinodal measured on the kt_r-Nc plane (Helfand fluids, Cw = 1, N = 1000, 0.3 dt_crit;
#: docs/pressure_curvature/spinodal_map.md, the cells of spinodal_cells.json rounded to 4 digits):
#: (kt_r, Nc, (n_root - n_s)/n_root, P_s/(n_ref kT), whether the margin is only a lower bound because
#: P(n) still fell at the lowest density scanned). The 1 atm root n_root and n_s are the NVT route's.
SPINODAL_MAP = (
    (0.0006392, 32, 0.03467, -0.2588, False),
    (0.0006392, 64, 0.01269, -3.74, False),
    (0.0006392, 128, 0.01007, -10.94, False),
    (0.003125, 32, 0.07365, -0.2648, True),
    (0.003125, 64, 0.02347, -1.826, False),
    (0.003125, 128, 0.0206, -4.752, False),
    (0.006393, 32, 0.02909, -0.1348, False),
    (0.006393, 64, 0.03156, -1.222, False),
    (0.006393, 128, 0.02744, -2.95, False),
    (0.03125, 32, 0.1301, -0.1017, False),
    (0.03125, 64, 0.06103, -0.5751, False),
    (0.03125, 128, 0.06356, -1.14, False),
    (0.06405, 32, 0.1603, -0.0679, True),
    (0.06405, 64, 0.0925, -0.3931, False),
    (0.06405, 128, 0.09375, -0.7972, False),
)
#: Within this relative density of the spinodal the 1 atm state is at risk (spinodal_map.md): there
#: the slope dP/dn, so kappa, changes by more than 20 % across the +-1 % window of the compressibility
#: route (``measure.nvt_pressure_slope``), whose curvature term was resolved at margins up to 3 %
#: (roots.md), and an NVT run a few per cent below the root holds a cavity. The map puts it at
#: kt_r below about 0.016 for Nc = 64-128 (margin = 0.35-0.5 sqrt(kt_r)).
SPINODAL_MARGIN = 0.05


def spinodal_margin(kt_r: float, n_neighbors: float):
    """The measured map at (kt_r, Nc): (margin, P_s/(n_ref kT), lower_bound), bilinear in (log kt_r, log Nc).

    Outside the measured kt_r and Nc the nearest edge of the map is used (the margin shrinks
    toward smaller kt_r and larger Nc, so beyond those edges it is, if anything, smaller).
    """
    kts = sorted({row[0] for row in SPINODAL_MAP})
    ncs = sorted({row[1] for row in SPINODAL_MAP})
    table = {(row[0], row[1]): row[2:] for row in SPINODAL_MAP}

    def bracket(grid, x):
        x = min(max(math.log(x), math.log(grid[0])), math.log(grid[-1]))
        i = max(j for j in range(len(grid) - 1) if math.log(grid[j]) <= x) if len(grid) > 1 else 0
        j = min(i + 1, len(grid) - 1)
        t = 0.0 if i == j else (x - math.log(grid[i])) / (math.log(grid[j]) - math.log(grid[i]))
        return grid[i], grid[j], t

    k0, k1, tk = bracket(kts, kt_r)
    n0, n1, tn = bracket(ncs, n_neighbors)
    corners = [(table[(k, n)], (1 - tk if k == k0 else tk) * (1 - tn if n == n0 else tn)) for k in (k0, k1) for n in (n0, n1)]
    corners = [(c, w) for c, w in corners if w > 0] or [(table[(k0, n0)], 1.0)]
    margin = sum(w * c[0] for c, w in corners) / sum(w for _, w in corners)
    tension = sum(w * c[1] for c, w in corners) / sum(w for _, w in corners)
    return margin, tension, any(c[2] for c, _ in corners)


def warn_near_spinodal(model) -> None:
    """Warn when a Helfand fluid's (kt_r, Nc) lies where the map puts the spinodal within ``SPINODAL_MARGIN``."""
    if not isinstance(model.fluid.eos, Helfand):  # the map holds Helfand fluids only
        return
    kt_r = model.fluid.reduced_compressibility
    margin, tension, lower_bound = spinodal_margin(kt_r, model.n_neighbors)
    if margin < SPINODAL_MARGIN:
        bar = units.as_pressure(tension * model.fluid.reference_number_density * model.fluid.kT).value_in_unit(u.bar)
        distance = f"{'at least' if lower_bound else 'about'} {100 * margin:.1f} %"
        warnings.warn(
            f"kt_r = {kt_r:.3g} with Nc = {model.n_neighbors:.3g}: the kernel fluid's cavitation spinodal lies "
            f"{distance} in density below its 1 atm state (tensile limit about {bar:.0f} bar; the measured map, "
            f"docs/pressure_curvature/spinodal_map.md). NVT runs that far below the root, and target pressures below that "
            "limit, hold a cavity instead of a homogeneous fluid, and kappa changes fast with density near the root; "
            "a softer EoS (larger kt_r) moves the spinodal away, a longer kernel raises the tensile limit but not the margin",
            SpinodalWarning, stacklevel=3)
