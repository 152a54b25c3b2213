"""The cavitation spinodal of the kernel fluid's NVT P(n) on the kt_r-Nc plane (issue 23).

For each cell (a scene, i.e. a reduced compressibility kt_r, and an Nc) NVT runs from a
uniform random start march down in density from the EoS density n_eos, in steps of
``coarse_step(kt_r)``, until P rises as n falls (dP/dn < 0: past the minimum of P(n)). Two
bisections between the last density on the rising branch and the first past it narrow that
edge. The spinodal n_s (dP/dn = 0) is the vertex of a weighted quadratic fit to the lowest
pressure of the scan and ``FIT_SIDE`` runs on each side of it, with errors (half the central
68 % interval) from Gaussian resampling of those pressures, times sqrt(chi2/dof) where that
exceeds 1. The cross-check is S at the box's smallest k: on the homogeneous branch it is
about kT dn/dP and rises smoothly as the slope falls; in a box that holds a cavity it jumps
(``S_JUMP``). The 1 atm root is the linear interpolation between the two densities of the
rising branch that bracket it.

Each run: N particles, dt = --dt-fraction of the estimated critical step, Euler, numba, one
thread; P every 10 steps after the equilibration cut (block error), S(k) over the second
half. Pressures are also given in units of n_ref kT, where every Helfand fluid with the same
kt_r and Nc is the same model (docs/theory.md section 1).

Rows go to spinodal_map.jsonl as they finish (one per run, then a 'done' row per cell; a rerun
skips what is there). The cells (spinodal_cells.json), spinodal_table.md and spinodal_map.png are
derived from the runs at the end (``--table-only``: from the jsonl alone).

    python benchmarks/spinodal_map.py --out docs/pressure_curvature
    python benchmarks/spinodal_map.py --quick --out map-quick
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import openmm.unit as unit

from openmm_kernelbd import BrownianDynamics, KernelBDModel, SpinodalWarning, scenes, units
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.scripting import arguments_text, script_parser
from openmm_kernelbd.stability import critical_timestep

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pressure_curve_scan import sample_nvt  # noqa: E402  (the same NVT sample as the scan of the bend)

#: The scenes of the map: name -> a callable giving the Scene. Water (Table 2) and the Table 1
#: melt at two kt_rm: kt_r = 6.4e-4, 3.1e-3, 6.4e-3, 3.1e-2 and 6.4e-2.
SCENES = {
    "W100t": lambda: scenes.scene("W100t"),
    "hdpe-ktrm0.1": lambda: scenes.hdpe_melt(32, 0.1),
    "W10t": lambda: scenes.scene("W10t"),
    "hdpe-ktrm1": lambda: scenes.hdpe_melt(32, 1.0),
    "W1t": lambda: scenes.scene("W1t"),
}
NEIGHBORS = (32, 64, 128)
#: The particle number of the map's cells (runs at other N, ``--particles``, check the box size).
MAP_PARTICLES = 1000
MAP_SEED = 5
MAX_INDEX = 2  # S(k) only at the box's smallest k is used; P every 10 steps, frames every 100 (pressure_curve_scan)
#: Runs on each side of the lowest pressure that the local quadratic goes through.
FIT_SIDE = 2
#: Lowest density scanned [n_ref] (``--floor``): a cell whose P(n) still falls there has no spinodal in range.
FLOOR = 0.80
BISECTIONS = 2
ATM_BAR = 1.01325


def coarse_step(kt_r: float) -> float:
    """The marching step in n/n_ref: 1 % for the stiff fluids (scan.md: the edge lies 1.5-3 %
    below the root there), wider for soft ones, whose P(n) is flatter."""
    return round(0.01 * max(1.0, math.sqrt(kt_r / 6.4e-3)), 3)


def one_run(scene_name, nc, ratio, n_particles, steps, fraction, seed):
    scene = SCENES[scene_name]()
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=fraction * critical_timestep(model, probe), friction=scene.friction)
    n_ref = model.fluid.reference_number_density
    cpu = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SpinodalWarning)  # this map is where that warning comes from
        box, p, _, k, s = sample_nvt(model, dynamics, n_particles, ratio, steps, seed, max_index=MAX_INDEX)
    to_bar = units.as_pressure(1.0).value_in_unit(unit.bar)
    reduced = n_ref * model.fluid.kT  # kJ/mol/nm^3
    return dict(kind="run", scene=scene_name, kt_r=model.fluid.reduced_compressibility, nc=nc, n_over_nref=ratio,
                particles=n_particles, steps=steps, dt_fraction=fraction, seed=seed, box_over_rc=box / model.rc,
                pressure_bar=[p.value * to_bar, p.error * to_bar], pressure_nref_kt=[p.value / reduced, p.error / reduced],
                atm_nref_kt=units.pressure(1 * unit.atmosphere, "pressure") / reduced,
                n_eos_over_nref=model.fluid.equilibrium_number_density(units.pressure(1 * unit.atmosphere, "pressure")) / n_ref,
                s_kmin=float(s.mean(axis=0)[0]), k_min_rc=float(k[0] * model.rc), cpu_s=time.process_time() - cpu,
                loadavg=list(os.getloadavg()))


def past_edge(row, previous) -> bool:
    """Whether a run lies past the minimum of P(n): its pressure is above that of the denser run before it.

    Not S(k_min) against a fixed factor: on the rising branch S(k_min) ~ kT dn/dP grows
    10x and more as the slope flattens (W100t at Nc 32), with the box still homogeneous.
    """
    return previous is not None and row["pressure_bar"][0] > previous["pressure_bar"][0]


def fit_spinodal(points, draws=4000, seed=0):
    """Vertex of the weighted quadratic through (n, P, sigma_P) rows: n_s, P_s with resampled errors.

    Returns None when the fit has no minimum (curvature not positive within its draws' median).
    """
    n = np.array([p[0] for p in points])
    y = np.array([p[1] for p in points])
    e = np.array([p[2] for p in points])
    x = n - n.mean()
    design = np.vstack([np.ones_like(x), x, x * x]).T / e[:, None]
    rng = np.random.default_rng(seed)
    samples = y[None, :] + e[None, :] * rng.standard_normal((draws, len(y)))
    coef = np.linalg.lstsq(design, (samples / e[None, :]).T, rcond=None)[0]  # (3, draws)
    a, b, c = coef
    ok = c > 0
    if ok.mean() < 0.5:
        return None
    a, b, c = a[ok], b[ok], c[ok]
    vertex = n.mean() - b / (2 * c)
    p_min = a - b * b / (4 * c)
    best = np.linalg.lstsq(design, y / e, rcond=None)[0]
    chi2 = float(np.sum(((design @ best) - y / e) ** 2))
    # half the central 68 % interval, not the std: draws with a near-zero curvature throw the vertex far away
    def spread(x):
        low, mid, high = np.percentile(x, [15.87, 50, 84.13])
        return [float(mid), float(0.5 * (high - low))]

    n_s, p_s = spread(vertex), spread(p_min)
    if len(y) > 3 and chi2 > len(y) - 3:
        # the window's points scatter beyond their errors about the quadratic (a cavitated point
        # below the minimum, the steep branch above it): widen the errors by the Birge ratio
        birge = math.sqrt(chi2 / (len(y) - 3))
        n_s[1], p_s[1] = n_s[1] * birge, p_s[1] * birge
    return dict(n_s=n_s, p_s=p_s, curvature_positive=float(ok.mean()), chi2=chi2, dof=len(y) - 3)


#: The cross-check's cavity signal: S(k_min) rising by more than this factor from one run to the next
#: lower density. A coarse one: above the jump neighbours differ by up to 3.0x (S ~ kT dn/dP grows
#: as the slope flattens), the jumps are 3.1-19x, and at Nc = 32 S rises smoothly throughout.
S_JUMP = 3.0


def s_jump(runs):
    """The first pair of neighbouring densities (higher, lower; runs densest first) across which
    S(k_min) rises more than ``S_JUMP`` times, or None when it rises smoothly throughout."""
    for hi, lo in zip(runs, runs[1:]):
        if lo["s_kmin"] > S_JUMP * hi["s_kmin"]:
            return [hi["n_over_nref"], lo["n_over_nref"]]
    return None


def summarize(runs):
    """One cell's summary row from its runs (sorted densest first)."""
    runs = sorted(runs, key=lambda r: -r["n_over_nref"])
    first = runs[0]
    # the rising branch ends at the lowest pressure scanned: in the flat bottom of a soft
    # cell's P(n) one noisy point above its denser neighbour would otherwise cut it short
    lowest = min(range(len(runs)), key=lambda i: runs[i]["pressure_bar"][0])
    homogeneous, cavitated = runs[:lowest + 1], runs[lowest + 1:]
    atm = first["atm_nref_kt"]
    root = s_root = None
    for hi, lo in zip(homogeneous, homogeneous[1:]):
        if root is None and hi["pressure_nref_kt"][0] >= atm >= lo["pressure_nref_kt"][0]:
            f = (atm - lo["pressure_nref_kt"][0]) / (hi["pressure_nref_kt"][0] - lo["pressure_nref_kt"][0])
            root = lo["n_over_nref"] + f * (hi["n_over_nref"] - lo["n_over_nref"])
            s_root = lo["s_kmin"] + f * (hi["s_kmin"] - lo["s_kmin"])
    cell = dict(kind="cell", scene=first["scene"], kt_r=first["kt_r"], nc=first["nc"], particles=first["particles"], seed=first["seed"],
                runs=len(runs), root_over_nref=root, s_kmin_root=s_root, n_eos_over_nref=first["n_eos_over_nref"],
                last_homogeneous=homogeneous[-1]["n_over_nref"] if homogeneous else None,
                first_cavitated=cavitated[0]["n_over_nref"] if cavitated else None,
                p_min_bar=min(r["pressure_bar"][0] for r in runs), p_min_nref_kt=min(r["pressure_nref_kt"][0] for r in runs),
                n_at_p_min=runs[lowest]["n_over_nref"], s_jump=s_jump(runs),
                s_kmin_first=first["s_kmin"], s_kmin_last_homogeneous=homogeneous[-1]["s_kmin"] if homogeneous else None,
                s_kmin_first_cavitated=cavitated[0]["s_kmin"] if cavitated else None,
                s_kmin_lowest=runs[-1]["s_kmin"],
                lowest_scanned=runs[-1]["n_over_nref"], box_over_rc=first["box_over_rc"])
    # the local quadratic: the lowest pressure and its FIT_SIDE neighbours on each side in density
    window = runs[max(0, lowest - FIT_SIDE):lowest + FIT_SIDE + 1]
    fit = fit_spinodal([(r["n_over_nref"], r["pressure_nref_kt"][0], r["pressure_nref_kt"][1]) for r in window]) \
        if cavitated and len(window) >= 3 else None
    if fit is not None:
        fit["window"] = [window[-1]["n_over_nref"], window[0]["n_over_nref"]]
    cell["fit"] = fit
    if fit is not None:
        to_bar = first["pressure_bar"][0] / first["pressure_nref_kt"][0]
        cell["n_s"], cell["p_s_nref_kt"] = fit["n_s"], fit["p_s"]
        cell["p_s_bar"] = [fit["p_s"][0] * to_bar, fit["p_s"][1] * to_bar]
        if root is not None:
            cell["margin"] = [(root - fit["n_s"][0]) / root, fit["n_s"][1] / root]  # (n_root - n_s)/n_root
    return cell


def cell_key(row):
    """The cell a run or 'done' row belongs to: (scene, Nc, N, seed); rows written before the seed was
    part of the key were all seed 5 (the default)."""
    return row["scene"], row["nc"], row["particles"], row.get("seed", MAP_SEED)


def in_map(cell) -> bool:
    """Whether a cell is one of the map's (N = MAP_PARTICLES, seed MAP_SEED), not a box or seed check."""
    return (cell["particles"], cell["seed"]) == (MAP_PARTICLES, MAP_SEED)


def _order(cell):
    return not in_map(cell), cell["nc"], cell["kt_r"], cell["particles"], cell["seed"]


def scan_cell(scene_name, nc, args, rows, log, command):
    """March down from n_eos, bisect the edge, and return this cell's runs."""
    key = (scene_name, nc, args.particles, args.seed)
    def run_at(ratio):
        ratio = round(ratio, 5)
        for r in rows:
            if r.get("kind") == "run" and cell_key(r) == key and r["n_over_nref"] == ratio:
                return r
        row = one_run(scene_name, nc, ratio, args.particles, args.steps, args.dt_fraction, args.seed)
        row["command"] = command
        rows.append(row)
        with log.open("a") as handle:
            handle.write(json.dumps(row) + "\n")
        print(f"{scene_name} Nc {nc} n/n_ref {ratio}: P {row['pressure_bar'][0]:.1f} ± {row['pressure_bar'][1]:.1f} bar, "
              f"S(kmin) {row['s_kmin']:.3g}, {row['cpu_s']:.0f} CPU s", flush=True)
        return row

    scene = SCENES[scene_name]()
    fluid = scene.fluid
    start = fluid.equilibrium_number_density(units.pressure(1 * unit.atmosphere, "pressure")) / fluid.reference_number_density
    step = coarse_step(fluid.reduced_compressibility)
    if args.quick:
        start, step = 0.985, 0.015
    ratio, previous = round(start, 3), None
    while True:
        row = run_at(ratio)
        if past_edge(row, previous):
            low, high = ratio, previous["n_over_nref"]
            break
        jump = step
        if previous is not None and row["pressure_bar"][0] > ATM_BAR:
            # above the root, a secant step of 0.8 of the way to 1 atm (between 1 and 4 steps): the
            # Nc = 32 roots lie 9-13 % below n_eos, and only the runs near and below the root matter
            slope = (previous["pressure_bar"][0] - row["pressure_bar"][0]) / (previous["n_over_nref"] - ratio)
            jump = min(max(0.8 * (row["pressure_bar"][0] - ATM_BAR) / slope, step), 4 * step) if slope > 0 else step
        previous = row
        ratio -= jump
        if ratio < args.floor - 1e-9 or (args.quick and ratio < start - step - 1e-9):
            return [r for r in rows if r.get("kind") == "run" and cell_key(r) == key]
    for _ in range(0 if args.quick else BISECTIONS):
        middle = run_at(0.5 * (low + high))
        if past_edge(middle, run_at(high)):
            low = middle["n_over_nref"]
        else:
            high = middle["n_over_nref"]
    return [r for r in rows if r.get("kind") == "run" and cell_key(r) == key]


def _pm(pair, digits):
    return "-" if pair is None else f"{pair[0]:.{digits}f} ± {pair[1]:.{digits}f}"


def write_md(cells, out, command):
    lines = ["# The cavitation spinodal on the kt_r-Nc plane: the measured cells (issue 23)", "",
             f"Written by: `{command}`; each run's own command is in its row of spinodal_map.jsonl  ", f"Machine: {describe_machine()}; CPU platform, numba, 1 thread; shared with other work "
             "(load averages and CPU seconds per run in spinodal_map.jsonl).", "",
             "n in units of n_ref. 'edge': the lowest pressure's density / the next lower density scanned (past the minimum "
             "of P(n)); 'none': P still fell at the lowest density. 'S jump': the neighbouring densities across which S(k_min) "
             f"first rises more than {S_JUMP:g}x (a cavity), 'smooth' where it never does. n_s, P_s: the vertex of the local "
             "quadratic (one standard error). margin = (n_root - n_s)/n_root; gap = 1 atm - P_s; S_root: S(k_min) at the root; "
             "sigma_Nc = sqrt(S_root/Nc), the relative density fluctuation of a kernel volume.", "",
             "| scene | kt_r | Nc | N | seed | box/rc | runs | root (1 atm) | edge | S jump | n_s | P_s [bar] | P_s [n_ref kT] | margin | gap [bar] | "
             "S_root | margin/sigma_Nc | chi2/dof |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in sorted(cells, key=_order):
        edge = f"{c['n_at_p_min']:.4f} / {c['first_cavitated']:.4f}" if c["first_cavitated"] is not None \
            else f"none to {c['lowest_scanned']:.3f} (P {c['p_min_bar']:.0f} bar)"
        fit = c.get("fit")
        gap = "-" if c.get("p_s_bar") is None else f"{ATM_BAR - c['p_s_bar'][0]:.0f}"
        sigma = None if c["s_kmin_root"] is None else math.sqrt(c["s_kmin_root"] / c["nc"])
        ratio = "-" if sigma is None or c.get("margin") is None else f"{c['margin'][0] / sigma:.1f}"
        lines.append(f"| {c['scene']} | {c['kt_r']:.2g} | {c['nc']} | {c['particles']} | {c['seed']} | {c['box_over_rc']:.2f} | {c['runs']} | "
                     f"{'none' if c['root_over_nref'] is None else format(c['root_over_nref'], '.4f')} | {edge} | "
                     f"{'smooth' if c['s_jump'] is None else '{:.4f} / {:.4f}'.format(*c['s_jump'])} | {_pm(c.get('n_s'), 4)} | "
                     f"{_pm(c.get('p_s_bar'), 0)} | {_pm(c.get('p_s_nref_kt'), 2)} | {_pm(c.get('margin'), 4)} | {gap} | "
                     f"{'-' if c['s_kmin_root'] is None else format(c['s_kmin_root'], '.3g')} | {ratio} | "
                     f"{'-' if fit is None else format(fit['chi2'], '.1f') + '/' + str(fit['dof'])} |")
    lines += ["", "## Scaling and the parabola", "",
              "For the cells with a fit. P_s sqrt(kt_r) and margin/sqrt(kt_r): the tension in n_ref kT and the margin scaled by "
              "sqrt(kt_r). N* = S_root/margin^2: the particle number whose thermal density fluctuation, sqrt(S_root/N*), equals "
              "the margin. The parabola P = P_s + A (n - n_s)^2 through the root (A = gap/(n_root - n_s)^2) predicts the "
              "curvature term of the NVT route's three pressures at n_root (1 -+ delta), middle minus chord = -gap delta^2/margin^2 "
              "(delta = 1 %), and S(k -> 0) at the root, kT dn/dP = (n_root - n_s)/(2 gap) in n_ref kT units.", "",
              "| scene | kt_r | Nc | N | seed | P_s sqrt(kt_r) [n_ref kT] | margin/sqrt(kt_r) | N* | curvature term, delta 1 % [bar] | "
              "S(0) parabola | S_root measured |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in sorted(cells, key=_order):
        if c.get("margin") is None or c["s_kmin_root"] is None:
            continue
        root_k = math.sqrt(c["kt_r"])
        m, gap_bar = c["margin"][0], ATM_BAR - c["p_s_bar"][0]
        gap = gap_bar * c["p_s_nref_kt"][0] / c["p_s_bar"][0]  # n_ref kT
        lines.append(f"| {c['scene']} | {c['kt_r']:.2g} | {c['nc']} | {c['particles']} | {c['seed']} | {c['p_s_nref_kt'][0] * root_k:.3f} | "
                     f"{m / root_k:.3f} | {c['s_kmin_root'] / m ** 2:.1f} | {-gap_bar * 1e-4 / m ** 2:.1f} | "
                     f"{m * c['root_over_nref'] / (2 * gap):.3g} | {c['s_kmin_root']:.3g} |")
    (out / "spinodal_table.md").write_text("\n".join(lines) + "\n")


def _margin_for_map(cell):
    """The margin that spinodal.SPINODAL_MAP holds for a cell, as a number (see ``map_row``)."""
    return float(map_row(cell).strip("()").split(", ")[2])


def draw(cells, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from openmm_kernelbd.spinodal import SPINODAL_MARGIN, spinodal_margin

    fig, ax = plt.subplots(figsize=(7.4, 4.4))
    kts = sorted({c["kt_r"] for c in cells})
    ncs = sorted({c["nc"] for c in cells})
    if len(kts) > 1 and len(ncs) > 1:
        # the region where the builder warns: spinodal.spinodal_margin (bilinear in log kt_r, log Nc) on a fine grid
        k, n = np.meshgrid(np.geomspace(kts[0], kts[-1], 200), np.geomspace(ncs[0], ncs[-1], 100))
        z = np.vectorize(lambda a, b: spinodal_margin(a, b)[0])(k, n)
        ax.contourf(k, n, z, levels=[0, SPINODAL_MARGIN], colors=["tab:red"], alpha=0.15)
        ax.contour(k, n, z, levels=[SPINODAL_MARGIN], colors=["tab:red"])
        ax.text(kts[0], ncs[-1] * 1.12, f"shaded: margin < {100 * SPINODAL_MARGIN:g} % (SpinodalWarning)", fontsize=8, color="tab:red")
    for c in cells:
        if c.get("margin") is not None:
            ax.scatter(c["kt_r"], c["nc"], s=30, c="tab:red")
            label = f"{100 * c['margin'][0]:.1f}±{100 * c['margin'][1]:.1f} %\n{c['p_s_bar'][0]:.0f} bar"
        else:
            ax.scatter(c["kt_r"], c["nc"], marker="x", c="k")
            label = "no 1 atm root" if c["root_over_nref"] is None else f"> {100 * _margin_for_map(c):.0f} %\n(none to {c['lowest_scanned']:.2f})"
        ax.annotate(label, (c["kt_r"], c["nc"]), textcoords="offset points", xytext=(5, -12), fontsize=6.5)
    ax.set(xscale="log", yscale="log", xlabel="kt_r (reduced compressibility)", ylabel="Nc", ylim=(25, 170), xlim=(4e-4, 0.2),
           title="cavitation spinodal: (n_root - n_s)/n_root and P_s (NVT, Cw = 1)")
    ax.set_yticks(list(NEIGHBORS), [str(n) for n in NEIGHBORS])
    ax.minorticks_off()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = script_parser(__doc__, out_required=True, quick="W100t at Nc 64, two densities, 300 particles, 400 steps")
    parser.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    parser.add_argument("--neighbors", nargs="+", type=int, default=list(NEIGHBORS))
    parser.add_argument("--particles", type=int, default=MAP_PARTICLES)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--dt-fraction", type=float, default=0.3)
    parser.add_argument("--seed", type=int, default=MAP_SEED)
    parser.add_argument("--floor", type=float, default=FLOOR, help="lowest n/n_ref a cell's march reaches")
    parser.add_argument("--table-only", action="store_true", help="rewrite the cells, the table and the figure from the jsonl")
    args = parser.parse_args(argv)
    if args.quick:
        args.scenes, args.neighbors, args.particles, args.steps = ["W100t"], [64], 300, 400
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "spinodal_map.jsonl"
    rows = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    command = "python benchmarks/spinodal_map.py " + arguments_text(argv)
    if not args.table_only:
        for nc in args.neighbors:
            for name in args.scenes:
                key = (name, nc, args.particles, args.seed)
                if any(r.get("kind") == "done" and cell_key(r) == key for r in rows):
                    continue
                scan_cell(name, nc, args, rows, log, command)
                done = dict(kind="done", scene=name, nc=nc, particles=args.particles, seed=args.seed, command=command)
                rows.append(done)
                with log.open("a") as handle:
                    handle.write(json.dumps(done) + "\n")
    # the cells are derived from the runs each time, so a change of the analysis needs no rerun
    cells = [summarize([r for r in rows if r.get("kind") == "run" and cell_key(r) == key])
             for key in dict.fromkeys(cell_key(r) for r in rows if r.get("kind") == "done")]
    (args.out / "spinodal_cells.json").write_text(json.dumps(dict(command=command, machine=describe_machine(), cells=cells), indent=1) + "\n")
    write_md(cells, args.out, command)
    # the map is the N = MAP_PARTICLES cells; other N are the box-size check beside it
    draw([c for c in cells if in_map(c)], args.out / "spinodal_map.png")
    print("SPINODAL_MAP rows for openmm_kernelbd/spinodal.py:")
    for c in sorted((c for c in cells if in_map(c)), key=lambda c: (c["kt_r"], c["nc"])):
        print(f"    {map_row(c)},")


def map_row(cell) -> str:
    """The cell as a row of spinodal.SPINODAL_MAP: (kt_r, Nc, margin, P_s/(n_ref kT), lower_bound), 4 digits.

    A cell whose P(n) still fell at the lowest density scanned gives the distance from its root to
    that density, a lower bound, and the lowest pressure reached.
    """
    if cell["root_over_nref"] is None:  # P(n) stays above 1 atm: no homogeneous 1 atm state at all
        margin, tension, bound = 0.0, cell["p_min_nref_kt"], False
    elif cell.get("margin") is not None:
        margin, tension, bound = cell["margin"][0], cell["p_s_nref_kt"][0], False
    else:  # no fit: the lowest pressure's density, a lower bound where P(n) still fell there
        n_min = cell["n_at_p_min"]
        margin, tension, bound = (cell["root_over_nref"] - n_min) / cell["root_over_nref"], cell["p_min_nref_kt"], cell["first_cavitated"] is None
    return f"({cell['kt_r']:.4g}, {cell['nc']}, {margin:.4g}, {tension:.4g}, {bound})"

if __name__ == "__main__":
    main()
