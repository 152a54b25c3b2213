"""A polyethylene-like chain melt with and without slip-springs: statics unchanged, dynamics slower.

Table 1's HDPE (Nm = 32, kt_rm = 1) at 450 K, NVT at the EoS density, chains
of Nb particles with polyethylene's b; ``SlipSprings()`` with its defaults
(polyethylene's tube diameter and entanglement mass). Two runs from the same
random-walk start and seed, at the same time step (0.1 dt_crit of the model
with slip-springs), on OpenMM's CPU platform with the numba backend and one
thread. Then

- <R_ee^2> and <R_g^2> with and without, and the difference the model
  predicts: the beads' marginal distribution with slip-springs is
  exp(-U/kT + z S), S = sum over allowed pairs of exp(-F/kT)
  (docs/theory-slip-springs.md), so to first order in z
  <A>_ss - <A>_0 = z Cov_0(A, S), estimated on the run without;
- the middle-bead MSD g1(t) and the chains' centre-of-mass MSD g3(t), and
  D_cm, with and without: slip-springs must slow both.

Writes results.md, results.json, msd.png and trajectories.npz (middle-bead and
centre-of-mass positions of every frame, for re-analysis) to --out::

    NUMBA_NUM_THREADS=1 python examples/slip_spring_melt.py --out docs/rheology/slip_springs
    python examples/slip_spring_melt.py --quick --out /tmp/ss      # a smoke run
"""

from __future__ import annotations

import json
import math
import os
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import openmm.unit as unit  # noqa: E402

from openmm_kernelbd.scripting import script_parser
from openmm_kernelbd import BrownianDynamics, KernelBDModel, SlipSprings, StabilityGuard, analysis, run  # noqa: E402
from openmm_kernelbd.analysis import rouse  # noqa: E402
from openmm_kernelbd.chains import polyethylene_r2_per_mass, strand_bond_length  # noqa: E402
from openmm_kernelbd.forces.slip_springs import live_springs  # noqa: E402
from openmm_kernelbd.provenance import describe_machine  # noqa: E402
from openmm_kernelbd.scenes import hdpe_melt  # noqa: E402
from openmm_kernelbd.stability import critical_timestep  # noqa: E402

#: Groups of chains for the errors of the MSD curves and D_cm.
GROUPS = 10
#: Lags, in units of tau_1, at which the MSDs with and without slip-springs are compared.
LAG_FRACTIONS = (0.25, 0.5, 1.0)


def parse(argv=None):
    parser = script_parser(__doc__, out="docs/rheology/slip_springs", quick="a smoke run of seconds")
    parser.add_argument("--chains", type=int, default=100)
    parser.add_argument("--chain-length", type=int, default=20)
    parser.add_argument("--tau1", type=float, default=3.0, help="run length in Rouse times tau_1 (of the chains without slip-springs)")
    parser.add_argument("--equilibration-tau1", type=float, default=0.5, help="time discarded before the statics")
    parser.add_argument("--frames", type=int, default=100, help="steps between stored frames")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    args.command = "python examples/slip_spring_melt.py " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.quick:
        args.chains, args.chain_length, args.tau1, args.equilibration_tau1, args.frames = 20, 10, 0.3, 0.05, 20
    return args


def pair_sum(x, box, nb, a2):
    """S = sum over beads of different chains of exp(-3 r^2 / 2 a^2), minimum image."""
    from scipy.spatial import cKDTree

    wrapped = np.mod(x, box)
    wrapped[wrapped >= box] = 0.0
    pairs = cKDTree(wrapped, boxsize=box).query_pairs(math.sqrt(2.0 * 12.0 * a2 / 3.0), output_type="ndarray")
    pairs = pairs[pairs[:, 0] // nb != pairs[:, 1] // nb]
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    d -= box * np.round(d / box)
    return float(np.sum(np.exp(-1.5 * np.einsum("pa,pa->p", d, d) / a2)))


def simulate(model, dynamics, n, nb, b, steps, args, box_length):
    simulation = model.create_simulation(n, dynamics, box_length=box_length, seed=args.seed, backend="numba", platform="CPU",
                                         platform_properties={"Threads": "1"}, chain_length=nb, bond_length=b)
    guard = StabilityGuard(model, dynamics, bond_length=b)
    frames, springs = [], []
    for done in range(0, steps, args.frames):
        run(simulation, args.frames, guard, progress=False)
        state = simulation.context.getState(getPositions=True)
        frames.append(state.getPositions(asNumpy=True).value_in_unit(unit.nanometer))
        if model.term("slip_springs") is not None:
            springs.append(len(live_springs(simulation).pairs))
        if not args.no_progress and len(frames) % max(1, steps // args.frames // 20) == 0:
            print(f"  {done + args.frames}/{steps} steps", flush=True)
    box = np.diag(simulation.context.getState().getPeriodicBoxVectors(asNumpy=True).value_in_unit(unit.nanometer))
    counts = live_springs(simulation).counts if springs else {}
    return np.array(frames), box, np.array(springs), counts


def chain_sizes(frames, nb):
    x = frames.reshape(frames.shape[0], -1, nb, 3)
    ree2 = np.sum((x[:, :, -1] - x[:, :, 0]) ** 2, axis=2)
    rg2 = np.mean(np.sum((x - x.mean(axis=2, keepdims=True)) ** 2, axis=3), axis=2)
    return ree2, rg2  # (frames, chains)


def grouped_msd(positions, frame_ps, groups):
    """MSD (lags,) and its error over groups of chains; ``positions`` (frames, chains, 3) or (frames, chains, k, 3)."""
    curves = np.array([analysis.mean_squared_displacement(positions[:, g].reshape(positions.shape[0], -1, 3), frame_ps)[1]
                       for g in groups])
    lags = np.arange(positions.shape[0]) * frame_ps
    return lags, curves.mean(axis=0), curves.std(axis=0, ddof=1) / math.sqrt(len(groups))


def main(argv=None):
    args = parse(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    scene = hdpe_melt(32, 1.0)
    fluid, nb = scene.fluid, args.chain_length
    n = args.chains * nb
    b_q = strand_bond_length(polyethylene_r2_per_mass(fluid.temperature), fluid.particle_mass)
    b = b_q.value_in_unit(unit.nanometer)
    term = SlipSprings()
    with_ss = KernelBDModel(fluid, n_neighbors=64, slip_springs=term)
    without = KernelBDModel(fluid, n_neighbors=64)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=0.1 * critical_timestep(with_ss, probe, bond_length=b_q), friction=scene.friction)
    kT, zeta = fluid.kT, dynamics.zeta
    tau1 = float(rouse.relaxation_time(1, nb, b, zeta, kT))
    steps = int(round(args.tau1 * tau1 / dynamics.dt / args.frames)) * args.frames
    box_length = without.box_length_for(n)
    print(f"b = {b:.4g} nm, a = {math.sqrt(term.a2):.4g} nm, dt = {dynamics.dt:.4g} ps, tau_1 = {tau1 / 1e3:.4g} ns, {steps} steps per run")
    runs = {}
    for name, model in (("without", without), ("with slip-springs", with_ss)):
        print(name, flush=True)
        runs[name] = simulate(model, dynamics, n, nb, b_q, steps, args, box_length)
    frame_ps = args.frames * dynamics.dt
    skip = int(math.ceil(args.equilibration_tau1 * tau1 / frame_ps))
    groups = np.array_split(np.arange(args.chains), min(GROUPS, args.chains))
    results = {"command": args.command, "machine": describe_machine(), "load_average": os.getloadavg()[0],
               "chains": args.chains, "chain_length": nb, "steps": steps, "dt_ps": dynamics.dt, "tau1_ns": tau1 / 1e3,
               "b_nm": b, "a2_nm2": term.a2, "frame_ps": frame_ps}
    msd = {}
    statics = {}
    for name, (frames, box, springs, counts) in runs.items():
        ree2, rg2 = chain_sizes(frames[skip:], nb)
        statics[name] = {"ree2": analysis.block_average(ree2.mean(axis=1)), "rg2": analysis.block_average(rg2.mean(axis=1))}
        middle = frames[:, nb // 2::nb]  # (frames, chains, 3)
        com = frames.reshape(frames.shape[0], -1, nb, 3).mean(axis=2)
        msd[name] = {"g1": grouped_msd(middle, frame_ps, groups), "g3": grouped_msd(com, frame_ps, groups)}
        if len(springs):
            results["springs_per_chain"] = analysis.block_average(springs[skip:] / args.chains)
            results["target_per_chain"] = 0.5 * nb * fluid.mass / term.entanglement_mass
            results["kmc_counts"] = counts
        results["box_nm"] = box.tolist()
    # the first-order prediction z Cov_0(A, S) on the run without slip-springs
    frames0 = runs["without"][0][skip:]
    box0 = runs["without"][1]
    z = live_springs_activity(with_ss, n, nb, b, box_length)
    s = np.array([pair_sum(x, box0, nb, term.a2) for x in frames0])
    ree2_0, rg2_0 = (a.mean(axis=1) for a in chain_sizes(frames0, nb))
    prediction = {}
    for key, series in (("ree2", ree2_0), ("rg2", rg2_0)):
        cov = analysis.block_average(z * (series - series.mean()) * (s - s.mean()))
        prediction[key] = cov
    # D_cm from the slope of g3 between tau_1 and the end (half the lags)
    diffusion = {}
    for name in runs:
        lags, g3, g3_err = msd[name]["g3"]
        window = (lags >= min(tau1, lags[len(lags) // 2 - 1])) & (lags <= lags[len(lags) // 2])
        slope = np.polyfit(lags[window], g3[window], 1)[0] if window.sum() >= 2 else float("nan")
        per_group = []
        for g in groups:
            _, curve = analysis.mean_squared_displacement(frames_com(runs[name][0], nb)[:, g], frame_ps)
            per_group.append(np.polyfit(lags[window], curve[window], 1)[0] / 6.0 if window.sum() >= 2 else float("nan"))
        diffusion[name] = analysis.Estimate(slope / 6.0, np.std(per_group, ddof=1) / math.sqrt(len(groups)))
    rouse_d = rouse.center_of_mass_diffusion(nb, zeta, kT)
    results["statics"] = {name: {k: [v.value, v.error] for k, v in st.items()} for name, st in statics.items()}
    results["prediction_first_order"] = {k: [v.value, v.error] for k, v in prediction.items()}
    results["d_cm_nm2_per_ns"] = {name: [1e3 * d.value, 1e3 * d.error] for name, d in diffusion.items()}
    results["d_rouse_nm2_per_ns"] = 1e3 * rouse_d
    ratios = {}
    for key in ("g1", "g3"):
        lags, a, a_err = msd["with slip-springs"][key]
        _, c, c_err = msd["without"][key]
        ratios[key] = []
        for fraction in LAG_FRACTIONS:  # of tau_1; the last lag used is half the run (enough time origins)
            m = min(len(lags) // 2, max(1, int(round(fraction * tau1 / frame_ps))))
            ratio = a[m] / c[m]
            ratios[key].append({"lag_ns": lags[m] / 1e3, "ratio": ratio, "error": ratio * math.hypot(a_err[m] / a[m], c_err[m] / c[m])})
    np.savez_compressed(args.out / "trajectories.npz", frame_ps=frame_ps, chain_length=nb,
                        **{f"{key}_{name.replace(' ', '_').replace('-', '_')}": arr for name, (frames, *_rest) in runs.items()
                           for key, arr in (("middle", frames[:, nb // 2::nb]), ("com", frames_com(frames, nb)))})
    results["msd_ratio"] = ratios
    results["cpu_s"], results["wall_s"] = time.process_time() - cpu0, time.perf_counter() - wall0
    (args.out / "results.json").write_text(json.dumps(results, indent=1, default=_plain))
    plot(args.out / "msd.png", msd, tau1)
    write_markdown(args.out / "results.md", results)
    print((args.out / "results.md").read_text())
    return results


def _plain(value):
    return [value.value, value.error] if isinstance(value, analysis.Estimate) else float(value)


def frames_com(frames, nb):
    return frames.reshape(frames.shape[0], -1, nb, 3).mean(axis=2)


def live_springs_activity(model, n, nb, b, box_length):
    """z of the model's slip-springs for this melt (the value the run used)."""
    from openmm_kernelbd.forces.slip_springs import ideal_pair_sum

    term = model.term("slip_springs")
    edges = np.broadcast_to(np.asarray(box_length.value_in_unit(unit.nanometer) if unit.is_quantity(box_length) else box_length,
                                       dtype=float), (3,))
    target = 0.5 * n * model.fluid.mass / term.entanglement_mass
    return term.activity if term.activity is not None else target / ideal_pair_sum(n, nb, edges, term.a2, b, term.intrachain)


def plot(path, msd, tau1):
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for k, key in enumerate(("g1", "g3")):
        for name, style in (("without", "-"), ("with slip-springs", "--")):
            lags, m, e = msd[name][key]
            ax[k].errorbar(lags[1:] / 1e3, m[1:], yerr=e[1:], fmt=style, label=name, errorevery=max(1, len(lags) // 20))
        ax[k].axvline(tau1 / 1e3, color="grey", lw=0.5)
        ax[k].set(xscale="log", yscale="log", xlabel="t [ns]", ylabel=f"{key}(t) [nm$^2$]",
                  title="middle bead" if key == "g1" else "chain centre of mass")
        ax[k].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_markdown(path, r):
    st, pr = r["statics"], r["prediction_first_order"]
    lines = [
        "# Slip-springs on a chain melt: statics and dynamics",
        "",
        f"Command: `NUMBA_NUM_THREADS=1 {r['command']}`",
        f"Machine: {r['machine']}; shared with other jobs (load average {r['load_average']:.2f} at the end). "
        f"CPU time {r['cpu_s']:.0f} s, wall {r['wall_s']:.0f} s (one thread).",
        f"System: Table 1 HDPE (Nm = 32), {r['chains']} chains of {r['chain_length']}, b = {r['b_nm']:.4g} nm, "
        f"SlipSprings() defaults (a^2 = {r['a2_nm2']:.4g} nm^2), dt = {r['dt_ps']:.4g} ps, {r['steps']} steps per run "
        f"({r['steps'] * r['dt_ps'] / 1e3 / r['tau1_ns']:.2g} tau_1, tau_1 = {r['tau1_ns']:.4g} ns), NVT, box {r['box_nm'][0]:.4g} nm.",
        "",
        f"Slip-springs per chain: {r['springs_per_chain'].value:.3f} +- {r['springs_per_chain'].error:.3f} "
        f"(target M/(2 M_e) = {r['target_per_chain']:.3f} in an ideal melt); kMC events {r['kmc_counts']}.",
        "",
        "| quantity | without | with slip-springs | difference | predicted z Cov_0(A, S) |",
        "|---|---|---|---|---|",
    ]
    for key, label in (("ree2", "<R_ee^2> [nm^2]"), ("rg2", "<R_g^2> [nm^2]")):
        a, c = st["with slip-springs"][key], st["without"][key]
        lines.append(f"| {label} | {c[0]:.4g} +- {c[1]:.2g} | {a[0]:.4g} +- {a[1]:.2g} | {a[0] - c[0]:.3g} +- "
                     f"{math.hypot(a[1], c[1]):.2g} | {pr[key][0]:.3g} +- {pr[key][1]:.2g} |")
    d = r["d_cm_nm2_per_ns"]
    lines += [
        "",
        f"D_cm [nm^2/ns]: without {d['without'][0]:.4g} +- {d['without'][1]:.2g}, with slip-springs "
        f"{d['with slip-springs'][0]:.4g} +- {d['with slip-springs'][1]:.2g} (Rouse kT/(Nb zeta) = {r['d_rouse_nm2_per_ns']:.4g}); "
        "from the slope of g3 between tau_1 and half the run.",
        "",
        "MSD with / without slip-springs (error from the 10 groups of chains of each run):",
        "",
        "| lag [ns] | g1 ratio | g3 ratio |",
        "|---|---|---|",
        *(f"| {g1['lag_ns']:.4g} | {g1['ratio']:.3f} +- {g1['error']:.3f} | {g3['ratio']:.3f} +- {g3['error']:.3f} |"
          for g1, g3 in zip(r["msd_ratio"]["g1"], r["msd_ratio"]["g3"])),
        "",
        f"kMC moves whose probability the cap F_cap lowered: {r['kmc_counts']['capped'] / (r['kmc_counts']['hops'] + r['kmc_counts']['destroyed']):.1%} "
        "of the moves made (theory doc, section 5).",
        "",
        "Errors: statics by block averaging over frames; MSDs and D_cm over 10 groups of chains.",
        "The prediction is first order in z (theory doc, statics); its error is the block error of z (A - <A>)(S - <S>).",
        "",
        "![g1 and g3](msd.png)",
    ]
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
