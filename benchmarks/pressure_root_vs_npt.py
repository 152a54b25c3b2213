"""The NVT pressure route's density root against NPT, where P(n) bends (issue 23).

For each case (a scene at Nc, N, dt/dt_crit; Euler, numba backend, one thread, 1 atm):

- ``measure.nvt_pressure_slope(..., adapt_delta=True)``: the density search, then three
  NVT runs at n (1 - delta), n, n (1 + delta), delta = 1 %, then the outer two again at a
  smaller delta where the curvature term is significant. Reported: the quadratic root of
  the first pass (delta 1 %: what the default call, adapt_delta=False, returns for the
  same seed), the two-point chord root of the first pass (the route before issue 23),
  the root after the shrink, kappa at the root of each, the curvature term and the final delta;
- ``measure.npt_compressibility``: one NPT run (MonteCarloBarostat every 10 steps)
  from the EoS density: the mean density after the equilibration cut.

Densities are in units of the scene's reference density n_ref. Each case's row is
appended to roots.jsonl when done (a rerun skips the cases there, so a killed run
resumes); roots.md is rewritten at the end.

    nice -n 19 python benchmarks/pressure_root_vs_npt.py --out docs/pressure_curvature
    python benchmarks/pressure_root_vs_npt.py --quick --out /tmp/roots
"""

from __future__ import annotations

import json
import math
import os
import sys
import time

import openmm.unit as unit

from openmm_kernelbd.scripting import script_parser
from openmm_kernelbd import BrownianDynamics, KernelBDModel, scenes, units
from openmm_kernelbd.analysis import Estimate
from openmm_kernelbd.analysis.pressure_line import PressureCurve
from openmm_kernelbd.chains import polyethylene_r2_per_mass, strand_bond_length
from openmm_kernelbd.provenance import describe_machine
from openmm_kernelbd.stability import critical_timestep
from openmm_kernelbd.workflows.measure import npt_compressibility, nvt_pressure_slope

# name: (scene, Nc, N, dt/dt_crit, NVT steps per density, NPT steps[, particles per chain])
CASES = {
    "W100t-nc64": ("W100t", 64, 1000, 0.3, 4000, 24000),
    "W10t-nc64": ("W10t", 64, 1000, 0.3, 4000, 24000),
    "PE-nc256-n600": ("PE", 256, 600, 0.1, 3000, 20000),
    "melt-nc128": ("hdpe", 128, 2000, 0.1, 4000, 16000),
    # the chain melt of docs/chains (Nb = 20, PE's b, dt 0.1 of the kernel-and-springs
    # critical step) at 50 chains, and the unbonded fluid at the same Nc and dt
    "chains-nc64": ("hdpe", 64, 1000, 0.1, 4000, 16000, 20),
    "fluid-nc64-chain-dt": ("hdpe", 64, 1000, 0.1, 4000, 16000, -20),
}
THREADS = {"Threads": "1"}


def setup(scene_name, nc, fraction, chain_length=1):
    """Model, dynamics and chain options; a negative chain_length: unbonded, at the chains' dt."""
    scene = scenes.hdpe_melt(32, 1.0) if scene_name == "hdpe" else scenes.scene(scene_name)
    model = KernelBDModel(scene.fluid, n_neighbors=nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction, pressure=scene.pressure)
    bond = None
    if chain_length != 1:
        bond = strand_bond_length(polyethylene_r2_per_mass(scene.fluid.temperature), scene.fluid.particle_mass)
    dynamics = BrownianDynamics(timestep=fraction * critical_timestep(model, probe, bond_length=bond), friction=scene.friction,
                                pressure=1 * unit.atmosphere, barostat_interval=10)
    chains = dict(chain_length=chain_length, bond_length=bond) if chain_length > 1 else {}
    return model, dynamics, chains


def pair(estimate, scale):
    return [estimate.value / scale, estimate.error / scale]


def run_case(name, spec, seed):
    scene_name, nc, n, fraction, nvt_steps, npt_steps, *chain = spec
    model, dynamics, chains = setup(scene_name, nc, fraction, *chain)
    n_ref = model.fluid.reference_number_density
    slope = nvt_pressure_slope(model, dynamics, n, nvt_steps, seed=seed, adapt_delta=True, platform_properties=THREADS, **chains)
    first = slope.first_pass or slope.curve
    target = slope.target_pressure
    npt = npt_compressibility(model, dynamics, n, npt_steps, seed=seed + 1, platform_properties=THREADS, **chains)
    to_bar = units.as_pressure(1.0).value_in_unit(unit.bar)
    box_rc = (n / slope.equilibrium_density.value) ** (1 / 3) / model.rc
    return dict(
        case=name, scene=scene_name, chain_length=chains.get("chain_length", 1), nc=nc, particles=n, dt_fraction=fraction, nvt_steps=nvt_steps, npt_steps=npt_steps, seed=seed,
        box_over_rc=box_rc, delta_first=first.densities[2] / first.densities[1] - 1, delta=slope.delta,
        pressures_bar=[[p.value * to_bar, p.error * to_bar] for p in slope.pressures],
        first_pressures_bar=[[p.value * to_bar, p.error * to_bar] for p in first.pressures],
        densities=[d / n_ref for d in slope.densities], first_densities=[d / n_ref for d in first.densities],
        curvature_first_bar=pair(first.curvature_term, 1 / to_bar), curvature_bar=pair(slope.curvature_term, 1 / to_bar),
        root=pair(slope.equilibrium_density, n_ref), chord_root_first=pair(first.chord_root(target), n_ref),
        quadratic_root_first=pair(first.root(target), n_ref),
        npt_density=pair(npt.number_density, n_ref),
        kappa_root_over_eos=pair(slope.equilibrium_compressibility, 1.0 / float(model.fluid.inverse_compressibility(slope.equilibrium_density.value))),
        kappa_root_first_over_eos=pair(first.compressibility_at_root(target), 1.0 / float(model.fluid.inverse_compressibility(first.root(target).value))),
        kappa_npt_over_eos=[npt.volume_fluctuations.value, npt.volume_fluctuations.error],
        nvt_cpu_s=slope.cpu_seconds, npt_cpu_s=npt.cpu_seconds, loadavg=list(os.getloadavg()),
    )


def fmt(p, digits=5):
    return f"{p[0]:.{digits}f} ± {p[1]:.{digits}f}"


def kappa_first(row):
    """kappa/kappa_eos at the first pass's quadratic root (rows written before it was recorded: from their pressures)."""
    if "kappa_root_first_over_eos" in row:
        return row["kappa_root_first_over_eos"]
    scene_name, nc, chain = row["scene"], row["nc"], row.get("chain_length", 1)
    model, _, _ = setup(scene_name, nc, row["dt_fraction"], chain)
    n_ref, to_bar = model.fluid.reference_number_density, units.as_pressure(1.0).value_in_unit(unit.bar)
    curve = PressureCurve(tuple(d * n_ref for d in row["first_densities"]),
                          tuple(Estimate(p / to_bar, e / to_bar) for p, e in row["first_pressures_bar"]))
    target = units.pressure(1 * unit.atmosphere)
    kappa = curve.compressibility_at_root(target)
    kappa_eos = 1.0 / float(model.fluid.inverse_compressibility(curve.root(target).value))
    return [kappa.value / kappa_eos, kappa.error / kappa_eos]


def sigmas(a, b):
    return (a[0] - b[0]) / math.hypot(a[1], b[1])


def write_md(rows, out, command):
    lines = [
        "# The NVT pressure route's root against NPT (issue 23)", "",
        f"Command: `{command}`  ",
        f"Machine: {describe_machine()}; platform CPU, numba backend, 1 thread; shared with other work (load averages in roots.jsonl).", "",
        "Densities in units of n_ref. 'chord': the two-point root of the first pass (delta 1 %, the route before issue 23); 'quad': "
        "the quadratic root of the first pass (the default route, adapt_delta=False); 'shrunk': the root after the delta shrink "
        "(adapt_delta=True; delta the final one); 'curv': the first pass's curvature term (middle pressure minus chord) in bar. "
        "Sigmas: (NVT - NPT)/combined error. kappa/kappa_eos at the root (kappa_eos at that density), for the NPT run its volume "
        "fluctuations against kappa_eos at its density; for chains kappa_eos is the unbonded fluid's. One standard error.", "",
        "| case | box/rc | curv [bar] | delta | chord | quad | shrunk | NPT | chord-NPT [sigma] | quad-NPT [sigma] | shrunk-NPT [sigma] | kappa/kappa_eos quad | kappa/kappa_eos shrunk | kappa/kappa_eos NPT | CPU s NVT+NPT |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['box_over_rc']:.2f} | {r['curvature_first_bar'][0]:.1f} ± {r['curvature_first_bar'][1]:.1f} | {r['delta']:.4f} | "
            f"{fmt(r['chord_root_first'])} | {fmt(r['quadratic_root_first'])} | {fmt(r['root'])} | {fmt(r['npt_density'])} | "
            f"{sigmas(r['chord_root_first'], r['npt_density']):+.1f} | {sigmas(r['quadratic_root_first'], r['npt_density']):+.1f} | "
            f"{sigmas(r['root'], r['npt_density']):+.1f} | {fmt(kappa_first(r), 3)} | {fmt(r['kappa_root_over_eos'], 3)} | "
            f"{fmt(r['kappa_npt_over_eos'], 3)} | {r['nvt_cpu_s']:.0f}+{r['npt_cpu_s']:.0f} |")
    (out / "roots.md").write_text("\n".join(lines) + "\n")


def main(argv=None):
    parser = script_parser(__doc__, out_required=True, quick="W100t at N = 300 with short runs")
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--table-only", action="store_true", help="rewrite roots.md from roots.jsonl, run nothing")
    args = parser.parse_args(argv)
    cases = {name: CASES[name] for name in args.cases}
    if args.quick:
        cases = {"W100t-quick": ("W100t", 64, 300, 0.3, 400, 1000)}
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "roots.jsonl"
    rows = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    command = "python benchmarks/pressure_root_vs_npt.py " + " ".join(sys.argv[1:] if argv is None else argv)
    for name, spec in ({} if args.table_only else cases).items():
        if any(r["case"] == name for r in rows):
            continue
        start = time.time()
        row = run_case(name, spec, args.seed)
        row["wall_s"], row["command"] = time.time() - start, command
        rows.append(row)
        with log.open("a") as handle:
            handle.write(json.dumps(row) + "\n")
        print(f"{name}: route {fmt(row['root'])}, chord {fmt(row['chord_root_first'])}, NPT {fmt(row['npt_density'])}", flush=True)
    write_md(rows, args.out, command)


if __name__ == "__main__":
    main()
