"""G(t) of the entangled melt by step strain: a plateau with moving springs, or not?

Green-Kubo G(t) of the Nb = 40 melt (examples/entangled_melt.py) carries errors of 15-25 %
past 100 ns however long the run, which cannot tell a plateau from a slow decay
(docs/rheology/entangled/minimum_image/hop_barrier_plateau.md). A step strain
(``openmm_kernelbd.workflows.step_strain``) measures the same G(t) from the mean response, with
noise that falls with replicas. Each replica:

1. a melt with the example's default springs (no barrier: fast hops, so the springs renew)
   runs ``--equilibration`` steps (the first replica) or ``--between`` steps (the others);
2. its positions and springs go to a twin at the hop barrier ``--hop-barrier`` [kT]
   (``entangled_melt.build_scene``; the barrier slows every move alike, so both share one
   equilibrium), which takes a paired step strain of Hencky strain +-``--strain`` along x, y,
   z in turn, ``--steps`` steps each.

The springs' phantom-network modulus xi kT/V (``entangled_melt.phantom_network_modulus``) and,
where ``--green-kubo`` names a run of entangled_melt.py, its G(t) are drawn beside::

    NUMBA_NUM_THREADS=1 python examples/step_strain_melt.py --hop-barrier 9.21 --seed 1 --out docs/rheology/entangled/step_strain/barrier_9.2_seed1
    python examples/step_strain_melt.py --combine docs/rheology/entangled/step_strain/barrier_9.2_seed* --out docs/rheology/entangled/step_strain/barrier_9.2
    python examples/step_strain_melt.py --quick --out /tmp/step_strain        # a smoke run of seconds

Each replica is saved when done (``replica_<k>.json`` in ``--out``) and a rerun skips the
replicas it finds, so a killed run loses at most the replica in progress. Writes
``step_strain.md``, ``.json`` and ``.png``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import openmm.unit as unit  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import entangled_melt  # noqa: E402
from frozen_network import exact_modulus, melt_edges, simulation_of  # noqa: E402

from openmm_kernelbd import StabilityGuard, run  # noqa: E402
from openmm_kernelbd.forces.slip_springs import HOP_RULES, live_springs  # noqa: E402
from openmm_kernelbd.provenance import describe_machine  # noqa: E402
from openmm_kernelbd.scripting import command_line, script_parser  # noqa: E402
from openmm_kernelbd.workflows.step_strain import combine, log_bins, paired_step_strain  # noqa: E402

MPA = entangled_melt.MPA
#: Each replica is kept as its G(t) on this many log bins per decade (``log_bins``); the report
#: averages those on ``step_strain.BINS_PER_DECADE`` (every fine bin alike: an unbiased mean of G over the bin).
FINE_BINS = 40


def parse(argv=None):
    parser = script_parser(__doc__, out=Path("docs/rheology/entangled/step_strain"))
    parser.add_argument("--chain-length", type=int, default=40)
    parser.add_argument("--beads", type=int, default=2400)
    parser.add_argument("--hop-barrier", type=float, default=9.21, help="A_0 [kT] of the measured twin")
    parser.add_argument("--hop-rule", choices=HOP_RULES, default="authors", help="SlipSprings(hop_rule=...) of the measured twin")
    parser.add_argument("--strain", type=float, default=0.1, help="Hencky strain eps of each branch")
    parser.add_argument("--steps", type=int, default=100000, help="steps of each branch")
    parser.add_argument("--interval", type=int, default=10, help="steps between stress samples")
    parser.add_argument("--equilibration", type=int, default=20000, help="steps before the first replica")
    parser.add_argument("--between", type=int, default=10000, help="steps between replicas")
    parser.add_argument("--replicas", type=int, default=3)
    parser.add_argument("--count-steps", type=int, default=5000,
                        help="steps the measured twin runs unstrained after each replica, to count its springs' hops")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--green-kubo", type=Path, default=None, help="an entangled_melt.py Nb<chain-length>.json to draw beside")
    parser.add_argument("--combine", type=Path, nargs="+", default=None, help="merge the replicas of these runs' folders")
    parser.add_argument("--table", type=Path, nargs="+", default=None,
                        help="eta_0 against M from these combined folders (one chain length each): viscosity.md in --out")
    args = parser.parse_args(argv)
    args.argv = argv
    if args.quick:
        args.chain_length, args.beads, args.steps, args.equilibration, args.between, args.replicas = 10, 400, 400, 200, 100, 2
        args.count_steps = 100
    return args


def measure(args) -> dict:
    """Run (or read back) the replicas; the run's record."""
    nb, chains = args.chain_length, args.beads // args.chain_length
    args.out.mkdir(parents=True, exist_ok=True)
    scene, dynamics, renewing = simulation_of(nb, chains * nb, 0.0, args.seed)
    _, _, measured = simulation_of(nb, chains * nb, args.hop_barrier, args.seed + 1000, args.hop_rule)
    guard = StabilityGuard(scene.model, dynamics, bond_length=scene.bond_length)
    replicas, done_steps = [], 0
    for k in range(args.replicas):
        path = args.out / f"replica_{k}.json"
        steps = args.equilibration if k == 0 else args.between
        run(renewing, steps, guard, progress=False)  # rerun when resuming: the replica's state comes from this chain
        done_steps += steps
        if path.exists():
            replicas.append(json.loads(path.read_text()))
            continue
        cpu = time.process_time()
        state = renewing.context.getState(getPositions=True)
        measured.context.setPeriodicBoxVectors(*state.getPeriodicBoxVectors())
        measured.context.setPositions(state.getPositions())
        springs = live_springs(measured)
        source = live_springs(renewing)
        springs.pairs, springs.reference, springs.started = source.pairs.copy(), source.reference.copy(), True
        exact = frozen_exact(scene, state, chains, nb, springs.pairs, springs.reference)
        times, g = paired_step_strain(measured, args.strain, args.steps, axis=k % 3, interval=args.interval, guard=guard)
        t, g_fine = log_bins(times, g, FINE_BINS)
        hops = springs.counts["hops"]
        run(measured, args.count_steps, guard, progress=False)  # unstrained, from the replica's state: its hop rate
        hop_rate = (springs.counts["hops"] - hops) / len(springs.pairs) / args.count_steps
        record = {"replica": k, "axis": "xyz"[k % 3], "after_steps": done_steps, "springs": int(len(springs.pairs)),
                  "hops_per_spring_per_step": hop_rate, "exact_network_MPa": exact.tolist(),
                  "exact_for_axis_MPa": float(elongation_modulus(exact, k % 3)),
                  "t_ps": t.tolist(), "G_MPa": (g_fine * MPA).tolist(), "cpu_s": time.process_time() - cpu}
        path.write_text(json.dumps(record))
        replicas.append(record)
        print(f"replica {k} ({record['axis']}): G({t[-1] / 1e3:.3g} ns) = {g_fine[-1] * MPA:.3g} MPa, {record['cpu_s']:.0f} CPU s",
              flush=True)
    volume = float(np.prod(np.diag(renewing.context.getState().getPeriodicBoxVectors(asNumpy=True).value_in_unit(unit.nanometer))))
    springs_per_chain = float(np.mean([replica["springs"] for replica in replicas])) / chains
    network = entangled_melt.phantom_network_modulus({"springs_per_chain": [springs_per_chain, 0.0],
                                                      "chains": chains, "kT": scene.model.fluid.kT, "volume_nm3": volume})
    return {"command": command_line(__file__, args.argv), "machine": describe_machine(), "chain_length": nb, "chains": chains,
            "hop_barrier_kT": args.hop_barrier, "hop_rule": args.hop_rule, "strain": args.strain, "steps": args.steps,
            "interval": args.interval, "count_steps": args.count_steps,
            "dt_ps": dynamics.dt, "equilibration": args.equilibration, "between": args.between, "seed": args.seed,
            "volume_nm3": volume, "network_MPa": network.value, "replicas": replicas}  # fmt: skip


def frozen_exact(scene, state, chains, nb, pairs, reference):
    """G_x, G_y, G_z [MPa] of the replica's bonds and springs as a frozen harmonic network (frozen_network.py route 1)."""
    positions = state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)
    box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(unit.nanometer))
    return exact_modulus(chains * nb, box, *melt_edges(scene, positions, box, chains, nb, pairs, reference)) * MPA


def elongation_modulus(g_axes, axis: int) -> float:
    """What a paired step strain along ``axis`` reads from a frozen harmonic network of moduli G_x, G_y, G_z.

    Its free energy is sum_a lambda_a^2 L_a^2 M_aa / 2 (the winding stiffness of axis a; thermal
    fluctuations do not depend on the strain), so sigma_aa = lambda_a^2 G_a and the paired
    difference of sigma_aa - (sigma_bb + sigma_cc)/2 over 6 eps is 2 G_a/3 + (G_b + G_c)/6 to first order.
    """
    across = [b for b in range(3) if b != axis]
    return 2.0 * g_axes[axis] / 3.0 + (g_axes[across[0]] + g_axes[across[1]]) / 6.0


def merged(records) -> dict:
    """One record of several runs' replicas (one schedule), with G(t) averaged on shared bins."""
    first = records[0]
    for other in records[1:]:
        for key in ("chain_length", "hop_barrier_kT", "hop_rule", "strain", "steps", "interval", "dt_ps"):
            if other.get(key, "authors") != first.get(key, "authors"):
                raise ValueError(f"runs differ in {key}: {first[key]} and {other[key]}")
    replicas = [r for record in records for r in record["replicas"]]
    g = combine([(np.array(r["t_ps"]), np.array(r["G_MPa"]) / MPA) for r in replicas], first["strain"])
    runs = [{"command": r["command"], "machine": r["machine"], "seed": r["seed"],
             "cpu_s": sum(x["cpu_s"] for x in r["replicas"]), "replicas": len(r["replicas"])} for r in records]
    return {**{k: v for k, v in first.items() if k not in ("replicas", "command", "machine", "seed")},
            "network_MPa": float(np.mean([r["network_MPa"] for r in records])), "runs": runs,
            "replica_curves": [{"axis": r["axis"], "springs": r["springs"], "exact_for_axis_MPa": r.get("exact_for_axis_MPa"),
                                "hops_per_spring_per_step": r.get("hops_per_spring_per_step"),
                                **dict(zip(("t_ps", "G_MPa"), log_bins(
                r["t_ps"], r["G_MPa"])))} for r in replicas],
            "t_ps": g.times.tolist(), "G_MPa": (g.G * MPA).tolist(), "G_error_MPa": (g.G_error * MPA).tolist(),
            "n_replicas": g.replicas, "eta0_Pa_s": viscosity(replicas)}  # fmt: skip


#: G at the end over G at 3-10 ns below which a run counts as decayed (its eta_0 an estimate, not a lower bound).
DECAYED = 0.05


def viscosity(replicas) -> dict:
    """eta_0 = integral of G dt [Pa s] over each replica's branch (trapezoids on its fine bins), mean and standard error
    between replicas; with how far G fell (its last 10 % of lags over its 3-10 ns mean): above DECAYED, a lower bound."""
    values, ratios = [], []
    for r in replicas:
        t, g = np.array(r["t_ps"]), np.array(r["G_MPa"])
        values.append(float(np.sum(0.5 * (g[1:] + g[:-1]) * np.diff(t))) * 1e-6)  # MPa ps = 1e-6 Pa s
        early = g[(t >= 3e3) & (t < 1e4)].mean()
        ratios.append(float(g[t >= 0.9 * t[-1]].mean() / early))
    ratio = float(np.mean(ratios))
    return {"value": float(np.mean(values)), "error": float(np.std(values, ddof=1) / np.sqrt(len(values))) if len(values) > 1 else None,
            "end_over_early": ratio, "decayed": ratio < DECAYED}  # fmt: skip


#: Windows of t [ns], half a decade each, over which G is averaged, replica by replica.
WINDOWS_NS = ((1, 3), (3, 10), (10, 30), (30, 100), (100, 300), (300, 1000), (1000, 3000))


def window_levels(r):
    """Per window: G's mean [MPa] and the log-slope from the window before, each the mean over replicas
    with the standard error between them (a replica's own window means and slopes; windows it does not reach are left out)."""
    means = []  # (replicas, windows), nan where a replica has no sample in a window
    for c in r["replica_curves"]:
        t, g = np.array(c["t_ps"]) / 1e3, np.array(c["G_MPa"])
        means.append([g[(t >= lo) & (t < hi)].mean() if ((t >= lo) & (t < hi)).any() else np.nan for lo, hi in WINDOWS_NS])
    means = np.array(means)
    centres = np.array([np.sqrt(lo * hi) for lo, hi in WINDOWS_NS])
    slopes = np.full_like(means, np.nan)
    slopes[:, 1:] = np.log(means[:, 1:] / means[:, :-1]) / np.log(centres[1:] / centres[:-1])
    rows = []
    for k, window in enumerate(WINDOWS_NS):
        level, slope = means[:, k][np.isfinite(means[:, k])], slopes[:, k][np.isfinite(slopes[:, k])]
        if len(level) < 2:
            continue
        rows.append({"window_ns": list(window), "G_MPa": float(level.mean()), "error_MPa": float(level.std(ddof=1) / np.sqrt(len(level))),
                     "slope": float(slope.mean()) if len(slope) >= 2 else None,
                     "slope_error": float(slope.std(ddof=1) / np.sqrt(len(slope))) if len(slope) >= 2 else None,
                     "replicas": int(len(level))})  # fmt: skip
    return rows


def markdown(r, green_kubo=None) -> str:
    lines = ["# G(t) of the entangled melt by step strain", ""]
    for run_ in r["runs"]:
        lines.append(f"- `NUMBA_NUM_THREADS=1 {run_['command']}`: {run_['replicas']} replicas, {run_['cpu_s']:.0f} CPU s, {run_['machine']}")
    lines += ["", f"Nb = {r['chain_length']}, {r['chains']} chains; hop barrier {r['hop_barrier_kT']:.3g} kT, {r.get('hop_rule', 'authors')} hop rule; Hencky strain "
              f"+-{r['strain']} along x, y, z in turn; {r['steps']} steps of {r['dt_ps']:.4g} ps per branch "
              f"({r['steps'] * r['dt_ps'] / 1e3:.3g} ns), samples every {r['interval']} steps; {r['n_replicas']} replicas, "
              f"{r['between']} steps of renewing springs between them (after {r['equilibration']} first).", "",
              f"Springs per replica: {', '.join(str(c['springs']) for c in r['replica_curves'])}.", "",
              "G over windows of half a decade: each replica's mean over the window, then their mean with the standard "
              "error between replicas; the log-slope d ln G/d ln t from the window before, taken replica by replica "
              "(a plateau 0, Rouse -1/2). Replicas a few hundred ns apart share their slowest chain conformations, so "
              "these errors may understate the truth.", "",
              "| window [ns] | G [MPa] | log-slope from the window before | Rouse's log-slope, same chains | replicas |",
              "|---|---|---|---|---|"]  # fmt: skip
    rouse = rouse_slopes(green_kubo)
    for row in window_levels(r):
        slope = "" if row["slope"] is None else f"{row['slope']:.3f} +- {row['slope_error']:.3f}"
        window = tuple(row["window_ns"])
        rouse_slope = f"{rouse[window]:.3f}" if window in rouse else ""
        lines.append(f"| {window[0]}-{window[1]} | {row['G_MPa']:.3g} +- {row['error_MPa']:.2g} | {slope} | {rouse_slope} | {row['replicas']} |")
    eta = r["eta0_Pa_s"]
    error = "" if eta["error"] is None else f" +- {eta['error']:.2g}"
    lines += ["", f"eta_0 = integral of G dt over the branch: {eta['value']:.3g}{error} Pa s"
              + ("" if eta["decayed"] else f" (a lower bound: G at the end is {eta['end_over_early']:.2f} of its 3-10 ns value)") + ".",
              "", f"Springs' phantom-network modulus xi kT/V: {r['network_MPa']:.3g} MPa.", ""]
    rates = [c["hops_per_spring_per_step"] for c in r["replica_curves"] if c.get("hops_per_spring_per_step") is not None]
    if rates:
        lines += [f"Hops per spring per step, the measured twin run unstrained for {r.get('count_steps')} steps after each "
                  f"replica: {np.mean(rates):.3g} (replicas {min(rates):.3g}-{max(rates):.3g}).", ""]
    exact = [c["exact_for_axis_MPa"] for c in r["replica_curves"] if c.get("exact_for_axis_MPa") is not None]
    if exact:
        lines += [f"The replicas' bonds and springs as frozen harmonic networks (frozen_network.py's exact route, read along "
                  f"each replica's axis): {', '.join(f'{v:.3g}' for v in exact)} MPa, mean {np.mean(exact):.3g}.", ""]
    if green_kubo is not None:
        lines += [f"Green-Kubo beside it: `{green_kubo['source']}` ({green_kubo['command']}).", ""]
    lines += ["![G(t) by step strain](step_strain.png)", ""]
    return "\n".join(lines)


def green_kubo_curve(path):
    if path is None:
        return None
    d = json.loads(Path(path).read_text())
    return {"source": str(path), "command": d.get("command", ""), "t_ps": d["g_times_ps"],
            "G_MPa": (np.array(d["G"]) * MPA).tolist(), "G_error_MPa": (np.array(d["G_error"]) * MPA).tolist(),
            "G_rouse_MPa": (np.array(d["G_rouse"]) * MPA).tolist()}


def rouse_slopes(green_kubo):
    """The log-slope of the chains' Rouse G(t) (the Green-Kubo run's G_rouse) between the windows' centres, by window."""
    if green_kubo is None:
        return {}
    t, g = np.array(green_kubo["t_ps"]) / 1e3, np.array(green_kubo["G_rouse_MPa"])
    keep = (t > 0) & (g > 0)
    centres = [np.sqrt(lo * hi) for lo, hi in WINDOWS_NS]
    log_g = np.interp(np.log(centres), np.log(t[keep]), np.log(g[keep]))
    inside = [t[keep].min() <= c <= t[keep].max() for c in centres]  # no slope read from beyond the curve's lags
    return {tuple(WINDOWS_NS[k]): float((log_g[k] - log_g[k - 1]) / np.log(centres[k] / centres[k - 1]))
            for k in range(1, len(centres)) if inside[k] and inside[k - 1]}


def plot(path, r, green_kubo=None):
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for c in r["replica_curves"]:
        t = np.array(c["t_ps"]) / 1e3
        ax.plot(t[t > 0], np.array(c["G_MPa"])[t > 0], color="0.75", lw=0.6)
    t, g, e = (np.array(r[k]) for k in ("t_ps", "G_MPa", "G_error_MPa"))
    keep = t > 0
    ax.errorbar(t[keep] / 1e3, g[keep], yerr=e[keep], fmt="o-", ms=3, lw=1, label=f"step strain, {r['n_replicas']} replicas")
    if green_kubo is not None:
        tg, gg, eg = (np.array(green_kubo[k]) for k in ("t_ps", "G_MPa", "G_error_MPa"))
        keep = (tg > 0) & (gg > 0)
        ax.errorbar(tg[keep] / 1e3, gg[keep], yerr=eg[keep], fmt="s", ms=2.5, lw=0.6, alpha=0.7, label=f"Green-Kubo: {'/'.join(Path(green_kubo['source']).parts[-2:])}")
        rouse = np.array(green_kubo["G_rouse_MPa"])
        keep = (tg > 0) & (rouse > 0)
        ax.plot(tg[keep] / 1e3, rouse[keep], "k--", lw=0.8, label="Rouse, same chains")
    ax.axhline(r["network_MPa"], color="k", ls=":", lw=0.8, label="xi kT/V")
    ax.set(xscale="log", yscale="log", xlabel="t [ns]", ylabel="G(t) [MPa]", ylim=(0.1, 30),
           title=f"Nb = {r['chain_length']}, hop barrier {r['hop_barrier_kT']:.3g} kT, {r.get('hop_rule', 'authors')} hops")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def viscosity_table(folders, out: Path, argv=None) -> str:
    """eta_0 [Pa s] by chain length from combined folders, and its power law over the decayed ones."""
    rows = sorted((json.loads((folder / "step_strain.json").read_text()) | {"folder": str(folder)} for folder in folders),
                  key=lambda r: r["chain_length"])
    bead_mass = entangled_melt.build_scene(entangled_melt.parse([])).model.fluid.mass
    lines = ["# eta_0 against M by step strain", "", f"Made by `python {command_line(__file__, argv).split(' ', 1)[1]}` from:", ""]
    for r in rows:
        commands = ", ".join("`NUMBA_NUM_THREADS=1 " + x["command"] + "`" for x in r["runs"])
        lines.append(f"- `{r['folder']}` ({r['n_replicas']} replicas; {commands})")
    lines += ["", "| Nb | M [g/mol] | hop barrier [kT] | hop rule | branch [ns] | eta_0 [Pa s] | G(end)/G(3-10 ns) | |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        eta = r["eta0_Pa_s"]
        lines.append(f"| {r['chain_length']} | {r['chain_length'] * bead_mass:.0f} | {r['hop_barrier_kT']:.3g} | {r.get('hop_rule', 'authors')} "
                     f"| {r['steps'] * r['dt_ps'] / 1e3:.3g} | {eta['value']:.3g} +- {eta['error']:.2g} | {eta['end_over_early']:.3f} "
                     f"| {'decayed' if eta['decayed'] else 'lower bound'} |")
    done = [r for r in rows if r["eta0_Pa_s"]["decayed"]]
    fit = None
    if len(done) >= 2:
        fit = entangled_melt.power_law_fit(np.array([r["chain_length"] * bead_mass for r in done]),
                                           np.array([r["eta0_Pa_s"]["value"] for r in done]),
                                           np.array([r["eta0_Pa_s"]["error"] for r in done]))
        lines += ["", f"eta_0 ~ M^({fit.value:.2f} +- {fit.error:.2f}) over Nb = {', '.join(str(r['chain_length']) for r in done)} "
                  f"(weighted least squares in logs; Rouse 1, reptation 3-3.4, polyethylene 3.4-3.6: docs/rheology/entangled/results.md)."]
    lines += ["", f"A run counts as decayed where G at the end of its branch is below {DECAYED} of its 3-10 ns value; elsewhere the "
              "integral stops where the branch did and is a lower bound.", ""]
    out.mkdir(parents=True, exist_ok=True)
    (out / "viscosity.md").write_text("\n".join(lines))
    (out / "viscosity.json").write_text(json.dumps({"rows": [{k: r[k] for k in ("folder", "chain_length", "hop_barrier_kT", "eta0_Pa_s")}
                                                              for r in rows], "exponent": None if fit is None else [fit.value, fit.error]}))
    return "\n".join(lines)


def main(argv=None) -> int:
    args = parse(argv)
    if args.table:
        print(viscosity_table(args.table, args.out, argv))
        return 0
    if not args.combine:
        record = measure(args)
        (args.out / "run.json").write_text(json.dumps(record))
    records = [json.loads((folder / "run.json").read_text()) for folder in (args.combine or [args.out])]
    result = merged(records)
    green_kubo = green_kubo_curve(args.green_kubo)
    result.update(green_kubo=green_kubo, window_levels=window_levels(result))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "step_strain.json").write_text(json.dumps(result, default=entangled_melt._plain))
    (args.out / "step_strain.md").write_text(markdown(result, green_kubo))
    plot(args.out / "step_strain.png", result, green_kubo)
    print(markdown(result, green_kubo))
    return 0


if __name__ == "__main__":
    sys.exit(main())
