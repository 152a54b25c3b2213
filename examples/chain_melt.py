"""An unentangled HDPE melt of kernel-particle chains checked against the Rouse model.

Table 1's HDPE at 450 K and 1 atm, Nm = 32 monomers per particle, chains of
Nb particles joined by entropic springs whose b^2 is polyethylene's measured
<R^2>/M times the particle mass (``chains.polyethylene_r2_per_mass``). One NPT
run of the melt and one of the unbonded fluid at the same Nc, time step and
box; then

- <R_ee^2>, <R_g^2> against (Nb - 1) b^2 and b^2 (Nb^2 - 1)/(6 Nb);
- <X_p^2> and tau_p (p = 1..5) against the discrete Rouse model;
- the chain centre-of-mass diffusion against kT/(Nb zeta);
- the bead MSD against the Rouse mode sum and its t^(1/2) regime;
- density and NPT-fluctuation compressibility of melt and fluid against the
  EoS with the ideal term of chains (n kT/Nb) and of free particles (n kT);
- which linear-stability bound (kernel or springs) sets dt_crit.

The run length is counted in units of the Rouse time tau_1. Writes
results.md, results.json and rouse.png to --out; the run files (state.csv,
trajectory.dcd, topology.pdb) to --work.

    nice -n 19 python examples/chain_melt.py --out docs/chains    # the committed results
    python examples/chain_melt.py --quick --out /tmp/chains       # a smoke run
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mdtraj  # noqa: E402
import numpy as np  # noqa: E402
import openmm.unit as unit  # noqa: E402

from openmm_kernelbd import BrownianDynamics, KernelBDModel, analysis, units  # noqa: E402

from openmm_kernelbd.analysis import polymers as polymer_analysis

from openmm_kernelbd.analysis import rouse
from openmm_kernelbd.chains import polyethylene_r2_per_mass, random_walk_positions, strand_bond_length  # noqa: E402
from openmm_kernelbd.workflows.measure import analyse_run, measure_run  # noqa: E402
from openmm_kernelbd.provenance import describe_machine  # noqa: E402
from openmm_kernelbd.scenes import hdpe_melt  # noqa: E402
from openmm_kernelbd.stability.guard import StabilityGuard  # noqa: E402
from openmm_kernelbd.stability import critical_timestep  # noqa: E402
from openmm_kernelbd.scripting import command_line, script_parser  # noqa: E402

MODES = (1, 2, 3, 4, 5)
#: Groups of chains for the error of MSD curves.
MSD_GROUPS = 10


def parse(argv=None):
    parser = script_parser(__doc__, out="docs/chains", quick="a smoke run of seconds")
    parser.add_argument("--work", type=Path, default=None, help="run files (default: OUT/run)")
    parser.add_argument("--chains", type=int, default=100)
    parser.add_argument("--chain-length", type=int, default=20)
    parser.add_argument("--nm", type=int, default=32, help="monomers per particle")
    parser.add_argument("--nc", type=float, default=64.0, help="kernel neighbours Nc")
    parser.add_argument("--dt-fraction", type=float, default=0.1, help="time step / dt_crit (kernel and springs)")
    parser.add_argument("--tau1", type=float, default=22.0, help="melt run length in Rouse times tau_1")
    parser.add_argument("--fluid-tau1", type=float, default=6.0, help="unbonded run length in tau_1")
    parser.add_argument("--equilibration-tau1", type=float, default=2.0,
                        help="melt time discarded, in tau_1 (chains start ideal and relax to the kernel-perturbed size within tau_1)")
    parser.add_argument("--frames", type=int, default=50, help="steps between DCD frames")
    parser.add_argument("--platform", default="CPU")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--analyse-only", action="store_true", help="analyse the run files already in --work (no simulation)")
    args = parser.parse_args(argv)
    args.command = command_line(__file__, argv)
    if args.quick:
        args.chains, args.tau1, args.fluid_tau1, args.equilibration_tau1, args.frames = 8, 0.8, 0.3, 0.2, 20
    args.work = args.work or args.out / "run"
    return args


def bound_table(scene_of, b):
    """Kernel and spring bounds of dt_crit [ns] for Table 1 (Nm = 32) at Nc = 64-256."""
    rows = []
    for kt_rm in (0.1, 1.0, 10.0):
        scene = scene_of(kt_rm)
        for nc in (64, 128, 256):
            model = KernelBDModel(scene.fluid, n_neighbors=nc)
            probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction, pressure=1 * unit.atmosphere)
            kernel = critical_timestep(model, probe).value_in_unit(unit.nanosecond)
            both = critical_timestep(model, probe, bond_length=b).value_in_unit(unit.nanosecond)
            springs = 1.0 / (1.0 / both - 1.0 / kernel)
            rows.append({"kt_rm": kt_rm, "nc": nc, "kernel_ns": kernel, "springs_ns": springs, "combined_ns": both})
    return rows


def start_statistics(n_particles, chain_length, box, b, n_starts):
    """<R_ee^2>/((Nb-1) b^2) and <bond^2>/b^2 over independent random-walk starts."""
    ree, bonds = [], []
    for seed in range(1, n_starts + 1):
        x = random_walk_positions(n_particles, chain_length, box, b, seed=seed).reshape(-1, chain_length, 3)
        ree.append(np.sum((x[:, -1] - x[:, 0]) ** 2, axis=1) / ((chain_length - 1) * b**2))
        bonds.append(np.sum(np.diff(x, axis=1) ** 2, axis=2).ravel() / b**2)
    out = {}
    for name, sample in (("ree2_ratio", np.concatenate(ree)), ("bond2_ratio", np.concatenate(bonds))):
        out[name] = analysis.Estimate(sample.mean(), sample.std() / math.sqrt(len(sample)))
    return out


def group_msd(xyz, frame_ps, groups):
    curves = np.array([analysis.mean_squared_displacement(xyz[:, g], frame_ps)[1] for g in groups])
    return curves.mean(axis=0), curves.std(axis=0, ddof=1) / math.sqrt(len(groups))


def main(argv=None):
    args = parse(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    scene = hdpe_melt(args.nm, 1.0)
    fluid, zeta, nb = scene.fluid, scene.friction, args.chain_length
    n = args.chains * nb
    b_q = strand_bond_length(polyethylene_r2_per_mass(fluid.temperature), fluid.particle_mass)
    b = b_q.value_in_unit(unit.nanometer)
    model = KernelBDModel(fluid, n_neighbors=args.nc)
    pressure = 1 * unit.atmosphere
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=zeta, pressure=pressure)
    dt = args.dt_fraction * critical_timestep(model, probe, bond_length=b_q)
    dynamics = BrownianDynamics(timestep=dt, friction=zeta, pressure=pressure)
    kT, zeta_f = fluid.kT, dynamics.zeta
    tau = rouse.relaxation_time(np.array(MODES), nb, b, zeta_f, kT)  # ps
    steps = int(round(args.tau1 * tau[0] / dynamics.dt / args.frames)) * args.frames
    fluid_steps = int(round(args.fluid_tau1 * tau[0] / dynamics.dt / args.frames)) * args.frames
    box = model.box_length_for(n, pressure)
    properties = {"Threads": "1"} if args.platform == "CPU" else {}
    print(f"b = {b:.4f} nm, dt = {dynamics.dt:.4g} ps, tau_1 = {tau[0] / 1000:.4g} ns, {steps} melt steps, {fluid_steps} fluid steps")

    melt_dir, fluid_dir = args.work / "melt", args.work / "fluid"
    if args.analyse_only:
        n_free = fluid.equilibrium_number_density(units.pressure(pressure))
        melt, fluid_run = (analyse_run(model, dynamics, n, n_free, d / "state.csv", d / "trajectory.dcd", args.frames)
                           for d in (melt_dir, fluid_dir))
    else:
        melt, fluid_run = simulate(args, model, dynamics, n, steps, fluid_steps, box, properties, nb, b_q)
    results = analyse(args, started, fluid, model, dynamics, n, nb, b, b_q, tau, steps, fluid_steps, box, pressure, melt, fluid_run)
    print((args.out / "results.md").read_text())
    return results


def simulate(args, model, dynamics, n, steps, fluid_steps, box, properties, nb, b_q):
    """The melt and the unbonded fluid runs; their Measurements."""
    melt_dir = args.work / "melt"
    melt_dir.mkdir(parents=True, exist_ok=True)
    simulation = model.create_simulation(n, dynamics, box_length=box, seed=args.seed, platform=args.platform,
                                         platform_properties=properties, chain_length=nb, bond_length=b_q)
    # measure_run writes topology.pdb (one chain per polymer, a bond per spring) beside the DCD.
    melt = measure_run(model, dynamics, n, steps, melt_dir, frame_interval=args.frames, report_interval=args.frames,
                       progress=not args.no_progress, simulation=simulation, plot=False,
                       guard=StabilityGuard(model, dynamics, bond_length=b_q))
    # -- the unbonded fluid at the same Nc, time step and starting box ------------
    fluid_run = measure_run(model, dynamics, n, fluid_steps, args.work / "fluid", frame_interval=args.frames,
                            report_interval=args.frames, seed=args.seed + 1, platform=args.platform,
                            progress=not args.no_progress, plot=False, box_length=box,
                            simulation=model.create_simulation(n, dynamics, box_length=box, seed=args.seed + 1,
                                                               platform=args.platform, platform_properties=properties))
    return melt, fluid_run


def analyse(args, started, fluid, model, dynamics, n, nb, b, b_q, tau, steps, fluid_steps, box, pressure, melt, fluid_run):
    melt_dir = args.work / "melt"
    kT, zeta_f = fluid.kT, dynamics.zeta
    # -- chain analysis ---------------------------------------------------------------
    frame_ps = args.frames * dynamics.dt
    traj = mdtraj.load(str(melt_dir / "trajectory.dcd"), top=str(melt_dir / "topology.pdb"))
    assert traj.topology.n_chains == args.chains and len(traj.topology.find_molecules()) == args.chains
    skip = int(math.ceil(args.equilibration_tau1 * tau[0] / frame_ps))
    prod = traj[skip:]
    ree2 = analysis.block_average(polymer_analysis.compute_end_to_end_squared(prod).mean(axis=1))
    rg2 = analysis.block_average(polymer_analysis.compute_gyration_squared(prod).mean(axis=1))
    bond2 = analysis.block_average(np.mean(np.sum(np.diff(prod.xyz.astype(float).reshape(prod.n_frames, -1, nb, 3), axis=2) ** 2, axis=3), axis=(1, 2)))
    amplitude = np.sum(polymer_analysis.compute_rouse_modes(prod, MODES) ** 2, axis=3).mean(axis=1)  # (frames, modes)
    amplitude = [analysis.block_average(amplitude[:, m]) for m in range(len(MODES))]
    tau_sim = polymer_analysis.rouse_relaxation_times(prod, frame_ps, MODES)
    d_cm = polymer_analysis.chain_diffusion(prod, frame_ps)
    lags, acf = polymer_analysis.rouse_mode_autocorrelation(prod, frame_ps, MODES)
    groups = np.array_split(np.arange(args.chains), min(MSD_GROUPS, args.chains))
    bead_groups = [np.concatenate([np.arange(c * nb, (c + 1) * nb) for c in g]) for g in groups]
    msd, msd_err = group_msd(prod.xyz.astype(float), frame_ps, bead_groups)
    com = polymer_analysis.compute_center_of_mass(prod)
    com_msd, _ = group_msd(com, frame_ps, groups)
    msd_theory = rouse.monomer_msd(lags, nb, b, zeta_f, kT)
    msd_points = []
    for p in (nb - 1, 10, 5, 2, 1):
        m = int(round(rouse.relaxation_time(p, nb, b, zeta_f, kT) / frame_ps))
        if 1 <= m < len(lags) // 2:
            msd_points.append({"p": p, "lag_ns": lags[m] / 1000, "ratio": analysis.Estimate(msd[m], msd_err[m]).ratio_to(msd_theory[m]),
                               "power_law_ratio": float(msd_theory[m] / rouse.rouse_power_law(lags[m], b, zeta_f, kT))})
    # Local exponent of the bead MSD between tau_10 and tau_2, simulation and mode sum.
    window = (lags >= rouse.relaxation_time(10, nb, b, zeta_f, kT)) & (lags <= tau[1])
    slope = float(np.polyfit(np.log(lags[window]), np.log(msd[window]), 1)[0]) if window.sum() >= 3 else float("nan")
    slope_theory = float(np.polyfit(np.log(lags[window]), np.log(msd_theory[window]), 1)[0]) if window.sum() >= 3 else float("nan")

    # -- EoS of chains and of free particles --------------------------------------------
    p_internal = units.pressure(pressure)  # kJ/mol/nm^3
    m = fluid.mass
    n_eos_chain = fluid.eos.equilibrium_density(p_internal, fluid.kelvin, kT / (m * nb)) / m
    n_eos_free = fluid.equilibrium_number_density(p_internal)

    def kappa(n_, ideal):
        return 1.0 / (float(fluid.eos.excess_inverse_compressibility(m * n_, fluid.kelvin)) + n_ * ideal)

    kappa_chain, kappa_free = kappa(n_eos_chain, kT / nb), kappa(n_eos_free, kT)
    start = start_statistics(n, nb, box.value_in_unit(unit.nanometer), b, 3 if args.quick else 50)
    wall, load = time.perf_counter() - started, Path("/proc/loadavg").read_text().split()[:3]
    runs_timed = not args.analyse_only
    previous = args.out / "results.json"
    if args.analyse_only and previous.exists():  # keep the simulating run's wall time and load
        earlier = json.loads(previous.read_text())
        if earlier.get("runs_timed"):
            wall, load, runs_timed = earlier["wall_s"], earlier["loadavg"], True

    results = {
        "command": args.command,
        "machine": describe_machine(),
        "loadavg": load,
        "wall_s": wall,
        "runs_timed": runs_timed,
        "analyse_only": args.analyse_only,
        "settings": {"chains": args.chains, "chain_length": nb, "nm": args.nm, "nc": args.nc, "b_nm": b,
                     "dt_ps": dynamics.dt, "dt_fraction": args.dt_fraction, "melt_steps": steps, "fluid_steps": fluid_steps,
                     "frame_steps": args.frames, "equilibration_tau1": args.equilibration_tau1, "tau1_theory_ns": tau[0] / 1000, "run_tau1": steps * dynamics.dt / tau[0],
                     "production_tau1": (traj.n_frames - skip) * frame_ps / tau[0], "box_nm": box.value_in_unit(unit.nanometer)},
        "start": {k: [v.value, v.error] for k, v in start.items()},
        "ree2_ratio": ree2.ratio_to(rouse.end_to_end_squared(nb, b)),
        "rg2_ratio": rg2.ratio_to(rouse.gyration_squared(nb, b)),
        "bond2_ratio": bond2.ratio_to(b**2),
        "amplitude_ratio": [a.ratio_to(rouse.mode_amplitude_squared(p, nb, b)) for p, a in zip(MODES, amplitude)],
        "tau_ratio": [t.ratio_to(t0) for t, t0 in zip(tau_sim, tau)],
        "tau_ns": [analysis.Estimate(t.value / 1000, t.error / 1000) for t in tau_sim],
        "tau_theory_ns": list(tau / 1000),
        "d_cm_ratio": d_cm.ratio_to(rouse.center_of_mass_diffusion(nb, zeta_f, kT)),
        "d_free_ratio": fluid_run.diffusion_ratio,
        "msd_points": msd_points,
        "msd_slope": [slope, slope_theory],
        "density_melt": melt.density, "density_fluid": fluid_run.density,
        "n_eos_chain": n_eos_chain, "n_eos_free": n_eos_free,
        "density_melt_ratio": melt.density.ratio_to(n_eos_chain), "density_fluid_ratio": fluid_run.density.ratio_to(n_eos_free),
        "kappa_melt_ratio": melt.compressibility.ratio_to(kappa_chain), "kappa_fluid_ratio": fluid_run.compressibility.ratio_to(kappa_free),
        "kappa_melt_over_fluid": _quotient(melt.compressibility, fluid_run.compressibility),
        "kappa_eos_ratio": kappa_chain / kappa_free,
        "density_melt_over_fluid": _quotient(melt.density, fluid_run.density),
        "density_eos_ratio": n_eos_chain / n_eos_free,
        "bounds": bound_table(lambda kt_rm: hdpe_melt(args.nm, kt_rm), b_q),
    }
    (args.out / "results.json").write_text(json.dumps(results, default=_plain, indent=1))
    (args.out / "results.md").write_text(_markdown(results))
    _plot(lags, acf, tau, msd, msd_err, msd_theory, com_msd, rouse.center_of_mass_diffusion(nb, zeta_f, kT), b, zeta_f, kT,
          tau_sim, args.out / "rouse.png")
    return results


def _quotient(a, b):
    value = a.value / b.value
    return analysis.Estimate(value, abs(value) * math.hypot(a.error / a.value, b.error / b.value))


def _plain(x):
    if isinstance(x, analysis.Estimate):
        return [x.value, x.error]
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(repr(x))


def _markdown(r):
    s = r["settings"]
    lines = [
        "# Chain melt: kernel-BD HDPE chains against the Rouse model",
        "",
        f"Command: `{r['command']}` (under `nice -n 19`, CPU platform, 1 thread)  ",
        f"Machine: {r['machine']}; "
        + (f"load average at the end of the runs {r['loadavg']}; wall time of the runs {r['wall_s'] / 60:.1f} min"
           if r["runs_timed"] else
           f"analysis only, {r['wall_s'] / 60:.1f} min, load {r['loadavg']} (the runs' own output, with their wall time, is run.log)")
        + (" (analysed again from their files with --analyse-only)." if r["analyse_only"] and r["runs_timed"] else "."),
        "",
        f"Table 1 HDPE (450 K, 1 atm, kt_rm = 1), Nm = {s['nm']}, {s['chains']} chains of Nb = {s['chain_length']}, "
        f"Nc = {s['nc']:g}, b = {s['b_nm']:.4f} nm (PE <R^2>/M at 450 K, `chains.polyethylene_r2_per_mass`), "
        f"box {s['box_nm']:.2f} nm, dt = {s['dt_ps']:.4g} ps = {s['dt_fraction']:g} dt_crit (kernel and springs). "
        f"Melt run {s['melt_steps']} steps = {s['run_tau1']:.1f} tau_1 (theory tau_1 = {s['tau1_theory_ns']:.4g} ns), "
        f"the first {s['equilibration_tau1']:g} tau_1 discarded, {s['production_tau1']:.1f} tau_1 analysed; "
        f"unbonded fluid {s['fluid_steps']} steps from the same box. Errors are one standard error "
        "(block averages for sizes and densities, jackknife over chains for tau_p, chain groups for D and MSD).",
        "",
        "## Chain size and Rouse modes (simulation / discrete Gaussian-Rouse theory)",
        "",
        "| quantity | sim / theory |",
        "|---|---|",
        f"| <R_ee^2> / ((Nb-1) b^2) | {_e(r['ree2_ratio'])} |",
        f"| <R_g^2> / (b^2 (Nb^2-1)/(6 Nb)) | {_e(r['rg2_ratio'])} |",
        f"| <bond^2> / b^2 | {_e(r['bond2_ratio'])} |",
        f"| random-walk start: <R_ee^2> / ((Nb-1) b^2) | {_e(analysis.Estimate(*r['start']['ree2_ratio']))} |",
        f"| random-walk start: <bond^2> / b^2 | {_e(analysis.Estimate(*r['start']['bond2_ratio']))} |",
        f"| D_cm / (kT/(Nb zeta)) | {_e(r['d_cm_ratio'])} |",
        f"| unbonded fluid: D / (kT/zeta) | {_e(r['d_free_ratio'])} |",
        "",
        "The last column is what a Rouse chain with the measured mode sizes and the bead friction of the measured "
        "D_cm (zeta_eff = kT/(Nb D_cm)) would give: tau_p = 2 Nb zeta_eff <X_p^2>/(3 kT), so "
        "tau_p/theory = (<X_p^2>/theory) / (D_cm/theory).",
        "",
        "| p | tau_p theory [ns] | tau_p sim [ns] | tau_p sim/theory | <X_p^2> sim/theory | (<X_p^2> ratio)/(D_cm ratio) |",
        "|---|---|---|---|---|---|",
    ]
    d_cm = analysis.Estimate(*r["d_cm_ratio"]) if not isinstance(r["d_cm_ratio"], analysis.Estimate) else r["d_cm_ratio"]
    for i, p in enumerate(MODES):
        amplitude = r["amplitude_ratio"][i]
        lines.append(f"| {p} | {r['tau_theory_ns'][i]:.4g} | {_e(r['tau_ns'][i])} | {_e(r['tau_ratio'][i])} | {_e(amplitude)} | "
                     f"{_e(_quotient(amplitude, d_cm))} |")
    lines += ["", "Bead MSD against the discrete Rouse mode sum (`rouse.monomer_msd`) at lag tau_p; the last column is "
              "that mode sum over the continuous t^(1/2) law (12 kT b^2 t/(pi zeta))^(1/2):", "",
              "| lag = tau_p, p | lag [ns] | MSD sim / mode sum | mode sum / t^(1/2) law |", "|---|---|---|---|"]
    for point in r["msd_points"]:
        lines.append(f"| {point['p']} | {point['lag_ns']:.4g} | {_e(point['ratio'])} | {point['power_law_ratio']:.3f} |")
    lines += ["", f"Local exponent of the bead MSD between tau_10 and tau_2: simulation {r['msd_slope'][0]:.3f}, "
              f"mode sum {r['msd_slope'][1]:.3f} (the infinite chain's 1/2).", "",
              "## Density and compressibility, melt against the unbonded fluid", "",
              "The EoS of chains has the ideal term of chains, n kT/Nb, in place of the free particles' n kT "
              "(the springs' virial, -(Nb-1)/Nb n kT for Gaussian springs, cancels the rest).", "",
              "| | melt | unbonded fluid | melt/fluid | EoS melt/fluid |", "|---|---|---|---|---|",
              f"| n [nm^-3] | {_e(r['density_melt'])} | {_e(r['density_fluid'])} | {_e(r['density_melt_over_fluid'])} | {r['density_eos_ratio']:.4f} |",
              f"| n / n_eos | {_e(r['density_melt_ratio'])} | {_e(r['density_fluid_ratio'])} | | |",
              f"| kappa / kappa_eos (NPT fluctuations) | {_e(r['kappa_melt_ratio'])} | {_e(r['kappa_fluid_ratio'])} | "
              f"{_e(r['kappa_melt_over_fluid'])} | {r['kappa_eos_ratio']:.4f} |",
              "", "## Which stability bound wins (Table 1, Nm = 32, same b)", "",
              "dt_crit = 2 zeta/(K_kernel + 12 kT/b^2) (`stability.critical_timestep(..., bond_length=b)`):", "",
              "| kt_rm | Nc | kernel bound [ns] | spring bound [ns] | combined [ns] | winner |", "|---|---|---|---|---|---|"]
    for row in r["bounds"]:
        winner = "kernel" if row["kernel_ns"] < row["springs_ns"] else "springs"
        lines.append(f"| {row['kt_rm']:g} | {row['nc']} | {row['kernel_ns']:.4g} | {row['springs_ns']:.4g} | {row['combined_ns']:.4g} | {winner} |")
    return "\n".join(lines) + "\n"


def _e(x):
    return str(x if isinstance(x, analysis.Estimate) else analysis.Estimate(*x))


def _plot(lags, acf, tau, msd, msd_err, msd_theory, com_msd, d_cm, b, zeta, kT, tau_sim, png):
    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
    for i, p in enumerate(MODES):
        keep = lags <= 3 * tau[i]
        line, = left.semilogy(lags[keep] / 1000, acf[keep, i], lw=1.2, label=f"p = {p}")
        left.semilogy(lags[keep] / 1000, np.exp(-lags[keep] / tau[i]), "--", color=line.get_color(), lw=0.8)
    left.set_ylim(1e-2, 1.1)
    left.set_xlabel("lag [ns]")
    left.set_ylabel("<X_p(t) X_p(0)> / <X_p^2>")
    left.set_title("Rouse modes (dashed: exp(-t/tau_p), discrete Rouse)", fontsize=9)
    left.legend(fontsize=8)
    t = lags[1: len(lags) // 2]
    right.loglog(t / 1000, msd[1: len(lags) // 2], label="bead MSD")
    right.loglog(t / 1000, msd_theory[1: len(lags) // 2], "k--", lw=1, label="discrete Rouse mode sum")
    right.loglog(t / 1000, rouse.rouse_power_law(t, b, zeta, kT), "k:", lw=1, label="(12 kT b^2 t/(pi zeta))^(1/2)")
    right.loglog(t / 1000, com_msd[1: len(lags) // 2], label="chain centre MSD")
    right.loglog(t / 1000, 6 * d_cm * t, "k-.", lw=1, label="6 kT t/(Nb zeta)")
    right.axvline(tau[0] / 1000, color="0.6", lw=0.8)
    right.set_xlabel("lag [ns]")
    right.set_ylabel("MSD [nm$^2$]")
    right.legend(fontsize=8)
    figure.savefig(png, dpi=110)
    plt.close(figure)


if __name__ == "__main__":
    main()
